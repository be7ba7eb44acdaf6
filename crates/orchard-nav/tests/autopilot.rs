//! The autopilot fed synthetic messages: encoder increments move the estimate by the paper's
//! model, a horizontal scan line over two taped posts corrects it, a person in the corridor
//! stops it with the numbers, and bad or missing inputs stop it with a reason.

use orchard_core::{Stamp, Vec2};
use orchard_io::map::BlockMap;
use orchard_io::ros::{
    Header, JointState, LaserScan, Quaternion, TFMessage, Transform, TransformStamped, Vector3,
};
use orchard_nav::autopilot::{Autopilot, AutopilotConfig, PilotCommand, PilotEvent};
use orchard_nav::localization::PoseEstimate;

const T0: u64 = 1_700_000_000_000_000_000;
const MS: u64 = 1_000_000;
const ROWS: usize = 5;
const W: f64 = 5.0;
const POST_X: [f64; 2] = [-1.0, 31.0];
/// Lidar mount on the vehicle (x, z).
const MOUNT: [f64; 2] = [2.3, 0.5];
const BEAMS: usize = 721;
const BEAM_DT: f64 = 1.0 / (40.0 * 1440.0);

/// Posts 2i (start side) and 2i + 1 (end side) of tree row i at y = 5·i.
fn post(id: usize) -> Vec2 {
    Vec2::new(POST_X[id % 2], (id / 2) as f64 * W)
}

fn map() -> BlockMap {
    let ys: Vec<f64> = (0..ROWS).map(|i| i as f64 * W).collect();
    BlockMap::straight_rows(&ys, POST_X[0], POST_X[1], 0.02)
}

fn config() -> AutopilotConfig {
    AutopilotConfig::new(8.0)
}

/// The lane the route starts in.
fn first_lane() -> usize {
    let cfg = config();
    let lanes = orchard_nav::lanes_from_map(&map()).unwrap();
    orchard_nav::plan_coverage(&lanes, &cfg.vehicle, &cfg.coverage)
        .unwrap()
        .order[0]
}

/// An autopilot whose estimate starts at (x, y, θ) with the given 1-σ.
fn pilot(x: f64, y: f64, sigma: f64) -> Autopilot {
    let mut ap =
        Autopilot::new(&map(), config(), PoseEstimate::new(x, y, 0.0, sigma, 0.01)).unwrap();
    ap.on_static_tf(&tf());
    ap
}

fn header(t: u64, frame: &str) -> Header {
    Header::new(Stamp(t), frame)
}

fn tf() -> TFMessage {
    TFMessage {
        transforms: vec![TransformStamped {
            header: header(T0, "base_link"),
            child_frame_id: "lidar_mount".into(),
            transform: Transform {
                translation: Vector3 {
                    x: MOUNT[0],
                    y: 0.0,
                    z: MOUNT[1],
                },
                rotation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                },
            },
        }],
    }
}

fn joints(t: u64, wheel: f64, steer: f64) -> JointState {
    JointState {
        header: header(t, "base_link"),
        name: vec!["rear_wheel_joint".into(), "steering_joint".into()],
        position: vec![wheel, steer],
        velocity: vec![0.0, 0.0],
        effort: vec![],
    }
}

fn motor(t: u64, angle: f64) -> JointState {
    JointState {
        header: header(t, "lidar_mount"),
        name: vec!["lidar_motor_joint".into()],
        position: vec![angle],
        velocity: vec![0.0],
        effort: vec![],
    }
}

/// A circle in the scan plane: centre, radius, intensity.
type Circle = (Vec2, f64, f32);

/// A horizontal scan line (motor at 0) from the vehicle at (x, y, heading 0) over `circles`.
fn scan(t: u64, x: f64, y: f64, circles: &[Circle]) -> LaserScan {
    let o = Vec2::new(x + MOUNT[0], y);
    let (mut ranges, mut intensities) = (Vec::new(), Vec::new());
    for i in 0..BEAMS {
        let a = -std::f64::consts::FRAC_PI_2 + i as f64 * 0.25f64.to_radians();
        let d = Vec2::new(a.cos(), a.sin());
        let mut best = (f64::INFINITY, 0.0f32);
        for &(c, r, intensity) in circles {
            // |o + t·d − c| = r.
            let m = o - c;
            let b = m.dot(&d);
            let disc = b * b - (m.norm_squared() - r * r);
            if disc >= 0.0 {
                let t = -b - disc.sqrt();
                if t > 0.1 && t < best.0 {
                    best = (t, intensity);
                }
            }
        }
        ranges.push(best.0 as f32);
        intensities.push(best.1);
    }
    LaserScan {
        header: header(t, "laser"),
        angle_min: -std::f32::consts::FRAC_PI_2,
        angle_max: std::f32::consts::FRAC_PI_2,
        angle_increment: 0.25f32.to_radians(),
        time_increment: BEAM_DT as f32,
        scan_time: 0.025,
        range_min: 0.1,
        range_max: 30.0,
        ranges,
        intensities,
    }
}

