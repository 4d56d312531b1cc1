//! The cell's channels on the server (JSON with JSON schemas) and what the display
//! thread logs to them.

use std::sync::Arc;

use deltacell_model::Delta;
use foxglove::{Context, FoxgloveError, RawChannel, Schema};
use nalgebra::Vector3;
use serde::Serialize;
use serde_json::{Value, json};

use crate::decimate::Decimator;
use crate::{CycleSample, IterationSample, topic_prefix};

/// A JSON schema of an object with these properties (all required).
fn object(title: &str, props: &[(&str, Value)]) -> Vec<u8> {
    let properties: serde_json::Map<String, Value> = props
        .iter()
        .map(|(k, v)| ((*k).to_string(), v.clone()))
        .collect();
    let required: Vec<&str> = props.iter().map(|(k, _)| *k).collect();
    serde_json::to_vec(&json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": properties,
        "required": required,
    }))
    .expect("a schema is plain JSON")
}

fn number(description: &str) -> Value {
    json!({"type": "number", "description": description})
}

fn integer(description: &str) -> Value {
    json!({"type": "integer", "minimum": 0, "description": description})
}

fn boolean(description: &str) -> Value {
    json!({"type": "boolean", "description": description})
}

fn vector(description: &str) -> Value {
    json!({
        "type": "array",
        "items": {"type": "number"},
        "minItems": 3,
        "maxItems": 3,
        "description": description,
    })
}

/// The fields every cycle message begins with.
fn cycle_fields() -> Vec<(&'static str, Value)> {
    vec![
        ("cycle", integer("cycle number n of the run")),
        ("k", integer("iteration (1-based)")),
        ("i", integer("sample within the iteration")),
        ("t", number("s: the sample's time in the iteration")),
    ]
}

