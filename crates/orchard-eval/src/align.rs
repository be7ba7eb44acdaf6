//! Trajectory alignment steps of evo 1.38.1 (`PosePath3D.align`, `align_origin`), applied to the
//! estimate before any metric.
//!
//! * `align` (`-a`): rigid Umeyama fit of the estimate positions onto the reference, every
//!   estimate pose is left-multiplied by `[R, t]`.
//! * `align` + `correct_scale` (`-as`): Sim(3) fit; translations are scaled by `c` first, then
//!   every pose is left-multiplied by `[R, t]` (rotations receive `R` only).
//! * `correct_scale` alone (`-s`): translations scaled by the `c` of the Sim(3) fit.
//! * `n_to_align`: the fit uses the first `n` poses (Python slice semantics), applied to all.
//! * `align_origin`: the estimate is left-multiplied by `G₀ · E₀⁻¹`; it runs after any scale
//!   correction and cannot be combined with `align`.

use crate::error::{EvalError, Result};
use crate::pose::{Pose, Trajectory};
use crate::umeyama::{umeyama, Similarity};

/// Which alignment to apply to the estimate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AlignOptions {
    /// Rigid (or, with `correct_scale`, similarity) Umeyama alignment.
    pub align: bool,
    /// Estimate and correct the scale.
    pub correct_scale: bool,
    /// Use only the first `n` poses for the fit (`None`: all; negative counts from the end).
    pub n_to_align: Option<i64>,
    /// Move the estimate's first pose onto the reference's first pose.
    pub align_origin: bool,
}

/// What was applied, for reporting.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Applied {
    /// Nothing.
    None,
    /// A Umeyama fit (scale is 1 when not corrected); for scale-only correction R and t were
    /// not applied.
    Umeyama(Similarity),
    /// The origin transformation.
    Origin(Pose),
}

/// Number of poses Python's `positions[:n]` keeps.
fn slice_len(n: i64, len: usize) -> usize {
    if n >= 0 {
        (n as usize).min(len)
    } else {
        len.saturating_sub(n.unsigned_abs() as usize)
    }
}

/// Aligns `estimate` onto `reference` in place (both already associated, equal lengths).
pub fn align(
    reference: &Trajectory,
    estimate: &mut Trajectory,
    opts: &AlignOptions,
) -> Result<Applied> {
    if opts.align && opts.align_origin {
        return Err(EvalError::InvalidOption(
            "--align and --align-origin can't be used simultaneously".into(),
        ));
    }
    let mut applied = Applied::None;
    if opts.align || opts.correct_scale {
        let (x, y) = (estimate.positions(), reference.positions());
        let sim = match opts.n_to_align {
            None | Some(-1) => umeyama(&x, &y, opts.correct_scale)?,
            Some(n) => {
                if x.len() != y.len() {
                    return Err(EvalError::LengthMismatch {
                        reference: y.len(),
                        estimate: x.len(),
                    });
                }
                let k = slice_len(n, x.len());
                umeyama(&x[..k], &y[..k], opts.correct_scale).map_err(|e| match e {
                    EvalError::Degenerate { .. } => EvalError::Degenerate {
                        detail: format!(" with the first {k} poses (--n-to-align {n})"),
                    },
                    e => e,
                })?
            }
        };
        if opts.correct_scale {
            estimate.scale(sim.c);
        }
        if opts.align {
            estimate.transform(&Pose { r: sim.r, t: sim.t });
        }
        applied = Applied::Umeyama(sim);
    }
    if opts.align_origin {
        let (Some(e0), Some(g0)) = (estimate.poses.first(), reference.poses.first()) else {
            return Err(EvalError::InvalidOption(
                "can't align an empty trajectory".into(),
            ));
        };
        let t = g0.compose(&e0.inverse());
        estimate.transform(&t);
        applied = Applied::Origin(t);
    }
    Ok(applied)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn traj(pts: &[[f64; 3]]) -> Trajectory {
        Trajectory {
            stamps: None,
            poses: pts
                .iter()
                .map(|p| Pose::from_quat_wxyz(*p, [1.0, 0.0, 0.0, 0.0]))
                .collect(),
        }
    }

    #[test]
    fn scale_only_and_origin() {
        let r = traj(&[
            [0.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [2.0, 2.0, 0.0],
            [0.0, 2.0, 1.0],
        ]);
        let mut e = traj(&[
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.5],
        ]);
        align(
            &r,
            &mut e,
            &AlignOptions {
                correct_scale: true,
                ..Default::default()
            },
        )
        .unwrap();
        assert!((e.poses[1].t.x - 2.0).abs() < 1e-12);
        let mut e2 = traj(&[[1.0, 1.0, 1.0], [2.0, 1.0, 1.0]]);
        align(
            &r,
            &mut e2,
            &AlignOptions {
                align_origin: true,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(e2.poses[0].t.norm() < 1e-15);
        let both = AlignOptions {
            align: true,
            align_origin: true,
            ..Default::default()
        };
        assert!(align(&r, &mut e2, &both).is_err());
    }

    #[test]
    fn python_slices() {
        assert_eq!(slice_len(100, 10), 10);
        assert_eq!(slice_len(-3, 10), 7);
        assert_eq!(slice_len(-30, 10), 0);
    }
}
