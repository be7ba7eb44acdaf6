//! SE(3) Lie-group operations on [`Iso3`]: exponential and logarithm maps of SO(3) and SE(3),
//! composition helpers, the adjoint and the right Jacobian (and its inverse).
//!
//! Tangent vectors are ordered `(ω, v)` (rotation first, then translation), the order GTSAM uses
//! for `Pose3`. Perturbations are on the right: `x ⊕ δ = x · exp(δ)`. The closed forms (including
//! the `Q` block of the SE(3) Jacobian) follow T. Barfoot, "State Estimation for Robotics" (2017),
//! §7.1, and J. Solà et al., "A micro Lie theory for state estimation in robotics" (2018).

use crate::{Iso3, Quat};
use nalgebra::{Matrix3, Matrix6, Translation3, Vector3, Vector6};

/// Below this rotation magnitude the closed forms switch to Taylor expansions.
const SMALL_ANGLE: f64 = 1e-2;

/// Skew-symmetric (cross-product) matrix `[w]×`.
pub fn hat(w: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// SO(3) exponential: rotation vector to unit quaternion.
pub fn so3_exp(w: &Vector3<f64>) -> Quat {
    Quat::from_scaled_axis(*w)
}

/// SO(3) logarithm: unit quaternion to rotation vector with angle in `[0, π]`.
pub fn so3_log(q: &Quat) -> Vector3<f64> {
    // Use the quaternion with non-negative scalar part so the angle is in [0, π].
    let (w, v) = if q.w < 0.0 {
        (-q.w, -q.imag())
    } else {
        (q.w, q.imag())
    };
    let s = v.norm();
    if s < 1e-8 {
        // θ ≈ 2·s; log ≈ 2·v/w (first order, w ≈ 1).
        return v * (2.0 / w);
    }
    let theta = 2.0 * s.atan2(w);
    v * (theta / s)
}

/// SO(3) right Jacobian `Jr(ω)`: `exp(ω + δ) ≈ exp(ω)·exp(Jr(ω) δ)`.
pub fn so3_right_jacobian(w: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = w.norm_squared();
    let t = t2.sqrt();
    let k = hat(w);
    let (a, b) = if t < SMALL_ANGLE {
        (
            0.5 - t2 / 24.0 + t2 * t2 / 720.0,
            1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0,
        )
    } else {
        ((1.0 - t.cos()) / t2, (t - t.sin()) / (t2 * t))
    };
    Matrix3::identity() - k * a + k * k * b
}

/// Inverse of the SO(3) right Jacobian.
pub fn so3_right_jacobian_inv(w: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = w.norm_squared();
    let t = t2.sqrt();
    let k = hat(w);
    let c = if t < SMALL_ANGLE {
        1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0
    } else {
        1.0 / t2 - (1.0 + t.cos()) / (2.0 * t * t.sin())
    };
    Matrix3::identity() + k * 0.5 + k * k * c
}

/// `V(ω)`, the SO(3) left Jacobian, which maps the translational tangent part to translation.
fn so3_left_jacobian(w: &Vector3<f64>) -> Matrix3<f64> {
    so3_right_jacobian(&(-w))
}

/// Exponential map: tangent `(ω, v)` to a rigid transform.
pub fn exp(xi: &Vector6<f64>) -> Iso3 {
    let w = xi.fixed_rows::<3>(0).into_owned();
    let v = xi.fixed_rows::<3>(3).into_owned();
    let t = so3_left_jacobian(&w) * v;
    Iso3::from_parts(Translation3::from(t), so3_exp(&w))
}

/// Logarithm map: rigid transform to tangent `(ω, v)`.
pub fn log(x: &Iso3) -> Vector6<f64> {
    let w = so3_log(&x.rotation);
    // V⁻¹ = Jl⁻¹(ω) = Jr⁻¹(−ω)
    let v = so3_right_jacobian_inv(&(-w)) * x.translation.vector;
    let mut out = Vector6::zeros();
    out.fixed_rows_mut::<3>(0).copy_from(&w);
    out.fixed_rows_mut::<3>(3).copy_from(&v);
    out
}

/// Relative transform `a⁻¹ · b`.
pub fn between(a: &Iso3, b: &Iso3) -> Iso3 {
    a.inv_mul(b)
}

/// Right-perturbation update `x · exp(δ)`.
pub fn retract(x: &Iso3, delta: &Vector6<f64>) -> Iso3 {
    let mut y = x * exp(delta);
    y.rotation.renormalize();
    y
}

/// Local coordinates of `y` around `x`: `log(x⁻¹ · y)`.
pub fn local(x: &Iso3, y: &Iso3) -> Vector6<f64> {
    log(&x.inv_mul(y))
}

/// Adjoint matrix `Ad(x) = [[R, 0], [[t]×R, R]]` for the `(ω, v)` ordering.
pub fn adjoint(x: &Iso3) -> Matrix6<f64> {
    let r = x.rotation.to_rotation_matrix().into_inner();
    let tr = hat(&x.translation.vector) * r;
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    m.fixed_view_mut::<3, 3>(3, 0).copy_from(&tr);
    m
}

/// Barfoot's `Q(ρ, φ)` block of the SE(3) left Jacobian (translation `ρ`, rotation `φ`).
fn q_block(rho: &Vector3<f64>, phi: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = phi.norm_squared();
    let t = t2.sqrt();
    let p = hat(phi);
    let r = hat(rho);
    let (c1, c2, c3) = if t < SMALL_ANGLE {
        (
            1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0,
            1.0 / 24.0 - t2 / 720.0 + t2 * t2 / 40320.0,
            1.0 / 120.0 - t2 / 2520.0 + t2 * t2 / 120960.0,
        )
    } else {
        let (s, c) = t.sin_cos();
        (
            (t - s) / (t2 * t),
            (t2 + 2.0 * c - 2.0) / (2.0 * t2 * t2),
            (2.0 * t - 3.0 * s + t * c) / (2.0 * t2 * t2 * t),
        )
    };
    let pr = p * r;
    let rp = r * p;
    let prp = pr * p;
    r * 0.5 + (pr + rp + prp) * c1 + (p * pr + rp * p - prp * 3.0) * c2 + (prp * p + p * prp) * c3
}

/// Right Jacobian `Jr(ξ)`: `exp(ξ + δ) ≈ exp(ξ)·exp(Jr(ξ) δ)`, `(ω, v)` ordering.
pub fn right_jacobian(xi: &Vector6<f64>) -> Matrix6<f64> {
    let w = xi.fixed_rows::<3>(0).into_owned();
    let v = xi.fixed_rows::<3>(3).into_owned();
    let j = so3_right_jacobian(&w);
    let q = q_block(&(-v), &(-w));
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&j);
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&j);
    m.fixed_view_mut::<3, 3>(3, 0).copy_from(&q);
    m
}