/// A scan line with the motor at `phi` (the plane turned about the forward axis) from the
/// vehicle at (x, y, heading 0) over the flat ground (z = 0) and vertical cylinders
/// `(centre, radius, intensity)` of height `height`.
fn tilted_scan(t: u64, x: f64, y: f64, phi: f64, circles: &[Circle], height: f64) -> LaserScan {
    let o = nalgebra::Vector3::new(x + MOUNT[0], y, MOUNT[1]);
    let (s, c) = phi.sin_cos();
    let (mut ranges, mut intensities) = (Vec::new(), Vec::new());
    for i in 0..BEAMS {
        let a = -std::f64::consts::FRAC_PI_2 + i as f64 * 0.25f64.to_radians();
        // R_x(φ)·(cos a, sin a, 0).
        let d = nalgebra::Vector3::new(a.cos(), a.sin() * c, a.sin() * s);
        let mut best = (f64::INFINITY, 0.0f32);
        if d.z < -1e-9 {
            best = ((-o.z / d.z).min(f64::INFINITY), 20.0);
        }
        let dh = Vec2::new(d.x, d.y);
        for &(cc, r, intensity) in circles {
            // Horizontal ray-circle intersection, then the height at the hit.
            let m = Vec2::new(o.x, o.y) - cc;
            let (aa, b) = (dh.norm_squared(), m.dot(&dh));
            let disc = b * b - aa * (m.norm_squared() - r * r);
            if aa > 1e-12 && disc >= 0.0 {
                let tt = (-b - disc.sqrt()) / aa;
                let z = o.z + tt * d.z;
                if tt > 0.1 && tt < best.0 && (0.0..=height).contains(&z) {
                    best = (tt, intensity);
                }
            }
        }
        ranges.push(if best.0 <= 30.0 {
            best.0 as f32
        } else {
            f32::INFINITY
        });
        intensities.push(best.1);
    }
    LaserScan {
        ranges,
        intensities,
        ..scan(t, x, y, &[])
    }
}

/// Standing still at the start: encoders at 0, 20, 40 ms, motor pulses at 0.5 and 25.5 ms.
fn stand_still(ap: &mut Autopilot) {
    stand_still_at(ap, 0.0);
}

/// [`stand_still`] with the motor held at `phi`.
fn stand_still_at(ap: &mut Autopilot, phi: f64) {
    ap.on_joint_states(&joints(T0, 0.0, 0.0));
    ap.on_motor(&motor(T0 + MS / 2, phi));
    ap.on_joint_states(&joints(T0 + 20 * MS, 0.0, 0.0));
    ap.on_motor(&motor(T0 + 25 * MS + MS / 2, phi));
    ap.on_joint_states(&joints(T0 + 40 * MS, 0.0, 0.0));
}

#[test]
fn encoder_increments_move_the_estimate_by_the_papers_model() {
    let y0 = (first_lane() as f64 + 0.5) * W;
    let mut ap = pilot(-6.0, y0, 0.05);
    assert!(
        ap.estimate().is_none(),
        "no estimate before the first encoder reading"
    );
    let r = 0.3;
    // 1 m straight, then 1 m at α = 0.1 rad, in 50 readings each.
    let mut wheel = 0.0;
    ap.on_joint_states(&joints(T0, wheel, 0.0));
    for k in 1..=100 {
        wheel += 0.02 / r;
        let steer = if k <= 50 { 0.0 } else { 0.1 };
        ap.on_joint_states(&joints(T0 + k * 20 * MS, wheel, steer));
    }
    let e = ap.estimate().unwrap();
    // The 51st period averages 0 and 0.1; the last 0.98 m are an arc of radius L/α = 19 m.
    let l = config().vehicle.wheelbase_m;
    let th = 0.1 * 0.98 / l + 0.05 * 0.02 / l;
    assert!((e.yaw - th).abs() < 1e-9, "heading {} vs {th}", e.yaw);
    let rad = l / 0.1;
    // Position: within a millimetre of a full 1 m arc after the straight metre.
    let arc = 1.0 / rad;
    assert!(
        (e.x - (-5.0 + rad * arc.sin())).abs() < 2e-3
            && (e.y - y0 - rad * (1.0 - arc.cos())).abs() < 2e-3,
        "{e:?}"
    );
    assert_eq!(e.stamp, Stamp(T0 + 100 * 20 * MS));
    assert!(
        e.covariance[0][0] > 0.05 * 0.05,
        "the covariance grows with the distance driven"
    );
}

