//! The fleet agent (`deltacell-fleet publish`): a process beside a cell's
//! `deltacell run`, which pipes it the session's events (one
//! [`EventLine`] of JSON per line, as `run --events` writes them). It puts them on
//! the line's Zenoh network and answers the cell's queries; the cell never waits
//! for it (see `deltacell run`'s side of the pipe).
//!
//! End of input after a `stopped` event is a session that ended: the agent says
//! so and leaves (its liveliness token goes with it). End of input without one is
//! a `deltacell run` that died: the agent leaves without a final status, so that
//! every viewer marks the cell lost.

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{RecvTimeoutError, channel};
use std::time::Duration;

use deltacell_config::{FleetSpec, Scenario};
use deltacell_telemetry::{EventLine, Progress};
use zenoh::Wait as _;
use zenoh::qos::CongestionControl;

use crate::keys::{self, Topic};
use crate::link::{self, Link, Mode};
use crate::{CellStatus, FleetError};

/// How often the status is put with nothing new (a viewer that joins mid-run
/// sees the cell within this).
pub const STATUS_EVERY: Duration = Duration::from_secs(1);

/// How long the agent lets its last puts leave before it closes its sessions.
const LINGER: Duration = Duration::from_millis(200);

/// What the agent is told by `deltacell run`.
#[derive(Debug, Clone)]
pub struct AgentArgs {
    /// The cell's config (its `[cell] name` and `[fleet]`).
    pub config: PathBuf,
    /// The run folder (the summary's queryable reads it).
    pub out: PathBuf,
    /// `lockstep` or `realtime`.
    pub mode: String,
    /// `deltacell run`'s pid (a remote stop sends it SIGINT, as Ctrl-C does).
    pub supervisor: u32,
    /// Endpoints to connect to besides `[fleet] connect` (`run --fleet`).
    pub connect: Vec<String>,
    /// The run's `--set` settings over the config.
    pub settings: Vec<deltacell_config::Setting>,
}

/// The fleet settings of a cell: its `[fleet]`, with `run --fleet`'s endpoints
/// added (a config without `[fleet]` gets the defaults).
///
/// # Errors
/// Neither `[fleet]` nor an endpoint.
pub fn settings(scenario: &Scenario, connect: &[String]) -> Result<FleetSpec, FleetError> {
    let mut spec = match (&scenario.fleet, connect.first()) {
        (Some(f), _) => f.clone(),
        (None, Some(e)) => FleetSpec::connecting_to(e),
        (None, None) => {
            return Err(FleetError::Input(format!(
                "{}: no [fleet] section and no --fleet endpoint",
                scenario.file.display()
            )));
        }
    };
    for e in connect {
        if !deltacell_config::is_tcp_endpoint(e) {
            return Err(FleetError::Input(format!(
                "--fleet {e:?}: expected a Zenoh TCP endpoint, tcp/<host>:<port>"
            )));
        }
        if !spec.connect.contains(e) {
            spec.connect.push(e.clone());
        }
    }
    Ok(spec)
}

/// This machine's name, as the kernel has it.
#[must_use]
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "unknown".into())
}

