//! What every role process has: its node, the status it heartbeats, the control it
//! obeys, the wake-up event it sleeps on, its signal flags and its RT grant.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use deltacell_msgs::{Cell, Control, ControlKind, Parameters, Role, RoleState, Status, topic};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use deltacell_telemetry::Granted as Code;

use crate::{
    AwakeBy, Bells, Granted, KeepAwake, RoleError, RtRequest, RuntimeSpec, WaitStrategy,
    monotonic_ns,
};

/// While spinning for a sample, control requests and heartbeats are handled every
/// this many polls (a few µs), not on every poll.
pub const SPIN_CHECKS: u32 = 64;

/// The node, control, status and wake-up of one role.
pub struct RoleContext {
    /// The cell's timing and placement, as the config converted them (every role
    /// reads the same file).
    pub spec: RuntimeSpec,
    /// The cell's wire.
    pub cell: Cell,
    /// Who this is.
    pub role: Role,
    /// How this role waits.
    pub wait: WaitStrategy,
    /// The iceoryx2 node.
    pub node: Node<ipc::Service>,
    status_pub: Publisher<ipc::Service, Status, ()>,
    control_sub: Subscriber<ipc::Service, Control, ()>,
    parameters_sub: Subscriber<ipc::Service, Parameters, ()>,
    /// The newest operator's change received.
    parameters: Option<Parameters>,
    /// A `Cut` of the current run not yet acted on: its `iterations` (0: the
    /// plant picks). Cleared when a run starts.
    pub cut: Option<u32>,
    bells: Arc<Bells>,
    /// This role's rings as its last wait saw them.
    seen: std::cell::Cell<u32>,
    /// The status this role reports; fields are updated by the role.
    pub status: Status,
    last_heartbeat_ns: u64,
    last_control_seq: u64,
    terminate: Arc<AtomicBool>,
    /// What the OS granted of the role's RT request.
    pub granted: Granted,
}

