//! The benchmark's rows, its goals and how they print.

use std::fmt::Write as _;

use deltacell_node::LatencySummary;
use serde::Serialize;

/// One measured case.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Row {
    /// `iceoryx2`, `socket`, `cell`, `timer floor`, `cell realtime jitter`, `cyclictest`.
    pub transport: String,
    /// Wait strategy (or how the timer sleeps).
    pub wait: String,
    /// Core placement.
    pub placement: String,
    /// `idle` or `load on cpu 1` (or the scheduling class, for the timer rows).
    pub load: String,
    /// Median (ns).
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
    /// (`cell` and `socket` rows).
    pub ratio_p99_vs_iceoryx2: Option<f64>,
    /// Controller compute time p99 (cell rows, ns).
    pub compute_p99_ns: Option<u64>,
    /// Samples lost by the logger (cell rows).
    pub lost: Option<u64>,
    /// Deadline misses (realtime cell rows).
    pub deadline_misses: Option<u64>,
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

    pub(crate) fn set(&mut self, s: &LatencySummary) {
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

impl Goal {
    pub(crate) fn evaluate(rows: &[Row]) -> Vec<Goal> {
        let mut goals = Vec::new();
        for r in rows
            .iter()
            .filter(|r| r.transport == "cell" && r.ratio_p99_vs_iceoryx2.is_some())
        {
            let ratio = r.ratio_p99_vs_iceoryx2.unwrap_or(f64::INFINITY);
            goals.push(Goal {
                goal: format!(
                    "cell cycle p99 ≤ 1.25 × raw iceoryx2 p99 ({}, {}, {})",
                    r.wait, r.placement, r.load
                ),
                measured: format!("{ratio:.2}×"),
                met: ratio <= 1.25,
            });
        }
        for sched in ["SCHED_OTHER", "SCHED_FIFO 80"] {
            let timer = rows
                .iter()
                .find(|r| r.transport == "timer floor" && r.load == sched)
                .and_then(|r| r.p99_ns);
            let cell = rows
                .iter()
                .find(|r| r.transport == "cell realtime jitter" && r.load == sched)
                .and_then(|r| r.p99_ns);
            if let (Some(t), Some(c)) = (timer, cell) {
                let ratio = c as f64 / t as f64;
                goals.push(Goal {
                    goal: format!("realtime period jitter p99 ≤ 1.2 × timer floor p99 ({sched})"),
                    measured: format!(
                        "{:.1} µs vs {:.1} µs: {ratio:.2}×",
                        c as f64 / 1e3,
                        t as f64 / 1e3
                    ),
                    met: ratio <= 1.2,
                });
            }
        }
        let compute = rows.iter().filter_map(|r| r.compute_p99_ns).max();
        if let Some(c) = compute {
            goals.push(Goal {
                goal: "controller compute time p99 ≤ 2 µs (worst run)".into(),
                measured: format!("{:.2} µs", c as f64 / 1e3),
                met: c <= 2_000,
            });
        }
        let lost: u64 = rows.iter().filter_map(|r| r.lost).sum();
        let runs = rows.iter().filter(|r| r.lost.is_some()).count();
        goals.push(Goal {
            goal: "zero samples lost by the logger in every benchmark run".into(),
            measured: format!("{lost} lost over {runs} cell runs"),
            met: lost == 0 && runs > 0,
        });
        goals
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
    /// The goals, checked.
    pub goals: Vec<Goal>,
}

impl Report {
    /// Fills the ratio columns: each cell and socket row against the raw iceoryx2
    /// row of the same strategy, placement and load.
    pub fn compute_ratios(&mut self) {
        let raw: Vec<(String, String, String, Option<u64>)> = self
            .rows
            .iter()
            .filter(|r| r.transport == "iceoryx2")
            .map(|r| {
                (
                    r.wait.clone(),
                    r.placement.clone(),
                    r.load.clone(),
                    r.p99_ns,
                )
            })
            .collect();
        for r in self
            .rows
            .iter_mut()
            .filter(|r| r.transport == "cell" || r.transport == "socket")
        {
            if let Some((_, _, _, Some(base))) = raw
                .iter()
                .find(|(w, p, l, _)| *w == r.wait && *p == r.placement && *l == r.load)
                && let Some(p99) = r.p99_ns
            {
                r.ratio_p99_vs_iceoryx2 = Some(p99 as f64 / *base as f64);
            }
        }
        self.goals = Goal::evaluate(&self.rows);
    }

    /// The report as a markdown table (µs).
    #[must_use]
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "Machine: {} cores, kernel {}, {}; {} round trips per case.\n\n",
            self.machine.cores, self.machine.kernel, self.machine.cpu_model, self.round_trips
        );
        s.push_str("| transport | wait | placement | load | p50 µs | p99 µs | p99.9 µs | max µs | count | p99 / iceoryx2 | note |\n");
        s.push_str("|---|---|---|---|---|---|---|---|---|---|---|\n");
        let us = |v: Option<u64>| v.map_or("-".to_string(), |v| format!("{:.1}", v as f64 / 1e3));
        for r in &self.rows {
            let mut note = r
                .error
                .clone()
                .map(|e| format!("failed: {e}"))
                .or_else(|| r.note.clone())
                .unwrap_or_default();
            if let Some(m) = r.deadline_misses {
                let _ = write!(note, "deadline misses {m}");
            }
            if let Some(c) = r.compute_p99_ns {
                let _ = write!(
                    note,
                    "{}compute p99 {:.2} µs",
                    if note.is_empty() { "" } else { "; " },
                    c as f64 / 1e3
                );
            }
            if let Some(g) = &r.granted {
                let _ = write!(note, "; granted {g}");
            }
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                r.transport,
                r.wait,
                r.placement,
                r.load,
                us(r.p50_ns),
                us(r.p99_ns),
                us(r.p999_ns),
                us(r.max_ns),
                r.count.map_or("-".into(), |c| c.to_string()),
                r.ratio_p99_vs_iceoryx2
                    .map_or("-".into(), |x| format!("{x:.2}")),
                note.replace('|', "/")
            );
        }
        s.push_str("\n| goal | measured | met |\n|---|---|---|\n");
        for g in &self.goals {
            let _ = writeln!(
                s,
                "| {} | {} | {} |",
                g.goal,
                g.measured,
                if g.met { "yes" } else { "**no**" }
            );
        }
        s
    }
}
