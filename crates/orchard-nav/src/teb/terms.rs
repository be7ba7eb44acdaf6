//! The terms of the band's objective (Rösmann et al.'s TEB edges, and the second paper's
//! Equation (8)), each a few residuals of a few neighbouring poses and time intervals. The
//! objective is Σ wₖ·rₖ², and limits are soft: a limit b enters as a hinge that is zero inside
//! b − ε and grows linearly past it (TEB's `penaltyBoundToInterval`).

use nalgebra::Vector3;
use orchard_core::{wrap_angle, Vec2};

use super::{Band, DistanceField, Footprint, TebParams};

/// Reference segments searched either side of a pose's nearest one when the band moves.
const PATH_WINDOW: usize = 6;

/// Shortest arc below which a segment's curvature is not told (m).
const MIN_ARC_M: f64 = 0.02;

/// Geometry of the step from one pose to the next.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// Straight-line distance (m).
    pub chord: f64,
    /// Length of the arc through both poses, negative when the step goes backwards (m).
    pub arc: f64,
    /// Heading change (rad).
    pub dtheta: f64,
    /// Displacement along the first pose's heading (m; negative backwards).
    pub forward: f64,
}

impl Step {
    /// Curvature dθ/arc (1/m), with the arc floored at a couple of centimetres.
    pub fn curvature(&self) -> f64 {
        let arc = if self.arc < 0.0 {
            self.arc.min(-MIN_ARC_M)
        } else {
            self.arc.max(MIN_ARC_M)
        };
        self.dtheta / arc
    }
}

/// The step from `a` to `b`.
pub fn segment(a: &Vector3<f64>, b: &Vector3<f64>) -> Step {
    let d = Vec2::new(b.x - a.x, b.y - a.y);
    let chord = d.norm();
    let dtheta = wrap_angle(b.z - a.z);
    let forward = d.x * a.z.cos() + d.y * a.z.sin();
    let half = 0.5 * dtheta;
    let arc_factor = if half.abs() < 1e-6 {
        1.0
    } else {
        half / half.sin()
    };
    let sign = if forward < 0.0 { -1.0 } else { 1.0 };
    Step {
        chord,
        arc: sign * chord * arc_factor,
        dtheta,
        forward,
    }
}

/// Zero within [lo + ε, hi − ε], growing linearly outside.
fn interval(v: f64, lo: f64, hi: f64, eps: f64) -> f64 {
    if v < lo + eps {
        lo + eps - v
    } else if v > hi - eps {
        v - (hi - eps)
    } else {
        0.0
    }
}

/// Zero below `hi − ε`, growing linearly above.
fn below(v: f64, hi: f64, eps: f64) -> f64 {
    (v - (hi - eps)).max(0.0)
}

/// Zero above `lo + ε`, growing linearly below.
fn above(v: f64, lo: f64, eps: f64) -> f64 {
    (lo + eps - v).max(0.0)
}

/// One term of the objective.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Term {
    /// ΔTᵢ (time optimality).
    Time(usize),
    /// Speed and turn rate of segment i.
    Velocity(usize),
    /// Acceleration into segment i from the one before (from the start speed for i = 0), or,
    /// with i = the segment count, from the last segment to the goal speed.
    Acceleration(usize),
    /// Segment i: common arc, turning radius, forward drive.
    Kinematics(usize),
    /// Change of curvature from segment i − 1 to i (for i = 0, from the vehicle's steering).
    CurvatureRate(usize),
    /// Pose j: obstacle distance and costmap cost of each footprint circle.
    Obstacle(usize),
    /// Segment i: ‖pᵢ₊₁ − pᵢ‖ (Equation (8)'s first term).
    Smoothness(usize),
    /// Pose j: distance from the global path, searched about segment k of it.
    GlobalPath(usize, usize),
}

/// A variable of the band.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Var {
    /// Component c (x, y, θ) of pose j.
    Pose(usize, usize),
    /// ΔTᵢ.
    Dt(usize),
}

/// Where the band's free variables sit in the solver's vector. The layout interleaves ΔT₀,
/// (pose 1, ΔT₁), (pose 2, ΔT₂), … so the normal equations are banded; the first pose is
/// fixed, the last fixed too, or free in heading only (then its θ comes last).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Poses in the band.
    pub poses: usize,
    /// Whether the last pose's heading is free.
    pub free_goal_heading: bool,
}

impl Layout {
    /// Index of `v`, `None` for a fixed one.
    pub fn index(&self, v: Var) -> Option<usize> {
        let n = self.poses;
        match v {
            Var::Pose(j, c) if j > 0 && j + 1 < n => Some(4 * j - 3 + c),
            Var::Pose(j, 2) if j + 1 == n && j > 0 && self.free_goal_heading => Some(4 * n - 7),
            Var::Pose(..) => None,
            Var::Dt(i) => Some(4 * i),
        }
    }

    /// Number of free variables.
    pub fn count(&self) -> usize {
        4 * self.poses - 7 + usize::from(self.free_goal_heading)
    }
}

