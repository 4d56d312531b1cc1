//! The benchmark's rows, its goals and how they print.

use std::fmt::Write as _;

use deltacell_telemetry::Quantiles;
use serde::Serialize;

/// One measured case.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Row {
    /// `iceoryx2`, `iceoryx2 + bell`, `socket`, `cell`, `timer floor`, `cell
    /// realtime`, `cyclictest`.
    pub transport: String,
    /// Wait strategy of the plant and the controller (or how the timer sleeps:
    /// `clock_nanosleep`, `sleep_then_spin`).
    pub wait: String,
    /// Core placement.
    pub placement: String,
    /// `idle` or `load on cpu 1` (or the scheduling class, for the timer and realtime
    /// rows: `SCHED_OTHER`, `SCHED_FIFO 80`, `SCHED_FIFO 80/79` for plant/controller).
    pub load: String,
    /// Median (ns). Realtime cell rows: of the period jitter.
    pub p50_ns: Option<u64>,
    /// 99th percentile (ns).
    pub p99_ns: Option<u64>,
    /// 99.9th percentile (ns).
    pub p999_ns: Option<u64>,
    /// Largest (ns).
    pub max_ns: Option<u64>,
    /// Values.
    pub count: Option<u64>,
    /// p99 over the raw iceoryx2 p99 of the same strategy, placement and load
    /// (every ping-pong and lockstep cell row but raw iceoryx2's).
    pub ratio_p99_vs_iceoryx2: Option<f64>,
    /// p50 over the raw iceoryx2 p50, likewise.
    pub ratio_p50_vs_iceoryx2: Option<f64>,
    /// p99 over the lockstep cell's cycle p99 of the same strategy, placement and
    /// load (every ping-pong row).
    pub ratio_p99_vs_cell: Option<f64>,
    /// p50 over the lockstep cell's cycle p50, likewise.
    pub ratio_p50_vs_cell: Option<f64>,
    /// Controller compute time p99 (cell and realtime cell rows, ns).
    pub compute_p99_ns: Option<u64>,
    /// Samples lost by the logger (cell and realtime cell rows).
    pub lost: Option<u64>,
    /// Command misses: `Command n` later than `command_deadline_us` after the
    /// publication of `PlantState n` (realtime cell rows; lockstep cell rows only when
    /// not zero).
    pub command_misses: Option<u64>,
    /// Control rate (timer and realtime cell rows, Hz).
    pub rate_hz: Option<u32>,
    /// Sleep-then-spin margin (timer rows of that method, ns).
    pub spin_margin_ns: Option<u64>,
    /// Round trip state → command at the plant (realtime cell rows; their p50…count
    /// columns are the period jitter).
    pub round_trip: Option<Quantiles>,
    /// Controller compute time (realtime cell rows).
    pub controller_compute: Option<Quantiles>,
    /// Round trip over the wire: torque sent to the drive → its state back at the
    /// bridge (realtime cell rows with the plant behind a wire).
    pub device_round_trip: Option<Quantiles>,
    /// Cycles whose answer from the drive never came in time (realtime cell rows
    /// with the plant behind a wire).
    pub device_answers_lost: Option<u64>,
    /// Overruns: wake-ups a period or more late, one per stall (realtime cell and
    /// timer rows).
    pub overruns: Option<u64>,
    /// Cycles (or, timer rows, deadlines) those overruns skipped.
    pub skipped_cycles: Option<u64>,
    /// Cycles the run was to have (realtime cell rows).
    pub cycles_expected: Option<u64>,
    /// Cycles the logger recorded (realtime cell rows).
    pub cycles_recorded: Option<u64>,
    /// Share of the expected cycles on time: (recorded − skipped − command misses) /
    /// expected (realtime cell rows).
    pub on_time_share: Option<f64>,
    /// What the OS granted (timer and realtime rows), as JSON text.
    pub granted: Option<String>,
    /// Why the case has no numbers.
    pub error: Option<String>,
    /// A remark.
    pub note: Option<String>,
}

impl Row {
    pub(crate) fn new(transport: &str, wait: &str, placement: &str, load: &str) -> Self {
        Self {
            transport: transport.into(),
            wait: wait.into(),
            placement: placement.into(),
            load: load.into(),
            ..Self::default()
        }
    }

    /// The row's case in a few words: transport, rate, wait, placement, load.
    #[must_use]
    pub fn describe(&self) -> String {
        let mut parts = vec![self.transport.clone()];
        parts.extend(self.rate_hz.map(rate_name));
        parts.extend(
            [&self.wait, &self.placement, &self.load]
                .into_iter()
                .filter(|p| !p.is_empty())
                .cloned(),
        );
        parts.join(", ")
    }

