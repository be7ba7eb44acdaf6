//! Tests of the map-based localizer: post, row and trunk updates on simulated drives.

use super::*;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64Mcg;
use std::f64::consts::PI;

/// The synthetic block: 8 tree rows at y = 5·i, 110 m long (x ∈ [0, 110]), taped posts 1 m
/// beyond the first and last tree.
const ROWS: usize = 8;
const W: f64 = 5.0;
const ROW_LEN: f64 = 110.0;
const POST_X: [f64; 2] = [-1.0, ROW_LEN + 1.0];
/// Mapping error of every post (1-σ per axis, m), also the map's ellipse.
const MAP_SIGMA_M: f64 = 0.03;
/// Wheelbase and lidar position of the simulated vehicle.
const L: f64 = 1.9;
const SENSOR: [f64; 3] = [1.2, 0.0, 0.0];
/// 1.5 m/s at 40 Hz.
const STEP_M: f64 = 0.0375;
const RANGE_LIMIT_M: f64 = 30.0;

fn gauss(rng: &mut Pcg64Mcg, sigma: f64) -> f64 {
    sigma * rng.sample::<f64, _>(StandardNormal)
}

/// True post positions (id 2i at the start side of row i, 2i + 1 at the end side) and the map
/// of them with a mapping error of `MAP_SIGMA_M`.
fn block(seed: u64) -> (Vec<Vec2>, BlockMap) {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let ys: Vec<f64> = (0..ROWS).map(|i| i as f64 * W).collect();
    let mut m = BlockMap::straight_rows(&ys, POST_X[0], POST_X[1], MAP_SIGMA_M);
    let mut truth = Vec::new();
    for l in &mut m.landmarks {
        let p = Vec2::new(l.position_m[0], l.position_m[1]);
        truth.push(p);
        l.position_m = [
            p.x + gauss(&mut rng, MAP_SIGMA_M),
            p.y + gauss(&mut rng, MAP_SIGMA_M),
        ];
    }
    (truth, m)
}

/// A row detection that puts the vehicle on its lane's centre line, heading along it.
fn centred_rows() -> RowObservation {
    RowObservation {
        lateral_offset_m: 0.0,
        heading_error_rad: 0.0,
        confidence: 0.9,
        row_width_m: None,
    }
}

fn config() -> LocalizerConfig {
    LocalizerConfig {
        wheelbase_m: L,
        sensor_pose: SENSOR,
        ..LocalizerConfig::default()
    }
}

/// The sighting of `post` from the true pose (x, y, θ), noise-free.
fn sight(pose: [f64; 3], post: Vec2) -> Sighting {
    let (c, s) = (pose[2].cos(), pose[2].sin());
    let ps = Vec2::new(
        pose[0] + c * SENSOR[0] - s * SENSOR[1],
        pose[1] + s * SENSOR[0] + c * SENSOR[1],
    );
    let d = post - ps;
    Sighting {
        range_m: d.norm(),
        bearing_rad: wrap_angle(d.y.atan2(d.x) - pose[2] - SENSOR[2]),
    }
}

/// Lane index of a y between the first and last tree row.
fn lane_of(y: f64) -> Option<usize> {
    let i = (y / W).floor();
    (0.0..(ROWS - 1) as f64).contains(&i).then_some(i as usize)
}

/// Simulation switches.
struct Scenario {
    cfg: LocalizerConfig,
    /// Distance after which no more measurements arrive (m).
    sensors_until_m: f64,
    seed: u64,
}

impl Scenario {
    fn new(seed: u64) -> Self {
        Scenario {
            cfg: config(),
            sensors_until_m: f64::INFINITY,
            seed,
        }
    }
}

/// One encoder step of the run.
struct Sample {
    truth: [f64; 3],
    est: PoseEstimate,
    /// Truth between the trees of a lane.
    in_rows: bool,
    /// A landmark update was applied in the last 0.2 s.
    post_fix: bool,
    /// Direction the errors are split along: the lane in rows, the heading elsewhere.
    direction: Vec2,
    health: Health,
    distance_m: f64,
}

impl Sample {
    fn error(&self) -> AlongAcross {
        along_across(
            self.est.position() - Vec2::new(self.truth[0], self.truth[1]),
            self.direction,
        )
    }
    fn nees(&self) -> f64 {
        let e = Vector3::new(
            self.est.x - self.truth[0],
            self.est.y - self.truth[1],
            wrap_angle(self.est.theta - self.truth[2]),
        );
        e.dot(&(self.est.covariance.try_inverse().unwrap() * e))
    }
}

struct Run {
    samples: Vec<Sample>,
    /// Associations with the post actually sighted, with another post, with clutter.
    right: usize,
    wrong: usize,
    clutter_used: usize,
    clutter_seen: usize,
    landmark_fixes: usize,
    row_fixes: usize,
}

