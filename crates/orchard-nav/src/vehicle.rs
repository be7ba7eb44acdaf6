//! Vehicle limits the planner and controller respect: wheelbase L, steering angle and rate
//! limits, the speed of the turn and the footprint.
//!
//! Two steering models are offered. [`SteeringModel::Bicycle`] is the kinematic bicycle,
//! κ = tan(δ)/L, so R = L/tan(δ_max). [`SteeringModel::Paper`] is the first paper's vehicle
//! model θ̇ = α·v/L ("Orchard Block Mapping", the odometry equation), κ = α/L, so
//! R = L/α_max; it is what `orchard-sim` drives and what the world files quote (R = 3.63 m for
//! the defaults, against 3.29 m with the bicycle model).
//!
//! Sharpness limit: the steering rate bounds how fast curvature may change along the path. For
//! the paper model dκ/ds = δ̇/(L·v) exactly; for the bicycle model dκ/ds = δ̇/(L·v·cos²δ), and
//! requiring dκ/ds ≤ δ̇_max/(L·v) keeps δ̇ = L·v·cos²δ·dκ/ds ≤ δ̇_max, so the same bound is
//! safe (conservative) for both.

use orchard_core::{Iso2, Vec2};

/// How a steering angle maps to path curvature.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SteeringModel {
    /// Kinematic bicycle: κ = tan(δ)/L.
    Bicycle,
    /// The first paper's model θ̇ = α·v/L: κ = α/L (what `orchard-sim` simulates).
    Paper,
}

/// Geometry and limits of an Ackermann vehicle. The reference point of every pose is the
/// centre of the rear axle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleParams {
    /// Wheelbase L (m).
    pub wheelbase_m: f64,
    /// Maximum steering angle δ_max (rad).
    pub max_steer_rad: f64,
    /// Maximum steering rate δ̇_max (rad/s).
    pub max_steer_rate_rad_s: f64,
    /// Speed the turns are planned for (m/s); the sharpness limit scales with 1/v.
    pub turn_speed_mps: f64,
    /// Overall width (m).
    pub width_m: f64,
    /// Overall length (m).
    pub length_m: f64,
    /// Rear axle to front bumper (m).
    pub front_overhang_m: f64,
    /// Steering-to-curvature model.
    pub steering: SteeringModel,
}

impl VehicleParams {
    /// The project's default vehicle (`orchard-world` `[vehicle]` defaults: L = 1.9 m,
    /// δ_max = 30°, δ̇_max = 45°/s, 1.5 m × 3.0 m, front overhang 2.5 m), turning at 1 m/s,
    /// with the given steering model.
    ///
    /// ```
    /// use orchard_nav::{SteeringModel, VehicleParams};
    /// let v = VehicleParams::orchard_default(SteeringModel::Paper);
    /// assert!((v.min_turning_radius() - 3.628).abs() < 1e-3);
    /// let b = VehicleParams::orchard_default(SteeringModel::Bicycle);
    /// assert!((b.min_turning_radius() - 3.291).abs() < 1e-3);
    /// ```
    pub fn orchard_default(steering: SteeringModel) -> Self {
        VehicleParams {
            wheelbase_m: 1.9,
            max_steer_rad: 30f64.to_radians(),
            max_steer_rate_rad_s: 45f64.to_radians(),
            turn_speed_mps: 1.0,
            width_m: 1.5,
            length_m: 3.0,
            front_overhang_m: 2.5,
            steering,
        }
    }

    /// Curvature of steering angle `delta` (1/m, > 0 turns left).
    pub fn curvature_of_steer(&self, delta: f64) -> f64 {
        match self.steering {
            SteeringModel::Bicycle => delta.tan() / self.wheelbase_m,
            SteeringModel::Paper => delta / self.wheelbase_m,
        }
    }

