//! Timestamp association of two trajectories, as evo 1.38.1's `sync.associate_trajectories`
//! with the default `nearest_time` method.
//!
//! The trajectory with fewer poses (the estimate when both are equally long) drives the search:
//! each of its stamps, in order, is matched on its own to the nearest stamp of the longer one
//! within `max_diff`, so a long-side pose can be matched more than once. The time offset is added
//! to the estimate's stamps (subtracted from the reference's when the reference is the longer).
//! Sorted long-side stamps use the `searchsorted(side="right")` bracket with ties going to the
//! lower index; unsorted ones fall back to a linear `argmin`.

use crate::error::{EvalError, Result};
use crate::pose::Trajectory;

/// Indices of matched poses: `reference[i]` belongs with `estimate[i]`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Matches {
    /// Indices into the reference trajectory.
    pub reference: Vec<usize>,
    /// Indices into the estimate trajectory.
    pub estimate: Vec<usize>,
}

/// Matches stamps of `short` to stamps of `long + offset`; returns (short ids, long ids).
pub fn matching_time_indices(
    short: &[f64],
    long: &[f64],
    max_diff: f64,
    offset: f64,
) -> (Vec<usize>, Vec<usize>) {
    let s2: Vec<f64> = long.iter().map(|&t| t + offset).collect();
    let mut ids1 = Vec::new();
    let mut ids2 = Vec::new();
    if s2.is_empty() {
        return (ids1, ids2);
    }
    let sorted = s2.windows(2).all(|w| w[1] - w[0] >= 0.0);
    if !sorted {
        for (i, &t) in short.iter().enumerate() {
            // numpy argmin: first minimum, NaN wins.
            let mut best = 0;
            let mut best_d = (s2[0] - t).abs();
            for (j, &s) in s2.iter().enumerate().skip(1) {
                let d = (s - t).abs();
                if best_d.is_nan() {
                    break;
                }
                if d < best_d || d.is_nan() {
                    best = j;
                    best_d = d;
                }
            }
            if best_d <= max_diff {
                ids1.push(i);
                ids2.push(best);
            }
        }
        return (ids1, ids2);
    }
    let n = s2.len();
    let (first, last) = (s2[0], s2[n - 1]);
    // searchsorted(side="right") is a pure function of t; for non-decreasing short stamps it is
    // found by walking forward from the previous answer instead of a fresh binary search.
    let (mut prev_t, mut prev_k) = (f64::NEG_INFINITY, 0usize);
    for (i, &t) in short.iter().enumerate() {
        if t < first - max_diff || t > last + max_diff {
            continue;
        }
        // searchsorted right: first index with s2[k] > t.
        let mut k = if t >= prev_t {
            gallop(&s2, prev_k, t)
        } else {
            s2.partition_point(|&s| s <= t)
        };
        prev_t = t;
        prev_k = k;
        if k >= n {
            k = n - 1;
        }
        let ub = s2[k] - t;
        let lb = if k > 0 { t - s2[k - 1] } else { f64::INFINITY };
        let best = if ub <= max_diff && ub < lb {
            k
        } else if lb <= max_diff && lb <= ub {
            k - 1
        } else {
            continue;
        };
        ids1.push(i);
        ids2.push(best);
    }
    (ids1, ids2)
}

/// First index `k ≥ from` with `s[k] > t`, given that every `s[j] ≤ t` for `j < from`
/// (exponential search forward, then binary search).
fn gallop(s: &[f64], from: usize, t: f64) -> usize {
    let mut lo = from;
    let mut step = 1;
    let mut hi = from;
    while hi < s.len() && s[hi] <= t {
        lo = hi + 1;
        hi = from + step;
        step *= 2;
    }
    let hi = hi.min(s.len());
    lo + s[lo..hi].partition_point(|&x| x <= t)
}

/// Associates `reference` and `estimate` by timestamp (`offset` is added to the estimate's).
///
/// Both must have stamps. Zero matches is an error, as in evo.
pub fn associate(
    reference: &Trajectory,
    estimate: &Trajectory,
    max_diff: f64,
    offset: f64,
) -> Result<Matches> {
    let (Some(sr), Some(se)) = (&reference.stamps, &estimate.stamps) else {
        return Err(EvalError::InvalidOption(
            "timestamp association needs stamps on both trajectories".into(),
        ));
    };
    let second_longer = se.len() > sr.len();
    let m = if second_longer {
        let (short, long) = matching_time_indices(sr, se, max_diff, offset);
        Matches {
            reference: short,
            estimate: long,
        }
    } else {
        let (short, long) = matching_time_indices(se, sr, max_diff, -offset);
        Matches {
            reference: long,
            estimate: short,
        }
    };
    if m.reference.is_empty() {
        return Err(EvalError::NoMatches { max_diff, offset });
    }
    Ok(m)
}

/// Associates and reduces both trajectories to their matched poses, in place.
pub fn synchronize(
    reference: &mut Trajectory,
    estimate: &mut Trajectory,
    max_diff: f64,
    offset: f64,
) -> Result<Matches> {
    let m = associate(reference, estimate, max_diff, offset)?;
    reference.reduce_to_ids(&m.reference);
    estimate.reduce_to_ids(&m.estimate);
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_within_tolerance() {
        let (a, b) =
            matching_time_indices(&[0.0, 1.004, 2.5, 3.0], &[0.0, 1.0, 2.0, 3.0], 0.01, 0.0);
        assert_eq!(a, vec![0, 1, 3]);
        assert_eq!(b, vec![0, 1, 3]);
    }

    #[test]
    fn ties_go_to_lower_index() {
        let (_, b) = matching_time_indices(&[0.5], &[0.0, 1.0], 0.5, 0.0);
        assert_eq!(b, vec![0]);
    }

    #[test]
    fn duplicates_take_last_below() {
        let (_, b) = matching_time_indices(&[1.001], &[0.0, 1.0, 1.0, 2.0], 0.01, 0.0);
        assert_eq!(b, vec![2]);
        // exact hit on duplicates: searchsorted right lands after both, lb = 0 wins.
        let (_, b) = matching_time_indices(&[1.0], &[0.0, 1.0, 1.0, 2.0], 0.01, 0.0);
        assert_eq!(b, vec![2]);
    }

    #[test]
    fn gallop_equals_binary_search() {
        let s: Vec<f64> = (0..200).map(|i| (i / 3) as f64 * 0.5).collect();
        let mut from = 0;
        for k in 0..150 {
            let t = k as f64 * 0.37 - 1.0;
            let want = s.partition_point(|&x| x <= t);
            assert_eq!(gallop(&s, from, t), want, "{t}");
            from = want;
        }
    }

    #[test]
    fn unsorted_falls_back_to_argmin() {
        let (a, b) = matching_time_indices(&[1.0, 5.0], &[2.0, 1.0, 0.0], 0.01, 0.0);
        assert_eq!((a, b), (vec![0], vec![1]));
    }

    #[test]
    fn shorter_drives_and_offset_sign() {
        let r = Trajectory {
            stamps: Some(vec![0.0, 1.0, 2.0]),
            poses: vec![crate::Pose::identity(); 3],
        };
        let e = Trajectory {
            stamps: Some(vec![0.5, 1.5]),
            poses: vec![crate::Pose::identity(); 2],
        };
        let m = associate(&r, &e, 0.01, 0.5).unwrap();
        assert_eq!(m.reference, vec![1, 2]);
        assert_eq!(m.estimate, vec![0, 1]);
        assert!(matches!(
            associate(&r, &e, 0.01, 0.0),
            Err(EvalError::NoMatches { .. })
        ));
    }
}
