//! The supervisor's end of the cell's control: `Control` out to every role (each
//! woken), every role's `Status` in, the last one kept per role.

use std::collections::BTreeMap;

use deltacell_msgs::{Cell, Control, ControlKind, Mode, Parameters, Role, Status, topic};
use deltacell_runtime::{Bells, monotonic_ns};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::error::SuperviseError;

/// How far after `Start` cycle 0 is due (ns).
pub(crate) const START_LEAD_NS: u64 = 50_000_000;

/// What a run of the session is: which controller from which iteration, under
/// which revision of the operator's settings, carried on or fresh, or a hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Segment {
    /// The controller (config index).
    pub controller: u32,
    /// Its first iteration (a hold: the one the resume goes on at).
    pub first: u32,
    /// It carries on the cell's law (a cut run's, or one that ran before).
    pub carry: bool,
    /// A hold.
    pub hold: bool,
    /// The revision of the operator's settings in force.
    pub revision: u32,
}

/// The control publisher, the status subscriber, a waker per role, and what each
/// role last said.
pub(crate) struct ControlLink {
    control: Publisher<ipc::Service, Control, ()>,
    parameters: Publisher<ipc::Service, Parameters, ()>,
    status: Subscriber<ipc::Service, Status, ()>,
    bells: Bells,
    seq: u64,
    iterations: u32,
    first_iterations: Vec<u32>,
    mode: Mode,
    seen: BTreeMap<&'static str, Status>,
}

impl ControlLink {
    /// Opens the link on `node`, for runs of `iterations` iterations in `mode`.
    pub(crate) fn open(
        cell: &Cell,
        node: &Node<ipc::Service>,
        iterations: u32,
        first_iterations: Vec<u32>,
        mode: Mode,
    ) -> Result<Self, SuperviseError> {
        let control = cell
            .open(node, topic::CONTROL)?
            .publisher_builder()
            .create()?;
        let parameters = cell
            .open(node, topic::PARAMETERS)?
            .publisher_builder()
            .create()?;
        let status = cell
            .open(node, topic::STATUS)?
            .subscriber_builder()
            .create()?;
        let bells = Bells::open(cell)?;
        Ok(Self {
            control,
            parameters,
            status,
            bells,
            seq: 0,
            iterations,
            first_iterations,
            mode,
            seen: BTreeMap::new(),
        })
    }

    /// Publishes a control request and wakes every role. A `Start` carries the
    /// schedule: cycle 0 is due [`START_LEAD_NS`] after it, when every role has
    /// seen it and settled; from then on every role knows `t0 + n·h`.
    pub(crate) fn send(
        &mut self,
        kind: ControlKind,
        run: u32,
        controller: u32,
        detail: &str,
    ) -> Result<(), SuperviseError> {
        self.seq += 1;
        let mut c = Control {
            seq: self.seq,
            t0_ns: if kind == ControlKind::Start {
                monotonic_ns() + START_LEAD_NS
            } else {
                0
            },
            kind,
            run,
            controller,
            iterations: self.iterations,
            first_iteration: self
                .first_iterations
                .get(controller as usize)
                .copied()
                .unwrap_or(1),
            mode: self.mode,
            ..Control::default()
        };
        c.set_detail(detail);
        self.control.send_copy(c)?;
        for r in Role::ALL {
            self.bells.ring(r);
        }
        Ok(())
    }

    /// Starts run `run` as `seg` says: its controller from its first iteration,
    /// the revision of the operator's settings, carried on or fresh, or a hold.
    pub(crate) fn start(&mut self, run: u32, seg: &Segment) -> Result<(), SuperviseError> {
        self.seq += 1;
        let c = Control {
            seq: self.seq,
            t0_ns: monotonic_ns() + START_LEAD_NS,
            kind: ControlKind::Start,
            run,
            controller: seg.controller,
            iterations: self.iterations,
            first_iteration: seg.first,
            mode: self.mode,
            revision: seg.revision,
            carry: u32::from(seg.carry),
            hold: u32::from(seg.hold),
            ..Control::default()
        };
        self.control.send_copy(c)?;
        for r in Role::ALL {
            self.bells.ring(r);
        }
        Ok(())
    }

    /// The first iteration of a planned run of `controller` (later for one
    /// resumed from its learning memory).
    pub(crate) fn first_of(&self, controller: u32) -> u32 {
        self.first_iterations
            .get(controller as usize)
            .copied()
            .unwrap_or(1)
            .max(1)
    }

    /// Tells every role to end run `run` after iteration `last` (0: the plant
    /// picks the one in progress and names it).
    pub(crate) fn cut(&mut self, run: u32, last: u32) -> Result<(), SuperviseError> {
        self.seq += 1;
        self.control.send_copy(Control {
            seq: self.seq,
            kind: ControlKind::Cut,
            run,
            iterations: last,
            mode: self.mode,
            ..Control::default()
        })?;
        for r in Role::ALL {
            self.bells.ring(r);
        }
        Ok(())
    }

    /// Publishes an operator's change for every role (before the run it is in
    /// force in starts).
    pub(crate) fn publish_parameters(&mut self, p: Parameters) -> Result<(), SuperviseError> {
        self.parameters.send_copy(p)?;
        Ok(())
    }

    /// Takes every status published since the last look.
    pub(crate) fn poll(&mut self) -> Result<(), SuperviseError> {
        while let Some(s) = self.status.receive()? {
            self.seen.insert(s.role.name(), *s);
        }
        Ok(())
    }

    /// The last status of `role`.
    pub(crate) fn status(&self, role: Role) -> Option<Status> {
        self.seen.get(role.name()).copied()
    }

    /// The last status of every role, in [`Role::ALL`] order.
    pub(crate) fn statuses(&self) -> [Option<Status>; 4] {
        Role::ALL.map(|r| self.status(r))
    }
}