    /// Its p50, p99, p99.9 and max.
    pub(crate) fn percentiles(&self) -> [Option<u64>; 4] {
        [self.p50_ns, self.p99_ns, self.p999_ns, self.max_ns]
    }

    pub(crate) fn set(&mut self, s: &Quantiles) {
        self.p50_ns = Some(s.p50_ns);
        self.p99_ns = Some(s.p99_ns);
        self.p999_ns = Some(s.p999_ns);
        self.max_ns = Some(s.max_ns);
        self.count = Some(s.count);
    }
}

/// The machine the numbers come from.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    /// CPUs available to the process.
    pub cores: usize,
    /// `uname -r`.
    pub kernel: String,
    /// The first `model name` of /proc/cpuinfo.
    pub cpu_model: String,
}

impl Machine {
    pub(crate) fn read() -> Self {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        Self {
            cores: std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get),
            kernel: std::fs::read_to_string("/proc/sys/kernel/osrelease")
                .unwrap_or_default()
                .trim()
                .to_string(),
            cpu_model: cpuinfo
                .lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .unwrap_or("unknown")
                .trim()
                .to_string(),
        }
    }
}

/// One goal of the benchmark, checked on this run's rows.
#[derive(Debug, Clone, Serialize)]
pub struct Goal {
    /// What is required.
    pub goal: String,
    /// Measured against it.
    pub measured: String,
    /// Whether it is met.
    pub met: bool,
}

/// A command a user runs, timed over alternating rounds: the throughput rows
/// (`sim` with and without its record, the lockstep cell).
#[derive(Debug, Clone, Default, Serialize)]
pub struct WallRow {
    /// What ran: [`WALL_SIM`], [`WALL_SIM_BARE`] or [`WALL_RUN`].
    pub command: String,
    /// Iterations per controller, if not the config's.
    pub iterations: Option<u32>,
    /// Wall time of each round (s), in round order.
    pub seconds: Vec<f64>,
    /// CPU time of each round (s): user + sys of the command and its children.
    pub cpu_seconds: Vec<f64>,
    /// Why a round failed, if one did (the rounds after it were not run).
    pub error: Option<String>,
}

/// `deltacell sim` on the scenario as given.
pub const WALL_SIM: &str = "sim";
/// The same with `[output] mcap = false`.
pub const WALL_SIM_BARE: &str = "sim, [output] mcap = false";
/// `deltacell run` on the scenario as given, in lockstep.
pub const WALL_RUN: &str = "run, lockstep";

/// `v` to two decimals, comma-separated.
fn two_decimals(v: &[f64]) -> String {
    let each: Vec<String> = v.iter().map(|x| format!("{x:.2}")).collect();
    each.join(", ")
}

/// The median of `v` (the mean of the middle two if even); `None` if empty.
fn median(v: &[f64]) -> Option<f64> {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(v[n / 2]),
        _ => Some(f64::midpoint(v[n / 2 - 1], v[n / 2])),
    }
}

impl WallRow {
    /// Its round-by-round ratio to `base` (rounds alternate, so a pair shares
    /// the host's mood), if both completed the same rounds.
    fn ratios(&self, base: &Self) -> Option<Vec<f64>> {
        (self.error.is_none()
            && base.error.is_none()
            && !self.seconds.is_empty()
            && self.seconds.len() == base.seconds.len())
        .then(|| {
            self.seconds
                .iter()
                .zip(&base.seconds)
                .map(|(a, b)| a / b)
                .collect()
        })
    }
}

/// The least a lockstep run of `--config` can take on this machine: per cycle,
/// one period of the plant's model and one hand-off round trip of the cell's
/// transport between two processes on one core (iceoryx2 + bell, event), each
/// the mean of a long run here (the host's stalls included), and nothing else.
/// What the lockstep run takes above it is the cell's own work per cycle (its
/// other topics, its checks, its start), which sets how near to `sim` a
/// lockstep run can come here.
#[derive(Debug, Clone, Default, Serialize)]
pub struct LockstepFloor {
    /// Cycles of the lockstep row: controllers × iterations × samples.
    pub cycles: u64,
    /// Mean of one plant period (all its substeps).
    pub plant_period_ns: Option<u64>,
    /// Mean of the hand-off round trip.
    pub hand_off_ns: Option<u64>,
    /// Why it could not be had.
    pub error: Option<String>,
}

impl LockstepFloor {
    /// The floor: cycles × (plant period + hand-off), if both were measured.
    #[must_use]
    pub fn seconds(&self) -> Option<f64> {
        Some(self.cycles as f64 * (self.plant_period_ns? + self.hand_off_ns?) as f64 * 1e-9)
    }

