//! Closed-loop tests with scripted pilots on a small block: message order and rates, collisions,
//! the three ways a run ends, determinism and the recorded bag.

use super::*;
use crate::record::{
    JOINT_LIDAR_MOTOR, JOINT_REAR_WHEEL, JOINT_STEERING, TOPIC_JOINT_STATES, TOPIC_LIDAR_MOTOR,
    TOPIC_SCAN,
};
use orchard_core::{frames, Vec2};

/// Three 24 m rows, 5 m apart, nominal noise.
const WORLD: &str = r#"
name = "closed-loop-test"
seed = 5
[block]
rows = 3
row_length_m = 24.0
row_spacing_m = 5.0
headland_m = 8.0
"#;

fn world() -> World {
    World::build(orchard_world::parse(WORLD, "test").unwrap()).unwrap()
}

/// Start in the middle of the alley between rows 0 and 1, at its start, facing along it.
fn alley_start(w: &World) -> [f64; 3] {
    let p = w.to_world(Vec2::new(1.0, 2.5));
    [p.x, p.y, w.config.block.heading_deg.to_radians()]
}

/// A scripted pilot: `script(t)` from the start gives the control; it logs what it receives
/// and dead-reckons from the encoders for its estimate.
struct Scripted {
    script: fn(f64) -> Control,
    start: Option<Stamp>,
    log: Vec<(&'static str, Stamp)>,
    joints: Vec<JointState>,
    motors: Vec<JointState>,
    scans: Vec<LaserScan>,
    tf: Vec<TFMessage>,
    pose: [f64; 3],
    last_wheel: Option<f64>,
    last_scan: Option<Stamp>,
}

impl Scripted {
    fn new(script: fn(f64) -> Control, start: [f64; 3]) -> Self {
        Scripted {
            script,
            start: None,
            log: vec![],
            joints: vec![],
            motors: vec![],
            scans: vec![],
            tf: vec![],
            pose: start,
            last_wheel: None,
            last_scan: None,
        }
    }
}

fn stamp_of(h: &orchard_io::ros::Header) -> Stamp {
    h.stamp.to_stamp().unwrap()
}

impl Autopilot for Scripted {
    fn on_static_tf(&mut self, msg: &TFMessage) {
        self.tf.push(msg.clone());
        self.log
            .push(("tf_static", stamp_of(&msg.transforms[0].header)));
    }
    fn on_joint_states(&mut self, msg: &JointState) {
        let t = stamp_of(&msg.header);
        self.log.push(("joints", t));
        let wheel = msg.position[0];
        let ds = self.last_wheel.map_or(0.0, |w| (wheel - w) * 0.3);
        self.last_wheel = Some(wheel);
        let [x, y, yaw] = self.pose;
        self.pose = [
            x + ds * yaw.cos(),
            y + ds * yaw.sin(),
            yaw + ds * msg.position[1].tan() / 1.9,
        ];
        self.joints.push(msg.clone());
    }
    fn on_motor(&mut self, msg: &JointState) {
        self.log.push(("motor", stamp_of(&msg.header)));
        self.motors.push(msg.clone());
    }
    fn on_scan(&mut self, msg: &LaserScan) {
        self.log.push(("scan", stamp_of(&msg.header)));
        self.last_scan = Some(stamp_of(&msg.header));
        self.scans.push(msg.clone());
    }
    fn control(&mut self, stamp: Stamp) -> Control {
        self.log.push(("control", stamp));
        let t0 = *self.start.get_or_insert(stamp);
        (self.script)((stamp.0 - t0.0) as f64 * 1e-9)
    }
    fn estimate(&self) -> Option<EstimatedPose> {
        let [x, y, yaw] = self.pose;
        self.last_scan.map(|stamp| EstimatedPose {
            stamp,
            x,
            y,
            yaw,
            covariance: [0.01, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.001],
        })
    }
}

fn straight_10s(t: f64) -> Control {
    if t < 10.0 {
        Control::Drive {
            speed_m_s: 1.0,
            steer_rad: 0.0,
        }
    } else {
        Control::Done
    }
}

fn run(
    w: &World,
    script: fn(f64) -> Control,
    max_sim_s: f64,
    record: Option<PathBuf>,
    seed: u64,
) -> (ClosedLoopReport, Scripted) {
    let start = alley_start(w);
    let opts = ClosedLoopOptions {
        start_xy_yaw: start,
        max_sim_s,
        record,
        seed,
    };
    let mut pilot = Scripted::new(script, start);
    let report = run_closed_loop(w, &opts, &mut pilot, &mut |_| {}).unwrap();
    (report, pilot)
}

/// A scan with its floats as bits, so NaN dropouts compare equal to themselves.
fn scan_bits(m: &LaserScan) -> (Stamp, String, Vec<u32>, Vec<u32>) {
    (
        stamp_of(&m.header),
        m.header.frame_id.clone(),
        m.ranges.iter().map(|r| r.to_bits()).collect(),
        m.intensities.iter().map(|i| i.to_bits()).collect(),
    )
}

fn diffs(stamps: &[Stamp]) -> Vec<u64> {
    stamps.windows(2).map(|p| p[1].0 - p[0].0).collect()
}

#[test]
fn straight_down_an_alley_is_collision_free_with_the_mapping_drive_rates() {
    let w = world();
    let dir = tempfile::tempdir().unwrap();
    let bag_path = dir.path().join("straight.mcap");
    let (r, p) = run(&w, straight_10s, 60.0, Some(bag_path.clone()), 3);
    assert_eq!(r.end, EndReason::Done);
    assert_eq!(r.collisions, 0, "{:?}", r.collision_events);
    assert!(r.min_clearance_m > 1.0, "clearance {}", r.min_clearance_m);
    let (first, last) = (r.truth[0], *r.truth.last().unwrap());
    let moved = ((last.x - first.x).powi(2) + (last.y - first.y).powi(2)).sqrt();
    // 10 s at 1 m/s less the ramp up at the 0.8 m/s² limit, plus the braking.
    assert!((8.5..11.0).contains(&moved), "moved {moved} m");
    assert!((r.distance_m - moved).abs() < 0.05);
    assert!(last.speed.abs() < STOPPED_SPEED_M_S);
    // Ends 1 s after the wheels stop, soon after Done.
    assert!((11.0..14.0).contains(&r.sim_seconds), "{} s", r.sim_seconds);

    // The static mount first, then everything in arrival order.
    assert_eq!(p.log[0].0, "tf_static");
    assert_eq!(p.tf.len(), 1);
    assert_eq!(p.tf[0].transforms[0].header.frame_id, frames::BASE_LINK);
    assert_eq!(p.tf[0].transforms[0].child_frame_id, frames::LIDAR_MOUNT);
    // Rates: joints every 20 ms from t = 0, motor and scan every 25 ms with equal stamps.
    let end_ns = (r.sim_seconds * 1e9).round() as u64;
    let j: Vec<Stamp> = p.joints.iter().map(|m| stamp_of(&m.header)).collect();
    let m: Vec<Stamp> = p.motors.iter().map(|m| stamp_of(&m.header)).collect();
    let s: Vec<Stamp> = p.scans.iter().map(|m| stamp_of(&m.header)).collect();
    assert_eq!(j[0], Stamp(START_NS));
    assert_eq!(j.len() as u64, end_ns / 20_000_000 + 1);
    assert!(diffs(&j).iter().all(|d| *d == 20_000_000));
    assert!(diffs(&m).iter().all(|d| *d == 25_000_000));
    assert!(diffs(&s).iter().all(|d| *d == 25_000_000));
    assert_eq!(s, m[..s.len()]);
    assert!(m.len() - s.len() <= 1);
    assert_eq!(r.scans as usize, s.len());
    assert_eq!(p.joints[0].name, [JOINT_REAR_WHEEL, JOINT_STEERING]);
    assert_eq!(p.joints[0].header.frame_id, frames::BASE_LINK);
    assert_eq!(p.motors[0].name, [JOINT_LIDAR_MOTOR]);
    assert_eq!(p.motors[0].header.frame_id, frames::LIDAR_MOUNT);
    assert_eq!(p.scans[0].header.frame_id, frames::LASER);
    assert_eq!(p.scans[0].ranges.len(), crate::lidar::BEAMS);
    // Control: 50 Hz from t = 0 until Done, each after that tick's encoders.
    let c: Vec<Stamp> = p
        .log
        .iter()
        .filter(|e| e.0 == "control")
        .map(|e| e.1)
        .collect();
    assert!(diffs(&c).iter().all(|d| *d == 20_000_000));
    assert_eq!(c.len(), 501, "10 s of Drive and the Done tick");
    for (k, e) in p.log.iter().enumerate().filter(|(_, e)| e.0 == "control") {
        assert_eq!(p.log[k - 1], ("joints", e.1));
    }
    // Arrival order: joints and motor pulses when taken, a scan 12.5 ms after its pulse.
    let mut arrival = Vec::new();
    for (kind, t) in &p.log {
        arrival.push(if *kind == "scan" {
            t.0 + 12_600_000
        } else {
            t.0
        });
    }
    assert!(arrival.windows(2).all(|a| a[0] <= a[1]));
    // Truth at 100 Hz, estimates after each scan.
    assert!(diffs(&r.truth.iter().map(|t| t.stamp).collect::<Vec<_>>())
        .iter()
        .all(|d| *d == 10_000_000));
    assert_eq!(r.estimates.len(), s.len());
    assert_eq!(r.commands.len(), c.len());

    // The bag holds exactly what the pilot was given, plus truth, estimates and commands.
    let bag = orchard_io::BagReader::open(&bag_path).unwrap();
    assert_eq!(
        bag.messages::<JointState>(TOPIC_JOINT_STATES)
            .unwrap()
            .into_iter()
            .map(|m| m.1)
            .collect::<Vec<_>>(),
        p.joints
    );
    assert_eq!(
        bag.messages::<JointState>(TOPIC_LIDAR_MOTOR)
            .unwrap()
            .into_iter()
            .map(|m| m.1)
            .collect::<Vec<_>>(),
        p.motors
    );
    let bag_scans: Vec<_> = bag
        .messages::<LaserScan>(TOPIC_SCAN)
        .unwrap()
        .iter()
        .map(|m| scan_bits(&m.1))
        .collect();
    assert!(
        bag_scans == p.scans.iter().map(scan_bits).collect::<Vec<_>>(),
        "the bag's scans are the pilot's"
    );
    assert_eq!(
        bag.messages::<TFMessage>(crate::record::TOPIC_TF_STATIC)
            .unwrap()[0]
            .1,
        p.tf[0]
    );
    assert_eq!(
        bag.messages::<TFMessage>(crate::record::TOPIC_TF)
            .unwrap()
            .len(),
        p.motors.len()
    );
    assert_eq!(
        bag.messages::<Odometry>(crate::record::TOPIC_GROUND_TRUTH)
            .unwrap()
            .len(),
        r.truth.len()
    );
    let est = bag.messages::<Odometry>(TOPIC_ESTIMATE_POSE).unwrap();
    assert_eq!(est.len(), r.estimates.len());
    let e = &est.last().unwrap().1;
    assert_eq!(e.header.frame_id, frames::MAP);
    assert_eq!(e.pose.covariance[35], 0.001);
    assert!((e.pose.pose.position.x - r.estimates.last().unwrap().x).abs() < 1e-12);
    let cmd = bag.messages::<JointState>(TOPIC_CMD_DRIVE).unwrap();
    assert_eq!(cmd.len(), r.commands.len());
    assert_eq!(
        cmd[0].1.name,
        [
            crate::record::JOINT_CMD_SPEED,
            crate::record::JOINT_CMD_STEER
        ]
    );
    assert_eq!(cmd[0].1.position, [1.0, 0.0]);
    assert!(
        bag.attachment(crate::ATTACHMENT_TRUTH).unwrap().is_some()
            && bag.attachment(crate::ATTACHMENT_WORLD).unwrap().is_some()
    );
    assert_eq!(
        r.messages,
        (j.len() + 2 * m.len() + s.len() + r.truth.len() + est.len() + cmd.len() + 1) as u64
    );
}

fn into_the_row(t: f64) -> Control {
    if t < 8.0 {
        Control::Drive {
            speed_m_s: 1.0,
            steer_rad: 0.3,
        }
    } else {
        Control::Done
    }
}

#[test]
fn steering_into_a_tree_row_counts_collisions() {
    let w = world();
    let (r, _) = run(&w, into_the_row, 30.0, None, 3);
    assert!(
        r.collisions >= 1,
        "no collision; clearance {}",
        r.min_clearance_m
    );
    assert!(r.min_clearance_m <= 0.0);
    let first = r.collision_events[0];
    assert!(
        matches!(first.struck, Struck::Trunk(i) if w.trees[i].row == 1),
        "{first:?}"
    );
    assert!(r
        .collision_events
        .windows(2)
        .all(|e| e[0].stamp <= e[1].stamp));
}

fn stop_after_3s(t: f64) -> Control {
    if t < 3.0 {
        Control::Drive {
            speed_m_s: 1.5,
            steer_rad: 0.0,
        }
    } else {
        Control::Stop {
            reason: "person ahead".into(),
        }
    }
}

#[test]
fn stop_ends_the_run_with_its_reason_after_braking() {
    let w = world();
    let (r, p) = run(&w, stop_after_3s, 30.0, None, 3);
    assert_eq!(
        r.end,
        EndReason::Stopped {
            reason: "person ahead".into()
        }
    );
    let controls = p.log.iter().filter(|e| e.0 == "control").count();
    assert_eq!(controls, 151, "no control calls after Stop");
    assert!(r.truth.last().unwrap().speed.abs() < STOPPED_SPEED_M_S);
    assert!(
        r.sim_seconds > 4.0 && r.sim_seconds < 7.0,
        "{} s",
        r.sim_seconds
    );
}

#[test]
fn a_pilot_that_never_finishes_times_out() {
    let w = world();
    let (r, _) = run(
        &w,
        |_| Control::Drive {
            speed_m_s: 0.5,
            steer_rad: 0.0,
        },
        2.0,
        None,
        3,
    );
    assert_eq!(r.end, EndReason::TimedOut);
    assert!((r.sim_seconds - 2.0).abs() < 1e-9);
}

#[test]
fn a_non_finite_command_stops_the_run() {
    let w = world();
    let (r, _) = run(
        &w,
        |t| Control::Drive {
            speed_m_s: if t < 0.5 { 1.0 } else { f64::NAN },
            steer_rad: 0.0,
        },
        10.0,
        None,
        3,
    );
    assert!(
        matches!(&r.end, EndReason::Stopped { reason } if reason.contains("invalid command")),
        "{:?}",
        r.end
    );
    assert!(r.truth.iter().all(|t| t.x.is_finite()));
}

fn short(t: f64) -> Control {
    if t < 2.0 {
        Control::Drive {
            speed_m_s: 1.0,
            steer_rad: 0.1,
        }
    } else {
        Control::Done
    }
}

#[test]
fn the_same_seed_gives_the_same_report_and_bag() {
    let w = world();
    let dir = tempfile::tempdir().unwrap();
    let (a, pa) = run(&w, short, 20.0, Some(dir.path().join("a.mcap")), 7);
    let (b, pb) = run(&w, short, 20.0, Some(dir.path().join("b.mcap")), 7);
    let (c, _) = run(&w, short, 20.0, None, 8);
    assert_eq!(
        (
            a.end.clone(),
            a.sim_seconds,
            a.collisions,
            a.min_clearance_m,
            a.distance_m
        ),
        (
            b.end.clone(),
            b.sim_seconds,
            b.collisions,
            b.min_clearance_m,
            b.distance_m
        )
    );
    assert_eq!(a.truth, b.truth);
    assert_eq!(a.estimates, b.estimates);
    assert_eq!(a.commands, b.commands);
    assert!(
        pa.scans
            .iter()
            .map(scan_bits)
            .eq(pb.scans.iter().map(scan_bits)),
        "same scans"
    );
    let bytes = |r: &ClosedLoopReport| std::fs::read(r.bag.as_ref().unwrap()).unwrap();
    assert!(bytes(&a) == bytes(&b), "same seed, same bag bytes");
    assert_ne!(a.truth, c.truth, "another seed draws other slip");
}

#[test]
fn bad_options_are_refused_with_the_name() {
    let w = world();
    let mut opts = ClosedLoopOptions::new(&w, [0.0, f64::NAN, 0.0]);
    let mut pilot = Scripted::new(short, [0.0; 3]);
    let e = run_closed_loop(&w, &opts, &mut pilot, &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("start_xy_yaw"), "{e}");
    opts.start_xy_yaw = [0.0; 3];
    opts.max_sim_s = 0.0;
    let e = run_closed_loop(&w, &opts, &mut pilot, &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("max_sim_s"), "{e}");
}

/// The test block with a person and, further on, a turned bin in the alley being driven.
const OBSTACLES: &str = r#"
[[obstacles]]
kind = "person"
position_m = [6.0, 2.5]
[[obstacles]]
kind = "bin"
position_m = [15.0, 2.2]
heading_deg = 30.0
"#;

fn straight_16s(t: f64) -> Control {
    if t < 16.0 {
        Control::Drive {
            speed_m_s: 1.0,
            steer_rad: 0.0,
        }
    } else {
        Control::Done
    }
}

#[test]
fn driving_through_a_person_and_a_bin_counts_each_once_and_the_lidar_sees_them() {
    let w = World::build(orchard_world::parse(&format!("{WORLD}{OBSTACLES}"), "test").unwrap())
        .unwrap();
    let (r, p) = run(&w, straight_16s, 40.0, None, 3);
    let struck: Vec<Struck> = r.collision_events.iter().map(|e| e.struck).collect();
    assert_eq!(
        struck,
        [Struck::Obstacle(0), Struck::Obstacle(1)],
        "{:?}",
        r.collision_events
    );
    assert!(r.min_clearance_m < 0.0);
    // Before reaching the person, the forward beams of a level scan line return from it, dim.
    let person_range = 6.0 - 0.25 - (1.0 + w.config.vehicle.lidar_mount.xyz_m[0]);
    let first = &p.scans[0];
    let mid = crate::lidar::BEAMS / 2;
    let r_mid = first.ranges[mid - 5..mid + 5]
        .iter()
        .filter(|r| r.is_finite())
        .map(|r| *r as f64)
        .fold(f64::NAN, f64::min);
    assert!(
        (r_mid - person_range).abs() < 0.1,
        "forward range {r_mid}, person at {person_range}"
    );
    assert!(
        first.intensities[mid] > 0.0 && first.intensities[mid] < 2000.0,
        "diffuse: {}",
        first.intensities[mid]
    );
}

fn straight_4s(t: f64) -> Control {
    if t < 4.0 {
        Control::Drive {
            speed_m_s: 1.0,
            steer_rad: 0.0,
        }
    } else {
        Control::Done
    }
}

#[test]
fn a_missing_post_is_not_there_to_hit() {
    let full = world();
    let w = World::build(
        orchard_world::parse(
            &format!("{WORLD}[landmarks]\nmissing = [{{ row = 1, end = \"start\" }}]\n"),
            "test",
        )
        .unwrap(),
    )
    .unwrap();
    assert!(w.missing_landmarks.len() == 1 && w.landmarks.len() == 5);
    // Across the start headland, through the place of row 1's start post.
    let post = w.to_world(Vec2::from(w.missing_landmarks[0].block));
    let heading = w.config.block.heading_deg.to_radians() + std::f64::consts::FRAC_PI_2;
    let start = post - Vec2::new(heading.cos(), heading.sin()) * 3.5;
    let opts = ClosedLoopOptions {
        start_xy_yaw: [start.x, start.y, heading],
        max_sim_s: 30.0,
        record: None,
        seed: 3,
    };
    let drive = |w: &World| {
        run_closed_loop(
            w,
            &opts,
            &mut Scripted::new(straight_4s, opts.start_xy_yaw),
            &mut |_| {},
        )
        .unwrap()
    };
    let hit = drive(&full);
    let post_index = full
        .landmarks
        .iter()
        .position(|l| l.id == w.missing_landmarks[0].id)
        .unwrap();
    assert_eq!(
        hit.collision_events
            .iter()
            .map(|e| e.struck)
            .collect::<Vec<_>>(),
        [Struck::Post(post_index)]
    );
    let r = drive(&w);
    assert_eq!(r.collisions, 0, "{:?}", r.collision_events);
}
