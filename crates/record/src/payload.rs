//! What one MCAP message holds: the JSON payload of each topic (mirroring the wire
//! sample, less its clock) and the JSON Schema a viewer decodes it with.
//!
//! A payload holds what the sample says about the robot and the cycle. The wall
//! clock goes into the MCAP message's times instead: `stamp.time_ns` is its
//! publish time. The per-cycle timing fields (wake-up lateness, compute time, round
//! trips) and the link's counters are in the payload of a realtime run only, where
//! they are what the record is for; in `sim` and lockstep they are absent (the
//! latter's are summarised in `latency.json`), so that a lockstep run's payloads are
//! byte for byte those of `deltacell sim`.

use deltacell_msgs::{Applied, Command, PlantState, Role, RoleState, Setpoint, Status};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

/// `plant/state`: the plant's measurement at the start of cycle `cycle`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StateMsg {
    /// Controller run of the session (0-based).
    pub run: u32,
    /// Cycle within the run, from 0.
    pub cycle: u64,
    /// Publication sequence number on the topic within the run.
    pub seq: u64,
    /// Iteration k, from 1.
    pub iteration: u32,
    /// Sample i within the iteration, from 0.
    pub sample: u32,
    /// Time into the iteration (s).
    pub t: f64,
    /// Joint angles (rad).
    pub q: [f64; 3],
    /// Joint velocities (rad/s).
    pub qd: [f64; 3],
    /// 0 on schedule; 1 first cycle of an overrun, 2 further ones, 3 state not
    /// delivered by the device.
    pub skipped: u32,
    /// Realtime only: the plant's wake-up minus the cycle's deadline (ns).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wake_late_ns: Option<i64>,
}

/// `trajectory/setpoint`: the reference of cycle `cycle`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SetpointMsg {
    /// Controller run of the session (0-based).
    pub run: u32,
    /// Cycle within the run, from 0.
    pub cycle: u64,
    /// Publication sequence number on the topic within the run.
    pub seq: u64,
    /// Iteration k, from 1.
    pub iteration: u32,
    /// Sample i within the iteration, from 0.
    pub sample: u32,
    /// Time into the iteration (s).
    pub t: f64,
    /// q_d (rad).
    pub q: [f64; 3],
    /// q̇_d (rad/s).
    pub qd: [f64; 3],
    /// q̈_d (rad/s²).
    pub qdd: [f64; 3],
    /// x_d, platform position (m).
    pub x: [f64; 3],
}

/// `controller/command`: the torque the controller computed for cycle `cycle`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CommandMsg {
    /// Controller run of the session (0-based).
    pub run: u32,
    /// Cycle it answers.
    pub cycle: u64,
    /// Publication sequence number on the topic within the run.
    pub seq: u64,
    /// Iteration k, from 1.
    pub iteration: u32,
    /// Sample i within the iteration, from 0.
    pub sample: u32,
    /// Joint torques commanded (N·m).
    pub tau: [f64; 3],
    /// Realtime only: time the control law took (ns).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compute_ns: Option<u64>,
}

/// `plant/applied`: what the plant did with cycle `cycle`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AppliedMsg {
    /// Controller run of the session (0-based).
    pub run: u32,
    /// Cycle.
    pub cycle: u64,
    /// Publication sequence number on the topic within the run.
    pub seq: u64,
    /// Iteration k, from 1.
    pub iteration: u32,
    /// Sample i within the iteration, from 0.
    pub sample: u32,
    /// Torque applied over the period, after clipping (N·m).
    pub tau: [f64; 3],
    /// 1 if the command was clipped at the torque limit.
    pub limited: u32,
    /// 1 if the command missed its deadline (the last one was held).
    pub command_missed: u32,
    /// 1 if the cycle was skipped by an overrun (the held command was applied).
    pub skipped: u32,
    /// 1 if the device's answer to this cycle was lost.
    pub device_lost: u32,
    /// Realtime only: state published → command received (ns).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub round_trip_ns: Option<u64>,
    /// Realtime only: the controller's publication time of the command applied
    /// (CLOCK_MONOTONIC, ns).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command_sent_ns: Option<u64>,
    /// Realtime only: torque sent to a device behind a link → its answer (ns).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device_round_trip_ns: Option<u64>,
    /// Realtime only: the link's events this cycle, `[crc_failures, malformed,
    /// wrong_cycle, stale, retransmits]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link: Option<[u32; 5]>,
}

