//! The cell's channels on the server and what the display thread logs to them:
//! JSON, with JSON schemas derived from the message types below, as run.mcap's
//! schemas are (`deltacell_schema::of`; a field's doc comment is its description).
//!
//! The messages are the live view's own, not run.mcap's payloads
//! (`deltacell_record::payload`), on purpose: each is part of one joined row of a
//! shown cycle (decimated to at most [`crate::DISPLAY_RATE_HZ`]), so every cycle
//! topic carries the cycle's `k`, `i` and `t` (run.mcap's applied has no `t`, and
//! cannot gain one without changing its bytes), flags are booleans, the reference
//! is named `q_d`, `x_d` as in the error topic, and what only the record needs
//! (`run`, `seq`, q̇_d, q̈_d, the realtime timing) is left out.

use std::sync::Arc;

use deltacell_model::Delta;
use foxglove::{Context, FoxgloveError, RawChannel, Schema};
use nalgebra::Vector3;
use schemars::JsonSchema;
use serde::Serialize;

use crate::decimate::Decimator;
use crate::{CycleSample, IterationSample, topic_prefix};

/// The measured joints of a shown cycle.
#[derive(Serialize, JsonSchema)]
#[schemars(rename = "deltacell.State")]
struct LiveState {
    /// Cycle number n of the run.
    cycle: u64,
    /// Iteration, from 1.
    k: u32,
    /// Sample within the iteration.
    i: u32,
    /// The sample's time in the iteration (s).
    t: f64,
    /// Measured joint angles (rad).
    q: [f64; 3],
    /// Measured joint velocities (rad/s).
    qd: [f64; 3],
    /// Not measured on schedule (overrun, or the device's answer lost).
    skipped: bool,
}

/// The reference of a shown cycle.
#[derive(Serialize, JsonSchema)]
#[schemars(rename = "deltacell.Setpoint")]
struct LiveSetpoint {
    /// Cycle number n of the run.
    cycle: u64,
    /// Iteration, from 1.
    k: u32,
    /// Sample within the iteration.
    i: u32,
    /// The sample's time in the iteration (s).
    t: f64,
    /// Reference joint angles (rad).
    q_d: [f64; 3],
    /// Reference platform position (m).
    x_d: [f64; 3],
}

/// The torque applied in a shown cycle.
#[derive(Serialize, JsonSchema)]
#[schemars(rename = "deltacell.Applied")]
struct LiveApplied {
    /// Cycle number n of the run.
    cycle: u64,
    /// Iteration, from 1.
    k: u32,
    /// Sample within the iteration.
    i: u32,
    /// The sample's time in the iteration (s).
    t: f64,
    /// Torque applied, after clipping (N·m).
    tau: [f64; 3],
    /// Clipped at the torque limit.
    limited: bool,
    /// No command in time: the last one held.
    command_missed: bool,
}

/// The tracking error of a shown cycle, from the same DGM as the logger's metrics.
#[derive(Serialize, JsonSchema)]
#[schemars(rename = "deltacell.TrackingError")]
struct ErrorMsg {
    /// Cycle number n of the run.
    cycle: u64,
    /// Iteration, from 1.
    k: u32,
    /// Sample within the iteration.
    i: u32,
    /// The sample's time in the iteration (s).
    t: f64,
    /// Platform position from the measured joints, by the DGM (m).
    x: [f64; 3],
    /// Reference platform position (m).
    x_d: [f64; 3],
    /// x − x_d (mm).
    e_x_mm: f64,
    /// y − y_d (mm).
    e_y_mm: f64,
    /// z − z_d (mm).
    e_z_mm: f64,
    /// q − q_d (rad).
    e_q_rad: [f64; 3],
}

/// A completed iteration's tracking (every one is shown).
#[derive(Serialize, JsonSchema)]
#[schemars(rename = "deltacell.Iteration")]
struct IterationMsg<'a> {
    /// Controller run of the session, from 0.
    run: u32,
    /// The controller's name.
    controller: &'a str,
    /// Iteration just completed, from 1.
    k: u32,
    /// RMSE of x over the iteration (mm).
    rmse_x_mm: f64,
    /// RMSE of z over the iteration (mm).
    rmse_z_mm: f64,
    /// Cycles not shown so far (display queue full).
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
        fn schema<T: JsonSchema>() -> Schema {
            let data =
                serde_json::to_vec(&deltacell_schema::of::<T>()).expect("a schema is plain JSON");
            Schema::new(T::schema_name(), "jsonschema", data)
        }
        let channel = |topic: &str, schema: Schema| {
            ctx.channel_builder(format!("{prefix}/{topic}"))
                .message_encoding("json")
                .schema(schema)
                .build_raw()
        };
        let state = channel("state", schema::<LiveState>())?;
        let setpoint = channel("setpoint", schema::<LiveSetpoint>())?;
        let applied = channel("applied", schema::<LiveApplied>())?;
        let error = channel("error", schema::<ErrorMsg>())?;
        let iteration = channel("iteration", schema::<IterationMsg>())?;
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
        put(buf, &self.state, || LiveState {
            cycle,
            k,
            i,
            t,
            q: c.q,
            qd: c.qd,
            skipped: c.skipped,
        });
        put(buf, &self.setpoint, || LiveSetpoint {
            cycle,
            k,
            i,
            t,
            q_d: c.q_d,
            x_d: c.x_d,
        });
        put(buf, &self.applied, || LiveApplied {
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

#[cfg(test)]
mod tests {
    use serde_json::Value;

    use super::*;

    fn check<T: Serialize + JsonSchema>(name: &str, m: &T) -> Value {
        let schema = deltacell_schema::of::<T>();
        assert_eq!(schema["title"], name);
        let m = serde_json::to_value(m).unwrap();
        assert_eq!(
            deltacell_schema::departure(&schema, &m),
            None,
            "{name}: {m}"
        );
        // Every field listed is written, and described.
        let listed = schema["properties"].as_object().unwrap();
        assert_eq!(listed.len(), m.as_object().unwrap().len(), "{name}");
        for (field, p) in listed {
            assert!(p["description"].is_string(), "{name}.{field}");
        }
        schema
    }

    #[test]
    fn every_message_is_what_its_schema_says() {
        let (cycle, k, i, t) = (812, 2, 12, 0.012);
        let v = [0.1, -0.2, 0.3];
        check(
            "deltacell.State",
            &LiveState {
                cycle,
                k,
                i,
                t,
                q: v,
                qd: v,
                skipped: true,
            },
        );
        check(
            "deltacell.Setpoint",
            &LiveSetpoint {
                cycle,
                k,
                i,
                t,
                q_d: v,
                x_d: v,
            },
        );
        check(
            "deltacell.Applied",
            &LiveApplied {
                cycle,
                k,
                i,
                t,
                tau: v,
                limited: false,
                command_missed: true,
            },
        );
        check(
            "deltacell.TrackingError",
            &ErrorMsg {
                cycle,
                k,
                i,
                t,
                x: v,
                x_d: v,
                e_x_mm: 0.5,
                e_y_mm: -0.5,
                e_z_mm: f64::NAN,
                e_q_rad: v,
            },
        );
        check(
            "deltacell.Iteration",
            &IterationMsg {
                run: 1,
                controller: "mbilc",
                k,
                rmse_x_mm: 0.25,
                rmse_z_mm: 0.5,
                display_dropped: 3,
            },
        );
    }
}
