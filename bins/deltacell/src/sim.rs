//! `deltacell sim`: every controller of the scenario against its own fresh plant, in
//! one process, one thread per controller.

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, Sender, channel};
use std::time::Instant;

use clap::Args;
use deltacell_config::{ControllerSpec, MAX_ITERATIONS, Resume, Scenario};
use deltacell_experiment::Event;
use deltacell_record::{Encoder, Header, Piece, RunEnd, RunStart, Timeline};
use deltacell_report::{iteration_table, side_by_side};
use deltacell_run_folder::{ControllerResult, Summary, check_output_dir, write_run};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use crate::{Failure, default_out_dir, print_out};

/// Flags of `deltacell sim`.
#[derive(Debug, Args)]
pub(crate) struct SimArgs {
    /// Scenario file (TOML), e.g. configs/case1.toml.
    config: PathBuf,
    /// Output folder [default: runs/<cell name>/].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Run only this controller (its `name` in the config), or `all`.
    #[arg(long, default_value = "all")]
    controller: String,
    /// Override `[cell] iterations`.
    #[arg(long)]
    iterations: Option<u32>,
    /// Override `[cell] seed`.
    #[arg(long)]
    seed: Option<u64>,
    /// Exit 1 when a controller diverges (leaves the workspace or passes the
    /// command limit). Without it a divergence is a result: marked in the files,
    /// the other controllers go on, exit 0.
    #[arg(long)]
    strict: bool,
    /// Set KEY to VALUE over the config (repeatable): a dotted key of the file,
    /// e.g. trajectory.leg_duration_s=0.6 or controller.pid.kp=12, validated as
    /// the file is (docs/configuration.md).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<deltacell_config::Setting>,
}

/// Applies the flags shared by the commands that run the cell to a loaded scenario.
pub(crate) fn apply_overrides(
    scenario: &mut Scenario,
    iterations: Option<u32>,
    seed: Option<u64>,
) -> Result<(), Failure> {
    if let Some(n) = iterations {
        if !(1..=MAX_ITERATIONS).contains(&n) {
            return Err(Failure::Input(format!(
                "--iterations {n}: expected 1 ≤ N ≤ {MAX_ITERATIONS}"
            )));
        }
        scenario.iterations = n;
    }
    if let Some(s) = seed {
        scenario.seed = s;
        scenario.plant.seed = s;
    }
    Ok(())
}

/// The controllers `--controller` selects.
pub(crate) fn select<'a>(
    scenario: &'a Scenario,
    which: &str,
) -> Result<Vec<&'a ControllerSpec>, Failure> {
    if which == "all" {
        return Ok(scenario.controllers.iter().collect());
    }
    match scenario.controllers.iter().find(|c| c.name == which) {
        Some(c) => Ok(vec![c]),
        None => Err(Failure::Input(format!(
            "--controller {which}: no such controller in {}; expected `all` or one of: {}",
            scenario.file.display(),
            scenario
                .controllers
                .iter()
                .map(|c| c.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ))),
    }
}

/// What a controller's thread hands the `run.mcap` writer: its run's pieces
/// (chunks compressed in the thread, metadata records), as each iteration ends.
type ToRecord = std::io::Result<Vec<Piece>>;

/// The session's description in `run.mcap` (sim: no clock).
fn record_header(scenario: &Scenario) -> Header<'_> {
    Header {
        timeline: Timeline::Sim,
        cell: &scenario.name,
        config: &scenario.file,
        seed: scenario.seed,
        period_s: scenario.period,
        period_ns: scenario.timing.period_ns,
        samples_per_iteration: scenario.references.len(),
    }
}

/// Run `run` of the session in `run.mcap`: the messages a lockstep run of the
/// process set records (the same stamps, payloads and log times; see
/// `deltacell_record`), encoded and compressed in the controller's own thread.
struct RunRecord {
    encoder: Encoder,
    tx: Sender<ToRecord>,
    run: u32,
    cycles: u64,
}