    /// The markdown line: the floor against `sim` and the lockstep run of `wall`.
    fn line(&self, wall: &[WallRow]) -> String {
        let Some(floor) = self.seconds() else {
            return format!(
                "Lockstep floor: not measured ({}).\n",
                self.error
                    .as_deref()
                    .unwrap_or("no plant period or hand-off")
            );
        };
        let med = |c: &str| {
            wall_row(wall, c)
                .filter(|w| w.error.is_none())
                .and_then(|w| median(&w.seconds))
        };
        let mut s = format!(
            "Lockstep floor here: {} cycles × ({:.2} µs plant period + {:.2} µs hand-off round trip, means) = {floor:.2} s",
            self.cycles,
            self.plant_period_ns.unwrap_or(0) as f64 / 1e3,
            self.hand_off_ns.unwrap_or(0) as f64 / 1e3,
        );
        if let Some(sim) = med(WALL_SIM) {
            let _ = write!(s, ", {:.2} × `sim` ({sim:.2} s)", floor / sim);
        }
        if let Some(run) = med(WALL_RUN) {
            let _ = write!(
                s,
                "; the lockstep run took {run:.2} s, {:.1} µs a cycle above it",
                (run - floor) / self.cycles.max(1) as f64 * 1e6
            );
        }
        s.push_str(".\n");
        s
    }
}

/// The row of `command` in `wall`, if it is there.
fn wall_row<'a>(wall: &'a [WallRow], command: &str) -> Option<&'a WallRow> {
    wall.iter().find(|w| w.command == command)
}

/// The lockstep run's goal: at most this many times the lockstep floor.
const FLOOR_GOAL: f64 = 1.3;

/// The throughput goals: `sim` ≤ 1.2 × `sim` without its record (#16), the
/// median of the round-by-round ratios; the lockstep run ≤ [`FLOOR_GOAL`] ×
/// the lockstep floor it prints, the median of its rounds over the floor.
fn wall_goals(wall: &[WallRow], floor: &LockstepFloor) -> Vec<Goal> {
    let find = |c: &str| wall_row(wall, c);
    let goal = |what: &str, of: &str, base: &str, limit: f64| {
        let value = match (find(of), find(base)) {
            (Some(a), Some(b)) => a.ratios(b).and_then(|r| {
                let m = median(&r)?;
                Some((format!("{m:.2} (rounds {})", two_decimals(&r)), m <= limit))
            }),
            _ => None,
        };
        Goal::check(
            format!("{what} ≤ {limit} × {base} (wall time, median of alternating rounds)"),
            value,
            || {
                [find(of), find(base)]
                    .into_iter()
                    .flatten()
                    .find_map(|w| w.error.clone())
                    .unwrap_or_else(|| format!("no {of} and {base} rows of the same rounds"))
            },
        )
    };
    vec![
        goal(WALL_SIM, WALL_SIM, WALL_SIM_BARE, 1.2),
        floor_goal(find(WALL_RUN), floor),
    ]
}

/// The lockstep run `run` against the lockstep floor: each round's wall time over
/// the floor, the median of them at most [`FLOOR_GOAL`].
fn floor_goal(run: Option<&WallRow>, floor: &LockstepFloor) -> Goal {
    let completed = run.filter(|w| w.error.is_none() && !w.seconds.is_empty());
    let value = completed.zip(floor.seconds()).and_then(|(w, f)| {
        let r: Vec<f64> = w.seconds.iter().map(|s| s / f).collect();
        let m = median(&r)?;
        Some((
            format!("{m:.2} (rounds {}; floor {f:.2} s)", two_decimals(&r)),
            m <= FLOOR_GOAL,
        ))
    });
    Goal::check(
        format!(
            "lockstep run ≤ {FLOOR_GOAL} × the lockstep floor (wall time, median of its rounds)"
        ),
        value,
        || {
            if let Some(e) = run.and_then(|w| w.error.clone()) {
                e
            } else if floor.seconds().is_none() {
                format!(
                    "the lockstep floor: {}",
                    floor
                        .error
                        .as_deref()
                        .unwrap_or("no plant period or hand-off")
                )
            } else {
                format!("no {WALL_RUN} row with a round")
            }
        },
    )
}

/// Transport of the realtime cell rows.
pub(crate) const REALTIME: &str = "cell realtime";

/// Transport of the raw ping-pong woken by the cell's bells instead of iceoryx2's
/// event: the cell's own transport, without the cell.
pub(crate) const BELL: &str = "iceoryx2 + bell";

/// How the placement of the realtime row with the plant behind a wire begins.
pub(crate) const UDP_PLACEMENT: &str = "UDP bridge + drive emulator";

