//! The wire format: one fixed-size, little-endian datagram each way per cycle,
//! closed by a CRC-32 (IEEE 802.3, the Ethernet polynomial) over every byte
//! before it.
//!
//! Command frame, bridge → drive, [`COMMAND_LEN`] = 72 bytes:
//!
//! | offset | type | field |
//! |---:|---|---|
//! | 0 | u16 | version ([`VERSION`]) |
//! | 2 | u16 | kind ([`KIND_COMMAND`]) |
//! | 4 | u32 | control word ([`control`]) |
//! | 8 | u64 | cycle the torque is for |
//! | 16 | u64 | sequence (the bridge's frame counter) |
//! | 24 | u64 | sent at (bridge's CLOCK_MONOTONIC, ns) |
//! | 32 | u32 | iteration k |
//! | 36 | u32 | reserved, 0 |
//! | 40 | 3 × f64 | torque τ₁ τ₂ τ₃ (N·m) |
//! | 64 | u32 | reserved, 0 |
//! | 68 | u32 | CRC-32 of bytes 0..68 |
//!
//! State frame, drive → bridge, [`STATE_LEN`] = 136 bytes:
//!
//! | offset | type | field |
//! |---:|---|---|
//! | 0 | u16 | version |
//! | 2 | u16 | kind ([`KIND_STATE`]) |
//! | 4 | u32 | status word ([`status`]) |
//! | 8 | u64 | cycle whose start this state is |
//! | 16 | u64 | sequence (the drive's frame counter) |
//! | 24 | u64 | echo of the command's "sent at" (ns) |
//! | 32 | u64 | sent at (drive's clock, ns) |
//! | 40 | u32 | iteration k |
//! | 44 | u32 | reserved, 0 |
//! | 48 | f64 | t, time into the iteration (s) |
//! | 56 | 3 × f64 | q (rad) |
//! | 80 | 3 × f64 | q̇ (rad/s) |
//! | 104 | 3 × f64 | torque applied over the last period (N·m) |
//! | 128 | u32 | reserved, 0 |
//! | 132 | u32 | CRC-32 of bytes 0..132 |

use thiserror::Error;

/// Protocol version in every frame.
pub const VERSION: u16 = 1;
/// Kind of a command frame.
pub const KIND_COMMAND: u16 = 1;
/// Kind of a state frame.
pub const KIND_STATE: u16 = 2;
/// Bytes of a command frame.
pub const COMMAND_LEN: usize = 72;
/// Bytes of a state frame.
pub const STATE_LEN: usize = 136;

/// Bits of the command frame's control word.
pub mod control {
    /// Torque enabled; cleared: torque off, brakes on.
    pub const ENABLE: u32 = 1;
    /// Move to the start of the iteration in the frame (the reply is the state there).
    pub const HOME: u32 = 1 << 1;
    /// The cell paces the drive (lockstep): time stands still between frames, the
    /// drive's watchdog is off.
    pub const LOCKSTEP: u32 = 1 << 2;
    /// Only asks for the drive's state (connecting, timing the link).
    pub const PROBE: u32 = 1 << 3;
    /// Power cycle: a fresh robot, faults cleared (the start of a run).
    pub const RESET: u32 = 1 << 4;
}

/// Bits of the state frame's status word.
pub mod status {
    /// Torque is enabled.
    pub const ENABLED: u32 = 1;
    /// The drive's watchdog tripped: torque off until a reset.
    pub const WATCHDOG: u32 = 1 << 1;
    /// A torque was refused (non-finite or beyond the command limit): torque off.
    pub const REFUSED: u32 = 1 << 2;
    /// The robot left its workspace: torque off.
    pub const WORKSPACE: u32 = 1 << 3;
    /// The applied torque was clipped at the torque limit.
    pub const LIMITED: u32 = 1 << 4;
    /// Every fault bit.
    pub const FAULTS: u32 = WATCHDOG | REFUSED | WORKSPACE;
}

/// Why a datagram is not a frame. `Copy`: decoded inside the cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum FrameError {
    /// Not the size of the expected frame.
    #[error("frame of {got} bytes, expected {want}")]
    Size {
        /// Bytes received.
        got: usize,
        /// Bytes of the frame kind expected.
        want: usize,
    },
    /// The CRC-32 does not match the bytes.
    #[error("CRC-32 mismatch")]
    Crc,
    /// Another protocol version.
    #[error("protocol version {0}, expected {VERSION}")]
    Version(u16),
    /// Another frame kind.
    #[error("frame kind {0}")]
    Kind(u16),
}

