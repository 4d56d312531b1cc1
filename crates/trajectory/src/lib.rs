//! The reference the cell tracks: a pick-and-place path in task space built from the
//! quintic of the paper's eq. (37), sampled once at the control period into joint
//! references q_d, q̇_d, q̈_d through the IGM and the Jacobian.
//!
//! Sampling happens when the table is built (it allocates and may fail: unreachable
//! or near-singular path); reading a sample in the cycle is an index.
//!
//! ```
//! use deltacell_model::{Delta, DeltaParams};
//! use deltacell_trajectory::{PickPlacePath, ReferenceTable, Transit};
//! use nalgebra::Vector3;
//!
//! let robot = Delta::new(DeltaParams::default());
//! let path = PickPlacePath {
//!     start: Vector3::new(-0.15, 0.0, -0.37),
//!     end: Vector3::new(0.15, 0.0, -0.37),
//!     transit_height: 0.04,
//!     out_duration: 0.4,
//!     back_duration: 0.4,
//!     transit: Transit::Halves,
//! };
//! let table = ReferenceTable::sample(&robot, &path, 1e-3, 100.0).unwrap();
//! assert_eq!(table.len(), 800);
//! ```

mod path;
mod quintic;
mod table;

pub use path::{PickPlacePath, Transit, Waypoint};
pub use quintic::Quintic;
pub use table::{PathError, Reference, ReferenceTable};