/// Whether a realtime row's plant is behind a wire (the UDP bridge).
fn behind_wire(r: &Row) -> bool {
    r.placement.starts_with(UDP_PLACEMENT)
}

/// Whether a scheduling label asks for SCHED_FIFO.
fn is_fifo(load: &str) -> bool {
    load.starts_with("SCHED_FIFO")
}

fn us(ns: u64) -> String {
    format!("{:.1} µs", ns as f64 / 1e3)
}

/// A table's cell of `v` ns in µs (`-` if none).
fn micros(v: Option<u64>) -> String {
    v.map_or("-".to_string(), |v| format!("{:.1}", v as f64 / 1e3))
}

/// The table cells of p50, p99, p99.9 and max (µs), `|`-separated.
pub(crate) fn percentile_cells(p: [Option<u64>; 4]) -> String {
    p.map(micros).join(" | ")
}

/// p50, p99, p99.9 and max of `q`, if there is one.
fn percentiles_of(q: Option<Quantiles>) -> [Option<u64>; 4] {
    [
        q.map(|x| x.p50_ns),
        q.map(|x| x.p99_ns),
        q.map(|x| x.p999_ns),
        q.map(|x| x.max_ns),
    ]
}

/// "1 kHz", "10 kHz".
pub(crate) fn rate_name(hz: u32) -> String {
    match (hz / 1000, hz % 1000) {
        (k, 0) if k > 0 => format!("{k} kHz"),
        _ => format!("{hz} Hz"),
    }
}

impl Goal {
    /// A goal on `value` (`None`: not measured, so missed, with `why`).
    fn check(goal: String, value: Option<(String, bool)>, why: impl FnOnce() -> String) -> Self {
        match value {
            Some((measured, met)) => Goal {
                goal,
                measured,
                met,
            },
            None => Goal {
                goal,
                measured: format!("not measured: {}", why()),
                met: false,
            },
        }
    }

    /// Every goal of the benchmark, judged on this run's rows, in the report's
    /// order.
    pub(crate) fn evaluate(rows: &[Row]) -> Vec<Goal> {
        let rows = Rows(rows);
        let mut goals = rows.cell_against_raw();
        goals.extend(rows.jitter_against_timer_floor());
        goals.extend(rows.time_triggered());
        goals.push(rows.through_the_wire());
        goals.push(rows.on_time_at_10_khz());
        goals.extend(rows.worst_compute());
        goals.push(rows.nothing_lost());
        goals
    }
}

/// Why a goal's value is missing: no such row, its error, or no value in it.
fn why(r: Option<&Row>, what: &str) -> String {
    match r {
        None => format!("no {what} row"),
        Some(r) => r
            .error
            .clone()
            .unwrap_or_else(|| format!("{what} row has no value")),
    }
}

/// A run's rows, and the goals judged on them.
struct Rows<'a>(&'a [Row]);