fn with(
    mut base: Vec<(&'static str, Value)>,
    more: Vec<(&'static str, Value)>,
) -> Vec<(&'static str, Value)> {
    base.extend(more);
    base
}

#[derive(Serialize)]
struct StateMsg {
    cycle: u64,
    k: u32,
    i: u32,
    t: f64,
    q: [f64; 3],
    qd: [f64; 3],
    skipped: bool,
}

#[derive(Serialize)]
struct SetpointMsg {
    cycle: u64,
    k: u32,
    i: u32,
    t: f64,
    q_d: [f64; 3],
    x_d: [f64; 3],
}

#[derive(Serialize)]
struct AppliedMsg {
    cycle: u64,
    k: u32,
    i: u32,
    t: f64,
    tau: [f64; 3],
    limited: bool,
    command_missed: bool,
}

#[derive(Serialize)]
struct ErrorMsg {
    cycle: u64,
    k: u32,
    i: u32,
    t: f64,
    x: [f64; 3],
    x_d: [f64; 3],
    e_x_mm: f64,
    e_y_mm: f64,
    e_z_mm: f64,
    e_q_rad: [f64; 3],
}

#[derive(Serialize)]
struct IterationMsg<'a> {
    run: u32,
    controller: &'a str,
    k: u32,
    rmse_x_mm: f64,
    rmse_z_mm: f64,
    display_dropped: u64,
}

/// The channels and what the display thread needs to fill them.
pub(crate) struct Publisher {
    state: Arc<RawChannel>,
    setpoint: Arc<RawChannel>,
    applied: Arc<RawChannel>,
    error: Arc<RawChannel>,
    iteration: Arc<RawChannel>,
    geometry: Delta,
    decimator: Decimator,
    buf: Vec<u8>,
}

impl Publisher {
    /// Creates cell `cell`'s channels in `ctx`.
    pub(crate) fn new(
        ctx: &Arc<Context>,
        cell: &str,
        geometry: Delta,
        interval_ns: u64,
    ) -> Result<Self, FoxgloveError> {
        let prefix = topic_prefix(cell);
        let channel = |topic: &str, name: &str, schema: Vec<u8>| {
            ctx.channel_builder(format!("{prefix}/{topic}"))
                .message_encoding("json")
                .schema(Schema::new(name, "jsonschema", schema))
                .build_raw()
        };
        let state = channel(
            "state",
            "deltacell.State",
            object(
                "deltacell.State",
                &with(
                    cycle_fields(),
                    vec![
                        ("q", vector("rad: measured joint angles")),
                        ("qd", vector("rad/s: measured joint velocities")),
                        (
                            "skipped",
                            boolean(
                                "not measured on schedule (overrun, or the device's answer lost)",
                            ),
                        ),
                    ],
                ),
            ),
        )?;
        let setpoint = channel(
            "setpoint",
            "deltacell.Setpoint",
            object(
                "deltacell.Setpoint",
                &with(
                    cycle_fields(),
                    vec![
                        ("q_d", vector("rad: reference joint angles")),
                        ("x_d", vector("m: reference platform position")),
                    ],
                ),
            ),
        )?;
        let applied = channel(
            "applied",
            "deltacell.Applied",
            object(
                "deltacell.Applied",
                &with(
                    cycle_fields(),
                    vec![
                        ("tau", vector("N·m: torque applied (after clipping)")),
                        ("limited", boolean("clipped at the torque limit")),
                        (
                            "command_missed",
                            boolean("no command in time: the last one held"),
                        ),
                    ],
                ),
            ),
        )?;
        let error = channel(
            "error",
            "deltacell.TrackingError",
            object(
                "deltacell.TrackingError",
                &with(
                    cycle_fields(),
                    vec![
                        (
                            "x",
                            vector("m: platform position from the measured joints (DGM)"),
                        ),
                        ("x_d", vector("m: reference platform position")),
                        ("e_x_mm", number("mm: x − x_d")),
                        ("e_y_mm", number("mm: y − y_d")),
                        ("e_z_mm", number("mm: z − z_d")),
                        ("e_q_rad", vector("rad: q − q_d")),
                    ],
                ),
            ),
        )?;
        let iteration = channel(
            "iteration",
            "deltacell.Iteration",
            object(
                "deltacell.Iteration",
                &[
                    ("run", integer("controller run of the session (0-based)")),
                    (
                        "controller",
                        json!({"type": "string", "description": "the controller's name"}),
                    ),
                    ("k", integer("iteration just completed (1-based)")),
                    ("rmse_x_mm", number("mm: RMSE of x over the iteration")),
                    ("rmse_z_mm", number("mm: RMSE of z over the iteration")),
                    (
                        "display_dropped",
                        integer("cycles not shown so far (display queue full)"),
                    ),
                ],
            ),
        )?;
        Ok(Self {
            state,
            setpoint,
            applied,
            error,
            iteration,
            geometry,
            decimator: Decimator::new(interval_ns),
            buf: Vec::with_capacity(1024),
        })
    }

    /// Shows cycle `c` if it is due, on the channels someone subscribed to.
    pub(crate) fn cycle(&mut self, c: &CycleSample) {
        if !self.decimator.due(c.time_ns) {
            return;
        }
        let (cycle, k, i, t) = (c.cycle, c.k, c.i, c.t);
        let buf = &mut self.buf;
        put(buf, &self.state, || StateMsg {
            cycle,
            k,
            i,
            t,
            q: c.q,
            qd: c.qd,
            skipped: c.skipped,
        });
        put(buf, &self.setpoint, || SetpointMsg {
            cycle,
            k,
            i,
            t,
            q_d: c.q_d,
            x_d: c.x_d,
        });
        put(buf, &self.applied, || AppliedMsg {
            cycle,
            k,
            i,
            t,
            tau: c.tau,
            limited: c.limited,
            command_missed: c.command_missed,
        });
        if self.error.has_sinks() {
            // The same DGM as the logger's metrics; a pose that cannot be
            // assembled is not shown (the logger stops the run on it).
            if let Ok(x) = self.geometry.dgm(&Vector3::from(c.q)) {
                let e = (x - Vector3::from(c.x_d)) * 1e3;
                let eq = Vector3::from(c.q) - Vector3::from(c.q_d);
                put(buf, &self.error, || ErrorMsg {
                    cycle,
                    k,
                    i,
                    t,
                    x: x.into(),
                    x_d: c.x_d,
                    e_x_mm: e.x,
                    e_y_mm: e.y,
                    e_z_mm: e.z,
                    e_q_rad: eq.into(),
                });
            }
        }
    }

    /// Shows a completed iteration (never decimated).
    pub(crate) fn iteration(&mut self, it: &IterationSample, display_dropped: u64) {
        put(&mut self.buf, &self.iteration, || IterationMsg {
            run: it.run,
            controller: &it.controller,
            k: it.k,
            rmse_x_mm: it.rmse_x_mm,
            rmse_z_mm: it.rmse_z_mm,
            display_dropped,
        });
    }
}

/// Encodes and logs the message `make` builds, if anyone subscribed to `ch`.
fn put<T: Serialize>(buf: &mut Vec<u8>, ch: &RawChannel, make: impl FnOnce() -> T) {
    if !ch.has_sinks() {
        return;
    }
    buf.clear();
    if serde_json::to_writer(&mut *buf, &make()).is_ok() {
        ch.log(buf);
    }
}
