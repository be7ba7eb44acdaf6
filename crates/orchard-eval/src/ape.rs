//! Absolute pose error (evo 1.38.1 `metrics.APE`, after Kümmerle et al. 2009): for each
//! associated pose `E_i = P_est,i⁻¹ · P_ref,i`, reduced to a scalar by the pose relation; for
//! `trans_part` (and `point_distance`) simply `‖p_est,i − p_ref,i‖`.

use crate::error::{EvalError, Result};
use crate::pose::{norm3, Trajectory};
use crate::relation::PoseRelation;

/// Per-pose APE values of two associated, aligned trajectories of equal length.
pub fn ape_errors(
    reference: &Trajectory,
    estimate: &Trajectory,
    relation: PoseRelation,
) -> Result<Vec<f64>> {
    if reference.len() != estimate.len() {
        return Err(EvalError::LengthMismatch {
            reference: reference.len(),
            estimate: estimate.len(),
        });
    }
    if relation == PoseRelation::PointDistanceErrorRatio {
        return Err(EvalError::InvalidOption(
            "point_distance_error_ratio is only defined for RPE".into(),
        ));
    }
    let pairs = reference.poses.iter().zip(&estimate.poses);
    match relation {
        PoseRelation::TransPart | PoseRelation::PointDistance => {
            Ok(pairs.map(|(r, e)| norm3(&(e.t - r.t))).collect())
        }
        _ => pairs
            .enumerate()
            .map(|(i, (r, e))| {
                relation.of_error_pose(&e.relative(r), || format!("APE error pose {i}"))
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::Pose;

    #[test]
    fn translation_and_angle() {
        let r = Trajectory {
            stamps: None,
            poses: vec![Pose::identity(); 2],
        };
        let mut e = r.clone();
        e.poses[1] = Pose::from_quat_wxyz([3.0, 4.0, 0.0], [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(
            ape_errors(&r, &e, PoseRelation::TransPart).unwrap(),
            vec![0.0, 5.0]
        );
        let a = ape_errors(&r, &e, PoseRelation::AngleDeg).unwrap();
        assert!((a[1] - 180.0).abs() < 1e-12);
        assert!(ape_errors(&r, &Trajectory::default(), PoseRelation::Full).is_err());
    }
}
