//! Timed Elastic Band local planner for an Ackermann vehicle (second paper, "Navigation path
//! planning", Equation (8), and its Table A3: `max_vel_x` 0.5 m/s, `acc_lim_x` 0.2 m/s²,
//! `max_vel_y` 0, `min_obstacle_dist` 0.25 m). The band and its constraints are those of
//! Rösmann et al.'s TEB, the planner the paper runs in ROS:
//!
//! - the band is a sequence of poses sᵢ = (xᵢ, yᵢ, θᵢ) with a time interval ΔTᵢ between each
//!   pair; the first pose is the vehicle's, the last the local goal on the global (A*) path;
//! - the objective is a weighted sum of squared penalties ([`terms`]): the total time Σ ΔTᵢ
//!   (time optimality); speed, acceleration and turn-rate limits; the non-holonomic condition
//!   that consecutive poses lie on a common arc; the Ackermann minimum turning radius; a
//!   preference for driving forwards; a minimum distance from obstacles for every circle of
//!   the footprint; and Equation (8)'s two terms, the band's smoothness Σ‖pᵢ₊₁ − pᵢ‖² and
//!   λ·Σ cost(pᵢ) with the costmap's inflation cost;
//! - beyond the paper, the rate at which the curvature may change (the steering rate limit,
//!   δ̇_max/L) is a constraint too, so the band is one the steering can follow;
//! - it is solved by Levenberg–Marquardt ([`solve`]), a few inner iterations inside outer ones
//!   between which the band is resized so every ΔTᵢ stays near `dt_ref` (TEB's `autoResize`);
//! - each control cycle warm-starts from the last band: the poses the vehicle has passed are
//!   pruned and the first pose moved to the vehicle; the first segment's curvature is tied to
//!   the vehicle's steering by the curvature-rate limit, as its speed is by the acceleration;
//! - a fresh band starts kinematically feasible: a pure-pursuit rollout along the global path
//!   within the turning radius, and the Dubins path to the goal; both are optimised and the
//!   cheaper kept, and every few cycles they are tried again beside the warm band (TEB's
//!   homotopy planner keeps several candidates in the same way);
//! - a goal on the way (not the final one) fixes the band's last position but leaves its
//!   heading to the optimiser: the global path's direction there may be one the vehicle cannot
//!   turn to in time;
//! - the command is the band's first stretch, saturated to the limits (TEB's
//!   `saturateVelocity`), the steering averaged over its first `command_lookahead_m`.
//!
//! The obstacle distance is read from the costmap's distance transform ([`field`]) rather than
//! from obstacle points, which is equivalent for point obstacles and needs no clustering.

pub mod field;
pub mod solve;
pub mod terms;

#[cfg(test)]
mod tests;

use nalgebra::Vector3;
use orchard_core::{wrap_angle, Vec2};

use crate::vehicle::VehicleParams;
pub use field::DistanceField;

/// Weights of the objective's terms (TEB's names and, where the paper is silent, defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TebWeights {
    /// Total time Σ ΔTᵢ (`weight_optimaltime`).
    pub optimal_time: f64,
    /// Forward speed limit (`weight_max_vel_x`).
    pub max_vel_x: f64,
    /// Turn-rate limit (`weight_max_vel_theta`).
    pub max_vel_theta: f64,
    /// Acceleration limit (`weight_acc_lim_x`).
    pub acc_lim_x: f64,
    /// Consecutive poses on a common arc (`weight_kinematics_nh`).
    pub kinematics_nh: f64,
    /// Minimum turning radius (`weight_kinematics_turning_radius`, on the curvature excess).
    pub turning_radius: f64,
    /// Driving forwards (`weight_kinematics_forward_drive`).
    pub forward_drive: f64,
    /// Curvature rate limit (the steering rate; not in TEB).
    pub curvature_rate: f64,
    /// Minimum obstacle distance (`weight_obstacle`).
    pub obstacle: f64,
    /// Equation (8)'s λ on the costmap cost.
    pub costmap: f64,
    /// Equation (8)'s smoothness Σ‖pᵢ₊₁ − pᵢ‖².
    pub smoothness: f64,
    /// Distance from the global path (TEB's via-points, made continuous).
    pub global_path: f64,
}