/// `status`: a role's heartbeat and report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusMsg {
    /// Which role (`plant`, `controller`, `trajectory`, `logger`).
    pub role: String,
    /// Its process id.
    pub pid: u32,
    /// Increases with every status of the role.
    pub seq: u64,
    /// `starting`, `ready`, `running`, `finished`, `safe_stop` or `stopped`.
    pub state: String,
    /// The run it is in (or last was).
    pub run: u32,
    /// Last cycle it handled in that run.
    pub cycle: u64,
    /// Cycles of the run it has completed (its progress).
    pub done: u64,
    /// Plant: states published in the run.
    pub published: u64,
    /// Logger: items its record writer has written.
    pub written: u64,
    /// Logger: samples lost so far.
    pub lost: u64,
    /// Plant: command misses in this run.
    pub command_misses: u64,
    /// Plant: overruns in this run.
    pub overruns: u64,
    /// Plant: cycles skipped by them.
    pub skipped_cycles: u64,
    /// Timer slack granted (ns), −1 not requested, −2 refused.
    pub granted_slack_ns: i64,
    /// CPU pinned to, −1 not requested, −2 refused.
    pub granted_cpu: i32,
    /// SCHED_FIFO priority, −1 not requested, −2 refused.
    pub granted_fifo: i32,
    /// mlockall: −1 not requested, 0 refused, 1 granted.
    pub granted_mlock: i32,
    /// Core kept awake, −1 not requested, −2 refused.
    pub granted_awake: i32,
    /// Logger: last completed iteration.
    pub last_iteration: u32,
    /// RMSE x of it (mm).
    pub last_rmse_x_mm: f64,
    /// RMSE z of it (mm).
    pub last_rmse_z_mm: f64,
    /// Why it stopped, if it did.
    pub detail: String,
}

impl StateMsg {
    /// The payload of `s`; `realtime` adds its timing.
    #[must_use]
    pub fn of(s: &PlantState, realtime: bool) -> Self {
        Self {
            run: s.stamp.run,
            cycle: s.stamp.cycle,
            seq: s.stamp.seq,
            iteration: s.stamp.iteration,
            sample: s.stamp.sample,
            t: s.t,
            q: s.q,
            qd: s.qd,
            skipped: s.skipped,
            wake_late_ns: realtime.then_some(s.wake_late_ns),
        }
    }
}

impl SetpointMsg {
    /// The payload of `s`.
    #[must_use]
    pub fn of(s: &Setpoint) -> Self {
        Self {
            run: s.stamp.run,
            cycle: s.stamp.cycle,
            seq: s.stamp.seq,
            iteration: s.stamp.iteration,
            sample: s.stamp.sample,
            t: s.t,
            q: s.q,
            qd: s.qd,
            qdd: s.qdd,
            x: s.x,
        }
    }
}

impl CommandMsg {
    /// The payload of `s`; `realtime` adds its timing.
    #[must_use]
    pub fn of(s: &Command, realtime: bool) -> Self {
        Self {
            run: s.stamp.run,
            cycle: s.stamp.cycle,
            seq: s.stamp.seq,
            iteration: s.stamp.iteration,
            sample: s.stamp.sample,
            tau: s.tau,
            compute_ns: realtime.then_some(s.compute_ns),
        }
    }
}

impl AppliedMsg {
    /// The payload of `s`; `realtime` adds its timing and link counters.
    #[must_use]
    pub fn of(s: &Applied, realtime: bool) -> Self {
        let l = &s.link;
        Self {
            run: s.stamp.run,
            cycle: s.stamp.cycle,
            seq: s.stamp.seq,
            iteration: s.stamp.iteration,
            sample: s.stamp.sample,
            tau: s.tau,
            limited: s.limited,
            command_missed: s.command_missed,
            skipped: s.skipped,
            device_lost: s.device_lost,
            round_trip_ns: realtime.then_some(s.round_trip_ns),
            command_sent_ns: realtime.then_some(s.command_sent_ns),
            device_round_trip_ns: realtime.then_some(s.device_round_trip_ns),
            link: realtime.then_some([
                l.crc_failures,
                l.malformed,
                l.wrong_cycle,
                l.stale,
                l.retransmits,
            ]),
        }
    }
}

