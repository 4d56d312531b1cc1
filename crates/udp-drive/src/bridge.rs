//! The bridge's side of the wire: [`UdpDrive`], a [`Device`] that sends each
//! cycle's torque to a drive and takes its answer, the state at the period's end.
//!
//! The bridge is the master, as an EtherCAT master is: it sends one command frame
//! per cycle on the cell's clock and the drive answers each with one state frame.
//! In realtime a frame has one chance: an answer not in by the loop's
//! `answer_by` is a loss (the next cycle holds its command). In lockstep, where
//! time stands still, the frame is sent again until answered, so a lossy wire
//! changes nothing but the counters.

use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsFd;

use deltacell_bridge::{
    CycleCost, Device, DeviceFault, DriveFault, Exchange, Joints, LinkCounters, monotonic_ns,
};
use nalgebra::Vector3;
use nix::poll::{PollFd, PollFlags, ppoll};
use nix::sys::time::TimeSpec;

use crate::DriveError;
use crate::frame::{COMMAND_LEN, CommandFrame, STATE_LEN, StateFrame, control, status};

/// Limits of the link, in ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkLimits {
    /// Realtime: no valid answer for this long while frames are being sent → the
    /// drive is lost.
    pub lost_after_ns: u64,
    /// Lockstep: the same, with resends (the cell paces the drive; give it time,
    /// but less than the supervisor's heartbeat timeout).
    pub lockstep_lost_after_ns: u64,
    /// Lockstep and requests (home, reset): resend an unanswered frame after this.
    pub resend_after_ns: u64,
    /// At open: how long to look for a drive that answers.
    pub connect_timeout_ns: u64,
}

impl Default for LinkLimits {
    fn default() -> Self {
        Self {
            lost_after_ns: 20_000_000,
            lockstep_lost_after_ns: 250_000_000,
            resend_after_ns: 10_000_000,
            connect_timeout_ns: 5_000_000_000,
        }
    }
}

/// Probe round trips timed at open.
const PROBES: usize = 50;

/// A drive behind a UDP socket.
pub struct UdpDrive {
    name: String,
    socket: UdpSocket,
    limits: LinkLimits,
    lockstep: bool,
    seq: u64,
    drive_seq: Option<u64>,
    iteration: u32,
    /// The cycle the next exchange is for (a home frame names it).
    next_cycle: u64,
    /// Send time of the oldest frame not answered since the last valid answer.
    unanswered_since: Option<u64>,
    /// Send time of the last frame.
    last_send_ns: u64,
    counters: LinkCounters,
    probe_ns: u64,
    home: Vector3<f64>,
}

