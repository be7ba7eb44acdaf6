//! On the steep, rough block the tilt the graph method maps with follows the simulator's true
//! attitude far more closely once the ground under the wheels refines the trunk lean
//! (`orchard_mapping::ground_attitude`): the trunks alone see the rocking on the 4 cm
//! roughness only as a ±1.5 s average.

mod common;

use orchard_io::ros::Odometry;
use orchard_io::BagReader;
use orchard_mapping::attitude::AttitudeTrack;
use orchard_mapping::{map_bag, MapOptions, Method};

/// RMS of (roll, pitch) errors (degrees) of `tilt` against the bag's true attitude, at the
/// true poses' times within the track.
fn rms_errors(tilt: &AttitudeTrack, truth: &[(u64, f64, f64)]) -> (f64, f64) {
    let (first, last) = (
        tilt.samples().first().unwrap().stamp.0,
        tilt.samples().last().unwrap().stamp.0,
    );
    let (mut sr, mut sp, mut n) = (0.0, 0.0, 0usize);
    for &(t, roll, pitch) in truth.iter().filter(|(t, ..)| (first..=last).contains(t)) {
        let (r, p) = tilt.at(orchard_core::Stamp(t));
        sr += (r - roll).powi(2);
        sp += (p - pitch).powi(2);
        n += 1;
    }
    (
        (sr / n as f64).sqrt().to_degrees(),
        (sp / n as f64).sqrt().to_degrees(),
    )
}

#[test]
fn the_ground_under_the_wheels_sharpens_the_tilt_on_rough_slopes() {
    let mut c = orchard_world::parse(
        orchard_world::builtin::builtin_toml("steep").unwrap(),
        "steep",
    )
    .unwrap();
    c.seed = 3;
    let w = orchard_world::World::build(c).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let bag = common::simulate(&w, dir.path(), "steep.mcap", 1);
    let truth: Vec<(u64, f64, f64)> = BagReader::open(&bag)
        .unwrap()
        .messages::<Odometry>("/ground_truth/odom")
        .unwrap()
        .iter()
        .map(|(_, m)| {
            let q = m.pose.pose.orientation;
            let (roll, pitch, _) = nalgebra::UnitQuaternion::from_quaternion(
                nalgebra::Quaternion::new(q.w, q.x, q.y, q.z),
            )
            .euler_angles();
            (m.header.stamp.to_stamp().unwrap().0, roll, pitch)
        })
        .collect();
    let opts = |ground_attitude| MapOptions {
        method: Method::Graph,
        corner_landmarks: true,
        ground_attitude,
        ..MapOptions::default()
    };
    let trunks = map_bag(&bag, &opts(false)).unwrap();
    let ground = map_bag(&bag, &opts(true)).unwrap();
    let (tr, tp) = rms_errors(&trunks.tilt, &truth);
    let (gr, gp) = rms_errors(&ground.tilt, &truth);
    eprintln!("RMS error, trunks alone: roll {tr:.2}°, pitch {tp:.2}°; with the ground: roll {gr:.2}°, pitch {gp:.2}°");
    assert!(
        gr < 0.7 * tr && gp < 0.7 * tp,
        "trunks {tr:.2}/{tp:.2}°, ground {gr:.2}/{gp:.2}°"
    );
    assert!(
        gr < 1.8 && gp < 1.5,
        "with the ground: roll {gr:.2}°, pitch {gp:.2}°"
    );
    // The map is no worse for it.
    let mean = |m: &orchard_io::map::BlockMap| {
        let e = common::landmark_errors(&w, m);
        e.iter().sum::<f64>() / e.len() as f64
    };
    assert!(
        ground.map.landmarks.len() >= trunks.map.landmarks.len(),
        "ground {} landmarks, trunks {}",
        ground.map.landmarks.len(),
        trunks.map.landmarks.len()
    );
    eprintln!(
        "{} and {} of {} landmarks, mean error {:.3} and {:.3} m",
        ground.map.landmarks.len(),
        trunks.map.landmarks.len(),
        w.landmarks.len(),
        mean(&ground.map),
        mean(&trunks.map)
    );
    assert!(
        mean(&ground.map) <= mean(&trunks.map) + 0.01,
        "ground {:.3} m, trunks {:.3} m",
        mean(&ground.map),
        mean(&trunks.map)
    );
}