/// A role state's name in the record.
#[must_use]
pub fn state_name(s: RoleState) -> &'static str {
    match s {
        RoleState::Starting => "starting",
        RoleState::Ready => "ready",
        RoleState::Running => "running",
        RoleState::Finished => "finished",
        RoleState::SafeStop => "safe_stop",
        RoleState::Stopped => "stopped",
    }
}

impl StatusMsg {
    /// The payload of `s` (its `time_ns` is the message's publish time).
    #[must_use]
    pub fn of(s: &Status) -> Self {
        Self {
            role: Role::name(s.role).to_string(),
            pid: s.pid,
            seq: s.seq,
            state: state_name(s.state).to_string(),
            run: s.run,
            cycle: s.cycle,
            done: s.done,
            published: s.published,
            written: s.written,
            lost: s.lost,
            command_misses: s.command_misses,
            overruns: s.overruns,
            skipped_cycles: s.skipped_cycles,
            granted_slack_ns: s.granted_slack_ns,
            granted_cpu: s.granted_cpu,
            granted_fifo: s.granted_fifo,
            granted_mlock: s.granted_mlock,
            granted_awake: s.granted_awake,
            last_iteration: s.last_iteration,
            last_rmse_x_mm: s.last_rmse_x_mm,
            last_rmse_z_mm: s.last_rmse_z_mm,
            detail: s.detail(),
        }
    }
}

fn int(description: &str) -> Value {
    json!({"type": "integer", "description": description})
}

// JSON has no NaN or infinity: a non-finite value (a NaN command, which the
// plant refuses) is written as null. The schemas say `number` all the same:
// viewers build their field lists from single-type schemas.
fn num(description: &str) -> Value {
    json!({"type": "number", "description": description})
}

fn text(description: &str) -> Value {
    json!({"type": "string", "description": description})
}

fn vec3(description: &str) -> Value {
    json!({
        "type": "array", "minItems": 3, "maxItems": 3,
        "items": {"type": "number"}, "description": description,
    })
}

/// The stamp's fields every cycle topic starts with.
fn stamped(title: &str, description: &str, fields: &[(&str, Value)], optional: &[&str]) -> Value {
    let mut props = serde_json::Map::new();
    let base = [
        ("run", int("controller run of the session, from 0")),
        (
            "cycle",
            int("cycle within the run, from 0: (iteration − 1)·N + sample"),
        ),
        (
            "seq",
            int("publication sequence number on this topic within the run, from 0"),
        ),
        ("iteration", int("iteration k, from 1")),
        ("sample", int("sample i within the iteration, from 0")),
    ];
    let mut required = Vec::new();
    for (k, v) in base.into_iter().chain(fields.iter().cloned()) {
        if !optional.contains(&k) {
            required.push(json!(k));
        }
        props.insert(k.to_string(), v);
    }
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": props,
        "required": required,
    })
}

