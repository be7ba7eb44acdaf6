//! SE(2) measurement models with analytic Jacobians: relative-pose (between), pose prior,
//! point observation (g2o `EDGE_SE2_XY`) and range-bearing to a 2D landmark.
//!
//! Residuals use GTSAM's convention `e = log(z⁻¹·h(x))` for pose measurements (the chart of
//! `BetweenFactor<Pose2>` / `PriorFactor<Pose2>`), tangent order `(x, y, θ)`, and right
//! perturbations `x·exp(δ)`. Jacobians follow J. Solà et al., "A micro Lie theory for state
//! estimation in robotics" (2018).

use nalgebra::{Matrix2, Matrix2x3, Matrix3, Vector2, Vector3};
use orchard_core::{se2, wrap_angle, Iso2};

/// Residual of a between measurement `z` of `xi⁻¹·xj`.
pub fn between_residual(xi: &Iso2, xj: &Iso2, z: &Iso2) -> Vector3<f64> {
    se2::log(&z.inv_mul(&xi.inv_mul(xj)))
}

/// Between residual and its Jacobians with respect to `xi` and `xj`.
pub fn between(xi: &Iso2, xj: &Iso2, z: &Iso2) -> (Vector3<f64>, Matrix3<f64>, Matrix3<f64>) {
    let h = xi.inv_mul(xj);
    let e = se2::log(&z.inv_mul(&h));
    let jinv = se2::right_jacobian_inv(&e);
    let ji = -jinv * se2::adjoint(&h.inverse());
    (e, ji, jinv)
}

/// Residual of a prior `z` on `x`.
pub fn prior_residual(x: &Iso2, z: &Iso2) -> Vector3<f64> {
    se2::log(&z.inv_mul(x))
}

/// Prior residual and its Jacobian.
pub fn prior(x: &Iso2, z: &Iso2) -> (Vector3<f64>, Matrix3<f64>) {
    let e = prior_residual(x, z);
    (e, se2::right_jacobian_inv(&e))
}

/// The point `p` expressed in the frame of pose `x`.
fn to_local(x: &Iso2, p: &Vector2<f64>) -> Vector2<f64> {
    x.rotation.inverse() * (p - x.translation.vector)
}

/// Jacobians of `q = R⁻¹(p − t)` with respect to the pose (right perturbation) and the point.
fn to_local_jac(x: &Iso2, q: &Vector2<f64>) -> (Matrix2x3<f64>, Matrix2<f64>) {
    let jp = Matrix2x3::new(-1.0, 0.0, q.y, 0.0, -1.0, -q.x);
    let rt = x.rotation.inverse().to_rotation_matrix().into_inner();
    (jp, rt)
}

/// Residual of a point observation `z` (point in the pose frame).
pub fn point_residual(x: &Iso2, p: &Vector2<f64>, z: &Vector2<f64>) -> Vector2<f64> {
    to_local(x, p) - z
}

/// Point-observation residual and Jacobians with respect to the pose and the point.
pub fn point(
    x: &Iso2,
    p: &Vector2<f64>,
    z: &Vector2<f64>,
) -> (Vector2<f64>, Matrix2x3<f64>, Matrix2<f64>) {
    let q = to_local(x, p);
    let (jx, jp) = to_local_jac(x, &q);
    (q - z, jx, jp)
}

/// Residual `(wrap(bearing − b), range − r)` of a range-bearing observation.
pub fn range_bearing_residual(
    x: &Iso2,
    p: &Vector2<f64>,
    bearing: f64,
    range: f64,
) -> Vector2<f64> {
    let q = to_local(x, p);
    Vector2::new(wrap_angle(q.y.atan2(q.x) - bearing), q.norm() - range)
}

/// Range-bearing residual and Jacobians with respect to the pose and the point.
pub fn range_bearing(
    x: &Iso2,
    p: &Vector2<f64>,
    bearing: f64,
    range: f64,
) -> (Vector2<f64>, Matrix2x3<f64>, Matrix2<f64>) {
    let q = to_local(x, p);
    let r2 = q.norm_squared().max(1e-24);
    let r = r2.sqrt();
    let d = Matrix2::new(-q.y / r2, q.x / r2, q.x / r, q.y / r);
    let (jx, jp) = to_local_jac(x, &q);
    let e = Vector2::new(wrap_angle(q.y.atan2(q.x) - bearing), r - range);
    (e, d * jx, d * jp)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factors::fd::{check_jac, perturb_point2, perturb_pose2};

    #[test]
    fn jacobians_match_finite_differences() {
        let xi = se2::from_xytheta(0.5, -1.0, 0.8);
        let xj = se2::from_xytheta(2.0, 0.3, -2.5);
        let z = se2::from_xytheta(1.1, 0.9, 2.9);
        let (_, ji, jj) = between(&xi, &xj, &z);
        check_jac(
            &ji,
            |d| between_residual(&perturb_pose2(&xi, d), &xj, &z),
            3,
        );
        check_jac(
            &jj,
            |d| between_residual(&xi, &perturb_pose2(&xj, d), &z),
            3,
        );
        let (_, jp) = prior(&xj, &z);
        check_jac(&jp, |d| prior_residual(&perturb_pose2(&xj, d), &z), 3);
        let p = Vector2::new(3.0, -2.0);
        let zp = Vector2::new(0.4, 0.1);
        let (_, jx, jpt) = point(&xi, &p, &zp);
        check_jac(&jx, |d| point_residual(&perturb_pose2(&xi, d), &p, &zp), 3);
        check_jac(
            &jpt,
            |d| point_residual(&xi, &perturb_point2(&p, d), &zp),
            2,
        );
        let (_, jx, jpt) = range_bearing(&xi, &p, 0.3, 2.0);
        check_jac(
            &jx,
            |d| range_bearing_residual(&perturb_pose2(&xi, d), &p, 0.3, 2.0),
            3,
        );
        check_jac(
            &jpt,
            |d| range_bearing_residual(&xi, &perturb_point2(&p, d), 0.3, 2.0),
            2,
        );
    }
}
