//! The probes of the machine beside the cell's rows: the timer floor of a periodic
//! loop on absolute deadlines (a `bench-peer timer` helper, and `cyclictest` when
//! it is installed) and the host's stalls of a busy vCPU (`bench-peer stalls`),
//! each read from the JSON line its helper prints.

use std::process::{Child, Command};

use deltacell_runtime::QUOTA_STALL_NS;
use deltacell_telemetry::Quantiles;

use crate::error::{BenchError, chain};
use crate::helpers::{LOAD_CPU, peer};
use crate::options::BenchOptions;
use crate::report::Row;

/// A histogram summary from a timer probe's report; an error, never zeros.
pub(crate) fn summary_of(v: &serde_json::Value) -> Result<Quantiles, BenchError> {
    let no = |source| BenchError::NoHistogram {
        value: v.to_string(),
        source,
    };
    let q: Quantiles = serde_json::from_value(v.clone()).map_err(no)?;
    // `Quantiles` reads a missing field as 0 (`latency.json` of older runs); a
    // probe's summary has them all, or it is not one.
    if let serde_json::Value::Object(fields) = serde_json::to_value(q).map_err(no)?
        && let Some(k) = fields.keys().find(|k| v.get(k.as_str()).is_none())
    {
        let missing = serde::de::Error::custom(format_args!("missing field `{k}`"));
        return Err(no(missing));
    }
    Ok(q)
}

/// The scheduling label of a row.
pub(crate) fn sched_name(fifo: bool, pair: bool) -> &'static str {
    match (fifo, pair) {
        (false, _) => "SCHED_OTHER",
        (true, false) => "SCHED_FIFO 80",
        (true, true) => "SCHED_FIFO 80/79",
    }
}

/// A timer-floor row: `samples` wake-ups of period `period_ns` on cpu 1, plain
/// absolute sleeps or (`margin_ns`) sleep-then-spin, under SCHED_OTHER or
/// SCHED_FIFO 80 (timer slack 1 ns: every request asks for it).
pub(crate) fn timer_row(
    o: &BenchOptions,
    fifo: bool,
    period_ns: u64,
    margin_ns: Option<u64>,
    samples: u64,
) -> Row {
    let sched = sched_name(fifo, false);
    let wait = if margin_ns.is_some() {
        "sleep_then_spin"
    } else {
        "clock_nanosleep"
    };
    let mut row = Row::new("timer floor", wait, &format!("cpu {LOAD_CPU}"), sched);
    row.rate_hz = Some((1_000_000_000 / period_ns.max(1)) as u32);
    row.spin_margin_ns = margin_ns;
    let mut args = vec![
        "timer".to_string(),
        "--cpu".into(),
        LOAD_CPU.to_string(),
        "--count".into(),
        samples.to_string(),
        "--period-ns".into(),
        period_ns.to_string(),
    ];
    if let Some(m) = margin_ns {
        args.extend(["--margin-ns".into(), m.to_string()]);
    }
    if fifo {
        args.extend(["--fifo".into(), "80".into()]);
    }
    match probe_output(peer(&o.exe, &args)) {
        Ok((summary, v)) => {
            row.set(&summary);
            row.overruns = v["summary"]["overruns"].as_u64();
            row.skipped_cycles = v["summary"]["skipped_deadlines"].as_u64();
            let g = &v["granted"];
            let mut notes = Vec::new();
            if fifo && g["sched_fifo"].get("Ok").is_none() {
                notes.push(format!(
                    "SCHED_FIFO refused ({}): ran under SCHED_OTHER",
                    g["sched_fifo"]["Err"].as_str().unwrap_or("?")
                ));
            }
            if fifo && g["mlockall"].get("Ok").is_none() {
                notes.push(format!(
                    "mlockall refused ({})",
                    g["mlockall"]["Err"].as_str().unwrap_or("?")
                ));
            }
            row.note = (!notes.is_empty()).then(|| notes.join("; "));
            row.granted = Some(g.to_string());
        }
        Err(e) => row.error = Some(chain(&e)),
    }
    row
}