/// Bridge → drive: the torque for one cycle, or a control request.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CommandFrame {
    /// [`control`] bits.
    pub control: u32,
    /// The cycle the torque is for (HOME: the cycle that starts the iteration).
    pub cycle: u64,
    /// The bridge's frame counter.
    pub seq: u64,
    /// Bridge's clock at sending (ns).
    pub sent_ns: u64,
    /// Iteration k.
    pub iteration: u32,
    /// Torque (N·m).
    pub torque: [f64; 3],
}

/// Drive → bridge: the state at the start of a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StateFrame {
    /// [`status`] bits.
    pub status: u32,
    /// The cycle whose start this state is.
    pub cycle: u64,
    /// The drive's frame counter.
    pub seq: u64,
    /// The answered command's `sent_ns`.
    pub echo_ns: u64,
    /// Drive's clock at sending (ns).
    pub drive_ns: u64,
    /// Iteration k.
    pub iteration: u32,
    /// Time into the iteration (s).
    pub t: f64,
    /// Joint angles (rad).
    pub q: [f64; 3],
    /// Joint velocities (rad/s).
    pub qd: [f64; 3],
    /// Torque applied over the last period (N·m).
    pub applied: [f64; 3],
}

fn put_u16(b: &mut [u8], at: usize, v: u16) {
    b[at..at + 2].copy_from_slice(&v.to_le_bytes());
}
fn put_u32(b: &mut [u8], at: usize, v: u32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}
fn put_u64(b: &mut [u8], at: usize, v: u64) {
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
}
fn put_f64s(b: &mut [u8], at: usize, v: &[f64; 3]) {
    for (j, x) in v.iter().enumerate() {
        b[at + 8 * j..at + 8 * j + 8].copy_from_slice(&x.to_le_bytes());
    }
}
fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}
fn u32_at(b: &[u8], at: usize) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[at..at + 4]);
    u32::from_le_bytes(a)
}
fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}
fn f64s_at(b: &[u8], at: usize) -> [f64; 3] {
    let mut v = [0.0; 3];
    for (j, x) in v.iter_mut().enumerate() {
        *x = f64::from_bits(u64_at(b, at + 8 * j));
    }
    v
}

/// Seals a frame: writes the CRC-32 of everything before its last four bytes
/// into them (`encode` does; a test that forges a frame needs it too).
pub fn seal(b: &mut [u8]) {
    let n = b.len() - 4;
    let crc = crc32fast::hash(&b[..n]);
    put_u32(b, n, crc);
}

/// Checks size, CRC, version and kind, in that order.
fn open(b: &[u8], want: usize, kind: u16) -> Result<(), FrameError> {
    if b.len() != want {
        return Err(FrameError::Size { got: b.len(), want });
    }
    let n = want - 4;
    if crc32fast::hash(&b[..n]) != u32_at(b, n) {
        return Err(FrameError::Crc);
    }
    match (u16_at(b, 0), u16_at(b, 2)) {
        (VERSION, k) if k == kind => Ok(()),
        (VERSION, k) => Err(FrameError::Kind(k)),
        (v, _) => Err(FrameError::Version(v)),
    }
}

impl CommandFrame {
    /// The frame's bytes.
    #[must_use]
    pub fn encode(&self) -> [u8; COMMAND_LEN] {
        let mut b = [0u8; COMMAND_LEN];
        put_u16(&mut b, 0, VERSION);
        put_u16(&mut b, 2, KIND_COMMAND);
        put_u32(&mut b, 4, self.control);
        put_u64(&mut b, 8, self.cycle);
        put_u64(&mut b, 16, self.seq);
        put_u64(&mut b, 24, self.sent_ns);
        put_u32(&mut b, 32, self.iteration);
        put_f64s(&mut b, 40, &self.torque);
        seal(&mut b);
        b
    }

    /// Reads a command frame.
    ///
    /// # Errors
    /// [`FrameError`] for a datagram that is not a valid command frame.
    pub fn decode(b: &[u8]) -> Result<Self, FrameError> {
        open(b, COMMAND_LEN, KIND_COMMAND)?;
        Ok(Self {
            control: u32_at(b, 4),
            cycle: u64_at(b, 8),
            seq: u64_at(b, 16),
            sent_ns: u64_at(b, 24),
            iteration: u32_at(b, 32),
            torque: f64s_at(b, 40),
        })
    }
}

