//! Ackermann vehicle on terrain: the first paper's bicycle model θ̇ = α·v/L with the low-level
//! PI speed and steering loops, actuator limits, terrain attitude and wheel slip.
//!
//! Slip makes the ground move differently from what the encoders see:
//! - longitudinal: v_ground = v_wheel·(1 − s), s = s₀ + k_g·γ + n(t), with γ = −tan(pitch)
//!   the grade climbed (positive uphill) and n an Ornstein–Uhlenbeck process. The slip
//!   follows the drive wheels' traction force: they spin uphill (s > 0, the encoder
//!   over-counts) and, holding the vehicle back downhill, skid (s < 0, it under-counts);
//! - side slip downhill: v_lat = k_c·v·tan(roll);
//! - understeer: θ̇ = (α·v_ground/L)·(1 − k_y·|a_lat|), a_lat = v²·α/L;
//! - on a slope the horizontal speed is v·cos(pitch), which flat-ground odometry ignores.
//!
//! Together these make encoder odometry drift more on steep, slippery ground than on flat
//! ground, as in the paper's Figure 4.

use orchard_core::{Vec2, Vec3};
use orchard_world::{config::VehicleConfig, terrain::Terrain, NoiseParams};
use rand::Rng;
use rand_distr::StandardNormal;
use rand_pcg::Pcg64Mcg;

/// Correlation time of the random slip component (s).
const SLIP_TAU_S: f64 = 3.0;
/// Speed-loop PI gains (1/s, 1/s²): on the integrating drive, a critically damped pair at −1/s.
const SPEED_KP: f64 = 2.0;
const SPEED_KI: f64 = 1.0;
/// Steering-loop PI gains (1/s, 1/s²): closed-loop poles at −2.8/s and −7.2/s.
const STEER_KP: f64 = 10.0;
const STEER_KI: f64 = 20.0;

/// Physical parameters of the vehicle as simulated.
#[derive(Debug, Clone)]
pub struct VehicleParams {
    /// Axle distance L (m).
    pub wheelbase: f64,
    /// Steering limit α_max (rad).
    pub max_steer: f64,
    /// Steering rate limit (rad/s).
    pub max_steer_rate: f64,
    /// Speed limit (m/s).
    pub max_speed: f64,
    /// Acceleration limit (m/s²).
    pub max_accel: f64,
    /// True rear-wheel radius (m); the nominal one the odometry uses is in the world file.
    pub wheel_radius_true: f64,
    /// Track width used for the roll from wheel contacts (m).
    pub track: f64,
    /// Overall width (m).
    pub width: f64,
    /// Rear axle → front bumper (m).
    pub front_overhang: f64,
    /// Rear axle → rear bumper (m).
    pub rear_overhang: f64,
}

impl VehicleParams {
    /// From the world's vehicle section and noise profile.
    pub fn new(v: &VehicleConfig, noise: &NoiseParams) -> Self {
        VehicleParams {
            wheelbase: v.wheelbase_m,
            max_steer: v.max_steer_deg.to_radians(),
            max_steer_rate: v.max_steer_rate_deg_s.to_radians(),
            max_speed: v.max_speed_mps,
            max_accel: v.max_accel_mps2,
            wheel_radius_true: v.wheel_radius_m / (1.0 + noise.wheel_radius_scale_error),
            track: v.track_m(),
            width: v.width_m,
            front_overhang: v.front_overhang_m,
            rear_overhang: v.length_m - v.front_overhang_m,
        }
    }
}

/// The vehicle's full state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleState {
    /// Rear-axle midpoint on the ground, world frame (m).
    pub x: f64,
    /// See `x`.
    pub y: f64,
    /// Ground height under the rear axle (m).
    pub z: f64,
    /// Heading (rad, ENU).
    pub yaw: f64,
    /// Pitch (rad, REP-103: positive nose down).
    pub pitch: f64,
    /// Roll (rad, positive left side up).
    pub roll: f64,
    /// Wheel surface speed v_wheel = ω·r (m/s).
    pub wheel_speed: f64,
    /// Ground speed along the heading (m/s).
    pub ground_speed: f64,
    /// Lateral (sideslip) speed, body frame (m/s).
    pub lateral_speed: f64,
    /// Yaw rate (rad/s).
    pub yaw_rate: f64,
    /// Road-wheel steering angle α (rad).
    pub steer: f64,
    /// Steering rate (rad/s).
    pub steer_rate: f64,
    /// Rear-wheel rotation, cumulative (rad).
    pub wheel_angle: f64,
    /// Horizontal distance travelled (m).
    pub odometer: f64,
}