impl Default for TebWeights {
    fn default() -> Self {
        TebWeights {
            optimal_time: 1.0,
            max_vel_x: 100.0,
            max_vel_theta: 1.0,
            acc_lim_x: 1000.0,
            kinematics_nh: 10000.0,
            turning_radius: 100000.0,
            forward_drive: 1000.0,
            curvature_rate: 1.0,
            obstacle: 10000.0,
            costmap: 1.0,
            smoothness: 1.0,
            global_path: 0.0,
        }
    }
}

/// Local planner settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TebParams {
    /// Largest forward speed (m/s).
    pub max_vel_x: f64,
    /// Largest reverse speed (m/s); 0 forbids reversing.
    pub max_vel_x_backwards: f64,
    /// Largest turn rate (rad/s).
    pub max_vel_theta: f64,
    /// Largest acceleration and deceleration (m/s²).
    pub acc_lim_x: f64,
    /// Smallest turning radius (m).
    pub min_turning_radius_m: f64,
    /// Largest rate of change of curvature (1/(m·s)).
    pub max_curvature_rate: f64,
    /// Smallest distance between the footprint and an obstacle (m).
    pub min_obstacle_dist_m: f64,
    /// Decay rate k of the costmap cost beyond the footprint (1/m), as the costmap's.
    pub cost_scaling_factor: f64,
    /// Time step the band is resized towards (s).
    pub dt_ref_s: f64,
    /// Hysteresis of the resizing (s).
    pub dt_hysteresis_s: f64,
    /// Fewest poses in the band.
    pub min_samples: usize,
    /// Most poses in the band.
    pub max_samples: usize,
    /// Margin inside the speed, rate and acceleration limits the penalties start at.
    pub penalty_epsilon: f64,
    /// Levenberg–Marquardt iterations per outer iteration.
    pub inner_iterations: usize,
    /// Outer iterations (band resizes) per plan.
    pub outer_iterations: usize,
    /// Reinitialise the band when the goal moves farther than this (m).
    pub reinit_goal_dist_m: f64,
    /// Arc length of the band's start the steering command is averaged over (m).
    pub command_lookahead_m: f64,
    /// Every this many cycles fresh bands are optimised beside the warm-started one and the
    /// cheapest kept, so the band can leave a poor local minimum.
    pub fresh_candidates_every: usize,
    /// Weights of the terms.
    pub weights: TebWeights,
}

impl TebParams {
    /// The second paper's TEB (Table A3) for `vehicle`: 0.5 m/s, 0.2 m/s², no sideways motion,
    /// 0.25 m from obstacles; the turning radius and the steering rate are the vehicle's, the
    /// rest TEB's defaults (0.3 s time step) except that it does not reverse: an orchard
    /// vehicle often tows an implement (set `max_vel_x_backwards` to allow it).
    pub fn paper(vehicle: &VehicleParams) -> Self {
        let max_vel_x = 0.5;
        let kappa_max = vehicle.max_curvature();
        TebParams {
            max_vel_x,
            max_vel_x_backwards: 0.0,
            max_vel_theta: max_vel_x * kappa_max,
            acc_lim_x: 0.2,
            min_turning_radius_m: vehicle.min_turning_radius(),
            max_curvature_rate: vehicle.max_steer_rate_rad_s / vehicle.wheelbase_m,
            min_obstacle_dist_m: 0.25,
            cost_scaling_factor: 10.0,
            dt_ref_s: 0.3,
            dt_hysteresis_s: 0.1,
            min_samples: 3,
            max_samples: 120,
            penalty_epsilon: 0.02,
            inner_iterations: 5,
            outer_iterations: 4,
            reinit_goal_dist_m: 1.0,
            fresh_candidates_every: 10,
            command_lookahead_m: 0.6,
            weights: TebWeights::default(),
        }
    }

