//! Every taped post produces high-intensity returns when in range, and nothing else does except
//! the configured false reflector. Points are projected from the bag alone (ground-truth poses,
//! motor encoder, /tf_static), as a mapping program would.

mod common;

use orchard_io::ros::LaserScan;
use orchard_io::BagReader;
use orchard_perception::projection::project_line;
use orchard_perception::ScanLineRef;
use orchard_sim::record::TOPIC_SCAN;

/// Intensity separating retro-reflective returns from everything else.
const RETRO_THRESHOLD: f32 = 4000.0;

#[test]
fn only_tape_and_false_reflectors_return_high_intensity() {
    let dir = tempfile::tempdir().unwrap();
    let world = common::tiny_world(None);
    let path = dir.path().join("tiny.mcap");
    common::simulate(&world, &path, 1);
    let bag = BagReader::open(&path).unwrap();
    let poses = common::truth_track(&bag);
    let motor = common::motor_track(&bag);
    let mount = common::lidar_mount(&bag);
    let scans = bag.messages::<LaserScan>(TOPIC_SCAN).unwrap();
    let mut pts = Vec::new();
    let mut diffuse_max = 0.0f32;
    for (_, s) in &scans {
        let line = ScanLineRef {
            stamp: s.header.stamp.to_stamp().unwrap(),
            angle_min: s.angle_min as f64,
            angle_increment: s.angle_increment as f64,
            time_increment: s.time_increment as f64,
            range_min: s.range_min as f64,
            range_max: s.range_max as f64,
            ranges: &s.ranges,
            intensities: &s.intensities,
        };
        let before = pts.len();
        project_line(&line, &mount, &motor, &poses, &mut pts);
        // Keep only the bright points to bound memory; track the brightest dim one.
        let mut k = before;
        for i in before..pts.len() {
            if pts[i].intensity >= RETRO_THRESHOLD {
                pts[k] = pts[i];
                k += 1;
            } else {
                diffuse_max = diffuse_max.max(pts[i].intensity);
            }
        }
        pts.truncate(k);
    }
    let lm = &world.config.landmarks;
    let mut post_hits = vec![0usize; world.landmarks.len()];
    let mut reflector_hits = vec![0usize; world.reflectors.len()];
    for p in &pts {
        let xy = p.p.xy();
        let post = world
            .landmarks
            .iter()
            .position(|l| (nalgebra::Vector2::from(l.world) - xy).norm() < lm.post_radius_m + 0.1);
        let refl = world
            .reflectors
            .iter()
            .position(|r| (nalgebra::Vector2::from(r.world) - xy).norm() < 0.25 + 0.1);
        match (post, refl) {
            (Some(i), _) => {
                let l = &world.landmarks[i];
                assert!(
                    (p.p.z - l.tape_z).abs() < 0.5 * lm.tape_band_m + 0.08,
                    "bright point at z {:.2} outside the tape band of post {i} ({:.2})",
                    p.p.z,
                    l.tape_z
                );
                post_hits[i] += 1;
            }
            (None, Some(i)) => reflector_hits[i] += 1,
            (None, None) => panic!(
                "bright point at {:?} (intensity {}) is on no post or reflector",
                p.p, p.intensity
            ),
        }
    }
    for (i, n) in post_hits.iter().enumerate() {
        assert!(*n >= 5, "post {i} gave only {n} bright returns");
    }
    assert!(
        reflector_hits[0] >= 5,
        "the vest gave {} bright returns",
        reflector_hits[0]
    );
    assert!(
        diffuse_max < RETRO_THRESHOLD * 0.5,
        "a diffuse surface returned {diffuse_max}"
    );
}