impl<'a> Rows<'a> {
    /// The direct realtime cell (plant and controller over iceoryx2 only) at `hz`
    /// with `wait` under SCHED_FIFO: the realtime goals are its (the cell behind a
    /// wire is compared with it).
    fn realtime(&self, hz: u32, wait: &str) -> Option<&'a Row> {
        self.0.iter().find(|r| {
            r.transport == REALTIME
                && r.rate_hz == Some(hz)
                && r.wait == wait
                && is_fifo(&r.load)
                && !behind_wire(r)
        })
    }

    /// Each lockstep cell row's p99 against raw iceoryx2 in the same case.
    fn cell_against_raw(&self) -> Vec<Goal> {
        self.0
            .iter()
            .filter(|r| r.transport == "cell" && r.ratio_p99_vs_iceoryx2.is_some())
            .map(|r| {
                let ratio = r.ratio_p99_vs_iceoryx2.unwrap_or(f64::INFINITY);
                Goal {
                    goal: format!(
                        "cell cycle p99 ≤ 1.25 × raw iceoryx2 p99 ({}, {}, {})",
                        r.wait, r.placement, r.load
                    ),
                    measured: format!("{ratio:.2}×"),
                    met: ratio <= 1.25,
                }
            })
            .collect()
    }

    /// Every direct 1 kHz realtime row against the timer floor of the plant's own
    /// wake-up (time-triggered: sleep-then-spin; otherwise a plain absolute sleep)
    /// under the same scheduling, measured in this run.
    fn jitter_against_timer_floor(&self) -> Vec<Goal> {
        let rows = self.0;
        rows.iter()
            .filter(|r| r.transport == REALTIME && r.rate_hz == Some(1000) && !behind_wire(r))
            .map(|r| {
                let (method, label) = if r.wait == "time_triggered" {
                    ("sleep_then_spin", "sleep-then-spin")
                } else {
                    ("clock_nanosleep", "plain-sleep")
                };
                let floor = rows.iter().find(|t| {
                    t.transport == "timer floor"
                        && t.wait == method
                        && t.rate_hz == Some(1000)
                        && is_fifo(&t.load) == is_fifo(&r.load)
                });
                let value = r.p99_ns.zip(floor.and_then(|f| f.p99_ns)).map(|(c, t)| {
                    let ratio = c as f64 / t.max(1) as f64;
                    (format!("{} vs {}: {ratio:.2}×", us(c), us(t)), ratio <= 1.2)
                });
                Goal::check(
                    format!(
                        "1 kHz realtime period jitter p99 ≤ 1.2 × {label} timer floor p99 ({}, {}{})",
                        r.wait,
                        r.load,
                        if r.placement.contains("awake") {
                            ", a core kept awake"
                        } else {
                            ""
                        }
                    ),
                    value,
                    || {
                        if r.p99_ns.is_none() {
                            why(Some(r), "realtime")
                        } else {
                            why(floor, &format!("{label} timer floor"))
                        }
                    },
                )
            })
            .collect()
    }

    /// The time-triggered cell (the shipped realtime configs): jitter p50 at 1
    /// kHz, then per rate its round trip (absolute, and against raw iceoryx2
    /// busy-polling one per core) and its controller's compute.
    fn time_triggered(&self) -> Vec<Goal> {
        let tt1 = self.realtime(1000, "time_triggered");
        let mut goals = vec![Goal::check(
            "1 kHz realtime period jitter p50 ≤ 2 µs (time_triggered)".into(),
            tt1.and_then(|r| r.p50_ns).map(|p| (us(p), p <= 2_000)),
            || why(tt1, "1 kHz time_triggered"),
        )];
        let busy_poll = self.0.iter().find(|r| {
            r.transport == "iceoryx2"
                && r.wait == "spin"
                && r.placement == "one per core"
                && r.load == "idle"
        });
        for hz in [1000, 10_000] {
            let tt = self.realtime(hz, "time_triggered");
            let rate = rate_name(hz);
            let rt_p99 = tt.and_then(|r| r.round_trip).map(|s| s.p99_ns);
            goals.push(Goal::check(
                format!("realtime round trip p99 ≤ 10 µs (time_triggered, {rate})"),
                rt_p99.map(|p| (us(p), p <= 10_000)),
                || why(tt, &format!("{rate} time_triggered")),
            ));
            goals.push(Goal::check(
                format!(
                    "realtime round trip p99 ≤ 1.25 × raw iceoryx2 busy-poll one-per-core p99 (time_triggered, {rate})"
                ),
                rt_p99.zip(busy_poll.and_then(|r| r.p99_ns)).map(|(c, b)| {
                    let ratio = c as f64 / b.max(1) as f64;
                    (format!("{} vs {}: {ratio:.2}×", us(c), us(b)), ratio <= 1.25)
                }),
                || {
                    if rt_p99.is_none() {
                        why(tt, &format!("{rate} time_triggered"))
                    } else {
                        why(busy_poll, "iceoryx2 spin one-per-core idle")
                    }
                },
            ));
            goals.push(Goal::check(
                format!("realtime controller compute p99 ≤ 2 µs (time_triggered, {rate})"),
                tt.and_then(|r| r.controller_compute).map(|s| {
                    (
                        format!("{:.3} µs", s.p99_ns as f64 / 1e3),
                        s.p99_ns <= 2_000,
                    )
                }),
                || why(tt, &format!("{rate} time_triggered")),
            ));
        }
        goals
    }

    /// The 1 kHz time-triggered cell with the plant behind the UDP bridge and the
    /// drive emulator, beside the direct one: what the wire adds (reported, no
    /// bound).
    fn through_the_wire(&self) -> Goal {
        let udp = self.0.iter().find(|r| {
            r.transport == REALTIME
                && r.rate_hz == Some(1000)
                && r.wait == "time_triggered"
                && behind_wire(r)
        });
        let tt1 = self.realtime(1000, "time_triggered");
        let udp_p99 = udp.and_then(|r| r.round_trip).map(|s| s.p99_ns);
        let direct_p99 = tt1.and_then(|r| r.round_trip).map(|s| s.p99_ns);
        Goal::check(
            "1 kHz realtime round trip p99 through the UDP bridge + drive emulator vs direct, side by side: reported (time_triggered)".into(),
            udp_p99.zip(direct_p99).map(|(u, d)| {
                let ratio = u as f64 / d.max(1) as f64;
                let wire = udp
                    .and_then(|r| r.device_round_trip)
                    .map_or("no wire round trip".to_string(), |w| {
                        format!("wire p99 {}", us(w.p99_ns))
                    });
                let lost = udp.and_then(|r| r.device_answers_lost).unwrap_or(0);
                (
                    format!(
                        "{} vs {}: {ratio:.2}× ({wire}, {lost} answers lost)",
                        us(u),
                        us(d)
                    ),
                    true,
                )
            }),
            || {
                if udp_p99.is_none() {
                    why(udp, "1 kHz time_triggered UDP bridge")
                } else {
                    why(tt1, "1 kHz time_triggered")
                }
            },
        )
    }

    /// The share of cycles on time of the 10 kHz time-triggered cell.
    fn on_time_at_10_khz(&self) -> Goal {
        let tt10 = self.realtime(10_000, "time_triggered");
        Goal::check(
            "10 kHz realtime: ≥ 99 % of cycles on time (time_triggered)".into(),
            tt10.and_then(|r| {
                let share = r.on_time_share?;
                Some((
                    format!(
                        "{:.2} % ({} cycles: {} skipped, {} command misses)",
                        share * 100.0,
                        r.cycles_expected.unwrap_or(0),
                        r.skipped_cycles.unwrap_or(0),
                        r.command_misses.unwrap_or(0)
                    ),
                    share >= 0.99,
                ))
            }),
            || why(tt10, "10 kHz time_triggered"),
        )
    }

    /// The controller's compute p99 of the worst row that has one.
    fn worst_compute(&self) -> Option<Goal> {
        let (c, r) = self
            .0
            .iter()
            .filter_map(|r| r.compute_p99_ns.map(|c| (c, r)))
            .max_by_key(|(c, _)| *c)?;
        Some(Goal {
            goal: "controller compute time p99 ≤ 2 µs (worst run)".into(),
            measured: format!("{:.3} µs ({})", c as f64 / 1e3, r.describe()),
            met: c <= 2_000,
        })
    }

    /// No sample lost by the logger in any cell run (and some ran).
    fn nothing_lost(&self) -> Goal {
        let lost: u64 = self.0.iter().filter_map(|r| r.lost).sum();
        let runs = self.0.iter().filter(|r| r.lost.is_some()).count();
        Goal {
            goal: "zero samples lost by the logger in every benchmark run".into(),
            measured: format!("{lost} lost over {runs} cell runs"),
            met: lost == 0 && runs > 0,
        }
    }
}

