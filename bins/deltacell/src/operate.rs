//! `deltacell set|switch|hold|resume CELL …`: an operator's change to a running
//! cell of this user, through its supervisor's control endpoint
//! (crates/operate). The answer is one line: what takes effect at which
//! iteration (exit 0), or why nothing changed (exit 2).

use std::path::PathBuf;

use clap::Args;
use deltacell_msgs::Cell;
use deltacell_operate::Request;

use crate::{Failure, print_out};

/// Which cell: its name, and its place if the config sets `[cell] ipc_dir`.
#[derive(Debug, Args)]
pub(crate) struct CellArg {
    /// The cell's name (`[cell] name` of its config, as `deltacell run` prints it).
    cell: String,
    /// The cell's `[cell] ipc_dir`, if its config sets one.
    #[arg(long, value_name = "DIR")]
    ipc_dir: Option<PathBuf>,
}

/// Flags of `deltacell set`.
#[derive(Debug, Args)]
pub(crate) struct SetArgs {
    #[command(flatten)]
    cell: CellArg,
    /// KEY=VALUE: a key a running cell may change (a controller's gains, μ,
    /// sat_width, robust, the disturbance, the payload, output.trace_iterations),
    /// validated as `--set` is.
    #[arg(value_name = "KEY=VALUE", required = true)]
    settings: Vec<String>,
    /// Set a model-based ILC's gains even where (10) or (12)–(15) fail.
    #[arg(long)]
    unchecked: bool,
}

/// Flags of `deltacell switch`.
#[derive(Debug, Args)]
pub(crate) struct SwitchArgs {
    #[command(flatten)]
    cell: CellArg,
    /// The `[[controller]]` (its name) to take over at the next iteration.
    controller: String,
}

/// Flags of `deltacell hold` and `deltacell resume`.
#[derive(Debug, Args)]
pub(crate) struct HoldArgs {
    #[command(flatten)]
    cell: CellArg,
}

pub(crate) fn set(a: &SetArgs) -> Result<(), Failure> {
    send(
        &a.cell,
        &Request::Set {
            settings: a.settings.clone(),
            unchecked: a.unchecked,
        },
    )
}

pub(crate) fn switch(a: &SwitchArgs) -> Result<(), Failure> {
    send(
        &a.cell,
        &Request::Switch {
            controller: a.controller.clone(),
        },
    )
}

pub(crate) fn hold(a: &HoldArgs) -> Result<(), Failure> {
    send(&a.cell, &Request::Hold)
}

pub(crate) fn resume(a: &HoldArgs) -> Result<(), Failure> {
    send(&a.cell, &Request::Resume)
}

/// Sends `request` and prints the answer: taken (exit 0), refused (exit 2).
fn send(c: &CellArg, request: &Request) -> Result<(), Failure> {
    let plain = |n: &str| {
        !n.is_empty()
            && n.chars()
                .all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_')
    };
    if !plain(&c.cell) {
        return Err(Failure::Input(format!(
            "cell {:?}: expected a cell's name of a-z, A-Z, 0-9, '-', '_'",
            c.cell
        )));
    }
    if let Some(d) = c.ipc_dir.as_deref().filter(|d| !d.is_absolute()) {
        return Err(Failure::Input(format!(
            "--ipc-dir {}: expected an absolute folder, as `[cell] ipc_dir` is",
            d.display()
        )));
    }
    let cell = Cell::with_ipc_dir(&c.cell, 1, c.ipc_dir.as_deref());
    let answer = deltacell_operate::send(&cell, request).map_err(Failure::input)?;
    if answer.ok {
        print_out(&format!("{}\n", answer.line));
        Ok(())
    } else {
        Err(Failure::Input(answer.line))
    }
}