/// Inverse of the right Jacobian: `log(exp(ξ)·exp(δ)) ≈ ξ + Jr(ξ)⁻¹ δ`.
pub fn right_jacobian_inv(xi: &Vector6<f64>) -> Matrix6<f64> {
    let w = xi.fixed_rows::<3>(0).into_owned();
    let v = xi.fixed_rows::<3>(3).into_owned();
    let ji = so3_right_jacobian_inv(&w);
    let q = q_block(&(-v), &(-w));
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&ji);
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&ji);
    m.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-ji * q * ji));
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn samples() -> Vec<Vector6<f64>> {
        vec![
            Vector6::new(0.3, -0.2, 0.7, 1.0, -2.0, 0.5),
            Vector6::new(-1.5, 0.5, 2.0, -0.3, 0.1, 4.0),
            Vector6::new(1e-9, -2e-9, 0.0, 1.0, 2.0, 3.0),
            Vector6::new(0.004, 0.001, -0.003, 0.5, 0.2, -0.1),
            Vector6::zeros(),
            Vector6::new(0.0, 0.0, 3.1, 1.0, 0.0, 0.0),
        ]
    }

    #[test]
    fn exp_log_round_trip() {
        for xi in samples() {
            let back = log(&exp(&xi));
            assert!((back - xi).norm() < 1e-10, "{xi:?} -> {back:?}");
        }
    }

    #[test]
    fn group_axioms() {
        let s = samples();
        let (a, b, c) = (exp(&s[0]), exp(&s[1]), exp(&s[3]));
        assert!(local(&((a * b) * c), &(a * (b * c))).norm() < 1e-12);
        assert!(log(&(a * a.inverse())).norm() < 1e-12);
        assert!(local(&(Iso3::identity() * a), &a).norm() < 1e-12);
        assert!(local(&between(&a, &b), &(a.inverse() * b)).norm() < 1e-12);
    }

    #[test]
    fn adjoint_conjugates() {
        let x = exp(&samples()[1]);
        let d = Vector6::new(0.1, -0.2, 0.3, 0.4, 0.5, -0.6);
        let lhs = x * exp(&d) * x.inverse();
        let rhs = exp(&(adjoint(&x) * d));
        assert!(local(&lhs, &rhs).norm() < 1e-12);
    }

    #[test]
    fn right_jacobian_matches_finite_differences() {
        let h = 1e-6;
        for xi in samples() {
            let jr = right_jacobian(&xi);
            let jinv = right_jacobian_inv(&xi);
            assert!((jr * jinv - Matrix6::identity()).norm() < 1e-9, "{xi:?}");
            let x = exp(&xi);
            for k in 0..6 {
                let mut d = Vector6::zeros();
                d[k] = h;
                let num = (local(&x, &exp(&(xi + d))) - local(&x, &exp(&(xi - d)))) / (2.0 * h);
                assert!(
                    (num - jr.column(k)).norm() < 1e-6,
                    "{xi:?} col {k}: {num:?} vs {:?}",
                    jr.column(k)
                );
                let numinv = (log(&(x * exp(&d))) - log(&(x * exp(&(-d))))) / (2.0 * h);
                assert!(
                    (numinv - jinv.column(k)).norm() < 1e-6,
                    "{xi:?} inv col {k}"
                );
            }
        }
    }

    #[test]
    fn so3_jacobians_invert() {
        let w = Vector3::new(0.4, -1.1, 0.9);
        let m = so3_right_jacobian(&w) * so3_right_jacobian_inv(&w);
        assert!((m - Matrix3::identity()).norm() < 1e-12);
    }
}