impl UdpDrive {
    /// Connects to the drive at `addr`: a socket of its own, then probes until the
    /// drive answers (within `limits.connect_timeout_ns`) and times the link.
    /// `home` is where the path starts (the drive's home is checked against it).
    ///
    /// # Errors
    /// [`DriveError::Socket`]: the socket cannot be opened; [`DriveError::NoAnswer`]:
    /// no drive answers; [`DriveError::Probe`]: one stops answering while the link
    /// is timed.
    pub fn open(
        addr: SocketAddr,
        home: Vector3<f64>,
        limits: LinkLimits,
    ) -> Result<Self, DriveError> {
        let local: SocketAddr = if addr.is_ipv4() {
            ([0, 0, 0, 0], 0).into()
        } else {
            (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
        };
        let socket = UdpSocket::bind(local)
            .and_then(|s| s.connect(addr).map(|()| s))
            .and_then(|s| s.set_nonblocking(true).map(|()| s))
            .map_err(|source| DriveError::Socket { addr, source })?;
        let mut d = Self {
            name: format!("drive {addr}"),
            socket,
            limits,
            lockstep: true,
            seq: 0,
            drive_seq: None,
            iteration: 0,
            next_cycle: 0,
            unanswered_since: None,
            last_send_ns: 0,
            counters: LinkCounters::default(),
            probe_ns: 0,
            home,
        };
        let deadline = monotonic_ns() + limits.connect_timeout_ns;
        if d.request(control::PROBE, 0, deadline).is_err() {
            return Err(DriveError::NoAnswer {
                addr,
                timeout_ns: limits.connect_timeout_ns,
            });
        }
        let mut t: Vec<u64> = Vec::with_capacity(PROBES);
        for _ in 0..PROBES {
            let a = monotonic_ns();
            d.request(control::PROBE, 0, a + limits.connect_timeout_ns)
                .map_err(|source| DriveError::Probe { addr, source })?;
            t.push(monotonic_ns() - a);
        }
        t.sort_unstable();
        d.probe_ns = t[PROBES / 2];
        d.unanswered_since = None;
        Ok(d)
    }

    fn send(&mut self, control: u32, cycle: u64, torque: [f64; 3]) -> Result<u64, DeviceFault> {
        self.seq += 1;
        let sent_ns = monotonic_ns();
        let frame = CommandFrame {
            control,
            cycle,
            seq: self.seq,
            sent_ns,
            iteration: self.iteration,
            torque,
        }
        .encode();
        match self.socket.send(&frame) {
            Ok(_) => {}
            // The drive's port is closed (ICMP unreachable from an earlier frame)
            // or the socket buffer is full: the frame is lost, the answer will not come.
            Err(e) if is_transient(e.kind()) => {}
            Err(e) => return Err(DeviceFault::Link(e.kind())),
        }
        // Silence counts while frames go out: a stall of the bridge itself (an
        // overrun longer than the loss limit) starts the count again.
        if sent_ns.saturating_sub(self.last_send_ns) > self.limits.lost_after_ns {
            self.unanswered_since = None;
        }
        self.unanswered_since.get_or_insert(sent_ns);
        self.last_send_ns = sent_ns;
        Ok(sent_ns)
    }

    /// The answer for `cycle` to a frame sent at or after `since_ns`, if one is
    /// waiting: every datagram in the socket is read, checked and counted; faults
    /// in the status word end the run.
    fn take_answer(
        &mut self,
        cycle: u64,
        since_ns: u64,
    ) -> Result<Option<StateFrame>, DeviceFault> {
        let mut buf = [0u8; STATE_LEN + 1];
        let mut answer = None;
        loop {
            let n = match self.socket.recv(&mut buf) {
                Ok(n) => n,
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(answer),
                Err(e) if is_transient(e.kind()) => continue,
                Err(e) => return Err(DeviceFault::Link(e.kind())),
            };
            let f = match StateFrame::decode(&buf[..n]) {
                Ok(f) => f,
                Err(crate::FrameError::Crc) => {
                    self.counters.crc_failures += 1;
                    continue;
                }
                Err(_) => {
                    self.counters.malformed += 1;
                    continue;
                }
            };
            if self.drive_seq.is_some_and(|s| f.seq <= s) {
                self.counters.stale += 1;
                continue;
            }
            // Another cycle's frame, or an answer to a frame sent before this
            // request (a late answer: requests share cycles, so a resend's
            // second answer can name the awaited one): ignored, and its sequence
            // does not move the window either.
            if f.cycle != cycle || f.echo_ns < since_ns {
                self.counters.wrong_cycle += 1;
                continue;
            }
            self.drive_seq = Some(f.seq);
            if let Some(fault) = fault_of(f.status) {
                return Err(DeviceFault::Drive(fault));
            }
            answer = Some(f);
        }
    }

    /// Sends and waits for the answer naming `cycle` until `answer_by`; resends
    /// when `resend` (lockstep, requests); `Ok(None)` past `answer_by`.
    fn transact(
        &mut self,
        control: u32,
        cycle: u64,
        answer_cycle: u64,
        torque: [f64; 3],
        answer_by: u64,
        resend: bool,
    ) -> Result<Option<(StateFrame, u64)>, DeviceFault> {
        let first = self.send(control, cycle, torque)?;
        let mut sent = first;
        let lost_after = if self.lockstep || resend {
            self.limits.lockstep_lost_after_ns
        } else {
            self.limits.lost_after_ns
        };
        loop {
            if let Some(f) = self.take_answer(answer_cycle, first)? {
                let now = monotonic_ns();
                self.unanswered_since = None;
                return Ok(Some((f, now - sent)));
            }
            let now = monotonic_ns();
            let silent = now - self.unanswered_since.unwrap_or(now);
            if silent >= lost_after {
                return Err(DeviceFault::Lost {
                    silent_ns: silent,
                    limit_ns: lost_after,
                });
            }
            if now >= answer_by {
                return Ok(None);
            }
            let mut until = answer_by.min(now - silent + lost_after);
            if resend {
                let again = sent + self.limits.resend_after_ns;
                if now >= again {
                    self.counters.retransmits += 1;
                    sent = self.send(control, cycle, torque)?;
                    continue;
                }
                until = until.min(again);
            }
            self.wait_readable(until - now);
        }
    }

    /// A request answered by the state as it is (probe, reset, home).
    fn request(&mut self, control: u32, cycle: u64, by: u64) -> Result<StateFrame, DeviceFault> {
        let lockstep = if self.lockstep { control::LOCKSTEP } else { 0 };
        match self.transact(control | lockstep, cycle, cycle, [0.0; 3], by, true)? {
            Some((f, _)) => Ok(f),
            None => Err(DeviceFault::Lost {
                silent_ns: by.saturating_sub(self.unanswered_since.unwrap_or(by)),
                limit_ns: self.limits.lockstep_lost_after_ns,
            }),
        }
    }

    fn wait_readable(&self, ns: u64) {
        let mut fds = [PollFd::new(self.socket.as_fd(), PollFlags::POLLIN)];
        let ts = TimeSpec::from_duration(std::time::Duration::from_nanos(ns));
        // EINTR or a timeout only end the wait early or on time; the caller re-checks.
        let _ = ppoll(&mut fds, Some(ts), None);
    }

    fn enable_bits(&self) -> u32 {
        control::ENABLE | if self.lockstep { control::LOCKSTEP } else { 0 }
    }
}

/// Errors that lose a frame, not the link.
fn is_transient(kind: ErrorKind) -> bool {
    matches!(
        kind,
        ErrorKind::ConnectionRefused | ErrorKind::Interrupted | ErrorKind::WouldBlock
    )
}

/// The first fault the status word reports.
fn fault_of(word: u32) -> Option<DriveFault> {
    if word & status::WATCHDOG != 0 {
        Some(DriveFault::Watchdog)
    } else if word & status::REFUSED != 0 {
        Some(DriveFault::Refused)
    } else if word & status::WORKSPACE != 0 {
        Some(DriveFault::Workspace)
    } else {
        None
    }
}

fn joints(f: &StateFrame) -> Joints {
    Joints {
        t: f.t,
        q: f.q.into(),
        qd: f.qd.into(),
    }
}

impl Device for UdpDrive {
    fn name(&self) -> &str {
        &self.name
    }

