//! Encoder odometry integrated from the bag's encoder messages drifts far more on the steep,
//! slippery block than on the flat one (the paper's Figure 4 and "Dealing with Irregular
//! Terrain"), and without slip or calibration error it follows the truth: the simulator's
//! kinematics are the paper's equations.

use orchard_io::ros::Odometry;
use orchard_io::BagReader;
use orchard_mapping::encoder_odometry;
use orchard_mapping::streams::{encoder_samples, odometry_params};

/// Final position error of encoder odometry after one mapping lap of `world` (m), and the
/// distance driven (m).
fn lap_drift(world: &str, noise_profile: Option<&str>) -> (f64, f64) {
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
    let params = odometry_params(&bag).unwrap();
    let (first, last) = (
        &truth.first().unwrap().1.pose.pose,
        &truth.last().unwrap().1.pose.pose,
    );
    let q = first.orientation;
    let yaw = (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z));
    let poses =
        encoder_odometry(&samples, params, (first.position.x, first.position.y, yaw)).unwrap();
    let end = poses.last().unwrap();
    (
        ((end.x - last.position.x).powi(2) + (end.y - last.position.y).powi(2)).sqrt(),
        end.distance,
    )
}

#[test]
fn odometry_drifts_far_more_on_steep_than_on_flat() {
    let (flat, flat_d) = lap_drift("flat", None);
    let (steep, steep_d) = lap_drift("steep", None);
    eprintln!(
        "one lap: flat {flat:.2} m over {flat_d:.0} m, steep {steep:.2} m over {steep_d:.0} m"
    );
    assert!(
        flat > 0.2,
        "the nominal profile must drift at all (flat {flat:.3} m)"
    );
    assert!(
        steep > 3.0 * flat,
        "steep drift {steep:.2} m should be > 3x flat drift {flat:.2} m"
    );
}

#[test]
fn without_slip_or_calibration_error_odometry_follows_the_truth() {
    let (err, d) = lap_drift("flat", Some("none"));
    eprintln!("noise-free lap: {err:.3} m over {d:.0} m");
    assert!(
        err < 0.002 * d,
        "noise-free odometry error {err:.3} m over {d:.0} m"
    );
}
