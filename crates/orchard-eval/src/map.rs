//! Landmark-map metrics: how far mapped landmarks are from the true ones (the first paper's
//! "Experimental Results", its Figure 8: mean distance error 19 cm flat, 26 cm steep).
//!
//! - **Association** is one-to-one and optimal: the Hungarian method on Euclidean distances,
//!   with pairs farther than the gate discarded afterwards. A greedy nearest-first assignment
//!   can steal a neighbour's true landmark when a map is shifted by about half the post spacing
//!   and then cascade along a whole side; the optimal assignment of a few dozen landmarks costs
//!   microseconds, so there is no reason to accept that.
//! - **Block frame**: both point sets are given in their own block frame (origin at the
//!   start-corner landmark, x along the rows); errors there include any error of the map's frame.
//! - **Aligned**: the best-fit rigid 2D transform (closed-form least squares) of the matched map
//!   landmarks onto the truth, then association and errors again: the map's shape error alone.
//!
//! Known failure cases: a map more than `gate` away from the truth everywhere matches nothing;
//! then the aligned metrics have nothing to align on and equal the block-frame ones
//! (`map::tests::a_far_map_matches_nothing`).

use nalgebra::{Matrix2, Rotation2, Vector2};
use serde::Serialize;

/// Default association gate (m): half the usual 5 m spacing of row-end posts.
pub const DEFAULT_GATE_M: f64 = 2.5;

/// Error statistics of one comparison.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MapErrors {
    /// Matched pairs.
    pub matched: usize,
    /// True landmarks without a match.
    pub missed: usize,
    /// Mapped landmarks without a match.
    pub spurious: usize,
    /// Mean distance of matched pairs (m); NaN-free: 0 when nothing matched.
    pub mean_m: f64,
    /// Median (m).
    pub median_m: f64,
    /// Maximum (m).
    pub max_m: f64,
    /// Root mean square (m).
    pub rmse_m: f64,
    /// `(map index, truth index, distance)` of each match.
    #[serde(skip)]
    pub pairs: Vec<(usize, usize, f64)>,
}

/// Block-frame and aligned errors.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MapEvaluation {
    /// Errors in the block frame.
    #[serde(flatten)]
    pub block: MapErrors,
    /// Errors after the best-fit rigid alignment.
    pub aligned: MapErrors,
    /// The alignment: rotation (rad) and translation (m) applied to the map.
    pub alignment: [f64; 3],
}

