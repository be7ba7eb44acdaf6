//! The driven route and its speed profile (first paper, "Path Generation and Turning": row
//! following segments joined by end-of-row turns, Figure 3 left): an approach from the start
//! pose to the first lane, the coverage route ([`plan_coverage`]) and a straight run-out into
//! the headland after the last lane, sampled every [`STEP_M`], with a target speed per sample —
//! the row speed in the lanes, the turn speed elsewhere, and a backward pass that keeps every
//! slow-down within the deceleration limit, ending at rest.
//!
//! Known failure cases: the approach is a straight line from the start position, so a start
//! pose facing away from the first lane is refused rather than turned around
//! (`MAX_APPROACH_M`, `MAX_APPROACH_HEADING_RAD`).

use orchard_core::{wrap_angle, Vec2};

use crate::coverage::{plan_coverage, CoverageRoute, Lane, RouteSegment};
use crate::localization::PoseEstimate;
use crate::path::{Path, PathPoint, Piece};

use super::config::AutopilotConfig;

/// Sample step of the route (m).
pub const STEP_M: f64 = 0.1;
/// Longest approach from the start pose to the first lane (m).
pub const MAX_APPROACH_M: f64 = 30.0;
/// Largest angle between the start heading and the approach direction (rad): 45°.
pub const MAX_APPROACH_HEADING_RAD: f64 = std::f64::consts::FRAC_PI_4;

/// What a leg of the route is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LegKind {
    /// From the start pose to the first lane's row-end line.
    Approach,
    /// Row following along a lane.
    Row {
        /// Lane index.
        lane: usize,
        /// Driven from the start side to the end side.
        forward: bool,
    },
    /// A headland turn.
    Turn {
        /// Lane left.
        from: usize,
        /// Lane entered.
        to: usize,
    },
    /// Into the headland after the last lane.
    RunOut,
}

/// One leg: its kind and arc-length span in the sampled route.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leg {
    /// What it is.
    pub kind: LegKind,
    /// Arc length at its start (m).
    pub s_start: f64,
    /// Arc length at its end (m).
    pub s_end: f64,
    /// First point.
    pub start: Vec2,
    /// Last point.
    pub end: Vec2,
}

/// The sampled route with speeds.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The coverage route between the approach and the run-out.
    pub route: CoverageRoute,
    /// Samples, arc length continuous.
    pub samples: Vec<PathPoint>,
    /// Target speed per sample (m/s).
    pub speed: Vec<f64>,
    /// Legs in driving order.
    pub legs: Vec<Leg>,
}

fn straight(from: Vec2, to: Vec2) -> Path {
    let d = to - from;
    let mut p = Path::new(from, d.y.atan2(d.x));
    p.push(Piece::straight(d.norm()));
    p
}

