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

/// Singular value decomposition of a 3x3 matrix with singular values sorted descending, like
/// LAPACK's `gesdd` as numpy returns it: `(U, d, Vᵀ)`.
pub(crate) fn svd3(m: &Matrix3<f64>) -> Option<(Matrix3<f64>, Vector3<f64>, Matrix3<f64>)> {
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let d = svd.singular_values;
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| d[b].partial_cmp(&d[a]).unwrap_or(std::cmp::Ordering::Equal));
    let mut us = Matrix3::zeros();
    let mut vts = Matrix3::zeros();
    let mut ds = Vector3::zeros();
    for (k, &i) in idx.iter().enumerate() {
        us.set_column(k, &u.column(i));
        vts.set_row(k, &vt.row(i));
        ds[k] = d[i];
    }
    Some((us, ds, vts))
}

/// Fits `y ≈ c R x + t` (x: estimate positions, y: reference positions).
///
/// Errors when the point sets differ in size, are empty, or the covariance has fewer than two
/// singular values above machine epsilon (evo's degeneracy test).
pub fn umeyama(x: &[Vector3<f64>], y: &[Vector3<f64>], with_scale: bool) -> Result<Similarity> {
    if x.len() != y.len() {
        return Err(EvalError::LengthMismatch { reference: y.len(), estimate: x.len() });
    }
    if x.is_empty() {
        return Err(EvalError::Degenerate { detail: " (no points)".into() });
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
    let (u, d, vt) = svd3(&cov).ok_or(EvalError::Degenerate { detail: " (SVD failed)".into() })?;
    if d.iter().filter(|&&s| s > f64::EPSILON).count() < 2 {
        return Err(EvalError::Degenerate { detail: String::new() });
    }
    let mut s = Matrix3::identity();
    if u.determinant() * vt.determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let r = u * s * vt;
    let c = if with_scale { 1.0 / sigma_x * (d[0] * s[(0, 0)] + d[1] * s[(1, 1)] + d[2] * s[(2, 2)]) } else { 1.0 };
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
        let x: Vec<_> = (0..20).map(|i| Vector3::new(i as f64, (i * i) as f64 * 0.1, (i as f64).sin())).collect();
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
        assert!(matches!(umeyama(&x, &x, false), Err(EvalError::Degenerate { .. })));
        let line: Vec<_> = (0..5).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        assert!(matches!(umeyama(&line, &line, true), Err(EvalError::Degenerate { .. })));
        assert!(umeyama(&line, &line[..3], true).is_err());
    }
}
