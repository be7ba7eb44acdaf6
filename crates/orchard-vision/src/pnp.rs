//! Camera pose from 3D-2D matches, the second paper's Equation (2): RANSAC over minimal sets,
//! then Levenberg–Marquardt on the robust reprojection error
//! Σᵢ ρ(‖uᵢ − π(R·Xᵢ + t)‖²_Σᵢ) with a Huber ρ, re-deciding inliers between rounds as
//! ORB-SLAM3's pose optimisation does (four rounds, χ² threshold 5.991 for 2 degrees of
//! freedom at 95 %, pixel σ = 1.2^level).
//!
//! An RGB-D camera measures each keypoint's depth, so a minimal set is three matches whose
//! map point and back-projected keypoint are aligned rigidly (Kabsch); each hypothesis is
//! scored by reprojection, as a P3P hypothesis would be.

use nalgebra::{Matrix3, Matrix6, Vector2, Vector3, Vector6};
use orchard_core::Iso3;
use rand::Rng;

use crate::camera::Pinhole;

pub use crate::residual::CHI2_2DOF;
use crate::residual::{huber, linearise, residual, Measurement};

/// One 3D-2D correspondence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence {
    /// The map point (world frame).
    pub world: Vector3<f64>,
    /// Where it is seen (pixels).
    pub pixel: Vector2<f64>,
    /// 1 / σ² of the pixel (σ = scale^level).
    pub info: f64,
    /// The keypoint back-projected with its measured depth (camera frame), if it has one.
    pub measured: Option<Vector3<f64>>,
    /// 1 / σ² of the measured depth.
    pub depth_info: f64,
}

impl Correspondence {
    fn measurement(&self) -> Measurement {
        Measurement {
            pixel: self.pixel,
            info: self.info,
            depth: self.measured.map(|p| (p.z, self.depth_info)),
        }
    }
}

/// RANSAC settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacParams {
    /// Most hypotheses tried.
    pub max_iterations: usize,
    /// Probability of drawing one all-inlier set that ends the search early.
    pub confidence: f64,
    /// Fewest inliers for a pose.
    pub min_inliers: usize,
}

impl Default for RansacParams {
    fn default() -> Self {
        RansacParams {
            max_iterations: 300,
            confidence: 0.99,
            min_inliers: 12,
        }
    }
}

/// A pose `T_cw` (world → camera) and which correspondences agree with it.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseEstimate {
    /// World → camera.
    pub t_cw: Iso3,
    /// Inlier flags, one per correspondence.
    pub inliers: Vec<bool>,
    /// Number of inliers.
    pub inlier_count: usize,
}

