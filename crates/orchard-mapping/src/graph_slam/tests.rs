//! End-to-end tests of the back end on a synthetic world: point landmarks in three rows, a
//! rounded-rectangle route driven for several laps with noisy encoder odometry, and noisy
//! range-bearing sightings from an offset sensor, all from a seeded generator.

use super::noise::{ALONG_VAR_PER_M, HEADING_VAR_PER_M, HEADING_VAR_PER_RAD};
use super::*;
use crate::odometry::PlanarPose;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64Mcg;

const DT_S: f64 = 0.1;
const SPEED: f64 = 1.0;
const CORNER_RADIUS: f64 = 3.0;
const SENSOR_X: f64 = 0.5;
const MAX_RANGE: f64 = 10.0;
const SCAN_EVERY_STEPS: usize = 2;

/// Across-row coordinates of the three landmark rows (m); landmark `i` is in row `i / 7`.
const ROW_Y: [f64; 3] = [-2.5, 7.5, 17.5];

struct World {
    landmarks: Vec<Vector2<f64>>,
    odometry: Vec<PlanarPose>,
    sightings: Vec<Sighting>,
    truth_ids: Vec<usize>,
}

/// Piecewise route: (length, turn rate) segments of one lap.
fn lap() -> Vec<(f64, f64)> {
    let arc = std::f64::consts::FRAC_PI_2 * CORNER_RADIUS;
    let w = SPEED / CORNER_RADIUS;
    vec![
        (24.0, 0.0),
        (arc, w),
        (9.0, 0.0),
        (arc, w),
        (24.0, 0.0),
        (arc, w),
        (9.0, 0.0),
        (arc, w),
    ]
}

fn simulate(seed: u64, laps: usize, heading_bias_per_m: f64) -> World {
    simulate_rows(seed, laps, heading_bias_per_m, 0.3)
}

/// [`simulate`] with the landmarks scattered by `across_sd` (m, 1σ) across their rows (0: on
/// three straight lines); 0.3 m along them either way.
fn simulate_rows(seed: u64, laps: usize, heading_bias_per_m: f64, across_sd: f64) -> World {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let n = |rng: &mut Pcg64Mcg| -> f64 { rng.sample(StandardNormal) };
    let mut landmarks = Vec::new();
    for y in ROW_Y {
        for i in 0..7 {
            let x = -2.0 + 5.0 * i as f64;
            landmarks.push(Vector2::new(
                x + 0.3 * n(&mut rng),
                y + across_sd * n(&mut rng),
            ));
        }
    }
    let (mut x, mut y, mut th) = (0.0f64, 0.0f64, 0.0f64);
    let (mut ox, mut oy, mut oth, mut od) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut odometry = vec![PlanarPose {
        stamp: Stamp(0),
        x: 0.0,
        y: 0.0,
        theta: 0.0,
        distance: 0.0,
    }];
    let (mut sightings, mut truth_ids) = (Vec::new(), Vec::new());
    let mut step = 0usize;
    for _ in 0..laps {
        for (len, w) in lap() {
            let steps = (len / (SPEED * DT_S)).round() as usize;
            for _ in 0..steps {
                let ds = SPEED * DT_S;
                let dth = w * DT_S;
                th += 0.5 * dth;
                x += ds * th.cos();
                y += ds * th.sin();
                th += 0.5 * dth;
                let ds_m = ds + (ALONG_VAR_PER_M * ds).sqrt() * n(&mut rng);
                let dth_m = dth
                    + (HEADING_VAR_PER_M * ds + HEADING_VAR_PER_RAD * dth.abs()).sqrt()
                        * n(&mut rng)
                    + heading_bias_per_m * ds;
                oth += 0.5 * dth_m;
                ox += ds_m * oth.cos();
                oy += ds_m * oth.sin();
                oth += 0.5 * dth_m;
                od += ds_m.abs();
                step += 1;
                let stamp = Stamp(step as u64 * (DT_S * 1e9) as u64);
                odometry.push(PlanarPose {
                    stamp,
                    x: ox,
                    y: oy,
                    theta: oth,
                    distance: od,
                });
                if !step.is_multiple_of(SCAN_EVERY_STEPS) {
                    continue;
                }
                let sensor = Vector2::new(x + SENSOR_X * th.cos(), y + SENSOR_X * th.sin());
                for (id, l) in landmarks.iter().enumerate() {
                    let d = l - sensor;
                    let b = orchard_core::wrap_angle(d.y.atan2(d.x) - th);
                    if d.norm() > MAX_RANGE || b.abs() > std::f64::consts::FRAC_PI_2 {
                        continue;
                    }
                    sightings.push(Sighting {
                        stamp,
                        range: d.norm() + RANGE_SIGMA * n(&mut rng),
                        bearing: b + BEARING_SIGMA * n(&mut rng),
                        sensor_x: SENSOR_X,
                        sensor_y: 0.0,
                        landmark: None,
                    });
                    truth_ids.push(id);
                }
            }
        }
    }
    World {
        landmarks,
        odometry,
        sightings,
        truth_ids,
    }
}