impl VehicleState {
    /// Position of the rear axle in the plane.
    pub fn xy(&self) -> Vec2 {
        Vec2::new(self.x, self.y)
    }
}

/// Vehicle dynamics with actuators and slip.
#[derive(Debug, Clone)]
pub struct Vehicle {
    /// Parameters.
    pub params: VehicleParams,
    /// Current state.
    pub state: VehicleState,
    noise: NoiseParams,
    slip_random: f64,
    speed_integral: f64,
    steer_integral: f64,
}

impl Vehicle {
    /// A vehicle at rest at (x, y) with heading `yaw`, settled on the terrain.
    pub fn new(
        params: VehicleParams,
        noise: NoiseParams,
        x: f64,
        y: f64,
        yaw: f64,
        terrain: &Terrain,
    ) -> Self {
        let mut v = Vehicle {
            params,
            state: VehicleState {
                x,
                y,
                yaw,
                ..Default::default()
            },
            noise,
            slip_random: 0.0,
            speed_integral: 0.0,
            steer_integral: 0.0,
        };
        v.settle(terrain);
        v
    }

    /// Height, pitch and roll from the four wheel contacts.
    fn settle(&mut self, terrain: &Terrain) {
        let s = &mut self.state;
        let (c, sn) = (s.yaw.cos(), s.yaw.sin());
        let fwd = Vec2::new(c, sn);
        let left = Vec2::new(-sn, c);
        let rear = s.xy();
        let front = rear + fwd * self.params.wheelbase;
        let half = 0.5 * self.params.track;
        let h_rl = terrain.height(rear + left * half);
        let h_rr = terrain.height(rear - left * half);
        let h_fl = terrain.height(front + left * half);
        let h_fr = terrain.height(front - left * half);
        let h_rear = 0.5 * (h_rl + h_rr);
        let h_front = 0.5 * (h_fl + h_fr);
        s.z = h_rear;
        s.pitch = -((h_front - h_rear) / self.params.wheelbase).atan();
        s.roll = ((0.5 * (h_rl + h_fl) - 0.5 * (h_rr + h_fr)) / self.params.track).atan();
    }

    /// Advances by `dt` seconds under speed and steering commands, drawing slip noise from `rng`.
    pub fn step(
        &mut self,
        dt: f64,
        speed_cmd: f64,
        steer_cmd: f64,
        terrain: &Terrain,
        rng: &mut Pcg64Mcg,
    ) {
        let p = &self.params;
        let speed_cmd = speed_cmd.clamp(0.0, p.max_speed);
        let steer_cmd = steer_cmd.clamp(-p.max_steer, p.max_steer);

        // PI speed loop on the wheel speed the drive encoder measures.
        let e_v = speed_cmd - self.state.wheel_speed;
        self.speed_integral = (self.speed_integral + e_v * dt).clamp(-1.0, 1.0);
        let accel =
            (SPEED_KP * e_v + SPEED_KI * self.speed_integral).clamp(-p.max_accel, p.max_accel);
        let mut wheel_speed = self.state.wheel_speed + accel * dt;
        if speed_cmd <= 0.0 && wheel_speed < 0.01 {
            wheel_speed = 0.0;
            self.speed_integral = 0.0;
        }
        let wheel_speed = wheel_speed.max(0.0);

        // PI steering loop with a rate limit.
        let e_s = steer_cmd - self.state.steer;
        self.steer_integral = (self.steer_integral + e_s * dt).clamp(-0.2, 0.2);
        let rate = (STEER_KP * e_s + STEER_KI * self.steer_integral)
            .clamp(-p.max_steer_rate, p.max_steer_rate);
        let steer = (self.state.steer + rate * dt).clamp(-p.max_steer, p.max_steer);

        // Slip.
        let n = &self.noise;
        let a = (-dt / SLIP_TAU_S).exp();
        let z: f64 = rng.sample(StandardNormal);
        self.slip_random = a * self.slip_random + (1.0 - a * a).sqrt() * n.slip_noise * z;
        // Pitch is positive nose down, so the grade climbed is −tan(pitch).
        let grade_climbed = -self.state.pitch.tan();
        let slip = (n.slip_long_base + n.slip_long_per_grade * grade_climbed + self.slip_random)
            .clamp(-0.3, 0.45);
        let ground_speed = wheel_speed * (1.0 - slip);
        let lateral_speed = -n.slip_lat_per_grade * ground_speed * self.state.roll.tan();
        let lat_accel = ground_speed * ground_speed * steer / p.wheelbase;
        let yaw_rate = steer * ground_speed / p.wheelbase
            * (1.0 - n.slip_yaw_per_lat_accel * lat_accel.abs()).max(0.0);

        let s = &mut self.state;
        let horiz = ground_speed * s.pitch.cos();
        let mid_yaw = s.yaw + 0.5 * yaw_rate * dt;
        let (c, sn) = (mid_yaw.cos(), mid_yaw.sin());
        s.x += (horiz * c - lateral_speed * sn) * dt;
        s.y += (horiz * sn + lateral_speed * c) * dt;
        s.yaw = orchard_core::wrap_angle(s.yaw + yaw_rate * dt);
        s.wheel_angle += wheel_speed / p.wheel_radius_true * dt;
        s.odometer += (horiz * horiz + lateral_speed * lateral_speed).sqrt() * dt;
        s.wheel_speed = wheel_speed;
        s.ground_speed = ground_speed;
        s.lateral_speed = lateral_speed;
        s.yaw_rate = yaw_rate;
        s.steer_rate = (steer - s.steer) / dt;
        s.steer = steer;
        self.settle(terrain);
    }

