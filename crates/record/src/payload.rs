//! What one MCAP message holds: the payload of each topic (mirroring the wire
//! sample, less its clock) and the schema a viewer decodes it with, derived from
//! the payload's type: a field's doc comment is its description in the schema, so
//! each is written once, here. The four cycle topics are CDR with a `ros2msg`
//! definition ([`crate::cdr`]: half JSON's bytes, 0.4 × its CPU), derived from the
//! type's JSON Schema ([`deltacell_schema::of`]) and field order; `status` (a
//! heartbeat per role every 10 ms, with words in it) is JSON with that JSON
//! Schema. [`channel_schemas`] gives each channel's; each cycle payload writes its
//! own CDR ([`WriteCdr`], in its definition's field order).
//!
//! A payload holds what the sample says about the robot and the cycle. The wall
//! clock goes into the MCAP message's times instead: `stamp.time_ns` is its
//! publish time. The per-cycle timing fields (wake-up lateness, compute time, round
//! trips) and the link's counters are in the payload of a realtime run only, where
//! they are what the record is for; in `sim` and lockstep they are absent (the
//! latter's are summarised in `latency.json`), so that a lockstep run's payloads are
//! byte for byte those of `deltacell sim`.
//!
//! The live view publishes its own display messages, not these (see
//! `deltacell_live`): one joined row per shown cycle, not one message per sample.

use deltacell_msgs::{Applied, Command, PlantState, Role, RoleState, Setpoint, Status};
use schemars::JsonSchema;
use serde::de::{IgnoredAny, MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize};
use serde_json::Value;

use crate::cdr::{self, Cdr, WriteCdr};

// The doc comments of the payloads' types and fields below are the schemas' text
// (titles from `schemars(rename)`): plain prose, no links.

/// The plant's measurement at the start of the cycle (topic plant/state). Message
/// log time: the cycle's time; publish time: the plant's clock.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(rename = "deltacell.PlantState")]
pub struct StateMsg {
    /// Controller run of the session, from 0.
    pub run: u32,
    /// Cycle within the run, from 0: (iteration − 1)·N + sample.
    pub cycle: u64,
    /// Publication sequence number on this topic within the run, from 0.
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
    /// 0 on schedule; 1 first cycle of an overrun, 2 further cycles it covered, 3
    /// state not delivered by the device.
    pub skipped: u32,
    /// The plant's wake-up minus the cycle's deadline (ns); realtime runs only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wake_late_ns: Option<i64>,
}

/// The reference of the cycle, published ahead of need by the trajectory (topic
/// trajectory/setpoint).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(rename = "deltacell.Setpoint")]
pub struct SetpointMsg {
    /// Controller run of the session, from 0.
    pub run: u32,
    /// Cycle within the run, from 0: (iteration − 1)·N + sample.
    pub cycle: u64,
    /// Publication sequence number on this topic within the run, from 0.
    pub seq: u64,
    /// Iteration k, from 1.
    pub iteration: u32,
    /// Sample i within the iteration, from 0.
    pub sample: u32,
    /// Time into the iteration (s).
    pub t: f64,
    /// q_d, reference joint angles (rad).
    pub q: [f64; 3],
    /// Reference joint velocities (rad/s).
    pub qd: [f64; 3],
    /// Reference joint accelerations (rad/s²).
    pub qdd: [f64; 3],
    /// x_d, reference platform position (m).
    pub x: [f64; 3],
}

/// The torque the controller computed for the cycle (topic controller/command).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(rename = "deltacell.Command")]
pub struct CommandMsg {
    /// Controller run of the session, from 0.
    pub run: u32,
    /// Cycle it answers, within the run, from 0: (iteration − 1)·N + sample.
    pub cycle: u64,
    /// Publication sequence number on this topic within the run, from 0.
    pub seq: u64,
    /// Iteration k, from 1.
    pub iteration: u32,
    /// Sample i within the iteration, from 0.
    pub sample: u32,
    /// Joint torques commanded (N·m).
    pub tau: [f64; 3],
    /// Time the control law took (ns); realtime runs only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compute_ns: Option<u64>,
}

/// What the plant applied over the cycle's period, and the cycle's flags (topic
/// plant/applied).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(rename = "deltacell.Applied")]
pub struct AppliedMsg {
    /// Controller run of the session, from 0.
    pub run: u32,
    /// Cycle within the run, from 0: (iteration − 1)·N + sample.
    pub cycle: u64,
    /// Publication sequence number on this topic within the run, from 0.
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
    /// 1 if an overrun skipped the cycle (the held command was applied).
    pub skipped: u32,
    /// 1 if the device's answer to this cycle was lost.
    pub device_lost: u32,
    /// State published → command received (ns); realtime runs only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub round_trip_ns: Option<u64>,
    /// The controller's publication time of the command applied, CLOCK_MONOTONIC
    /// (ns); realtime runs only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command_sent_ns: Option<u64>,
    /// Torque sent to a device behind a link → its answer (ns); realtime runs only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device_round_trip_ns: Option<u64>,
    /// The link's events this cycle: crc_failures, malformed, wrong_cycle, stale,
    /// retransmits; realtime runs only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link: Option<[u32; 5]>,
}

