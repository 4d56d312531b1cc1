//! A reference hardware bridge over a real wire: the cell's plant talks UDP to a
//! drive, one fixed-size CRC-checked frame each way per cycle ([`frame`]).
//!
//! - [`UdpDrive`]: the bridge's side, a [`deltacell_bridge::Device`]
//!   (`deltacell bridge-udp --drive ADDR`);
//! - [`emulator::serve`]: the drive's side, the simulated Delta behind the wire
//!   (`deltacell drive-emulator --listen ADDR`), a process the cell knows nothing
//!   about.
//!
//! The same bridge would drive a real robot whose interface speaks this frame;
//! one that speaks another (FCI, EGM, RSI, EtherCAT process data) changes the
//! frame and keeps the rest.

mod bridge;
pub mod emulator;
mod error;
pub mod frame;

pub use bridge::{LinkLimits, UdpDrive};
pub use emulator::{EmulatorOptions, EmulatorReport};
pub use error::DriveError;
pub use frame::{CommandFrame, FrameError, StateFrame};