impl StateFrame {
    /// The frame's bytes.
    #[must_use]
    pub fn encode(&self) -> [u8; STATE_LEN] {
        let mut b = [0u8; STATE_LEN];
        put_u16(&mut b, 0, VERSION);
        put_u16(&mut b, 2, KIND_STATE);
        put_u32(&mut b, 4, self.status);
        put_u64(&mut b, 8, self.cycle);
        put_u64(&mut b, 16, self.seq);
        put_u64(&mut b, 24, self.echo_ns);
        put_u64(&mut b, 32, self.drive_ns);
        put_u32(&mut b, 40, self.iteration);
        put_u64(&mut b, 48, self.t.to_bits());
        put_f64s(&mut b, 56, &self.q);
        put_f64s(&mut b, 80, &self.qd);
        put_f64s(&mut b, 104, &self.applied);
        seal(&mut b);
        b
    }

    /// Reads a state frame.
    ///
    /// # Errors
    /// [`FrameError`] for a datagram that is not a valid state frame.
    pub fn decode(b: &[u8]) -> Result<Self, FrameError> {
        open(b, STATE_LEN, KIND_STATE)?;
        Ok(Self {
            status: u32_at(b, 4),
            cycle: u64_at(b, 8),
            seq: u64_at(b, 16),
            echo_ns: u64_at(b, 24),
            drive_ns: u64_at(b, 32),
            iteration: u32_at(b, 40),
            t: f64::from_bits(u64_at(b, 48)),
            q: f64s_at(b, 56),
            qd: f64s_at(b, 80),
            applied: f64s_at(b, 104),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> StateFrame {
        StateFrame {
            status: status::ENABLED | status::LIMITED,
            cycle: 0x0102_0304_0506_0708,
            seq: 42,
            echo_ns: 123_456_789,
            drive_ns: 987_654_321,
            iteration: 7,
            t: 0.123,
            q: [-0.5, 0.25, f64::MIN_POSITIVE],
            qd: [1e-300, -0.0, 3.5],
            applied: [12.0, -13.5, 0.0],
        }
    }

    #[test]
    fn frames_round_trip_bit_for_bit() {
        let c = CommandFrame {
            control: control::ENABLE | control::LOCKSTEP,
            cycle: u64::MAX - 1,
            seq: 9,
            sent_ns: 1,
            iteration: 90,
            torque: [1.0 / 3.0, -2.5e-17, 30.0],
        };
        assert_eq!(CommandFrame::decode(&c.encode()), Ok(c));
        let s = state();
        let back = StateFrame::decode(&s.encode()).unwrap();
        assert_eq!(back, s);
        // -0.0 == 0.0 for PartialEq: compare the bits too.
        assert_eq!(back.qd[1].to_bits(), s.qd[1].to_bits());
    }

    #[test]
    fn the_layout_is_the_documented_one() {
        let b = state().encode();
        assert_eq!(b.len(), STATE_LEN);
        assert_eq!(u16::from_le_bytes([b[0], b[1]]), VERSION);
        assert_eq!(u16::from_le_bytes([b[2], b[3]]), KIND_STATE);
        assert_eq!(b[8], 0x08, "little-endian cycle at offset 8");
        assert_eq!(f64::from_le_bytes(b[56..64].try_into().unwrap()), -0.5);
        assert_eq!(f64::from_le_bytes(b[104..112].try_into().unwrap()), 12.0);
        let crc = u32::from_le_bytes(b[132..136].try_into().unwrap());
        assert_eq!(crc, crc32fast::hash(&b[..132]));
        // The CRC-32 (IEEE) check value of "123456789".
        assert_eq!(crc32fast::hash(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn every_single_bit_flip_is_caught() {
        let b = state().encode();
        for bit in 0..STATE_LEN * 8 {
            let mut c = b;
            c[bit / 8] ^= 1 << (bit % 8);
            assert!(StateFrame::decode(&c).is_err(), "bit {bit}");
        }
    }

    #[test]
    fn size_version_and_kind_are_told_apart() {
        let b = state().encode();
        assert_eq!(
            StateFrame::decode(&b[..100]),
            Err(FrameError::Size {
                got: 100,
                want: STATE_LEN
            })
        );
        let mut v = b;
        v[0] = 2;
        seal(&mut v);
        assert_eq!(StateFrame::decode(&v), Err(FrameError::Version(2)));
        let c = CommandFrame::default().encode();
        assert!(matches!(
            StateFrame::decode(&c),
            Err(FrameError::Size { .. })
        ));
        let mut k = b;
        k[2] = 9;
        seal(&mut k);
        assert_eq!(StateFrame::decode(&k), Err(FrameError::Kind(9)));
    }
}