impl RoleContext {
    /// Opens the role's node and shared ports, applies its `[process.<role>]` RT
    /// request and installs SIGINT/SIGTERM flags (an orderly stop).
    ///
    /// # Errors
    /// iceoryx2 errors opening the node or services.
    pub fn new(spec: RuntimeSpec, role: Role) -> Result<Self, RoleError> {
        let process = spec.process(role);
        let granted = RtRequest {
            cpu: process.cpu,
            fifo_priority: process.priority,
            mlockall: process.mlockall,
        }
        .apply();
        let awake = match (process.keep_awake, AwakeBy::from_env()) {
            (KeepAwake::Off, _) => Code::NOT_REQUESTED,
            (KeepAwake::Auto, Some(AwakeBy::Quota)) => Code::AUTO_QUOTA,
            (KeepAwake::Auto, None) => Code::AUTO_UNPROBED,
            (_, by) => match granted.affinity {
                // The supervisor holds every core awake: a loop would only keep
                // the core from polling for its wake-ups.
                Some(Ok(cpu)) if by == Some(AwakeBy::IdlePoll) => cpu as i64,
                Some(Ok(cpu)) => crate::keep_core_awake().map_or(Code::REFUSED, |()| cpu as i64),
                // Not pinned: a busy loop would keep some core awake, not its own.
                _ => Code::REFUSED,
            },
        };
        let wait = process.wait;
        let cell = spec.wire();
        let node = cell.node(&format!("deltacell-{}", role.name()))?;
        let status_pub = cell
            .open(&node, topic::STATUS)?
            .publisher_builder()
            .create()?;
        let control_sub = cell
            .open(&node, topic::CONTROL)?
            .subscriber_builder()
            .create()?;
        let parameters_sub = cell
            .open(&node, topic::PARAMETERS)?
            .subscriber_builder()
            .create()?;
        let bells = Arc::new(Bells::open(&cell)?);
        let seen = std::cell::Cell::new(bells.rung(role));
        let terminate = Arc::new(AtomicBool::new(false));
        for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
            signal_hook::flag::register(sig, Arc::clone(&terminate)).map_err(RoleError::Signals)?;
        }
        let mut status = Status {
            role,
            pid: std::process::id(),
            ..Status::default()
        };
        status.granted_cpu = code(&granted.affinity, |c| *c as i32);
        status.granted_fifo = code(&granted.sched_fifo, |p| *p);
        status.granted_mlock = match &granted.mlockall {
            None => -1,
            Some(Ok(())) => 1,
            Some(Err(_)) => 0,
        };
        status.granted_awake = awake as i32;
        status.granted_slack_ns = match &granted.timer_slack_ns {
            None => -1,
            Some(Ok(ns)) => *ns as i64,
            Some(Err(_)) => -2,
        };
        Ok(Self {
            spec,
            cell,
            role,
            wait,
            node,
            status_pub,
            control_sub,
            parameters_sub,
            parameters: None,
            cut: None,
            bells,
            seen,
            status,
            last_heartbeat_ns: 0,
            last_control_seq: 0,
            terminate,
            granted,
        })
    }

    /// What wakes `role`, or `None` if that role spins (and so needs no
    /// wake-up).
    #[must_use]
    pub fn waker(&self, role: Role) -> Option<Waker> {
        (self.spec.process(role).wait != WaitStrategy::Spin).then(|| Waker {
            bells: Arc::clone(&self.bells),
            role,
        })
    }

    /// How long before a sample is due this role stops sleeping and polls
    /// (`wait = "time_triggered"`): its own `spin_margin_us`, else `[timing]`'s.
    #[must_use]
    pub fn spin_margin_ns(&self) -> u64 {
        self.spec
            .process(self.role)
            .spin_margin_ns
            .unwrap_or(self.spec.timing.spin_margin_ns)
    }

    /// True once SIGINT or SIGTERM arrived.
    #[must_use]
    pub fn terminated(&self) -> bool {
        self.terminate.load(Ordering::Relaxed)
    }

    /// Sets the state and publishes a status now.
    pub fn report(&mut self, state: RoleState) {
        self.status.state = state;
        self.publish_status(monotonic_ns());
    }

    /// Publishes the status if a heartbeat period has passed. Cheap: one clock read.
    pub fn heartbeat(&mut self) {
        let now = monotonic_ns();
        if now.saturating_sub(self.last_heartbeat_ns) >= self.spec.timing.heartbeat_ns {
            self.publish_status(now);
        }
    }

    fn publish_status(&mut self, now: u64) {
        self.status.seq += 1;
        self.status.time_ns = now;
        self.last_heartbeat_ns = now;
        // A full status buffer drops the oldest heartbeat: nothing to do about it here.
        let _ = self.status_pub.send_copy(self.status);
    }

    /// The newest control request not seen before, if any.
    ///
    /// # Errors
    /// iceoryx2 receive errors.
    pub fn poll_control(&mut self) -> Result<Option<Control>, RoleError> {
        let mut newest = None;
        while let Some(s) = self.control_sub.receive()? {
            let c = *s.payload();
            if c.seq > self.last_control_seq {
                self.last_control_seq = c.seq;
                newest = Some(c);
            }
        }
        if newest.is_none() && self.terminated() {
            return Ok(Some(Control {
                kind: ControlKind::Shutdown,
                ..Control::default()
            }));
        }
        Ok(newest)
    }

    /// One wait step of the role's strategy, until at most `until_ns` (and never
    /// past the next heartbeat). `started_ns` is when the current wait began (for
    /// the spin budget). Returns at once on a notification.
    pub fn wait_step(&self, started_ns: u64, until_ns: u64) {
        let now = monotonic_ns();
        let spin = match self.wait {
            WaitStrategy::Spin => true,
            WaitStrategy::Event => false,
            WaitStrategy::SpinThenEvent { budget_ns } => now.saturating_sub(started_ns) < budget_ns,
            // Outside the realtime schedule (lockstep, idle) there is no time to
            // trigger on: sleep on the event. (Spinning there would let a
            // SCHED_FIFO role starve the roles that share its core.)
            WaitStrategy::TimeTriggered => false,
        };
        if spin {
            std::hint::spin_loop();
            return;
        }
        let next_beat = self.last_heartbeat_ns + self.spec.timing.heartbeat_ns;
        let until = until_ns.min(next_beat).max(now + 1_000);
        self.sleep_on_bell(Duration::from_nanos(until - now));
    }

    /// Sleeps on the wake-up event for up to `d` (idle: waiting for control).
    pub fn idle(&self, d: Duration) {
        self.sleep_on_bell(d);
    }

    /// Sleeps until this role's bell rings (at once if it rang since the last
    /// wait) or `d` has passed, to the timer's precision.
    fn sleep_on_bell(&self, d: Duration) {
        self.seen
            .set(self.bells.wait(self.role, self.seen.get(), d));
    }
}

impl RoleContext {
    /// Heartbeats `Starting` until `connected()` holds (every port has its peers),
    /// then reports `Ready`.
    ///
    /// # Errors
    /// If the peers do not appear within `[timing] ready_timeout_s`, or on SIGTERM.
    pub fn wait_connected(&mut self, mut connected: impl FnMut() -> bool) -> Result<(), RoleError> {
        let start = monotonic_ns();
        while !connected() {
            if self.terminated() {
                return Err(RoleError::TerminatedBeforeConnected);
            }
            if monotonic_ns() - start > self.spec.timing.ready_timeout_ns {
                return Err(RoleError::NotConnected {
                    role: self.role.name(),
                    within_s: self.spec.timing.ready_timeout_ns as f64 * 1e-9,
                });
            }
            self.heartbeat();
            std::thread::sleep(Duration::from_millis(1));
        }
        self.report(RoleState::Ready);
        Ok(())
    }