/// Everything a term needs besides the band.
pub struct Problem<'a> {
    /// Limits and weights.
    pub params: &'a TebParams,
    /// The vehicle's circles.
    pub footprint: &'a Footprint,
    /// Obstacle distances.
    pub field: &'a DistanceField<'a>,
    /// The global path near the vehicle.
    pub reference: &'a [Vec2],
    /// Speed at the first pose (m/s).
    pub start_speed: f64,
    /// Curvature the vehicle is steering at the first pose (1/m).
    pub start_curvature: f64,
    /// Speed the band must reach at the goal, if it must.
    pub goal_speed: Option<f64>,
    /// The goal's heading is left to the optimiser (an intermediate goal on the global path).
    pub free_goal_heading: bool,
}

impl Problem<'_> {
    /// The variable layout of a band of `poses` poses.
    pub fn layout(&self, poses: usize) -> Layout {
        Layout {
            poses,
            free_goal_heading: self.free_goal_heading,
        }
    }

    /// Every term of `band`.
    pub fn terms(&self, band: &Band) -> Vec<Term> {
        let poses = band.len();
        let segs = poses - 1;
        let w = &self.params.weights;
        let mut t = Vec::with_capacity(8 * poses);
        for i in 0..segs {
            t.push(Term::Time(i));
            t.push(Term::Velocity(i));
            t.push(Term::Acceleration(i));
            t.push(Term::Kinematics(i));
            if w.curvature_rate > 0.0 {
                t.push(Term::CurvatureRate(i));
            }
            if w.smoothness > 0.0 {
                t.push(Term::Smoothness(i));
            }
        }
        if self.goal_speed.is_some() {
            t.push(Term::Acceleration(segs));
        }
        for j in 1..segs {
            t.push(Term::Obstacle(j));
            if w.global_path > 0.0 && self.reference.len() >= 2 {
                t.push(Term::GlobalPath(
                    j,
                    self.nearest_segment(band.poses[j].xy()),
                ));
            }
        }
        t
    }

    /// The variables `term` depends on.
    pub fn vars(&self, term: Term, poses: usize, out: &mut Vec<Var>) {
        out.clear();
        let pose = |out: &mut Vec<Var>, j: usize| (0..3).for_each(|c| out.push(Var::Pose(j, c)));
        match term {
            Term::Time(i) => out.push(Var::Dt(i)),
            Term::Velocity(i) | Term::Kinematics(i) | Term::Smoothness(i) => {
                pose(out, i);
                pose(out, i + 1);
                if matches!(term, Term::Velocity(_)) {
                    out.push(Var::Dt(i));
                }
            }
            Term::Acceleration(i) | Term::CurvatureRate(i) => {
                let segs = poses - 1;
                let first = i.saturating_sub(1);
                let last = i.min(segs - 1);
                for j in first..=last + 1 {
                    pose(out, j);
                }
                for k in first..=last {
                    out.push(Var::Dt(k));
                }
            }
            Term::Obstacle(j) | Term::GlobalPath(j, _) => pose(out, j),
        }
    }

    /// Weighted residuals of `term` (√w·r), appended to `out`.
    pub fn residuals(&self, term: Term, poses: &[Vector3<f64>], dts: &[f64], out: &mut Vec<f64>) {
        let p = self.params;
        let w = &p.weights;
        let eps = p.penalty_epsilon;
        let speed = |i: usize| segment(&poses[i], &poses[i + 1]).arc / dts[i];
        match term {
            Term::Time(i) => out.push(w.optimal_time.sqrt() * dts[i]),
            Term::Velocity(i) => {
                let s = segment(&poses[i], &poses[i + 1]);
                let v = s.arc / dts[i];
                let omega = s.dtheta / dts[i];
                let back = p.max_vel_x_backwards;
                let over = below(v, p.max_vel_x, eps * p.max_vel_x) + above(v, -back, eps * back);
                out.push(w.max_vel_x.sqrt() * over);
                out.push(
                    w.max_vel_theta.sqrt()
                        * below(omega.abs(), p.max_vel_theta, eps * p.max_vel_theta),
                );
            }
            Term::Acceleration(i) => {
                let segs = poses.len() - 1;
                let a = if i == 0 {
                    (speed(0) - self.start_speed) / dts[0]
                } else if i == segs {
                    (self.goal_speed.unwrap_or(0.0) - speed(segs - 1)) / dts[segs - 1]
                } else {
                    2.0 * (speed(i) - speed(i - 1)) / (dts[i - 1] + dts[i])
                };
                let lim = p.acc_lim_x;
                out.push(w.acc_lim_x.sqrt() * interval(a, -lim, lim, eps * lim));
            }
            Term::Kinematics(i) => {
                let (a, b) = (&poses[i], &poses[i + 1]);
                let (dx, dy) = (b.x - a.x, b.y - a.y);
                let nh = (a.z.cos() + b.z.cos()) * dy - (a.z.sin() + b.z.sin()) * dx;
                out.push(w.kinematics_nh.sqrt() * nh);
                let s = segment(a, b);
                let kappa_max = 1.0 / p.min_turning_radius_m;
                // The heading change past κ_max·chord, per metre: a curvature excess, so that
                // short segments (starting from rest) cannot turn sharply for free.
                let turn = below(s.dtheta.abs(), kappa_max * s.chord * (1.0 - eps), 0.0)
                    / s.chord.max(MIN_ARC_M);
                out.push(w.turning_radius.sqrt() * turn);
                out.push(w.forward_drive.sqrt() * above(s.forward, 0.0, 0.0));
            }
            Term::CurvatureRate(i) => {
                let k1 = segment(&poses[i], &poses[i + 1]).curvature();
                let rate = if i == 0 {
                    (k1 - self.start_curvature) / dts[0]
                } else {
                    let k0 = segment(&poses[i - 1], &poses[i]).curvature();
                    2.0 * (k1 - k0) / (dts[i - 1] + dts[i])
                };
                let lim = p.max_curvature_rate;
                out.push(w.curvature_rate.sqrt() * below(rate.abs(), lim, eps * lim));
            }
            Term::Obstacle(j) => {
                let (wo, wc) = (w.obstacle.sqrt(), w.costmap.sqrt());
                for (c, r) in self.footprint.centres(&poses[j]) {
                    let d = self.field.distance(c) - r;
                    out.push(wo * above(d, p.min_obstacle_dist_m, 0.0));
                    // √(λ·cost): the costmap's exp(−k·d) decay, halved in the exponent.
                    out.push(wc * (-0.5 * p.cost_scaling_factor * d.max(0.0)).exp());
                }
            }
            Term::Smoothness(i) => {
                let ws = w.smoothness.sqrt();
                out.push(ws * (poses[i + 1].x - poses[i].x));
                out.push(ws * (poses[i + 1].y - poses[i].y));
            }
            Term::GlobalPath(j, k) => {
                let q = poses[j].xy();
                let r = self.reference;
                let (lo, hi) = (
                    k.saturating_sub(PATH_WINDOW),
                    (k + PATH_WINDOW).min(r.len() - 2),
                );
                let d = (lo..=hi)
                    .map(|i| point_segment_distance(q, r[i], r[i + 1]))
                    .fold(f64::INFINITY, f64::min);
                out.push(w.global_path.sqrt() * d);
            }
        }
    }
}

