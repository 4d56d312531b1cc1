//! The viewer (`deltacell fleet`): every cell seen on the line, from its status,
//! iterations, faults and liveliness token. [`Fleet`] is the table, a pure state
//! fed by what arrives; [`watch`] feeds it from Zenoh and prints it, or prints
//! each [`FleetEvent`] as a JSON line.

use std::collections::BTreeMap;
use std::io::{IsTerminal as _, Write};
use std::sync::mpsc::{RecvTimeoutError, channel};
use std::time::{Duration, Instant};

use deltacell_telemetry::{EventLine, Progress};
use zenoh::Wait as _;
use zenoh::sample::SampleKind;

use crate::keys::{self, Topic};
use crate::link::{self, Link};
use crate::message::FORMAT;
use crate::{CellStatus, FleetError, FleetEvent};

/// One cell as the viewer knows it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Row {
    /// Its last status.
    pub status: Option<CellStatus>,
    /// Its token is there.
    pub alive: bool,
    /// Its token vanished with the session under way.
    pub lost: bool,
    /// Its last fault's account.
    pub fault: Option<String>,
}

/// Every cell seen, by `<site>/<cell>`.
#[derive(Debug, Default)]
pub struct Fleet {
    /// The rows.
    pub cells: BTreeMap<String, Row>,
}

impl Fleet {
    /// A token appeared.
    pub fn alive(&mut self, cell: &str) -> FleetEvent {
        let row = self.cells.entry(cell.into()).or_default();
        row.alive = true;
        row.lost = false;
        FleetEvent::Alive { cell: cell.into() }
    }

    /// A token vanished: lost unless the cell's last status was final.
    pub fn vanished(&mut self, cell: &str) -> FleetEvent {
        let row = self.cells.entry(cell.into()).or_default();
        row.alive = false;
        let ended = row.status.as_ref().is_some_and(|s| s.state.is_final());
        row.lost = !ended;
        if ended {
            FleetEvent::Gone { cell: cell.into() }
        } else {
            FleetEvent::Lost { cell: cell.into() }
        }
    }

    /// A status arrived; `None` for one of a newer format than this viewer's.
    pub fn status(&mut self, cell: &str, status: CellStatus) -> Option<FleetEvent> {
        if status.format > FORMAT {
            return None;
        }
        let row = self.cells.entry(cell.into()).or_default();
        if let Some(f) = &status.last_fault {
            row.fault = Some(f.clone());
        }
        row.status = Some(status.clone());
        Some(FleetEvent::Status {
            cell: cell.into(),
            status,
        })
    }

    /// An event line arrived on `iteration` or `fault`.
    pub fn event(&mut self, cell: &str, topic: Topic, line: EventLine) -> Option<FleetEvent> {
        let row = self.cells.entry(cell.into()).or_default();
        match (&line.event, topic) {
            (Progress::Iteration { .. }, Topic::Iteration) => Some(FleetEvent::Iteration {
                cell: cell.into(),
                iteration: line,
            }),
            (Progress::Fault { text, .. }, Topic::Fault) => {
                row.fault = Some(text.clone());
                Some(FleetEvent::Fault {
                    cell: cell.into(),
                    fault: line,
                })
            }
            _ => None,
        }
    }

    /// The table: one line per cell.
    #[must_use]
    pub fn table(&self) -> String {
        let mut rows = vec![
            [
                "SITE",
                "CELL",
                "HOST",
                "STATE",
                "CONTROLLER",
                "K/N",
                "RMSE X (mm)",
                "ON TIME",
                "LAST FAULT",
            ]
            .map(String::from),
        ];
        for (id, r) in &self.cells {
            let (site, cell) = id.split_once('/').unwrap_or((id, ""));
            let s = r.status.as_ref();
            let state = if r.lost {
                "LOST".to_string()
            } else {
                s.map_or("seen", |s| state_name(s.state)).to_string()
            };
            rows.push([
                site.to_string(),
                cell.to_string(),
                s.map_or(String::new(), |s| s.host.clone()),
                state,
                s.and_then(|s| s.controller.clone()).unwrap_or_default(),
                s.map_or(String::new(), |s| format!("{}/{}", s.k, s.of)),
                s.and_then(|s| s.rmse_x_mm)
                    .map_or(String::new(), |v| format!("{v:.3}")),
                s.and_then(|s| s.on_time_pct)
                    .map_or("-".into(), |p| format!("{p:.2} %")),
                r.fault.clone().map(|f| clip(&f, 60)).unwrap_or_default(),
            ]);
        }
        let widths: Vec<usize> = (0..9)
            .map(|c| rows.iter().map(|r| r[c].chars().count()).max().unwrap_or(0))
            .collect();
        let mut out = String::new();
        for r in &rows {
            let cells: Vec<String> = r
                .iter()
                .zip(&widths)
                .map(|(v, w)| format!("{v:<w$}"))
                .collect();
            out.push_str(cells.join("  ").trim_end());
            out.push('\n');
        }
        out
    }
}

fn state_name(s: crate::RunState) -> &'static str {
    use crate::RunState as S;
    match s {
        S::Starting => "starting",
        S::Running => "running",
        S::Stopping => "stopping",
        S::Completed => "completed",
        S::Interrupted => "interrupted",
        S::Fault => "FAULT",
        S::Error => "error",
    }
}

fn clip(s: &str, n: usize) -> String {
    if s.chars().count() <= n {
        s.to_string()
    } else {
        let mut c: String = s.chars().take(n - 1).collect();
        c.push('…');
        c
    }
}

