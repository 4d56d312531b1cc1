//! The ground floor of what a running cell reports about itself, shared by the
//! supervisor that writes it and everything that reads it (report, bench, chaos,
//! soak, the fleet): the session's events ([`Progress`], [`EventLine`], the root
//! cause of a fault as data), the latency [`Quantiles`] and the OS [`Granted`]
//! values. Plain data with serde, nothing else: any layer can stand on it.

mod events;
mod grants;
mod quantiles;

pub use events::{Cause, CauseKind, EventLine, Progress};
pub use grants::{Grant, Granted};
pub use quantiles::Quantiles;