const RANGE_SIGMA: f64 = noise::RANGE_SIGMA_M;
const BEARING_SIGMA: f64 = noise::BEARING_SIGMA_RAD;

/// RMSE of mapped landmarks against the true landmark each was mostly associated with.
fn slam_rmse(w: &World, out: &SlamOutput) -> f64 {
    let mut votes = vec![vec![0usize; w.landmarks.len()]; out.landmarks.len()];
    for (a, t) in out.associations.iter().zip(&w.truth_ids) {
        if let Some(a) = a {
            votes[*a][*t] += 1;
        }
    }
    let mut se = 0.0;
    for (l, v) in out.landmarks.iter().zip(&votes) {
        let t = (0..v.len()).max_by_key(|&i| v[i]).unwrap_or(0);
        se += (l.position - w.landmarks[t]).norm_squared();
    }
    (se / out.landmarks.len().max(1) as f64).sqrt()
}

/// RMSE of landmarks placed by dead reckoning (mean of each landmark's sightings, true ids).
fn dead_reckoning_rmse(w: &World) -> f64 {
    let mut sum = vec![(Vector2::zeros(), 0usize); w.landmarks.len()];
    for (s, &t) in w.sightings.iter().zip(&w.truth_ids) {
        let i = w.odometry.partition_point(|p| p.stamp < s.stamp);
        let p = w.odometry[i];
        let sx = p.x + s.sensor_x * p.theta.cos();
        let sy = p.y + s.sensor_x * p.theta.sin();
        let a = p.theta + s.bearing;
        sum[t].0 += Vector2::new(sx + s.range * a.cos(), sy + s.range * a.sin());
        sum[t].1 += 1;
    }
    let seen: Vec<_> = sum.iter().enumerate().filter(|(_, s)| s.1 > 0).collect();
    let se: f64 = seen
        .iter()
        .map(|(t, s)| (s.0 / s.1 as f64 - w.landmarks[*t]).norm_squared())
        .sum();
    (se / seen.len() as f64).sqrt()
}

#[test]
fn slam_beats_dead_reckoning_on_a_noisy_loop() {
    let w = simulate(7, 3, 0.002);
    let out = run(&w.odometry, &w.sightings, &SlamConfig::default()).expect("slam");
    let slam = slam_rmse(&w, &out);
    let dr = dead_reckoning_rmse(&w);
    eprintln!(
        "report {:?}\nslam rmse {slam:.3} m, dead reckoning {dr:.3} m",
        out.report
    );
    assert_eq!(
        out.landmarks.len(),
        w.landmarks.len(),
        "one landmark per post"
    );
    assert!(slam < 0.25 * dr, "slam {slam} vs dead reckoning {dr}");
    assert!(slam < 3.0 * RANGE_SIGMA, "slam rmse {slam}");
    for l in &out.landmarks {
        let sd = l.covariance.trace().sqrt();
        assert!(sd > 0.0 && sd < 1.0, "landmark σ {sd}");
    }
    assert!(out.report.sightings_used > (0.95 * w.sightings.len() as f64) as usize);
}

