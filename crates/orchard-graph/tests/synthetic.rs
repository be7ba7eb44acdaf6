//! End-to-end optimisation of synthetic graphs with known ground truth: noisy loops in SE(2) and
//! SE(3), landmarks, Gauss-Newton vs Levenberg-Marquardt, a planted wrong loop closure handled by
//! robust kernels, and marginal covariances.

mod common;

use common::*;
use nalgebra::{Matrix2, Matrix3, Vector2};
use orchard_core::{se2, Iso2};
use orchard_graph::{
    marginal_covariances, optimize, Factor, FactorKind, Graph, Method, Params, RobustKernel,
    Variable,
};

fn dof(g: &Graph) -> f64 {
    let m: usize = g.factors().iter().map(|f| f.kind.dim()).sum();
    let n: usize = g
        .values()
        .iter()
        .zip(g.fixed())
        .filter(|(_, &f)| !f)
        .map(|(v, _)| v.dim())
        .sum();
    (m - n) as f64
}

#[test]
fn se2_loop_converges_to_truth_within_noise() {
    let (mut g, truth) = noisy_loop_se2(120, 0.02, 0.002, 7);
    let before = max_err_se2(&g, &truth);
    let r = optimize(&mut g, &Params::default()).unwrap();
    assert!(r.converged(), "{r:?}");
    let after = max_err_se2(&g, &truth);
    assert!(
        after < 0.15 && after < before / 2.0,
        "before {before} after {after}"
    );
    // chi2 at the optimum follows a chi-square law with (m - n) degrees of freedom.
    let per_dof = r.final_chi2 / dof(&g);
    assert!((0.4..1.8).contains(&per_dof), "chi2/dof {per_dof}");
}

#[test]
fn se3_loop_converges_to_truth_within_noise() {
    let (mut g, truth) = noisy_loop_se3(100, 0.02, 0.002, 3);
    let r = optimize(&mut g, &Params::default()).unwrap();
    assert!(r.converged(), "{r:?}");
    let after = max_err_se3(&g, &truth);
    assert!(after < 0.2, "max error {after}");
    let per_dof = r.final_chi2 / dof(&g);
    assert!((0.4..1.8).contains(&per_dof), "chi2/dof {per_dof}");
}

#[test]
fn gauss_newton_and_lm_agree() {
    let (mut a, _) = noisy_loop_se2(60, 0.02, 0.002, 11);
    let mut b = a.clone();
    let ra = optimize(
        &mut a,
        &Params {
            method: Method::GaussNewton,
            relative_tol: 1e-12,
            absolute_tol: 1e-12,
            ..Params::default()
        },
    )
    .unwrap();
    let rb = optimize(
        &mut b,
        &Params {
            relative_tol: 1e-12,
            absolute_tol: 1e-12,
            ..Params::default()
        },
    )
    .unwrap();
    assert!(
        (ra.final_chi2 - rb.final_chi2).abs() <= 1e-8 * rb.final_chi2,
        "{ra:?} {rb:?}"
    );
}

#[test]
fn max_iterations_returns_last_estimate_and_reason() {
    let (mut g, _) = noisy_loop_se2(60, 0.02, 0.002, 5);
    let r = optimize(
        &mut g,
        &Params {
            max_iterations: 1,
            ..Params::default()
        },
    )
    .unwrap();
    assert_eq!(r.iterations, 1);
    assert_eq!(r.stop_reason.as_str(), "max_iterations");
    assert!(!r.converged());
    assert!(r.final_chi2 < r.initial_chi2);
    assert!((orchard_graph::cost(&g) * 2.0 - r.final_chi2).abs() <= 1e-9 * r.final_chi2);
}

#[test]
fn zero_iterations_only_evaluates() {
    let (mut g, _) = noisy_loop_se2(30, 0.02, 0.002, 2);
    let before = g.values().to_vec();
    let r = optimize(
        &mut g,
        &Params {
            max_iterations: 0,
            ..Params::default()
        },
    )
    .unwrap();
    assert_eq!(
        (r.iterations, r.stop_reason.as_str()),
        (0, "max_iterations")
    );
    assert_eq!(r.initial_chi2, r.final_chi2);
    assert_eq!(g.values(), &before[..]);
}