impl Problem<'_> {
    /// The reference segment nearest to `p`.
    fn nearest_segment(&self, p: Vec2) -> usize {
        let r = self.reference;
        (0..r.len() - 1)
            .min_by(|&a, &b| {
                point_segment_distance(p, r[a], r[a + 1]).total_cmp(&point_segment_distance(
                    p,
                    r[b],
                    r[b + 1],
                ))
            })
            .unwrap_or(0)
    }
}

/// Distance from `p` to the segment `a`–`b`.
pub fn point_segment_distance(p: Vec2, a: Vec2, b: Vec2) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * t - p).norm()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_on_a_circle_has_its_arc_and_curvature() {
        let r = 4.0;
        let phi: f64 = 0.3;
        let a = Vector3::new(0.0, 0.0, 0.0);
        let b = Vector3::new(r * phi.sin(), r * (1.0 - phi.cos()), phi);
        let s = segment(&a, &b);
        assert!((s.arc - r * phi).abs() < 1e-12);
        assert!((s.curvature() - 1.0 / r).abs() < 1e-12);
        // Backwards along the same circle: negative arc, curvature of the other sign.
        let s = segment(&b, &a);
        assert!((s.arc + r * phi).abs() < 1e-12 && s.forward < 0.0);
    }

    #[test]
    fn hinges_are_zero_inside_and_linear_outside() {
        assert_eq!(interval(0.3, 0.0, 0.5, 0.05), 0.0);
        assert!((interval(0.6, 0.0, 0.5, 0.05) - 0.15).abs() < 1e-12);
        assert!((interval(-0.1, 0.0, 0.5, 0.05) - 0.15).abs() < 1e-12);
        assert_eq!(below(1.0, 2.0, 0.0), 0.0);
        assert_eq!(above(1.0, 0.5, 0.0), 0.0);
        assert!((above(0.1, 0.25, 0.0) - 0.15).abs() < 1e-12);
    }

    #[test]
    fn variables_interleave_and_skip_the_fixed_ends() {
        let l = Layout {
            poses: 5,
            free_goal_heading: false,
        };
        assert_eq!(l.index(Var::Dt(0)), Some(0));
        assert_eq!(l.index(Var::Pose(1, 0)), Some(1));
        assert_eq!(l.index(Var::Dt(1)), Some(4));
        assert_eq!(l.index(Var::Pose(3, 2)), Some(11));
        assert_eq!(l.index(Var::Dt(3)), Some(12));
        assert_eq!(l.index(Var::Pose(0, 1)), None);
        assert_eq!(l.index(Var::Pose(4, 2)), None);
        assert_eq!(l.count(), 13);
        let free = Layout {
            free_goal_heading: true,
            ..l
        };
        assert_eq!(free.index(Var::Pose(4, 2)), Some(13));
        assert_eq!(free.index(Var::Pose(4, 0)), None);
        assert_eq!(free.count(), 14);
    }
}