impl RunRecord {
    fn new(
        scenario: &Scenario,
        spec: &ControllerSpec,
        run: u32,
        tx: Sender<ToRecord>,
    ) -> std::io::Result<Self> {
        let mut encoder = Encoder::new(&record_header(scenario))?;
        let planned_per_run = u64::from(scenario.iterations) * scenario.references.len() as u64;
        encoder.begin_run_after(
            &RunStart {
                run,
                controller: &spec.name,
                kind: spec.kind(),
                iterations: scenario.iterations,
            },
            u64::from(run) * planned_per_run,
        );
        Ok(Self {
            encoder,
            tx,
            run,
            cycles: 0,
        })
    }

    fn cycle(
        &mut self,
        n: usize,
        r: &deltacell_trajectory::Reference,
        state: &deltacell_sim::Measurement,
        command: [f64; 3],
        applied: &deltacell_sim::Actuation,
    ) {
        use deltacell_msgs::{Applied, Command, PlantState, Setpoint, Stamp};
        let cycle = u64::from(state.k - 1) * n as u64 + state.i as u64;
        // As the plant, trajectory and controller stamp them in lockstep: every
        // topic's sequence number is the cycle's.
        let stamp = Stamp {
            cycle,
            seq: cycle,
            time_ns: 0,
            iteration: state.k,
            sample: state.i as u32,
            run: self.run,
            reserved: 0,
        };
        self.cycles += 1;
        let e = &mut self.encoder;
        e.state(&PlantState {
            stamp,
            t: state.t,
            q: state.q.into(),
            qd: state.qd.into(),
            ..PlantState::default()
        });
        e.setpoint(&Setpoint {
            stamp,
            t: r.t,
            q: r.q.into(),
            qd: r.qd.into(),
            qdd: r.qdd.into(),
            x: r.x.into(),
        });
        e.command(&Command {
            stamp,
            tau: command,
            compute_ns: 0,
        });
        e.applied(&Applied {
            stamp,
            tau: applied.torque.into(),
            limited: u32::from(applied.limited),
            ..Applied::default()
        });
    }

    /// Hands the pieces made so far to the writer (a writer that failed has said
    /// why; the run goes on).
    fn send(&mut self) {
        let _ = self.tx.send(self.encoder.take());
    }

    fn end_iteration(&mut self, k: u32) {
        self.encoder.end_iteration(k);
        self.send();
    }

    /// The run ended, as far as it ran.
    fn end(mut self, failure: Option<&str>) {
        self.encoder.end_run(&RunEnd {
            cycles_recorded: self.cycles,
            failure,
            safe_stop: false,
            granted: None,
            backlog_peak: None,
            cycles_expected: None,
        });
        self.send();
    }
}

/// Runs one controller of the scenario to completion (or to its first failure);
/// with `[output] mcap`, records it as run `run` of `run.mcap`.
fn run_controller(
    scenario: &Scenario,
    spec: &ControllerSpec,
    resume: &Resume,
    bar: &ProgressBar,
    record: Option<(u32, Sender<ToRecord>)>,
) -> ControllerResult {
    let n = scenario.references.len();
    let mut record =
        record.and_then(
            |(run, tx)| match RunRecord::new(scenario, spec, run, tx.clone()) {
                Ok(r) => Some(r),
                Err(e) => {
                    let _ = tx.send(Err(e));
                    None
                }
            },
        );
    let result = deltacell_experiment::run_controller_resumed(
        scenario,
        spec,
        &scenario.traced_iterations(),
        resume,
        spec.memory.as_deref(),
        |event, metrics| match *event {
            Event::Sample {
                state,
                command,
                applied,
                ..
            } => {
                if let Some(r) = record.as_mut() {
                    let table = &scenario.references.as_slice()[state.i];
                    r.cycle(n, table, state, (*command).into(), applied);
                }
            }
            Event::IterationEnd { k } => {
                if let Some(r) = record.as_mut() {
                    r.end_iteration(k);
                }
                if let Some(m) = metrics {
                    bar.set_message(format!(
                        "RMSE x {:.3} mm, z {:.3} mm",
                        m.rmse_mm.x, m.rmse_mm.z
                    ));
                }
                bar.inc(1);
            }
        },
    );
    bar.finish();
    if let Some(r) = record {
        // An iteration cut short by a failure is recorded as far as it ran.
        r.end(result.failure.as_deref());
    }
    result
}

