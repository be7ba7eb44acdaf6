//! Helpers shared by the mapping integration tests: simulate a bag, measure a map's errors.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// Simulates `laps` mapping laps of `w` into `dir/name`.
pub fn simulate(w: &orchard_world::World, dir: &Path, name: &str, laps: u32) -> PathBuf {
    let path = dir.join(name);
    let opts = orchard_sim::SimOptions {
        laps,
        ..Default::default()
    };
    orchard_sim::simulate(w, &opts, &path, &mut |_| {}).expect("simulation runs");
    path
}

/// Block-frame distance of each mapped landmark to its nearest true post, both in the same
/// block frame (origin at the start-side post of row 0, x along the rows).
pub fn landmark_errors(w: &orchard_world::World, map: &orchard_io::map::BlockMap) -> Vec<f64> {
    let origin = w
        .landmarks
        .iter()
        .find(|l| {
            matches!(
                l.kind,
                orchard_world::LandmarkKind::RowEnd {
                    row: 0,
                    end: orchard_world::RowEnd::Start
                }
            )
        })
        .expect("row 0 has a start post");
    map.landmarks
        .iter()
        .map(|m| {
            w.landmarks
                .iter()
                .map(|l| {
                    ((l.block[0] - origin.block[0] - m.position_m[0]).powi(2)
                        + (l.block[1] - origin.block[1] - m.position_m[1]).powi(2))
                    .sqrt()
                })
                .fold(f64::INFINITY, f64::min)
        })
        .collect()
}