#[test]
fn a_scan_line_over_two_posts_corrects_the_estimate() {
    let lane = first_lane();
    let y = (lane as f64 + 0.5) * W;
    // The estimate is 0.4 m ahead of and 0.2 m left of the truth at x = −6.
    let mut ap = pilot(-5.6, y + 0.2, 0.3);
    stand_still(&mut ap);
    let posts = [post(2 * lane), post(2 * (lane + 1))];
    let circles: Vec<Circle> = posts.iter().map(|p| (*p, 0.05, 8000.0)).collect();
    let before = ap.estimate().unwrap();
    ap.on_scan(&scan(T0 + 25 * MS + MS / 2, -6.0, y, &circles));
    let after = ap.estimate().unwrap();
    assert!(
        (after.x + 6.0).abs() < 0.05 && (after.y - y).abs() < 0.05,
        "corrected to the truth: {after:?}"
    );
    assert!(
        after.covariance[0][0] < 0.1 * before.covariance[0][0]
            && after.covariance[1][1] < 0.1 * before.covariance[1][1]
    );
    // A dim scan line of the same posts (no tape) does nothing.
    let mut ap = pilot(-5.6, y + 0.2, 0.3);
    stand_still(&mut ap);
    let dim: Vec<Circle> = posts.iter().map(|p| (*p, 0.05, 500.0)).collect();
    ap.on_scan(&scan(T0 + 25 * MS + MS / 2, -6.0, y, &dim));
    assert_eq!(ap.estimate().unwrap().x, -5.6);
}

#[test]
fn a_person_in_the_corridor_stops_the_vehicle() {
    let lane = first_lane();
    let y = (lane as f64 + 0.5) * W;
    let mut ap = pilot(-6.0, y, 0.05);
    stand_still_at(&mut ap, 60f64.to_radians());
    assert!(matches!(
        ap.control(Stamp(T0 + 40 * MS)),
        PilotCommand::Drive { .. }
    ));
    // A person (radius 0.25 m, 1.7 m tall) 3 m ahead of the front bumper (at x = −3.5), on
    // the route, seen by a scan line tilted by 60° (obstacles need a steep face on the line;
    // half of every motor half-turn has one).
    let person = (Vec2::new(-0.5 + 0.25, y + 0.1), 0.25, 300.0);
    ap.on_scan(&tilted_scan(
        T0 + 25 * MS + MS / 2,
        -6.0,
        y,
        60f64.to_radians(),
        &[person],
        1.7,
    ));
    match ap.control(Stamp(T0 + 40 * MS)) {
        PilotCommand::Stop { reason } => {
            println!("{reason}");
            assert!(
                reason.starts_with(
                    "obstacle in the driving corridor 3.0 m ahead of the front bumper"
                ),
                "{reason}"
            );
            assert!(
                reason.contains("not explained by a mapped tree row or post"),
                "{reason}"
            );
        }
        c => panic!("{c:?}"),
    }
    assert!(ap
        .events()
        .iter()
        .any(|e| matches!(e, PilotEvent::Stopped { .. })));
    // The flat ground that the same tilted line sweeps is no obstacle.
    let mut ap = pilot(-6.0, y, 0.05);
    stand_still_at(&mut ap, 60f64.to_radians());
    ap.on_scan(&tilted_scan(
        T0 + 25 * MS + MS / 2,
        -6.0,
        y,
        60f64.to_radians(),
        &[],
        1.7,
    ));
    assert!(matches!(
        ap.control(Stamp(T0 + 40 * MS)),
        PilotCommand::Drive { .. }
    ));
    // The row-end posts themselves, beside the corridor, are explained by the map.
    let mut ap = pilot(-6.0, y, 0.05);
    stand_still(&mut ap);
    let posts: Vec<Circle> = [post(2 * lane), post(2 * (lane + 1))]
        .iter()
        .map(|p| (*p, 0.05, 300.0))
        .collect();
    ap.on_scan(&scan(T0 + 25 * MS + MS / 2, -6.0, y, &posts));
    assert!(matches!(
        ap.control(Stamp(T0 + 40 * MS)),
        PilotCommand::Drive { .. }
    ));
}