#[test]
fn planted_wrong_association_is_down_weighted() {
    let mut w = simulate(11, 2, 0.0);
    for (s, t) in w.sightings.iter_mut().zip(&w.truth_ids) {
        s.landmark = Some(*t as u64);
    }
    // Five sightings of landmark 0 given as landmark 8 (about 11 m away).
    let wrong: Vec<usize> = w
        .truth_ids
        .iter()
        .enumerate()
        .filter(|(_, &t)| t == 0)
        .map(|(i, _)| i)
        .step_by(7)
        .take(5)
        .collect();
    assert_eq!(wrong.len(), 5);
    for &i in &wrong {
        w.sightings[i].landmark = Some(8);
    }
    let err8 = |out: &SlamOutput| {
        let l = out
            .landmarks
            .iter()
            .find(|l| l.label == Some(8))
            .expect("landmark 8");
        (l.position - w.landmarks[8]).norm()
    };
    let robust = run(&w.odometry, &w.sightings, &SlamConfig::default()).expect("robust");
    let plain = run(
        &w.odometry,
        &w.sightings,
        &SlamConfig {
            kernel: None,
            ..SlamConfig::default()
        },
    )
    .expect("plain");
    eprintln!(
        "landmark 8 error: robust {:.3} m, plain {:.3} m",
        err8(&robust),
        err8(&plain)
    );
    assert!(err8(&robust) < 3.0 * RANGE_SIGMA);
    assert!(err8(&plain) > 2.0 * err8(&robust));
}

#[test]
fn bad_inputs_are_counted_or_typed_errors() {
    let mut w = simulate(3, 1, 0.0);
    assert!(matches!(
        run(&[], &w.sightings, &SlamConfig::default()),
        Err(SlamError::EmptyOdometry)
    ));
    w.sightings[0].range = f64::NAN;
    w.sightings[1].stamp = Stamp(u64::MAX / 2);
    let out = run(&w.odometry, &w.sightings, &SlamConfig::default()).expect("slam");
    assert_eq!(out.report.sightings_non_finite, 1);
    assert_eq!(out.report.sightings_outside_span, 1);
    assert_eq!(out.associations[0], None);
    for s in &mut w.sightings {
        s.range = f64::NAN;
    }
    let err = run(&w.odometry, &w.sightings, &SlamConfig::default());
    assert!(
        matches!(err, Err(SlamError::NoLandmarks { non_finite, .. }) if non_finite == w.sightings.len())
    );
    let bad = SlamConfig {
        reoptimize_every: 0,
        ..SlamConfig::default()
    };
    assert!(matches!(
        run(&w.odometry, &w.sightings, &bad),
        Err(SlamError::BadConfig(_))
    ));
    for relative_tolerance in [f64::NAN, -1e-5] {
        let bad = SlamConfig {
            relative_tolerance,
            ..SlamConfig::default()
        };
        assert!(matches!(
            run(&w.odometry, &w.sightings, &bad),
            Err(SlamError::BadConfig(m)) if m.contains("relative_tolerance")
        ));
    }
}

/// RMS distance (m) of the mapped landmarks labelled `labels` from their own best-fit line.
fn line_scatter(out: &SlamOutput, labels: &[u64]) -> f64 {
    let p: Vec<Vector2<f64>> = out
        .landmarks
        .iter()
        .filter(|l| l.label.is_some_and(|lab| labels.contains(&lab)))
        .map(|l| l.position)
        .collect();
    let c = p.iter().sum::<Vector2<f64>>() / p.len() as f64;
    let m = p
        .iter()
        .fold(Matrix2::zeros(), |m, q| m + (q - c) * (q - c).transpose());
    (m.symmetric_eigen().eigenvalues.min() / p.len() as f64).sqrt()
}

