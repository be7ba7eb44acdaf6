//! Pose relations: how an error pose `E` becomes one scalar (evo 1.38.1 `metrics.PoseRelation`).
//!
//! `full = ‖E − I₄‖_F`, `rot_part = ‖R_E − I₃‖_F`, `angle_* = |angle(R_E)|`, `trans_part = ‖t_E‖`
//! (for APE evo uses the plain position difference, which has the same norm).

use std::fmt;
use std::str::FromStr;

use nalgebra::Matrix3;

use crate::error::{EvalError, Result};
use crate::pose::{norm3, Pose};
use crate::rotation;

/// The quantity compared between estimate and reference.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PoseRelation {
    /// Whole SE(3) error matrix against the identity (dimensionless).
    Full,
    /// Translation error in metres.
    TransPart,
    /// Rotation matrix error against the identity (dimensionless).
    RotPart,
    /// Rotation angle in degrees.
    AngleDeg,
    /// Rotation angle in radians.
    AngleRad,
    /// Difference of point distances, metres (RPE: of the pair distances; APE: as `trans_part`).
    PointDistance,
    /// RPE only: point distance error relative to the reference distance, percent.
    PointDistanceErrorRatio,
}

impl PoseRelation {
    /// evo's command-line spelling.
    pub fn name(self) -> &'static str {
        match self {
            PoseRelation::Full => "full",
            PoseRelation::TransPart => "trans_part",
            PoseRelation::RotPart => "rot_part",
            PoseRelation::AngleDeg => "angle_deg",
            PoseRelation::AngleRad => "angle_rad",
            PoseRelation::PointDistance => "point_distance",
            PoseRelation::PointDistanceErrorRatio => "point_distance_error_ratio",
        }
    }

    /// Unit of the resulting errors, spelt as evo does.
    pub fn unit(self) -> &'static str {
        match self {
            PoseRelation::TransPart | PoseRelation::PointDistance => "m",
            PoseRelation::AngleDeg => "deg",
            PoseRelation::AngleRad => "rad",
            PoseRelation::PointDistanceErrorRatio => "%",
            PoseRelation::Full | PoseRelation::RotPart => "",
        }
    }

    /// Scalar error of an error pose `E`; `what` names the pose for an SO(3) failure.
    pub fn of_error_pose(self, e: &Pose, what: impl FnOnce() -> String) -> Result<f64> {
        Ok(match self {
            PoseRelation::TransPart
            | PoseRelation::PointDistance
            | PoseRelation::PointDistanceErrorRatio => norm3(&e.t),
            PoseRelation::RotPart => frob_minus_identity(&e.r, 0.0).sqrt(),
            PoseRelation::Full => frob_minus_identity(&e.r, e.t.norm_squared()).sqrt(),
            PoseRelation::AngleRad | PoseRelation::AngleDeg => {
                let a = rotation::angle(&e.r).ok_or_else(|| EvalError::NotSo3 { what: what() })?;
                if self == PoseRelation::AngleDeg {
                    rotation::rad2deg(a).abs()
                } else {
                    a.abs()
                }
            }
        })
    }
}

/// Sum of squares of `R − I` row by row; `extra` (translation squares) is added after each row's
/// translation entry, like a row-major 4x4 ravel.
fn frob_minus_identity(r: &Matrix3<f64>, extra: f64) -> f64 {
    let mut s = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            let d = r[(i, j)] - if i == j { 1.0 } else { 0.0 };
            s += d * d;
        }
    }
    s + extra
}

impl fmt::Display for PoseRelation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for PoseRelation {
    type Err = EvalError;

    fn from_str(s: &str) -> Result<Self> {
        Ok(match s {
            "full" => PoseRelation::Full,
            "trans_part" => PoseRelation::TransPart,
            "rot_part" => PoseRelation::RotPart,
            "angle_deg" => PoseRelation::AngleDeg,
            "angle_rad" => PoseRelation::AngleRad,
            "point_distance" => PoseRelation::PointDistance,
            "point_distance_error_ratio" => PoseRelation::PointDistanceErrorRatio,
            _ => {
                return Err(EvalError::InvalidOption(format!(
                    "unknown pose relation {s:?}"
                )))
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_error_is_zero() {
        let e = Pose::identity();
        for r in [
            PoseRelation::Full,
            PoseRelation::RotPart,
            PoseRelation::AngleDeg,
            PoseRelation::TransPart,
        ] {
            assert_eq!(r.of_error_pose(&e, String::new).unwrap(), 0.0);
        }
        assert_eq!(
            "angle_rad".parse::<PoseRelation>().unwrap(),
            PoseRelation::AngleRad
        );
        assert!("bogus".parse::<PoseRelation>().is_err());
    }

    #[test]
    fn full_combines_rotation_and_translation() {
        let mut e = Pose::identity();
        e.t.x = 3.0;
        e.r[(0, 0)] = 5.0;
        assert_eq!(
            PoseRelation::Full.of_error_pose(&e, String::new).unwrap(),
            5.0
        );
    }
}
