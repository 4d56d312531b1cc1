//! The plant side of the cell as a library: a bridge to a robot is a [`Device`]
//! and a `main` that hands it to [`serve`].
//!
//! The library owns everything the plant contract requires: the cell's clock
//! (lockstep, or realtime on t0 + n·h with sleep / sleep-then-spin), the wait for
//! each cycle's command with its deadline, the command check (finite, within
//! `[plant] command_limit`), the held command on a miss, the lateness bookkeeping
//! (overruns, command misses, device losses, watchdog) and their safe stops, the
//! `plant/state` and `plant/applied` samples, heartbeats, `Control` and the
//! refusal of a period the device cannot keep. The device only moves the robot.
//!
//! The simulated Delta and the ideal robot are its two in-process devices
//! ([`SimDevice`], [`IdealDevice`]); `deltacell bridge-udp` is a device behind a
//! UDP wire (`deltacell-udp-drive`).
//!
//! A bridge (see `examples/minimal_bridge.rs` for a whole one):
//!
//! ```no_run
//! use clap::Parser;
//! use deltacell_bridge::{PlantArgs, SimDevice, serve};
//!
//! #[derive(Parser)]
//! struct Args {
//!     #[command(flatten)]
//!     plant: PlantArgs,
//! }
//!
//! fn main() -> std::process::ExitCode {
//!     let args = Args::parse();
//!     // Open the real drive here; the simulated Delta stands in for it.
//!     serve("my-bridge", &args.plant, |scenario| Ok(SimDevice::of(scenario)))
//! }
//! ```

mod device;
mod devices;
mod plant_loop;
mod serve;

pub use deltacell_runtime::monotonic_ns;
pub use device::{CycleCost, Device, DeviceFault, DriveFault, Exchange, Joints, LinkCounters};
pub use devices::{IdealDevice, ModelDevice, SimDevice};
pub use plant_loop::run;
pub use serve::{OpenError, PlantArgs, ServeError, run_plant, serve};
