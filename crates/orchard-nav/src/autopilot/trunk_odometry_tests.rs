use super::*;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64Mcg;

/// A straight drive along heading 0.6 rad past two rows of trunks (1.2 m apart, ±2.5 m
/// across) at 1.5 m/s, the encoder reporting `1/scale` of the true distance (times 1 + a
/// random slip of σ `slip_sigma` correlated over 3 s), the trunk axes placed `radius_error_m`
/// too far along the line of sight, 1 cm of noise on each coordinate and 1 mrad on the
/// localizer's heading (correlated over a second).
struct Drive {
    scale: f64,
    radius_error_m: f64,
    slip_sigma: f64,
    /// Steering angle reported with every increment (rad).
    steer: f64,
    /// Extra slip at the start, decaying over 10 m (as after a turn on wet grass).
    entry_slip: f64,
    /// Time between band slices, alternating sides (s).
    slice_s: f64,
    /// A step in the localizer's heading halfway (rad), as a row update makes it.
    heading_step: f64,
}

/// Sensor position in the vehicle frame (m).
const SENSOR: Vec2 = Vec2::new(1.2, 0.0);
/// Encoder period (s) and speed (m/s).
const DT_S: f64 = 0.02;
const SPEED: f64 = 1.5;
const HEADING: f64 = 0.6;
/// q_s of the localizer without trunks (m²/m).
const DEFAULT_Q: f64 = 2e-3;

/// What a drive gave: the estimator, the true and the corrected distance.
struct Outcome {
    odo: TrunkOdometry,
    true_m: f64,
    corrected_m: f64,
    encoder_m: f64,
    /// q_s handed on with the last increment (m²/m).
    last_q: f64,
}

impl Drive {
    fn new(scale: f64, radius_error_m: f64) -> Self {
        Drive {
            scale,
            radius_error_m,
            slip_sigma: 0.0,
            steer: 0.0,
            entry_slip: 0.0,
            slice_s: 0.9,
            heading_step: 0.0,
        }
    }

    /// Drives `metres` (true).
    fn run(&self, metres: f64, seed: u64) -> Outcome {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let cfg = TrunkOdometryConfig::default();
        let mut odo = TrunkOdometry::new();
        let (s, c) = HEADING.sin_cos();
        let u = Vec2::new(c, s);
        let n = Vec2::new(-s, c);
        let trunks: Vec<Vec2> = (-20..((metres / 1.2) as i32 + 20))
            .flat_map(|k| [-2.5, 2.5].map(|y| u * (k as f64 * 1.2) + n * y))
            .collect();
        let steps = (metres / (SPEED * DT_S)) as usize;
        let per_slice = (self.slice_s / DT_S) as usize;
        let a = (-DT_S / 3.0f64).exp();
        let mut slip = 0.0;
        // The localizer's heading error: σ 1 mrad, correlated over a second (an EKF's heading
        // moves with the predicted yaw between its updates, not by a fresh error every step).
        let ah = (-DT_S / 1.0f64).exp();
        let mut heading_noise = 0.0f64;
        let mut out = Outcome {
            odo: TrunkOdometry::default(),
            true_m: 0.0,
            corrected_m: 0.0,
            encoder_m: 0.0,
            last_q: 0.0,
        };
        for k in 1..=steps {
            let ds = SPEED * DT_S;
            slip = a * slip
                + (1.0 - a * a).sqrt() * self.slip_sigma * rng.sample::<f64, _>(StandardNormal);
            let enc = ds / self.scale * (1.0 + slip + self.entry_slip * (-out.true_m / 10.0).exp());
            heading_noise = ah * heading_noise
                + (1.0 - ah * ah).sqrt() * 1e-3 * rng.sample::<f64, _>(StandardNormal);
            let step = if k > steps / 2 {
                self.heading_step
            } else {
                0.0
            };
            let corr = odo.drive(
                enc,
                HEADING + heading_noise + step,
                0.0,
                self.steer,
                &cfg,
                DEFAULT_Q,
            );
            out.true_m += ds;
            out.encoder_m += enc;
            out.corrected_m += corr.distance_m;
            out.last_q = corr.distance_var_per_m;
            if k % per_slice != 0 {
                continue;
            }
            let side = if (k / per_slice).is_multiple_of(2) {
                1.0
            } else {
                -1.0
            };
            let p = u * out.true_m;
            let hits: Vec<(Vec2, Vec2)> = trunks
                .iter()
                .map(|t| {
                    let d = t - p;
                    Vec2::new(u.dot(&d), n.dot(&d))
                })
                .filter(|l| l.y * side > 0.0 && (l - SENSOR).norm() <= 15.0)
                .map(|l| {
                    let los = (l - SENSOR).normalize();
                    let noise =
                        Vec2::new(rng.sample(StandardNormal), rng.sample(StandardNormal)) * 0.01;
                    (l + los * self.radius_error_m + noise, SENSOR)
                })
                .collect();
            odo.push_line(hits, 1e-3);
        }
        out.odo = odo;
        out
    }
}