    /// Checks the limits are physical; names the first bad field.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("max_vel_x", self.max_vel_x),
            ("max_vel_theta", self.max_vel_theta),
            ("acc_lim_x", self.acc_lim_x),
            ("min_turning_radius_m", self.min_turning_radius_m),
            ("max_curvature_rate", self.max_curvature_rate),
            ("dt_ref_s", self.dt_ref_s),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("TEB {name} must be positive and finite, got {v}"));
            }
        }
        let non_negative = [
            ("max_vel_x_backwards", self.max_vel_x_backwards),
            ("min_obstacle_dist_m", self.min_obstacle_dist_m),
            ("cost_scaling_factor", self.cost_scaling_factor),
            ("dt_hysteresis_s", self.dt_hysteresis_s),
            ("penalty_epsilon", self.penalty_epsilon),
            ("reinit_goal_dist_m", self.reinit_goal_dist_m),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!(
                    "TEB {name} must be non-negative and finite, got {v}"
                ));
            }
        }
        if self.dt_hysteresis_s >= self.dt_ref_s {
            return Err(format!(
                "TEB dt_hysteresis_s ({}) must be below dt_ref_s ({})",
                self.dt_hysteresis_s, self.dt_ref_s
            ));
        }
        if self.min_samples < 2 || self.max_samples < self.min_samples {
            return Err(format!(
                "TEB needs 2 <= min_samples <= max_samples, got {} and {}",
                self.min_samples, self.max_samples
            ));
        }
        if self.inner_iterations == 0 || self.outer_iterations == 0 {
            return Err("TEB needs at least one inner and one outer iteration".into());
        }
        Ok(())
    }
}

/// The footprint as circles on the vehicle's axis: `(offset ahead of the rear axle, radius)`.
/// Together they cover the footprint rectangle.
#[derive(Debug, Clone, PartialEq)]
pub struct Footprint {
    /// Circles `(offset_m, radius_m)`.
    pub circles: Vec<(f64, f64)>,
}

impl Footprint {
    /// `n` circles covering `vehicle`'s rectangle: each covers a length/n slice of it, so its
    /// radius is the half-diagonal of that slice.
    pub fn covering(vehicle: &VehicleParams, n: usize) -> Self {
        let n = n.max(1);
        let rear = vehicle.front_overhang_m - vehicle.length_m;
        let slice = vehicle.length_m / n as f64;
        let radius = (0.25 * vehicle.width_m.powi(2) + 0.25 * slice.powi(2)).sqrt();
        Footprint {
            circles: (0..n)
                .map(|i| (rear + slice * (i as f64 + 0.5), radius))
                .collect(),
        }
    }

    /// Circle centres at pose (x, y, θ).
    pub fn centres(&self, pose: &Vector3<f64>) -> impl Iterator<Item = (Vec2, f64)> + '_ {
        let (c, s) = (pose.z.cos(), pose.z.sin());
        let (x, y) = (pose.x, pose.y);
        self.circles
            .iter()
            .map(move |&(o, r)| (Vec2::new(x + o * c, y + o * s), r))
    }

    /// Smallest distance between the circles at `pose` and an obstacle (negative: overlapping).
    pub fn clearance(&self, field: &DistanceField, pose: &Vector3<f64>) -> f64 {
        self.centres(pose)
            .map(|(p, r)| field.distance(p) - r)
            .fold(f64::INFINITY, f64::min)
    }
}

/// The band: poses (x, y, θ) and the time intervals between them.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    /// Poses from the vehicle to the local goal.
    pub poses: Vec<Vector3<f64>>,
    /// ΔTᵢ between pose i and i + 1 (s); one fewer than the poses.
    pub dts: Vec<f64>,
}

/// One segment of the band as driven: signed speed, turn rate, arc length and curvature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Signed speed along the arc (m/s, negative in reverse).
    pub speed: f64,
    /// Turn rate (rad/s).
    pub yaw_rate: f64,
    /// Signed arc length (m).
    pub arc_m: f64,
    /// Curvature (1/m), 0 on a segment too short to tell.
    pub curvature: f64,
}