/// Runs the agent until `input` ends.
///
/// # Errors
/// The config cannot be read, or a session cannot be opened (a control endpoint
/// in use).
pub fn run(args: &AgentArgs, input: impl BufRead + Send + 'static) -> Result<(), FleetError> {
    let scenario = Scenario::load_with(&args.config, &args.settings)
        .map_err(|e| FleetError::Input(e.to_string()))?;
    let spec = settings(&scenario, &args.connect)?;
    let (site, cell) = (spec.site.clone(), scenario.name.clone());
    let samples = scenario.references.len() as u64;
    let mut link = Link::new(Mode::Peer, spec.connect.clone(), spec.listen.clone());
    link.lease_ms = spec.lease_ms;
    if let (Some(user), Some(file)) = (&spec.user, &spec.password_file) {
        link = link.with_user(user, file)?;
    }
    let line = link::open(&link)?;
    let z = |what: &str| {
        let what = format!("{what} of {site}/{cell}");
        move |e| FleetError::zenoh(what, e)
    };
    let token = line
        .liveliness()
        .declare_token(keys::cell(&site, &cell))
        .wait()
        .map_err(z("liveliness token"))?;
    let summary_key = keys::topic(&site, &cell, Topic::Summary);
    let out = args.out.clone();
    let _summary = line
        .declare_queryable(&summary_key)
        .callback(move |q| answer_summary(&q, &out))
        .wait()
        .map_err(z("summary queryable"))?;
    // A stop or a change asked over the line is refused: only the control
    // session takes one, if the config opts in.
    let id = format!("{site}/{cell}");
    let stop_key = keys::topic(&site, &cell, Topic::Stop);
    let operate_key = keys::topic(&site, &cell, Topic::Operate);
    let _refuse_stop = refuse_over_line(&line, &stop_key, stop_refusal(&spec, &id, &args.config))
        .map_err(z("stop queryable"))?;
    let _refuse_operate = refuse_over_line(
        &line,
        &operate_key,
        operate_refusal(&spec, &id, &args.config),
    )
    .map_err(z("operate queryable"))?;
    let control = open_control(
        &spec,
        (&stop_key, &operate_key),
        &format!("{site}/{cell}"),
        args.supervisor,
        scenario.cell(),
    )?;
    let status_pub = line
        .declare_publisher(keys::topic(&site, &cell, Topic::Status))
        .wait()
        .map_err(z("status publisher"))?;
    // Iterations and faults are each said once: they wait for the network (here,
    // never in the cell) rather than being dropped.
    let event_pub = |t| {
        line.declare_publisher(keys::topic(&site, &cell, t))
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(z("publisher"))
    };
    let iteration_pub = event_pub(Topic::Iteration)?;
    let fault_pub = event_pub(Topic::Fault)?;

    let rx = read_lines(input);
    let mut status = CellStatus::starting(&site, &cell, &host_name(), args.supervisor, &args.mode);
    let put_status = |s: &CellStatus| {
        let _ = status_pub
            .put(serde_json::to_vec(s).expect("status serializes"))
            .wait();
    };
    put_status(&status);
    relay(
        &rx,
        &mut status,
        samples,
        &put_status,
        &iteration_pub,
        &fault_pub,
    );
    // A session that ended lets its last puts leave, then withdraws its token; one
    // whose `deltacell run` died leaves at once, with no final status: lost.
    if status.state.is_final() {
        std::thread::sleep(LINGER);
        let _ = token.undeclare().wait();
    } else {
        eprintln!(
            "deltacell: fleet: {site}/{cell}: deltacell run (pid {}) ended without a stop: leaving, the cell is lost to the line",
            args.supervisor
        );
        drop(token);
    }
    drop(control);
    let _ = line.close().wait();
    Ok(())
}

/// The answer to a stop asked over the line (`id`: site/cell): where the cell
/// takes one, if anywhere (`config`: where `[fleet] remote_stop` is false).
fn stop_refusal(spec: &FleetSpec, id: &str, config: &Path) -> String {
    if spec.remote_stop {
        format!(
            "refused: {id} takes a remote stop only on its control endpoint ({}), from an authenticated user",
            spec.control.join(", ")
        )
    } else {
        format!(
            "refused: {id} does not take remote stops ({}: [fleet] remote_stop is false)",
            config.display()
        )
    }
}

/// A queryable on `key` of the line's session that answers every query with
/// `refusal` (and logs it).
fn refuse_over_line(
    line: &zenoh::Session,
    key: &str,
    refusal: String,
) -> zenoh::Result<zenoh::query::Queryable<()>> {
    line.declare_queryable(key)
        .callback(move |q| {
            eprintln!("deltacell: fleet: {refusal} (asked over the line)");
            let _ = q.reply_err(refusal.clone()).wait();
        })
        .wait()
}

/// The control session and what it answers (kept open while the cell runs).
type ControlSession = (zenoh::Session, Vec<zenoh::query::Queryable<()>>);

/// The answer to a change asked over the line: where the cell takes one, if
/// anywhere.
fn operate_refusal(spec: &FleetSpec, id: &str, config: &Path) -> String {
    if spec.remote_operate {
        format!(
            "refused: {id} takes a remote change only on its control endpoint ({}), from an authenticated user",
            spec.control.join(", ")
        )
    } else {
        format!(
            "refused: {id} does not take remote changes ({}: [fleet] remote_operate is false)",
            config.display()
        )
    }
}

/// The control session, if `[fleet] remote_stop` or `remote_operate`: only
/// links that authenticated against `users_file` reach it, and it reaches
/// nothing else. A stop over it (`stop_key`, if `remote_stop`) signals
/// `supervisor`; a change (`operate_key`, if `remote_operate`) goes to the
/// cell's own control endpoint (the agent runs as the cell's user), the answer
/// back as it came.
fn open_control(
    spec: &FleetSpec,
    (stop_key, operate_key): (&str, &str),
    id: &str,
    supervisor: u32,
    cell: deltacell_operate::Cell,
) -> Result<Option<ControlSession>, FleetError> {
    if !spec.remote_stop && !spec.remote_operate {
        return Ok(None);
    }
    let mut c = Link::new(Mode::Peer, Vec::new(), spec.control.clone());
    c.lease_ms = spec.lease_ms;
    c.users_file = spec.users_file.clone();
    let session = link::open(&c)?;
    let mut queryables = Vec::new();
    if spec.remote_stop {
        let what = format!("control stop queryable of {id}");
        let id = id.to_string();
        queryables.push(
            session
                .declare_queryable(stop_key)
                .callback(move |q| answer_stop(&q, &id, supervisor))
                .wait()
                .map_err(|e| FleetError::zenoh(what, e))?,
        );
    }
    if spec.remote_operate {
        let what = format!("control operate queryable of {id}");
        let id = id.to_string();
        queryables.push(
            session
                .declare_queryable(operate_key)
                .callback(move |q| answer_operate(&q, &id, &cell))
                .wait()
                .map_err(|e| FleetError::zenoh(what, e))?,
        );
    }
    Ok(Some((session, queryables)))
}

