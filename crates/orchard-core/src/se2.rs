//! SE(2) Lie-group operations on [`Iso2`]: exponential and logarithm maps, composition helpers,
//! the adjoint and the right Jacobian (and its inverse).
//!
//! Tangent vectors are ordered `(vx, vy, ω)` (translation first, then rotation), the order GTSAM
//! uses for `Pose2` and g2o uses for `EDGE_SE2`. Perturbations are on the right:
//! `x ⊕ δ = x · exp(δ)`. Formulas follow J. Solà, J. Deray, D. Atchuthan, "A micro Lie theory for
//! state estimation in robotics" (2018), section on SE(2), and T. Barfoot, "State Estimation for
//! Robotics" (2017).

use crate::Iso2;
use nalgebra::{Matrix2, Matrix3, Translation2, UnitComplex, Vector2, Vector3};

/// Below this rotation magnitude the closed forms switch to Taylor expansions.
const SMALL_ANGLE: f64 = 1e-5;

/// `(sin θ / θ, (1 − cos θ) / θ)`, the coefficients of the matrix `V(θ) = a·I + b·J`.
fn v_coefficients(theta: f64) -> (f64, f64) {
    if theta.abs() < SMALL_ANGLE {
        let t2 = theta * theta;
        (1.0 - t2 / 6.0, theta / 2.0 - theta * t2 / 24.0)
    } else {
        (theta.sin() / theta, (1.0 - theta.cos()) / theta)
    }
}

/// The 2×2 generator of planar rotations, `J = [[0, −1], [1, 0]]`.
fn gen() -> Matrix2<f64> {
    Matrix2::new(0.0, -1.0, 1.0, 0.0)
}

/// Exponential map: tangent `(vx, vy, ω)` to a rigid transform.
pub fn exp(xi: &Vector3<f64>) -> Iso2 {
    let theta = xi[2];
    let (a, b) = v_coefficients(theta);
    let v = Vector2::new(xi[0], xi[1]);
    let t = Vector2::new(a * v.x - b * v.y, b * v.x + a * v.y);
    Iso2::from_parts(Translation2::from(t), UnitComplex::new(theta))
}

/// Logarithm map: rigid transform to tangent `(vx, vy, ω)` with `ω ∈ (−π, π]`.
pub fn log(x: &Iso2) -> Vector3<f64> {
    let theta = x.rotation.angle();
    let (a, b) = v_coefficients(theta);
    let t = x.translation.vector;
    // V⁻¹ = (a·I − b·J) / (a² + b²)
    let d = a * a + b * b;
    Vector3::new((a * t.x + b * t.y) / d, (-b * t.x + a * t.y) / d, theta)
}

/// Relative transform `a⁻¹ · b`.
pub fn between(a: &Iso2, b: &Iso2) -> Iso2 {
    a.inv_mul(b)
}

/// Right-perturbation update `x · exp(δ)`.
pub fn retract(x: &Iso2, delta: &Vector3<f64>) -> Iso2 {
    x * exp(delta)
}

/// Local coordinates of `y` around `x`: `log(x⁻¹ · y)`.
pub fn local(x: &Iso2, y: &Iso2) -> Vector3<f64> {
    log(&x.inv_mul(y))
}

/// Adjoint matrix `Ad(x)`, such that `x · exp(δ) · x⁻¹ = exp(Ad(x) δ)`.
pub fn adjoint(x: &Iso2) -> Matrix3<f64> {
    let r = x.rotation.to_rotation_matrix();
    let r = r.matrix();
    let t = x.translation.vector;
    Matrix3::new(
        r[(0, 0)],
        r[(0, 1)],
        t.y,
        r[(1, 0)],
        r[(1, 1)],
        -t.x,
        0.0,
        0.0,
        1.0,
    )
}

