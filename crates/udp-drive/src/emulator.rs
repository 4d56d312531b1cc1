//! `deltacell drive-emulator`: the simulated Delta behind the wire, as a drive
//! would be: it answers each command frame with the state at the period's end,
//! keeps its own watchdog and knows nothing of the cell (no iceoryx2).
//!
//! Cycle rules: a command for the cycle it expects is applied for one period; one
//! for a later cycle first holds the last torque over the periods it never got (a
//! drive's clock runs on); one for the cycle it answered last is a resend and gets
//! the same answer again without moving the robot (lockstep retries stay exact);
//! older ones are ignored and counted.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use deltacell_bridge::monotonic_ns;
use deltacell_config::Scenario;
use deltacell_sim::{Plant, PlantError, check_command};
use nalgebra::Vector3;

use crate::DriveError;
use crate::frame::{COMMAND_LEN, CommandFrame, StateFrame, control, status};

/// What the emulator is told on its command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EmulatorOptions {
    /// No valid frame for this long while enabled (realtime) → torque off.
    pub watchdog_ns: u64,
    /// Drop every N-th answer to a cycle's command (0: none). Fault injection.
    pub drop_every: u64,
    /// Spoil one byte of every N-th answer after its CRC (0: none). Fault injection.
    pub corrupt_every: u64,
}

impl Default for EmulatorOptions {
    fn default() -> Self {
        Self {
            watchdog_ns: 100_000_000,
            drop_every: 0,
            corrupt_every: 0,
        }
    }
}

/// What the emulator saw, printed when it stops.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EmulatorReport {
    /// Valid command frames.
    pub frames: u64,
    /// Cycles integrated.
    pub cycles: u64,
    /// Datagrams that were not valid command frames (size, CRC, version, kind).
    pub invalid: u64,
    /// Resends answered again without moving the robot.
    pub resends: u64,
    /// Commands for a cycle already passed, ignored.
    pub stale: u64,
    /// Periods held over because their command never came.
    pub held_over: u64,
    /// Answers dropped on purpose (`--drop-every`).
    pub dropped: u64,
    /// Answers spoilt on purpose (`--corrupt-every`).
    pub corrupted: u64,
    /// Watchdog trips.
    pub watchdog_trips: u64,
}

impl std::fmt::Display for EmulatorReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} frames, {} cycles, {} invalid, {} resends, {} stale, {} periods held over, {} answers dropped, {} corrupted, {} watchdog trips",
            self.frames,
            self.cycles,
            self.invalid,
            self.resends,
            self.stale,
            self.held_over,
            self.dropped,
            self.corrupted,
            self.watchdog_trips
        )
    }
}

/// Binds the drive's socket.
///
/// # Errors
/// [`DriveError::Bind`] naming the address (in use, not local, …).
pub fn bind(addr: SocketAddr) -> Result<UdpSocket, DriveError> {
    UdpSocket::bind(addr).map_err(|source| DriveError::Bind { addr, source })
}

/// The drive: the simulated robot and what it holds between frames.
struct Drive {
    scenario: Scenario,
    plant: Plant,
    enabled: bool,
    lockstep: bool,
    faults: u32,
    /// The cycle the next command is expected for (`None` before a home).
    expected: Option<u64>,
    held: Vector3<f64>,
    applied: Vector3<f64>,
    limited: bool,
    /// The last answer to a cycle's command: (the cycle it answered, the frame).
    last_answer: Option<(u64, StateFrame)>,
}

impl Drive {
    fn new(scenario: &Scenario) -> Self {
        Self {
            plant: Plant::new(scenario.robot, scenario.plant.clone()),
            scenario: scenario.clone(),
            enabled: false,
            lockstep: true,
            faults: 0,
            expected: None,
            held: Vector3::zeros(),
            applied: Vector3::zeros(),
            limited: false,
            last_answer: None,
        }
    }

    fn status(&self) -> u32 {
        let mut word = self.faults;
        if self.enabled && self.faults == 0 {
            word |= status::ENABLED;
        }
        if self.limited {
            word |= status::LIMITED;
        }
        word
    }

    fn state(&self, cycle: u64, cmd: &CommandFrame) -> StateFrame {
        let s = self.plant.state();
        StateFrame {
            status: self.status(),
            cycle,
            seq: 0,
            echo_ns: cmd.sent_ns,
            drive_ns: 0,
            iteration: s.k,
            t: s.t,
            q: s.q.into(),
            qd: s.qd.into(),
            applied: self.applied.into(),
        }
    }

    fn torque_off(&mut self, fault: u32) {
        self.faults |= fault;
        self.held = Vector3::zeros();
    }

    /// One period under `tau`; a refusal or a robot out of its workspace takes the
    /// torque off.
    fn step(&mut self, tau: &Vector3<f64>) -> bool {
        match self.plant.step(tau) {
            Ok(a) => {
                self.applied = a.torque;
                self.limited = a.limited;
                true
            }
            Err(PlantError::NonFiniteCommand(_) | PlantError::CommandOutOfLimit { .. }) => {
                self.torque_off(status::REFUSED);
                false
            }
            Err(_) => {
                self.torque_off(status::WORKSPACE);
                false
            }
        }
    }

