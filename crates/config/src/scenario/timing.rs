//! `[timing]`: the mode, deadlines, lateness policies, heartbeat and progress
//! bounds, the logger's buffer.

use deltacell_runtime::{LoggerLagPolicy, OverrunPolicy, TimingSpec};

use crate::raw;

use super::check::{Check, ConfigError};

/// Most cycles the trajectory may publish ahead (`[timing] setpoint_lead`).
pub const MAX_SETPOINT_LEAD: u32 = 1000;

/// `[timing]`: the mode, deadlines, lateness policies, heartbeat and progress
/// bounds, the logger's buffer.
pub(super) fn timing(
    c: &Check<'_>,
    t: &raw::Timing,
    period: f64,
) -> Result<TimingSpec, ConfigError> {
    let period_us = period * 1e6;
    no_heartbeat_timeout(c, t)?;
    let watchdog_ns = watchdog_ns(c, t, period)?;
    let on_overrun = on_overrun(c, t)?;
    let timing = TimingSpec {
        period_ns: (period * 1e9).round() as u64,
        realtime: t.mode == raw::ModeKind::Realtime,
        command_deadline_ns: below_period(
            c,
            "timing.command_deadline_us",
            t.command_deadline_us
                .unwrap_or((period_us / 2.0).min(500.0)),
            period_us,
        )?,
        hold_cycles: t.hold_cycles,
        spin_margin_ns: below_period(
            c,
            "timing.spin_margin_us",
            t.spin_margin_us.unwrap_or((period_us / 2.0).min(100.0)),
            period_us,
        )?,
        watchdog_ns,
        on_overrun,
        heartbeat_ns: heartbeat_ns(c, t)?,
        progress_timeout_ns: progress_ns(c, "timing.progress_timeout_ms", t.progress_timeout_ms)?,
        progress_timeout_realtime_ns: progress_ns(
            c,
            "timing.progress_timeout_realtime_ms",
            t.progress_timeout_realtime_ms,
        )?,
        on_logger_lag: match t.on_logger_lag {
            raw::LoggerLagKind::Continue => LoggerLagPolicy::Continue,
            raw::LoggerLagKind::SafeStop => LoggerLagPolicy::SafeStop,
        },
        ready_timeout_ns: ready_timeout_ns(c, t)?,
        logger_buffer: t.logger_buffer,
        setpoint_lead: t.setpoint_lead,
    };
    setpoint_lead(c, t)?;
    progress_after_heartbeats(c, &timing, t.heartbeat_ms)?;
    logger_buffer(c, t)?;

    Ok(timing)
}

/// `v` µs in `lo ≤ v ≤ hi`, in ns.
fn us(c: &Check<'_>, key: &str, v: f64, lo: f64, hi: f64) -> Result<u64, ConfigError> {
    Ok((c.range(key, v, lo, false, hi, "µs")? * 1e3) as u64)
}

/// `v` µs inside one period (`0 < v < period_us`), in ns.
fn below_period(c: &Check<'_>, key: &str, v: f64, period_us: f64) -> Result<u64, ConfigError> {
    if v.is_finite() && v > 0.0 && v < period_us {
        Ok((v * 1e3) as u64)
    } else {
        Err(c.fail(
            key,
            format!(
                "{v} µs: expected a finite number 0 < value < the period ({period_us} µs, `cell.period_s`)"
            ),
        ))
    }
}

/// `v` ms in `0 < v ≤ 600 000` (a progress timeout), in ns.
fn progress_ns(c: &Check<'_>, key: &str, v: f64) -> Result<u64, ConfigError> {
    Ok((c.range(key, v, 0.0, true, 6e5, "ms")? * 1e6) as u64)
}

/// `timing.heartbeat_timeout_ms` is refused with what replaced it.
fn no_heartbeat_timeout(c: &Check<'_>, t: &raw::Timing) -> Result<(), ConfigError> {
    if let Some(v) = t.heartbeat_timeout_ms {
        return Err(c.fail(
            "timing.heartbeat_timeout_ms",
            format!(
                "{v}: no longer used: a role is hung when work waits for it and it completes nothing, not when a heartbeat is late; set timing.progress_timeout_ms (lockstep, default 2000) and timing.progress_timeout_realtime_ms (default 500) instead"
            ),
        ));
    }
    Ok(())
}

