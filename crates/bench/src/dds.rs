//! Cyclone DDS (ROS 2's default middleware) beside the cell's transport, measured
//! with its own tool: `ddsperf ping` against `ddsperf pong` (Debian's
//! `cyclonedds-tools`), each process pinned where the ping-pong rows pin theirs,
//! the cell's state size as payload, reliable and best effort, on loopback.
//!
//! ddsperf prints, once a second, the round trips of that second: their count,
//! mean, min, 50 %, 90 %, 99 % and max, computed over the first 20 000 of them.
//! It prints no 99.9 %, so a row has none. The first window (discovery and
//! warm-up) is dropped; the row's p50 and p99 are pooled from the other windows
//! ([`pooled`]), its max is the largest window's max.

use std::path::Path;
use std::process::{Command, Stdio};

use crate::affinity::pin;
use crate::error::BenchError;
use crate::helpers::{last_line, on_path};
use crate::pings::PAYLOAD;
use crate::report::Row;

/// The tool.
const DDSPERF: &str = "ddsperf";

/// How to get it.
const INSTALL: &str = "install it with `apt-get install cyclonedds-tools` (Debian, Ubuntu)";

/// Cyclone DDS on loopback only, discovery by unicast to this host: the same
/// path on every machine, whatever its network and whether multicast works.
const LOOPBACK: &str = "<CycloneDDS><Domain><General><Interfaces><NetworkInterface name=\"lo\"/></Interfaces><AllowMulticast>false</AllowMulticast></General><Discovery><Peers><Peer address=\"127.0.0.1\"/></Peers><ParticipantIndex>auto</ParticipantIndex></Discovery></Domain></CycloneDDS>";

/// The two reliability QoS of a DDS row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Qos {
    /// Reliable (ddsperf's default).
    Reliable,
    /// Best effort (`-u`).
    BestEffort,
}

impl Qos {
    /// Both, in report order.
    pub(crate) const ALL: [Qos; 2] = [Qos::Reliable, Qos::BestEffort];

    /// The row's transport name.
    pub(crate) fn transport(self) -> &'static str {
        match self {
            Self::Reliable => "Cyclone DDS reliable",
            Self::BestEffort => "Cyclone DDS best-effort",
        }
    }
}

/// One second of ddsperf's ping figures (ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Window {
    p50: u64,
    p90: u64,
    p99: u64,
    max: u64,
    count: u64,
}

/// The window of one line of `ddsperf ping` output, if it is one: `[pid] 2.000
/// host:pid size 104 mean 21.767us min 16.700us 50% 22.938us 90% 25.598us 99%
/// 37.539us max 516.362us cnt 22873`.
fn parse_window(line: &str) -> Option<Window> {
    if line.contains("sublat") {
        return None;
    }
    let words: Vec<&str> = line.split_whitespace().collect();
    let after = |key: &str| -> Option<&str> {
        let at = words.iter().position(|w| *w == key)?;
        words.get(at + 1).copied()
    };
    let micros = |key: &str| -> Option<u64> {
        let v: f64 = after(key)?.strip_suffix("us")?.parse().ok()?;
        v.is_finite().then(|| (v * 1e3).round() as u64)
    };
    after("size")?;
    Some(Window {
        p50: micros("50%")?,
        p90: micros("90%")?,
        p99: micros("99%")?,
        max: micros("max")?,
        count: after("cnt")?.parse().ok()?,
    })
}

/// The `q` quantile of every window's round trips together, from what each
/// window tells (the share of its values at or below its 50 %, 90 %, 99 % and
/// max): the least of those points at or below which at least `q` of all values
/// are known to lie. It is never below the true pooled quantile, and equals it
/// where the windows agree; nothing between the printed points is invented.
fn pooled(windows: &[Window], q: f64) -> Option<u64> {
    let total: u64 = windows.iter().map(|w| w.count).sum();
    let mut points: Vec<u64> = windows
        .iter()
        .flat_map(|w| [w.p50, w.p90, w.p99, w.max])
        .collect();
    points.sort_unstable();
    points.into_iter().find(|&x| {
        let below: f64 = windows
            .iter()
            .map(|w| {
                let share = [(w.max, 1.0), (w.p99, 0.99), (w.p90, 0.9), (w.p50, 0.5)]
                    .into_iter()
                    .find(|(v, _)| *v <= x)
                    .map_or(0.0, |(_, s)| s);
                share * w.count as f64
            })
            .sum();
        total > 0 && below >= q * total as f64
    })
}

/// What a DDS case is.
pub(crate) struct DdsCase {
    /// Its QoS.
    pub qos: Qos,
    /// Where ping and pong run.
    pub cpus: (usize, usize),
    /// How long ping runs (s), its first second the warm-up.
    pub seconds: u32,
    /// The DDS domain (one per bench run: another run's pongs are not ours).
    pub domain: u32,
}

/// One DDS ping-pong row: `ddsperf pong` on the pong CPU, `ddsperf ping` on the
/// ping CPU, both woken by a waitset (as a ROS 2 node's executor is).
pub(crate) fn dds_row(c: &DdsCase, placement: &str, load: &str) -> Row {
    let mut row = Row::new(c.qos.transport(), "event", placement, load);
    match on_path(DDSPERF) {
        None => {
            row.error = Some(crate::error::chain(&BenchError::ToolMissing {
                tool: DDSPERF,
                looked: "on PATH".into(),
                install: INSTALL,
            }));
        }
        Some(exe) => match dds_windows(&exe, c) {
            Ok(w) => fill(&mut row, &w, c.seconds),
            Err(e) => row.error = Some(crate::error::chain(&e)),
        },
    }
    row
}

