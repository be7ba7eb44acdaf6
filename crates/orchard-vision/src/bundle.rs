//! Local bundle adjustment, the second paper's Equation (3): keyframe poses (R_j, t_j) and map
//! points X_i of a window minimise Σ_ij ρ(‖u_ij − π(R_j·X_i + t_j)‖²_Σ) with a Huber ρ
//! (δ² the 95 % χ² of the measurement), each term with the keypoint's measured depth where it
//! has one ([`crate::residual`]), by Levenberg–Marquardt on the Schur complement: each point's 3 × 3 block is
//! eliminated, the reduced camera system (6 unknowns per free keyframe) is solved densely, and
//! the points are back-substituted. Fixed keyframes hold the gauge, as ORB-SLAM3 fixes the
//! oldest keyframes of its local window.

use nalgebra::{DMatrix, DVector, Matrix3, Matrix6, Vector3, Vector6};
use orchard_core::Iso3;

use crate::camera::Pinhole;
use crate::residual::{huber, linearise, residual, Measurement};

/// One observation of point `point` by keyframe `pose`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Index into [`Problem::poses`].
    pub pose: usize,
    /// Index into [`Problem::points`].
    pub point: usize,
    /// What was measured.
    pub m: Measurement,
}

/// A bundle-adjustment problem.
#[derive(Debug, Clone, Default)]
pub struct Problem {
    /// Keyframe poses, world → camera.
    pub poses: Vec<Iso3>,
    /// Whether each pose is held fixed.
    pub fixed: Vec<bool>,
    /// Points, world frame.
    pub points: Vec<Vector3<f64>>,
    /// Observations.
    pub observations: Vec<Observation>,
}

/// What an adjustment did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Report {
    /// Robust cost before.
    pub initial_cost: f64,
    /// Robust cost after.
    pub final_cost: f64,
    /// Iterations run.
    pub iterations: usize,
}

fn cost(p: &Problem, cam: &Pinhole) -> f64 {
    p.observations
        .iter()
        .map(
            |o| match residual(cam, &p.poses[o.pose], &p.points[o.point], &o.m) {
                Some(r) => huber(r.norm_squared(), o.m.chi2_threshold()).0,
                None => o.m.chi2_threshold() * 4.0,
            },
        )
        .sum()
}

/// Runs up to `iterations` Levenberg–Marquardt steps on `p` in place.
pub fn adjust(p: &mut Problem, cam: &Pinhole, iterations: usize) -> Report {
    let initial_cost = cost(p, cam);
    let mut current = initial_cost;
    // Free poses get consecutive blocks of the reduced system.
    let mut slot = vec![usize::MAX; p.poses.len()];
    let mut n_free = 0;
    for (i, &f) in p.fixed.iter().enumerate() {
        if !f {
            slot[i] = n_free;
            n_free += 1;
        }
    }
    let mut lambda = 1e-3;
    let mut done = 0;
    for _ in 0..iterations {
        done += 1;
        // Per point: H_ll, b_l, and its W blocks (pose slot → 6 × 3).
        let np = p.points.len();
        let mut hll = vec![Matrix3::<f64>::zeros(); np];
        let mut bl = vec![Vector3::<f64>::zeros(); np];
        // Per point, its (pose slot, W block) pairs in the order first seen: a fixed order keeps
        // the sums, and so the result, the same from run to run.
        let mut w_blocks: Vec<Vec<(usize, nalgebra::Matrix6x3<f64>)>> = vec![Vec::new(); np];
        let mut hpp = DMatrix::<f64>::zeros(6 * n_free, 6 * n_free);
        let mut bp = DVector::<f64>::zeros(6 * n_free);
        for o in &p.observations {
            let Some(l) = linearise(cam, &p.poses[o.pose], &p.points[o.point], &o.m) else {
                continue;
            };
            let (_, w) = huber(l.r.norm_squared(), o.m.chi2_threshold());
            hll[o.point] += l.j_point.transpose() * l.j_point * w;
            bl[o.point] += l.j_point.transpose() * l.r * w;
            let s = slot[o.pose];
            if s != usize::MAX {
                let hp: Matrix6<f64> = l.j_pose.transpose() * l.j_pose * w;
                let mut view = hpp.fixed_view_mut::<6, 6>(6 * s, 6 * s);
                view += hp;
                let g: Vector6<f64> = l.j_pose.transpose() * l.r * w;
                let mut bv = bp.fixed_rows_mut::<6>(6 * s);
                bv += g;
                let wb = l.j_pose.transpose() * l.j_point * w;
                let blocks = &mut w_blocks[o.point];
                match blocks.iter_mut().find(|(slot, _)| *slot == s) {
                    Some((_, b)) => *b += wb,
                    None => blocks.push((s, wb)),
                }
            }
        }
        // Damping, then the Schur complement S = Hpp − W Hll⁻¹ Wᵀ, g = bp − W Hll⁻¹ bl.
        let mut hll_inv = Vec::with_capacity(np);
        for h in &hll {
            let mut d = *h;
            for k in 0..3 {
                d[(k, k)] += lambda * h[(k, k)].max(1e-9) + 1e-9;
            }
            hll_inv.push(d.try_inverse().unwrap_or_else(Matrix3::zeros));
        }
        let mut s = hpp.clone();
        for k in 0..6 * n_free {
            s[(k, k)] += lambda * hpp[(k, k)].max(1e-9);
        }
        let mut g = bp.clone();
        for l in 0..np {
            let inv = &hll_inv[l];
            for (a, wa) in &w_blocks[l] {
                let a = *a;
                let wa_inv = wa * inv;
                let ga = wa_inv * bl[l];
                let mut gv = g.fixed_rows_mut::<6>(6 * a);
                gv -= ga;
                for (b, wb) in &w_blocks[l] {
                    let b = *b;
                    let block = wa_inv * wb.transpose();
                    let mut sv = s.fixed_view_mut::<6, 6>(6 * a, 6 * b);
                    sv -= block;
                }
            }
        }
        let dp = if n_free > 0 {
            match s.cholesky() {
                Some(c) => c.solve(&(-&g)),
                None => {
                    lambda *= 10.0;
                    continue;
                }
            }
        } else {
            DVector::zeros(0)
        };
        // Back-substitution: δl = −Hll⁻¹ (bl + Σ Wᵀ δp).
        let mut candidate = p.clone();
        for (i, pose) in candidate.poses.iter_mut().enumerate() {
            if slot[i] != usize::MAX {
                let d: Vector6<f64> = dp.fixed_rows::<6>(6 * slot[i]).into_owned();
                *pose = orchard_core::se3::exp(&d) * *pose;
            }
        }
        for l in 0..np {
            let mut rhs = bl[l];
            for (a, wa) in &w_blocks[l] {
                let a = *a;
                let d: Vector6<f64> = dp.fixed_rows::<6>(6 * a).into_owned();
                rhs += wa.transpose() * d;
            }
            candidate.points[l] -= hll_inv[l] * rhs;
        }
        let new_cost = cost(&candidate, cam);
        if new_cost < current {
            let gain = (current - new_cost) / current.max(1e-12);
            *p = candidate;
            current = new_cost;
            lambda = (lambda * 0.3).max(1e-8);
            if gain < 1e-6 {
                break;
            }
        } else {
            lambda *= 10.0;
            if lambda > 1e8 {
                break;
            }
        }
    }
    Report {
        initial_cost,
        final_cost: current,
        iterations: done,
    }
}