    /// The idle loop of a role: heartbeats `state`, and returns the next `Start`
    /// (or `None` on `Shutdown`/SIGTERM).
    ///
    /// # Errors
    /// iceoryx2 errors.
    pub fn next_start(&mut self) -> Result<Option<Control>, RoleError> {
        loop {
            if let Some(c) = self.poll_control()? {
                match c.kind {
                    ControlKind::Start => {
                        self.cut = None;
                        return Ok(Some(c));
                    }
                    ControlKind::Shutdown => return Ok(None),
                    _ => {}
                }
            }
            self.heartbeat();
            self.idle(Duration::from_nanos(
                self.spec.timing.heartbeat_ns.min(5_000_000),
            ));
        }
    }
}

/// What the supervisor (or a signal) asks of a role in the middle of a run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Interrupt {
    /// Orderly stop: keep what is complete.
    Stop(String),
    /// A fault elsewhere: zero torque, brakes, keep what is complete.
    SafeStop(String),
    /// Exit the process.
    Shutdown,
}

impl Interrupt {
    /// The state a run interrupted this way ends in.
    #[must_use]
    pub fn end_state(&self) -> RoleState {
        match self {
            Self::Stop(_) => RoleState::Finished,
            Self::SafeStop(_) => RoleState::SafeStop,
            Self::Shutdown => RoleState::Stopped,
        }
    }

    /// Why, as the supervisor said it (or a default).
    #[must_use]
    pub fn reason(&self) -> String {
        match self {
            Self::Stop(w) | Self::SafeStop(w) if !w.is_empty() => w.clone(),
            Self::SafeStop(_) => "safe stop requested by the supervisor".into(),
            _ => "stopped by the supervisor".into(),
        }
    }
}

impl RoleContext {
    /// During a run: a stop, safe stop or shutdown request not seen before, if any
    /// (a repeated `Start` is not one).
    ///
    /// # Errors
    /// iceoryx2 receive errors.
    ///
    /// A `Cut` of this run is no interruption: it is kept in [`Self::cut`] for
    /// the role to end the run at the boundary it names.
    pub fn interruption(&mut self) -> Result<Option<Interrupt>, RoleError> {
        let Some(c) = self.poll_control()? else {
            return Ok(None);
        };
        Ok(match c.kind {
            ControlKind::Stop => Some(Interrupt::Stop(c.detail())),
            ControlKind::SafeStop => Some(Interrupt::SafeStop(c.detail())),
            ControlKind::Shutdown => Some(Interrupt::Shutdown),
            ControlKind::Cut => {
                if c.run == self.status.run {
                    // A named boundary replaces the plant's "you pick".
                    self.cut = Some(match self.cut {
                        Some(k) if c.iterations == 0 => k,
                        _ => c.iterations,
                    });
                }
                None
            }
            ControlKind::Start | ControlKind::None => None,
        })
    }

    /// The settings of operator's revision `revision` (one `KEY=VALUE` a line),
    /// published by the supervisor before the `Start` that names it; `None` if
    /// it never came. Called at a run's start, never per cycle.
    ///
    /// # Errors
    /// iceoryx2 receive errors.
    pub fn settings_of(&mut self, revision: u32) -> Result<Option<String>, RoleError> {
        while let Some(p) = self.parameters_sub.receive()? {
            self.parameters = Some(*p.payload());
        }
        Ok(self
            .parameters
            .filter(|p| p.revision == revision)
            .map(|p| p.settings()))
    }

    /// The cycles of run `start` as the last `Cut` of it leaves them: all of
    /// them without one; after a cut, those to the iteration it names; a hold
    /// cut has none left (it ends now). A role whose next cycle is past this
    /// has finished the run.
    #[must_use]
    pub fn cycles_of(&self, start: &Control, n_samples: u64) -> u64 {
        match self.cut {
            Some(_) if start.is_hold() => 0,
            Some(last) if last > 0 => start.cycles_to(last, n_samples),
            _ => start.cycles(n_samples),
        }
    }
}

fn code<T>(r: &Option<Result<T, crate::Refused>>, f: impl Fn(&T) -> i32) -> i32 {
    match r {
        None => -1,
        Some(Ok(v)) => f(v),
        Some(Err(_)) => -2,
    }
}

/// A role ending lets its process die at once: its keep-awake loop (SCHED_IDLE)
/// would otherwise hold the exit back for as long as other work fills its core.
impl Drop for RoleContext {
    fn drop(&mut self) {
        crate::lift_idle_threads(std::process::id());
    }
}

/// What rings one role's bell (see [`RoleContext::waker`]).
#[derive(Debug, Clone)]
pub struct Waker {
    bells: Arc<Bells>,
    role: Role,
}

impl Waker {
    /// Wakes the role (a syscall only if it sleeps).
    pub fn ring(&self) {
        self.bells.ring(self.role);
    }
}

/// Wakes a role if there is a waker.
pub fn wake(w: &Option<Waker>) {
    if let Some(w) = w {
        w.ring();
    }
}
