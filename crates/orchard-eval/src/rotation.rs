//! Rotation angles as evo 1.38.1 obtains them through SciPy (`lie_algebra.so3_log_angle`).
//!
//! evo first checks that the matrix is in SO(3) (`det ≈ 1`, `RᵀR ≈ I`, numpy `allclose` with
//! atol 1e-6, rtol 1e-5). SciPy's `Rotation.from_matrix` then replaces a matrix whose Gram matrix
//! `R Rᵀ` is not within atol 1e-12 (rtol 1e-5) of the identity by its orthogonal polar factor
//! `U Vᵀ`, converts to a quaternion with Markley's method (largest of the diagonal and the trace)
//! and normalises it; `as_rotvec` gives the angle `2 atan2(‖q_xyz‖, |q_w|)` and evo takes the norm
//! of the rotation vector.

use nalgebra::Matrix3;

use crate::umeyama::svd3;

/// A unit quaternion `[x, y, z, w]` (SciPy's scalar-last order).
pub type Quat = [f64; 4];

fn close(a: f64, b: f64, atol: f64, rtol: f64) -> bool {
    (a - b).abs() <= atol + rtol * b.abs()
}

/// evo's `is_so3`: determinant and orthogonality within atol 1e-6 (rtol 1e-5).
pub fn is_so3(r: &Matrix3<f64>) -> bool {
    if !close(r.determinant(), 1.0, 1e-6, 1e-5) {
        return false;
    }
    let g = r.transpose() * r;
    (0..3).all(|i| (0..3).all(|j| close(g[(i, j)], if i == j { 1.0 } else { 0.0 }, 1e-6, 1e-5)))
}

/// SciPy's `Rotation.from_matrix` for one matrix with a positive determinant.
pub fn quat_from_matrix(r: &Matrix3<f64>) -> Quat {
    let g = r * r.transpose();
    let orthogonal = (0..3)
        .all(|i| (0..3).all(|j| close(g[(i, j)], if i == j { 1.0 } else { 0.0 }, 1e-12, 1e-5)));
    let m = if orthogonal {
        *r
    } else {
        match svd3(r) {
            Some((u, _, vt)) => u * vt,
            None => *r,
        }
    };
    let tr = m[(0, 0)] + m[(1, 1)] + m[(2, 2)];
    let decision = [m[(0, 0)], m[(1, 1)], m[(2, 2)], tr];
    let mut choice = 0;
    for k in 1..4 {
        if decision[k] > decision[choice] {
            choice = k;
        }
    }
    let mut q = [0.0; 4];
    if choice != 3 {
        let i = choice;
        let j = (i + 1) % 3;
        let k = (j + 1) % 3;
        q[i] = 1.0 - decision[3] + 2.0 * m[(i, i)];
        q[j] = m[(j, i)] + m[(i, j)];
        q[k] = m[(k, i)] + m[(i, k)];
        q[3] = m[(k, j)] - m[(j, k)];
    } else {
        q[0] = m[(2, 1)] - m[(1, 2)];
        q[1] = m[(0, 2)] - m[(2, 0)];
        q[2] = m[(1, 0)] - m[(0, 1)];
        q[3] = 1.0 + decision[3];
    }
    normalize(q)
}

/// Divides a quaternion by its norm.
pub fn normalize(q: Quat) -> Quat {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
}

/// Norm of SciPy's `as_rotvec` of a unit quaternion (radians).
pub fn rotvec_norm(q: &Quat) -> f64 {
    let ax = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
    let angle = 2.0 * ax.atan2(q[3].abs());
    let scale = if angle <= 1e-3 {
        let a2 = angle * angle;
        2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0
    } else {
        angle / (angle / 2.0).sin()
    };
    let (x, y, z) = (scale * q[0], scale * q[1], scale * q[2]);
    (x * x + y * y + z * z).sqrt()
}

/// `q⁻¹ · p` for unit quaternions, normalised afterwards as SciPy's `inv() * other` does.
pub fn relative_quat(q: &Quat, p: &Quat) -> Quat {
    let a = [-q[0], -q[1], -q[2], q[3]];
    let cross = [
        a[1] * p[2] - a[2] * p[1],
        a[2] * p[0] - a[0] * p[2],
        a[0] * p[1] - a[1] * p[0],
    ];
    normalize([
        a[3] * p[0] + p[3] * a[0] + cross[0],
        a[3] * p[1] + p[3] * a[1] + cross[1],
        a[3] * p[2] + p[3] * a[2] + cross[2],
        a[3] * p[3] - a[0] * p[0] - a[1] * p[1] - a[2] * p[2],
    ])
}

/// Rotation angle in radians of a matrix, or `None` when it fails evo's SO(3) check.
pub fn angle(r: &Matrix3<f64>) -> Option<f64> {
    if !is_so3(r) {
        return None;
    }
    Some(rotvec_norm(&quat_from_matrix(r)))
}

/// numpy's `rad2deg`.
pub fn rad2deg(x: f64) -> f64 {
    x * (180.0 / std::f64::consts::PI)
}

/// numpy's `deg2rad`.
pub fn deg2rad(x: f64) -> f64 {
    x * (std::f64::consts::PI / 180.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Vector3};

    #[test]
    fn angles_of_known_rotations() {
        for a in [0.0, 1e-5, 0.3, 2.0, 3.1] {
            let r = *Rotation3::from_axis_angle(&Vector3::y_axis(), a).matrix();
            assert!((angle(&r).unwrap() - a).abs() < 1e-12, "{a}");
        }
        let r = *Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI).matrix();
        assert!((angle(&r).unwrap() - std::f64::consts::PI).abs() < 1e-12);
    }

    #[test]
    fn rejects_non_rotations() {
        assert!(angle(&(Matrix3::identity() * 1.1)).is_none());
        assert!(angle(&Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn slightly_non_orthogonal_is_orthonormalised() {
        let mut r = *Rotation3::from_axis_angle(&Vector3::z_axis(), 0.5).matrix();
        r[(0, 1)] += 1e-8;
        assert!((angle(&r).unwrap() - 0.5).abs() < 1e-7);
    }

    #[test]
    fn relative_quaternion_angle() {
        let a = quat_from_matrix(Rotation3::from_axis_angle(&Vector3::z_axis(), 0.2).matrix());
        let b = quat_from_matrix(Rotation3::from_axis_angle(&Vector3::z_axis(), 0.7).matrix());
        assert!((rotvec_norm(&relative_quat(&a, &b)) - 0.5).abs() < 1e-12);
    }
}
