//! A plant process's `main` in one call: flags, scenario, device, loop.

use std::path::PathBuf;
use std::process::ExitCode;

use deltacell_config::{ConfigError, Scenario};
use deltacell_msgs::Role;
use deltacell_runtime::RoleError;
use deltacell_runtime::context::RoleContext;
use thiserror::Error;

use crate::device::Device;

/// The flags the supervisor gives every plant: flatten them into a bridge's own
/// clap arguments (`#[command(flatten)]`).
#[derive(Debug, Clone, clap::Args)]
pub struct PlantArgs {
    /// Scenario file (TOML): every process of a cell reads the same one.
    #[arg(long)]
    pub config: PathBuf,
    /// Cell name [default: `[cell] name` of the config].
    #[arg(long)]
    pub cell: Option<String>,
    /// Set KEY to VALUE over the config (repeatable): a dotted key of the file,
    /// e.g. trajectory.leg_duration_s=0.6 or controller.pid.kp=12, validated as
    /// the file is (docs/configuration.md).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<deltacell_config::Setting>,
}

/// Why a device could not be opened: the device's own error, whatever its type
/// (a drive library has its own; a message will do), as it describes itself.
/// Any error converts into it, so a bridge's `open` can use `?`.
#[derive(Debug)]
pub struct OpenError(Box<dyn std::error::Error + Send + Sync>);

impl<E: Into<Box<dyn std::error::Error + Send + Sync>>> From<E> for OpenError {
    fn from(e: E) -> Self {
        Self(e.into())
    }
}

/// The error and its causes, `error: cause: cause` (a typed drive error names what
/// failed; its source, the OS's reason).
impl std::fmt::Display for OpenError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)?;
        let mut cause = self.0.source();
        while let Some(c) = cause {
            write!(f, ": {c}")?;
            cause = c.source();
        }
        Ok(())
    }
}

impl OpenError {
    /// The device's error.
    #[must_use]
    pub fn cause(&self) -> &(dyn std::error::Error + Send + Sync + 'static) {
        &*self.0
    }
}

/// Why a plant process ended badly.
#[derive(Debug, Error)]
pub enum ServeError {
    /// The scenario file is unusable: nothing started (exit 2).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The device could not be opened (unreachable, refused): exit 2.
    #[error("{0}")]
    Open(OpenError),
    /// The cell's wire or the run failed (exit 1).
    #[error("plant: {0}")]
    Run(RoleError),
}

impl ServeError {
    /// The process exit code: 2 for bad input or an unopenable device, 1 for a
    /// failed run.
    #[must_use]
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Config(_) | Self::Open(_) => 2,
            Self::Run(_) => 1,
        }
    }
}

/// Loads the scenario, opens the device with `open`, joins the cell as its plant
/// and runs every run of the session until shutdown.
///
/// # Errors
/// [`ServeError`].
pub fn run_plant<D: Device>(
    args: &PlantArgs,
    open: impl FnOnce(&Scenario) -> Result<D, OpenError>,
) -> Result<(), ServeError> {
    let mut scenario = Scenario::load_with(&args.config, &args.set)?;
    if let Some(c) = &args.cell {
        scenario.name.clone_from(c);
    }
    let mut device = open(&scenario).map_err(ServeError::Open)?;
    let ctx = RoleContext::new(scenario.runtime_spec(), Role::Plant).map_err(ServeError::Run)?;
    crate::run(ctx, &scenario, &mut device).map_err(ServeError::Run)
}

/// [`run_plant`] as a whole `main`: errors are one line on stderr prefixed with
/// `program`, and the exit code.
pub fn serve<D: Device>(
    program: &str,
    args: &PlantArgs,
    open: impl FnOnce(&Scenario) -> Result<D, OpenError>,
) -> ExitCode {
    match run_plant(args, open) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{program}: error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
