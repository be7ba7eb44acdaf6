//! What the autopilot tells its runner: the command of each control cycle, the pose estimate,
//! the events of the block traversal (first paper, "Path Generation and Turning": rows entered
//! and left, the posts it localizes on), the route progress and per-stage timing.

use std::fmt;
use std::time::Duration;

use orchard_core::Stamp;

use super::plan::LegKind;

/// The command of one control cycle.
#[derive(Debug, Clone, PartialEq)]
pub enum PilotCommand {
    /// Drive at this speed and steering angle.
    Drive {
        /// Speed (m/s, ≥ 0).
        speed_m_s: f64,
        /// Steering angle α (rad, > 0 left).
        steer_rad: f64,
    },
    /// Stop now; the reason is a sentence with the numbers.
    Stop {
        /// Why.
        reason: String,
    },
    /// The route is driven; stay stopped.
    Done,
}

/// The pose estimate in the map's block frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseReport {
    /// Time of the estimate (the newest encoder reading).
    pub stamp: Stamp,
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading (rad).
    pub yaw: f64,
    /// Covariance of (x, y, yaw), row-major.
    pub covariance: [[f64; 3]; 3],
}

impl PoseReport {
    /// The covariance as nine numbers, row by row.
    pub fn covariance_row_major(&self) -> [f64; 9] {
        let c = &self.covariance;
        [
            c[0][0], c[0][1], c[0][2], c[1][0], c[1][1], c[1][2], c[2][0], c[2][1], c[2][2],
        ]
    }
}

/// Something that happened on the way.
#[derive(Debug, Clone, PartialEq)]
pub enum PilotEvent {
    /// The vehicle came within the attempt distance of a lane's row-end line on the route.
    RowEntryAttempted {
        /// When.
        stamp: Stamp,
        /// Lane.
        lane: usize,
    },
    /// The rear axle crossed the row-end line into the expected lane.
    RowEntered {
        /// When.
        stamp: Stamp,
        /// Lane.
        lane: usize,
        /// Estimated distance from the lane's driving line at the crossing (m, > 0 left).
        offset_m: f64,
    },
    /// The rear axle crossed the row-end line too far from the lane's driving line.
    RowEntryFailed {
        /// When.
        stamp: Stamp,
        /// Lane.
        lane: usize,
        /// Estimated offset (m).
        offset_m: f64,
    },
    /// The rear axle crossed the far row-end line of a lane it had entered.
    RowCompleted {
        /// When.
        stamp: Stamp,
        /// Lane.
        lane: usize,
    },
    /// A map post expected in view was not associated (module `safety`).
    PostMissing {
        /// When.
        stamp: Stamp,
        /// Landmark id.
        landmark: usize,
        /// Distance driven while it was expected (m).
        expected_over_m: f64,
    },
    /// Perception-only variant: a post sighting placed the row-end line ahead.
    RowEndFix {
        /// When.
        stamp: Stamp,
        /// Lane of the row end.
        lane: usize,
        /// Correction of the position along the lane (m).
        correction_m: f64,
    },
    /// The vehicle was commanded to stop.
    Stopped {
        /// When.
        stamp: Stamp,
        /// Why.
        reason: String,
    },
    /// Driving resumed after a stop that cleared.
    Resumed {
        /// When.
        stamp: Stamp,
    },
    /// The route was driven to its end.
    Finished {
        /// When.
        stamp: Stamp,
    },
}

/// Where the vehicle is on its route.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RouteProgress {
    /// Arc length of the closest route point (m).
    pub s_m: f64,
    /// Route length (m).
    pub length_m: f64,
    /// Index of the current leg.
    pub leg: usize,
    /// Number of legs.
    pub legs: usize,
    /// What the current leg is.
    pub leg_kind: LegKind,
    /// Lanes entered so far.
    pub lanes_entered: usize,
    /// Lanes driven to their far end.
    pub lanes_completed: usize,
    /// Lanes on the route.
    pub lanes_total: usize,
    /// Whether the route is finished.
    pub done: bool,
}

/// Wall-clock time spent in one stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StageTiming {
    /// Calls timed.
    pub count: u64,
    /// Total (ns).
    pub total_ns: u64,
    /// Longest call (ns).
    pub max_ns: u64,
}

impl StageTiming {
    /// Adds one call.
    pub fn add(&mut self, d: Duration) {
        let ns = d.as_nanos().min(u64::MAX as u128) as u64;
        self.count += 1;
        self.total_ns += ns;
        self.max_ns = self.max_ns.max(ns);
    }

    /// Mean per call (µs).
    pub fn mean_us(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.total_ns as f64 / self.count as f64 * 1e-3
        }
    }
}