/// Right Jacobian `Jr(ξ)`: `exp(ξ + δ) ≈ exp(ξ) · exp(Jr(ξ) δ)` for small `δ`.
pub fn right_jacobian(xi: &Vector3<f64>) -> Matrix3<f64> {
    let w = xi[2];
    let v = Vector2::new(xi[0], xi[1]);
    // Top-left block V(−ω); top-right block W(−ω)·J·v with W(θ) = c1·I + c2·J,
    // c1 = (1 − cos θ)/θ², c2 = (θ − sin θ)/θ².
    let (a, b) = v_coefficients(-w);
    let (c1, c2) = if w.abs() < SMALL_ANGLE {
        (0.5 - w * w / 24.0, -w / 6.0)
    } else {
        ((1.0 - w.cos()) / (w * w), -(w - w.sin()) / (w * w))
    };
    let j = gen();
    let top_left = Matrix2::identity() * a + j * b;
    let top_right = (Matrix2::identity() * c1 + j * c2) * (j * v);
    let mut m = Matrix3::identity();
    m.fixed_view_mut::<2, 2>(0, 0).copy_from(&top_left);
    m.fixed_view_mut::<2, 1>(0, 2).copy_from(&top_right);
    m
}

/// Inverse of the right Jacobian, `Jr(ξ)⁻¹`: the derivative of `log` on the right,
/// `log(exp(ξ) · exp(δ)) ≈ ξ + Jr(ξ)⁻¹ δ`.
pub fn right_jacobian_inv(xi: &Vector3<f64>) -> Matrix3<f64> {
    let jr = right_jacobian(xi);
    let a = jr.fixed_view::<2, 2>(0, 0).into_owned();
    let b = jr.fixed_view::<2, 1>(0, 2).into_owned();
    // `a` is a scaled rotation (a·I + b·J with a² + b² > 0 for |ω| < 2π).
    let det = a.determinant();
    let a_inv = Matrix2::new(a[(1, 1)], -a[(0, 1)], -a[(1, 0)], a[(0, 0)]) / det;
    let mut m = Matrix3::identity();
    m.fixed_view_mut::<2, 2>(0, 0).copy_from(&a_inv);
    m.fixed_view_mut::<2, 1>(0, 2).copy_from(&(-a_inv * b));
    m
}

/// Builds a transform from `(x, y, θ)`.
pub fn from_xytheta(x: f64, y: f64, theta: f64) -> Iso2 {
    Iso2::new(Vector2::new(x, y), theta)
}

/// Returns `(x, y, θ)` of a transform.
pub fn to_xytheta(p: &Iso2) -> Vector3<f64> {
    Vector3::new(p.translation.x, p.translation.y, p.rotation.angle())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn samples() -> Vec<Vector3<f64>> {
        vec![
            Vector3::new(0.3, -1.2, 0.7),
            Vector3::new(-2.0, 0.5, -2.9),
            Vector3::new(1.0, 2.0, 1e-8),
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(5.0, -3.0, 3.1),
        ]
    }

    #[test]
    fn exp_log_round_trip() {
        for xi in samples() {
            let back = log(&exp(&xi));
            assert!((back - xi).norm() < 1e-12, "{xi:?} -> {back:?}");
        }
    }

    #[test]
    fn group_axioms() {
        let a = exp(&Vector3::new(0.3, -1.2, 0.7));
        let b = exp(&Vector3::new(-2.0, 0.5, -2.9));
        let c = exp(&Vector3::new(1.0, 2.0, 0.2));
        let lhs = (a * b) * c;
        let rhs = a * (b * c);
        assert!(local(&lhs, &rhs).norm() < 1e-12);
        assert!(log(&(a * a.inverse())).norm() < 1e-12);
        assert!(local(&(a * Iso2::identity()), &a).norm() < 1e-12);
        assert!(local(&between(&a, &b), &(a.inverse() * b)).norm() < 1e-12);
    }

    #[test]
    fn adjoint_conjugates() {
        let x = exp(&Vector3::new(0.3, -1.2, 0.7));
        let d = Vector3::new(0.1, -0.2, 0.3);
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
            assert!((jr * jinv - Matrix3::identity()).norm() < 1e-9);
            let x = exp(&xi);
            for k in 0..3 {
                let mut d = Vector3::zeros();
                d[k] = h;
                let num = (local(&x, &exp(&(xi + d))) - local(&x, &exp(&(xi - d)))) / (2.0 * h);
                assert!((num - jr.column(k)).norm() < 1e-6, "{xi:?} col {k}");
                let numinv = (log(&(x * exp(&d))) - log(&(x * exp(&(-d))))) / (2.0 * h);
                assert!(
                    (numinv - jinv.column(k)).norm() < 1e-6,
                    "{xi:?} inv col {k}"
                );
            }
        }
    }
}
