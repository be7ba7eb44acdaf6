//! Pose-pair selection for the relative pose error, as evo 1.38.1's `filters` module does it.
//!
//! * frames: consecutive ids `0, d, 2d, …` paired in sequence, or with `all_pairs` `(i, i + d)`
//!   for every `i`;
//! * metres: consecutive walks the path accumulating step lengths and takes an index when the
//!   sum reaches `delta` (then resets); `all_pairs` pairs each `i` with the `j > i` whose
//!   accumulated distance from `i` is closest to `delta` (first on ties), if within
//!   `delta · tol`;
//! * degrees / radians: consecutive accumulates the per-step rotation angles the same way;
//!   `all_pairs` takes every `j > i` whose direct rotation angle to `i` lies in
//!   `delta ± delta · tol` (quaternions as SciPy composes them).

use std::fmt;
use std::str::FromStr;

use crate::error::{EvalError, Result};
use crate::pose::Pose;
use crate::rotation::{self, deg2rad};

/// Unit of the RPE delta.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DeltaUnit {
    /// Poses (`f`).
    Frames,
    /// Metres of travelled path (`m`).
    Meters,
    /// Degrees of rotation (`d`).
    Degrees,
    /// Radians of rotation (`r`).
    Radians,
}

impl DeltaUnit {
    /// evo's unit name as shown in messages.
    pub fn name(self) -> &'static str {
        match self {
            DeltaUnit::Frames => "frames",
            DeltaUnit::Meters => "m",
            DeltaUnit::Degrees => "deg",
            DeltaUnit::Radians => "rad",
        }
    }
}

impl fmt::Display for DeltaUnit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for DeltaUnit {
    type Err = EvalError;

    fn from_str(s: &str) -> Result<Self> {
        Ok(match s {
            "f" => DeltaUnit::Frames,
            "m" => DeltaUnit::Meters,
            "d" => DeltaUnit::Degrees,
            "r" => DeltaUnit::Radians,
            _ => {
                return Err(EvalError::InvalidOption(format!(
                    "unknown delta unit {s:?} (expected f, m, d or r)"
                )))
            }
        })
    }
}

/// How pairs are chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairOptions {
    /// The delta between the two poses of a pair.
    pub delta: f64,
    /// Its unit.
    pub unit: DeltaUnit,
    /// Relative tolerance for `all_pairs` in metres / angles (evo default 0.1).
    pub rel_tol: f64,
    /// All pairs instead of consecutive ones.
    pub all_pairs: bool,
}

impl Default for PairOptions {
    fn default() -> Self {
        PairOptions {
            delta: 1.0,
            unit: DeltaUnit::Frames,
            rel_tol: 0.1,
            all_pairs: false,
        }
    }
}

/// Selects index pairs `(i, j)` on `poses`. No pairs is an error, as in evo.
pub fn select_pairs(poses: &[Pose], o: &PairOptions) -> Result<Vec<(usize, usize)>> {
    if o.delta < 0.0 || o.delta.is_nan() {
        return Err(EvalError::InvalidOption(
            "delta must be a positive number".into(),
        ));
    }
    let pairs = match o.unit {
        DeltaUnit::Frames => {
            if o.delta.fract() != 0.0 {
                return Err(EvalError::InvalidOption(format!(
                    "delta must be integer for delta unit frames, got {}",
                    o.delta
                )));
            }
            if o.delta == 0.0 && !o.all_pairs {
                // evo's np.arange(0, n, 0) fails; with all pairs it pairs every pose with itself.
                return Err(EvalError::InvalidOption(
                    "delta must be at least 1 frame for consecutive pairs".into(),
                ));
            }
            by_index(poses.len(), o.delta as usize, o.all_pairs)
        }
        DeltaUnit::Meters => by_path(poses, o.delta, o.delta * o.rel_tol, o.all_pairs),
        DeltaUnit::Degrees | DeltaUnit::Radians => {
            let deg = o.unit == DeltaUnit::Degrees;
            by_angle(poses, o.delta, o.delta * o.rel_tol, deg, o.all_pairs)?
        }
    };
    if pairs.is_empty() {
        return Err(EvalError::NoPairs {
            delta: o.delta,
            unit: o.unit.name(),
        });
    }
    Ok(pairs)
}