/// `timing.watchdog_ms`: at most a minute and at least one period, in ns.
fn watchdog_ns(c: &Check<'_>, t: &raw::Timing, period: f64) -> Result<u64, ConfigError> {
    let watchdog_ns = c.range("timing.watchdog_ms", t.watchdog_ms, 0.0, true, 6e4, "ms")? * 1e6;
    if watchdog_ns < period * 1e9 {
        return Err(c.fail(
            "timing.watchdog_ms",
            format!(
                "{} ms: expected at least one period ({} ms, `cell.period_s`)",
                t.watchdog_ms,
                period * 1e3
            ),
        ));
    }
    Ok(watchdog_ns as u64)
}

/// `timing.on_overrun`, with `timing.overrun_limit_ms` (checked whatever the policy).
fn on_overrun(c: &Check<'_>, t: &raw::Timing) -> Result<OverrunPolicy, ConfigError> {
    let overrun_limit_ns = c.range(
        "timing.overrun_limit_ms",
        t.overrun_limit_ms,
        0.0,
        true,
        6e4,
        "ms",
    )? * 1e6;
    Ok(match t.on_overrun {
        raw::OverrunKind::Skip => OverrunPolicy::Skip,
        raw::OverrunKind::SafeStop => OverrunPolicy::SafeStop {
            limit_ns: overrun_limit_ns as u64,
        },
    })
}

/// `timing.heartbeat_ms`: 1 ms to 1 s, in ns.
fn heartbeat_ns(c: &Check<'_>, t: &raw::Timing) -> Result<u64, ConfigError> {
    us(c, "timing.heartbeat_ms", t.heartbeat_ms * 1e3, 1e3, 1e6).map_err(|_| {
        c.fail(
            "timing.heartbeat_ms",
            format!(
                "{}: expected a finite number 1 ≤ value ≤ 1000 (ms)",
                t.heartbeat_ms
            ),
        )
    })
}

/// `timing.ready_timeout_s`: 0.1 s to 10 minutes, in ns.
fn ready_timeout_ns(c: &Check<'_>, t: &raw::Timing) -> Result<u64, ConfigError> {
    us(
        c,
        "timing.ready_timeout_s",
        t.ready_timeout_s * 1e6,
        1e5,
        6e8,
    )
    .map_err(|_| {
        c.fail(
            "timing.ready_timeout_s",
            format!(
                "{}: expected a finite number 0.1 ≤ value ≤ 600 (s)",
                t.ready_timeout_s
            ),
        )
    })
}

/// `timing.setpoint_lead`: 1 to [`MAX_SETPOINT_LEAD`] cycles.
fn setpoint_lead(c: &Check<'_>, t: &raw::Timing) -> Result<(), ConfigError> {
    if !(1..=MAX_SETPOINT_LEAD).contains(&t.setpoint_lead) {
        return Err(c.fail(
            "timing.setpoint_lead",
            format!(
                "{}: expected an integer 1 ≤ value ≤ {MAX_SETPOINT_LEAD} (cycles)",
                t.setpoint_lead
            ),
        ));
    }
    Ok(())
}

/// Both progress timeouts at least ten heartbeats: progress is seen once a heartbeat.
fn progress_after_heartbeats(
    c: &Check<'_>,
    timing: &TimingSpec,
    heartbeat_ms: f64,
) -> Result<(), ConfigError> {
    for (key, ns) in [
        ("timing.progress_timeout_ms", timing.progress_timeout_ns),
        (
            "timing.progress_timeout_realtime_ms",
            timing.progress_timeout_realtime_ns,
        ),
    ] {
        if ns < 10 * timing.heartbeat_ns {
            return Err(c.fail(
                key,
                format!(
                    "{} ms: expected at least ten times timing.heartbeat_ms = {} ms (progress is seen once a heartbeat)",
                    ns as f64 * 1e-6,
                    heartbeat_ms
                ),
            ));
        }
    }
    Ok(())
}

/// `timing.logger_buffer`: 16 to 2^20 samples.
fn logger_buffer(c: &Check<'_>, t: &raw::Timing) -> Result<(), ConfigError> {
    if !(16..=1 << 20).contains(&t.logger_buffer) {
        return Err(c.fail(
            "timing.logger_buffer",
            format!(
                "{}: expected an integer 16 ≤ value ≤ 1048576 (samples)",
                t.logger_buffer
            ),
        ));
    }
    Ok(())
}
