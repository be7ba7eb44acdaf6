//! Pure-pursuit steering for an Ackermann vehicle, the trajectory controller of the first
//! paper ("Vehicle", citing Roth & Batavia 2002: "the vehicle tracking a look-ahead point
//! 1.5 m ahead of it"), in the two driving modes of its "Tree Row Detection and Following":
//! following a path (the row centre line plus an offset, and the turns), and keeping a fixed
//! distance to a measured canopy or trunk line.
//!
//! With the look-ahead point at angle α from the vehicle heading and distance l_d from the
//! rear axle, the arc through it has curvature κ = 2·sin(α)/l_d, and the steering angle is
//! δ = atan(2·L·sin(α)/l_d) for the bicycle model (δ = 2·L·sin(α)/l_d for the paper model),
//! clamped to ±δ_max. The look-ahead point is taken l_d ahead, along the path, of the path
//! point closest to the vehicle; beyond the path's end the last heading is extended.
//!
//! Known limitation: on arcs at the curvature limit pure pursuit cuts inside and then
//! saturates, so the cross-track error in turns is some decimetres
//! (`pure_pursuit::tests::tracks_a_planned_turn_closed_loop` measures it).

use orchard_core::{Iso2, Vec2};

use crate::path::PathPoint;
use crate::vehicle::VehicleParams;

/// The paper's look-ahead distance (m).
pub const PAPER_LOOKAHEAD_M: f64 = 1.5;

/// One steering command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SteerCommand {
    /// Steering angle, clamped to the limit (rad, > 0 left).
    pub steer_rad: f64,
    /// Curvature of the clamped steering angle (1/m).
    pub curvature: f64,
    /// True when the unclamped angle exceeded the limit.
    pub saturated: bool,
    /// The look-ahead point (m).
    pub target: Vec2,
    /// Signed distance of the vehicle from the followed line, > 0 when left of it (m).
    pub cross_track_m: f64,
}

/// A pure-pursuit controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PurePursuit {
    /// Look-ahead distance l_d (m).
    pub lookahead_m: f64,
    /// The vehicle steered.
    pub vehicle: VehicleParams,
}

/// Which side of the vehicle the followed canopy or trunk row is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CanopySide {
    /// Row on the left.
    Left,
    /// Row on the right.
    Right,
}

/// A measured straight line of canopy or trunks, in the frame of the vehicle pose it is used
/// with (the vehicle frame itself with an identity pose).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowLine {
    /// A point on the line (m).
    pub point: Vec2,
    /// Direction of the line (any length but zero; either sense).
    pub direction: Vec2,
}

impl PurePursuit {
    /// The paper's controller: l_d = 1.5 m.
    pub fn paper(vehicle: VehicleParams) -> Self {
        PurePursuit {
            lookahead_m: PAPER_LOOKAHEAD_M,
            vehicle,
        }
    }

    /// Steering toward `target` from rear-axle pose `pose`: δ = atan(2·L·sin α / l_d) (bicycle
    /// model), clamped; `cross_track_m` is left 0.
    ///
    /// ```
    /// use orchard_core::{Iso2, Vec2};
    /// use orchard_nav::{PurePursuit, SteeringModel, VehicleParams};
    /// let pp = PurePursuit::paper(VehicleParams::orchard_default(SteeringModel::Bicycle));
    /// // A point 1.5 m away at 30° left: κ = 2·sin 30°/1.5 = 2/3, δ = atan(1.9·2/3).
    /// let p = Vec2::new(1.5 * 30f64.to_radians().cos(), 1.5 * 30f64.to_radians().sin());
    /// let c = pp.steer_to(&Iso2::identity(), p);
    /// assert!(c.saturated && (c.steer_rad - 30f64.to_radians()).abs() < 1e-12);
    /// let c = pp.steer_to(&Iso2::identity(), Vec2::new(1.5, 0.1));
    /// assert!(!c.saturated && c.steer_rad > 0.0);
    /// ```
    pub fn steer_to(&self, pose: &Iso2, target: Vec2) -> SteerCommand {
        let local = pose
            .inverse_transform_point(&nalgebra::Point2::from(target))
            .coords;
        let ld = local.norm().max(1e-6);
        let alpha = local.y.atan2(local.x);
        let raw = self.vehicle.steer_of_curvature(2.0 * alpha.sin() / ld);
        let max = self.vehicle.max_steer_rad;
        let steer_rad = raw.clamp(-max, max);
        SteerCommand {
            steer_rad,
            curvature: self.vehicle.curvature_of_steer(steer_rad),
            saturated: raw.abs() > max,
            target,
            cross_track_m: 0.0,
        }
    }