/// The row's figures from its windows (the first one dropped already).
fn fill(row: &mut Row, w: &[Window], seconds: u32) {
    row.p50_ns = pooled(w, 0.5);
    row.p99_ns = pooled(w, 0.99);
    row.max_ns = w.iter().map(|w| w.max).max();
    row.count = Some(w.iter().map(|w| w.count).sum());
    row.note = Some(format!(
        "ddsperf waitset, {PAYLOAD} B; {} 1-s windows after 1 s warm-up ({seconds} s run); p50/p99 pooled from its 50/90/99 %; it prints no 99.9 %",
        w.len()
    ));
}

/// Runs the case; the windows after the first.
fn dds_windows(exe: &Path, c: &DdsCase) -> Result<Vec<Window>, BenchError> {
    let command = |secs: u32| {
        let mut cmd = Command::new(exe);
        cmd.env("CYCLONEDDS_URI", LOOPBACK).args([
            "-i",
            &c.domain.to_string(),
            "-D",
            &secs.to_string(),
        ]);
        if c.qos == Qos::BestEffort {
            cmd.arg("-u");
        }
        cmd
    };
    let start = |e| BenchError::ToolStart {
        tool: DDSPERF.into(),
        source: e,
    };
    pin(c.cpus.1);
    let mut pong = command(c.seconds + 15)
        .args(["pong", "waitset"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .map_err(start)?;
    pin(c.cpus.0);
    let out = command(c.seconds)
        .args(["-Qminmatch:1", "-Qinitwait:10", "ping", "size"])
        .arg(PAYLOAD.to_string())
        .arg("waitset")
        .stdin(Stdio::null())
        .output()
        .map_err(start);
    let _ = pong.kill();
    let _ = pong.wait();
    let out = out?;
    let text = String::from_utf8_lossy(&out.stdout);
    let windows: Vec<Window> = text.lines().filter_map(parse_window).skip(1).collect();
    if !out.status.success() || windows.is_empty() {
        let said = if out.stderr.is_empty() {
            last_line(&out.stdout)
        } else {
            last_line(&out.stderr)
        };
        let what = if out.status.success() {
            "printed no round trips after its first second".into()
        } else {
            format!("ping exited with {}", out.status)
        };
        return Err(BenchError::Tool {
            tool: DDSPERF.into(),
            what,
            said,
        });
    }
    Ok(windows)
}

#[cfg(test)]
mod tests {
    use super::*;

    const LINE: &str = "[29270] 2.000  vm:29260 size 104 mean 21.767us min 16.700us 50% 22.938us 90% 25.598us 99% 37.539us max 516.362us cnt 22873";

    #[test]
    fn a_ping_line_gives_its_window_and_other_lines_none() {
        assert_eq!(
            parse_window(LINE),
            Some(Window {
                p50: 22_938,
                p90: 25_598,
                p99: 37_539,
                max: 516_362,
                count: 22_873,
            })
        );
        for other in [
            "[29270] 2.000  rss:7.8MB vcsw:45931 ivcsw:257 recvUC:6%+15% pong:10%+23%",
            "[29270] 2.000  discarded 0 rexmit 0 Trexmit 0 Tthrottle 0 Nthrottle 0",
            "[29270] participant vm:29260: new",
            "[1] 2.000 sublat vm:1 size 104 mean 1us min 1us 50% 1us 90% 1us 99% 1us max 1us cnt 3",
            "[1] 2.000 vm:1 size 104 mean 1us min 1us 50% xus 90% 1us 99% 1us max 1us cnt 3",
        ] {
            assert_eq!(parse_window(other), None, "{other}");
        }
    }

    fn window(p50: u64, p99: u64, max: u64, count: u64) -> Window {
        Window {
            p50,
            p90: (p50 + p99) / 2,
            p99,
            max,
            count,
        }
    }

    #[test]
    fn pooled_quantiles_of_equal_windows_are_theirs() {
        let w = [window(20, 40, 500, 1000); 3];
        assert_eq!(pooled(&w, 0.5), Some(20));
        assert_eq!(pooled(&w, 0.99), Some(40));
        assert_eq!(pooled(&[], 0.5), None);
    }

    #[test]
    fn pooled_quantiles_weigh_windows_by_count_and_never_undershoot() {
        // A big window at 20/40 and a small slow one at 100/300: half of all
        // values are ≤ 20 (the big one's half is 0.5 × 9000 = 4500 of 10 000, not
        // enough), so the pooled median is the big window's 90 % (30): 0.9 × 9000
        // = 8100 ≥ 5000.
        let w = [window(20, 40, 50, 9000), window(100, 300, 400, 1000)];
        assert_eq!(pooled(&w, 0.5), Some(30));
        // 99 % of 10 000 = 9900: the big window whole (9000, at its max 50) and
        // the small one's 90 % (900, at 200): 9900 at 200.
        assert_eq!(pooled(&w, 0.99), Some(200));
        // The pooled p50 is at least every point that leaves under half below.
        assert!(pooled(&w, 0.5).unwrap() >= 20);
    }
}
