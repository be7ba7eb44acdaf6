//! What a bag holds: message counts and time spans, overall and per topic.

use std::path::PathBuf;

use orchard_core::Stamp;
use serde::Serialize;

/// Overview of a bag, as `ros2 bag info` shows it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct BagSummary {
    /// The bag file.
    pub path: PathBuf,
    /// Number of messages on all topics.
    pub messages: u64,
    /// Topics in the order they were added to the bag.
    pub topics: Vec<TopicSummary>,
    /// Earliest message log time (zero for a bag without messages).
    pub start: Stamp,
    /// Latest message log time (zero for a bag without messages).
    pub end: Stamp,
    /// File size in bytes.
    pub bytes: u64,
}

impl BagSummary {
    /// Time from the first to the last message, in seconds.
    pub fn duration_secs(&self) -> f64 {
        self.end.0.saturating_sub(self.start.0) as f64 * 1e-9
    }

    /// The summary of one topic, if the bag has it.
    pub fn topic(&self, name: &str) -> Option<&TopicSummary> {
        self.topics.iter().find(|t| t.topic == name)
    }
}

/// Overview of one topic.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct TopicSummary {
    /// Topic name, e.g. `/scan`.
    pub topic: String,
    /// ROS type, e.g. `sensor_msgs/msg/LaserScan`; empty when the channel has no schema.
    pub type_name: String,
    /// Number of messages.
    pub count: u64,
    /// Log time of the earliest message (zero when there is none).
    pub first: Stamp,
    /// Log time of the latest message (zero when there is none).
    pub last: Stamp,
}

impl TopicSummary {
    /// Mean message rate in Hz: `(count - 1) / (last - first)`; zero for fewer than two
    /// messages or a zero time span.
    pub fn rate_hz(&self) -> f64 {
        let span = self.last.0.saturating_sub(self.first.0);
        if self.count < 2 || span == 0 {
            return 0.0;
        }
        (self.count - 1) as f64 / (span as f64 * 1e-9)
    }

    pub(crate) fn new(topic: &str, type_name: &str) -> Self {
        TopicSummary {
            topic: topic.to_string(),
            type_name: type_name.to_string(),
            count: 0,
            first: Stamp(0),
            last: Stamp(0),
        }
    }

    /// Counts one more message at `t`.
    pub(crate) fn record(&mut self, t: Stamp) {
        if self.count == 0 {
            self.first = t;
            self.last = t;
        } else {
            self.first = self.first.min(t);
            self.last = self.last.max(t);
        }
        self.count += 1;
    }
}

/// Overall counts and time span of a set of topics.
pub(crate) fn totals(topics: &[TopicSummary]) -> (u64, Stamp, Stamp) {
    let used = topics.iter().filter(|t| t.count > 0);
    let messages = topics.iter().map(|t| t.count).sum();
    let start = used.clone().map(|t| t.first).min().unwrap_or(Stamp(0));
    let end = used.map(|t| t.last).max().unwrap_or(Stamp(0));
    (messages, start, end)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_counts_intervals() {
        let mut t = TopicSummary::new("/a", "std_msgs/msg/String");
        assert_eq!(t.rate_hz(), 0.0);
        for i in 0..11 {
            t.record(Stamp(1_000_000_000 + i * 100_000_000));
        }
        assert!((t.rate_hz() - 10.0).abs() < 1e-9);
        assert_eq!(t.first, Stamp(1_000_000_000));
        assert_eq!(t.last, Stamp(2_000_000_000));
    }

    #[test]
    fn totals_ignore_empty_topics() {
        let mut a = TopicSummary::new("/a", "x");
        a.record(Stamp(5));
        a.record(Stamp(9));
        let b = TopicSummary::new("/b", "y");
        assert_eq!(totals(&[a, b]), (2, Stamp(5), Stamp(9)));
        assert_eq!(totals(&[]), (0, Stamp(0), Stamp(0)));
    }
}
