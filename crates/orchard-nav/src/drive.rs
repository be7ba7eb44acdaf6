//! Point-to-point navigation on a costmap, as the second paper's navigation experiment
//! ("Navigation experiments", Figure 15: from F to G on the filtered and the unfiltered map):
//! an A* global path ([`crate::astar`]), the TEB local planner ([`crate::teb`]) run at the
//! control rate towards a local goal a few metres along it, and the vehicle a kinematic
//! Ackermann model that follows each command within its steering angle, steering rate and
//! acceleration limits. When the band's first poses collide, the global path is replanned
//! from where the vehicle is (the paper reports how often that happened).
//!
//! The report gives what the paper measures (time to goal, path length, replans, the local
//! planner's cycle time) and what a user checks before trusting a run: the smallest distance
//! between the footprint rectangle and an occupied cell along the whole drive, and the
//! largest curvature, speed and acceleration driven.

use nalgebra::Vector3;
use orchard_core::{wrap_angle, Vec2};

use crate::astar::{plan, PlanError, PlannerParams};
use crate::costmap::Costmap;
use crate::hybrid_astar::{plan_hybrid, HybridParams};
use crate::teb::{DistanceField, Footprint, TebParams, TebPlanner, VehicleState};
use crate::vehicle::VehicleParams;

/// Which global planner a drive follows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GlobalPlanner {
    /// The second paper's 8-connected grid A*.
    Grid,
    /// Hybrid A* over poses, within the turning radius ([`crate::hybrid_astar`]).
    Hybrid(HybridParams),
}

/// Settings of a drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveParams {
    /// The global planner.
    pub global: GlobalPlanner,
    /// Control period (s); TEB's `controller_frequency` is its inverse.
    pub control_period_s: f64,
    /// Distance along the global path to the local goal (m; TEB's
    /// `max_global_plan_lookahead_dist`).
    pub lookahead_m: f64,
    /// Goal reached within this distance (m; `xy_goal_tolerance`).
    pub goal_tolerance_m: f64,
    /// and this heading error (rad; `yaw_goal_tolerance`).
    pub yaw_tolerance_rad: f64,
    /// The chassis's largest acceleration and braking (m/s²).
    pub chassis_accel_mps2: f64,
    /// Give up after this long (s); `None`: 3 × the path's length at top speed + 60 s.
    pub max_time_s: Option<f64>,
    /// Give up when the vehicle gets no closer along the path for this long (s).
    pub stall_time_s: f64,
    /// Back up when the vehicle gets no closer for this long (s), a recovery behaviour as
    /// ROS navigation's: the local planner's band is a local optimum and can trap a vehicle
    /// that cannot turn on the spot.
    pub recovery_after_s: f64,
    /// How far a recovery backs up (m), at full lock away from the side the goal is on;
    /// 0 disables recoveries.
    pub backup_m: f64,
    /// Reverse speed of a recovery (m/s).
    pub backup_speed_mps: f64,
    /// Most recoveries in one drive.
    pub max_recoveries: usize,
    /// Give up after this many global replans.
    pub max_replans: usize,
    /// Circles the local planner covers the footprint with.
    pub footprint_circles: usize,
}

impl Default for DriveParams {
    fn default() -> Self {
        DriveParams {
            global: GlobalPlanner::Hybrid(HybridParams::default()),
            control_period_s: 0.1,
            lookahead_m: 10.0,
            goal_tolerance_m: 0.2,
            yaw_tolerance_rad: 0.2,
            chassis_accel_mps2: 0.5,
            max_time_s: None,
            stall_time_s: 20.0,
            recovery_after_s: 5.0,
            backup_m: 1.5,
            backup_speed_mps: 0.2,
            max_recoveries: 5,
            max_replans: 10,
            footprint_circles: 5,
        }
    }
}

/// How a drive ended.
#[derive(Debug, Clone, PartialEq)]
pub enum DriveOutcome {
    /// Within the goal tolerances.
    Reached,
    /// No progress along the path for the stall time.
    Stalled,
    /// Out of time.
    TimedOut,
    /// The global planner found no way on (or the replans ran out).
    Blocked(String),
}

