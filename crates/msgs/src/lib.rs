//! The wire of the cell: fixed-size `#[repr(C)]` samples sent zero-copy over
//! iceoryx2, the service names (which carry the cell name), the iceoryx2 prefix of a
//! cell, and the QoS of every service, defined once here so that every process, and
//! any replacement plant, opens them identically.
//!
//! Every sample carries a [`Stamp`]: its cycle number, iteration, sample index and a
//! CLOCK_MONOTONIC timestamp, so a receiver can detect a lost, late or repeated
//! sample and measure latency.

mod error;
mod names;
mod samples;

#[doc(hidden)]
pub use error::__private;
pub use error::{AccessError, CellError};
pub use names::{Cell, Qos, SampleTopic, Topic, topic};
pub use samples::{
    Applied, Blame, ChangeKind, Command, Control, ControlKind, DETAIL_LEN, LinkEvents, Mode,
    Parameters, PlantState, Role, RoleState, SETTINGS_LEN, SKIPPED_DEVICE, SKIPPED_FIRST,
    SKIPPED_MORE, Setpoint, Stamp, Status, StopCause, StopKind,
};