fn by_index(n: usize, d: usize, all: bool) -> Vec<(usize, usize)> {
    if all {
        (0..n.saturating_sub(d)).map(|i| (i, i + d)).collect()
    } else {
        let ids: Vec<usize> = (0..n).step_by(d).collect();
        ids.windows(2).map(|w| (w[0], w[1])).collect()
    }
}

fn step(a: &Pose, b: &Pose) -> f64 {
    crate::pose::norm3(&(b.t - a.t))
}

fn by_path(poses: &[Pose], delta: f64, tol: f64, all: bool) -> Vec<(usize, usize)> {
    let mut pairs = Vec::new();
    if poses.is_empty() {
        return pairs;
    }
    if all {
        // accumulated_distances: norm(x[:-1] - x[1:]) then cumsum, with a leading 0.
        let mut d = Vec::with_capacity(poses.len());
        d.push(0.0);
        let mut acc = 0.0;
        for w in poses.windows(2) {
            acc += crate::pose::norm3(&(w[0].t - w[1].t));
            d.push(acc);
        }
        for i in 0..d.len() - 1 {
            let di = d[i];
            let h = |j: usize| (d[j] - di) - delta;
            // h is non-decreasing in j: first j with h(j) >= 0.
            let tail = &d[i + 1..];
            let k = i + 1 + tail.partition_point(|&dj| (dj - di) - delta < 0.0);
            let cand = if k == d.len() {
                // every h < 0: the last value is the closest; take its first occurrence.
                first_with_at_least(&d, i + 1, di, delta, h(d.len() - 1))
            } else if k > i + 1 && h(k - 1).abs() <= h(k).abs() {
                first_with_at_least(&d, i + 1, di, delta, h(k - 1))
            } else {
                k
            };
            if h(cand).abs() > tol {
                continue;
            }
            pairs.push((i, cand));
        }
    } else {
        let mut ids = vec![0];
        let mut path = 0.0;
        for i in 1..poses.len() {
            path += step(&poses[i - 1], &poses[i]);
            if path >= delta {
                ids.push(i);
                path = 0.0;
            }
        }
        pairs = ids.windows(2).map(|w| (w[0], w[1])).collect();
    }
    pairs
}

/// First index `j ≥ from` with `(d[j] − di) − delta ≥ target`.
fn first_with_at_least(d: &[f64], from: usize, di: f64, delta: f64, target: f64) -> usize {
    from + d[from..].partition_point(|&dj| (dj - di) - delta < target)
}