/// A role's heartbeat (every 10 ms; topic status). Publish time: the role's clock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(rename = "deltacell.Status")]
pub struct StatusMsg {
    /// Which role: plant, controller, trajectory or logger.
    pub role: String,
    /// Its process id.
    pub pid: u32,
    /// Increases with every status of the role.
    pub seq: u64,
    /// Its state: starting, ready, running, finished, safe_stop or stopped.
    pub state: String,
    /// The run it is in, or last was.
    pub run: u32,
    /// Last cycle it handled in that run.
    pub cycle: u64,
    /// Cycles of the run it has completed: its progress.
    pub done: u64,
    /// Plant: states published in the run.
    pub published: u64,
    /// Logger: items its record writer has written.
    pub written: u64,
    /// Logger: samples lost so far, by sequence number.
    pub lost: u64,
    /// Plant: command misses in this run.
    pub command_misses: u64,
    /// Plant: overruns in this run.
    pub overruns: u64,
    /// Plant: cycles skipped by those overruns.
    pub skipped_cycles: u64,
    /// Timer slack granted (ns), −1 not requested, −2 refused.
    pub granted_slack_ns: i64,
    /// CPU pinned to, −1 not requested, −2 refused.
    pub granted_cpu: i32,
    /// SCHED_FIFO priority, −1 not requested, −2 refused.
    pub granted_fifo: i32,
    /// mlockall: −1 not requested, 0 refused, 1 granted.
    pub granted_mlock: i32,
    /// Core kept awake by a SCHED_IDLE busy loop, −1 not requested, −2 refused.
    pub granted_awake: i32,
    /// Logger: last completed iteration.
    pub last_iteration: u32,
    /// Logger: RMSE x of that iteration (mm).
    pub last_rmse_x_mm: f64,
    /// Logger: RMSE z of that iteration (mm).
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

impl WriteCdr for StateMsg {
    fn write_cdr(&self, out: &mut Vec<u8>) {
        Cdr::begin(out)
            .stamp(self.run, self.cycle, self.seq, self.iteration, self.sample)
            .motion(self.t, &self.q, &self.qd)
            .u32(self.skipped)
            .opt(self.wake_late_ns.map(i64::to_le_bytes));
    }
}

impl WriteCdr for SetpointMsg {
    fn write_cdr(&self, out: &mut Vec<u8>) {
        Cdr::begin(out)
            .stamp(self.run, self.cycle, self.seq, self.iteration, self.sample)
            .motion(self.t, &self.q, &self.qd)
            .f3(&self.qdd)
            .f3(&self.x);
    }
}

impl WriteCdr for CommandMsg {
    fn write_cdr(&self, out: &mut Vec<u8>) {
        Cdr::begin(out)
            .stamp(self.run, self.cycle, self.seq, self.iteration, self.sample)
            .f3(&self.tau)
            .opt(self.compute_ns.map(u64::to_le_bytes));
    }
}

impl WriteCdr for AppliedMsg {
    fn write_cdr(&self, out: &mut Vec<u8>) {
        let mut cdr = Cdr::begin(out);
        cdr.stamp(self.run, self.cycle, self.seq, self.iteration, self.sample)
            .f3(&self.tau)
            .u32(self.limited)
            .u32(self.command_missed)
            .u32(self.skipped)
            .u32(self.device_lost)
            .opt(self.round_trip_ns.map(u64::to_le_bytes))
            .opt(self.command_sent_ns.map(u64::to_le_bytes))
            .opt(self.device_round_trip_ns.map(u64::to_le_bytes));
        if let Some(link) = self.link {
            for v in link {
                cdr.u32(v);
            }
        }
    }
}

/// An operator's change to the running cell (`deltacell set`, `switch`, `hold`,
/// `resume`; topic parameters): what `summary.json`'s `changes` lists. Publish
/// time: the supervisor's clock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(rename = "deltacell.Parameters")]
pub struct ParametersMsg {
    /// The revision of the settings in force from it (a hold and a resume keep it).
    pub revision: u32,
    /// `set`, `switch`, `hold` or `resume`.
    pub kind: String,
    /// The change as given (`controller.mbilc.kp=601`, the controller switched to).
    pub change: String,
    /// The first iteration it is in force in.
    pub from_iteration: u32,
    /// The controller in force from then.
    pub controller: String,
    /// A model-based ILC gain set past the theorem's check (`--unchecked`).
    pub unchecked: bool,
    /// Every operator's setting in force from then, `KEY=VALUE`.
    pub settings: Vec<String>,
}

/// The JSON Schema of each topic, in [`crate::TOPICS`] order, with its name (the
/// schema's title).
#[must_use]
pub fn schemas() -> [(String, Value); 6] {
    fn named<T: JsonSchema>() -> (String, Value) {
        (T::schema_name().into_owned(), deltacell_schema::of::<T>())
    }
    [
        named::<StateMsg>(),
        named::<SetpointMsg>(),
        named::<CommandMsg>(),
        named::<AppliedMsg>(),
        named::<StatusMsg>(),
        named::<ParametersMsg>(),
    ]
}

/// A channel's schema as `run.mcap` declares it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelSchema {
    /// The schema's name: `deltacell/msg/PlantState` … (a ROS 2 type name),
    /// `deltacell.Status`.
    pub name: String,
    /// `ros2msg` or `jsonschema`.
    pub encoding: &'static str,
    /// The definition's or JSON Schema's text.
    pub data: Vec<u8>,
    /// Its messages' encoding: `cdr` or `json`.
    pub message_encoding: &'static str,
}