#[test]
fn robust_kernel_fixes_planted_wrong_loop_closure() {
    let build = |kernel: Option<RobustKernel>| {
        let (mut g, truth) = noisy_loop_se2(80, 0.01, 0.001, 21);
        // A wrong closure: claims pose 10 sees pose 50 five metres off the truth.
        let z = truth[10].inv_mul(&truth[50]) * se2::from_xytheta(5.0, -3.0, 0.8);
        let info = Matrix3::from_diagonal(&nalgebra::Vector3::new(1e4, 1e4, 1e6));
        g.add_factor(Factor {
            kind: FactorKind::BetweenSe2 {
                from: 10,
                to: 50,
                z,
                info,
            },
            kernel,
        })
        .unwrap();
        (g, truth)
    };
    let (mut plain, truth) = build(None);
    optimize(&mut plain, &Params::default()).unwrap();
    let plain_err = max_err_se2(&plain, &truth);
    assert!(
        plain_err > 0.5,
        "outlier should distort the plain solution ({plain_err})"
    );
    for kernel in [RobustKernel::Cauchy(1.0), RobustKernel::Huber(1.0)] {
        let (mut g, truth) = build(Some(kernel));
        let r = optimize(
            &mut g,
            &Params {
                max_iterations: 200,
                ..Params::default()
            },
        )
        .unwrap();
        let err = max_err_se2(&g, &truth);
        assert!(err < 0.1, "{kernel:?}: max error {err} ({r:?})");
    }
}

#[test]
fn landmarks_point_and_range_bearing() {
    // Three poses on a line, two landmarks observed by point and range-bearing factors.
    let truth = [
        se2::from_xytheta(0.0, 0.0, 0.0),
        se2::from_xytheta(1.0, 0.0, 0.3),
        se2::from_xytheta(2.0, 0.5, 0.6),
    ];
    let lm = [Vector2::new(1.5, 2.0), Vector2::new(3.0, -1.0)];
    let mut g = Graph::new();
    for (i, p) in truth.iter().enumerate() {
        let off = if i == 0 {
            Iso2::identity()
        } else {
            se2::from_xytheta(0.1, -0.1, 0.05)
        };
        g.add_variable(i as u64, Variable::Pose2(p * off)).unwrap();
    }
    for (k, p) in lm.iter().enumerate() {
        g.add_variable(100 + k as u64, Variable::Point2(p + Vector2::new(0.3, 0.2)))
            .unwrap();
    }
    let info3 = Matrix3::identity() * 100.0;
    for i in 0..2 {
        let z: Iso2 = truth[i].inv_mul(&truth[i + 1]);
        g.add_factor(Factor {
            kind: FactorKind::BetweenSe2 {
                from: i,
                to: i + 1,
                z,
                info: info3,
            },
            kernel: None,
        })
        .unwrap();
    }
    for (i, pose) in truth.iter().enumerate() {
        for (k, p) in lm.iter().enumerate() {
            let q = pose
                .inverse_transform_point(&nalgebra::Point2::from(*p))
                .coords;
            let kind = if (i + k) % 2 == 0 {
                FactorKind::PointSe2 {
                    pose: i,
                    point: 3 + k,
                    z: q,
                    info: Matrix2::identity() * 50.0,
                }
            } else {
                FactorKind::RangeBearing2 {
                    pose: i,
                    point: 3 + k,
                    bearing: q.y.atan2(q.x),
                    range: q.norm(),
                    info: Matrix2::identity() * 50.0,
                }
            };
            g.add_factor(Factor { kind, kernel: None }).unwrap();
        }
    }
    g.fix(0).unwrap();
    let r = optimize(
        &mut g,
        &Params {
            relative_tol: 1e-12,
            absolute_tol: 1e-14,
            ..Params::default()
        },
    )
    .unwrap();
    assert!(r.final_chi2 < 1e-12, "{r:?}");
    for (k, p) in lm.iter().enumerate() {
        match &g.values()[3 + k] {
            Variable::Point2(q) => assert!((q - p).norm() < 1e-6),
            other => panic!("unexpected {other:?}"),
        }
    }
}