/// A remote change over the control session: the request (the query's JSON
/// payload) to the cell's control endpoint, its answer back (a refusal as an
/// error reply), both logged.
fn answer_operate(q: &zenoh::query::Query, id: &str, cell: &deltacell_operate::Cell) {
    let text = q
        .payload()
        .and_then(|p| p.try_to_string().ok().map(|s| s.to_string()))
        .unwrap_or_default();
    let answer = match serde_json::from_str::<deltacell_operate::Request>(&text) {
        Ok(request) => match deltacell_operate::send(cell, &request) {
            Ok(a) => a,
            Err(e) => deltacell_operate::Answer {
                ok: false,
                line: e.to_string(),
            },
        },
        Err(e) => deltacell_operate::Answer {
            ok: false,
            line: format!("refused: not a request: {e}"),
        },
    };
    eprintln!(
        "deltacell: fleet: remote change of {id} from an authenticated user: {}",
        answer.line
    );
    let _ = if answer.ok {
        q.reply(q.key_expr().clone(), answer.line).wait()
    } else {
        q.reply_err(answer.line).wait()
    };
}

/// The lines of `input`, read in a thread of their own until it ends.
fn read_lines(input: impl BufRead + Send + 'static) -> std::sync::mpsc::Receiver<String> {
    let (tx, rx) = channel::<String>();
    std::thread::spawn(move || {
        for l in input.lines() {
            let Ok(l) = l else { break };
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    rx
}

/// Puts the event lines of `rx` on the line until its input ends: each applied
/// to `status` (`samples` per iteration), an iteration or a fault also put on
/// its topic (`iteration_pub`, `fault_pub`); the status put after each and every
/// [`STATUS_EVERY`] with nothing new.
fn relay(
    rx: &std::sync::mpsc::Receiver<String>,
    status: &mut CellStatus,
    samples: u64,
    put_status: &dyn Fn(&CellStatus),
    iteration_pub: &zenoh::pubsub::Publisher<'_>,
    fault_pub: &zenoh::pubsub::Publisher<'_>,
) {
    loop {
        match rx.recv_timeout(STATUS_EVERY) {
            Ok(text) => {
                let Ok(event) = serde_json::from_str::<EventLine>(&text) else {
                    eprintln!("deltacell: fleet: not an event line, ignored: {text}");
                    continue;
                };
                status.apply(&event.event, samples);
                match event.event {
                    Progress::Iteration { .. } => {
                        let _ = iteration_pub.put(text).wait();
                    }
                    Progress::Fault { .. } => {
                        let _ = fault_pub.put(text).wait();
                    }
                    _ => {}
                }
                put_status(status);
            }
            Err(RecvTimeoutError::Timeout) => put_status(status),
            Err(RecvTimeoutError::Disconnected) => break,
        }
    }
}

/// The run's `summary.json`, as the run folder's owner reads it.
fn answer_summary(q: &zenoh::query::Query, out: &Path) {
    let _ = match deltacell_run_folder::read_summary(out) {
        Ok(s) => q
            .reply(
                q.key_expr().clone(),
                serde_json::to_vec(&s).expect("summary serializes"),
            )
            .wait(),
        Err(e) => q.reply_err(format!("no summary yet: {e}")).wait(),
    };
}

/// A remote stop over the control session: the same orderly stop as Ctrl-C.
fn answer_stop(q: &zenoh::query::Query, id: &str, supervisor: u32) {
    use nix::sys::signal::{Signal, kill};
    use nix::unistd::Pid;
    match kill(Pid::from_raw(supervisor as i32), Signal::SIGINT) {
        Ok(()) => {
            eprintln!(
                "deltacell: fleet: remote stop of {id} from an authenticated user: stopping in order"
            );
            let _ = q
                .reply(q.key_expr().clone(), format!("{id}: stopping in order"))
                .wait();
        }
        Err(e) => {
            let _ = q
                .reply_err(format!(
                    "{id}: cannot signal deltacell run (pid {supervisor}): {e}"
                ))
                .wait();
        }
    }
}