/// One control cycle of the drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveSample {
    /// Time since the start (s).
    pub t_s: f64,
    /// Rear-axle pose (x, y, θ).
    pub pose: Vector3<f64>,
    /// Speed (m/s).
    pub speed: f64,
    /// Steering angle (rad).
    pub steer_rad: f64,
    /// Distance from the footprint rectangle to the nearest occupied cell (m).
    pub clearance_m: f64,
    /// CPU time of the local planner's cycle (s).
    pub plan_cpu_s: f64,
}

/// What happened on a drive.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveReport {
    /// How it ended.
    pub outcome: DriveOutcome,
    /// Length of the first global path (m).
    pub global_path_m: f64,
    /// One sample per control cycle.
    pub samples: Vec<DriveSample>,
    /// Global replans.
    pub replans: usize,
    /// Recoveries (backing up).
    pub recoveries: usize,
}

impl DriveReport {
    /// Time driven (s).
    pub fn time_s(&self) -> f64 {
        self.samples.last().map_or(0.0, |s| s.t_s)
    }

    /// Distance driven by the rear axle (m).
    pub fn length_m(&self) -> f64 {
        self.samples
            .windows(2)
            .map(|w| (w[1].pose.xy() - w[0].pose.xy()).norm())
            .sum()
    }

    /// Smallest footprint clearance over the drive (m).
    pub fn min_clearance_m(&self) -> f64 {
        self.samples
            .iter()
            .map(|s| s.clearance_m)
            .fold(f64::INFINITY, f64::min)
    }

    /// Local planner CPU times per cycle, sorted (s).
    pub fn plan_cpu_sorted(&self) -> Vec<f64> {
        let mut v: Vec<f64> = self.samples.iter().map(|s| s.plan_cpu_s).collect();
        v.sort_by(f64::total_cmp);
        v
    }

    /// Largest |acceleration| between cycles (m/s²).
    pub fn max_accel_mps2(&self) -> f64 {
        self.samples
            .windows(2)
            .map(|w| ((w[1].speed - w[0].speed) / (w[1].t_s - w[0].t_s)).abs())
            .fold(0.0, f64::max)
    }
}

/// The vehicle as the drive moves it: rear-axle pose, speed, steering angle.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Chassis {
    pose: Vector3<f64>,
    speed: f64,
    steer: f64,
}

impl Chassis {
    /// Follows (speed, curvature) for `dt`, the speed within `accel`·dt and the steering within
    /// the vehicle's angle and rate limits.
    fn step(&mut self, v: &VehicleParams, speed: f64, curvature: f64, accel: f64, dt: f64) {
        const SUBSTEPS: usize = 10;
        let h = dt / SUBSTEPS as f64;
        let target = v
            .steer_of_curvature(curvature)
            .clamp(-v.max_steer_rad, v.max_steer_rad);
        for _ in 0..SUBSTEPS {
            let dv = (speed - self.speed).clamp(-accel * h, accel * h);
            self.speed += dv;
            let ds = (target - self.steer)
                .clamp(-v.max_steer_rate_rad_s * h, v.max_steer_rate_rad_s * h);
            self.steer += ds;
            let k = v.curvature_of_steer(self.steer);
            let th = self.pose.z + 0.5 * self.speed * k * h;
            self.pose.x += self.speed * h * th.cos();
            self.pose.y += self.speed * h * th.sin();
            self.pose.z = wrap_angle(self.pose.z + self.speed * k * h);
        }
    }
}

/// Distance from `vehicle`'s footprint rectangle at `pose` to the nearest occupied cell of
/// `map` (m): the smallest obstacle distance over points 2.5 cm apart across the rectangle,
/// inside included, so an obstacle under the vehicle gives 0.
pub fn footprint_clearance(map: &Costmap, vehicle: &VehicleParams, pose: &Vector3<f64>) -> f64 {
    let field = DistanceField::new(map);
    let step = 0.025;
    let rear = vehicle.front_overhang_m - vehicle.length_m;
    let nx = (vehicle.length_m / step).ceil() as usize;
    let ny = (vehicle.width_m / step).ceil() as usize;
    let (c, s) = (pose.z.cos(), pose.z.sin());
    let mut best = f64::INFINITY;
    for i in 0..=nx {
        let u = rear + vehicle.length_m * i as f64 / nx as f64;
        for j in 0..=ny {
            let w = -0.5 * vehicle.width_m + vehicle.width_m * j as f64 / ny as f64;
            let p = Vec2::new(pose.x + c * u - s * w, pose.y + s * u + c * w);
            best = best.min(field.distance(p));
        }
    }
    best.max(0.0)
}

