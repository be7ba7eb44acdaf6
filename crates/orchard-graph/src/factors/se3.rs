//! SE(3) measurement models with analytic Jacobians: relative-pose (between), pose prior and
//! 3D point observation.
//!
//! Residuals use GTSAM's `Pose3` chart `e = log(z⁻¹·h(x))`, tangent order `(ω, v)`, right
//! perturbations `x·exp(δ)`; Jacobians `∂e/∂xᵢ = −Jr⁻¹(e)·Ad(h⁻¹)`, `∂e/∂xⱼ = Jr⁻¹(e)` (T. Barfoot,
//! "State Estimation for Robotics", 2017, §7.3).

use nalgebra::{Matrix3, Matrix3x6, Matrix6, Vector3, Vector6};
use orchard_core::{se3, Iso3};

/// Residual of a between measurement `z` of `xi⁻¹·xj`.
pub fn between_residual(xi: &Iso3, xj: &Iso3, z: &Iso3) -> Vector6<f64> {
    se3::log(&z.inv_mul(&xi.inv_mul(xj)))
}

/// Between residual and its Jacobians with respect to `xi` and `xj`.
pub fn between(xi: &Iso3, xj: &Iso3, z: &Iso3) -> (Vector6<f64>, Matrix6<f64>, Matrix6<f64>) {
    let h = xi.inv_mul(xj);
    let e = se3::log(&z.inv_mul(&h));
    let jinv = se3::right_jacobian_inv(&e);
    let ji = -jinv * se3::adjoint(&h.inverse());
    (e, ji, jinv)
}

/// Residual of a prior `z` on `x`.
pub fn prior_residual(x: &Iso3, z: &Iso3) -> Vector6<f64> {
    se3::log(&z.inv_mul(x))
}

/// Prior residual and its Jacobian.
pub fn prior(x: &Iso3, z: &Iso3) -> (Vector6<f64>, Matrix6<f64>) {
    let e = prior_residual(x, z);
    (e, se3::right_jacobian_inv(&e))
}

/// Residual of a point observation `z` (point in the pose frame).
pub fn point_residual(x: &Iso3, p: &Vector3<f64>, z: &Vector3<f64>) -> Vector3<f64> {
    x.rotation.inverse() * (p - x.translation.vector) - z
}

/// Point-observation residual and Jacobians with respect to the pose and the point.
pub fn point(
    x: &Iso3,
    p: &Vector3<f64>,
    z: &Vector3<f64>,
) -> (Vector3<f64>, Matrix3x6<f64>, Matrix3<f64>) {
    let rt = x.rotation.inverse();
    let q = rt * (p - x.translation.vector);
    let mut jx = Matrix3x6::zeros();
    jx.fixed_view_mut::<3, 3>(0, 0).copy_from(&se3::hat(&q));
    jx.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(-Matrix3::identity()));
    (q - z, jx, rt.to_rotation_matrix().into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factors::fd::{check_jac, perturb_point3, perturb_pose3};

    #[test]
    fn jacobians_match_finite_differences() {
        let xi = se3::exp(&Vector6::new(0.3, -0.2, 0.7, 1.0, -2.0, 0.5));
        let xj = se3::exp(&Vector6::new(-1.5, 0.5, 2.0, -0.3, 0.1, 4.0));
        let z = se3::exp(&Vector6::new(0.2, 0.1, -0.4, 0.5, 0.5, 1.0));
        let (_, ji, jj) = between(&xi, &xj, &z);
        check_jac(
            &ji,
            |d| between_residual(&perturb_pose3(&xi, d), &xj, &z),
            6,
        );
        check_jac(
            &jj,
            |d| between_residual(&xi, &perturb_pose3(&xj, d), &z),
            6,
        );
        let (_, jp) = prior(&xj, &z);
        check_jac(&jp, |d| prior_residual(&perturb_pose3(&xj, d), &z), 6);
        let p = Vector3::new(3.0, -2.0, 1.0);
        let zp = Vector3::new(0.4, 0.1, 0.2);
        let (_, jx, jpt) = point(&xi, &p, &zp);
        check_jac(&jx, |d| point_residual(&perturb_pose3(&xi, d), &p, &zp), 6);
        check_jac(
            &jpt,
            |d| point_residual(&xi, &perturb_point3(&p, d), &zp),
            3,
        );
    }
}