/// Writes `<out>/run.mcap` while the controllers run, as the logger does in a
/// process set: the controllers' runs one after the other, in the config's
/// order. The first controller's pieces are written as they come; the others'
/// wait in their channels (compressed) until their turn.
fn write_mcap(
    out: &std::path::Path,
    scenario: &Scenario,
    runs: Vec<Receiver<ToRecord>>,
) -> std::io::Result<()> {
    let mut rec = deltacell_record::Recorder::create(out, &record_header(scenario))?;
    for rx in runs {
        for pieces in rx {
            rec.write(pieces?)?;
        }
    }
    rec.finish()
}

/// `deltacell sim`: load and check, run every selected controller, print the
/// tables, write the run folder, say what was written and what diverged.
pub(crate) fn run(args: &SimArgs) -> Result<(), Failure> {
    let mut scenario = Scenario::load_with(&args.config, &args.set)?;
    apply_overrides(&mut scenario, args.iterations, args.seed)?;
    let specs = select(&scenario, &args.controller)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| default_out_dir(&scenario.name));
    // A folder that cannot take the files is bad input: refused before the run.
    check_output_dir(&out).map_err(|e| Failure::Input(e.to_string()))?;

    let resumes = resumes(&scenario, &specs)?;

    let started = Instant::now();
    let (results, recorded) = run_controllers(&scenario, &specs, &resumes, &out);
    let elapsed = started.elapsed();
    print_out(&tables(&results));

    let summary = summary(&scenario, results);
    // A write that fails (disk full) is a run fault: the files keep what was
    // complete and summary.json, if it can be written, says which file and why.
    write_run(&out, &summary).map_err(|e| anyhow::anyhow!("writing {e}"))?;
    // Then the record, written meanwhile, must be whole.
    recorded.map_err(|e| anyhow::anyhow!("writing {e}"))?;
    print_out(&format!(
        "\n{} controller(s) × {} iterations in {:.2} s; wrote {}/{{summary.json, iterations.csv, trace.csv{}}}\n",
        summary.controllers.len(),
        scenario.iterations,
        elapsed.as_secs_f64(),
        out.display(),
        if scenario.mcap { ", run.mcap" } else { "" }
    ));
    print_divergences(&summary);
    exit_status(&summary, args.strict)
}

/// Runs the controllers `specs`, one thread each with its progress bar, and with
/// `[output] mcap` writes `<out>/run.mcap` meanwhile: their results in `specs`'
/// order and whether the record was written whole.
fn run_controllers(
    scenario: &Scenario,
    specs: &[&ControllerSpec],
    resumes: &[Resume],
    out: &std::path::Path,
) -> (Vec<ControllerResult>, std::io::Result<()>) {
    let progress = MultiProgress::new();
    let style = ProgressStyle::with_template("{prefix:>8} [{bar:30}] {pos}/{len} {msg}")
        .expect("static template")
        .progress_chars("=> ");
    std::thread::scope(|scope| {
        let (senders, receivers): (Vec<_>, Vec<_>) = specs
            .iter()
            .map(|_| {
                let (tx, rx) = channel();
                (scenario.mcap.then_some(tx), rx)
            })
            .unzip();
        let writer = scenario
            .mcap
            .then(|| scope.spawn(move || write_mcap(out, scenario, receivers)));
        let handles: Vec<_> = specs
            .iter()
            .zip(resumes)
            .zip(senders)
            .enumerate()
            .map(|(run, ((spec, resume), tx))| {
                let tx = tx.map(|tx| (run as u32, tx));
                let left = scenario.iterations + 1 - resume.first;
                let bar = progress.add(ProgressBar::new(u64::from(left)));
                bar.set_style(style.clone());
                bar.set_prefix(spec.name.clone());
                scope.spawn(move || run_controller(scenario, spec, resume, &bar, tx))
            })
            .collect();
        let results = handles
            .into_iter()
            .map(|h| h.join().expect("controller thread panicked"))
            .collect();
        let recorded = writer.map_or(Ok(()), |w| w.join().expect("run.mcap writer panicked"));
        (results, recorded)
    })
}