    /// Fixed distance to a canopy or trunk row: follows the line `distance_m` from `row`, on
    /// the vehicle's side of it, in the direction of travel.
    pub fn follow_row_line(
        &self,
        pose: &Iso2,
        row: &RowLine,
        side: CanopySide,
        distance_m: f64,
    ) -> SteerCommand {
        let heading = pose.rotation * Vec2::x();
        let mut dir = row.direction.try_normalize(1e-12).unwrap_or(heading);
        if dir.dot(&heading) < 0.0 {
            dir = -dir;
        }
        let left = Vec2::new(-dir.y, dir.x);
        // The driving line lies on the far side of the canopy from the row's side.
        let shift = match side {
            CanopySide::Left => -distance_m,
            CanopySide::Right => distance_m,
        };
        let origin = row.point + left * shift;
        let p = pose.translation.vector;
        let foot = origin + dir * (p - origin).dot(&dir);
        let mut cmd = self.steer_to(pose, foot + dir * self.lookahead_m);
        cmd.cross_track_m = (p - foot).dot(&left);
        cmd
    }
}

/// Follows a sampled path with monotone progress along it (so a path that comes back near
/// itself, like a bulb turn, is followed in order).
#[derive(Debug, Clone)]
pub struct PathTracker<'a> {
    path: &'a [PathPoint],
    index: usize,
}

impl<'a> PathTracker<'a> {
    /// Tracker at the start of `path` (at least one sample).
    pub fn new(path: &'a [PathPoint]) -> Self {
        PathTracker { path, index: 0 }
    }

    /// Arc length of the path point closest to the vehicle at the last command (m).
    pub fn progress_m(&self) -> f64 {
        self.path.get(self.index).map_or(0.0, |p| p.s)
    }

    /// True once the closest point is the last sample.
    pub fn finished(&self) -> bool {
        self.index + 1 >= self.path.len()
    }

    /// Point at arc length `s`, interpolated, extended straight beyond the end.
    fn point_at(&self, s: f64) -> Vec2 {
        let last = self.path[self.path.len() - 1];
        if s >= last.s {
            return last.position + last.tangent() * (s - last.s);
        }
        let i = self.path.partition_point(|p| p.s <= s).saturating_sub(1);
        let (a, b) = (self.path[i], self.path[(i + 1).min(self.path.len() - 1)]);
        let f = if b.s > a.s {
            (s - a.s) / (b.s - a.s)
        } else {
            0.0
        };
        a.position + (b.position - a.position) * f
    }

    /// Steering command for the vehicle at `pose`: advances the closest point within a window
    /// of a few look-ahead distances, then pursues the point l_d further along the path.
    pub fn command(&mut self, pp: &PurePursuit, pose: &Iso2) -> SteerCommand {
        let p = pose.translation.vector;
        let window = self.path[self.index].s + 3.0 * pp.lookahead_m + 1.0;
        let mut best = (self.index, f64::INFINITY);
        for (i, q) in self.path.iter().enumerate().skip(self.index) {
            if q.s > window {
                break;
            }
            let d = (q.position - p).norm_squared();
            if d < best.1 {
                best = (i, d);
            }
        }
        self.index = best.0;
        let c = self.path[self.index];
        let mut cmd = pp.steer_to(pose, self.point_at(c.s + pp.lookahead_m));
        let t = c.tangent();
        cmd.cross_track_m = (p - c.position).dot(&Vec2::new(-t.y, t.x));
        cmd
    }
}

#[cfg(test)]
#[path = "pure_pursuit_tests.rs"]
mod tests;