/// Optimal one-to-one assignment minimising the total cost (rows ≤ or ≥ columns); returns the
/// column assigned to each row, if any.
pub fn hungarian(cost: &[Vec<f64>]) -> Vec<Option<usize>> {
    let n = cost.len();
    let m = cost.first().map_or(0, |r| r.len());
    if n == 0 || m == 0 {
        return vec![None; n];
    }
    // Square it with zero-cost dummies; classic O(k³) potentials formulation (1-based).
    let k = n.max(m);
    let c = |i: usize, j: usize| if i < n && j < m { cost[i][j] } else { 0.0 };
    let (mut u, mut v) = (vec![0.0; k + 1], vec![0.0; k + 1]);
    let mut p = vec![0usize; k + 1];
    let mut way = vec![0usize; k + 1];
    for i in 1..=k {
        p[0] = i;
        let mut j0 = 0;
        let mut minv = vec![f64::INFINITY; k + 1];
        let mut used = vec![false; k + 1];
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = f64::INFINITY;
            let mut j1 = 0;
            for j in 1..=k {
                if !used[j] {
                    let cur = c(i0 - 1, j - 1) - u[i0] - v[j];
                    if cur < minv[j] {
                        minv[j] = cur;
                        way[j] = j0;
                    }
                    if minv[j] < delta {
                        delta = minv[j];
                        j1 = j;
                    }
                }
            }
            for j in 0..=k {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut out = vec![None; n];
    for j in 1..=k {
        if p[j] >= 1 && p[j] <= n && j <= m {
            out[p[j] - 1] = Some(j - 1);
        }
    }
    out
}

/// Associates `map` with `truth` one-to-one within `gate` and computes the statistics.
pub fn compare(map: &[Vector2<f64>], truth: &[Vector2<f64>], gate: f64) -> MapErrors {
    // Costs beyond the gate are capped so they never beat a pair inside it.
    let big = 10.0 * gate.max(1.0) * (map.len() + truth.len()) as f64;
    let cost: Vec<Vec<f64>> = map
        .iter()
        .map(|a| {
            truth
                .iter()
                .map(|b| {
                    let d = (a - b).norm();
                    if d <= gate {
                        d
                    } else {
                        big
                    }
                })
                .collect()
        })
        .collect();
    let assign = hungarian(&cost);
    let mut pairs: Vec<(usize, usize, f64)> = assign
        .iter()
        .enumerate()
        .filter_map(|(i, j)| j.map(|j| (i, j, (map[i] - truth[j]).norm())))
        .filter(|p| p.2 <= gate)
        .collect();
    pairs.sort_by_key(|p| p.0);
    let mut d: Vec<f64> = pairs.iter().map(|p| p.2).collect();
    d.sort_by(f64::total_cmp);
    let n = d.len();
    let (mean, rmse, median, max) = if n == 0 {
        (0.0, 0.0, 0.0, 0.0)
    } else {
        let mean = d.iter().sum::<f64>() / n as f64;
        let rmse = (d.iter().map(|x| x * x).sum::<f64>() / n as f64).sqrt();
        let median = if n % 2 == 1 {
            d[n / 2]
        } else {
            0.5 * (d[n / 2 - 1] + d[n / 2])
        };
        (mean, rmse, median, d[n - 1])
    };
    MapErrors {
        matched: n,
        missed: truth.len() - n,
        spurious: map.len() - n,
        mean_m: mean,
        median_m: median,
        max_m: max,
        rmse_m: rmse,
        pairs,
    }
}

/// Best-fit rigid transform (rotation, translation) taking `a[i]` onto `b[i]` in the least
/// squares sense; `None` with fewer than two pairs.
pub fn rigid_fit(a: &[Vector2<f64>], b: &[Vector2<f64>]) -> Option<(Rotation2<f64>, Vector2<f64>)> {
    if a.len() < 2 || a.len() != b.len() {
        return None;
    }
    let n = a.len() as f64;
    let ca = a.iter().sum::<Vector2<f64>>() / n;
    let cb = b.iter().sum::<Vector2<f64>>() / n;
    let mut h = Matrix2::zeros();
    for (p, q) in a.iter().zip(b) {
        h += (p - ca) * (q - cb).transpose();
    }
    let angle = (h[(0, 1)] - h[(1, 0)]).atan2(h[(0, 0)] + h[(1, 1)]);
    let r = Rotation2::new(angle);
    Some((r, cb - r * ca))
}

/// Block-frame errors, then errors after aligning the map on its matches (re-associated once
/// after alignment).
pub fn evaluate(map: &[Vector2<f64>], truth: &[Vector2<f64>], gate: f64) -> MapEvaluation {
    let block = compare(map, truth, gate);
    let mut aligned = block.clone();
    let mut alignment = [0.0; 3];
    let mut current = block.clone();
    for _ in 0..3 {
        let a: Vec<Vector2<f64>> = current.pairs.iter().map(|p| map[p.0]).collect();
        let b: Vec<Vector2<f64>> = current.pairs.iter().map(|p| truth[p.1]).collect();
        let Some((r, t)) = rigid_fit(&a, &b) else {
            break;
        };
        let moved: Vec<Vector2<f64>> = map.iter().map(|p| r * p + t).collect();
        current = compare(&moved, truth, gate);
        aligned = current.clone();
        alignment = [r.angle(), t.x, t.y];
    }
    MapEvaluation {
        block,
        aligned,
        alignment,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64) -> Vector2<f64> {
        Vector2::new(x, y)
    }

    #[test]
    fn hungarian_beats_greedy() {
        // Greedy takes (0,0) at cost 1 and leaves row 1 with cost 10; optimal is 2 + 2.
        let a = hungarian(&[vec![1.0, 2.0], vec![2.0, 10.0]]);
        assert_eq!(a, vec![Some(1), Some(0)]);
        assert_eq!(
            hungarian(&[vec![1.0], vec![0.5], vec![3.0]]),
            vec![None, Some(0), None]
        );
    }

    #[test]
    fn statistics_missed_and_spurious() {
        let truth = [v(0.0, 0.0), v(5.0, 0.0), v(10.0, 0.0)];
        let map = [v(0.1, 0.0), v(5.0, 0.3), v(50.0, 0.0)];
        let e = compare(&map, &truth, 2.5);
        assert_eq!((e.matched, e.missed, e.spurious), (2, 1, 1));
        assert!(
            (e.mean_m - 0.2).abs() < 1e-12
                && (e.max_m - 0.3).abs() < 1e-12
                && (e.median_m - 0.2).abs() < 1e-12
        );
        assert!((e.rmse_m - (0.05f64).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn alignment_removes_a_rigid_offset() {
        let truth: Vec<Vector2<f64>> = (0..8)
            .flat_map(|r| [v(0.0, 5.0 * r as f64), v(110.0, 5.0 * r as f64)])
            .collect();
        let r = Rotation2::new(0.003);
        let map: Vec<Vector2<f64>> = truth.iter().map(|p| r * p + v(0.3, -0.2)).collect();
        let e = evaluate(&map, &truth, 2.5);
        assert!(e.block.mean_m > 0.2);
        assert!(e.aligned.max_m < 1e-9, "{}", e.aligned.max_m);
    }

    #[test]
    fn a_far_map_matches_nothing() {
        let e = evaluate(
            &[v(100.0, 0.0), v(105.0, 0.0)],
            &[v(0.0, 0.0), v(5.0, 0.0)],
            2.5,
        );
        assert_eq!(e.block.matched, 0);
        assert_eq!(e.aligned, e.block);
    }
}
