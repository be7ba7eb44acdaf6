//! Geometric verification of a loop hypothesis (RTAB-Map's visual transform check): the current
//! keyframe's ORB features matched to the candidate's by descriptor (Equation (1)'s ratio
//! test), the candidate's keypoints lifted to 3D with their depth, and the relative pose found
//! by PnP with RANSAC and robust refinement (Equation (2)). A hypothesis is kept only with
//! enough inliers.

use nalgebra::Vector2;
use orchard_core::Iso3;
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

use crate::camera::Pinhole;
use crate::matching::{nearest_two, passes_ratio_test};
use crate::odometry::KeyframeView;
use crate::pnp::{ransac, refine, Correspondence, RansacParams};

/// Settings of the check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerifyParams {
    /// Ratio τ of the descriptor test.
    pub ratio: f64,
    /// Largest Hamming distance of a match.
    pub max_hamming: u32,
    /// Fewest inliers for a loop (RTAB-Map's `Vis/MinInliers` is 20).
    pub min_inliers: usize,
    /// Depth error σ = k·z² (1/m).
    pub depth_sigma_per_m: f64,
    /// Pixel σ growth per pyramid level.
    pub level_scale: f64,
}

impl Default for VerifyParams {
    fn default() -> Self {
        VerifyParams {
            ratio: 0.8,
            max_hamming: 64,
            min_inliers: 25,
            depth_sigma_per_m: 0.005,
            level_scale: 1.2,
        }
    }
}

/// A verified loop: the current keyframe's camera in the candidate's camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerifiedLoop {
    /// Candidate camera ← current camera.
    pub t_candidate_current: Iso3,
    /// Inliers of the pose.
    pub inliers: usize,
    /// Descriptor matches tried.
    pub matches: usize,
}

/// Checks whether `current` sees what `candidate` saw, and from where.
pub fn verify(
    cam: &Pinhole,
    candidate: &KeyframeView<'_>,
    current: &KeyframeView<'_>,
    p: &VerifyParams,
) -> Option<VerifiedLoop> {
    // Candidate features with depth, as 3D points in the candidate's camera frame.
    let lifted: Vec<(usize, nalgebra::Vector3<f64>)> = candidate
        .features
        .keypoints
        .iter()
        .zip(candidate.depths)
        .enumerate()
        .filter_map(|(i, (k, d))| d.map(|z| (i, cam.backproject(k.x, k.y, z))))
        .collect();
    let mut lifted_at = vec![None; candidate.features.keypoints.len()];
    for (i, x) in &lifted {
        lifted_at[*i] = Some(*x);
    }
    let mut corr = Vec::new();
    let mut taken = vec![false; candidate.features.keypoints.len()];
    for (j, (k, dj)) in current
        .features
        .keypoints
        .iter()
        .zip(current.depths)
        .enumerate()
    {
        let d = &current.features.descriptors[j];
        let Some(n) = nearest_two(
            d,
            lifted
                .iter()
                .map(|(i, _)| (*i, &candidate.features.descriptors[*i])),
        ) else {
            continue;
        };
        if !passes_ratio_test(&n, p.ratio, p.max_hamming) || taken[n.index] {
            continue;
        }
        taken[n.index] = true;
        let Some(world) = lifted_at[n.index] else {
            continue;
        };
        let sigma = p.level_scale.powi(k.level as i32);
        corr.push(Correspondence {
            world,
            pixel: Vector2::new(k.x, k.y),
            info: 1.0 / (sigma * sigma),
            measured: dj.map(|z| cam.backproject(k.x, k.y, z)),
            depth_info: dj.map_or(0.0, |z| {
                let s = (p.depth_sigma_per_m * z * z).max(1e-3);
                1.0 / (s * s)
            }),
        });
    }
    let mut rng = Pcg64Mcg::seed_from_u64(0x1009);
    let ransac_params = RansacParams {
        min_inliers: p.min_inliers,
        ..RansacParams::default()
    };
    let est = ransac(cam, &corr, &ransac_params, &mut rng)?;
    let refined = refine(cam, &est.t_cw, &corr);
    (refined.inlier_count >= p.min_inliers).then(|| VerifiedLoop {
        t_candidate_current: refined.t_cw.inverse(),
        inliers: refined.inlier_count,
        matches: corr.len(),
    })
}
