//! Trunk-map metrics: how far the mapped tree trunks are from the true trees, split into the
//! component along the rows (block x: what a trunk-based localizer inherits as longitudinal
//! error) and across them.
//!
//! Association: each mapped trunk and each true tree are paired when they are each other's
//! nearest within the gate (mutual nearest neighbours). Trees stand a tree spacing apart
//! (1.2 m in the built-in worlds), so with a gate below half of it a tree can only be claimed by
//! the trunk mapped for it; an optimal assignment over hundreds of trees would buy nothing.
//! Unlike the posts, most trees are never mapped (the mapping drive sees the outer rows only),
//! so unmatched true trees are not "missed"; only unmatched mapped trunks (`unmatched`) count
//! against the map.

use nalgebra::Vector2;
use serde::Serialize;

use crate::stats::nearest_rank;

/// Default trunk association gate (m): a third of the built-in worlds' 1.2 m tree spacing.
pub const DEFAULT_TRUNK_GATE_M: f64 = 0.4;

/// Error statistics of a trunk map.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrunkErrors {
    /// Mapped trunks.
    pub mapped: usize,
    /// Mapped trunks paired with a true tree.
    pub matched: usize,
    /// Mapped trunks with no true tree within the gate (mutually nearest).
    pub unmatched: usize,
    /// Mean distance of the pairs (m; 0 when none).
    pub mean_m: f64,
    /// 95th percentile of the distance (m).
    pub p95_m: f64,
    /// Largest distance (m).
    pub max_m: f64,
    /// Mean |along-row error| (block x, m).
    pub along_mean_m: f64,
    /// 95th percentile of |along-row error| (m).
    pub along_p95_m: f64,
    /// Mean |across-row error| (block y, m).
    pub across_mean_m: f64,
}

fn nearest(p: &Vector2<f64>, set: &[Vector2<f64>]) -> Option<(usize, f64)> {
    set.iter()
        .enumerate()
        .map(|(i, q)| (i, (q - p).norm()))
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// Compares mapped trunks with the true trees, both in the block frame (x along the rows).
pub fn compare_trunks(map: &[Vector2<f64>], truth: &[Vector2<f64>], gate: f64) -> TrunkErrors {
    let mut pairs: Vec<Vector2<f64>> = Vec::new();
    for (i, m) in map.iter().enumerate() {
        let Some((j, d)) = nearest(m, truth) else {
            continue;
        };
        if d <= gate && nearest(&truth[j], map).is_some_and(|(k, _)| k == i) {
            pairs.push(m - truth[j]);
        }
    }
    let sorted = |f: &dyn Fn(&Vector2<f64>) -> f64| {
        let mut v: Vec<f64> = pairs.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v
    };
    let dist = sorted(&|e| e.norm());
    let along = sorted(&|e| e.x.abs());
    let across = sorted(&|e| e.y.abs());
    let mean = |v: &[f64]| {
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    TrunkErrors {
        mapped: map.len(),
        matched: pairs.len(),
        unmatched: map.len() - pairs.len(),
        mean_m: mean(&dist),
        p95_m: nearest_rank(&dist, 0.95),
        max_m: dist.last().copied().unwrap_or(0.0),
        along_mean_m: mean(&along),
        along_p95_m: nearest_rank(&along, 0.95),
        across_mean_m: mean(&across),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64) -> Vector2<f64> {
        Vector2::new(x, y)
    }

    #[test]
    fn along_and_across_are_split_and_far_trunks_unmatched() {
        let truth: Vec<Vector2<f64>> = (0..10).map(|k| v(1.2 * k as f64, 0.0)).collect();
        // Three trunks 0.1 m along and 0.02 m across off; one far from every tree.
        let map = [v(0.1, 0.02), v(1.3, -0.02), v(2.5, 0.02), v(3.0, 3.0)];
        let e = compare_trunks(&map, &truth, DEFAULT_TRUNK_GATE_M);
        assert_eq!((e.mapped, e.matched, e.unmatched), (4, 3, 1));
        assert!(
            (e.along_mean_m - 0.1).abs() < 1e-12 && (e.across_mean_m - 0.02).abs() < 1e-12,
            "{e:?}"
        );
        assert!((e.max_m - (0.1f64.powi(2) + 0.02f64.powi(2)).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn two_trunks_for_one_tree_pair_only_the_nearer() {
        let truth = [v(0.0, 0.0), v(1.2, 0.0)];
        let map = [v(0.05, 0.0), v(0.3, 0.0)];
        let e = compare_trunks(&map, &truth, DEFAULT_TRUNK_GATE_M);
        assert_eq!((e.matched, e.unmatched), (1, 1));
        assert!((e.mean_m - 0.05).abs() < 1e-12);
    }

    #[test]
    fn nothing_mapped_gives_zeros() {
        let e = compare_trunks(&[], &[v(0.0, 0.0)], DEFAULT_TRUNK_GATE_M);
        assert_eq!((e.mapped, e.matched, e.mean_m, e.max_m), (0, 0, 0.0, 0.0));
    }
}
