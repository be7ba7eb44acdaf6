//! Nearest-neighbour data association with individual-compatibility (Mahalanobis) gating
//! (Neira & Tardós 2001, §II), in the world frame.
//!
//! For a sighting with measured world point `p_z` (from the current keyframe estimate) and a
//! landmark estimate `p_l` with covariance `Σ_l`, the innovation is `ν = p_z − p_l` with
//!
//! S = R·Σ_q·Rᵀ + Σ_l + σ²_drift·I + σ²_θ·n·nᵀ,   n = perp(p_z − t)
//!
//! where `Σ_q` is the sighting's covariance in the body frame, and `σ²_drift`, `σ²_θ` bound the
//! position and heading error of the current pose *relative to the keyframe where the current
//! run of sightings of the landmark began* (a run ends after [`REVISIT_GAP_M`] without one), accumulated from the odometry noise model over the path in between (a
//! heading random walk adds `σ²_θ·D²/3` of position variance over a distance `D`). Correlations
//! between the pose and the landmark are thus approximated by the uncertainty relative to the
//! landmark's earliest observer, which is what matters for recognising a landmark: small for
//! one tracked over a few metres, large for one revisited after a loop. (Relative to the *last*
//! observer instead, the fused landmark estimate is overconfident and tracked landmarks get
//! duplicated.) The bound is capped at [`MAX_DRIFT_SIGMA_M`] so gates in a
//! dense field of trees stay narrower than the spacing — past that drift, association fails
//! (pinned by the test `failure_large_drift_breaks_nearest_neighbour_association`).
//!
//! `Σ_l` is the landmark's information accumulated from its sightings (world-frame point
//! covariances), i.e. its uncertainty relative to its observers.

use nalgebra::{Matrix2, Vector2};

/// Cap on the drift bound's position σ (m).
pub const MAX_DRIFT_SIGMA_M: f64 = 3.0;
/// Cap on the drift bound's heading σ (rad): 10°.
pub const MAX_DRIFT_SIGMA_THETA: f64 = 0.1745;
/// Travel without a sighting (m) after which a landmark's next sighting starts a new run of
/// sightings: an orchard row or a tree seen again after a loop, rather than tracked.
pub const REVISIT_GAP_M: f64 = 20.0;
/// Candidates farther than this from the measured point (m) are not evaluated (a speed-up far
/// outside any plausible gate).
pub const CANDIDATE_RADIUS_M: f64 = 15.0;

/// A landmark during association.
#[derive(Debug, Clone, PartialEq)]
pub struct LandmarkState {
    /// Current position estimate.
    pub position: Vector2<f64>,
    /// Accumulated information of the position from its sightings.
    pub info: Matrix2<f64>,
    /// Sightings associated so far.
    pub count: usize,
    /// First keyframe of the current run of sightings (reset when the landmark is re-acquired
    /// after more than [`REVISIT_GAP_M`] of travel without a sighting).
    pub first_keyframe: usize,
    /// Keyframe of the last sighting.
    pub last_keyframe: usize,
    /// Given label, if any.
    pub label: Option<u64>,
}

impl LandmarkState {
    /// Covariance from the accumulated information (a large isotropic one if singular).
    pub fn covariance(&self) -> Matrix2<f64> {
        self.info
            .try_inverse()
            .unwrap_or_else(|| Matrix2::identity() * 1e6)
    }

    /// Fuses a world-frame measurement with covariance `cov` into the estimate (information
    /// form), between two optimisations.
    pub fn fuse(&mut self, point: &Vector2<f64>, cov: &Matrix2<f64>) {
        let Some(w) = cov.try_inverse() else {
            return;
        };
        let total = self.info + w;
        if let Some(t_inv) = total.try_inverse() {
            self.position = t_inv * (self.info * self.position + w * point);
            self.info = total;
        }
    }
}

/// Prefix sums of odometry variance along the keyframes, for the relative drift bound.
#[derive(Debug, Clone, Default)]
pub struct DriftModel {
    pos_var: Vec<f64>,
    theta_var: Vec<f64>,
    distance: Vec<f64>,
}

impl DriftModel {
    /// Appends a keyframe reached after a segment of the given variances and length.
    pub fn push(&mut self, seg_pos_var: f64, seg_theta_var: f64, seg_distance: f64) {
        let last = |v: &Vec<f64>| v.last().copied().unwrap_or(0.0);
        let (p, t, d) = (
            last(&self.pos_var),
            last(&self.theta_var),
            last(&self.distance),
        );
        let first = self.pos_var.is_empty();
        self.pos_var.push(if first { 0.0 } else { p + seg_pos_var });
        self.theta_var
            .push(if first { 0.0 } else { t + seg_theta_var });
        self.distance
            .push(if first { 0.0 } else { d + seg_distance.abs() });
    }

    /// Distance driven between keyframes `a` and `b` (m).
    pub fn distance(&self, a: usize, b: usize) -> f64 {
        let get = |i: usize| self.distance.get(i).copied().unwrap_or(0.0);
        (get(b) - get(a)).abs()
    }

