//! `orchard info BAG`: what `ros2 bag info` shows about a bag, as text or one JSON object.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use orchard_io::{BagReader, BagSummary};

/// Arguments of `orchard info`.
#[derive(clap::Args)]
pub struct Args {
    /// The bag (.mcap file).
    bag: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Prints the summary of a bag.
pub fn run(a: Args) -> anyhow::Result<()> {
    let reader =
        BagReader::open(&a.bag).with_context(|| format!("cannot open bag {}", a.bag.display()))?;
    let summary = reader.summary()?;
    let encodings: Vec<String> = summary
        .topics
        .iter()
        .map(|t| reader.encoding(&t.topic).unwrap_or("").to_string())
        .collect();
    let text = if a.json {
        format!(
            "{}\n",
            serde_json::to_string_pretty(&to_json(&summary, &encodings))?
        )
    } else {
        to_text(&summary, &encodings)
    };
    // A closed pipe (e.g. `| head`) is an error to report, not a panic.
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())?;
    out.flush()?;
    Ok(())
}

fn to_json(s: &BagSummary, encodings: &[String]) -> serde_json::Value {
    let topics: Vec<serde_json::Value> = s
        .topics
        .iter()
        .zip(encodings)
        .map(|(t, enc)| {
            serde_json::json!({
                "topic": t.topic,
                "type": t.type_name,
                "count": t.count,
                "rate_hz": t.rate_hz(),
                "serialization_format": enc,
                "first_ns": t.first.0,
                "last_ns": t.last.0,
            })
        })
        .collect();
    serde_json::json!({
        "file": s.path.display().to_string(),
        "bytes": s.bytes,
        "storage_id": "mcap",
        "duration_s": s.duration_secs(),
        "start_ns": s.start.0,
        "end_ns": s.end.0,
        "start_s": s.start.secs(),
        "end_s": s.end.secs(),
        "messages": s.messages,
        "topics": topics,
    })
}

fn to_text(s: &BagSummary, encodings: &[String]) -> String {
    let mut out = String::new();
    let line = |out: &mut String, key: &str, value: &str| {
        out.push_str(&format!("{:<19}{}\n", format!("{key}:"), value));
    };
    line(&mut out, "Files", &s.path.display().to_string());
    line(&mut out, "Bag size", &human_bytes(s.bytes));
    line(&mut out, "Storage id", "mcap");
    let d = s.end.0.saturating_sub(s.start.0);
    line(
        &mut out,
        "Duration",
        &format!("{}.{:09}s", d / 1_000_000_000, d % 1_000_000_000),
    );
    line(&mut out, "Start", &stamp_text(s.start.0));
    line(&mut out, "End", &stamp_text(s.end.0));
    line(&mut out, "Messages", &s.messages.to_string());
    let width = s.topics.iter().map(|t| t.topic.len()).max().unwrap_or(0);
    let twidth = s
        .topics
        .iter()
        .map(|t| t.type_name.len())
        .max()
        .unwrap_or(0);
    for (i, (t, enc)) in s.topics.iter().zip(encodings).enumerate() {
        let key = if i == 0 { "Topic information:" } else { "" };
        out.push_str(&format!(
            "{key:<19}Topic: {:<width$} | Type: {:<twidth$} | Count: {} | Rate: {:.2} Hz | Serialization Format: {}\n",
            t.topic,
            t.type_name,
            t.count,
            t.rate_hz(),
            enc,
        ));
    }
    if s.topics.is_empty() {
        line(&mut out, "Topic information", "");
    }
    out
}

/// Size with a binary unit, as `ros2 bag info` prints it (e.g. `10.7 KiB`).
fn human_bytes(b: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = b as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < UNITS.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{b} B")
    } else {
        format!("{v:.1} {}", UNITS[u])
    }
}

/// `YYYY-MM-DD hh:mm:ss.nnnnnnnnn UTC (seconds.nanoseconds)` of a ROS time in nanoseconds.
fn stamp_text(ns: u64) -> String {
    let secs = ns / 1_000_000_000;
    let nanos = ns % 1_000_000_000;
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let (y, m, d) = civil_from_days(days);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02}.{nanos:09} UTC ({secs}.{nanos:09})",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// Gregorian date of a day count since 1970-01-01.
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(19_723), (2024, 1, 1));
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
        assert_eq!(civil_from_days(11_017), (2000, 3, 1));
        assert_eq!(
            stamp_text(1_500_000_000),
            "1970-01-01 00:00:01.500000000 UTC (1.500000000)"
        );
    }

    #[test]
    fn sizes() {
        assert_eq!(human_bytes(10), "10 B");
        assert_eq!(human_bytes(10_918), "10.7 KiB");
        assert_eq!(human_bytes(3 * 1024 * 1024), "3.0 MiB");
    }
}