/// Whitened squared error of observation `o`, `None` behind the camera.
pub fn observation_chi2(p: &Problem, cam: &Pinhole, o: &Observation) -> Option<f64> {
    residual(cam, &p.poses[o.pose], &p.points[o.point], &o.m).map(|r| r.norm_squared())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector2};
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64Mcg;

    #[test]
    fn adjustment_pulls_perturbed_poses_and_points_back_to_the_truth() {
        let cam = crate::camera::test_camera();
        let mut rng = Pcg64Mcg::seed_from_u64(7);
        // Five keyframes moving sideways and forward (forward motion alone leaves the points
        // near the focus of expansion without parallax), looking at 300 points.
        let truth_poses: Vec<Iso3> = (0..5)
            .map(|k| {
                Iso3::new(
                    Vector3::new(-0.3 * k as f64, 0.0, -0.1 * k as f64),
                    Vector3::new(0.0, 0.01 * k as f64, 0.0),
                )
            })
            .collect();
        let truth_points: Vec<Vector3<f64>> = (0..300)
            .map(|_| {
                Vector3::new(
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(3.0..9.0),
                )
            })
            .collect();
        let mut p = Problem {
            poses: truth_poses.clone(),
            fixed: vec![true, true, false, false, false],
            points: truth_points.clone(),
            observations: Vec::new(),
        };
        for (j, pose) in truth_poses.iter().enumerate() {
            for (i, x) in truth_points.iter().enumerate() {
                let pc = (pose * Point3::from(*x)).coords;
                if let Some(uv) = cam.project(&pc).filter(|uv| cam.contains(uv)) {
                    let noise =
                        Vector2::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5));
                    let m = Measurement {
                        pixel: uv + noise,
                        info: 1.0,
                        depth: None,
                    };
                    p.observations.push(Observation {
                        pose: j,
                        point: i,
                        m,
                    });
                }
            }
        }
        // The optimum from the truth, then from perturbed poses and points: the same.
        let mut from_truth = p.clone();
        adjust(&mut from_truth, &cam, 30);
        for pose in p.poses.iter_mut().skip(2) {
            *pose = Iso3::new(
                Vector3::new(0.05, -0.04, 0.06),
                Vector3::new(0.01, -0.02, 0.01),
            ) * *pose;
        }
        for x in p.points.iter_mut() {
            *x += Vector3::new(
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.1..0.1),
            );
        }
        let report = adjust(&mut p, &cam, 30);
        assert!(report.final_cost < report.initial_cost * 0.01, "{report:?}");
        // At the optimum the residuals are the pixel noise: uniform ±0.5 px has σ² = 1/12 per
        // axis, so about 1/6 per observation.
        let per_obs = report.final_cost / p.observations.len() as f64;
        assert!((0.1..0.2).contains(&per_obs), "{per_obs}");
        for (a, b) in p.poses.iter().zip(&from_truth.poses) {
            assert!((a.inverse() * b).translation.vector.norm() < 1e-3);
        }
        for (a, b) in p.points.iter().zip(&from_truth.points) {
            assert!((a - b).norm() < 5e-3, "{}", (a - b).norm());
        }
        for (est, truth) in p.poses.iter().zip(&truth_poses) {
            let e = truth.inverse() * est;
            assert!(
                e.translation.vector.norm() < 0.05,
                "{}",
                e.translation.vector.norm()
            );
        }
    }
}
