//! A scripted human driver: follows a route by pure pursuit (Roth & Batavia, as the first
//! paper's controller) on the true pose, with a person's small errors: a slowly wandering
//! lateral offset (Ornstein–Uhlenbeck), a wandering cruise speed, slowing for turns and a
//! smooth stop at the end.
//!
//! δ = L·κ, κ = 2·sin(η)/L_d with η the angle to the look-ahead point (the paper's θ̇ = α·v/L).

use orchard_core::{wrap_angle, Vec2};
use rand::Rng;
use rand_distr::StandardNormal;
use rand_pcg::Pcg64Mcg;

use crate::route::Route;
use crate::vehicle::VehicleState;

/// Correlation time of the driver's lateral wander (s).
const WANDER_TAU_S: f64 = 8.0;
/// Correlation time of the driver's speed wander (s).
const SPEED_TAU_S: f64 = 10.0;
/// Relative speed wander (1σ).
const SPEED_WANDER: f64 = 0.05;
/// Comfortable lateral acceleration in turns (m/s²).
const TURN_LAT_ACCEL: f64 = 0.5;
/// Deceleration used to plan the stop (m/s²).
const STOP_DECEL: f64 = 0.4;

/// Commands for the low-level loops.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// Speed set-point (m/s).
    pub speed: f64,
    /// Steering set-point (rad).
    pub steer: f64,
}

/// The human-like route follower.
#[derive(Debug, Clone)]
pub struct HumanDriver {
    route: Route,
    cruise: f64,
    lateral_std: f64,
    wander: f64,
    speed_wander: f64,
    progress: f64,
    wheelbase: f64,
    max_steer: f64,
}

impl HumanDriver {
    /// A driver for `route` at `cruise` m/s with the given lateral wander (m, 1σ).
    pub fn new(
        route: Route,
        cruise: f64,
        lateral_std: f64,
        wheelbase: f64,
        max_steer: f64,
    ) -> Self {
        HumanDriver {
            route,
            cruise,
            lateral_std,
            wander: 0.0,
            speed_wander: 0.0,
            progress: 0.0,
            wheelbase,
            max_steer,
        }
    }

    /// The route being followed.
    pub fn route(&self) -> &Route {
        &self.route
    }

    /// Arc length along the route reached so far (m).
    pub fn progress(&self) -> f64 {
        self.progress
    }

    /// Whether the end of the route has been reached and the vehicle has stopped.
    pub fn finished(&self, s: &VehicleState) -> bool {
        self.route.length() - self.progress < 0.3 && s.wheel_speed < 0.02
    }

    /// Next command for the vehicle state `s`; `dt` advances the driver's own wander.
    pub fn command(&mut self, s: &VehicleState, dt: f64, rng: &mut Pcg64Mcg) -> Command {
        let a = (-dt / WANDER_TAU_S).exp();
        let z: f64 = rng.sample(StandardNormal);
        self.wander = a * self.wander + (1.0 - a * a).sqrt() * self.lateral_std * z;
        let b = (-dt / SPEED_TAU_S).exp();
        let z2: f64 = rng.sample(StandardNormal);
        self.speed_wander = b * self.speed_wander + (1.0 - b * b).sqrt() * SPEED_WANDER * z2;

        let p = s.xy();
        self.progress = self
            .route
            .project(p, self.progress - 0.5, self.progress + 3.0);
        let remaining = self.route.length() - self.progress;
        let v = s.ground_speed.max(0.3);
        let lookahead = (1.5 + 0.6 * v).min(remaining.max(0.5) + 1.0);
        let target_s = self.progress + lookahead;
        let (mut target, heading, _) = self.route.at(target_s);
        if target_s > self.route.length() {
            // Extend straight past the end so the last metres stay tracked.
            target += Vec2::new(heading.cos(), heading.sin()) * (target_s - self.route.length());
        }
        // The wandering person aims beside the route.
        let left = Vec2::new(-heading.sin(), heading.cos());
        let wander = self.wander * (remaining / 5.0).min(1.0);
        target += left * wander;
        let d = target - p;
        let eta = wrap_angle(d.y.atan2(d.x) - s.yaw);
        let curvature = 2.0 * eta.sin() / d.norm().max(0.5);
        let steer = (self.wheelbase * curvature).clamp(-self.max_steer, self.max_steer);

        let k_ahead = self.route.max_curvature_ahead(self.progress, 2.0 * v + 3.0);
        let v_turn = if k_ahead > 0.0 {
            (TURN_LAT_ACCEL / k_ahead).sqrt()
        } else {
            f64::INFINITY
        };
        let v_stop = (2.0 * STOP_DECEL * (remaining - 0.1).max(0.0)).sqrt();
        let speed = if remaining < 0.15 {
            0.0
        } else {
            (self.cruise * (1.0 + self.speed_wander))
                .min(v_turn)
                .min(v_stop)
        };
        Command { speed, steer }
    }
}
