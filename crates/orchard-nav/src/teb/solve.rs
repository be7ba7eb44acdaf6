//! Levenberg–Marquardt on the band (TEB solves the same sparse least-squares problem with g2o's
//! Levenberg–Marquardt). Each term's Jacobian is taken by forward differences over the few
//! variables it touches. With the variables interleaved along the band the normal equations are
//! banded (bandwidth 10), and they are solved by the project's sparse Cholesky (faer's) on that
//! band's pattern.

use orchard_core::wrap_angle;
use orchard_graph::solver::linear::SparseCholesky;

use super::terms::{Layout, Problem, Term, Var};
use super::Band;

/// Shortest time interval the solver leaves (s).
const MIN_DT_S: f64 = 0.01;
/// Finite-difference step for every variable (m, rad, s).
const STEP: f64 = 1e-6;

/// Objective Σ r² of `band`.
pub fn cost(problem: &Problem, band: &Band, terms: &[Term]) -> f64 {
    let mut r = Vec::with_capacity(16);
    let mut total = 0.0;
    for &t in terms {
        r.clear();
        problem.residuals(t, &band.poses, &band.dts, &mut r);
        total += r.iter().map(|v| v * v).sum::<f64>();
    }
    total
}

fn get(band: &Band, v: Var) -> f64 {
    match v {
        Var::Pose(j, c) => band.poses[j][c],
        Var::Dt(i) => band.dts[i],
    }
}

fn set(band: &mut Band, v: Var, value: f64) {
    match v {
        Var::Pose(j, c) => band.poses[j][c] = value,
        Var::Dt(i) => band.dts[i] = value,
    }
}

/// Largest distance between the solver indices of two variables of one term: a middle
/// acceleration term spans ΔTᵢ₋₁ (4i − 4) … θᵢ₊₁ (4i + 3), less the first pose's unused x.
const BANDWIDTH: usize = 10;

/// The normal equations JᵀJ δ = −Jᵀr, JᵀJ kept as its upper band, column by column.
struct Normal {
    n: usize,
    /// Column j holds rows j − BANDWIDTH … j at j·(BANDWIDTH + 1) + (row + BANDWIDTH − j).
    band: Vec<f64>,
    g: Vec<f64>,
}

impl Normal {
    fn slot(row: usize, col: usize) -> usize {
        col * (BANDWIDTH + 1) + (row + BANDWIDTH - col)
    }

    /// The CSC pattern of the upper band (rows sorted within each column).
    fn pattern(n: usize) -> (Vec<usize>, Vec<usize>) {
        let mut col_ptr = vec![0];
        let mut rows = Vec::new();
        for j in 0..n {
            rows.extend(j.saturating_sub(BANDWIDTH)..=j);
            col_ptr.push(rows.len());
        }
        (col_ptr, rows)
    }

    /// The band's values in pattern order, the diagonal damped by λ.
    fn values(&self, lambda: f64, out: &mut Vec<f64>) {
        out.clear();
        for j in 0..self.n {
            for i in j.saturating_sub(BANDWIDTH)..=j {
                let v = self.band[Self::slot(i, j)];
                out.push(if i == j { v + lambda * (v + 1e-6) } else { v });
            }
        }
    }
}

/// JᵀJ and Jᵀr of `band`.
fn normal_equations(problem: &Problem, band: &mut Band, terms: &[Term]) -> Normal {
    let n = band.len();
    let layout = problem.layout(n);
    let nv = layout.count();
    let mut out = Normal {
        n: nv,
        band: vec![0.0; nv * (BANDWIDTH + 1)],
        g: vec![0.0; nv],
    };
    let (mut vars, mut r0, mut r1) = (Vec::new(), Vec::new(), Vec::new());
    let mut cols: Vec<(usize, Vec<f64>)> = Vec::new();
    for &t in terms {
        problem.vars(t, n, &mut vars);
        r0.clear();
        problem.residuals(t, &band.poses, &band.dts, &mut r0);
        cols.clear();
        for &v in &vars {
            let Some(idx) = layout.index(v) else { continue };
            let x = get(band, v);
            set(band, v, x + STEP);
            r1.clear();
            problem.residuals(t, &band.poses, &band.dts, &mut r1);
            set(band, v, x);
            let col: Vec<f64> = r1.iter().zip(&r0).map(|(a, b)| (a - b) / STEP).collect();
            if col.iter().any(|c| *c != 0.0) {
                cols.push((idx, col));
            }
        }
        for (ia, ca) in &cols {
            out.g[*ia] += ca.iter().zip(&r0).map(|(j, r)| j * r).sum::<f64>();
            for (ib, cb) in &cols {
                if ib < ia {
                    continue;
                }
                debug_assert!(ib - ia <= BANDWIDTH, "term {t:?} spans {ia}..{ib}");
                let v: f64 = ca.iter().zip(cb).map(|(x, y)| x * y).sum();
                out.band[Normal::slot(*ia, *ib)] += v;
            }
        }
    }
    out
}

fn apply(band: &Band, layout: &Layout, delta: &[f64]) -> Band {
    let mut out = band.clone();
    let n = band.len();
    for j in 1..n {
        for c in 0..3 {
            if let Some(idx) = layout.index(Var::Pose(j, c)) {
                out.poses[j][c] += delta[idx];
            }
        }
        out.poses[j].z = wrap_angle(out.poses[j].z);
    }
    for i in 0..n - 1 {
        let idx = layout.index(Var::Dt(i)).expect("every interval is free");
        out.dts[i] = (out.dts[i] + delta[idx]).max(MIN_DT_S);
    }
    out
}

/// Runs up to `iterations` Levenberg–Marquardt steps on `band`; returns the final objective.
pub fn optimise(problem: &Problem, band: &mut Band, iterations: usize) -> f64 {
    let terms = problem.terms(band);
    let mut current = cost(problem, band, &terms);
    let layout = problem.layout(band.len());
    let nv = layout.count();
    let (col_ptr, rows) = Normal::pattern(nv);
    let Ok(mut chol) = SparseCholesky::new(nv, col_ptr, rows, false) else {
        return current;
    };
    let mut values = Vec::new();
    let mut lambda = 1e-3;
    for _ in 0..iterations {
        let normal = normal_equations(problem, band, &terms);
        let mut improved = false;
        for _ in 0..24 {
            normal.values(lambda, &mut values);
            if chol.factor(&values).is_err() {
                lambda *= 10.0;
                continue;
            }
            let mut delta: Vec<f64> = normal.g.iter().map(|g| -g).collect();
            if chol.solve_in_place(&mut delta).is_err() {
                break;
            }
            let trial = apply(band, &layout, &delta);
            let c = cost(problem, &trial, &terms);
            if c.is_finite() && c < current {
                *band = trial;
                current = c;
                lambda = (lambda / 3.0).max(1e-9);
                improved = true;
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            break;
        }
    }
    current
}
