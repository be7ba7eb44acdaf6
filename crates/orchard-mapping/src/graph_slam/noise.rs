//! Odometry and sighting noise models that give the graph its information matrices.
//!
//! **Odometry.** Encoder dead reckoning accumulates error like a random walk in the distance
//! driven and the angle turned (Thrun, Burgard & Fox, "Probabilistic Robotics", 2005, §5.4, the
//! odometry motion model; Borenstein & Feng 1996 for the error sources): wheel slip and tyre
//! radius variation perturb the distance along the track, lateral tyre scrub perturbs the
//! position across it, and a steering-angle error δα turns into a heading error δθ = δα·d/L that
//! grows with the distance d, while turning itself adds an error proportional to the angle
//! turned. Modelled as independent random walks, the variances of a segment grow linearly:
//!
//! σ²_along = q_along·d,  σ²_lat = q_lat·d,  σ²_θ = q_θd·d + q_θφ·|φ|
//!
//! plus small floors so a stationary segment keeps a finite information matrix. The covariance
//! is expressed in the frame of the segment's first keyframe, with x along the direction of
//! travel, which is accurate for the short (≈1 m) segments between keyframes.
//!
//! **Sightings.** Range and bearing with independent Gaussian noise, from a sensor mounted at an
//! offset in the body frame (axes aligned with the body). The graph's range-bearing factor is
//! written from the body origin, so a sighting is converted to the body-origin range and bearing
//! with the covariance propagated to first order (exact for a zero offset).

use nalgebra::{Matrix2, Matrix3, Vector2};

/// Distance variance rate along the track (m²/m): 0.03 m 1σ over one metre, e.g. 3 % slip or
/// tyre-radius variation on soil and grass.
pub const ALONG_VAR_PER_M: f64 = 0.03 * 0.03;
/// Lateral variance rate (m²/m): 0.015 m 1σ per metre of lateral scrub.
pub const LATERAL_VAR_PER_M: f64 = 0.015 * 0.015;
/// Heading variance per metre driven (rad²/m): a steering-encoder error of ≈0.3° on a 1.5 m
/// wheelbase gives ≈0.0035 rad per metre; rounded up to 0.005 rad for backlash.
pub const HEADING_VAR_PER_M: f64 = 0.005 * 0.005;
/// Heading variance per radian turned (rad²/rad): 2 % of the turned angle, 1σ, per radian.
pub const HEADING_VAR_PER_RAD: f64 = 0.02 * 0.02;
/// Position variance floor of any segment (m²): 1 mm, so stationary segments stay well posed.
pub const FLOOR_VAR_XY: f64 = 1e-3 * 1e-3;
/// Heading variance floor of any segment (rad²).
pub const FLOOR_VAR_THETA: f64 = 1e-4 * 1e-4;

/// Encoder-odometry noise: variance rates per metre driven and per radian turned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometryNoise {
    /// Along-track position variance per metre driven (m²/m).
    pub along_var_per_m: f64,
    /// Across-track position variance per metre driven (m²/m).
    pub lateral_var_per_m: f64,
    /// Heading variance per metre driven (rad²/m).
    pub heading_var_per_m: f64,
    /// Heading variance per radian turned (rad²/rad).
    pub heading_var_per_rad: f64,
    /// Position variance floor (m²).
    pub floor_var_xy: f64,
    /// Heading variance floor (rad²).
    pub floor_var_theta: f64,
}

impl Default for OdometryNoise {
    fn default() -> Self {
        Self {
            along_var_per_m: ALONG_VAR_PER_M,
            lateral_var_per_m: LATERAL_VAR_PER_M,
            heading_var_per_m: HEADING_VAR_PER_M,
            heading_var_per_rad: HEADING_VAR_PER_RAD,
            floor_var_xy: FLOOR_VAR_XY,
            floor_var_theta: FLOOR_VAR_THETA,
        }
    }
}

impl OdometryNoise {
    /// Whether every rate is finite and non-negative and the floors are positive.
    pub fn is_valid(&self) -> bool {
        let rates = [
            self.along_var_per_m,
            self.lateral_var_per_m,
            self.heading_var_per_m,
            self.heading_var_per_rad,
        ];
        rates.iter().all(|v| v.is_finite() && *v >= 0.0)
            && self.floor_var_xy.is_finite()
            && self.floor_var_xy > 0.0
            && self.floor_var_theta.is_finite()
            && self.floor_var_theta > 0.0
    }

    /// Covariance in `(x, y, θ)` of a segment of `distance` metres driven and `turned` radians
    /// turned (absolute values are used).
    pub fn covariance(&self, distance: f64, turned: f64) -> Matrix3<f64> {
        let d = distance.abs();
        let phi = turned.abs();
        Matrix3::from_diagonal(&nalgebra::Vector3::new(
            self.floor_var_xy + self.along_var_per_m * d,
            self.floor_var_xy + self.lateral_var_per_m * d,
            self.floor_var_theta + self.heading_var_per_m * d + self.heading_var_per_rad * phi,
        ))
    }