impl Band {
    /// A band from `start` towards `goal` following `reference` (the global path, a polyline
    /// from near `start` to near `goal`) as a pure-pursuit vehicle within the curvature limit
    /// `kappa_max` would: poses `spacing_m` apart on arcs, so the band starts out
    /// kinematically feasible, timed at `speed`, and ends at `goal`.
    pub fn along(
        start: Vector3<f64>,
        goal: Vector3<f64>,
        reference: &[Vec2],
        spacing_m: f64,
        speed: f64,
        kappa_max: f64,
    ) -> Band {
        let lookahead = (4.0 * spacing_m).max(1.5);
        // Past the goal the reference runs on along the goal's heading, so the vehicle lines up
        // with it on the way in.
        let heading = Vec2::new(goal.z.cos(), goal.z.sin());
        let mut pts: Vec<Vec2> = reference.to_vec();
        pts.push(goal.xy());
        pts.push(goal.xy() + heading * lookahead);
        let total: f64 = (pts[0] - start.xy()).norm()
            + pts.windows(2).map(|w| (w[1] - w[0]).norm()).sum::<f64>();
        let max_steps = ((2.0 * total + 10.0) / spacing_m).ceil() as usize;
        let mut poses = vec![start];
        let mut pose = start;
        let mut near = 0usize;
        for _ in 0..max_steps {
            if (pose.xy() - goal.xy()).norm() < 1.5 * spacing_m {
                break;
            }
            // The nearest reference point, searching forwards only.
            let window = (near + 400).min(pts.len());
            near = (near..window)
                .min_by(|&a, &b| {
                    let da = (pts[a] - pose.xy()).norm_squared();
                    let db = (pts[b] - pose.xy()).norm_squared();
                    da.total_cmp(&db)
                })
                .unwrap_or(near);
            let mut target = goal.xy();
            let mut run = 0.0;
            for k in near..pts.len() - 1 {
                run += (pts[k + 1] - pts[k]).norm();
                if run >= lookahead {
                    target = pts[k + 1];
                    break;
                }
            }
            let d = target - pose.xy();
            let (c, sn) = (pose.z.cos(), pose.z.sin());
            let lateral = -sn * d.x + c * d.y;
            let kappa = (2.0 * lateral / d.norm_squared().max(1e-9)).clamp(-kappa_max, kappa_max);
            let next = arc_step(&pose, kappa, spacing_m);
            if (next.xy() - goal.xy()).dot(&heading) > -0.5 * spacing_m
                && (next.xy() - goal.xy()).norm() < lookahead
            {
                break;
            }
            pose = next;
            poses.push(pose);
        }
        poses.push(goal);
        let dts = poses
            .windows(2)
            .map(|w| ((w[1].xy() - w[0].xy()).norm() / speed).max(0.05))
            .collect();
        Band { poses, dts }
    }

    /// A band along the shortest forward path from `start` to `goal` with turns of radius
    /// `radius_m` (Dubins's), poses about `spacing_m` apart, timed at `speed`. `None` when the
    /// poses coincide.
    pub fn dubins(
        start: Vector3<f64>,
        goal: Vector3<f64>,
        spacing_m: f64,
        speed: f64,
        radius_m: f64,
    ) -> Option<Band> {
        use dubins_paths::f64::{DubinsPath, PosRot};
        let q0 = PosRot::from_floats(start.x, start.y, start.z);
        let q1 = PosRot::from_floats(goal.x, goal.y, goal.z);
        let path = DubinsPath::shortest_from(q0, q1, radius_m).ok()?;
        let length = path.length();
        if !(length.is_finite() && length > 0.0) {
            return None;
        }
        let n = ((length / spacing_m).round() as usize).max(1);
        let mut poses = vec![start];
        for k in 1..n {
            let q = path.sample(length * k as f64 / n as f64);
            poses.push(Vector3::new(q.x(), q.y(), wrap_angle(q.rot())));
        }
        poses.push(goal);
        let dt = (length / n as f64 / speed).max(0.05);
        Some(Band {
            dts: vec![dt; n],
            poses,
        })
    }

