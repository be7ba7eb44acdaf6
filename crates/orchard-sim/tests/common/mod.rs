//! Shared helpers of the simulator's integration tests: a small world and bag readers.
#![allow(dead_code)]

use std::path::Path;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use orchard_core::Stamp;
use orchard_io::ros::{JointState, Odometry, TFMessage};
use orchard_io::BagReader;
use orchard_perception::{AngleTrack, PoseTrack};
use orchard_sim::record::{TOPIC_GROUND_TRUTH, TOPIC_LIDAR_MOTOR, TOPIC_TF_STATIC};

/// A three-row block with one false reflector (a worker's vest) in the start headland.
pub const TINY_WORLD: &str = r#"
name = "tiny"
seed = 11
[block]
rows = 3
row_length_m = 24.0
row_spacing_m = 5.0
headland_m = 8.0
[landmarks]
extra_reflectors = [{ kind = "vest", position_m = [-8.0, 5.0], radius_m = 0.25, height_m = [0.9, 1.5] }]
"#;

/// The tiny world, optionally with another seed.
pub fn tiny_world(seed: Option<u64>) -> orchard_world::World {
    let mut c = orchard_world::parse(TINY_WORLD, "tiny").expect("tiny world parses");
    if let Some(s) = seed {
        c.seed = s;
    }
    orchard_world::World::build(c).expect("tiny world builds")
}

/// Simulates one mapping lap of `world` into `path`.
pub fn simulate(world: &orchard_world::World, path: &Path, laps: u32) -> orchard_sim::SimReport {
    let opts = orchard_sim::SimOptions {
        laps,
        ..Default::default()
    };
    orchard_sim::simulate(world, &opts, path, &mut |_| {}).expect("simulation runs")
}

/// Ground-truth poses of base_link from the bag.
pub fn truth_track(bag: &BagReader) -> PoseTrack {
    let msgs = bag
        .messages::<Odometry>(TOPIC_GROUND_TRUTH)
        .expect("truth topic");
    PoseTrack::new(msgs.into_iter().map(|(_, m)| {
        let p = m.pose.pose.position;
        let q = m.pose.pose.orientation;
        let rot = UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z));
        (
            m.header.stamp.to_stamp().expect("valid stamp"),
            Isometry3::from_parts(Translation3::new(p.x, p.y, p.z), rot),
        )
    }))
}

/// Motor-encoder readings from the bag.
pub fn motor_track(bag: &BagReader) -> AngleTrack {
    let msgs = bag
        .messages::<JointState>(TOPIC_LIDAR_MOTOR)
        .expect("motor topic");
    AngleTrack::new(msgs.into_iter().map(|(_, m)| {
        (
            m.header.stamp.to_stamp().expect("valid stamp"),
            m.position[0],
        )
    }))
}

/// base_link → lidar_mount from /tf_static.
pub fn lidar_mount(bag: &BagReader) -> Isometry3<f64> {
    let msgs = bag
        .messages::<TFMessage>(TOPIC_TF_STATIC)
        .expect("tf_static");
    let t = &msgs[0].1.transforms[0];
    let (tr, q) = (t.transform.translation, t.transform.rotation);
    Isometry3::from_parts(
        Translation3::new(tr.x, tr.y, tr.z),
        UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

/// Stamp helper.
pub fn secs(s: Stamp) -> f64 {
    s.secs()
}