#[test]
fn a_known_scale_error_is_recovered_from_trunk_sightings() {
    // The encoder reports 0.4 % too much; the trunk radius is 1.5 cm larger than the nominal.
    // One lane's estimate scatters by about 6·10⁻⁴ from drive to drive (the sighting noise
    // over 80 m); over ten drives it is unbiased.
    let truth = 1.0 / 1.004;
    let mut mean = 0.0;
    for seed in 1..=10 {
        let out = Drive::new(truth, -0.015).run(80.0, seed);
        let e = out.odo.estimate().expect("an estimate after 80 m");
        println!("seed {seed}: {e:?}");
        mean += (e.scale - truth) / 10.0;
        assert!(
            (e.scale - truth).abs() < 1.5e-3,
            "seed {seed}: scale {} vs {truth}",
            e.scale
        );
        // b is a random walk (the slip changes along a lane), so its σ stays at the level its
        // walk allows over the metres the trunks are seen, well above the error of a constant fit.
        assert!(e.sigma < 0.01 && e.sigma > 1e-4, "sigma {}", e.sigma);
        assert!(
            (e.radius_error_m + 0.015).abs() < 0.005,
            "seed {seed}: radius error {}",
            e.radius_error_m
        );
        assert!((e.scale - truth).abs() < 3.0 * e.sigma.max(1e-4));
        // The distance handed on is near the true one: 32 cm of encoder error cut to a few
        // centimetres (the rest is the drift of the trunk chain).
        println!(
            "encoder {:.3} m, corrected {:.3} m, true {:.3} m",
            out.encoder_m, out.corrected_m, out.true_m
        );
        assert!((out.encoder_m - out.true_m - 0.32).abs() < 0.01);
        assert!((out.corrected_m - out.true_m).abs() < 0.05, "seed {seed}");
    }
    assert!(mean.abs() < 3e-4, "mean scale error {mean}");
}

#[test]
fn the_scale_is_recovered_for_every_seed_and_a_slower_encoder() {
    // The rate is a random walk: after 60 m it is the recent slip, within a tenth of a per cent;
    // what the localizer is handed, the along error, is held to a few centimetres.
    for (seed, truth) in [(2, 1.0 / 1.0024), (3, 1.0 / 1.0044), (4, 1.002), (5, 1.0)] {
        let out = Drive::new(truth, 0.01).run(60.0, seed);
        let e = out.odo.estimate().expect("an estimate");
        assert!(
            (e.scale - truth).abs() < 1e-3,
            "seed {seed}: scale {} vs {truth} (σ {})",
            e.scale,
            e.sigma
        );
        assert!(
            (out.corrected_m - out.true_m).abs() < 0.03,
            "seed {seed}: corrected {} vs true {}",
            out.corrected_m,
            out.true_m
        );
    }
}

#[test]
fn random_slip_is_followed_along_the_lane() {
    // An OU slip of 0.4 % over 3 s: a random walk of about 10 cm over 100 m that no scale can
    // follow; the trunk chain does.
    for seed in 10..14 {
        let out = Drive {
            slip_sigma: 0.004,
            ..Drive::new(1.0 / 1.003, -0.01)
        }
        .run(100.0, seed);
        let (raw, corrected) = (
            out.encoder_m / 1.003 - out.true_m,
            out.corrected_m - out.true_m,
        );
        println!(
            "seed {seed}: slip alone {raw:.3} m, after correction {corrected:.3} m, ê σ {:.3}",
            out.odo.along_error().1
        );
        assert!(
            corrected.abs() < 0.06 && corrected.abs() < 0.5 * raw.abs(),
            "seed {seed}: {corrected} (slip alone {raw})"
        );
    }
}

