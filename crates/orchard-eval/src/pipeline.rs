//! The `evo_ape` / `evo_rpe` command pipelines: load, associate by time, align, evaluate,
//! summarise (evo 1.38.1 `cli/ape.py`, `cli/rpe.py`, `main_ape.py`, `main_rpe.py`).
//!
//! Trajectories with stamps (TUM, EuRoC) are associated with the reference as the first and the
//! estimate as the second trajectory; KITTI paths are compared pose by pose and must be equally
//! long. For `euroc` the reference is the EuRoC CSV and the estimate a TUM file, as in evo.

use std::path::Path;

use crate::align::{align, AlignOptions, Applied};
use crate::error::{EvalError, Result};
use crate::formats::{read_euroc, read_kitti, read_tum, Format};
use crate::pairs::PairOptions;
use crate::pose::Trajectory;
use crate::relation::PoseRelation;
use crate::stats::{compute, Stats};
use crate::sync::synchronize;
use crate::{ape, rpe};

/// Options shared by APE and RPE.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CommonOptions {
    /// Pose relation.
    pub relation: PoseRelation,
    /// Alignment of the estimate.
    pub align: AlignOptions,
    /// Maximum stamp difference for association, seconds (evo default 0.01).
    pub t_max_diff: f64,
    /// Offset added to the estimate's stamps, seconds.
    pub t_offset: f64,
}

impl Default for CommonOptions {
    fn default() -> Self {
        CommonOptions {
            relation: PoseRelation::TransPart,
            align: AlignOptions::default(),
            t_max_diff: 0.01,
            t_offset: 0.0,
        }
    }
}

/// RPE-specific options.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct RpeOptions {
    /// Pair selection.
    pub pairing: PairOptions,
    /// Select pairs on the reference instead of the estimate.
    pub pairs_from_reference: bool,
}

/// Everything a run produces: statistics, per-value errors and the trajectories they refer to.
#[derive(Clone, Debug)]
pub struct Evaluation {
    /// Summary statistics.
    pub stats: Stats,
    /// One error per pose (APE) or pair (RPE).
    pub errors: Vec<f64>,
    /// For RPE the pairs; for APE `(i, i)`.
    pub pairs: Vec<(usize, usize)>,
    /// Associated reference.
    pub reference: Trajectory,
    /// Associated and aligned estimate.
    pub estimate: Trajectory,
    /// Alignment that was applied.
    pub applied: Applied,
}

/// Loads a reference and an estimate in the given format.
pub fn load_pair(
    format: Format,
    reference: &Path,
    estimate: &Path,
) -> Result<(Trajectory, Trajectory)> {
    let read_ref = match format {
        Format::Tum => read_tum,
        Format::Kitti => read_kitti,
        Format::Euroc => read_euroc,
    };
    let read_est = if format == Format::Kitti {
        read_kitti
    } else {
        read_tum
    };
    // The two files are independent: parse them concurrently.
    let (r, e) = std::thread::scope(|s| {
        let h = s.spawn(|| read_est(estimate));
        let r = read_ref(reference);
        (r, h.join())
    });
    let e = e.map_err(|_| EvalError::InvalidOption("estimate reader thread panicked".into()))?;
    Ok((r?, e?))
}

/// Associates (when both have stamps) and aligns, in place.
pub fn prepare(
    reference: &mut Trajectory,
    estimate: &mut Trajectory,
    o: &CommonOptions,
) -> Result<Applied> {
    if reference.stamps.is_some() && estimate.stamps.is_some() {
        synchronize(reference, estimate, o.t_max_diff, o.t_offset)?;
    } else if reference.len() != estimate.len() {
        return Err(EvalError::LengthMismatch {
            reference: reference.len(),
            estimate: estimate.len(),
        });
    }
    align(reference, estimate, &o.align)
}

/// APE of in-memory trajectories (consumed; returned associated and aligned).
pub fn ape(
    mut reference: Trajectory,
    mut estimate: Trajectory,
    o: &CommonOptions,
) -> Result<Evaluation> {
    let applied = prepare(&mut reference, &mut estimate, o)?;
    let errors = ape::ape_errors(&reference, &estimate, o.relation)?;
    let stats = compute(&errors).ok_or(EvalError::Empty {
        path: "estimate".into(),
    })?;
    let pairs = (0..errors.len()).map(|i| (i, i)).collect();
    Ok(Evaluation {
        stats,
        errors,
        pairs,
        reference,
        estimate,
        applied,
    })
}

/// RPE of in-memory trajectories (consumed; returned associated and aligned).
pub fn rpe(
    mut reference: Trajectory,
    mut estimate: Trajectory,
    o: &CommonOptions,
    r: &RpeOptions,
) -> Result<Evaluation> {
    let applied = prepare(&mut reference, &mut estimate, o)?;
    let out = rpe::rpe_errors(
        &reference,
        &estimate,
        o.relation,
        &r.pairing,
        r.pairs_from_reference,
    )?;
    let stats = compute(&out.errors).ok_or(EvalError::NoPairs {
        delta: r.pairing.delta,
        unit: r.pairing.unit.name(),
    })?;
    Ok(Evaluation {
        stats,
        errors: out.errors,
        pairs: out.pairs,
        reference,
        estimate,
        applied,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::parse_tum;

    #[test]
    fn ape_of_shifted_copy_aligns_to_zero() {
        let mut text = String::new();
        let mut text2 = String::new();
        for i in 0..50 {
            let t = i as f64 * 0.1;
            let (x, y, z) = (t.cos(), t.sin(), 0.1 * t * t);
            text += &format!("{t} {x} {y} {z} 0 0 0 1\n");
            text2 += &format!("{} {} {} {} 0 0 0 1\n", t + 0.002, x + 1.0, y, z);
        }
        let r = parse_tum(Path::new("r"), &text).unwrap();
        let e = parse_tum(Path::new("e"), &text2).unwrap();
        let o = CommonOptions {
            align: AlignOptions {
                align: true,
                ..Default::default()
            },
            ..Default::default()
        };
        let ev = ape(r.clone(), e.clone(), &o).unwrap();
        assert_eq!(ev.stats.pairs, 50);
        assert!(ev.stats.max < 1e-9);
        let unaligned = ape(r.clone(), e.clone(), &CommonOptions::default()).unwrap();
        assert!((unaligned.stats.mean - 1.0).abs() < 1e-12);
        let rp = rpe(r, e, &CommonOptions::default(), &RpeOptions::default()).unwrap();
        assert_eq!(rp.stats.pairs, 49);
    }
}
