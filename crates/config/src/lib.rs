//! The scenario file of a cell run (`configs/*.toml`): serde structs that refuse
//! unknown keys, defaults from the paper and `delta-model.md`, and a validation that
//! checks every range and the reachability of the path, then hands out the library
//! objects a run needs.
//!
//! Every error is one line naming the file and the key, with the expected range:
//! a bad config never reaches a running cell.
//!
//! ```
//! let s = deltacell_config::Scenario::from_toml_str(
//!     std::path::Path::new("mini.toml"),
//!     "[[controller]]\nname = \"mbilc\"\nkind = \"mbilc\"\n",
//! ).unwrap();
//! assert_eq!(s.name, "mini");
//! assert_eq!(s.references.len(), 800);
//! ```

mod file;
mod live;
mod overlay;
mod raw;
mod scenario;

pub use file::{ConfigFileError, read_table};
pub use live::{LIVE_KEYS, LiveError, RevisionError, live_key};
pub use overlay::{Setting, SettingError, apply_settings};

/// What the runtime is told, as this crate builds it from `[timing]` and
/// `[process.<role>]` (the types are the runtime's: it takes them, not a scenario).
pub use deltacell_runtime::{
    KeepAwake, LoggerLagPolicy, OverrunPolicy, ProcessSpec, RuntimeSpec, TimingSpec, WaitStrategy,
};
pub use scenario::{
    AuxiliarySpec, ConfigError, ControllerGains, ControllerSpec, DEFAULT_LEASE_MS, DEFAULT_SITE,
    FleetSpec, MAX_IPC_DIR_LEN, MAX_ITERATIONS, MAX_SETPOINT_LEAD, ModelErrorScope, Resume,
    ResumeError, Scenario, is_tcp_endpoint,
};