    fn cycle_cost(&mut self) -> CycleCost {
        CycleCost {
            ns: self.probe_ns,
            what: format!(
                "one exchange with the {} takes {:.1} µs here (median of {PROBES} probe round trips at connect)",
                self.name,
                self.probe_ns as f64 * 1e-3
            ),
        }
    }

    fn enable(&mut self, realtime: bool) -> Result<(), DeviceFault> {
        self.lockstep = !realtime;
        self.next_cycle = 0;
        self.unanswered_since = None;
        let by = monotonic_ns() + self.limits.connect_timeout_ns;
        let f = self.request(control::RESET | control::ENABLE, 0, by)?;
        if f.status & status::ENABLED == 0 {
            return Err(DeviceFault::Drive(DriveFault::Disabled));
        }
        Ok(())
    }

    fn begin_iteration(
        &mut self,
        k: u32,
        q0: &Vector3<f64>,
        _qd0: &Vector3<f64>,
    ) -> Result<Joints, DeviceFault> {
        self.iteration = k;
        let by = monotonic_ns() + self.limits.lockstep_lost_after_ns;
        let f = self.request(self.enable_bits() | control::HOME, self.next_cycle, by)?;
        let got = Vector3::from(f.q);
        if (got - q0).abs().max() > 1e-9 || (got - self.home).abs().max() > 1e-9 {
            return Err(DeviceFault::Home {
                got: f.q,
                want: (*q0).into(),
            });
        }
        Ok(joints(&f))
    }

    fn exchange(
        &mut self,
        cycle: u64,
        torque: &Vector3<f64>,
        answer_by_ns: u64,
    ) -> Result<Option<Exchange>, DeviceFault> {
        self.next_cycle = cycle + 1;
        let bits = self.enable_bits();
        let lockstep = self.lockstep;
        let answer = self.transact(
            bits,
            cycle,
            cycle + 1,
            (*torque).into(),
            answer_by_ns,
            lockstep,
        )?;
        let Some((f, rt)) = answer else {
            return Ok(None);
        };
        if f.status & status::ENABLED == 0 {
            return Err(DeviceFault::Drive(DriveFault::Disabled));
        }
        Ok(Some(Exchange {
            applied: f.applied.into(),
            limited: f.status & status::LIMITED != 0,
            next: joints(&f),
            round_trip_ns: rt,
        }))
    }

    /// One frame with the torque off; a drive that does not get it stops by its
    /// own watchdog.
    fn disable(&mut self) {
        let _ = self.send(0, self.next_cycle, [0.0; 3]);
        self.unanswered_since = None;
    }

    fn counters(&self) -> LinkCounters {
        self.counters
    }
}

/// Frames are fixed-size: the command frame is what the bridge sends.
const _: () = assert!(COMMAND_LEN == 72 && STATE_LEN == 136);
