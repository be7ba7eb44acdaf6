//! The rolling window of row points for tree-row detection (first paper, "Tree Row Detection
//! and Following": RANSAC on the points to the left and right of the vehicle). The rotating
//! scanner's plane sweeps through the trunk/canopy band of each side for only part of every
//! half turn of the motor, so one scan line is not enough: the window keeps the band points of
//! the last `row_window_s` seconds in the odometry frame (motion-compensated by dead
//! reckoning, which drifts far less than a centimetre over a second) and moves them into the
//! current vehicle frame for each detection.
//!
//! Known failure cases: while the plane is near vertical for longer than the window, one side
//! has too few points and there is no detection (`TooFewPoints`), which is not an error.

use std::collections::VecDeque;

use orchard_core::Vec2;
use orchard_perception::rows::{detect_rows, RowConfig, RowDetection, RowError};

use super::inputs::OdomPose;

/// Rolling window of band points.
#[derive(Debug, Clone, Default)]
pub struct RowWindow {
    lines: VecDeque<(u64, Vec<Vec2>)>,
    scratch: Vec<Vec2>,
}

impl RowWindow {
    /// Adds the band points of a line ending at `t_ns` and forgets lines older than `span_ns`.
    pub fn push(&mut self, t_ns: u64, points: Vec<Vec2>, span_ns: u64) {
        self.lines.push_back((t_ns, points));
        while self
            .lines
            .front()
            .is_some_and(|(t, _)| t_ns.saturating_sub(*t) > span_ns)
        {
            self.lines.pop_front();
        }
    }

    /// Detects the rows in the window seen from `pose`, with at most `max_points` points (an
    /// even subsample of those inside the detector's window).
    pub fn detect(
        &mut self,
        pose: &OdomPose,
        cfg: &RowConfig,
        max_points: usize,
    ) -> Result<RowDetection, RowError> {
        self.scratch.clear();
        for (_, pts) in &self.lines {
            for q in pts {
                let l = pose.local(*q);
                if l.x >= cfg.window_x_m[0]
                    && l.x <= cfg.window_x_m[1]
                    && l.y.abs() <= cfg.max_lateral_m
                {
                    self.scratch.push(l);
                }
            }
        }
        if self.scratch.len() > max_points {
            let stride = self.scratch.len() as f64 / max_points as f64;
            let picked: Vec<Vec2> = (0..max_points)
                .map(|k| self.scratch[(k as f64 * stride) as usize])
                .collect();
            self.scratch = picked;
        }
        detect_rows(&self.scratch, cfg)
    }
}