/// Per-stage timing: perception per scan line (projection, blobs, row window and detection,
/// obstacle check), localization (EKF predict per encoder reading, updates per scan line) and
/// control per cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleTiming {
    /// Perception, per scan line.
    pub perception: StageTiming,
    /// Localization, per call (predict or a scan line's updates).
    pub localization: StageTiming,
    /// Control, per cycle.
    pub control: StageTiming,
    /// Perception and localization of one scan line together (the part of a cycle that runs
    /// per scan line; its `max_ns` plus control's bounds the longest cycle).
    pub scan_line: StageTiming,
    /// Histogram of `scan_line` in [`SCAN_LINE_BUCKET_US`] buckets, the last one open-ended.
    pub scan_line_histogram: [u64; SCAN_LINE_BUCKETS],
    /// `scan_line` as the thread's CPU time, which leaves out the time the operating system
    /// gave the core to other processes (empty where the platform has no thread clock).
    pub scan_line_cpu: StageTiming,
    /// `control` as the thread's CPU time.
    pub control_cpu: StageTiming,
}

/// Width of one bucket of [`CycleTiming::scan_line_histogram`] (µs).
pub const SCAN_LINE_BUCKET_US: u64 = 100;
/// Buckets of [`CycleTiming::scan_line_histogram`]: 0-5 ms in 0.1 ms steps, then one for the rest.
pub const SCAN_LINE_BUCKETS: usize = 51;

impl Default for CycleTiming {
    fn default() -> Self {
        CycleTiming {
            perception: StageTiming::default(),
            localization: StageTiming::default(),
            control: StageTiming::default(),
            scan_line: StageTiming::default(),
            scan_line_histogram: [0; SCAN_LINE_BUCKETS],
            scan_line_cpu: StageTiming::default(),
            control_cpu: StageTiming::default(),
        }
    }
}

impl CycleTiming {
    /// Adds one scan line's perception and localization time.
    pub fn add_scan_line(&mut self, d: Duration) {
        self.scan_line.add(d);
        let us = (d.as_micros().min(u64::MAX as u128) as u64) / SCAN_LINE_BUCKET_US;
        self.scan_line_histogram[(us as usize).min(SCAN_LINE_BUCKETS - 1)] += 1;
    }

    /// The longest cycle as CPU time (µs): the longest scan line's plus the longest control
    /// step's; `None` where the platform has no thread clock.
    pub fn cycle_max_cpu_us(&self) -> Option<f64> {
        (self.scan_line_cpu.count > 0)
            .then(|| (self.scan_line_cpu.max_ns + self.control_cpu.max_ns) as f64 * 1e-3)
    }

    /// The `q` quantile (0-1) of the scan-line time, as the upper edge of its bucket (µs);
    /// `None` without scan lines or when it falls in the open-ended last bucket.
    pub fn scan_line_quantile_us(&self, q: f64) -> Option<f64> {
        let n: u64 = self.scan_line_histogram.iter().sum();
        if n == 0 {
            return None;
        }
        let rank = (q.clamp(0.0, 1.0) * n as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (k, c) in self.scan_line_histogram.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return (k + 1 < SCAN_LINE_BUCKETS)
                    .then(|| ((k as u64 + 1) * SCAN_LINE_BUCKET_US) as f64);
            }
        }
        None
    }
}

impl fmt::Display for CycleTiming {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = |t: &StageTiming| {
            format!(
                "{:.1} µs mean, {:.1} µs max over {}",
                t.mean_us(),
                t.max_ns as f64 * 1e-3,
                t.count
            )
        };
        write!(
            f,
            "perception {}; localization {}; control {}; scan line {}",
            s(&self.perception),
            s(&self.localization),
            s(&self.control),
            s(&self.scan_line)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scan_line_quantiles_come_from_the_histogram() {
        let mut t = CycleTiming::default();
        assert_eq!(t.scan_line_quantile_us(0.99), None);
        // 98 lines of 150 µs, one of 1.25 ms, one of 7 ms (beyond the histogram).
        for _ in 0..98 {
            t.add_scan_line(Duration::from_micros(150));
        }
        t.add_scan_line(Duration::from_micros(1250));
        t.add_scan_line(Duration::from_millis(7));
        assert_eq!(t.scan_line.count, 100);
        assert_eq!(t.scan_line.max_ns, 7_000_000);
        assert_eq!(t.scan_line_quantile_us(0.5), Some(200.0));
        assert_eq!(t.scan_line_quantile_us(0.98), Some(200.0));
        assert_eq!(t.scan_line_quantile_us(0.99), Some(1300.0));
        assert_eq!(t.scan_line_quantile_us(1.0), None);
    }

    #[test]
    fn the_cpu_bound_adds_the_longest_scan_line_and_control_step() {
        let mut t = CycleTiming::default();
        assert_eq!(t.cycle_max_cpu_us(), None);
        t.scan_line_cpu.add(Duration::from_micros(900));
        t.scan_line_cpu.add(Duration::from_micros(300));
        t.control_cpu.add(Duration::from_micros(40));
        assert_eq!(t.cycle_max_cpu_us(), Some(940.0));
    }

    #[test]
    fn the_thread_clock_leaves_out_the_time_off_the_core() {
        // The thread clock leaves out the time the thread is off the core: 20 ms asleep is
        // almost no CPU time.
        let c0 = cpu_time::ThreadTime::try_now().expect("a thread clock on this platform");
        std::thread::sleep(Duration::from_millis(20));
        assert!(c0.try_elapsed().unwrap() < Duration::from_millis(10));
    }
}