    /// `(σ²_position, σ²_heading)` of keyframe `b` relative to keyframe `a` (capped).
    pub fn relative(&self, a: usize, b: usize) -> (f64, f64) {
        let (a, b) = (a.min(b), a.max(b));
        let get = |v: &Vec<f64>, i: usize| v.get(i).copied().unwrap_or(0.0);
        let dt = (get(&self.theta_var, b) - get(&self.theta_var, a)).max(0.0);
        let dd = (get(&self.distance, b) - get(&self.distance, a)).max(0.0);
        let dp = (get(&self.pos_var, b) - get(&self.pos_var, a)).max(0.0) + dt * dd * dd / 3.0;
        (
            dp.min(MAX_DRIFT_SIGMA_M.powi(2)),
            dt.min(MAX_DRIFT_SIGMA_THETA.powi(2)),
        )
    }
}

/// A sighting placed in the world with the current keyframe estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldSighting {
    /// Measured landmark position.
    pub point: Vector2<f64>,
    /// Its covariance from the sighting noise alone.
    pub cov: Matrix2<f64>,
    /// Position of the observing keyframe.
    pub origin: Vector2<f64>,
    /// The observing keyframe.
    pub keyframe: usize,
}

/// Outcome of gating one sighting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// Associated to this landmark (index) with this squared Mahalanobis distance.
    Match(usize, f64),
    /// Outside the new-landmark gate of every landmark.
    New,
    /// Between the gates: ambiguous, not used.
    Ambiguous,
}

/// Squared Mahalanobis distance of `z` to landmark `l`, with the drift bound of `drift`.
pub fn mahalanobis2(z: &WorldSighting, l: &LandmarkState, drift: Option<&DriftModel>) -> f64 {
    let nu = z.point - l.position;
    let mut s = z.cov + l.covariance();
    if let Some(d) = drift {
        let from = if d.distance(l.last_keyframe, z.keyframe) > REVISIT_GAP_M {
            l.last_keyframe
        } else {
            l.first_keyframe
        };
        let (vp, vt) = d.relative(from.min(l.last_keyframe), z.keyframe);
        let r = z.point - z.origin;
        let n = Vector2::new(-r.y, r.x);
        s += Matrix2::identity() * vp + n * n.transpose() * vt;
    }
    match s.try_inverse() {
        Some(si) => (nu.transpose() * si * nu)[(0, 0)],
        None => f64::INFINITY,
    }
}

/// Nearest neighbour among `landmarks` not in `exclude` (landmarks already used by the same
/// keyframe: one sighting per landmark per scan).
pub fn nearest(
    z: &WorldSighting,
    landmarks: &[LandmarkState],
    exclude: &[usize],
    drift: Option<&DriftModel>,
    gate: f64,
    new_gate: f64,
) -> Decision {
    let mut best: Option<(usize, f64)> = None;
    for (i, l) in landmarks.iter().enumerate() {
        if (z.point - l.position).norm_squared() > CANDIDATE_RADIUS_M * CANDIDATE_RADIUS_M
            || exclude.contains(&i)
        {
            continue;
        }
        let d2 = mahalanobis2(z, l, drift);
        if best.is_none_or(|(_, b)| d2 < b) {
            best = Some((i, d2));
        }
    }
    match best {
        Some((i, d2)) if d2 <= gate => Decision::Match(i, d2),
        Some((_, d2)) if d2 <= new_gate => Decision::Ambiguous,
        _ => Decision::New,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lm(x: f64, y: f64) -> LandmarkState {
        LandmarkState {
            position: Vector2::new(x, y),
            info: Matrix2::identity() * 1e4,
            count: 1,
            first_keyframe: 0,
            last_keyframe: 0,
            label: None,
        }
    }

    #[test]
    fn gates_pick_nearest_new_or_ambiguous() {
        let lms = [lm(0.0, 0.0), lm(5.0, 0.0)];
        let z = |x: f64| WorldSighting {
            point: Vector2::new(x, 0.0),
            cov: Matrix2::identity() * 0.01,
            origin: Vector2::new(0.0, -5.0),
            keyframe: 0,
        };
        assert!(matches!(
            nearest(&z(0.1), &lms, &[], None, 9.21, 18.42),
            Decision::Match(0, _)
        ));
        assert!(matches!(
            nearest(&z(4.8), &lms, &[], None, 9.21, 18.42),
            Decision::Match(1, _)
        ));
        assert_eq!(
            nearest(&z(0.1), &lms, &[0], None, 9.21, 18.42),
            Decision::New
        );
        assert_eq!(
            nearest(&z(0.35), &lms, &[], None, 9.21, 18.42),
            Decision::Ambiguous
        );
        assert_eq!(
            nearest(&z(2.5), &lms, &[], None, 9.21, 18.42),
            Decision::New
        );
    }

    #[test]
    fn drift_widens_the_gate_with_distance_and_is_capped() {
        let mut d = DriftModel::default();
        for _ in 0..1000 {
            d.push(1e-3, 1e-4, 1.0);
        }
        let (near, _) = d.relative(990, 999);
        let (far, _) = d.relative(0, 999);
        assert!(far > near);
        assert!(far <= MAX_DRIFT_SIGMA_M.powi(2) + 1e-12);
    }
}