    /// Times the band as the fastest drive along it within `v_max` and `acc`: from
    /// `start_speed`, and down to rest at the end when `stop`, so a fresh band starts within
    /// the acceleration limit rather than at full speed from standstill.
    pub fn retime(&mut self, start_speed: f64, v_max: f64, acc: f64, stop: bool) {
        let n = self.poses.len();
        let ds: Vec<f64> = self
            .poses
            .windows(2)
            .map(|w| terms::segment(&w[0], &w[1]).arc.abs())
            .collect();
        let mut v = vec![v_max; n];
        v[0] = start_speed.clamp(0.0, v_max);
        for i in 1..n {
            v[i] = v[i].min((v[i - 1].powi(2) + 2.0 * acc * ds[i - 1]).sqrt());
        }
        if stop {
            v[n - 1] = 0.0;
            for i in (0..n - 1).rev() {
                v[i] = v[i].min((v[i + 1].powi(2) + 2.0 * acc * ds[i]).sqrt());
            }
        }
        for i in 0..n - 1 {
            let mean = 0.5 * (v[i] + v[i + 1]);
            self.dts[i] = if mean > 1e-6 {
                ds[i] / mean
            } else {
                (2.0 * ds[i] / acc).sqrt()
            }
            .max(0.05);
        }
    }

    /// Number of poses.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether the band has no poses (never, once built).
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Total time Σ ΔTᵢ (s).
    pub fn duration(&self) -> f64 {
        self.dts.iter().sum()
    }

    /// Segment i as driven.
    pub fn segment(&self, i: usize) -> Segment {
        let s = terms::segment(&self.poses[i], &self.poses[i + 1]);
        Segment {
            speed: s.arc / self.dts[i],
            yaw_rate: s.dtheta / self.dts[i],
            arc_m: s.arc,
            curvature: s.curvature(),
        }
    }

    /// TEB's `autoResize`: splits intervals longer than dt_ref + hysteresis and merges shorter
    /// than dt_ref − hysteresis, within the sample limits.
    pub fn resize(&mut self, p: &TebParams) {
        let mut i = 0;
        while i < self.dts.len() {
            let dt = self.dts[i];
            if dt > p.dt_ref_s + p.dt_hysteresis_s && self.poses.len() < p.max_samples {
                let (a, b) = (self.poses[i], self.poses[i + 1]);
                let mid = Vector3::new(
                    0.5 * (a.x + b.x),
                    0.5 * (a.y + b.y),
                    wrap_angle(a.z + 0.5 * wrap_angle(b.z - a.z)),
                );
                self.poses.insert(i + 1, mid);
                self.dts[i] = 0.5 * dt;
                self.dts.insert(i + 1, 0.5 * dt);
                i += 2;
            } else if dt < p.dt_ref_s - p.dt_hysteresis_s
                && self.poses.len() > p.min_samples
                && i + 1 < self.dts.len()
            {
                // Remove pose i + 1 (never the goal) and merge its intervals.
                self.dts[i] += self.dts[i + 1];
                self.dts.remove(i + 1);
                self.poses.remove(i + 1);
                i += 1;
            } else {
                i += 1;
            }
        }
    }
}

/// The vehicle at the start of a cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleState {
    /// Rear-axle pose (x, y, θ).
    pub pose: Vector3<f64>,
    /// Speed (m/s).
    pub speed: f64,
    /// Curvature its steering angle gives (1/m).
    pub curvature: f64,
}

/// What one planning cycle gives the controller.
#[derive(Debug, Clone, PartialEq)]
pub struct TebCommand {
    /// Speed to drive (m/s, negative in reverse).
    pub speed: f64,
    /// Curvature to steer (1/m).
    pub curvature: f64,
    /// Turn rate (rad/s).
    pub yaw_rate: f64,
    /// Whether the band's first poses keep the footprint clear of obstacles.
    pub feasible: bool,
    /// Objective at the end of the cycle.
    pub cost: f64,
    /// Poses in the band.
    pub poses: usize,
}

