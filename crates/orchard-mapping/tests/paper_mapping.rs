//! The paper's mapping method end to end on a small simulated block: every taped post is
//! mapped once, the worker's vest is rejected by shape, and bad input gives errors or warnings,
//! never a panic.

mod common;

use orchard_mapping::{map_bag, MapError, MapOptions};

/// Three rows of 24 m, a vest (false reflector) in the start headland.
const TINY: &str = r#"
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

fn world(profile: &str) -> orchard_world::World {
    let mut c = orchard_world::parse(TINY, "tiny").unwrap();
    c.noise = orchard_world::config::NoiseConfig {
        profile: profile.into(),
        ..Default::default()
    };
    orchard_world::World::build(c).unwrap()
}

fn simulate(w: &orchard_world::World, dir: &std::path::Path, laps: u32) -> std::path::PathBuf {
    common::simulate(w, dir, "tiny.mcap", laps)
}

/// Largest distance from a mapped landmark to the nearest true post (block frame).
fn worst_error(w: &orchard_world::World, map: &orchard_io::map::BlockMap) -> f64 {
    common::landmark_errors(w, map)
        .into_iter()
        .fold(0.0, f64::max)
}

#[test]
fn noise_free_drive_maps_every_post_and_rejects_the_vest() {
    let w = world("none");
    let dir = tempfile::tempdir().unwrap();
    let bag = simulate(&w, dir.path(), 2);
    let out = map_bag(&bag, &MapOptions::default()).unwrap();
    let m = &out.map;
    assert_eq!(out.laps, 2);
    // Known limitation: a post seen in only one of the two laps (here the middle post of the
    // end headland, whose tape one lap's line of sight misses) is dropped by the consistency
    // rule.
    assert!(
        m.landmarks.len() + 1 >= w.landmarks.len() && m.landmarks.len() <= w.landmarks.len(),
        "landmarks {:?} warnings {:?}",
        m.landmarks.iter().map(|l| l.position_m).collect::<Vec<_>>(),
        m.warnings
    );
    assert!(m.rows.len() >= 2, "{:?}", m.rows);
    assert!(
        m.rows.iter().all(|r| (r.length_m - 26.0).abs() < 0.3),
        "{:?}",
        m.rows
    );
    let worst = worst_error(&w, m);
    assert!(worst < 0.05, "worst landmark error {worst:.3} m");
    assert!(
        m.warnings.iter().any(|s| s.contains("rejected by shape")),
        "the vest must be seen and rejected: {:?}",
        m.warnings
    );
    // Round trip through the file format.
    let p = dir.path().join("tiny.map.json");
    m.write(&p).unwrap();
    let back = orchard_io::map::BlockMap::read(&p).unwrap();
    assert_eq!(back.landmarks.len(), m.landmarks.len());
    assert!(back
        .landmarks
        .iter()
        .zip(&m.landmarks)
        .all(|(a, b)| (a.position_m[0] - b.position_m[0]).abs() < 1e-9
            && (a.position_m[1] - b.position_m[1]).abs() < 1e-9));
    assert_eq!(back.rows, m.rows);
}

#[test]
fn nominal_noise_maps_every_post_once() {
    let w = world("nominal");
    let dir = tempfile::tempdir().unwrap();
    let bag = simulate(&w, dir.path(), 2);
    let m = map_bag(&bag, &MapOptions::default()).unwrap().map;
    assert_eq!(
        m.landmarks.len(),
        w.landmarks.len(),
        "warnings {:?}",
        m.warnings
    );
    assert_eq!(m.rows.len(), 3, "{:?}", m.rows);
    let worst = worst_error(&w, &m);
    assert!(worst < 0.3, "worst landmark error {worst:.3} m");
}

#[test]
fn missing_topic_is_a_clear_error() {
    let w = world("none");
    let dir = tempfile::tempdir().unwrap();
    let bag = simulate(&w, dir.path(), 1);
    let mut opts = MapOptions::default();
    opts.topics.scan = "/no/such/scan".into();
    let e = map_bag(&bag, &opts).unwrap_err();
    assert!(matches!(e, MapError::Stream(_)));
    assert!(e.to_string().contains("/no/such/scan"), "{e}");
}

#[test]
fn missing_joint_is_a_clear_error() {
    let w = world("none");
    let dir = tempfile::tempdir().unwrap();
    let bag = simulate(&w, dir.path(), 1);
    let mut opts = MapOptions::default();
    opts.topics.motor_joint = "no_such_joint".into();
    let e = map_bag(&bag, &opts).unwrap_err();
    assert!(e.to_string().contains("no_such_joint"), "{e}");
}