#[test]
fn a_radius_error_is_estimated_and_does_not_bias_the_scale() {
    // Left out, a 2 cm radius error would read as a slip of about 2c/30 m (1.3·10⁻³); with it
    // estimated the scale error over ten drives has no such bias.
    let truth = 1.0 / 1.003;
    for c in [0.0, -0.02, 0.02] {
        let mut mean = 0.0;
        for seed in 6..16 {
            let e = Drive::new(truth, c)
                .run(80.0, seed)
                .odo
                .estimate()
                .expect("an estimate after 80 m");
            println!("radius error {c}, seed {seed}: {e:?}");
            mean += (e.scale - truth) / 10.0;
            assert!(
                (e.scale - truth).abs() < 1.5e-3,
                "radius error {c}, seed {seed}: scale {} vs {truth}",
                e.scale
            );
            assert!(
                (e.radius_error_m - c).abs() < 0.005,
                "radius error {c}, seed {seed}: estimated {}",
                e.radius_error_m
            );
        }
        assert!(
            mean.abs() < 3e-4,
            "radius error {c}: mean scale error {mean}"
        );
    }
}

#[test]
fn no_estimate_from_too_few_sightings() {
    let mut odo = Drive::new(1.0 / 1.004, 0.0).run(1.0, 7).odo;
    assert!(odo.estimate().is_none());
    let c = odo.drive(
        0.03,
        HEADING,
        0.0,
        0.0,
        &TrunkOdometryConfig::default(),
        DEFAULT_Q,
    );
    assert_eq!(
        c,
        Correction {
            distance_m: 0.03,
            distance_var_per_m: DEFAULT_Q
        }
    );
}

#[test]
fn a_turn_resets_and_steering_stops_the_sightings() {
    let cfg = TrunkOdometryConfig::default();
    let mut odo = Drive::new(1.0 / 1.004, 0.0).run(60.0, 8).odo;
    assert!(odo.estimate().is_some());
    let c = odo.drive(0.03, HEADING + 0.3, 0.0, 0.2, &cfg, DEFAULT_Q);
    assert!(
        odo.estimate().is_none(),
        "a new lane frame after a 17° heading change"
    );
    assert_eq!(
        c,
        Correction {
            distance_m: 0.03,
            distance_var_per_m: DEFAULT_Q
        }
    );
    let steering = Drive {
        steer: 0.2,
        ..Drive::new(1.0 / 1.004, 0.0)
    }
    .run(60.0, 8)
    .odo;
    assert!(steering.estimate().is_none() && steering.tracks.is_empty());
}

#[test]
fn disabled_hands_on_the_encoder_distance() {
    let mut odo = Drive::new(1.0 / 1.004, 0.0).run(60.0, 9).odo;
    let cfg = TrunkOdometryConfig {
        enabled: false,
        ..TrunkOdometryConfig::default()
    };
    assert_eq!(
        odo.drive(0.03, HEADING, 0.0, 0.0, &cfg, DEFAULT_Q),
        Correction {
            distance_m: 0.03,
            distance_var_per_m: DEFAULT_Q
        }
    );
}

#[test]
fn the_slip_of_a_wet_grade_is_recovered() {
    // Uphill on wet grass the encoder reports 4 % too much (4 m over 100 m): beyond the 3 %
    // once believed, and the early fits over the first metres are far off; the gate must not
    // let them reject what follows.
    let truth = 1.0 / 1.04;
    let out = Drive::new(truth, 0.0).run(100.0, 21);
    let e = out.odo.estimate().expect("an estimate after 100 m");
    println!(
        "{e:?}; encoder {:.3} m, corrected {:.3} m, true {:.3} m",
        out.encoder_m, out.corrected_m, out.true_m
    );
    assert!(
        (e.scale - truth).abs() < 1e-3,
        "scale {} vs {truth}",
        e.scale
    );
    assert!((out.encoder_m - out.true_m - 4.0).abs() < 0.05);
    // The first metres, before the fit is usable, keep their slip: 4 m cut to under 0.2 m.
    assert!(
        (out.corrected_m - out.true_m).abs() < 0.2,
        "corrected {} vs true {}",
        out.corrected_m,
        out.true_m
    );
}