#[test]
fn missing_and_bad_inputs_stop_with_a_reason() {
    let y = (first_lane() as f64 + 0.5) * W;
    // No /tf_static: held still during the start-up grace, then stopped.
    let mut ap = Autopilot::new(
        &map(),
        config(),
        PoseEstimate::new(-6.0, y, 0.0, 0.05, 0.01),
    )
    .unwrap();
    assert_eq!(
        ap.control(Stamp(T0)),
        PilotCommand::Drive {
            speed_m_s: 0.0,
            steer_rad: 0.0
        }
    );
    match ap.control(Stamp(T0 + 1_100 * MS)) {
        PilotCommand::Stop { reason } => assert!(
            reason.contains("no base_link → lidar_mount transform on /tf_static"),
            "{reason}"
        ),
        c => panic!("{c:?}"),
    }
    // Encoder messages without the steering joint, then silence: the reason names both.
    let mut ap = pilot(-6.0, y, 0.05);
    assert!(matches!(
        ap.control(Stamp(T0)),
        PilotCommand::Drive { speed_m_s: 0.0, .. }
    ));
    stand_still(&mut ap);
    ap.on_scan(&scan(T0 + 25 * MS + MS / 2, -6.0, y, &[]));
    let mut bad = joints(T0 + 60 * MS, 0.0, 0.0);
    bad.name[1] = "steer".into();
    ap.on_joint_states(&bad);
    let mut nan = joints(T0 + 80 * MS, f64::NAN, 0.0);
    nan.header = header(T0 + 80 * MS, "base_link");
    ap.on_joint_states(&nan);
    match ap.control(Stamp(T0 + 1_100 * MS)) {
        PilotCommand::Stop { reason } => {
            println!("{reason}");
            assert!(
                reason.contains("no valid encoder reading for 1.06 s (limit 0.25 s)"),
                "{reason}"
            );
            assert!(
                reason.contains("2 bad messages")
                    && reason.contains("rear_wheel_joint")
                    && reason.contains("not finite"),
                "{reason}"
            );
        }
        c => panic!("{c:?}"),
    }
    // A bad scan is refused with what is wrong, and does not count as a scan.
    let mut ap = pilot(-6.0, y, 0.05);
    ap.control(Stamp(T0));
    stand_still(&mut ap);
    let mut s = scan(T0 + 25 * MS + MS / 2, -6.0, y, &[]);
    s.intensities.pop();
    ap.on_scan(&s);
    ap.on_joint_states(&joints(T0 + 1_100 * MS, 0.0, 0.0));
    match ap.control(Stamp(T0 + 1_100 * MS)) {
        PilotCommand::Stop { reason } => assert!(
            reason.contains("no usable scan line")
                && reason.contains("720 intensities for 721 ranges"),
            "{reason}"
        ),
        c => panic!("{c:?}"),
    }
}

#[test]
fn config_and_start_errors_name_the_field() {
    let y = (first_lane() as f64 + 0.5) * W;
    let start = PoseEstimate::new(-6.0, y, 0.0, 0.05, 0.01);
    let e = Autopilot::new(
        &map(),
        AutopilotConfig {
            turn_speed_mps: 2.0,
            ..config()
        },
        start,
    )
    .unwrap_err();
    assert!(e.to_string().contains("turn_speed_mps"), "{e}");
    let e = Autopilot::new(
        &map(),
        config(),
        PoseEstimate::new(-6.0, y, std::f64::consts::PI, 0.05, 0.01),
    )
    .unwrap_err();
    assert!(e.to_string().contains("start heading"), "{e}");
    let mut m = map();
    m.rows.truncate(1);
    assert!(Autopilot::new(&m, config(), start).is_err());
}

#[test]
fn the_trunk_odometry_is_kept_for_maps_with_trunks() {
    // Whether it corrects is decided per increment, from the distance since the last trunk
    // fix (`TrunkOdometryConfig::corrects`): a map with trunks has lanes without them (between
    // inner rows not yet learned), so the configuration keeps it on for every map.
    let start = PoseEstimate::new(-6.0, (first_lane() as f64 + 0.5) * W, 0.0, 0.05, 0.01);
    let enabled = |m: &BlockMap, cfg: AutopilotConfig| {
        Autopilot::new(m, cfg, start)
            .unwrap()
            .config()
            .trunk_odometry
            .enabled
    };
    assert!(enabled(&map(), config()), "a map without trunks");
    let mut with_trunks = map();
    with_trunks.trunks.push(orchard_io::map::MapTrunk {
        position_m: [0.0, 0.0],
        row: Some(0),
    });
    assert!(enabled(&with_trunks, config()), "a map with trunks");
    let mut off = config();
    off.trunk_odometry.enabled = false;
    assert!(!enabled(&with_trunks, off), "turned off");
}