#[test]
fn line_priors_pull_landmarks_onto_their_lines() {
    // One lap with a steering bias, every sighting labelled: the rows are mapped with the
    // scatter of the sightings about a line; a tight line prior per row removes it.
    let mut w = simulate_rows(5, 1, 0.004, 0.0);
    for (s, t) in w.sightings.iter_mut().zip(&w.truth_ids) {
        s.landmark = Some(*t as u64);
    }
    let rows: Vec<Vec<u64>> = (0..3).map(|r| (7 * r..7 * r + 7).collect()).collect();
    let plain = run(&w.odometry, &w.sightings, &SlamConfig::default()).expect("plain");
    let lined = SlamConfig {
        line_priors: rows
            .iter()
            .map(|labels| LinePrior {
                labels: labels.clone(),
                sigma_m: 0.001,
            })
            .collect(),
        ..SlamConfig::default()
    };
    let straight = run(&w.odometry, &w.sightings, &lined).expect("lined");
    let scatter = |out: &SlamOutput| {
        rows.iter()
            .map(|r| line_scatter(out, r))
            .fold(0.0, f64::max)
    };
    eprintln!(
        "worst row scatter: plain {:.4} m, lined {:.4} m",
        scatter(&plain),
        scatter(&straight)
    );
    assert_eq!(straight.landmarks.len(), w.landmarks.len());
    assert!(scatter(&plain) > 0.003, "plain scatter {}", scatter(&plain));
    assert!(
        scatter(&straight) < 0.25 * scatter(&plain),
        "lined scatter {}",
        scatter(&straight)
    );
    // Unknown labels are skipped; a non-positive σ is a configuration error.
    let unknown = SlamConfig {
        line_priors: vec![LinePrior {
            labels: vec![1000, 1001, 0],
            sigma_m: 0.01,
        }],
        ..SlamConfig::default()
    };
    assert!(run(&w.odometry, &w.sightings, &unknown).is_ok());
    let bad = SlamConfig {
        line_priors: vec![LinePrior {
            labels: rows[0].clone(),
            sigma_m: 0.0,
        }],
        ..SlamConfig::default()
    };
    assert!(matches!(
        run(&w.odometry, &w.sightings, &bad),
        Err(SlamError::BadConfig(_))
    ));
}

#[test]
fn a_right_angle_prior_squares_a_segment_to_its_line() {
    // Row 0's posts on a line, and the segment from its first post to row 1's first post held
    // square to it: with a tight σ the mapped angle is 90° to within a few hundredths of a
    // degree, which the plain map (the posts are scattered 0.3 m along the rows) is not.
    let mut w = simulate_rows(5, 1, 0.004, 0.0);
    for (s, t) in w.sightings.iter_mut().zip(&w.truth_ids) {
        s.landmark = Some(*t as u64);
    }
    let row: Vec<u64> = (0..7).collect();
    let angle_off_square = |out: &SlamOutput| {
        let at = |lab: u64| {
            out.landmarks
                .iter()
                .find(|l| l.label == Some(lab))
                .expect("landmark")
                .position
        };
        let u = at(6) - at(0);
        let v = at(7) - at(0);
        (u.dot(&v) / (u.norm() * v.norm()))
            .asin()
            .abs()
            .to_degrees()
    };
    let config = |priors: Vec<RightAnglePrior>| SlamConfig {
        line_priors: vec![LinePrior {
            labels: row.clone(),
            sigma_m: 0.001,
        }],
        right_angle_priors: priors,
        ..SlamConfig::default()
    };
    let square = RightAnglePrior {
        line: 0,
        from: 0,
        to: 7,
        sigma_rad: 1e-4,
    };
    let plain = run(&w.odometry, &w.sightings, &config(Vec::new())).expect("plain");
    let squared = run(&w.odometry, &w.sightings, &config(vec![square.clone()])).expect("squared");
    eprintln!(
        "off square: plain {:.3}°, squared {:.4}°",
        angle_off_square(&plain),
        angle_off_square(&squared)
    );
    assert!(angle_off_square(&plain) > 0.5);
    assert!(angle_off_square(&squared) < 0.05);
    assert_eq!(squared.landmarks.len(), plain.landmarks.len());
    // A prior on a line that was not added, or on unknown labels, is skipped; a non-positive
    // σ is a configuration error.
    for skipped in [
        RightAnglePrior {
            line: 5,
            ..square.clone()
        },
        RightAnglePrior {
            to: 1000,
            ..square.clone()
        },
    ] {
        let out = run(&w.odometry, &w.sightings, &config(vec![skipped])).expect("skipped");
        assert!((angle_off_square(&out) - angle_off_square(&plain)).abs() < 1e-6);
    }
    let bad = config(vec![RightAnglePrior {
        sigma_rad: 0.0,
        ..square
    }]);
    assert!(matches!(
        run(&w.odometry, &w.sightings, &bad),
        Err(SlamError::BadConfig(_))
    ));
}