/// The local planner: holds the band between control cycles.
#[derive(Debug, Clone)]
pub struct TebPlanner {
    params: TebParams,
    footprint: Footprint,
    band: Option<Band>,
    cycle: usize,
}

/// Poses whose footprint is checked for collision before a band is driven (TEB's
/// `feasibility_check_no_poses`).
const FEASIBILITY_POSES: usize = 5;

impl TebPlanner {
    /// A planner for a vehicle of footprint `footprint`.
    pub fn new(params: TebParams, footprint: Footprint) -> Result<Self, String> {
        params.validate()?;
        if footprint.circles.is_empty() {
            return Err("TEB footprint needs at least one circle".into());
        }
        Ok(TebPlanner {
            params,
            footprint,
            band: None,
            cycle: 0,
        })
    }

    /// The settings.
    pub fn params(&self) -> &TebParams {
        &self.params
    }

    /// The footprint.
    pub fn footprint(&self) -> &Footprint {
        &self.footprint
    }

    /// The current band, after the last cycle.
    pub fn band(&self) -> Option<&Band> {
        self.band.as_ref()
    }

    /// Forgets the band, so the next cycle starts afresh from the reference.
    pub fn reset(&mut self) {
        self.band = None;
    }

    /// One cycle: the vehicle is as `vehicle` says; the band is warm-started
    /// (or built along `reference`, a polyline of the global path between them), ends at
    /// `goal`, and is optimised. `stop_at_goal` asks the band to come to rest there, in the
    /// goal's heading; otherwise the goal is a point on the way, its heading only the first
    /// guess, left to the optimiser (the global path's direction there may be one the vehicle
    /// cannot turn to in time).
    pub fn plan(
        &mut self,
        field: &DistanceField,
        vehicle: &VehicleState,
        reference: &[Vec2],
        goal: Vector3<f64>,
        stop_at_goal: bool,
    ) -> TebCommand {
        let p = self.params;
        let VehicleState {
            pose: start,
            speed: start_speed,
            curvature: start_curvature,
        } = *vehicle;
        let spacing = p.max_vel_x * p.dt_ref_s;
        let reference = &thin(reference, REFERENCE_SPACING_M);
        let problem = terms::Problem {
            params: &p,
            footprint: &self.footprint,
            field,
            reference,
            start_speed,
            start_curvature,
            goal_speed: if stop_at_goal { Some(0.0) } else { None },
            free_goal_heading: !stop_at_goal,
        };
        let optimise = |band: &mut Band| {
            let mut cost = f64::NAN;
            for _ in 0..p.outer_iterations {
                band.resize(&p);
                cost = solve::optimise(&problem, band, p.inner_iterations);
            }
            cost
        };
        self.cycle += 1;
        let warm = match self.band.take() {
            Some(mut b)
                if (b.poses[b.len() - 1].xy() - goal.xy()).norm() <= p.reinit_goal_dist_m =>
            {
                prune(&mut b, &start, &p);
                let last = b.len() - 1;
                // An intermediate goal keeps the heading the band found for it.
                let heading = if stop_at_goal {
                    goal.z
                } else {
                    b.poses[last].z
                };
                b.poses[last] = Vector3::new(goal.x, goal.y, heading);
                let cost = optimise(&mut b);
                Some((b, cost))
            }
            _ => None,
        };
        let fresh = warm.is_none() || self.cycle.is_multiple_of(p.fresh_candidates_every.max(1));
        let (band, cost) = match warm {
            Some(w) if !fresh => w,
            warm => {
                // Fresh bands: along the global path, and the Dubins path to the goal; the
                // cheapest once optimised is kept, the warm-started band included (homotopy
                // candidates, as TEB's planner keeps several).
                let mut candidates = vec![Band::along(
                    start,
                    goal,
                    reference,
                    spacing,
                    p.max_vel_x,
                    1.0 / p.min_turning_radius_m,
                )];
                candidates.extend(Band::dubins(
                    start,
                    goal,
                    spacing,
                    p.max_vel_x,
                    p.min_turning_radius_m,
                ));
                for b in &mut candidates {
                    b.retime(start_speed, p.max_vel_x, p.acc_lim_x, stop_at_goal);
                }
                candidates
                    .into_iter()
                    .map(|mut b| {
                        let c = optimise(&mut b);
                        (b, c)
                    })
                    .chain(warm)
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .expect("at least the band along the path")
            }
        };
        let first = band.segment(0);
        // Curvature over the band's first stretch (TEB's `control_look_ahead_poses`): one
        // segment of a few centimetres is too short to steer by.
        let (mut turn, mut arc) = (0.0, 0.0);
        for i in 0..band.dts.len() {
            let s = band.segment(i);
            turn += s.yaw_rate * band.dts[i];
            arc += s.arc_m;
            if arc.abs() >= p.command_lookahead_m {
                break;
            }
        }
        let curvature = if arc.abs() > 1e-6 {
            turn / arc
        } else {
            first.curvature
        };
        let feasible = band
            .poses
            .iter()
            .take(FEASIBILITY_POSES)
            .all(|pose| self.footprint.clearance(field, pose) > 0.0);
        // TEB's `saturateVelocity`: the command within the limits the soft penalties allow
        // the band to overstep a little.
        let kappa_max = 1.0 / p.min_turning_radius_m;
        let cmd = TebCommand {
            speed: first.speed.clamp(-p.max_vel_x_backwards, p.max_vel_x),
            curvature: curvature.clamp(-kappa_max, kappa_max),
            yaw_rate: first.yaw_rate,
            feasible,
            cost,
            poses: band.len(),
        };
        self.band = Some(band);
        cmd
    }
}