/// A probe's JSON line (its summary and what it was granted), once it ends.
fn probe_output(
    child: Result<Child, BenchError>,
) -> Result<(Quantiles, serde_json::Value), BenchError> {
    let out = child?.wait_with_output().map_err(BenchError::ProbeOutput)?;
    let v = serde_json::from_slice::<serde_json::Value>(&out.stdout).map_err(|source| {
        BenchError::TimerProbe {
            stderr: String::from_utf8_lossy(&out.stderr).trim().to_string(),
            source,
        }
    })?;
    Ok((summary_of(&v["summary"])?, v))
}

/// The host's stalls of a busy vCPU: a busy loop on each core at once for
/// `duration_ms`, one row per core (the stalls' durations, how many, the time
/// they took). A stall of [`QUOTA_STALL_NS`] or more is the host's CPU quota,
/// where keeping both cores awake (`keep_awake` on plant and controller) stops
/// the cell for whole 100 ms slices; without one, keeping them awake is what
/// spares the cell the host's slow wake-ups of a halted vCPU (docs/realtime.md).
pub(crate) fn stall_rows(o: &BenchOptions, duration_ms: u64) -> Vec<Row> {
    let args = |cpu: usize| {
        vec![
            "stalls".to_string(),
            "--cpu".into(),
            cpu.to_string(),
            "--count".into(),
            duration_ms.to_string(),
        ]
    };
    // Both started before either is waited for: the two cores busy at once.
    let children: Vec<_> = (0..2).map(|cpu| (cpu, peer(&o.exe, &args(cpu)))).collect();
    children
        .into_iter()
        .map(|(cpu, child)| {
            let mut row = Row::new(
                "host stalls",
                "busy loop",
                &format!("cpu {cpu} (both busy)"),
                "SCHED_OTHER",
            );
            match probe_output(child) {
                Ok((summary, v)) => {
                    row.set(&summary);
                    let s = &v["summary"];
                    let lost = s["lost_ns"].as_u64().unwrap_or(0);
                    let over = s["duration_ns"].as_u64().unwrap_or(1).max(1);
                    let quota = s["quota_stalls"].as_u64().unwrap_or(0);
                    row.note = Some(format!(
                        "{:.2} % of {:.1} s lost; {quota} stall(s) ≥ {} ms: {}",
                        100.0 * lost as f64 / over as f64,
                        over as f64 / 1e9,
                        QUOTA_STALL_NS / 1_000_000,
                        if quota == 0 {
                            "no CPU quota seen, keeping both cores awake is safe here"
                        } else {
                            "the host's CPU quota: keep at most one core awake"
                        }
                    ));
                    row.granted = Some(v["granted"].to_string());
                }
                Err(e) => row.error = Some(chain(&e)),
            }
            row
        })
        .collect()
}

/// `cyclictest`'s own figures (min/avg/max only), when it is installed.
pub(crate) fn cyclictest(samples: u64) -> Option<Row> {
    let out = Command::new("cyclictest")
        .args([
            "-m",
            "-q",
            "-p",
            "80",
            "-i",
            "1000",
            "-a",
            "1",
            "-t",
            "1",
            "-l",
            &samples.to_string(),
        ])
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout);
    let field = |key: &str| -> Option<u64> {
        let at = text.find(key)? + key.len();
        text[at..].split_whitespace().next()?.parse().ok()
    };
    let mut row = Row::new("cyclictest", "clock_nanosleep", "cpu 1", "SCHED_FIFO 80");
    row.p50_ns = field("Avg:").map(|us| us * 1000);
    row.max_ns = field("Max:").map(|us| us * 1000);
    row.count = Some(samples);
    row.note = Some("cyclictest reports min/avg/max only: avg shown as p50".into());
    Some(row)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_probe_summary_missing_a_field_is_an_error_not_a_zero() {
        let full = serde_json::json!({
            "p50_ns": 1, "p99_ns": 2, "p999_ns": 3, "max_ns": 4, "count": 5, "overruns": 0,
        });
        assert_eq!(summary_of(&full).unwrap().p999_ns, 3);
        let partial = serde_json::json!({"p50_ns": 1, "p99_ns": 2, "max_ns": 4, "count": 5});
        let e = summary_of(&partial).unwrap_err();
        assert!(
            chain(&e).contains("missing field `p999_ns`"),
            "{}",
            chain(&e)
        );
        assert!(summary_of(&serde_json::Value::Null).is_err());
    }
}