    /// Corners of the footprint in the plane (rear-left, rear-right, front-right, front-left).
    pub fn footprint(&self) -> [Vec2; 4] {
        let s = &self.state;
        let fwd = Vec2::new(s.yaw.cos(), s.yaw.sin());
        let left = Vec2::new(-fwd.y, fwd.x);
        let r = s.xy() - fwd * self.params.rear_overhang;
        let f = s.xy() + fwd * self.params.front_overhang;
        let h = 0.5 * self.params.width;
        [r + left * h, r - left * h, f - left * h, f + left * h]
    }
}

/// Body → world rotation for yaw, pitch, roll (R = R_z(yaw)·R_y(pitch)·R_x(roll)).
pub fn body_rotation(yaw: f64, pitch: f64, roll: f64) -> nalgebra::Rotation3<f64> {
    nalgebra::Rotation3::from_euler_angles(roll, pitch, yaw)
}

/// Pose of the body in the world as an isometry.
pub fn body_pose(s: &VehicleState) -> nalgebra::Isometry3<f64> {
    let r = body_rotation(s.yaw, s.pitch, s.roll);
    nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::from(Vec3::new(s.x, s.y, s.z)),
        nalgebra::UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// Minimum distance from a point to a convex quadrilateral footprint (0 when inside).
pub fn footprint_distance(fp: &[Vec2; 4], p: Vec2) -> f64 {
    let mut inside = true;
    let mut best = f64::INFINITY;
    for k in 0..4 {
        let a = fp[k];
        let b = fp[(k + 1) % 4];
        let ab = b - a;
        let t = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
        best = best.min((a + ab * t - p).norm());
        let cross = ab.x * (p.y - a.y) - ab.y * (p.x - a.x);
        if cross < 0.0 {
            inside = false;
        }
    }
    if inside {
        0.0
    } else {
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use orchard_world::config::TerrainConfig;
    use rand::SeedableRng;

    fn flat_terrain() -> Terrain {
        let c = TerrainConfig {
            roughness_m: 0.0,
            ..Default::default()
        };
        let mut rng = Pcg64Mcg::seed_from_u64(1);
        Terrain::new(
            &c,
            Vec2::zeros(),
            0.0,
            (Vec2::new(-60.0, -60.0), Vec2::new(60.0, 60.0)),
            &mut rng,
        )
    }

    fn vehicle(noise: NoiseParams) -> (Vehicle, Terrain) {
        let t = flat_terrain();
        let p = VehicleParams::new(&VehicleConfig::default(), &noise);
        (Vehicle::new(p, noise, 0.0, 0.0, 0.0, &t), t)
    }

    #[test]
    fn constant_steering_drives_a_circle_of_radius_l_over_alpha() {
        let (mut v, t) = vehicle(NoiseParams::none());
        let mut rng = Pcg64Mcg::seed_from_u64(2);
        let alpha = 0.3;
        for _ in 0..20_000 {
            v.step(1e-3, 1.0, alpha, &t, &mut rng);
        }
        // After settling, the yaw rate is α·v/L (the paper's θ̇ = α·v/L).
        let s = v.state;
        assert!((s.steer - alpha).abs() < 1e-6, "steer {}", s.steer);
        assert!((s.yaw_rate - alpha * s.ground_speed / v.params.wheelbase).abs() < 1e-9);
        assert!(
            (s.wheel_speed - 1.0).abs() < 0.02,
            "PI speed loop reaches the set-point: {}",
            s.wheel_speed
        );
    }

    #[test]
    fn steering_rate_and_acceleration_limits_hold() {
        let (mut v, t) = vehicle(NoiseParams::none());
        let mut rng = Pcg64Mcg::seed_from_u64(3);
        let mut prev = v.state;
        for _ in 0..2_000 {
            v.step(1e-3, 5.0, 1.0, &t, &mut rng);
            let s = v.state;
            assert!((s.steer - prev.steer).abs() <= v.params.max_steer_rate * 1e-3 + 1e-12);
            assert!(s.wheel_speed - prev.wheel_speed <= v.params.max_accel * 1e-3 + 1e-12);
            assert!(
                s.steer <= v.params.max_steer + 1e-12
                    && s.wheel_speed <= v.params.max_speed + 1e-12
            );
            prev = s;
        }
    }

    #[test]
    fn slip_makes_the_ground_slower_than_the_wheels() {
        let mut noise = NoiseParams::none();
        noise.slip_long_base = 0.05;
        let (mut v, t) = vehicle(noise);
        let mut rng = Pcg64Mcg::seed_from_u64(4);
        for _ in 0..10_000 {
            v.step(1e-3, 1.0, 0.0, &t, &mut rng);
        }
        let s = v.state;
        let wheel_distance = s.wheel_angle * v.params.wheel_radius_true;
        assert!(
            (s.odometer / wheel_distance - 0.95).abs() < 1e-3,
            "ground/wheel = {}",
            s.odometer / wheel_distance
        );
    }

    #[test]
    fn grade_slip_makes_the_wheels_spin_uphill_and_skid_downhill() {
        let mut noise = NoiseParams::none();
        noise.slip_long_per_grade = 0.3;
        let c = TerrainConfig {
            roughness_m: 0.0,
            slope_along_deg: 5.0,
            ..Default::default()
        };
        let t = Terrain::new(
            &c,
            Vec2::zeros(),
            0.0,
            (Vec2::new(-60.0, -60.0), Vec2::new(60.0, 60.0)),
            &mut Pcg64Mcg::seed_from_u64(1),
        );
        let expected = 1.0 - 0.3 * 5f64.to_radians().tan();
        for yaw in [0.0, std::f64::consts::PI] {
            let p = VehicleParams::new(&VehicleConfig::default(), &noise);
            let mut v = Vehicle::new(p, noise.clone(), 0.0, 0.0, yaw, &t);
            let mut rng = Pcg64Mcg::seed_from_u64(5);
            let start = t.height(Vec2::new(v.state.x, v.state.y));
            for _ in 0..10_000 {
                v.step(1e-3, 1.0, 0.0, &t, &mut rng);
            }
            let s = v.state;
            let climbed = t.height(Vec2::new(s.x, s.y)) - start;
            let ratio = s.odometer / (s.wheel_angle * v.params.wheel_radius_true);
            // Uphill the ground passes by 1 − 0.3·tan 5° of what the wheel turns; downhill
            // the wheel skids and the ground passes by 1 + 0.3·tan 5° (the odometer is
            // horizontal: × cos 5°).
            let slip = if climbed > 0.0 {
                expected
            } else {
                2.0 - expected
            };
            let want = slip * 5f64.to_radians().cos();
            assert!(
                climbed.abs() > 0.3 && (ratio - want).abs() < 2e-3,
                "climbed {climbed:.2} m, ground/wheel {ratio:.4}, expected {want:.4}"
            );
        }
    }

    #[test]
    fn footprint_distance_is_zero_inside_and_euclidean_outside() {
        let fp = [
            Vec2::new(-1.0, 1.0),
            Vec2::new(-1.0, -1.0),
            Vec2::new(1.0, -1.0),
            Vec2::new(1.0, 1.0),
        ];
        assert_eq!(footprint_distance(&fp, Vec2::new(0.2, 0.3)), 0.0);
        assert!((footprint_distance(&fp, Vec2::new(3.0, 0.0)) - 2.0).abs() < 1e-12);
    }
}