/// Spacing the global path is thinned to before the band reads it (m).
const REFERENCE_SPACING_M: f64 = 0.25;

/// `path` with points at least `spacing` apart, keeping both ends.
fn thin(path: &[Vec2], spacing: f64) -> Vec<Vec2> {
    let mut out: Vec<Vec2> = Vec::with_capacity(path.len());
    for (i, &p) in path.iter().enumerate() {
        let last = i + 1 == path.len();
        match out.last() {
            Some(q) if !last && (p - q).norm() < spacing => {}
            _ => out.push(p),
        }
    }
    out
}

/// The pose `ds` (signed: negative backwards) along an arc of curvature `kappa` from `p`.
pub(crate) fn arc_step(p: &Vector3<f64>, kappa: f64, ds: f64) -> Vector3<f64> {
    let dth = kappa * ds;
    let (dx, dy) = if dth.abs() < 1e-9 {
        (ds, 0.0)
    } else {
        (dth.sin() / kappa, (1.0 - dth.cos()) / kappa)
    };
    let (c, s) = (p.z.cos(), p.z.sin());
    Vector3::new(
        p.x + c * dx - s * dy,
        p.y + s * dx + c * dy,
        wrap_angle(p.z + dth),
    )
}

/// TEB's `updateAndPruneTEB`: drops the poses the vehicle has passed (those before the pose
/// nearest to it, looking a few ahead) and moves the first pose to the vehicle.
fn prune(band: &mut Band, start: &Vector3<f64>, p: &TebParams) {
    let look = band.len().saturating_sub(1).min(10);
    let nearest = (0..look)
        .min_by(|&a, &b| {
            let da = (band.poses[a].xy() - start.xy()).norm();
            let db = (band.poses[b].xy() - start.xy()).norm();
            da.total_cmp(&db)
        })
        .unwrap_or(0);
    let removable = band.len().saturating_sub(p.min_samples);
    let drop = nearest.min(removable);
    band.poses.drain(..drop);
    band.dts.drain(..drop);
    band.poses[0] = *start;
}