/// The whole benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Where it ran.
    pub machine: Machine,
    /// Round trips per ping-pong and cell case.
    pub round_trips: u64,
    /// Every case.
    pub rows: Vec<Row>,
    /// The throughput rows.
    pub wall: Vec<WallRow>,
    /// The least the lockstep row could take here.
    pub floor: LockstepFloor,
    /// The goals, checked.
    pub goals: Vec<Goal>,
}

impl Report {
    /// Fills the ratio columns: each ping-pong and lockstep cell row against the
    /// raw iceoryx2 row and the lockstep cell row of the same strategy, placement
    /// and load; then judges the goals.
    pub fn compute_ratios(&mut self) {
        self.fill_ratios();
        self.goals = Goal::evaluate(&self.rows);
        self.goals.extend(wall_goals(&self.wall, &self.floor));
    }

    /// The report as markdown tables (µs): the ping-pong, lockstep cell and timer
    /// rows; the realtime cell rows; the throughput rows and the lockstep floor;
    /// the goals.
    #[must_use]
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "Machine: {} cores, kernel {}, {}; {} round trips per case.\n\n",
            self.machine.cores, self.machine.kernel, self.machine.cpu_model, self.round_trips
        );
        self.rows_table(&mut s);
        self.transports_table(&mut s);
        self.realtime_table(&mut s);
        self.wall_table(&mut s);
        s.push_str("\n| goal | measured | met |\n|---|---|---|\n");
        for g in &self.goals {
            let _ = writeln!(
                s,
                "| {} | {} | {} |",
                g.goal,
                g.measured.replace('|', "/"),
                if g.met { "yes" } else { "**no**" }
            );
        }
        s
    }

    /// The ping-pong, lockstep cell and timer rows, into `s`.
    fn rows_table(&self, s: &mut String) {
        s.push_str("| transport | wait | placement | load | p50 µs | p99 µs | p99.9 µs | max µs | count | p99 / iceoryx2 | note |\n");
        s.push_str("|---|---|---|---|---|---|---|---|---|---|---|\n");
        for r in self
            .rows
            .iter()
            .filter(|r| r.transport != REALTIME && !r.is_other_stack())
        {
            let mut note = Vec::new();
            if let Some(hz) = r.rate_hz {
                note.push(rate_name(hz));
            }
            if let Some(m) = r.spin_margin_ns {
                note.push(format!("margin {:.0} µs", m as f64 / 1e3));
            }
            if let Some(o) = r.overruns {
                note.push(format!(
                    "overruns {o} ({} deadlines skipped)",
                    r.skipped_cycles.unwrap_or(0)
                ));
            }
            if let Some(m) = r.command_misses {
                note.push(format!("command misses {m}"));
            }
            if let Some(c) = r.compute_p99_ns {
                note.push(format!("compute p99 {:.2} µs", c as f64 / 1e3));
            }
            note.extend(r.note.clone());
            if let Some(e) = &r.error {
                note.push(format!("failed: {e}"));
            }
            if let Some(g) = &r.granted {
                note.push(format!("granted {g}"));
            }
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} |",
                r.transport,
                r.wait,
                r.placement,
                r.load,
                percentile_cells(r.percentiles()),
                r.count.map_or("-".into(), |c| c.to_string()),
                r.ratio_p99_vs_iceoryx2
                    .map_or("-".into(), |x| format!("{x:.2}")),
                note.join("; ").replace('|', "/")
            );
        }
    }

    /// The realtime cell rows, into `s` (nothing if there are none).
    fn realtime_table(&self, s: &mut String) {
        let realtime: Vec<&Row> = self
            .rows
            .iter()
            .filter(|r| r.transport == REALTIME)
            .collect();
        if realtime.is_empty() {
            return;
        }
        s.push_str("\nRealtime cell (plant's period jitter, round trip state → command at the plant, controller compute; µs; a plant behind a wire: the wire's round trip, torque sent → state back, in the note):\n\n");
        s.push_str("| rate | wait | placement | scheduling | jitter p50 | jitter p99 | jitter p99.9 | jitter max | round trip p50 | round trip p99 | round trip p99.9 | round trip max | compute p50 | compute p99 | compute max | overruns | skipped | command misses | cycles | on time | note |\n");
        s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        let count = |v: Option<u64>| v.map_or("-".to_string(), |v| v.to_string());
        for r in realtime {
            let rt = r.round_trip;
            let cc = r.controller_compute;
            let mut note = Vec::new();
            if let Some(w) = r.device_round_trip {
                note.push(format!(
                    "wire p50/p99 {:.1}/{:.1} µs, {} answers lost",
                    w.p50_ns as f64 / 1e3,
                    w.p99_ns as f64 / 1e3,
                    r.device_answers_lost.unwrap_or(0)
                ));
            } else if let Some(l) = r.device_answers_lost {
                note.push(format!("{l} answers lost"));
            }
            note.extend(r.note.iter().cloned());
            if let Some(e) = &r.error {
                note.push(format!("failed: {e}"));
            }
            if let Some(l) = r.lost.filter(|l| *l > 0) {
                note.push(format!("{l} samples lost"));
            }
            if let Some(g) = &r.granted {
                note.push(format!("granted {g}"));
            }
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                r.rate_hz.map_or("-".into(), rate_name),
                r.wait,
                r.placement,
                r.load,
                percentile_cells(r.percentiles()),
                percentile_cells(percentiles_of(rt)),
                micros(cc.map(|x| x.p50_ns)),
                micros(cc.map(|x| x.p99_ns)),
                micros(cc.map(|x| x.max_ns)),
                count(r.overruns),
                count(r.skipped_cycles),
                count(r.command_misses),
                count(r.cycles_expected),
                r.on_time_share
                    .map_or("-".into(), |x| format!("{:.2} %", x * 100.0)),
                note.join("; ").replace('|', "/")
            );
        }
    }

    /// The throughput rows and the lockstep floor, into `s` (nothing if there
    /// are none).
    fn wall_table(&self, s: &mut String) {
        if self.wall.is_empty() {
            return;
        }
        s.push_str(
            "\n| command | iterations | wall per round (s) | median (s) | CPU median (s) | note |\n|---|---|---|---|---|---|\n",
        );
        let med = |v: &[f64]| median(v).map_or("-".into(), |m| format!("{m:.2}"));
        for w in &self.wall {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} |",
                w.command,
                w.iterations
                    .map_or("as configured".into(), |n| n.to_string()),
                two_decimals(&w.seconds),
                med(&w.seconds),
                med(&w.cpu_seconds),
                w.error.as_deref().unwrap_or("").replace('|', "/")
            );
        }
        s.push('\n');
        s.push_str(&self.floor.line(&self.wall));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(command: &str, seconds: &[f64]) -> WallRow {
        WallRow {
            command: command.into(),
            seconds: seconds.to_vec(),
            cpu_seconds: vec![1.0; seconds.len()],
            ..WallRow::default()
        }
    }

    /// A floor of 200 000 cycles × 20 µs: 4 s.
    fn floor() -> LockstepFloor {
        LockstepFloor {
            cycles: 200_000,
            plant_period_ns: Some(12_000),
            hand_off_ns: Some(8_000),
            error: None,
        }
    }

    #[test]
    fn the_throughput_goals_are_the_median_of_the_round_by_round_ratios() {
        // sim / bare: 1.11, 1.38, 1.06: the median of the per-round ratios, not
        // the ratio of the medians (1.18). run / floor (4 s): 1.25, 1.75, 1.00.
        let wall = [
            row(WALL_SIM, &[2.0, 2.2, 1.8]),
            row(WALL_SIM_BARE, &[1.8, 1.6, 1.7]),
            row(WALL_RUN, &[5.0, 7.0, 4.0]),
        ];
        let goals = wall_goals(&wall, &floor());
        assert_eq!(goals.len(), 2);
        assert!(
            goals[0]
                .goal
                .starts_with("sim ≤ 1.2 × sim, [output] mcap = false")
        );
        assert_eq!(goals[0].measured, "1.11 (rounds 1.11, 1.38, 1.06)");
        assert!(goals[0].met);
        assert!(
            goals[1]
                .goal
                .starts_with("lockstep run ≤ 1.3 × the lockstep floor (wall time"),
            "{}",
            goals[1].goal
        );
        assert_eq!(
            goals[1].measured,
            "1.25 (rounds 1.25, 1.75, 1.00; floor 4.00 s)"
        );
        assert!(goals[1].met);
        let slower = [
            row(WALL_SIM, &[2.0]),
            row(WALL_SIM_BARE, &[1.0]),
            row(WALL_RUN, &[5.3]),
        ];
        assert!(wall_goals(&slower, &floor()).iter().all(|g| !g.met));
    }

    #[test]
    fn a_failed_or_missing_round_leaves_the_goal_unmeasured_with_the_reason() {
        let mut failed = row(WALL_RUN, &[]);
        failed.error = Some("round 1: exit status: 1: fault".into());
        let goals = wall_goals(
            &[row(WALL_SIM, &[1.1]), row(WALL_SIM_BARE, &[1.0]), failed],
            &floor(),
        );
        assert!(goals[0].met);
        assert!(!goals[1].met);
        assert_eq!(
            goals[1].measured,
            "not measured: round 1: exit status: 1: fault"
        );
        let goals = wall_goals(
            &[row(WALL_SIM, &[2.0, 2.0]), row(WALL_SIM_BARE, &[1.0])],
            &floor(),
        );
        assert!(goals[0].measured.starts_with("not measured: no sim"));
        assert!(
            goals[1]
                .measured
                .starts_with("not measured: no run, lockstep")
        );
        // The run measured, the floor not: the floor's reason.
        let no_floor = LockstepFloor {
            hand_off_ns: None,
            error: Some("the hand-off: round trip 7 lost".into()),
            ..floor()
        };
        let goals = wall_goals(&[row(WALL_RUN, &[5.0])], &no_floor);
        assert!(!goals[1].met);
        assert_eq!(
            goals[1].measured,
            "not measured: the lockstep floor: the hand-off: round trip 7 lost"
        );
    }

    #[test]
    fn the_lockstep_floor_is_cycles_times_a_period_and_a_hand_off_and_says_what_is_missing() {
        let floor = LockstepFloor {
            cycles: 200_000,
            plant_period_ns: Some(11_000),
            hand_off_ns: Some(7_000),
            error: None,
        };
        // 200 000 × 18 µs.
        assert!((floor.seconds().unwrap() - 3.6).abs() < 1e-9);
        let line = floor.line(&[
            row(WALL_SIM, &[1.9, 1.8, 2.0]),
            row(WALL_RUN, &[6.0, 6.1, 5.9]),
        ]);
        assert!(
            line.contains("means) = 3.60 s, 1.89 × `sim` (1.90 s)"),
            "{line}"
        );
        // (6.0 − 3.6) s over 200 000 cycles.
        assert!(
            line.contains("took 6.00 s, 12.0 µs a cycle above it"),
            "{line}"
        );
        let none = LockstepFloor {
            hand_off_ns: None,
            error: Some("the hand-off: round trip 7 lost".into()),
            ..floor
        };
        assert_eq!(none.seconds(), None);
        assert!(
            none.line(&[])
                .contains("not measured (the hand-off: round trip 7 lost)")
        );
    }

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
    }
}