#[test]
fn the_slip_just_after_a_turn_is_followed() {
    // On `steep` the encoder runs 5-7 % ahead for the first ten metres of a lane after a turn
    // and the scanner slices the two rows in bursts 2.7 m apart: the drift between bursts is
    // larger than the track gate unless the line's common shift is found.
    for seed in 30..34 {
        let out = Drive {
            entry_slip: 0.04,
            slice_s: 1.8,
            ..Drive::new(1.0 / 1.03, 0.0)
        }
        .run(40.0, seed);
        let (raw, corrected) = (out.encoder_m - out.true_m, out.corrected_m - out.true_m);
        println!("seed {seed}: encoder {raw:.3} m ahead, after correction {corrected:.3} m");
        assert!(raw > 1.5, "seed {seed}: {raw}");
        assert!(
            corrected.abs() < 0.15,
            "seed {seed}: {corrected} (encoder alone {raw})"
        );
    }
}

#[test]
fn a_pause_drops_the_lane_and_the_next_drive_starts_a_new_one() {
    let cfg = TrunkOdometryConfig::default();
    let mut odo = Drive::new(1.0 / 1.004, 0.0).run(60.0, 12).odo;
    assert!(odo.estimate().is_some());
    odo.pause();
    assert!(odo.estimate().is_none() && odo.tracks.is_empty() && odo.along_error().0 == 0.0);
    // Sightings while paused are ignored; the next increment sets a new lane frame and hands
    // on the encoder distance.
    odo.push_line([(Vec2::new(3.0, 2.5), SENSOR)], 1e-3);
    assert!(odo.tracks.is_empty());
    assert_eq!(
        odo.drive(0.03, HEADING, 0.0, 0.0, &cfg, DEFAULT_Q),
        Correction {
            distance_m: 0.03,
            distance_var_per_m: DEFAULT_Q
        }
    );
}

#[test]
fn non_finite_sightings_are_skipped() {
    let cfg = TrunkOdometryConfig::default();
    let mut odo = Drive::new(1.0 / 1.004, 0.0).run(30.0, 13).odo;
    let before = odo.along_error();
    odo.push_line(
        [
            (Vec2::new(f64::NAN, 2.5), SENSOR),
            (Vec2::new(3.0, f64::INFINITY), SENSOR),
        ],
        1e-3,
    );
    odo.push_line([(Vec2::new(3.0, 2.5), SENSOR)], f64::NAN);
    assert_eq!(odo.along_error(), before);
    let c = odo.drive(0.03, HEADING, 0.0, 0.0, &cfg, DEFAULT_Q);
    assert!(c.distance_m.is_finite() && c.distance_var_per_m.is_finite());
}

#[test]
fn a_step_in_the_localizers_heading_does_not_move_the_trunks() {
    // A row update turning the localizer's heading by 1.5° halfway down the lane: placed with
    // that heading, every trunk 2.5 m to the side would jump 6.5 cm along and read as slip;
    // with the open tracks turned along, the distance handed on moves by under a centimetre
    // (the rest of the lane is driven 1.5° off the placement's axis in this drive, whose true
    // heading does not change).
    let base = Drive {
        slip_sigma: 0.01,
        ..Drive::new(1.0 / 1.02, 0.0)
    };
    let a = base.run(60.0, 21);
    let b = Drive {
        heading_step: 1.5f64.to_radians(),
        ..base
    }
    .run(60.0, 21);
    assert!(
        (a.corrected_m - b.corrected_m).abs() < 0.01,
        "{} vs {}",
        a.corrected_m,
        b.corrected_m
    );
    assert!(
        (a.corrected_m - a.true_m).abs() < 0.05,
        "corrected {} true {}",
        a.corrected_m,
        a.true_m
    );
}