/// The global path's direction at point `k`, over about a metre either side.
fn direction_at(path: &[Vec2], k: usize) -> f64 {
    let reach = |step: isize| {
        let mut j = k as isize;
        let mut run = 0.0;
        while run < 1.0 {
            let n = j + step;
            if n < 0 || n as usize >= path.len() {
                break;
            }
            run += (path[n as usize] - path[j as usize]).norm();
            j = n;
        }
        path[j as usize]
    };
    let (a, b) = (reach(-1), reach(1));
    (b.y - a.y).atan2(b.x - a.x)
}

/// Why a drive could not start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriveError {
    /// No global path from the start to the goal.
    #[error("global path: {0}")]
    Plan(#[from] PlanError),
    /// The local planner's settings are not physical.
    #[error("local planner: {0}")]
    Settings(String),
}

/// Drives `vehicle` from `start` to `goal` (x, y, θ; world metres) on `map`.
pub fn drive(
    map: &Costmap,
    vehicle: &VehicleParams,
    teb: &TebParams,
    planner: &PlannerParams,
    start: Vector3<f64>,
    goal: Vector3<f64>,
    params: &DriveParams,
) -> Result<DriveReport, DriveError> {
    let global = |from: Vector3<f64>| -> Result<(Vec<Vec2>, f64), PlanError> {
        match params.global {
            GlobalPlanner::Grid => {
                let p = plan(map, from.xy(), goal.xy(), planner)?;
                Ok((p.points, p.length_m))
            }
            GlobalPlanner::Hybrid(h) => {
                let h = HybridParams {
                    cost_weight: planner.cost_weight,
                    allow_unknown: planner.allow_unknown,
                    clearance_m: h.clearance_m.min(teb.min_obstacle_dist_m),
                    ..h
                };
                let p = plan_hybrid(map, vehicle, from, goal, &h)?;
                Ok((p.points(), p.length_m))
            }
        }
    };
    let (mut path, global_path_m) = global(start)?;
    let field = DistanceField::new(map);
    let footprint = Footprint::covering(vehicle, params.footprint_circles);
    let mut local = TebPlanner::new(*teb, footprint).map_err(DriveError::Settings)?;
    let max_time = params
        .max_time_s
        .unwrap_or(3.0 * global_path_m / teb.max_vel_x + 60.0);
    let mut car = Chassis {
        pose: start,
        speed: 0.0,
        steer: 0.0,
    };
    let sample = |t_s: f64, car: &Chassis, plan_cpu_s: f64| DriveSample {
        t_s,
        pose: car.pose,
        speed: car.speed,
        steer_rad: car.steer,
        clearance_m: footprint_clearance(map, vehicle, &car.pose),
        plan_cpu_s,
    };
    let mut samples = vec![sample(0.0, &car, 0.0)];
    let (mut t, mut replans, mut near) = (0.0, 0usize, 0usize);
    let mut best_remaining = f64::INFINITY;
    let mut last_progress_t = 0.0;
    let mut recoveries = 0usize;
    // A recovery under way: where it started, the curvature it backs up on, and whether it
    // is braking to its end.
    let mut backing: Option<(Vec2, f64, bool)> = None;
    let outcome = loop {
        let err = (car.pose.xy() - goal.xy()).norm();
        if err <= params.goal_tolerance_m
            && wrap_angle(car.pose.z - goal.z).abs() <= params.yaw_tolerance_rad
        {
            break DriveOutcome::Reached;
        }
        if t >= max_time {
            break DriveOutcome::TimedOut;
        }
        // The nearest path point, searching forwards a few metres.
        let window = (near + 100).min(path.len());
        near = (near..window)
            .min_by(|&a, &b| {
                (path[a] - car.pose.xy())
                    .norm_squared()
                    .total_cmp(&(path[b] - car.pose.xy()).norm_squared())
            })
            .unwrap_or(near);
        let mut end = near;
        let mut run = 0.0;
        while end + 1 < path.len() && run < params.lookahead_m {
            run += (path[end + 1] - path[end]).norm();
            end += 1;
        }
        let final_stretch = end + 1 == path.len();
        let local_goal = if final_stretch {
            goal
        } else {
            let p = path[end];
            Vector3::new(p.x, p.y, direction_at(&path, end))
        };
        let remaining = run
            + path[end..]
                .windows(2)
                .map(|w| (w[1] - w[0]).norm())
                .sum::<f64>();
        if remaining < best_remaining - 0.1 {
            best_remaining = remaining;
            last_progress_t = t;
        } else if t - last_progress_t > params.stall_time_s {
            break DriveOutcome::Stalled;
        } else if backing.is_none()
            && params.backup_m > 0.0
            && recoveries < params.max_recoveries
            && t - last_progress_t > params.recovery_after_s
        {
            // Back up at full lock away from the goal's side, so the nose swings towards it.
            let d = local_goal.xy() - car.pose.xy();
            let lateral = -car.pose.z.sin() * d.x + car.pose.z.cos() * d.y;
            let side = if lateral >= 0.0 { 1.0 } else { -1.0 };
            backing = Some((car.pose.xy(), -side * vehicle.max_curvature(), false));
            recoveries += 1;
            last_progress_t = t;
        }
        if let Some((from, kappa, stopping)) = backing {
            // Back up until far enough, or until the rear would come too close; then brake
            // to a stop and hand back to the local planner with a fresh band.
            let target = if stopping {
                0.0
            } else {
                -params.backup_speed_mps
            };
            let mut next = car;
            next.step(
                vehicle,
                target,
                kappa,
                params.chassis_accel_mps2,
                params.control_period_s,
            );
            let far = (next.pose.xy() - from).norm() >= params.backup_m;
            let clear = footprint_clearance(map, vehicle, &next.pose) > teb.min_obstacle_dist_m;
            if stopping && car.speed.abs() < 1e-9 {
                // Replan from where the recovery left the vehicle: a Hybrid A* path starts in
                // its heading.
                backing = None;
                local.reset();
                if let Ok((p, _)) = global(car.pose) {
                    path = p;
                    near = 0;
                    best_remaining = f64::INFINITY;
                    continue;
                }
            } else if !stopping && (far || !clear) {
                backing = Some((from, kappa, true));
                continue;
            } else {
                car = next;
                t += params.control_period_s;
                samples.push(sample(t, &car, 0.0));
                continue;
            }
        }
        let clock = cpu_time::ThreadTime::try_now().ok();
        let cmd = local.plan(
            &field,
            &VehicleState {
                pose: car.pose,
                speed: car.speed,
                curvature: vehicle.curvature_of_steer(car.steer),
            },
            &path[near..=end],
            local_goal,
            final_stretch,
        );
        let plan_cpu_s = clock.map_or(0.0, |c| c.elapsed().as_secs_f64());
        let (speed, curvature) = if cmd.feasible {
            // The band's first segment holds its mean speed; within one control period the
            // vehicle can only get acc_lim·T closer to it.
            let step = teb.acc_lim_x * params.control_period_s;
            (
                cmd.speed.clamp(car.speed - step, car.speed + step),
                cmd.curvature,
            )
        } else {
            // The band collides: brake, replan the global path from here, start a new band.
            replans += 1;
            if replans > params.max_replans {
                break DriveOutcome::Blocked(format!("{} replans", replans - 1));
            }
            match global(car.pose) {
                Ok((p, _)) => {
                    path = p;
                    near = 0;
                    best_remaining = f64::INFINITY;
                }
                Err(e) => break DriveOutcome::Blocked(e.to_string()),
            }
            local.reset();
            (0.0, 0.0)
        };
        car.step(
            vehicle,
            speed,
            curvature,
            params.chassis_accel_mps2,
            params.control_period_s,
        );
        t += params.control_period_s;
        samples.push(sample(t, &car, plan_cpu_s));
    };
    Ok(DriveReport {
        outcome,
        global_path_m,
        samples,
        replans,
        recoveries,
    })
}
