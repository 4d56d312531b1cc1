//! `deltacell plant|controller|trajectory|logger`: one process role each, a thin
//! shell around `deltacell_runtime`.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use deltacell_bridge::{Device, IdealDevice, ServeError, SimDevice};
use deltacell_config::Scenario;
use deltacell_msgs::Role;
use deltacell_roles::controller_role::Fault;
use deltacell_roles::logger_role::LoggerError;
use deltacell_runtime::RoleError;
use deltacell_runtime::context::RoleContext;

use crate::{Failure, default_out_dir};

/// Flags every role takes.
#[derive(Debug, Args)]
pub(crate) struct RoleArgs {
    /// Scenario file (TOML): every process of a cell reads the same one.
    #[arg(long)]
    config: PathBuf,
    /// Cell name [default: `[cell] name` of the config].
    #[arg(long)]
    cell: Option<String>,
    /// Set KEY to VALUE over the config (repeatable): a dotted key of the file,
    /// e.g. trajectory.leg_duration_s=0.6 or controller.pid.kp=12, validated as
    /// the file is (docs/configuration.md).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<deltacell_config::Setting>,
}

/// Flags of `deltacell plant`.
#[derive(Debug, Args)]
pub(crate) struct PlantRoleArgs {
    #[command(flatten)]
    plant: deltacell_bridge::PlantArgs,
    /// Which robot: the simulated Delta, or an ideal robot that tracks its reference
    /// exactly (a stand-in that proves the cell runs with another plant).
    #[arg(long, value_enum, default_value_t = PlantFlavour::Sim)]
    flavour: PlantFlavour,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum PlantFlavour {
    Sim,
    Ideal,
}

/// Flags of `deltacell controller`.
#[derive(Debug, Args)]
pub(crate) struct ControllerArgs {
    #[command(flatten)]
    role: RoleArgs,
    /// Fault injection for tests of the plant contract: `nan@CYCLE` or `overlimit@CYCLE`.
    #[arg(long, value_parser = parse_fault)]
    inject: Option<FaultArg>,
}

#[derive(Debug, Clone, Copy)]
pub(crate) struct FaultArg(Fault);

fn parse_fault(s: &str) -> Result<FaultArg, String> {
    let (kind, cycle) = s
        .split_once('@')
        .ok_or("expected nan@CYCLE or overlimit@CYCLE")?;
    let cycle: u64 = cycle.parse().map_err(|e| format!("cycle: {e}"))?;
    match kind {
        "nan" => Ok(FaultArg(Fault::NanAt(cycle))),
        "overlimit" => Ok(FaultArg(Fault::OverLimitAt(cycle))),
        _ => Err("expected nan@CYCLE or overlimit@CYCLE".into()),
    }
}

/// Flags of `deltacell logger`.
#[derive(Debug, Args)]
pub(crate) struct LoggerArgs {
    #[command(flatten)]
    role: RoleArgs,
    /// Output folder [default: runs/<cell name>/].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Serve the cell's topics live over the Foxglove WebSocket protocol on ADDR
    /// (e.g. 127.0.0.1:8765); an address that cannot be listened on is exit 2.
    #[arg(long, value_name = "ADDR")]
    live: Option<std::net::SocketAddr>,
}

/// The role's scenario (`--config`, `--set`, `--cell`) and its context, opened
/// on the runtime's part of it.
fn context(args: &RoleArgs, role: Role) -> Result<(RoleContext, Scenario), Failure> {
    let mut scenario = Scenario::load_with(&args.config, &args.set)?;
    if let Some(c) = &args.cell {
        scenario.name.clone_from(c);
    }
    check_access(&scenario)?;
    let ctx =
        RoleContext::new(scenario.runtime_spec(), role).map_err(|e| role_failure(role, &e))?;
    Ok((ctx, scenario))
}

/// The cell's place from `[cell] ipc_dir` of the config (every process of the cell
/// reads the same file), checked before the role joins: a place this user may
/// not use is bad input (exit 2), with the line `deltacell run` gives.
fn check_access(scenario: &Scenario) -> Result<(), Failure> {
    scenario
        .cell()
        .check_access()
        .map_err(|e| Failure::Input(e.to_string()))
}

/// A role's setup or run error: a place the user may not use is bad input (exit
/// 2), the rest a failed run (exit 1).
fn role_failure(role: Role, e: &RoleError) -> Failure {
    match e.access() {
        Some(a) => Failure::Input(a.to_string()),
        None => Failure::Run(anyhow::anyhow!("{}: {e}", role.name())),
    }
}

fn finish(role: Role, r: Result<(), deltacell_runtime::RoleError>) -> Result<(), Failure> {
    r.map_err(|e| role_failure(role, &e))
}

pub(crate) fn plant(a: &PlantRoleArgs) -> Result<(), Failure> {
    match a.flavour {
        PlantFlavour::Sim => serve_plant(&a.plant, |s| Ok(SimDevice::of(s))),
        PlantFlavour::Ideal => serve_plant(&a.plant, |s| Ok(IdealDevice::of(s))),
    }
}

/// A plant process with the device `open` gives: bad input or a device that
/// cannot be opened exit 2, a failed run 1.
pub(crate) fn serve_plant<D: Device>(
    args: &deltacell_bridge::PlantArgs,
    open: impl FnOnce(&Scenario) -> Result<D, deltacell_bridge::OpenError>,
) -> Result<(), Failure> {
    // The plant loads the config itself; its place is checked here first.
    let mut scenario = Scenario::load_with(&args.config, &args.set)?;
    if let Some(c) = &args.cell {
        scenario.name.clone_from(c);
    }
    check_access(&scenario)?;
    deltacell_bridge::run_plant(args, open).map_err(|e| match e {
        ServeError::Run(r) => match r.access() {
            Some(a) => Failure::Input(a.to_string()),
            None => Failure::Run(anyhow::anyhow!("{}", ServeError::Run(r))),
        },
        ServeError::Config(_) | ServeError::Open(_) => Failure::Input(e.to_string()),
    })
}

pub(crate) fn controller(a: &ControllerArgs) -> Result<(), Failure> {
    let (ctx, scenario) = context(&a.role, Role::Controller)?;
    let fault = a.inject.map_or(Fault::None, |f| f.0);
    finish(
        Role::Controller,
        deltacell_roles::controller_role::run(ctx, &scenario, fault),
    )
}

pub(crate) fn trajectory(a: &RoleArgs) -> Result<(), Failure> {
    let (ctx, scenario) = context(a, Role::Trajectory)?;
    finish(
        Role::Trajectory,
        deltacell_roles::trajectory_role::run(ctx, &scenario),
    )
}

pub(crate) fn logger(a: &LoggerArgs) -> Result<(), Failure> {
    let (ctx, scenario) = context(&a.role, Role::Logger)?;
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| default_out_dir(&scenario.name));
    match deltacell_roles::logger_role::run(ctx, scenario, out, a.live) {
        Ok(()) => Ok(()),
        // A live address that cannot be listened on is bad input (exit 2), one line.
        Err(LoggerError::Live(l)) => Err(Failure::Input(format!("{}: {l}", Role::Logger.name()))),
        Err(LoggerError::Role(e)) => Err(role_failure(Role::Logger, &e)),
        Err(e) => Err(Failure::Run(anyhow::anyhow!(
            "{}: {e}",
            Role::Logger.name()
        ))),
    }
}
