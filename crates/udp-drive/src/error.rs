//! Why a side of the wire could not be opened, named for what failed. (Once
//! open, the bridge's faults are [`DeviceFault`]s of the cell's plant loop.)
//!
//! A variant's message says what failed; the cause is its `source`, not repeated
//! in the message (print with `{:#}`).

use std::io;
use std::net::SocketAddr;

use deltacell_bridge::DeviceFault;
use thiserror::Error;

/// The bridge's link to the drive ([`UdpDrive::open`](crate::UdpDrive::open)) or
/// the drive emulator's socket ([`emulator::bind`](crate::emulator::bind)) could
/// not be opened: bad input for the process (exit 2), nothing ran.
#[derive(Debug, Error)]
pub enum DriveError {
    /// The bridge's socket to the drive cannot be bound, connected or made
    /// non-blocking.
    #[error("--drive {addr}: cannot open a socket to it")]
    Socket {
        /// The drive's address.
        addr: SocketAddr,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// No drive answered a probe within the connect timeout.
    #[error(
        "--drive {addr}: no drive answers within {:.1} s (is `deltacell drive-emulator --listen {addr}` running?)",
        *timeout_ns as f64 * 1e-9
    )]
    NoAnswer {
        /// The drive's address.
        addr: SocketAddr,
        /// How long it was looked for (ns).
        timeout_ns: u64,
    },
    /// The drive answered, then failed one of the probes that time the link.
    #[error("--drive {addr}: timing the link")]
    Probe {
        /// The drive's address.
        addr: SocketAddr,
        /// What the probe met.
        #[source]
        source: DeviceFault,
    },
    /// The drive emulator cannot listen on its address (in use, not local, …).
    #[error("--listen {addr}: cannot listen there")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// Why.
        #[source]
        source: io::Error,
    },
}