/// Each topic's channel schema, in [`crate::TOPICS`] order. `realtime` puts the
/// per-cycle timing in the cycle topics' definitions (their payloads carry it
/// then only: [`StateMsg::of`] …).
#[must_use]
pub fn channel_schemas(realtime: bool) -> [ChannelSchema; 6] {
    fn cdr_of<T: JsonSchema + Serialize>(full: &T, realtime: bool) -> ChannelSchema {
        let schema = deltacell_schema::of::<T>();
        let text = cdr::definition(&schema, &field_order(full), realtime);
        ChannelSchema {
            name: T::schema_name().replacen('.', "/msg/", 1),
            encoding: cdr::SCHEMA_ENCODING,
            data: text.into_bytes(),
            message_encoding: cdr::MESSAGE_ENCODING,
        }
    }
    let json = |(name, schema): (String, Value)| ChannelSchema {
        name,
        encoding: "jsonschema",
        data: serde_json::to_vec(&schema).expect("a JSON value serialises"),
        message_encoding: "json",
    };
    let [_, _, _, _, status, parameters] = schemas();
    [
        cdr_of(&StateMsg::of(&PlantState::default(), true), realtime),
        cdr_of(&SetpointMsg::of(&Setpoint::default()), realtime),
        cdr_of(&CommandMsg::of(&Command::default(), true), realtime),
        cdr_of(&AppliedMsg::of(&Applied::default(), true), realtime),
        json(status),
        json(parameters),
    ]
}