/// The JSON Schema of each topic, in [`crate::TOPICS`] order, with its name.
#[must_use]
pub fn schemas() -> [(&'static str, Value); 5] {
    let rt = " (realtime runs only)";
    let state = stamped(
        "deltacell.PlantState",
        "The plant's measurement at the start of the cycle. Message log time: the cycle's time; publish time: the plant's clock.",
        &[
            ("t", num("time into the iteration (s)")),
            ("q", vec3("joint angles (rad)")),
            ("qd", vec3("joint velocities (rad/s)")),
            (
                "skipped",
                int(
                    "0 on schedule; 1 first cycle of an overrun, 2 further cycles it covered, 3 state not delivered by the device",
                ),
            ),
            (
                "wake_late_ns",
                int(&format!(
                    "the plant's wake-up minus the cycle's deadline (ns){rt}"
                )),
            ),
        ],
        &["wake_late_ns"],
    );
    let setpoint = stamped(
        "deltacell.Setpoint",
        "The reference of the cycle, published ahead of need by the trajectory.",
        &[
            ("t", num("time into the iteration (s)")),
            ("q", vec3("q_d, reference joint angles (rad)")),
            ("qd", vec3("reference joint velocities (rad/s)")),
            ("qdd", vec3("reference joint accelerations (rad/s²)")),
            ("x", vec3("x_d, reference platform position (m)")),
        ],
        &[],
    );
    let command = stamped(
        "deltacell.Command",
        "The torque the controller computed for the cycle.",
        &[
            ("tau", vec3("joint torques commanded (N·m)")),
            (
                "compute_ns",
                int(&format!("time the control law took (ns){rt}")),
            ),
        ],
        &["compute_ns"],
    );
    let applied = stamped(
        "deltacell.Applied",
        "What the plant applied over the cycle's period, and the cycle's flags.",
        &[
            ("tau", vec3("torque applied after clipping (N·m)")),
            (
                "limited",
                int("1 if the command was clipped at the torque limit"),
            ),
            (
                "command_missed",
                int("1 if the command missed its deadline (the last one was held)"),
            ),
            (
                "skipped",
                int("1 if an overrun skipped the cycle (the held command was applied)"),
            ),
            (
                "device_lost",
                int("1 if the device's answer to this cycle was lost"),
            ),
            (
                "round_trip_ns",
                int(&format!("state published → command received (ns){rt}")),
            ),
            (
                "command_sent_ns",
                int(&format!(
                    "the controller's publication time of the command applied, CLOCK_MONOTONIC (ns){rt}"
                )),
            ),
            (
                "device_round_trip_ns",
                int(&format!(
                    "torque sent to a device behind a link → its answer (ns){rt}"
                )),
            ),
            (
                "link",
                json!({
                    "type": "array", "minItems": 5, "maxItems": 5, "items": {"type": "integer"},
                    "description": format!("the link's events this cycle: crc_failures, malformed, wrong_cycle, stale, retransmits{rt}"),
                }),
            ),
        ],
        &[
            "round_trip_ns",
            "command_sent_ns",
            "device_round_trip_ns",
            "link",
        ],
    );
    let mut props = serde_json::Map::new();
    let fields = [
        ("role", text("plant, controller, trajectory or logger")),
        ("pid", int("process id")),
        ("seq", int("increases with every status of the role")),
        (
            "state",
            text("starting, ready, running, finished, safe_stop or stopped"),
        ),
        ("run", int("the run it is in, or last was")),
        ("cycle", int("last cycle it handled in that run")),
        (
            "done",
            int("cycles of the run it has completed: its progress"),
        ),
        ("published", int("plant: states published in the run")),
        (
            "written",
            int("logger: items its record writer has written"),
        ),
        (
            "lost",
            int("logger: samples lost so far, by sequence number"),
        ),
        ("command_misses", int("plant: command misses in this run")),
        ("overruns", int("plant: overruns in this run")),
        (
            "skipped_cycles",
            int("plant: cycles skipped by those overruns"),
        ),
        (
            "granted_slack_ns",
            int("timer slack granted (ns), −1 not requested, −2 refused"),
        ),
        (
            "granted_cpu",
            int("CPU pinned to, −1 not requested, −2 refused"),
        ),
        (
            "granted_fifo",
            int("SCHED_FIFO priority, −1 not requested, −2 refused"),
        ),
        (
            "granted_mlock",
            int("mlockall: −1 not requested, 0 refused, 1 granted"),
        ),
        (
            "granted_awake",
            int("core kept awake by a SCHED_IDLE busy loop, −1 not requested, −2 refused"),
        ),
        ("last_iteration", int("logger: last completed iteration")),
        (
            "last_rmse_x_mm",
            num("logger: RMSE x of that iteration (mm)"),
        ),
        (
            "last_rmse_z_mm",
            num("logger: RMSE z of that iteration (mm)"),
        ),
        ("detail", text("why it stopped, if it did")),
    ];
    let required: Vec<Value> = fields.iter().map(|(k, _)| json!(k)).collect();
    for (k, v) in fields {
        props.insert(k.to_string(), v);
    }
    let status = json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "deltacell.Status",
        "description": "A role's heartbeat (every 10 ms). Publish time: the role's clock.",
        "type": "object",
        "properties": props,
        "required": required,
    });
    [
        ("deltacell.PlantState", state),
        ("deltacell.Setpoint", setpoint),
        ("deltacell.Command", command),
        ("deltacell.Applied", applied),
        ("deltacell.Status", status),
    ]
}