fn by_angle(
    poses: &[Pose],
    delta: f64,
    tol: f64,
    degrees: bool,
    all: bool,
) -> Result<Vec<(usize, usize)>> {
    let upper = if degrees { 180.0 } else { std::f64::consts::PI };
    if !(0.0..=upper).contains(&delta) {
        return Err(EvalError::InvalidOption(format!(
            "delta angle must be within [0, {upper}] ({})",
            if degrees { "deg" } else { "rad" }
        )));
    }
    let (delta, tol) = if degrees {
        (deg2rad(delta), deg2rad(tol))
    } else {
        (delta, tol)
    };
    let mut pairs = Vec::new();
    if all {
        let (lo, hi) = (delta - tol, delta + tol);
        let mut quats = Vec::with_capacity(poses.len());
        for (i, p) in poses.iter().enumerate() {
            // SciPy's from_matrix rejects non-positive determinants.
            let det = p.r.determinant();
            if det <= 0.0 || det.is_nan() {
                return Err(EvalError::NotSo3 {
                    what: format!("rotation of pose {i} (non-positive determinant)"),
                });
            }
            quats.push(rotation::quat_from_matrix(&p.r));
        }
        for i in 0..quats.len().saturating_sub(1) {
            for j in i + 1..quats.len() {
                let a = rotation::rotvec_norm(&rotation::relative_quat(&quats[i], &quats[j]));
                if lo <= a && a <= hi {
                    pairs.push((i, j));
                }
            }
        }
    } else {
        let mut acc = 0.0;
        let mut start = 0;
        for i in 0..poses.len().saturating_sub(1) {
            let rel = poses[i].r.transpose() * poses[i + 1].r;
            let a = rotation::angle(&rel).ok_or_else(|| EvalError::NotSo3 {
                what: format!("relative rotation of poses {i} and {}", i + 1),
            })?;
            acc += a;
            if acc >= delta {
                pairs.push((start, i + 1));
                acc = 0.0;
                start = i + 1;
            }
        }
    }
    Ok(pairs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Vector3};

    fn line(xs: &[f64]) -> Vec<Pose> {
        xs.iter()
            .map(|&x| Pose::from_quat_wxyz([x, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]))
            .collect()
    }

    #[test]
    fn frames() {
        let p = line(&[0.0; 7]);
        let o = PairOptions {
            delta: 3.0,
            ..Default::default()
        };
        assert_eq!(select_pairs(&p, &o).unwrap(), vec![(0, 3), (3, 6)]);
        let o = PairOptions {
            delta: 5.0,
            all_pairs: true,
            ..Default::default()
        };
        assert_eq!(select_pairs(&p, &o).unwrap(), vec![(0, 5), (1, 6)]);
        let o = PairOptions {
            delta: 1.5,
            ..Default::default()
        };
        assert!(select_pairs(&p, &o).is_err());
        let o = PairOptions {
            delta: 10.0,
            ..Default::default()
        };
        assert!(matches!(
            select_pairs(&p, &o),
            Err(EvalError::NoPairs { .. })
        ));
        let o = PairOptions {
            delta: 0.0,
            ..Default::default()
        };
        assert!(select_pairs(&p, &o).is_err());
        let o = PairOptions {
            delta: 0.0,
            all_pairs: true,
            ..Default::default()
        };
        assert_eq!(select_pairs(&p, &o).unwrap().len(), 7);
    }

    #[test]
    fn metres_consecutive_and_all() {
        let p = line(&[0.0, 0.4, 0.8, 1.2, 1.6, 2.0, 2.4]);
        let o = PairOptions {
            delta: 1.0,
            unit: DeltaUnit::Meters,
            ..Default::default()
        };
        assert_eq!(select_pairs(&p, &o).unwrap(), vec![(0, 3), (3, 6)]);
        let o = PairOptions {
            all_pairs: true,
            ..o
        };
        // 0.8 and 1.2 are equally far from 1.0: the first (lower) wins, and both miss tol 0.1.
        assert!(select_pairs(&p, &o).is_err());
        let o = PairOptions { delta: 0.8, ..o };
        assert_eq!(
            select_pairs(&p, &o).unwrap(),
            vec![(0, 2), (1, 3), (2, 4), (3, 5), (4, 6)]
        );
    }

    #[test]
    fn metres_all_pairs_ties_and_plateaus() {
        // Standing still: several j share the same distance, the first must win.
        let p = line(&[0.0, 1.0, 1.0, 1.0, 2.0]);
        let o = PairOptions {
            delta: 1.0,
            unit: DeltaUnit::Meters,
            all_pairs: true,
            rel_tol: 0.1,
        };
        assert_eq!(
            select_pairs(&p, &o).unwrap(),
            vec![(0, 1), (1, 4), (2, 4), (3, 4)]
        );
    }

    #[test]
    fn angles() {
        let p: Vec<Pose> = (0..7)
            .map(|i| Pose {
                r: *Rotation3::from_axis_angle(&Vector3::z_axis(), 0.1 * i as f64).matrix(),
                t: Vector3::zeros(),
            })
            .collect();
        let o = PairOptions {
            delta: 0.25,
            unit: DeltaUnit::Radians,
            ..Default::default()
        };
        assert_eq!(select_pairs(&p, &o).unwrap(), vec![(0, 3), (3, 6)]);
        let o = PairOptions {
            delta: 0.3,
            unit: DeltaUnit::Radians,
            all_pairs: true,
            rel_tol: 0.01,
        };
        assert_eq!(
            select_pairs(&p, &o).unwrap(),
            vec![(0, 3), (1, 4), (2, 5), (3, 6)]
        );
        let o = PairOptions {
            delta: 200.0,
            unit: DeltaUnit::Degrees,
            ..Default::default()
        };
        assert!(select_pairs(&p, &o).is_err());
    }
}