/// Rigid transform `T` minimising Σ‖b − T·a‖² (Kabsch / Horn).
pub fn kabsch(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Option<Iso3> {
    let n = a.len() as f64;
    if a.len() < 3 || a.len() != b.len() {
        return None;
    }
    let ca = a.iter().sum::<Vector3<f64>>() / n;
    let cb = b.iter().sum::<Vector3<f64>>() / n;
    let mut h = Matrix3::zeros();
    for (p, q) in a.iter().zip(b) {
        h += (q - cb) * (p - ca).transpose();
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let d = (u * vt).determinant().signum();
    let r = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt;
    let rot = nalgebra::UnitQuaternion::from_matrix(&r);
    let t = cb - rot * ca;
    Some(Iso3::from_parts(t.into(), rot))
}

/// Whitened squared reprojection error of `c` under `t_cw` (`None` behind the camera).
pub fn chi2(cam: &Pinhole, t_cw: &Iso3, c: &Correspondence) -> Option<f64> {
    let p = t_cw * nalgebra::Point3::from(c.world);
    cam.project(&p.coords)
        .map(|uv| (uv - c.pixel).norm_squared() * c.info)
}

fn classify(cam: &Pinhole, t_cw: &Iso3, corr: &[Correspondence]) -> (Vec<bool>, usize) {
    let flags: Vec<bool> = corr
        .iter()
        .map(|c| chi2(cam, t_cw, c).is_some_and(|e| e < CHI2_2DOF))
        .collect();
    let n = flags.iter().filter(|&&f| f).count();
    (flags, n)
}

/// RANSAC over minimal three-match sets (those with measured depth), scored by reprojection.
pub fn ransac(
    cam: &Pinhole,
    corr: &[Correspondence],
    params: &RansacParams,
    rng: &mut impl Rng,
) -> Option<PoseEstimate> {
    let with_depth: Vec<usize> = (0..corr.len())
        .filter(|&i| corr[i].measured.is_some())
        .collect();
    if with_depth.len() < 3 || corr.len() < params.min_inliers {
        return None;
    }
    let mut best: Option<PoseEstimate> = None;
    let mut needed = params.max_iterations;
    let mut it = 0;
    while it < needed.min(params.max_iterations) {
        it += 1;
        let i = with_depth[rng.random_range(0..with_depth.len())];
        let j = with_depth[rng.random_range(0..with_depth.len())];
        let k = with_depth[rng.random_range(0..with_depth.len())];
        if i == j || j == k || i == k {
            continue;
        }
        let a = [corr[i].world, corr[j].world, corr[k].world];
        let b = [
            corr[i].measured.unwrap_or_default(),
            corr[j].measured.unwrap_or_default(),
            corr[k].measured.unwrap_or_default(),
        ];
        // Degenerate (nearly collinear) sets give no pose.
        if (b[1] - b[0]).cross(&(b[2] - b[0])).norm() < 1e-4 {
            continue;
        }
        let Some(t_cw) = kabsch(&a, &b) else { continue };
        let (inliers, n) = classify(cam, &t_cw, corr);
        if best.as_ref().is_none_or(|b| n > b.inlier_count) {
            let w = n as f64 / corr.len() as f64;
            let p_good = w.powi(3).clamp(1e-9, 1.0 - 1e-12);
            needed = ((1.0 - params.confidence).ln() / (1.0 - p_good).ln()).ceil() as usize;
            best = Some(PoseEstimate {
                t_cw,
                inliers,
                inlier_count: n,
            });
        }
    }
    best.filter(|b| b.inlier_count >= params.min_inliers)
}

/// Equation (2): Gauss–Newton with Levenberg–Marquardt damping on the Huber-weighted
/// reprojection (and depth) error of the inliers, from `t_cw`, in four rounds that re-decide
/// inliers by the χ² of each measurement.
pub fn refine(cam: &Pinhole, t_cw: &Iso3, corr: &[Correspondence]) -> PoseEstimate {
    let meas: Vec<Measurement> = corr.iter().map(Correspondence::measurement).collect();
    let decide = |t: &Iso3| -> Vec<bool> {
        corr.iter()
            .zip(&meas)
            .map(|(c, m)| {
                residual(cam, t, &c.world, m).is_some_and(|r| r.norm_squared() < m.chi2_threshold())
            })
            .collect()
    };
    let cost = |t: &Iso3, inliers: &[bool]| -> f64 {
        corr.iter()
            .zip(&meas)
            .zip(inliers)
            .filter(|(_, &f)| f)
            .map(|((c, m), _)| match residual(cam, t, &c.world, m) {
                Some(r) => huber(r.norm_squared(), m.chi2_threshold()).0,
                None => 4.0 * m.chi2_threshold(),
            })
            .sum()
    };
    let mut t = *t_cw;
    let mut inliers = decide(&t);
    for _round in 0..4 {
        let mut lambda = 1e-3;
        let mut before = cost(&t, &inliers);
        for _ in 0..10 {
            let mut h = Matrix6::zeros();
            let mut g = Vector6::zeros();
            for ((c, m), _) in corr.iter().zip(&meas).zip(&inliers).filter(|(_, &f)| f) {
                let Some(l) = linearise(cam, &t, &c.world, m) else {
                    continue;
                };
                let (_, w) = huber(l.r.norm_squared(), m.chi2_threshold());
                h += l.j_pose.transpose() * l.j_pose * w;
                g += l.j_pose.transpose() * l.r * w;
            }
            let mut damped = h;
            for d in 0..6 {
                damped[(d, d)] += lambda * h[(d, d)].max(1e-9);
            }
            let Some(step) = damped.cholesky().map(|c| c.solve(&(-g))) else {
                break;
            };
            let candidate = orchard_core::se3::exp(&step) * t;
            let after = cost(&candidate, &inliers);
            if after < before {
                t = candidate;
                before = after;
                lambda = (lambda * 0.3).max(1e-7);
                if step.norm() < 1e-7 {
                    break;
                }
            } else {
                lambda *= 10.0;
            }
        }
        inliers = decide(&t);
    }
    let n = inliers.iter().filter(|&&f| f).count();
    PoseEstimate {
        t_cw: t,
        inliers,
        inlier_count: n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_pcg::Pcg64Mcg;

    fn cam() -> Pinhole {
        crate::camera::test_camera()
    }

    fn scene(truth: &Iso3, outliers: usize, rng: &mut Pcg64Mcg) -> Vec<Correspondence> {
        let c = cam();
        let mut out = Vec::new();
        while out.len() < 200 {
            let pc = Vector3::new(
                rng.random_range(-3.0..3.0),
                rng.random_range(-1.5..1.5),
                rng.random_range(1.0..8.0),
            );
            let Some(uv) = c.project(&pc) else { continue };
            if !c.contains(&uv) {
                continue;
            }
            let world = (truth.inverse() * nalgebra::Point3::from(pc)).coords;
            let noise = Vector2::new(rng.random_range(-0.7..0.7), rng.random_range(-0.7..0.7));
            out.push(Correspondence {
                world,
                pixel: uv + noise,
                info: 1.0,
                measured: Some(pc * (1.0 + rng.random_range(-0.01..0.01))),
                depth_info: 1.0 / (0.01 * pc.z).powi(2),
            });
        }
        for c in out.iter_mut().take(outliers) {
            c.pixel = Vector2::new(rng.random_range(0.0..424.0), rng.random_range(0.0..240.0));
            c.measured = Some(Vector3::new(
                rng.random_range(-3.0..3.0),
                0.0,
                rng.random_range(1.0..8.0),
            ));
        }
        out
    }

    #[test]
    fn ransac_and_refinement_recover_the_pose_through_40_percent_outliers() {
        let mut rng = Pcg64Mcg::seed_from_u64(4);
        let truth = Iso3::new(Vector3::new(0.3, -0.1, 1.2), Vector3::new(0.05, -0.3, 0.02));
        let corr = scene(&truth, 80, &mut rng);
        let est = ransac(&cam(), &corr, &RansacParams::default(), &mut rng).unwrap();
        let refined = refine(&cam(), &est.t_cw, &corr);
        let err = truth.inverse() * refined.t_cw;
        assert!(
            err.translation.vector.norm() < 0.01,
            "{}",
            err.translation.vector.norm()
        );
        assert!(err.rotation.angle() < 0.002);
        // The outliers are told apart.
        assert!(refined.inliers[..80].iter().filter(|&&f| f).count() <= 2);
        assert!(refined.inliers[80..].iter().filter(|&&f| f).count() >= 115);
    }

    #[test]
    fn kabsch_recovers_a_rigid_motion() {
        let t = Iso3::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.3, 0.2, -0.4));
        let a = [
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(1.0, 0.0, 2.0),
            Vector3::new(0.0, 1.0, 3.0),
            Vector3::new(1.0, 1.0, 0.0),
        ];
        let b: Vec<_> = a
            .iter()
            .map(|p| (t * nalgebra::Point3::from(*p)).coords)
            .collect();
        let k = kabsch(&a, &b).unwrap();
        assert!((k.to_homogeneous() - t.to_homogeneous()).norm() < 1e-9);
    }

    #[test]
    fn too_few_matches_give_no_pose() {
        let mut rng = Pcg64Mcg::seed_from_u64(1);
        let corr = scene(&Iso3::identity(), 0, &mut rng);
        assert!(ransac(&cam(), &corr[..5], &RansacParams::default(), &mut rng).is_none());
    }
}