impl Plan {
    /// Plans the route over `lanes` from `start`.
    pub fn new(
        lanes: &[Lane],
        cfg: &AutopilotConfig,
        start: &PoseEstimate,
    ) -> Result<Plan, String> {
        let route = plan_coverage(lanes, &cfg.vehicle, &cfg.coverage).map_err(|e| e.to_string())?;
        let first = route.segments.first().ok_or("empty coverage route")?.path();
        let entry = first.start;
        let d = entry - start.position();
        if d.norm() > MAX_APPROACH_M {
            return Err(format!("the start pose ({:.2}, {:.2}) is {:.1} m from the first lane's entry ({:.2}, {:.2}); at most {MAX_APPROACH_M} m is driven to it", start.x, start.y, d.norm(), entry.x, entry.y));
        }
        let mut paths: Vec<(LegKind, Path)> = Vec::new();
        if d.norm() > 0.05 {
            let off = wrap_angle(d.y.atan2(d.x) - start.theta);
            let lane_off = wrap_angle(first.start_heading - start.theta);
            if off.abs() > MAX_APPROACH_HEADING_RAD || lane_off.abs() > MAX_APPROACH_HEADING_RAD {
                return Err(format!(
                    "the start heading {:.1}° is {:.1}° off the direction to the first lane's entry and {:.1}° off the lane; at most {:.0}° is accepted",
                    start.theta.to_degrees(),
                    off.to_degrees(),
                    lane_off.to_degrees(),
                    MAX_APPROACH_HEADING_RAD.to_degrees()
                ));
            }
            paths.push((LegKind::Approach, straight(start.position(), entry)));
        }
        for seg in &route.segments {
            let kind = match seg {
                RouteSegment::Row { lane, forward, .. } => LegKind::Row {
                    lane: *lane,
                    forward: *forward,
                },
                RouteSegment::Turn { from, to, .. } => LegKind::Turn {
                    from: *from,
                    to: *to,
                },
            };
            paths.push((kind, seg.path().clone()));
        }
        let last = route
            .segments
            .last()
            .ok_or("empty coverage route")?
            .path()
            .end();
        if cfg.run_out_m > 0.0 {
            let mut p = Path::new(last.position, last.heading);
            p.push(Piece::straight(cfg.run_out_m));
            paths.push((LegKind::RunOut, p));
        }
        let mut samples: Vec<PathPoint> = Vec::new();
        let mut legs = Vec::new();
        let mut speed = Vec::new();
        for (kind, path) in &paths {
            let pts = path.sample(STEP_M);
            let (s0, turns) = match samples.last() {
                Some(l) => (
                    l.s,
                    ((l.heading - pts[0].heading) / std::f64::consts::TAU).round(),
                ),
                None => (0.0, 0.0),
            };
            let v = match kind {
                LegKind::Row { .. } => cfg.row_speed_mps,
                _ => cfg.turn_speed_mps,
            };
            let skip = usize::from(!samples.is_empty());
            for p in pts.iter().skip(skip) {
                samples.push(PathPoint {
                    s: p.s + s0,
                    heading: p.heading + turns * std::f64::consts::TAU,
                    ..*p
                });
                speed.push(v);
            }
            let end = samples.last().map_or(s0, |p| p.s);
            legs.push(Leg {
                kind: *kind,
                s_start: s0,
                s_end: end,
                start: pts[0].position,
                end: pts[pts.len() - 1].position,
            });
        }
        // Backward pass: v_i ≤ √(v_{i+1}² + 2·a·Δs), at rest at the end.
        let a = cfg.safety.decel_mps2;
        if let Some(v) = speed.last_mut() {
            *v = 0.0;
        }
        for i in (0..speed.len().saturating_sub(1)).rev() {
            let ds = samples[i + 1].s - samples[i].s;
            speed[i] = speed[i].min((speed[i + 1] * speed[i + 1] + 2.0 * a * ds).sqrt());
        }
        Ok(Plan {
            route,
            samples,
            speed,
            legs,
        })
    }

    /// Total length (m).
    pub fn length(&self) -> f64 {
        self.samples.last().map_or(0.0, |p| p.s)
    }

    /// Index of the leg containing arc length `s`.
    pub fn leg_at(&self, s: f64) -> usize {
        self.legs
            .iter()
            .position(|l| s < l.s_end)
            .unwrap_or(self.legs.len().saturating_sub(1))
    }

    /// Index of the sample at or before `s`.
    pub fn index_at(&self, s: f64) -> usize {
        self.samples.partition_point(|p| p.s <= s).saturating_sub(1)
    }

    /// Target speed at arc length `s`, interpolated.
    pub fn speed_at(&self, s: f64) -> f64 {
        let i = self.index_at(s);
        let j = (i + 1).min(self.samples.len() - 1);
        let (a, b) = (&self.samples[i], &self.samples[j]);
        let u = if b.s > a.s {
            ((s - a.s) / (b.s - a.s)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        self.speed[i] + (self.speed[j] - self.speed[i]) * u
    }
}