/// The fields of `full` (every optional one set) in the order serde writes them:
/// the payload type's declaration order, which a JSON Schema does not keep.
fn field_order<T: Serialize>(full: &T) -> Vec<String> {
    struct Keys;
    impl<'de> Visitor<'de> for Keys {
        type Value = Vec<String>;
        fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("a payload object")
        }
        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
            let mut keys = Vec::new();
            while let Some((k, IgnoredAny)) = map.next_entry::<String, IgnoredAny>()? {
                keys.push(k);
            }
            Ok(keys)
        }
    }
    let text = serde_json::to_string(full).expect("a payload serialises");
    serde_json::Deserializer::from_str(&text)
        .deserialize_map(Keys)
        .expect("a payload is an object")
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use super::*;
    use deltacell_msgs::Stamp;

    fn stamp() -> Stamp {
        Stamp {
            cycle: 812,
            seq: 811,
            time_ns: 5_000_000_123,
            iteration: 2,
            sample: 12,
            run: 1,
            reserved: 0,
        }
    }

    /// Each topic's payload, as `sim` (false) or a realtime run (true) writes it.
    fn payloads(realtime: bool) -> [Value; 5] {
        let stamp = stamp();
        let state = PlantState {
            stamp,
            t: 0.012,
            q: [0.1, -0.2, 0.3],
            qd: [1.0, 2.0, -3.0],
            skipped: 1,
            wake_late_ns: -42,
            ..PlantState::default()
        };
        let setpoint = Setpoint {
            stamp,
            t: 0.012,
            q: [0.1, 0.2, 0.3],
            qd: [0.4, 0.5, 0.6],
            qdd: [0.7, 0.8, 0.9],
            x: [0.01, 0.02, -0.9],
        };
        let command = Command {
            stamp,
            tau: [1.5, -2.5, f64::NAN],
            compute_ns: 1234,
        };
        let mut applied = Applied {
            stamp,
            tau: [1.5, -2.5, 3.5],
            limited: 1,
            round_trip_ns: 5600,
            command_sent_ns: 5_000_001_000,
            device_round_trip_ns: 90_000,
            ..Applied::default()
        };
        applied.link.retransmits = 2;
        let status = StatusMsg {
            role: "plant".into(),
            pid: 4242,
            seq: 7,
            state: "running".into(),
            run: 1,
            cycle: 812,
            done: 812,
            published: 813,
            written: 0,
            lost: 0,
            command_misses: 3,
            overruns: 1,
            skipped_cycles: 2,
            granted_slack_ns: 1,
            granted_cpu: -1,
            granted_fifo: -2,
            granted_mlock: 1,
            granted_awake: -1,
            last_iteration: 1,
            last_rmse_x_mm: 0.25,
            last_rmse_z_mm: f64::INFINITY,
            detail: String::new(),
        };
        [
            json(StateMsg::of(&state, realtime)),
            json(SetpointMsg::of(&setpoint)),
            json(CommandMsg::of(&command, realtime)),
            json(AppliedMsg::of(&applied, realtime)),
            json(&status),
        ]
    }

    fn json(payload: impl Serialize) -> Value {
        serde_json::to_value(payload).unwrap()
    }

    #[test]
    fn every_payload_is_what_its_schema_says_and_a_realtime_one_has_every_field() {
        let schemas = schemas();
        for realtime in [false, true] {
            for ((name, schema), payload) in schemas.iter().zip(payloads(realtime)) {
                assert_eq!(
                    deltacell_schema::departure(schema, &payload),
                    None,
                    "{name}, realtime {realtime}: {payload}"
                );
                if realtime {
                    let listed: BTreeSet<&String> =
                        schema["properties"].as_object().unwrap().keys().collect();
                    let written: BTreeSet<&String> = payload.as_object().unwrap().keys().collect();
                    assert_eq!(listed, written, "{name}");
                }
            }
        }
    }

    #[test]
    fn the_schemas_are_named_for_their_topics_and_the_timing_is_optional() {
        let names: Vec<String> = schemas().into_iter().map(|(n, _)| n).collect();
        assert_eq!(
            names,
            [
                "deltacell.PlantState",
                "deltacell.Setpoint",
                "deltacell.Command",
                "deltacell.Applied",
                "deltacell.Status",
                "deltacell.Parameters"
            ]
        );
        for (name, schema) in schemas() {
            assert_eq!(schema["title"], name.as_str());
            let required = schema["required"].as_array().unwrap();
            for optional in [
                "wake_late_ns",
                "compute_ns",
                "round_trip_ns",
                "command_sent_ns",
                "device_round_trip_ns",
                "link",
            ] {
                assert!(!required.contains(&optional.into()), "{name}: {optional}");
            }
            for (field, p) in schema["properties"].as_object().unwrap() {
                assert!(p["type"].is_string(), "{name}.{field}: {p}");
                assert!(p["description"].is_string(), "{name}.{field}: {p}");
            }
        }
    }

    #[test]
    fn a_definition_has_the_timing_in_realtime_only_and_says_what_each_field_is() {
        for realtime in [false, true] {
            let channels = channel_schemas(realtime);
            for (c, (title, schema)) in channels.iter().zip(schemas()).take(4) {
                assert_eq!(c.name, title.replacen('.', "/msg/", 1));
                assert_eq!((c.encoding, c.message_encoding), ("ros2msg", "cdr"));
                let text = std::str::from_utf8(&c.data).unwrap();
                let lines: Vec<&str> = text.lines().collect();
                let mut fields = BTreeSet::new();
                for (n, line) in lines
                    .iter()
                    .enumerate()
                    .filter(|(_, l)| !l.starts_with('#'))
                {
                    let name = line.split_whitespace().nth(1).unwrap();
                    let description = schema["properties"][name]["description"].as_str().unwrap();
                    assert_eq!(lines[n - 1], format!("# {description}"), "{}", c.name);
                    fields.insert(name.to_string());
                }
                let required: BTreeSet<String> = schema["required"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_str().unwrap().to_string())
                    .collect();
                let all: BTreeSet<String> = schema["properties"]
                    .as_object()
                    .unwrap()
                    .keys()
                    .cloned()
                    .collect();
                assert_eq!(fields, if realtime { all } else { required }, "{}", c.name);
            }
            let status = &channels[4];
            assert_eq!(
                (
                    status.name.as_str(),
                    status.encoding,
                    status.message_encoding
                ),
                ("deltacell.Status", "jsonschema", "json")
            );
            let parameters = &channels[5];
            assert_eq!(
                (
                    parameters.name.as_str(),
                    parameters.encoding,
                    parameters.message_encoding
                ),
                ("deltacell.Parameters", "jsonschema", "json")
            );
        }
    }
}
