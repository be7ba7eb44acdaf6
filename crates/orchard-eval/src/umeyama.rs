//! Least-squares similarity (Umeyama 1991, "Least-squares estimation of transformation
//! parameters between two point patterns", IEEE PAMI 13(4)), computed exactly as evo 1.38.1's
//! `geometry.umeyama_alignment`.
//!
//! With `x` the estimate positions and `y` the reference: `σx = ‖x − μx‖²_F / n`,
//! `Σ = (1/n) Σᵢ (yᵢ − μy)(xᵢ − μx)ᵀ`, `U D Vᵀ = svd(Σ)`, `S = diag(1, 1, ±1)` by the sign of
//! `det U · det V`, `R = U S Vᵀ`, `c = tr(D S) / σx` (1 without scale) and `t = μy − c R μx`.

use nalgebra::{Matrix3, Vector3};

use crate::error::{EvalError, Result};
use crate::stats::pairwise_sum;

/// Result of an Umeyama fit: `y ≈ c R x + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    /// Rotation.
    pub r: Matrix3<f64>,
    /// Translation.
    pub t: Vector3<f64>,
    /// Scale (1 when not estimated).
    pub c: f64,
}

/// Component-wise mean of points (numpy's strided `mean(axis=1)` accumulates in order).
fn mean(p: &[Vector3<f64>]) -> Vector3<f64> {
    let n = p.len() as f64;
    let mut m = Vector3::zeros();
    for v in p {
        for k in 0..3 {
            m[k] += v[k];
        }
    }
    m / n
}

/// Singular value decomposition of a 3x3 matrix, `(U, d, Vᵀ)` with `d` sorted descending.
///
/// One-sided (Hestenes) Jacobi: columns are rotated pairwise until mutually orthogonal, which
/// keeps singular vectors accurate to a few ulps even for nearly collinear point sets, where a
/// bidiagonalising SVD loses up to half the digits of the rotation.
pub(crate) fn svd3(m: &Matrix3<f64>) -> Option<(Matrix3<f64>, Vector3<f64>, Matrix3<f64>)> {
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    let mut a = *m;
    let mut v = Matrix3::<f64>::identity();
    for _sweep in 0..100 {
        let mut rotated = false;
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            let alpha = a.column(p).norm_squared();
            let beta = a.column(q).norm_squared();
            let gamma = a.column(p).dot(&a.column(q));
            if gamma == 0.0 || gamma.abs() <= f64::EPSILON * (alpha * beta).sqrt() {
                continue;
            }
            rotated = true;
            let zeta = (beta - alpha) / (2.0 * gamma);
            let t = zeta.signum() / (zeta.abs() + zeta.hypot(1.0));
            let c = 1.0 / t.hypot(1.0);
            let s = c * t;
            for mat in [&mut a, &mut v] {
                for i in 0..3 {
                    let (xp, xq) = (mat[(i, p)], mat[(i, q)]);
                    mat[(i, p)] = c * xp - s * xq;
                    mat[(i, q)] = s * xp + c * xq;
                }
            }
        }
        if !rotated {
            break;
        }
    }
    let norms = [a.column(0).norm(), a.column(1).norm(), a.column(2).norm()];
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&x, &y| norms[y].total_cmp(&norms[x]));
    let mut u = Matrix3::zeros();
    let mut vs = Matrix3::zeros();
    let mut d = Vector3::zeros();
    for (k, &i) in idx.iter().enumerate() {
        d[k] = norms[i];
        vs.set_column(k, &v.column(i));
        if norms[i] > 0.0 {
            u.set_column(k, &(a.column(i) / norms[i]));
        }
    }
    // Complete U where columns vanished (rank-deficient input).
    if d[1] == 0.0 {
        let u0 = u.column(0).into_owned();
        let helper = if u0.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let u1 = u0.cross(&helper).normalize();
        u.set_column(1, &u1);
    }
    if d[2] == 0.0 {
        let u2 = u.column(0).cross(&u.column(1));
        u.set_column(2, &u2);
    }
    Some((u, d, vs.transpose()))
}

