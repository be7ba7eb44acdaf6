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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CycleTiming {
    /// Perception, per scan line.
    pub perception: StageTiming,
    /// Localization, per call (predict or a scan line's updates).
    pub localization: StageTiming,
    /// Control, per cycle.
    pub control: StageTiming,
}

impl fmt::Display for CycleTiming {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = |t: &StageTiming| format!("{:.1} µs mean, {:.1} µs max over {}", t.mean_us(), t.max_ns as f64 * 1e-3, t.count);
        write!(f, "perception {}; localization {}; control {}", s(&self.perception), s(&self.localization), s(&self.control))
    }
}