#[test]
fn nothing_on_the_driving_line_is_taken_for_a_trunk() {
    let mut odo = TrunkOdometry::new();
    let cfg = TrunkOdometryConfig::default();
    odo.drive(0.03, HEADING, 0.0, 0.0, &cfg, DEFAULT_Q);
    // Ground rising into the band 5 m ahead, 0.3 m off the line of travel.
    odo.push_line(
        [
            (Vec2::new(5.0, 0.3), SENSOR),
            (Vec2::new(5.0, -0.9), SENSOR),
        ],
        1e-3,
    );
    assert!(odo.tracks.is_empty());
    odo.push_line([(Vec2::new(5.0, 2.5), SENSOR)], 1e-3);
    assert_eq!(odo.tracks.len(), 1);
}

#[test]
fn a_line_drift_needs_three_distinct_trunks_to_agree() {
    let cfg = TrunkOdometryConfig::default();
    // Tracks at `xs` (2.5 m to the side), last seen 3 m of driving ago, so offsets up to the
    // 0.5 m cap are searched.
    let with_tracks = |xs: &[f64]| {
        let mut odo = TrunkOdometry::new();
        odo.drive(0.03, HEADING, 0.0, 0.0, &cfg, DEFAULT_Q);
        for &x in xs {
            odo.add_track(x, 1.0, 2.5, 4e-4, 0.0, 1);
        }
        odo
    };
    let sight = |x: f64| (x, 2.5, 1.0, 4e-4);
    // One trunk tracked twice (5 cm apart) and cut twice by a line 0.4 m further on: four
    // offsets within 7 cm of each other, but two sightings of two tracks behind them.
    let odo = with_tracks(&[10.0, 10.05]);
    assert_eq!(odo.line_shift(&[sight(10.40), sight(10.42)], 2, 3.0), 0.0);
    // Three trunks 1.2 m apart that all moved 0.4 m: their common drift.
    let odo = with_tracks(&[10.0, 11.2, 12.4]);
    assert!((odo.line_shift(&[sight(10.4), sight(11.6), sight(12.8)], 2, 3.0) - 0.4).abs() < 1e-9);
}

#[test]
fn the_localizer_is_told_how_well_the_slip_rate_is_known() {
    // Tracked, the along error is extrapolated with b between the lines that measure it, so
    // q_s carries b's variance over TRACKED_FOR_M: loose in a lane's first metres, where b is
    // still near its 4 % prior, tighter as the trunks pin it down (to the level its random
    // walk allows).
    let cfg = TrunkOdometryConfig::default();
    let q: Vec<f64> = [8.0, 20.0, 80.0]
        .iter()
        .map(|&m| Drive::new(1.0 / 1.004, 0.0).run(m, 3).last_q)
        .collect();
    println!("q after 8, 20, 80 m: {q:?}");
    let sb2 = |q: f64| (q - cfg.tracked_distance_var_per_m) / TRACKED_FOR_M;
    assert!(q[0] < DEFAULT_Q, "tracked after 8 m: {}", q[0]);
    assert!(q[0] > q[1] && q[1] > q[2], "{q:?}");
    // σ(b) of a few 10⁻³: above the tracked q_s by b's variance, not by the whole prior's.
    for (m, q) in [8, 20, 80].iter().zip(&q) {
        let sb = sb2(*q).max(0.0).sqrt();
        assert!(sb > 1e-3 && sb < 0.01, "σ(b) after {m} m: {sb}");
    }
}

#[test]
fn it_corrects_only_where_no_trunk_fix_came_for_a_few_metres() {
    let cfg = TrunkOdometryConfig::default();
    assert!(!cfg.with_map_trunks);
    assert!(!cfg.corrects(0.0), "just after a trunk fix");
    assert!(!cfg.corrects(TRUNK_FIX_GAP_M));
    assert!(cfg.corrects(TRUNK_FIX_GAP_M + 0.1));
    assert!(cfg.corrects(f64::INFINITY), "a map without trunks");
    let beside_map_trunks = TrunkOdometryConfig {
        with_map_trunks: true,
        ..cfg.clone()
    };
    assert!(beside_map_trunks.corrects(0.0));
    let off = TrunkOdometryConfig {
        enabled: false,
        with_map_trunks: true,
        ..cfg
    };
    assert!(!off.corrects(f64::INFINITY));
}
