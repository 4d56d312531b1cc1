//! The run folder after a lost logger: cut back to what every file holds.

use std::path::Path;

use deltacell_run_folder as run_folder;

/// After the logger was lost mid-run: completes `run.mcap` up to its last
/// complete iteration ([`deltacell_record::recover`]: cut back, index added), then
/// cuts `iterations.csv` and `trace.csv` back to the iterations both
/// `summary.json` and the record hold, and drops from the summary any the record
/// lacks (the writer commits an iteration after the other files), saying where
/// the record ends (`record_ends`). The summary is replaced atomically, the CSV
/// files are appended to, so a logger stopped mid-write can leave a row or a part
/// of one beyond it. Returns the last completed iteration, described.
pub(crate) fn trim_to_completed(out: &Path) -> Option<String> {
    let mut summary = run_folder::read_summary(out).ok()?;
    let record = out.join(deltacell_record::FILE_NAME);
    let in_record: Option<Vec<(String, u32)>> = record
        .exists()
        .then(|| deltacell_record::recover(&record).ok())
        .flatten()
        .filter(|r| !r.was_complete)
        .map(|r| r.iterations.into_iter().map(|(_, c, k)| (c, k)).collect());
    let mut done: Vec<(String, u32)> = Vec::new();
    for c in &mut summary.controllers {
        if let Some(kept) = &in_record {
            c.iterations
                .retain(|it| kept.iter().any(|(n, k)| *n == c.name && *k == it.k));
        }
        done.extend(c.iterations.iter().map(|it| (c.name.clone(), it.k)));
    }
    let ends = match done.last() {
        Some((name, k)) => format!("iteration {k} of {name}"),
        None => "none completed".into(),
    };
    if in_record.is_some() {
        summary.record_ends = Some(format!(
            "{ends}: the logger was lost; run.mcap, iterations.csv and trace.csv hold every sample up to there"
        ));
        let _ = run_folder::replace_summary(out, &summary);
    }
    // Rows are written in order: keep the header and the rows of completed
    // iterations (name in column 0, k in column `k`), up to the first other one.
    let trim = |file: &str, k: usize| {
        let path = out.join(file);
        let Ok(text) = std::fs::read_to_string(&path) else {
            return;
        };
        let mut keep = 0;
        for (n, line) in text.split_inclusive('\n').enumerate() {
            let f: Vec<&str> = line.trim_end().split(',').collect();
            let ours = n == 0
                || (f.len() > k
                    && done
                        .iter()
                        .any(|(name, kk)| f[0] == name && f[k] == kk.to_string()));
            if !line.ends_with('\n') || !ours {
                break;
            }
            keep += line.len();
        }
        if keep < text.len()
            && let Ok(f) = std::fs::OpenOptions::new().write(true).open(&path)
        {
            let _ = f.set_len(keep as u64);
        }
    };
    trim("iterations.csv", 2);
    trim("trace.csv", 1);
    for tmp in ["summary.tmp", "latency.json.tmp"] {
        let _ = std::fs::remove_file(out.join(tmp));
    }
    Some(ends)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lost_logger_s_files_are_cut_back_to_the_completed_iterations() {
        let dir = std::env::temp_dir().join(format!("deltacell-trim-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let controller = |name: &str, n: u32| run_folder::ControllerResult {
            name: name.into(),
            kind: name.into(),
            iterations: (1..=n)
                .map(deltacell_run_folder::IterationMetrics::example)
                .collect(),
            failure: None,
            trace: Vec::new(),
        };
        let summary = serde_json::to_string(&run_folder::Summary {
            format: run_folder::FORMAT,
            mode: "lockstep".into(),
            settings: Vec::new(),
            changes: Vec::new(),
            config: "c.toml".into(),
            cell: "c".into(),
            seed: 1,
            period_s: 0.001,
            metrics_over: String::new(),
            controllers: vec![controller("pid", 2), controller("mbilc", 1)],
            record_ends: None,
        })
        .unwrap();
        std::fs::write(dir.join("summary.json"), summary).unwrap();
        std::fs::write(dir.join("summary.tmp"), "{").unwrap();
        let head = "controller,kind,k,rmse\n";
        let whole = "pid,pid,1,0.1\npid,pid,2,0.1\nmbilc,mbilc,1,0.2\n";
        // A row the summary did not get to, and part of one.
        std::fs::write(
            dir.join("iterations.csv"),
            format!("{head}{whole}mbilc,mbilc,2,0.2\nmbilc,mb"),
        )
        .unwrap();
        let thead = "controller,k,i,x\n";
        let trace = "pid,1,0,1.0\npid,1,1,1.0\npid,2,0,1.0\nmbilc,1,0,2.0\n";
        std::fs::write(
            dir.join("trace.csv"),
            format!("{thead}{trace}mbilc,2,0,2.0\nmbilc,2,1,2."),
        )
        .unwrap();
        assert_eq!(
            trim_to_completed(&dir).as_deref(),
            Some("iteration 1 of mbilc")
        );
        let read = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap();
        assert_eq!(read("iterations.csv"), format!("{head}{whole}"));
        assert_eq!(read("trace.csv"), format!("{thead}{trace}"));
        assert!(!dir.join("summary.tmp").exists());
        // Files that agree already are left alone.
        assert_eq!(
            trim_to_completed(&dir).as_deref(),
            Some("iteration 1 of mbilc")
        );
        assert_eq!(read("iterations.csv"), format!("{head}{whole}"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