#[test]
fn marginal_of_single_edge_is_inverse_information() {
    let mut g = Graph::new();
    g.add_variable(0, Variable::Pose2(Iso2::identity()))
        .unwrap();
    let z = se2::from_xytheta(1.0, 0.5, 0.2);
    g.add_variable(1, Variable::Pose2(z)).unwrap();
    let info = Matrix3::new(40.0, 2.0, 1.0, 2.0, 30.0, 0.5, 1.0, 0.5, 90.0);
    g.add_factor(Factor {
        kind: FactorKind::BetweenSe2 {
            from: 0,
            to: 1,
            z,
            info,
        },
        kernel: None,
    })
    .unwrap();
    g.fix(0).unwrap();
    let cov = marginal_covariances(&g, &[0, 1]).unwrap();
    assert!(cov[0].norm() == 0.0);
    let inv = info.try_inverse().unwrap();
    for r in 0..3 {
        for c in 0..3 {
            assert!((cov[1][(r, c)] - inv[(r, c)]).abs() < 1e-12);
        }
    }
}

#[test]
fn chordal_initialisation_recovers_noisy_loops() {
    let (mut g, truth) = noisy_loop_se3(100, 0.02, 0.002, 3);
    let before = max_err_se3(&g, &truth);
    orchard_graph::chordal_initialise(&mut g).unwrap();
    let after = max_err_se3(&g, &truth);
    assert!(
        after < before && after < 0.5,
        "before {before} after {after}"
    );
    let (mut g, truth) = noisy_loop_se2(120, 0.02, 0.002, 7);
    orchard_graph::chordal_initialise(&mut g).unwrap();
    assert!(max_err_se2(&g, &truth) < 0.5);
}

#[test]
fn a_subgraph_solves_the_same_window_as_the_whole_graph_with_the_rest_fixed() {
    let (g, _) = noisy_loop_se2(120, 0.02, 0.002, 5);
    let window = 40..80;
    let free: Vec<bool> = (0..g.len()).map(|i| window.contains(&i)).collect();

    // The whole graph with everything outside the window fixed.
    let mut whole = g.clone();
    for i in (0..g.len()).filter(|i| !window.contains(i)) {
        whole.fix(g.id(i)).unwrap();
    }
    // Both to convergence: the whole graph's cost includes the factors among fixed variables,
    // so a relative stopping rule would stop the two at different points.
    let tight = Params {
        relative_tol: 1e-14,
        absolute_tol: 1e-14,
        ..Params::default()
    };
    optimize(&mut whole, &tight).unwrap();

    let (mut sub, parent) = g.subgraph(&free).unwrap();
    assert!(
        sub.factors().len() < g.factors().len() / 2,
        "{}",
        sub.factors().len()
    );
    // The window, free, and the poses its factors reach, fixed.
    assert!(sub.len() < g.len() / 2, "{}", sub.len());
    for (i, &p) in parent.iter().enumerate() {
        assert_eq!(sub.fixed()[i], !window.contains(&p), "variable {p}");
    }
    optimize(&mut sub, &tight).unwrap();
    let mut windowed = g.clone();
    windowed.update_from(&sub, &parent).unwrap();

    for i in 0..g.len() {
        let (Variable::Pose2(a), Variable::Pose2(b), Variable::Pose2(before)) =
            (&whole.values()[i], &windowed.values()[i], &g.values()[i])
        else {
            panic!("poses expected");
        };
        let d = se2::log(&a.inv_mul(b)).norm();
        assert!(d < 1e-9, "variable {i}: {d}");
        if !window.contains(&i) {
            assert_eq!(b, before, "variable {i} outside the window moved");
        }
    }
    // A mask of the wrong length is an error, not a panic.
    assert!(g.subgraph(&free[1..]).is_err());
}
