//! The supervisor's end of the cell's control: `Control` out to every role (each
//! woken), every role's `Status` in, the last one kept per role.

use std::collections::BTreeMap;

use deltacell_msgs::{Cell, Control, ControlKind, Mode, Role, Status, topic};
use deltacell_runtime::{Bells, monotonic_ns};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::error::SuperviseError;

/// How far after `Start` cycle 0 is due (ns).
pub(crate) const START_LEAD_NS: u64 = 50_000_000;

/// The control publisher, the status subscriber, a waker per role, and what each
/// role last said.
pub(crate) struct ControlLink {
    control: Publisher<ipc::Service, Control, ()>,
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
        let status = cell
            .open(node, topic::STATUS)?
            .subscriber_builder()
            .create()?;
        let bells = Bells::open(cell)?;
        Ok(Self {
            control,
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
