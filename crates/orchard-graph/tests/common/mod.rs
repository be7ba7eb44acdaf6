//! Synthetic pose graphs with known ground truth for the integration tests.
#![allow(dead_code)]

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};
use orchard_core::{se2, se3, Iso2, Iso3};
use orchard_graph::{Factor, FactorKind, Graph, Variable};
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

/// Planar loop: `n` poses on a circle, odometry plus closures every `every` poses back to the
/// start region. Returns (graph initialised by composed noisy odometry, ground truth).
pub fn noisy_loop_se2(n: usize, sigma_t: f64, sigma_r: f64, seed: u64) -> (Graph, Vec<Iso2>) {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let step = 2.0 * std::f64::consts::PI / n as f64;
    let truth: Vec<Iso2> = (0..n)
        .map(|i| {
            let a = step * i as f64;
            se2::from_xytheta(
                10.0 * a.cos(),
                10.0 * a.sin(),
                a + std::f64::consts::FRAC_PI_2,
            )
        })
        .collect();
    let info = Matrix3::from_diagonal(&Vector3::new(
        1.0 / (sigma_t * sigma_t),
        1.0 / (sigma_t * sigma_t),
        1.0 / (sigma_r * sigma_r),
    ));
    let noisy = |z: Iso2, rng: &mut rand_pcg::Pcg64| {
        let d = Vector3::new(
            sigma_t * rng.sample::<f64, _>(StandardNormal),
            sigma_t * rng.sample::<f64, _>(StandardNormal),
            sigma_r * rng.sample::<f64, _>(StandardNormal),
        );
        se2::retract(&z, &d)
    };
    let mut meas = Vec::new();
    for i in 0..n {
        let j = (i + 1) % n;
        meas.push((i, j, noisy(truth[i].inv_mul(&truth[j]), &mut rng)));
    }
    for i in (5..n).step_by(7) {
        let j = (i + n / 2) % n;
        meas.push((i, j, noisy(truth[i].inv_mul(&truth[j]), &mut rng)));
    }
    let mut g = Graph::new();
    let mut x = truth[0];
    for i in 0..n {
        if i > 0 {
            x *= meas[i - 1].2;
        }
        g.add_variable(i as u64, Variable::Pose2(x)).unwrap();
    }
    for (i, j, z) in meas {
        g.add_factor(Factor {
            kind: FactorKind::BetweenSe2 {
                from: i,
                to: j,
                z,
                info,
            },
            kernel: None,
        })
        .unwrap();
    }
    g.fix(0).unwrap();
    (g, truth)
}

/// Spatial helix with closures, analogous to [`noisy_loop_se2`].
pub fn noisy_loop_se3(n: usize, sigma_t: f64, sigma_r: f64, seed: u64) -> (Graph, Vec<Iso3>) {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let step = 4.0 * std::f64::consts::PI / n as f64;
    let truth: Vec<Iso3> = (0..n)
        .map(|i| {
            let a = step * i as f64;
            se3::exp(&Vector6::new(0.1 * a.sin(), 0.05, a, 0.0, 0.0, 0.0))
                * Iso3::translation(8.0 * a.cos(), 8.0 * a.sin(), 0.3 * a)
        })
        .collect();
    let mut d = Vector6::zeros();
    for k in 0..3 {
        d[k] = 1.0 / (sigma_r * sigma_r);
        d[k + 3] = 1.0 / (sigma_t * sigma_t);
    }
    let info = Matrix6::from_diagonal(&d);
    let noisy = |z: Iso3, rng: &mut rand_pcg::Pcg64| {
        let mut e = Vector6::zeros();
        for k in 0..6 {
            let s = if k < 3 { sigma_r } else { sigma_t };
            e[k] = s * rng.sample::<f64, _>(StandardNormal);
        }
        se3::retract(&z, &e)
    };
    let mut meas = Vec::new();
    for i in 0..n - 1 {
        meas.push((i, i + 1, noisy(truth[i].inv_mul(&truth[i + 1]), &mut rng)));
    }
    for i in (0..n / 2).step_by(5) {
        let j = i + n / 2;
        meas.push((i, j, noisy(truth[i].inv_mul(&truth[j]), &mut rng)));
    }
    let mut g = Graph::new();
    let mut x = truth[0];
    for i in 0..n {
        if i > 0 {
            x *= meas[i - 1].2;
        }
        g.add_variable(i as u64, Variable::Pose3(x)).unwrap();
    }
    for (i, j, z) in meas {
        g.add_factor(Factor {
            kind: FactorKind::BetweenSe3 {
                from: i,
                to: j,
                z,
                info,
            },
            kernel: None,
        })
        .unwrap();
    }
    g.fix(0).unwrap();
    (g, truth)
}

/// Largest position error of the graph's SE(2) poses against `truth`.
pub fn max_err_se2(g: &Graph, truth: &[Iso2]) -> f64 {
    g.values()
        .iter()
        .zip(truth)
        .map(|(v, t)| match v {
            Variable::Pose2(p) => (p.translation.vector - t.translation.vector).norm(),
            _ => f64::INFINITY,
        })
        .fold(0.0, f64::max)
}

/// Largest position error of the graph's SE(3) poses against `truth`.
pub fn max_err_se3(g: &Graph, truth: &[Iso3]) -> f64 {
    g.values()
        .iter()
        .zip(truth)
        .map(|(v, t)| match v {
            Variable::Pose3(p) => (p.translation.vector - t.translation.vector).norm(),
            _ => f64::INFINITY,
        })
        .fold(0.0, f64::max)
}