/// Known failure: with a strong steering bias the drift when a landmark is revisited exceeds
/// the landmark spacing and the capped drift bound, and nearest-neighbour association
/// duplicates or confuses landmarks.
#[test]
fn failure_large_drift_breaks_nearest_neighbour_association() {
    let w = simulate(7, 3, 0.03);
    let out = run(&w.odometry, &w.sightings, &SlamConfig::default()).expect("slam");
    let slam = slam_rmse(&w, &out);
    eprintln!(
        "large drift: {} landmarks (truth {}), rmse {slam:.3} m",
        out.landmarks.len(),
        w.landmarks.len()
    );
    assert!(out.landmarks.len() != w.landmarks.len() || slam > 3.0 * RANGE_SIGMA);
}

#[test]
fn windowed_start_reaches_the_optimum_of_a_fully_converged_single_solve() {
    // Eight laps with a heading bias: dead reckoning swings the far end of the drive by
    // metres, and every sighting is labelled (its true landmark), so the drive is solved in
    // windows before the final solve.
    let mut w = simulate(5, 8, 0.003);
    for (s, &t) in w.sightings.iter_mut().zip(&w.truth_ids) {
        s.landmark = Some(t as u64);
    }
    let windowed = run(&w.odometry, &w.sightings, &SlamConfig::default()).expect("windowed");
    let reference = run(
        &w.odometry,
        &w.sightings,
        &SlamConfig {
            window_m: None,
            relative_tolerance: 1e-12,
            ..SlamConfig::default()
        },
    )
    .expect("single solve");
    assert!(windowed.report.optimizations > 5, "{:?}", windowed.report);
    assert_eq!(reference.report.optimizations, 1);
    let (a, b) = (windowed.report.final_chi2, reference.report.final_chi2);
    assert!((a - b).abs() <= 1e-4 * b, "windowed χ² {a}, converged {b}");
    let worst = windowed
        .landmarks
        .iter()
        .zip(&reference.landmarks)
        .map(|(p, q)| (p.position - q.position).norm())
        .fold(0.0, f64::max);
    assert!(worst < 0.005, "landmarks differ by up to {worst} m");
    assert!(slam_rmse(&w, &windowed) < 3.0 * RANGE_SIGMA);
    // A window length that is not positive is a configuration error.
    let bad = SlamConfig {
        window_m: Some(0.0),
        ..SlamConfig::default()
    };
    assert!(matches!(
        run(&w.odometry, &w.sightings, &bad),
        Err(SlamError::BadConfig(_))
    ));
}

#[test]
fn labelled_kernel_applies_to_its_labels_only() {
    use orchard_graph::RobustKernel;
    let wide = Some(RobustKernel::Cauchy(9.0));
    let config = SlamConfig {
        labelled_kernel: Some((0..10, wide)),
        ..SlamConfig::default()
    };
    assert_eq!(config.kernel_for(Some(3)), wide);
    assert_eq!(config.kernel_for(Some(10)), config.kernel);
    assert_eq!(config.kernel_for(None), config.kernel);
    assert_eq!(
        SlamConfig::default().kernel_for(Some(3)),
        SlamConfig::default().kernel
    );
}
