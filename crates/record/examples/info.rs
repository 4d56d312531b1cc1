//! Prints what a `run.mcap` holds: per channel the messages and their time span,
//! the attachments and every metadata record.
//!
//! `cargo run -p deltacell-record --example info -- runs/case1/run.mcap`

use std::path::PathBuf;

use deltacell_record::read::Recording;

fn main() -> std::io::Result<()> {
    let path: PathBuf = std::env::args_os()
        .nth(1)
        .map_or_else(|| "runs/case1/run.mcap".into(), PathBuf::from);
    let size = std::fs::metadata(&path)?.len();
    let rec = Recording::open(&path)?;
    println!("{}: {:.1} MB", path.display(), size as f64 / 1e6);
    for c in &rec.channels {
        let msgs = rec.topic(&c.topic);
        let span = match (msgs.first(), msgs.last()) {
            (Some(a), Some(b)) => format!("log time {} .. {} ns", a.log_time, b.log_time),
            _ => "no messages".into(),
        };
        let bytes: usize = msgs.iter().map(|m| m.data.len()).sum();
        println!(
            "  {} ({}, {}): {} messages, {:.1} MB of payload, {span}",
            c.topic,
            c.schema_name,
            c.message_encoding,
            msgs.len(),
            bytes as f64 / 1e6
        );
    }
    for a in &rec.attachments {
        println!(
            "  attachment {} ({}, {} bytes)",
            a.name,
            a.media_type,
            a.data.len()
        );
    }
    for (name, m) in &rec.metadata {
        println!("  metadata {name}:");
        for (k, v) in m {
            let v = if v.chars().count() > 160 {
                format!("{}…", v.chars().take(160).collect::<String>())
            } else {
                v.clone()
            };
            println!("    {k} = {v}");
        }
    }
    Ok(())
}