/// Where each of `specs` starts: its memory file loaded and checked (a refusal
/// is bad input, one line), what it found said on stderr.
pub(crate) fn resumes(
    scenario: &Scenario,
    specs: &[&ControllerSpec],
) -> Result<Vec<Resume>, Failure> {
    specs
        .iter()
        .map(|spec| {
            let resume = scenario
                .resume(spec)
                .map_err(|e| Failure::Input(e.to_string()))?;
            if let Some(path) = &spec.memory {
                match &resume.stored {
                    Some(s) => eprintln!(
                        "controller {}: memory {} ends at iteration {}: continuing at iteration {}",
                        spec.name,
                        path.display(),
                        s.k,
                        resume.first
                    ),
                    None => eprintln!(
                        "controller {}: memory {} not found: first run, learning from zero (iteration 1)",
                        spec.name,
                        path.display()
                    ),
                }
            }
            Ok(resume)
        })
        .collect()
}

/// The tables `sim` and `run` print: every controller's iterations 1, 10, 30
/// and 50, then the controllers side by side.
pub(crate) fn tables(results: &[ControllerResult]) -> String {
    let wanted = [1, 10, 30, 50];
    let mut text = String::new();
    for r in results {
        text.push_str(&iteration_table(r, &wanted));
        text.push('\n');
    }
    text.push_str(&side_by_side(results));
    text
}

/// `summary.json` of a sim session.
fn summary(scenario: &Scenario, results: Vec<ControllerResult>) -> Summary {
    Summary {
        format: deltacell_run_folder::FORMAT,
        mode: "sim".into(),
        config: scenario.file.display().to_string(),
        cell: scenario.name.clone(),
        seed: scenario.seed,
        period_s: scenario.period,
        metrics_over: deltacell_run_folder::METRICS_OVER.to_string(),
        controllers: results,
        record_ends: None,
        settings: scenario.settings.iter().map(ToString::to_string).collect(),
        changes: Vec::new(),
    }
}

/// Whether a controller's run ended in a divergence (its last iteration says so).
fn diverged(c: &ControllerResult) -> bool {
    c.iterations.last().is_some_and(|m| m.diverged)
}

/// Says which controllers diverged: a result of the experiment, not a failure.
fn print_divergences(summary: &Summary) {
    for c in summary.controllers.iter().filter(|c| diverged(c)) {
        print_out(&format!(
            "{} diverged in {} (a result of the experiment; --strict makes it exit 1)\n",
            c.name,
            c.failure.as_deref().unwrap_or("its last iteration")
        ));
    }
}

/// Fails the session on a controller's failure other than a divergence, or on a
/// divergence too with `--strict`.
fn exit_status(summary: &Summary, strict: bool) -> Result<(), Failure> {
    let failed: Vec<String> = summary
        .controllers
        .iter()
        .filter(|c| strict || !diverged(c))
        .filter_map(|c| c.failure.as_ref().map(|f| format!("{}: {f}", c.name)))
        .collect();
    if failed.is_empty() {
        Ok(())
    } else {
        Err(Failure::Run(anyhow::anyhow!(
            "run stopped early: {}",
            failed.join("; ")
        )))
    }
}