    /// Steering angle that gives curvature `kappa` (not clamped).
    pub fn steer_of_curvature(&self, kappa: f64) -> f64 {
        match self.steering {
            SteeringModel::Bicycle => (kappa * self.wheelbase_m).atan(),
            SteeringModel::Paper => kappa * self.wheelbase_m,
        }
    }

    /// Maximum path curvature κ_max = κ(δ_max) (1/m).
    pub fn max_curvature(&self) -> f64 {
        self.curvature_of_steer(self.max_steer_rad)
    }

    /// Minimum turning radius R = 1/κ_max (m).
    pub fn min_turning_radius(&self) -> f64 {
        1.0 / self.max_curvature()
    }

    /// Maximum sharpness |dκ/ds| = δ̇_max/(L·v) at the turn speed (1/m²).
    pub fn max_sharpness(&self) -> f64 {
        self.max_steer_rate_rad_s / (self.wheelbase_m * self.turn_speed_mps)
    }

    /// Corners of the footprint rectangle at rear-axle pose `pose`: rear left, rear right,
    /// front right, front left.
    pub fn footprint(&self, pose: &Iso2) -> [Vec2; 4] {
        let rear = self.front_overhang_m - self.length_m;
        let front = self.front_overhang_m;
        let h = 0.5 * self.width_m;
        [(rear, h), (rear, -h), (front, -h), (front, h)]
            .map(|(x, y)| (pose * nalgebra::Point2::new(x, y)).coords)
    }

    /// Checks the parameters are physical; names the first bad field.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("wheelbase_m", self.wheelbase_m),
            ("max_steer_rad", self.max_steer_rad),
            ("max_steer_rate_rad_s", self.max_steer_rate_rad_s),
            ("turn_speed_mps", self.turn_speed_mps),
            ("width_m", self.width_m),
            ("length_m", self.length_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "vehicle {name} must be positive and finite, got {v}"
                ));
            }
        }
        if self.max_steer_rad >= std::f64::consts::FRAC_PI_2 {
            return Err(format!(
                "vehicle max_steer_rad must be below π/2, got {}",
                self.max_steer_rad
            ));
        }
        if !(0.0..=self.length_m).contains(&self.front_overhang_m) {
            return Err(format!(
                "vehicle front_overhang_m must lie in [0, length_m], got {}",
                self.front_overhang_m
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steer_and_curvature_are_inverse_for_both_models() {
        for m in [SteeringModel::Bicycle, SteeringModel::Paper] {
            let v = VehicleParams::orchard_default(m);
            for d in [-0.5, -0.1, 0.0, 0.2, 0.52] {
                assert!((v.steer_of_curvature(v.curvature_of_steer(d)) - d).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn sharpness_limit_keeps_steer_rate_for_the_bicycle_model() {
        // Along a clothoid at the sharpness limit, the bicycle model's steering rate never
        // exceeds δ̇_max: δ̇ = L·v·cos²δ·σ.
        let v = VehicleParams::orchard_default(SteeringModel::Bicycle);
        let sigma = v.max_sharpness();
        let dt = 1e-3;
        let mut kappa: f64 = 0.0;
        while kappa < v.max_curvature() {
            let k1 = kappa + sigma * v.turn_speed_mps * dt;
            let rate = (v.steer_of_curvature(k1) - v.steer_of_curvature(kappa)) / dt;
            assert!(rate <= v.max_steer_rate_rad_s * (1.0 + 1e-9), "{rate}");
            kappa = k1;
        }
    }

    #[test]
    fn footprint_spans_overhangs() {
        let v = VehicleParams::orchard_default(SteeringModel::Paper);
        let c = v.footprint(&Iso2::identity());
        assert!((c[0] - Vec2::new(-0.5, 0.75)).norm() < 1e-12);
        assert!((c[2] - Vec2::new(2.5, -0.75)).norm() < 1e-12);
        let mut bad = v;
        bad.front_overhang_m = 4.0;
        assert!(bad.validate().unwrap_err().contains("front_overhang_m"));
    }
}