/// Fits `y ≈ c R x + t` (x: estimate positions, y: reference positions).
///
/// Errors when the point sets differ in size, are empty, or the covariance has fewer than two
/// singular values above machine epsilon (evo's degeneracy test).
pub fn umeyama(x: &[Vector3<f64>], y: &[Vector3<f64>], with_scale: bool) -> Result<Similarity> {
    if x.len() != y.len() {
        return Err(EvalError::LengthMismatch {
            reference: y.len(),
            estimate: x.len(),
        });
    }
    if x.is_empty() {
        return Err(EvalError::Degenerate {
            detail: " (no points)".into(),
        });
    }
    let n = x.len() as f64;
    let mx = mean(x);
    let my = mean(y);
    let mut sq = Vec::with_capacity(x.len() * 3);
    for v in x {
        let d = v - mx;
        sq.extend([d[0] * d[0], d[1] * d[1], d[2] * d[2]]);
    }
    let norm = pairwise_sum(&sq).sqrt();
    let sigma_x = 1.0 / n * (norm * norm);
    let mut outer = Matrix3::zeros();
    for (xi, yi) in x.iter().zip(y) {
        outer += (yi - my) * (xi - mx).transpose();
    }
    let cov = outer * (1.0 / n);
    let (u, d, vt) = svd3(&cov).ok_or(EvalError::Degenerate {
        detail: " (SVD failed)".into(),
    })?;
    if d.iter().filter(|&&s| s > f64::EPSILON).count() < 2 {
        return Err(EvalError::Degenerate {
            detail: String::new(),
        });
    }
    // R = U S Vᵀ with S = diag(1, 1, sign(det U · det V)). The third term equals
    // (u₀ × u₁)(v₀ × v₁)ᵀ whatever the signs of the third singular vectors, which is also the
    // accurate way to form it when the third singular value is tiny.
    let flip = u.determinant() * vt.determinant() < 0.0;
    let (u0, u1) = (u.column(0).into_owned(), u.column(1).into_owned());
    let (v0, v1) = (vt.row(0).transpose(), vt.row(1).transpose());
    let r = u0 * v0.transpose() + u1 * v1.transpose() + u0.cross(&u1) * v0.cross(&v1).transpose();
    let d2 = if flip { -d[2] } else { d[2] };
    let c = if with_scale {
        1.0 / sigma_x * (d[0] + d[1] + d2)
    } else {
        1.0
    };
    let t = my - c * (r * mx);
    Ok(Similarity { r, t, c })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn recovers_a_similarity() {
        let r = *Rotation3::from_euler_angles(0.3, -0.2, 1.1).matrix();
        let t = Vector3::new(1.0, -2.0, 0.5);
        let x: Vec<_> = (0..20)
            .map(|i| Vector3::new(i as f64, (i * i) as f64 * 0.1, (i as f64).sin()))
            .collect();
        let y: Vec<_> = x.iter().map(|p| 2.5 * (r * p) + t).collect();
        let s = umeyama(&x, &y, true).unwrap();
        assert!((s.r - r).norm() < 1e-12);
        assert!((s.t - t).norm() < 1e-10);
        assert!((s.c - 2.5).abs() < 1e-12);
        let s1 = umeyama(&x, &y, false).unwrap();
        assert_eq!(s1.c, 1.0);
    }

    #[test]
    fn degenerate_inputs_error() {
        let x = vec![Vector3::new(1.0, 2.0, 3.0); 5];
        assert!(matches!(
            umeyama(&x, &x, false),
            Err(EvalError::Degenerate { .. })
        ));
        let line: Vec<_> = (0..5).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        assert!(matches!(
            umeyama(&line, &line, true),
            Err(EvalError::Degenerate { .. })
        ));
        assert!(umeyama(&line, &line[..3], true).is_err());
    }
}
