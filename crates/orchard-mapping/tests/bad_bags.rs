//! Bags with broken data — scans that see nothing, encoder time going backwards, a gap in the
//! scans, NaN ranges — give a clear error or a map with a warning, never a panic, with both
//! mapping methods. Each bad bag is a simulated bag rewritten with one defect.

use std::path::{Path, PathBuf};

use orchard_io::ros::{JointState, LaserScan, Odometry, TFMessage};
use orchard_io::{BagReader, BagWriter};
use orchard_mapping::{map_bag, MapOptions, Method};

mod common;

const SMALL: &str = r#"
name = "small"
seed = 4
[block]
rows = 2
row_length_m = 20.0
"#;

fn simulate(dir: &Path) -> PathBuf {
    let w = orchard_world::World::build(orchard_world::parse(SMALL, "small").unwrap()).unwrap();
    common::simulate(&w, dir, "good.mcap", 2)
}

/// Copies `src` to `dst`, passing scans and encoder messages through the given edits.
fn rewrite(
    src: &Path,
    dst: &Path,
    scan: impl Fn(usize, &mut LaserScan) -> bool,
    joints: impl Fn(usize, &mut JointState),
) {
    let r = BagReader::open(src).unwrap();
    let mut w = BagWriter::create(dst).unwrap();
    let tfs = w.add_latched_topic::<TFMessage>("/tf_static").unwrap();
    let odo = w.add_topic::<Odometry>("/ground_truth/odom").unwrap();
    let js = w.add_topic::<JointState>("/vehicle/joint_states").unwrap();
    let motor = w.add_topic::<JointState>("/lidar/motor").unwrap();
    let sc = w.add_topic::<LaserScan>("/lidar/scan").unwrap();
    for (t, m) in r.messages::<TFMessage>("/tf_static").unwrap() {
        w.write(tfs, t, &m).unwrap();
    }
    for (t, m) in r.messages::<Odometry>("/ground_truth/odom").unwrap() {
        w.write(odo, t, &m).unwrap();
    }
    for (i, (t, mut m)) in r
        .messages::<JointState>("/vehicle/joint_states")
        .unwrap()
        .into_iter()
        .enumerate()
    {
        joints(i, &mut m);
        w.write(js, t, &m).unwrap();
    }
    for (t, m) in r.messages::<JointState>("/lidar/motor").unwrap() {
        w.write(motor, t, &m).unwrap();
    }
    for (i, (t, mut m)) in r
        .messages::<LaserScan>("/lidar/scan")
        .unwrap()
        .into_iter()
        .enumerate()
    {
        if scan(i, &mut m) {
            w.write(sc, t, &m).unwrap();
        }
    }
    for name in ["vehicle", "orchard"] {
        if let Some(meta) = r.metadata(name).unwrap() {
            w.metadata(name, &meta).unwrap();
        }
    }
    w.finish().unwrap();
}

/// Maps with both methods; returns, per method, the error text or the map's warnings.
fn map_both(path: &Path) -> Vec<Result<Vec<String>, String>> {
    [Method::Graph, Method::Paper]
        .into_iter()
        .map(|method| {
            let opts = MapOptions {
                method,
                ..Default::default()
            };
            map_bag(path, &opts)
                .map(|o| o.map.warnings)
                .map_err(|e| e.to_string())
        })
        .collect()
}

#[test]
fn scans_that_see_nothing_give_an_error_or_an_empty_map_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let good = simulate(dir.path());
    let bad = dir.path().join("blind.mcap");
    rewrite(
        &good,
        &bad,
        |_, s| {
            s.ranges.iter_mut().for_each(|r| *r = f32::NAN);
            s.intensities.iter_mut().for_each(|i| *i = 0.0);
            true
        },
        |_, _| {},
    );
    for r in map_both(&bad) {
        match r {
            Ok(warnings) => assert!(
                warnings.iter().any(|w| w.contains("no landmarks")),
                "{warnings:?}"
            ),
            Err(e) => assert!(e.contains("landmark"), "{e}"),
        }
    }
}

#[test]
fn encoder_time_going_backwards_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let good = simulate(dir.path());
    let bad = dir.path().join("backwards.mcap");
    rewrite(
        &good,
        &bad,
        |_, _| true,
        |i, m| {
            if i == 500 {
                m.header.stamp.sec -= 5;
            }
        },
    );
    for r in map_both(&bad) {
        let e = r.expect_err("time going backwards must not map silently");
        assert!(e.contains("backwards"), "{e}");
    }
}

#[test]
fn a_gap_in_the_scans_and_nan_ranges_give_a_map_with_warnings() {
    let dir = tempfile::tempdir().unwrap();
    let good = simulate(dir.path());
    let bad = dir.path().join("gappy.mcap");
    // Ten seconds without scans, and every 7th beam a NaN.
    rewrite(
        &good,
        &bad,
        |i, s| {
            s.ranges.iter_mut().step_by(7).for_each(|r| *r = f32::NAN);
            !(1200..1600).contains(&i)
        },
        |_, _| {},
    );
    // The map is built and says that scans are missing; NaN beams are no-returns (the
    // scanner gives them for open sky too) and are skipped.
    for r in map_both(&bad) {
        let warnings = r.expect("a gap and NaN beams still give a map");
        assert!(
            warnings
                .iter()
                .any(|w| w.contains("gaps in the scans") && w.contains("10.0 s")),
            "{warnings:?}"
        );
    }
}