    /// Isotropic position variance (m²) and heading variance (rad²) accumulated over one
    /// segment, used for the drift bound of data association.
    pub fn drift_rates(&self, distance: f64, turned: f64) -> (f64, f64) {
        let c = self.covariance(distance, turned);
        (0.5 * (c[(0, 0)] + c[(1, 1)]), c[(2, 2)])
    }
}

/// Range-bearing sighting noise (1σ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SightingNoise {
    /// Range standard deviation (m).
    pub range_sigma: f64,
    /// Bearing standard deviation (rad).
    pub bearing_sigma: f64,
}

/// Default sighting range σ (m): a trunk or post centre from a 2D laser, a few centimetres.
pub const RANGE_SIGMA_M: f64 = 0.05;
/// Default sighting bearing σ (rad): ≈0.6°, about one beam spacing of a 0.5° scanner.
pub const BEARING_SIGMA_RAD: f64 = 0.01;

impl Default for SightingNoise {
    fn default() -> Self {
        Self {
            range_sigma: RANGE_SIGMA_M,
            bearing_sigma: BEARING_SIGMA_RAD,
        }
    }
}

impl SightingNoise {
    /// Whether both σ are finite and positive.
    pub fn is_valid(&self) -> bool {
        self.range_sigma.is_finite()
            && self.range_sigma > 0.0
            && self.bearing_sigma.is_finite()
            && self.bearing_sigma > 0.0
    }
}

/// A sighting expressed from the body origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodySighting {
    /// Landmark in the body frame (m).
    pub point: Vector2<f64>,
    /// Bearing from the body origin (rad).
    pub bearing: f64,
    /// Range from the body origin (m).
    pub range: f64,
    /// Covariance of `point` in the body frame.
    pub point_cov: Matrix2<f64>,
    /// Information of `(bearing, range)` from the body origin.
    pub info: Matrix2<f64>,
}

/// Converts a sensor range-bearing to the body origin; `None` when the landmark is closer to
/// the body origin than `min_body_range` (the bearing from the origin would be ill defined).
pub fn to_body(
    range: f64,
    bearing: f64,
    offset: Vector2<f64>,
    noise: &SightingNoise,
    min_body_range: f64,
) -> Option<BodySighting> {
    let (s, c) = bearing.sin_cos();
    let q = offset + Vector2::new(range * c, range * s);
    let r = q.norm();
    // NaN ranges fail this test too.
    if r.is_nan() || r < min_body_range {
        return None;
    }
    // ∂q/∂(b, r) and ∂(b', r')/∂q.
    let dq = Matrix2::new(-range * s, c, range * c, s);
    let r_meas = Matrix2::new(
        noise.bearing_sigma.powi(2),
        0.0,
        0.0,
        noise.range_sigma.powi(2),
    );
    let point_cov = dq * r_meas * dq.transpose();
    let dp = Matrix2::new(-q.y / (r * r), q.x / (r * r), q.x / r, q.y / r);
    let cov = dp * point_cov * dp.transpose();
    let cov = 0.5 * (cov + cov.transpose());
    let info = cov.try_inverse()?;
    Some(BodySighting {
        point: q,
        bearing: q.y.atan2(q.x),
        range: r,
        point_cov,
        info: 0.5 * (info + info.transpose()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn odometry_variance_grows_with_distance_and_turn() {
        let n = OdometryNoise::default();
        let a = n.covariance(1.0, 0.0);
        let b = n.covariance(2.0, 0.0);
        let c = n.covariance(1.0, 1.0);
        assert!(b[(0, 0)] > a[(0, 0)] && b[(2, 2)] > a[(2, 2)]);
        assert!(c[(2, 2)] > a[(2, 2)]);
        assert!(n.covariance(0.0, 0.0).cholesky().is_some());
    }

    #[test]
    fn zero_offset_keeps_range_bearing_noise() {
        let n = SightingNoise::default();
        let b = to_body(5.0, 0.3, Vector2::zeros(), &n, 0.1).expect("valid");
        assert!((b.range - 5.0).abs() < 1e-12 && (b.bearing - 0.3).abs() < 1e-12);
        assert!((b.info[(0, 0)] - 1.0 / n.bearing_sigma.powi(2)).abs() < 1e-6 * b.info[(0, 0)]);
        assert!((b.info[(1, 1)] - 1.0 / n.range_sigma.powi(2)).abs() < 1e-6 * b.info[(1, 1)]);
    }

    #[test]
    fn offset_sensor_moves_the_point() {
        let n = SightingNoise::default();
        let b = to_body(2.0, 0.0, Vector2::new(1.0, 0.5), &n, 0.1).expect("valid");
        assert!((b.point - Vector2::new(3.0, 0.5)).norm() < 1e-12);
        assert!(to_body(1.0, std::f64::consts::PI, Vector2::new(1.0, 0.0), &n, 0.1).is_none());
    }
}