/// What a Zenoh callback hands the viewer's loop.
enum Seen {
    Token(String, bool),
    Data(String, Topic, Vec<u8>),
}

/// How to show what is seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    /// A table, redrawn on a terminal (printed on change otherwise).
    Table,
    /// Each [`FleetEvent`] as a JSON line.
    Json,
}

/// Watches the line through `link` and prints to `out` until `duration` (if any)
/// has passed.
///
/// # Errors
/// The session cannot be opened (an endpoint in use); `out` fails.
pub fn watch(
    link: &Link,
    output: Output,
    duration: Option<Duration>,
    out: &mut dyn Write,
) -> Result<(), FleetError> {
    let session = link::open(link)?;
    let (tx, rx) = channel::<Seen>();
    let t = tx.clone();
    let _tokens = session
        .liveliness()
        .declare_subscriber(keys::ALL_CELLS)
        .history(true)
        .callback(move |s| {
            if let Some((cell, None)) = keys::parse(s.key_expr().as_str()) {
                let _ = t.send(Seen::Token(cell, s.kind() == SampleKind::Put));
            }
        })
        .wait()
        .map_err(|e| FleetError::zenoh("liveliness subscriber", e))?;
    let _data = session
        .declare_subscriber(keys::ALL_TOPICS)
        .callback(move |s| {
            if let Some((cell, Some(topic))) = keys::parse(s.key_expr().as_str()) {
                let _ = tx.send(Seen::Data(cell, topic, s.payload().to_bytes().to_vec()));
            }
        })
        .wait()
        .map_err(|e| FleetError::zenoh("subscriber", e))?;
    let started = Instant::now();
    let terminal = output == Output::Table && std::io::stdout().is_terminal();
    let mut fleet = Fleet::default();
    let mut changed = true;
    let mut drawn = started - Duration::from_secs(1);
    let write_err = |e: std::io::Error| FleetError::Input(format!("writing the view: {e}"));
    loop {
        let left = duration.map(|d| d.saturating_sub(started.elapsed()));
        if left == Some(Duration::ZERO) {
            break;
        }
        let wait = left.map_or(Duration::from_millis(250), |l| {
            l.min(Duration::from_millis(250))
        });
        let event = match rx.recv_timeout(wait) {
            Ok(Seen::Token(cell, true)) => Some(fleet.alive(&cell)),
            Ok(Seen::Token(cell, false)) => Some(fleet.vanished(&cell)),
            Ok(Seen::Data(cell, Topic::Status, bytes)) => serde_json::from_slice(&bytes)
                .ok()
                .and_then(|s| fleet.status(&cell, s)),
            Ok(Seen::Data(cell, topic, bytes)) => serde_json::from_slice(&bytes)
                .ok()
                .and_then(|l| fleet.event(&cell, topic, l)),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => break,
        };
        match (output, event) {
            (Output::Json, Some(e)) => {
                let text = serde_json::to_string(&e).expect("events serialize");
                writeln!(out, "{text}")
                    .and_then(|()| out.flush())
                    .map_err(write_err)?;
            }
            (Output::Table, Some(_)) => changed = true,
            _ => {}
        }
        // The table is redrawn at most four times a second, when something changed.
        if output == Output::Table && changed && drawn.elapsed() >= Duration::from_millis(250) {
            let clear = if terminal { "\x1b[H\x1b[2J" } else { "" };
            writeln!(out, "{clear}{}", fleet.table())
                .and_then(|()| out.flush())
                .map_err(write_err)?;
            changed = false;
            drawn = Instant::now();
        }
    }
    let _ = session.close().wait();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::RunState;

    fn status(state: RunState) -> CellStatus {
        let mut s = CellStatus::starting("l", "c", "h", 1, "realtime");
        s.state = state;
        s.controller = Some("mbilc".into());
        s.k = 3;
        s.of = 15;
        s.rmse_x_mm = Some(2.5);
        s.on_time_pct = Some(99.5);
        s
    }

    #[test]
    fn a_token_that_vanishes_mid_run_is_lost_and_after_the_end_gone() {
        let mut f = Fleet::default();
        f.alive("l/c");
        f.status("l/c", status(RunState::Running));
        assert_eq!(f.vanished("l/c"), FleetEvent::Lost { cell: "l/c".into() });
        assert!(f.table().contains("LOST"));
        f.alive("l/c");
        f.status("l/c", status(RunState::Completed));
        assert_eq!(f.vanished("l/c"), FleetEvent::Gone { cell: "l/c".into() });
        assert!(!f.cells["l/c"].lost);
        // A cell never heard from but its token is lost too.
        assert_eq!(f.vanished("l/d"), FleetEvent::Lost { cell: "l/d".into() });
    }

    #[test]
    fn the_table_has_a_row_per_cell_with_its_figures() {
        let mut f = Fleet::default();
        f.status("l/c", status(RunState::Running));
        let mut s = status(RunState::Fault);
        s.cell = "d".into();
        s.last_fault = Some("trajectory (pid 9) hung".into());
        f.status("l/d", s);
        let t = f.table();
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 3, "{t}");
        assert!(lines[0].starts_with("SITE"));
        assert!(lines[1].contains("running") && lines[1].contains("3/15"));
        assert!(lines[1].contains("2.500") && lines[1].contains("99.50 %"));
        assert!(lines[2].contains("FAULT") && lines[2].contains("trajectory (pid 9) hung"));
    }

    #[test]
    fn a_newer_status_format_is_not_read() {
        let mut f = Fleet::default();
        let mut s = status(RunState::Running);
        s.format = FORMAT + 1;
        assert_eq!(f.status("l/c", s), None);
    }
}