    /// The answer to a valid command frame, and whether it answers a cycle (only
    /// those are subject to fault injection). `None`: ignored.
    fn handle(
        &mut self,
        c: &CommandFrame,
        report: &mut EmulatorReport,
    ) -> Option<(StateFrame, bool)> {
        self.lockstep = c.control & control::LOCKSTEP != 0;
        if c.control & control::PROBE != 0 {
            return Some((self.state(c.cycle, c), false));
        }
        if c.control & control::RESET != 0 {
            *self = Self {
                enabled: c.control & control::ENABLE != 0,
                lockstep: self.lockstep,
                ..Self::new(&self.scenario)
            };
            return Some((self.state(c.cycle, c), false));
        }
        if c.control & control::ENABLE == 0 {
            self.enabled = false;
            self.held = Vector3::zeros();
            return Some((self.state(c.cycle, c), false));
        }
        if self.faults != 0 || !self.enabled {
            return Some((self.state(c.cycle, c), false));
        }
        if c.control & control::HOME != 0 {
            let first = self.scenario.references.as_slice()[0];
            self.plant.begin_iteration(c.iteration, first.q, first.qd);
            self.expected = Some(c.cycle);
            self.applied = Vector3::zeros();
            self.limited = false;
            self.last_answer = None;
            return Some((self.state(c.cycle, c), false));
        }
        let expected = self.expected?;
        if let Some((cycle, answer)) = self.last_answer
            && c.cycle + 1 == cycle
        {
            report.resends += 1;
            return Some((answer, true));
        }
        if c.cycle < expected {
            report.stale += 1;
            return None;
        }
        // Periods whose command never came: the drive held the last torque.
        for _ in expected..c.cycle {
            let held = self.held;
            report.held_over += 1;
            if !self.step(&held) {
                return Some((self.state(c.cycle, c), true));
            }
        }
        let tau = Vector3::from(c.torque);
        if check_command(&tau, self.scenario.plant.command_limit).is_err() {
            self.torque_off(status::REFUSED);
            return Some((self.state(c.cycle, c), true));
        }
        if !self.step(&tau) {
            return Some((self.state(c.cycle, c), true));
        }
        self.held = tau;
        report.cycles += 1;
        self.expected = Some(c.cycle + 1);
        let answer = self.state(c.cycle + 1, c);
        self.last_answer = Some((c.cycle + 1, answer));
        Some((answer, true))
    }
}

/// Serves frames on `socket` until `stop` is set; returns what it saw.
///
/// # Errors
/// The socket failed.
pub fn serve(
    socket: &UdpSocket,
    scenario: &Scenario,
    opts: EmulatorOptions,
    stop: &AtomicBool,
) -> std::io::Result<EmulatorReport> {
    // The watchdog is looked at at least this often (a socket timeout counts in
    // jiffies: 4 ms at HZ = 250).
    socket.set_read_timeout(Some(Duration::from_millis(5)))?;
    let mut drive = Drive::new(scenario);
    let mut report = EmulatorReport::default();
    let mut buf = [0u8; COMMAND_LEN + 1];
    let mut last_valid = monotonic_ns();
    let mut seq = 0u64;
    let mut answers = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let got = socket.recv_from(&mut buf);
        let now = monotonic_ns();
        let frame = match got {
            Ok((n, from)) => match CommandFrame::decode(&buf[..n]) {
                Ok(c) => Some((c, from)),
                Err(_) => {
                    report.invalid += 1;
                    None
                }
            },
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                        | std::io::ErrorKind::ConnectionRefused
                ) =>
            {
                None
            }
            Err(e) => return Err(e),
        };
        // The watchdog: a valid frame must come in time while torque is on and
        // the drive runs on its own clock.
        let armed = drive.enabled && !drive.lockstep && drive.faults == 0;
        let silent = now.saturating_sub(last_valid);
        if armed && silent > opts.watchdog_ns {
            drive.torque_off(status::WATCHDOG);
            report.watchdog_trips += 1;
            eprintln!(
                "drive-emulator: watchdog: no valid frame for {:.1} ms (limit {:.1} ms): torque off",
                silent as f64 * 1e-6,
                opts.watchdog_ns as f64 * 1e-6
            );
        }
        let Some((c, from)) = frame else { continue };
        last_valid = now;
        report.frames += 1;
        let Some((mut answer, of_cycle)) = drive.handle(&c, &mut report) else {
            continue;
        };
        seq += 1;
        answer.seq = seq;
        answer.drive_ns = monotonic_ns();
        let mut bytes = answer.encode();
        if of_cycle {
            answers += 1;
            if opts.drop_every > 0 && answers.is_multiple_of(opts.drop_every) {
                report.dropped += 1;
                continue;
            }
            if opts.corrupt_every > 0 && answers.is_multiple_of(opts.corrupt_every) {
                // A flipped bit in q₁: only the CRC can tell.
                bytes[60] ^= 0x10;
                report.corrupted += 1;
            }
        }
        // A bridge that went away is not the drive's fault.
        let _ = socket.send_to(&bytes, from);
    }
    Ok(report)
}
