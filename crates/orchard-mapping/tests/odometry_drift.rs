//! Encoder odometry integrated from the bag's encoder messages drifts far more on the steep,
//! slippery block than on the flat one (the paper's Figure 4 and "Dealing with Irregular
//! Terrain"), and without slip or calibration error it follows the truth: the simulator's
//! kinematics are the paper's equations.

use orchard_io::ros::Odometry;
use orchard_io::BagReader;
use orchard_mapping::encoder_odometry;
use orchard_mapping::streams::{encoder_samples, odometry_params};

/// Encoder odometry over one mapping lap of `world` against the truth: the mean error of its
/// motion over each stretch of [`SEGMENT_M`] driven (the relative pose error, translation part,
/// m), the final position error (m) and the distance driven (m). The final error alone
/// understates the drift on a slope: the wheels spin uphill and skid downhill, and over a
/// closed lap much of that cancels by the end.
fn lap_drift(world: &str, noise_profile: Option<&str>) -> (f64, f64, f64) {
    let (text, origin) = orchard_world::read_source(world).unwrap();
    let mut config = orchard_world::parse(&text, &origin).unwrap();
    if let Some(p) = noise_profile {
        config.noise = orchard_world::config::NoiseConfig {
            profile: p.into(),
            ..Default::default()
        };
    }
    let w = orchard_world::World::build(config).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lap.mcap");
    let opts = orchard_sim::SimOptions {
        laps: 1,
        ..Default::default()
    };
    orchard_sim::simulate(&w, &opts, &path, &mut |_| {}).unwrap();
    let bag = BagReader::open(&path).unwrap();
    let truth = bag.messages::<Odometry>("/ground_truth/odom").unwrap();
    let samples = encoder_samples(
        &bag,
        "/vehicle/joint_states",
        "rear_wheel_joint",
        "steering_joint",
    )
    .unwrap();
    let params = odometry_params(&bag, &Default::default()).unwrap();
    let first = &truth.first().unwrap().1.pose.pose;
    let q = first.orientation;
    let yaw = (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z));
    let poses =
        encoder_odometry(&samples, params, (first.position.x, first.position.y, yaw)).unwrap();
    // Odometry and truth at the truth's stamps: (x, y, θ) each, and the distance driven.
    let pairs: Vec<([f64; 3], [f64; 3], f64)> = truth
        .iter()
        .filter_map(|(t, m)| {
            let p = poses.get(poses.partition_point(|p| p.stamp.0 < t.0))?;
            let (q, o) = (&m.pose.pose.position, &m.pose.pose.orientation);
            let yaw = (2.0 * (o.w * o.z + o.x * o.y)).atan2(1.0 - 2.0 * (o.y * o.y + o.z * o.z));
            Some(([p.x, p.y, p.theta], [q.x, q.y, yaw], p.distance))
        })
        .collect();
    // The motion from i to j in the frame of pose i.
    let local = |a: &[f64; 3], b: &[f64; 3]| {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let (c, s) = (a[2].cos(), a[2].sin());
        (c * dx + s * dy, -s * dx + c * dy)
    };
    let mut errors = Vec::new();
    let mut j = 0;
    for i in 0..pairs.len() {
        while j < pairs.len() && pairs[j].2 - pairs[i].2 < SEGMENT_M {
            j += 1;
        }
        let Some(pj) = pairs.get(j) else { break };
        let (o, t) = (local(&pairs[i].0, &pj.0), local(&pairs[i].1, &pj.1));
        errors.push((o.0 - t.0).hypot(o.1 - t.1));
    }
    let (end_o, end_t) = (&pairs.last().unwrap().0, &pairs.last().unwrap().1);
    (
        errors.iter().sum::<f64>() / errors.len().max(1) as f64,
        (end_o[0] - end_t[0]).hypot(end_o[1] - end_t[1]),
        poses.last().unwrap().distance,
    )
}

/// Length of the stretches over which the relative error is taken (m): a fifth of a row.
const SEGMENT_M: f64 = 20.0;

#[test]
fn odometry_drifts_far_more_on_steep_than_on_flat() {
    let (flat, flat_end, flat_d) = lap_drift("flat", None);
    let (steep, steep_end, steep_d) = lap_drift("steep", None);
    eprintln!(
        "one lap, mean error per {SEGMENT_M} m: flat {flat:.3} m, steep {steep:.3} m; \
         final error: flat {flat_end:.2} m over {flat_d:.0} m, steep {steep_end:.2} m over {steep_d:.0} m"
    );
    assert!(
        flat_end > 0.2,
        "the nominal profile must drift at all (flat {flat_end:.3} m at the end)"
    );
    assert!(
        steep > 3.0 * flat && steep_end > flat_end,
        "steep drift {steep:.3} m per {SEGMENT_M} m should be > 3x flat drift {flat:.3} m"
    );
}

#[test]
fn without_slip_or_calibration_error_odometry_follows_the_truth() {
    let (per_segment, err, d) = lap_drift("flat", Some("none"));
    eprintln!("noise-free lap: {err:.3} m over {d:.0} m, {per_segment:.4} m per {SEGMENT_M} m");
    assert!(
        err < 0.002 * d && per_segment < 0.002 * SEGMENT_M,
        "noise-free odometry error {err:.3} m over {d:.0} m, {per_segment:.4} m per {SEGMENT_M} m"
    );
}