/// Drives lane 0 from the start headland to the end headland (x = −8 → 116), a skip-row
/// headland turn of radius 5 m into lane 2, and lane 2 back to x = −8; the driver follows the
/// lane centre lines by pure pursuit (4 m look-ahead) with a slow steering wobble. The
/// drive encoder reads 0.5 % long with 0.3 mm noise per step, the steering encoder 0.2°
/// off with 0.1° noise; the wheels slip sideways 0.3 mm per step (1-σ). Every 0.1 s the
/// lidar (1.2 m ahead of the rear axle, 180° forward field) sights the posts within 30 m
/// (inside the trees only those of the lane's own two rows) with 2 cm / 0.17° noise, plus a
/// false reflector in 15 % of the scans; every 0.1 s inside the trees a row detection gives
/// the lane offset and heading error with 4 cm / 0.86° noise at confidence 0.8.
fn simulate(sc: &Scenario) -> Run {
    let (posts, map) = block(sc.seed);
    let mut rng = Pcg64Mcg::seed_from_u64(sc.seed.wrapping_mul(7919).wrapping_add(1));
    let mut t = [-8.0, 2.5, 0.0];
    let init = PoseEstimate::new(t[0] + 0.15, t[1] - 0.1, t[2] + 0.01, 0.2, 0.02);
    let mut loc = EkfLocalizer::new(&map, sc.cfg.clone(), init).unwrap();
    let mut run = Run {
        samples: Vec::new(),
        right: 0,
        wrong: 0,
        clutter_used: 0,
        clutter_seen: 0,
        landmark_fixes: 0,
        row_fixes: 0,
    };
    // Phase 0: lane 0 forward; 1: turn; 2: lane 2 back.
    let (mut phase, mut s, mut since_post) = (0, 0.0f64, usize::MAX);
    for step in 0usize.. {
        let pursuit = |t: &[f64; 3], y0: f64, dir: f64| {
            let target = Vec2::new(t[0] + dir * 4.0, y0) - Vec2::new(t[0], t[1]);
            let eta = target.y.atan2(target.x) - t[2];
            L * 2.0 * eta.sin() / 4.0
        };
        let alpha: f64 = match phase {
            0 if t[0] >= 116.0 => {
                phase = 1;
                L / 5.0
            }
            0 => pursuit(&t, 2.5, 1.0),
            1 if t[2] >= PI => {
                phase = 2;
                pursuit(&t, 12.5, -1.0)
            }
            1 => L / 5.0,
            _ if t[0] <= -8.0 => break,
            _ => pursuit(&t, 12.5, -1.0),
        };
        let alpha = (alpha
            + if phase == 1 {
                0.0
            } else {
                0.02 * (s / 6.0).sin()
            })
        .clamp(-0.5, 0.5);
        // Truth: the paper's model, plus sideways slip.
        let dth = alpha * STEP_M / L;
        let tm = t[2] + 0.5 * dth;
        let slip = gauss(&mut rng, 3e-4);
        t = [
            t[0] + STEP_M * tm.cos() - slip * tm.sin(),
            t[1] + STEP_M * tm.sin() + slip * tm.cos(),
            t[2] + dth,
        ];
        s += STEP_M;
        loc.predict(
            STEP_M * 1.005 + gauss(&mut rng, 3e-4),
            alpha + 0.2f64.to_radians() + gauss(&mut rng, 0.1f64.to_radians()),
        )
        .unwrap();

        let in_rows = (0.0..=ROW_LEN).contains(&t[0]) && lane_of(t[1]).is_some();
        let sensing = s <= sc.sensors_until_m;
        if sensing && step % 4 == 0 {
            let visible_rows = if in_rows {
                lane_of(t[1]).map(|l| [l, l + 1])
            } else {
                None
            };
            let mut group = Vec::new();
            let mut ids = Vec::new();
            for (id, p) in posts.iter().enumerate() {
                let z = sight(t, *p);
                let row = id / 2;
                if z.range_m <= RANGE_LIMIT_M
                    && z.bearing_rad.abs() <= PI / 2.0
                    && visible_rows.is_none_or(|r| r.contains(&row))
                {
                    group.push(Sighting {
                        range_m: z.range_m + gauss(&mut rng, 0.02),
                        bearing_rad: z.bearing_rad + gauss(&mut rng, 0.003),
                    });
                    ids.push(Some(id));
                }
            }
            if rng.random::<f64>() < 0.15 {
                let (r, b) = (rng.random_range(3.0..25.0), rng.random_range(-1.2..1.2));
                let q = Vec2::new(t[0] + r * (t[2] + b).cos(), t[1] + r * (t[2] + b).sin());
                if posts.iter().all(|p| (p - q).norm() > 1.5) {
                    group.push(sight(t, q));
                    ids.push(None);
                    run.clutter_seen += 1;
                }
            }
            let u = loc.update_landmarks(&group).unwrap();
            for a in &u.used {
                match ids[a.sighting] {
                    Some(id) if id == a.landmark => run.right += 1,
                    Some(_) => run.wrong += 1,
                    None => run.clutter_used += 1,
                }
            }
            if u.applied() {
                run.landmark_fixes += 1;
                since_post = 0;
            }
        }
        let dir = if t[2].cos() >= 0.0 {
            Vec2::x()
        } else {
            -Vec2::x()
        };
        if sensing && step % 4 == 2 && in_rows {
            let psi = wrap_angle(t[2] - dir.y.atan2(dir.x));
            if psi.abs() < 25f64.to_radians() {
                let centre = W * lane_of(t[1]).unwrap() as f64 + 0.5 * W;
                let lat = dir.x * (t[1] - centre);
                let obs = RowObservation {
                    lateral_offset_m: lat + gauss(&mut rng, 0.04),
                    heading_error_rad: psi + gauss(&mut rng, 0.015),
                    confidence: 0.8,
                    row_width_m: None,
                };
                if loc.update_row(&obs).unwrap().applied() {
                    run.row_fixes += 1;
                }
            }
        }
        since_post = since_post.saturating_add(1);
        let direction = if in_rows {
            dir
        } else {
            Vec2::new(t[2].cos(), t[2].sin())
        };
        run.samples.push(Sample {
            truth: [t[0], t[1], wrap_angle(t[2])],
            est: loc.estimate(),
            in_rows,
            post_fix: since_post <= 8,
            direction,
            health: loc.health(),
            distance_m: s,
        });
    }
    run
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn max(v: impl IntoIterator<Item = f64>) -> f64 {
    v.into_iter().fold(0.0, f64::max)
}

struct Figures {
    lateral_median_rows: f64,
    lateral_max: f64,
    longitudinal_median_posts: f64,
    longitudinal_median_all: f64,
    longitudinal_max: f64,
    nees_mean: f64,
    nees_over_99: f64,
}

fn figures(run: &Run) -> Figures {
    let e: Vec<AlongAcross> = run.samples.iter().map(Sample::error).collect();
    let nees: Vec<f64> = run.samples.iter().map(Sample::nees).collect();
    let pick = |f: &dyn Fn(&Sample) -> bool, g: &dyn Fn(&AlongAcross) -> f64| {
        run.samples
            .iter()
            .zip(&e)
            .filter(|(s, _)| f(s))
            .map(|(_, e)| g(e).abs())
            .collect::<Vec<_>>()
    };
    Figures {
        lateral_median_rows: median(pick(&|s| s.in_rows, &|e| e.lateral_m)),
        lateral_max: max(pick(&|_| true, &|e| e.lateral_m)),
        longitudinal_median_posts: median(pick(&|s| s.post_fix, &|e| e.longitudinal_m)),
        longitudinal_median_all: median(pick(&|_| true, &|e| e.longitudinal_m)),
        longitudinal_max: max(pick(&|_| true, &|e| e.longitudinal_m)),
        nees_mean: nees.iter().sum::<f64>() / nees.len() as f64,
        // χ²₃(0.99) = 11.34.
        nees_over_99: nees.iter().filter(|&&n| n > 11.345).count() as f64 / nees.len() as f64,
    }
}

fn print(name: &str, run: &Run, f: &Figures) {
    println!(
        "{name}: {} steps, {:.0} m; lateral median in rows {:.3} m, max {:.3} m; longitudinal median with posts in view {:.3} m, overall {:.3} m, max {:.3} m; NEES mean {:.2}, above χ²₃(0.99) {:.1} %; landmark fixes {}, row fixes {}; associations right {}, wrong {}, clutter used {} of {}",
        run.samples.len(),
        run.samples.last().unwrap().distance_m,
        f.lateral_median_rows,
        f.lateral_max,
        f.longitudinal_median_posts,
        f.longitudinal_median_all,
        f.longitudinal_max,
        f.nees_mean,
        100.0 * f.nees_over_99,
        run.landmark_fixes,
        run.row_fixes,
        run.right,
        run.wrong,
        run.clutter_used,
        run.clutter_seen
    );
}

#[test]
fn drives_a_lane_and_a_headland_turn_within_the_paper_errors() {
    for seed in [1, 2, 3] {
        let run = simulate(&Scenario::new(seed));
        let f = figures(&run);
        print(&format!("seed {seed}"), &run, &f);
        assert!(
            f.lateral_median_rows < 0.05,
            "lateral median {}",
            f.lateral_median_rows
        );
        assert!(
            f.longitudinal_median_posts < 0.10,
            "longitudinal median near the posts {}",
            f.longitudinal_median_posts
        );
        assert!(
            f.longitudinal_median_all < 0.30 && f.longitudinal_max < 0.80,
            "longitudinal median {} max {}",
            f.longitudinal_median_all,
            f.longitudinal_max
        );
        assert!(f.lateral_max < 0.50, "lateral max {}", f.lateral_max);
        assert!(
            f.nees_mean > 0.5 && f.nees_mean < 6.0,
            "NEES mean {}",
            f.nees_mean
        );
        assert!(
            f.nees_over_99 < 0.05,
            "NEES above the 99 % bound {} of the time",
            f.nees_over_99
        );
        assert_eq!(
            (run.wrong, run.clutter_used),
            (0, 0),
            "every association with the post actually sighted"
        );
        assert!(run.clutter_seen > 10 && run.right > 1000);
        assert!(
            run.samples.iter().all(|s| !s.health.is_lost()),
            "never lost"
        );
    }
}

#[test]
fn the_papers_two_landmark_rule_also_localizes() {
    let paper = simulate(&Scenario {
        cfg: LocalizerConfig {
            allow_single_landmark: false,
            ..config()
        },
        ..Scenario::new(1)
    });
    let ours = simulate(&Scenario::new(1));
    let (fp, fo) = (figures(&paper), figures(&ours));
    print("two-landmark rule", &paper, &fp);
    assert!(fp.longitudinal_max < 0.80 && fp.lateral_median_rows < 0.05);
    assert!(
        paper.landmark_fixes < ours.landmark_fixes,
        "single sightings add fixes"
    );
    assert!(fo.longitudinal_median_all <= fp.longitudinal_median_all + 0.01);
}

#[test]
fn same_seed_gives_the_same_estimate() {
    let (a, b) = (simulate(&Scenario::new(4)), simulate(&Scenario::new(4)));
    assert_eq!(a.samples.len(), b.samples.len());
    assert!(a
        .samples
        .iter()
        .zip(&b.samples)
        .all(|(x, y)| x.est == y.est));
}

#[test]
fn lost_when_measurements_stop() {
    let run = simulate(&Scenario {
        sensors_until_m: 30.0,
        ..Scenario::new(5)
    });
    assert!(run
        .samples
        .iter()
        .filter(|s| s.distance_m <= 30.0)
        .all(|s| s.health == Health::Ok));
    let lost = run
        .samples
        .iter()
        .find(|s| s.health.is_lost())
        .expect("raised Lost");
    let reason = lost.health.reason().unwrap();
    println!(
        "lost {:.1} m after the last measurement: {reason}",
        lost.distance_m - 30.0
    );
    assert!(
        reason.contains("1-sigma") && reason.contains("since the last fix"),
        "{reason}"
    );
    assert!(
        lost.distance_m > 40.0 && lost.distance_m < 150.0,
        "lost at {} m",
        lost.distance_m
    );
    let degraded = run
        .samples
        .iter()
        .position(|s| matches!(s.health, Health::Degraded { .. }))
        .unwrap();
    assert!(
        run.samples[degraded].distance_m < lost.distance_m,
        "degraded before lost"
    );
    // Lost is latched.
    let i = run.samples.iter().position(|s| s.health.is_lost()).unwrap();
    assert!(run.samples[i..].iter().all(|s| s.health.is_lost()));
}

/// A localizer in lane 1 (y = 7.5) at x = 95, heading +x, with a 1-σ of `sigma` m.
fn at(x: f64, y: f64, theta: f64, sigma: f64) -> (Vec<Vec2>, EkfLocalizer) {
    let (posts, map) = block(9);
    let loc =
        EkfLocalizer::new(&map, config(), PoseEstimate::new(x, y, theta, sigma, 0.01)).unwrap();
    (posts, loc)
}

#[test]
fn clutter_far_from_every_post_does_not_make_the_filter_lost() {
    // A sign 8 m beside the headland seen on 40 scan lines in a row, no post in view: each
    // update is rejected, none counts towards Lost.
    let (_, mut loc) = at(50.0, 7.5, 0.0, 0.05);
    let sign = Sighting {
        range_m: 8.0,
        bearing_rad: 1.2,
    };
    for _ in 0..40 {
        let u = loc.update_landmarks(&[sign]).unwrap();
        assert!(!u.applied());
    }
    assert_eq!(loc.health(), Health::Ok);
}

#[test]
fn consistent_row_detections_widen_an_overconfident_estimate() {
    // The estimate sits 0.35 m off the lane's centre line with σ 3 cm; every detection says
    // so. The first five are gated out, then the covariance is widened and they are fused.
    let (_, mut loc) = at(50.0, 7.5, 0.0, 0.03);
    let truth = RowObservation {
        lateral_offset_m: -0.35,
        heading_error_rad: 0.0,
        confidence: 1.0,
        row_width_m: Some(5.0),
    };
    let mut applied = Vec::new();
    for _ in 0..10 {
        applied.push(loc.update_row(&truth).unwrap().applied());
    }
    assert_eq!(&applied[..4], &[false; 4], "{applied:?}");
    assert!(applied[5..].iter().all(|a| *a), "{applied:?}");
    assert_eq!(loc.health(), Health::Ok);
    let lane = loc.lane_at(loc.estimate().position()).unwrap();
    let off = along_across(
        loc.estimate().position() - lane.start,
        lane.end - lane.start,
    )
    .lateral_m;
    assert!((off + 0.35).abs() < 0.05, "offset {off:.3}");
}

#[test]
fn posts_seen_consistently_outside_the_gate_widen_an_overconfident_estimate() {
    // The estimate's heading is 2.5° off the truth with σ 0.57° (a turn whose yaw the
    // encoder over-counted): the far row-end posts of lanes 1 and 2 fall outside the gate,
    // until six groups in a row have missed them and the covariance is widened.
    let (posts, mut loc) = at(95.0, 7.5, 0.0, 0.05);
    let truth = [95.0, 7.5, -2.5f64.to_radians()];
    let far: Vec<Vec2> = posts
        .iter()
        .copied()
        .filter(|p| p.x > 100.0 && (p.y - 7.5).abs() < 6.0)
        .collect();
    assert_eq!(far.len(), 2);
    let group: Vec<Sighting> = far.iter().map(|&p| sight(truth, p)).collect();
    let first = loc.update_landmarks(&group).unwrap();
    assert!(!first.applied());
    assert!(first.rejected.iter().all(|(_, r)| matches!(r, Rejection::NoLandmarkInGate { nearest: Some((_, d2)) } if *d2 > CHI2_2_99 && *d2 <= 50.0)), "{:?}", first.rejected);
    let mut applied = vec![false];
    for _ in 0..7 {
        applied.push(loc.update_landmarks(&group).unwrap().applied());
    }
    assert_eq!(&applied[..5], &[false; 5], "{applied:?}");
    assert!(applied[6..].iter().all(|a| *a), "{applied:?}");
    assert!(
        (loc.estimate().theta - truth[2]).abs() < 0.5f64.to_radians(),
        "heading {}",
        loc.estimate().theta.to_degrees()
    );
    // One post alone (a single reflector, always the same nearest post) never widens it.
    let (_, mut loc) = at(95.0, 7.5, 0.0, 0.05);
    for _ in 0..20 {
        assert!(!loc.update_landmarks(&group[..1]).unwrap().applied());
        assert!(
            loc.near_misses.len() <= loc.cfg.landmark_reset_after,
            "only the last groups are kept"
        );
    }
}

#[test]
fn row_detections_of_the_wrong_width_are_ignored_not_counted() {
    // A detector locked onto a hump in the trunk band: rows 2 m apart in a 5 m lane.
    let (_, mut loc) = at(50.0, 7.5, 0.0, 0.05);
    let before = loc.estimate();
    let narrow = RowObservation {
        lateral_offset_m: 0.9,
        heading_error_rad: 0.0,
        confidence: 1.0,
        row_width_m: Some(2.0),
    };
    for _ in 0..40 {
        let u = loc.update_row(&narrow).unwrap();
        assert!(
            matches!(u.rejection, Some(Rejection::RowWidth { .. })),
            "{u:?}"
        );
    }
    assert_eq!(loc.health(), Health::Ok);
    assert_eq!(loc.estimate(), before);
}

#[test]
fn many_rejected_updates_are_lost() {
    let (_, mut loc) = at(50.0, 7.5, 0.0, 0.05);
    let before = loc.estimate();
    let wrong = RowObservation {
        lateral_offset_m: 2.0,
        heading_error_rad: 0.0,
        confidence: 1.0,
        row_width_m: None,
    };
    for k in 1..=25 {
        let u = loc.update_row(&wrong).unwrap();
        assert!(
            matches!(u.rejection, Some(Rejection::RowGate { lane: 1, .. })),
            "{u:?}"
        );
        match k {
            1..=4 => assert_eq!(loc.health(), Health::Ok),
            5..=24 => assert!(matches!(loc.health(), Health::Degraded { .. })),
            _ => {}
        }
    }
    let h = loc.health();
    assert!(
        h.is_lost()
            && h.reason()
                .unwrap()
                .contains("25 consecutive updates rejected"),
        "{h:?}"
    );
    assert!(h.reason().unwrap().contains("lane 1"), "{h:?}");
    assert_eq!(
        loc.estimate(),
        before,
        "rejected updates leave the pose alone"
    );
    loc.reinitialize(before).unwrap();
    assert_eq!(loc.health(), Health::Ok);
}

#[test]
fn gate_rejects_a_false_reflector_and_a_wrong_lane() {
    let (posts, mut loc) = at(95.0, 7.5, 0.0, 0.1);
    let truth = [95.0, 7.5, 0.0];
    let before = loc.estimate();
    // A reflector halfway between the end posts of rows 1 and 2, 2.5 m from each.
    let u = loc
        .update_landmarks(&[sight(truth, Vec2::new(111.0, 7.5))])
        .unwrap();
    assert!(
        !u.applied()
            && matches!(
                u.rejected[0].1,
                Rejection::NoLandmarkInGate { nearest: Some(_) }
            ),
        "{u:?}"
    );
    assert_eq!(loc.estimate(), before);
    // The post of row 2 seen from half a row (2.5 m) to the right of the estimate: it would
    // pull the estimate 2.5 m sideways, and matches no post.
    let u = loc
        .update_landmarks(&[sight([95.0, 5.0, 0.0], posts[5])])
        .unwrap();
    assert!(
        !u.applied() && matches!(u.rejected[0].1, Rejection::NoLandmarkInGate { .. }),
        "{u:?}"
    );
    assert_eq!(loc.estimate(), before);
    // Truth in lane 2's centre, the estimate 1 m off lane 1's centre toward row 2: the
    // detection (0 m offset in its lane) is inconsistent with lane 1.
    let (_, mut loc) = at(50.0, 8.5, 0.0, 0.1);
    let u = loc.update_row(&centred_rows()).unwrap();
    assert!(
        matches!(u.rejection, Some(Rejection::RowGate { lane: 1, .. })),
        "{u:?}"
    );
    // In the headland no lane applies, and a low confidence is ignored.
    let (_, mut loc) = at(116.0, 7.5, PI / 2.0, 0.1);
    assert_eq!(
        loc.update_row(&RowObservation {
            lateral_offset_m: 0.0,
            heading_error_rad: 0.0,
            confidence: 0.9,
            row_width_m: None
        })
        .unwrap()
        .rejection,
        Some(Rejection::NotInLane)
    );
    let u = loc
        .update_row(&RowObservation {
            lateral_offset_m: 0.0,
            heading_error_rad: 0.0,
            confidence: 0.05,
            row_width_m: None,
        })
        .unwrap();
    assert!(matches!(u.rejection, Some(Rejection::LowConfidence { .. })));
    assert_eq!(loc.health(), Health::Ok, "neither counts as a rejection");
}

#[test]
fn ambiguous_and_contested_sightings_are_rejected() {
    let truth = [95.0, 7.5, 0.0];
    // With a 4 m 1-σ the posts of rows 1, 2 (5 m apart) both fall in the gate.
    let (posts, mut loc) = at(95.0, 7.5, 0.0, 4.0);
    let u = loc.update_landmarks(&[sight(truth, posts[5])]).unwrap();
    match &u.rejected[..] {
        [(0, Rejection::Ambiguous { ids, .. })] => assert!(
            ids.contains(&5) && ids.iter().any(|&i| i == 3 || i == 7),
            "{ids:?}"
        ),
        r => panic!("{r:?}"),
    }
    // Two sightings claiming the same post are both dropped; the third is used.
    let (posts, mut loc) = at(95.0, 7.5, 0.0, 0.1);
    let z = sight(truth, posts[3]);
    let u = loc
        .update_landmarks(&[
            z,
            Sighting {
                range_m: z.range_m + 0.05,
                ..z
            },
            sight(truth, posts[5]),
        ])
        .unwrap();
    assert_eq!(
        u.rejected.iter().map(|(i, _)| *i).collect::<Vec<_>>(),
        vec![0, 1]
    );
    assert!(u
        .rejected
        .iter()
        .all(|(_, r)| *r == Rejection::Contested { landmark: 3 }));
    assert_eq!(
        u.used
            .iter()
            .map(|a| (a.sighting, a.landmark))
            .collect::<Vec<_>>(),
        vec![(2, 5)]
    );
}

#[test]
fn two_sightings_each_nearest_one_post_are_fused_though_both_posts_are_in_their_gates() {
    // Heading σ 8° after a long turn, 1-σ 0.4 m: at 15 m the posts 5 m apart are both in
    // each sighting's gate, but each sighting is far nearer one of them.
    let truth = [95.0, 7.5, 0.0];
    let (posts, mut loc) = at(95.0, 7.5, 0.0, 0.4);
    loc.p[(2, 2)] = 8f64.to_radians().powi(2);
    let pair = [sight(truth, posts[3]), sight(truth, posts[5])];
    let u = loc.update_landmarks(&pair).unwrap();
    assert_eq!(
        u.used.iter().map(|a| a.landmark).collect::<Vec<_>>(),
        vec![3, 5],
        "{:?}",
        u.rejected
    );
    // Alone, the same sighting stays ambiguous.
    let (posts, mut loc) = at(95.0, 7.5, 0.0, 0.4);
    loc.p[(2, 2)] = 8f64.to_radians().powi(2);
    let u = loc.update_landmarks(&[sight(truth, posts[3])]).unwrap();
    assert!(
        !u.applied() && matches!(u.rejected[..], [(0, Rejection::Ambiguous { .. })]),
        "{:?}",
        u.rejected
    );
}

#[test]
fn a_single_landmark_corrects_only_when_well_separated() {
    let truth = [95.0, 7.5, 0.0];
    // Estimate 0.4 m ahead of the truth, 1-σ 0.3 m: the next post is d² ≈ 280 away.
    let (posts, mut loc) = at(95.4, 7.5, 0.0, 0.3);
    let u = loc.update_landmarks(&[sight(truth, posts[3])]).unwrap();
    assert_eq!(u.used.len(), 1);
    assert_eq!(u.used[0].landmark, 3);
    assert!(
        (loc.estimate().x - 95.0).abs() < 0.1,
        "{:?}",
        loc.estimate()
    );
    // The paper's rule: no single-landmark correction.
    let (posts, mut loc) = at(95.4, 7.5, 0.0, 0.3);
    loc.cfg.allow_single_landmark = false;
    let u = loc.update_landmarks(&[sight(truth, posts[3])]).unwrap();
    assert_eq!(u.rejected, vec![(0, Rejection::SingleDisabled)]);
    assert_eq!(loc.estimate().x, 95.4);
    // With a 1.2 m 1-σ the next post is outside the gate but not by enough.
    let (posts, mut loc) = at(95.0, 7.5, 0.0, 1.2);
    let u = loc.update_landmarks(&[sight(truth, posts[3])]).unwrap();
    assert!(
        matches!(u.rejected[..], [(0, Rejection::SingleNotSeparated { landmark: 3, next_d2 })] if next_d2 > CHI2_2_99 && next_d2 < 50.0),
        "{u:?}"
    );
}

#[test]
fn a_joint_update_uses_every_associated_sighting() {
    let truth = [95.0, 7.5, 0.0];
    let (posts, mut one) = at(95.0, 7.5, 0.0, 0.3);
    let mut two = one.clone();
    one.update_landmarks(&[sight(truth, posts[3])]).unwrap();
    let u = two
        .update_landmarks(&[sight(truth, posts[3]), sight(truth, posts[5])])
        .unwrap();
    assert_eq!(
        u.used.iter().map(|a| a.landmark).collect::<Vec<_>>(),
        vec![3, 5]
    );
    assert!(
        u.nis.unwrap() < chi2_99(4),
        "noise-free sightings, mapping error only"
    );
    let lat = |l: &EkfLocalizer| l.estimate().sigma_along_across(Vec2::x()).lateral_m;
    assert!(
        lat(&two) < 0.9 * lat(&one),
        "two posts fix the lateral better: {} vs {}",
        lat(&two),
        lat(&one)
    );
    assert!(two.estimate().heading_sigma_rad() < one.estimate().heading_sigma_rad());
}

#[test]
fn a_whole_lane_error_is_invisible_to_rows() {
    // Truth at lane 2's centre, the estimate at lane 1's: the detection (0 m offset) agrees
    // with the wrong lane and is accepted. Only the posts reveal the error.
    let (posts, mut loc) = at(60.0, 7.5, 0.0, 0.1);
    let u = loc.update_row(&centred_rows()).unwrap();
    assert!(u.applied() && u.lane == Some(1));
    assert!(
        (loc.estimate().y - 7.5).abs() < 0.05,
        "{:?}",
        loc.estimate()
    );
    let z = sight([60.0, 12.5, 0.0], posts[5]);
    assert!(
        z.range_m > RANGE_LIMIT_M,
        "the posts are out of reach mid-row"
    );
}

#[test]
fn rows_are_measured_from_a_bowed_lanes_curved_centre_line() {
    // Every row bows 0.8 m to the left of start → end. A vehicle on lane 1's curved centre
    // line, heading along it, sees the rows at 0 m and 0 rad: the update keeps it there,
    // where the straight chord's centre line would pull it 0.6-0.8 m across.
    let (_, mut map) = block(9);
    for r in &mut map.rows {
        r.bow_m = 0.8;
    }
    let init = |map: &BlockMap, x: f64, y: f64, th: f64| {
        EkfLocalizer::new(map, config(), PoseEstimate::new(x, y, th, 0.3, 0.05)).unwrap()
    };
    let lane = *init(&map, 50.0, 7.5, 0.0).lanes().nth(1).unwrap();
    let (u, len) = (lane.direction(), lane.length());
    let n = Vec2::new(-u.y, u.x);
    for (t, forward) in [(0.5, true), (0.25, true), (0.7, false)] {
        let along = t * len;
        let p = lane.start + u * along + n * lane.centre_offset(along);
        let tangent = u + n * lane.centre_slope(along);
        let th = tangent.y.atan2(tangent.x) + if forward { 0.0 } else { PI };
        let mut loc = init(&map, p.x, p.y, th);
        let upd = loc.update_row(&centred_rows()).unwrap();
        assert!(upd.applied() && upd.lane == Some(1), "{upd:?}");
        let e = loc.estimate();
        assert!(
            (e.position() - p).norm() < 1e-6,
            "t = {t}: {e:?} against {p:?}"
        );
        assert!(
            wrap_angle(e.theta - th).abs() < 1e-6,
            "t = {t}: heading {}",
            e.theta
        );
    }
    // The same detection on the straight map moves the estimate toward the chord.
    for r in &mut map.rows {
        r.bow_m = 0.0;
    }
    let mut loc = init(&map, lane.start.x + 0.5 * len * u.x, 8.3, 0.0);
    loc.update_row(&centred_rows()).unwrap();
    assert!(loc.estimate().y < 8.0, "{:?}", loc.estimate());
}

#[test]
fn observation_jacobians_match_finite_differences() {
    let (_, mut loc) = at(95.0, 7.5, 0.3, 0.1);
    loc.cfg.sensor_pose = [1.2, -0.3, 0.1];
    let m = Vector2::new(111.0, 10.0);
    let (h0, hx, hm) = loc.observe(&m).unwrap();
    let eps = 1e-6;
    for k in 0..3 {
        let mut l2 = loc.clone();
        l2.x[k] += eps;
        let col = (l2.observe(&m).unwrap().0 - h0) / eps;
        assert!(
            (col - hx.column(k)).norm() < 1e-5,
            "state {k}: {col} vs {}",
            hx.column(k)
        );
    }
    for k in 0..2 {
        let mut m2 = m;
        m2[k] += eps;
        let col = (loc.observe(&m2).unwrap().0 - h0) / eps;
        assert!((col - hm.column(k)).norm() < 1e-5, "landmark {k}");
    }
}

#[test]
fn predict_follows_the_papers_model() {
    // A full circle at α = 0.38 rad (R = L/α = 5 m) comes back to the start, covariance up.
    let (_, mut loc) = at(-8.0, 2.5, 0.0, 0.01);
    let n = 1000;
    let alpha = L / 5.0;
    for _ in 0..n {
        loc.predict(2.0 * PI * 5.0 / n as f64, alpha).unwrap();
    }
    let e = loc.estimate();
    assert!(
        (e.x + 8.0).abs() < 1e-3 && (e.y - 2.5).abs() < 1e-3 && e.theta.abs() < 1e-9,
        "{e:?}"
    );
    assert!(e.position_sigma_m() > 0.1);
    // Reversing undoes a straight move.
    let (_, mut loc) = at(10.0, 2.5, 0.0, 0.01);
    loc.predict(3.0, 0.0).unwrap();
    loc.predict(-3.0, 0.0).unwrap();
    assert!((loc.estimate().x - 10.0).abs() < 1e-12);
}

#[test]
fn side_slip_moves_the_pose_sideways_and_its_jacobian_matches() {
    // Heading +y, 1 m ahead and 0.03 m to the right (the low side of a cross slope).
    let (_, mut loc) = at(50.0, 7.5, PI / 2.0, 0.01);
    loc.predict_with_side_slip(1.0, 0.0, 1e-3, -0.03).unwrap();
    let e = loc.estimate();
    assert!(
        (e.x - 50.03).abs() < 1e-12
            && (e.y - 8.5).abs() < 1e-12
            && (e.theta - PI / 2.0).abs() < 1e-12,
        "{e:?}"
    );
    // The heading's lever arm acts through the side step too: with heading variance σ²θ
    // the x–θ covariance gains −lat·σ²θ, the y–θ one is unchanged (heading +x).
    let (_, mut a) = at(50.0, 7.5, 0.0, 0.01);
    let (_, mut b) = at(50.0, 7.5, 0.0, 0.01);
    a.predict_with_side_slip(2.0, 0.0, 0.0, 0.5).unwrap();
    b.predict_with_side_slip(2.0, 0.0, 0.0, 0.0).unwrap();
    let (pa, pb) = (a.estimate().covariance, b.estimate().covariance);
    assert!(
        (pa[(0, 2)] - (pb[(0, 2)] - 0.5 * 1e-4)).abs() < 1e-9,
        "{pa} {pb}"
    );
    assert!((pa[(1, 2)] - pb[(1, 2)]).abs() < 1e-12);
    assert!(
        matches!(a.predict_with_side_slip(1.0, 0.0, 1e-3, f64::NAN), Err(LocalizationError::NonFinite { ref input, .. }) if input == "lateral_m")
    );
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let (_, mut loc) = at(50.0, 7.5, 0.0, 0.1);
    let before = loc.estimate();
    assert!(
        matches!(loc.predict(f64::NAN, 0.0), Err(LocalizationError::NonFinite { ref input, .. }) if input == "distance_m")
    );
    assert!(
        matches!(loc.predict(0.1, f64::INFINITY), Err(LocalizationError::NonFinite { ref input, .. }) if input == "steer_rad")
    );
    assert!(matches!(
        loc.predict(0.1, 2.0),
        Err(LocalizationError::OutOfRange { .. })
    ));
    let ok = Sighting {
        range_m: 10.0,
        bearing_rad: 0.0,
    };
    let e = loc
        .update_landmarks(&[
            ok,
            Sighting {
                range_m: 10.0,
                bearing_rad: f64::NAN,
            },
        ])
        .unwrap_err();
    assert_eq!(e.to_string(), "sighting[1].bearing_rad is not finite: NaN");
    assert!(matches!(
        loc.update_landmarks(&[Sighting {
            range_m: -1.0,
            bearing_rad: 0.0
        }]),
        Err(LocalizationError::OutOfRange { .. })
    ));
    let row = RowObservation {
        lateral_offset_m: f64::NEG_INFINITY,
        heading_error_rad: 0.0,
        confidence: 1.0,
        row_width_m: None,
    };
    assert!(loc
        .update_row(&row)
        .unwrap_err()
        .to_string()
        .contains("row.lateral_offset_m"));
    assert!(loc
        .update_row(&RowObservation {
            lateral_offset_m: 0.0,
            confidence: 1.5,
            ..row
        })
        .is_err());
    assert!(loc
        .update_row(&RowObservation {
            lateral_offset_m: 0.0,
            row_width_m: Some(f64::NAN),
            ..row
        })
        .unwrap_err()
        .to_string()
        .contains("row.row_width_m"));
    assert_eq!(loc.estimate(), before, "nothing changed");
    assert_eq!(loc.health(), Health::Ok);
    let mut bad = before;
    bad.covariance[(1, 1)] = f64::NAN;
    assert!(loc
        .reinitialize(bad)
        .unwrap_err()
        .to_string()
        .contains("pose.covariance[4]"));
    bad.covariance[(1, 1)] = -1.0;
    assert!(matches!(
        loc.reinitialize(bad),
        Err(LocalizationError::OutOfRange { .. })
    ));
    assert_eq!(loc.estimate(), before);
    // Config and map errors name what is wrong.
    let (_, mut map) = block(9);
    let e = EkfLocalizer::new(
        &map,
        LocalizerConfig {
            wheelbase_m: 0.0,
            ..config()
        },
        before,
    )
    .unwrap_err();
    assert!(e.to_string().contains("wheelbase_m"), "{e}");
    let e = EkfLocalizer::new(
        &map,
        LocalizerConfig {
            ambiguity_ratio: 0.5,
            ..config()
        },
        before,
    )
    .unwrap_err();
    assert!(e.to_string().contains("ambiguity_ratio"), "{e}");
    map.landmarks[3].covariance_m2[0] = f64::NAN;
    assert!(EkfLocalizer::new(&map, config(), before)
        .unwrap_err()
        .to_string()
        .contains("landmark 3"));
    map.rows.truncate(1);
    assert!(matches!(
        EkfLocalizer::new(&map, config(), before),
        Err(LocalizationError::Map(_))
    ));
}

#[test]
fn along_and_across_a_lane() {
    let e = PoseEstimate {
        covariance: Matrix3::new(0.09, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.001),
        ..PoseEstimate::new(0.0, 0.0, 0.0, 1.0, 1.0)
    };
    let s = e.sigma_along_across(Vec2::new(-1.0, 0.0));
    assert!((s.longitudinal_m - 0.3).abs() < 1e-12 && (s.lateral_m - 0.1).abs() < 1e-12);
    assert!((e.position_sigma_m() - 0.3).abs() < 1e-12);
    let a = along_across(Vec2::new(0.0, 1.0), Vec2::new(1.0, 0.0));
    assert_eq!((a.longitudinal_m, a.lateral_m), (0.0, 1.0));
}
