//! Relative pose error (Sturm et al. 2012, "A benchmark for the evaluation of RGB-D SLAM
//! systems", IROS; evo 1.38.1 `metrics.RPE`).
//!
//! For each selected pair `(i, j)`: `E = (Q_i⁻¹ Q_j)⁻¹ · (P_i⁻¹ P_j)` with `Q` the reference and
//! `P` the estimate, reduced by the pose relation (`trans_part` is `‖t_E‖`). `point_distance`
//! compares `‖q_i − q_j‖` with `‖p_i − p_j‖` instead, and `point_distance_error_ratio` divides
//! that by the reference distance (percent, pairs with zero reference distance dropped). Pairs are
//! chosen on the (aligned) estimate unless `pairs_from_reference`.

use crate::error::{EvalError, Result};
use crate::pairs::{select_pairs, PairOptions};
use crate::pose::{norm3, Trajectory};
use crate::relation::PoseRelation;

/// RPE values with the pairs they belong to.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RpeErrors {
    /// One value per kept pair.
    pub errors: Vec<f64>,
    /// The kept pairs `(i, j)`, indices into the associated trajectories.
    pub pairs: Vec<(usize, usize)>,
}

/// RPE of two associated, aligned trajectories of equal length.
pub fn rpe_errors(
    reference: &Trajectory,
    estimate: &Trajectory,
    relation: PoseRelation,
    pairing: &PairOptions,
    pairs_from_reference: bool,
) -> Result<RpeErrors> {
    if reference.len() != estimate.len() {
        return Err(EvalError::LengthMismatch {
            reference: reference.len(),
            estimate: estimate.len(),
        });
    }
    let base = if pairs_from_reference {
        reference
    } else {
        estimate
    };
    let pairs = select_pairs(&base.poses, pairing)?;
    let (q, p) = (&reference.poses, &estimate.poses);
    match relation {
        PoseRelation::PointDistance | PoseRelation::PointDistanceErrorRatio => {
            let mut out = RpeErrors::default();
            for &(i, j) in &pairs {
                let dr = norm3(&(q[i].t - q[j].t));
                let de = norm3(&(p[i].t - p[j].t));
                let err = (dr - de).abs();
                if relation == PoseRelation::PointDistance {
                    out.errors.push(err);
                } else if dr != 0.0 {
                    out.errors.push(err / dr * 100.0);
                } else {
                    continue;
                }
                out.pairs.push((i, j));
            }
            Ok(out)
        }
        _ => {
            let errors = pairs
                .iter()
                .map(|&(i, j)| {
                    let e = q[i].relative(&q[j]).relative(&p[i].relative(&p[j]));
                    relation.of_error_pose(&e, || format!("RPE error pose of pair ({i}, {j})"))
                })
                .collect::<Result<Vec<_>>>()?;
            Ok(RpeErrors { errors, pairs })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::Pose;

    #[test]
    fn constant_offset_has_no_relative_error() {
        let r = Trajectory {
            stamps: None,
            poses: (0..5)
                .map(|i| {
                    Pose::from_quat_wxyz([i as f64, 0.0, 0.0], [1.0, 0.0, 0.0, 0.1 * i as f64])
                })
                .collect(),
        };
        let mut e = r.clone();
        e.transform(&Pose::from_quat_wxyz([1.0, 2.0, 3.0], [0.5, 0.5, 0.5, 0.5]));
        let out = rpe_errors(
            &r,
            &e,
            PoseRelation::TransPart,
            &PairOptions::default(),
            false,
        )
        .unwrap();
        assert_eq!(out.pairs.len(), 4);
        assert!(out.errors.iter().all(|v| v.abs() < 1e-12));
        let mut s = r.clone();
        s.scale(2.0);
        let d = rpe_errors(
            &r,
            &s,
            PoseRelation::PointDistanceErrorRatio,
            &PairOptions::default(),
            false,
        )
        .unwrap();
        assert!(d.errors.iter().all(|v| (v - 100.0).abs() < 1e-9));
    }
}
