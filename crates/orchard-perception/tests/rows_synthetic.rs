//! Row detection on synthetic sweeps: noisy trunks with missing trees and clutter, porous canopy
//! hedges, random vehicle offsets and headings; the recovered lateral offset and heading error
//! against the truth.

mod common;

use common::{canopy_returns, clutter, trunk_returns, Block};
use orchard_core::{Iso2, Vec2};
use orchard_perception::rows::{detect_rows, RowConfig, RowError, Side};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

const SENSOR: Vec2 = Vec2::new(2.3, 0.0);

/// A vehicle pose in the block frame with lateral offset `off` from the alley centre and heading
/// `psi` relative to the rows.
fn pose(x: f64, off: f64, psi: f64) -> Iso2 {
    Iso2::new(Vec2::new(x, off), psi)
}

/// Errors of the recovered offset and heading over random scenes.
#[derive(Debug, Default)]
struct Errors {
    worst_offset_m: f64,
    worst_heading_deg: f64,
    rms_offset_m: f64,
    rms_heading_deg: f64,
    lowest_confidence: f64,
}

/// Runs `trials` random scenes made by `scene`: vehicle offset from the alley centre uniform in
/// ±0.8 m and heading relative to the rows uniform in ±10°.
fn errors(trials: u64, scene: impl Fn(&mut Pcg64Mcg, &Iso2) -> Vec<Vec2>) -> Errors {
    let mut e = Errors {
        lowest_confidence: 1.0,
        ..Errors::default()
    };
    for trial in 0..trials {
        let mut rng = Pcg64Mcg::seed_from_u64(1000 + trial);
        let off = rng.random_range(-0.8..0.8);
        let psi = rng.random_range(-10f64..10.0).to_radians();
        let p = pose(rng.random_range(10.0..30.0), off, psi);
        let pts = scene(&mut rng, &p);
        let r = detect_rows(
            &pts,
            &RowConfig {
                seed: trial,
                ..RowConfig::default()
            },
        )
        .unwrap_or_else(|e| panic!("trial {trial}: {e}"));
        let (eo, eh) = (
            (r.lateral_offset_m - off).abs(),
            (r.heading_error_rad - psi).abs().to_degrees(),
        );
        e.worst_offset_m = e.worst_offset_m.max(eo);
        e.worst_heading_deg = e.worst_heading_deg.max(eh);
        e.rms_offset_m += eo * eo / trials as f64;
        e.rms_heading_deg += eh * eh / trials as f64;
        e.lowest_confidence = e.lowest_confidence.min(r.confidence);
    }
    e.rms_offset_m = e.rms_offset_m.sqrt();
    e.rms_heading_deg = e.rms_heading_deg.sqrt();
    e
}

/// Trunk returns of both rows (range noise 2 cm) plus uniform clutter of a quarter as many points.
fn trunk_scene(rng: &mut Pcg64Mcg, p: &Iso2, jitter: f64) -> Vec<Vec2> {
    let block = Block::new(rng, 5.0, 1.2, 0.0, 60.0, jitter, 0.15);
    let mut pts = trunk_returns(rng, &block.left, block.trunk_radius_m, p, SENSOR, 0.02);
    pts.extend(trunk_returns(
        rng,
        &block.right,
        block.trunk_radius_m,
        p,
        SENSOR,
        0.02,
    ));
    let n = pts.len() / 4;
    pts.extend(clutter(rng, n));
    pts
}

#[test]
fn straight_trunk_rows_with_gaps_and_clutter_give_offset_and_heading() {
    // Trees 2 cm off their sites (a trellised row), 15 % missing.
    let e = errors(40, |rng, p| trunk_scene(rng, p, 0.02));
    eprintln!("straight trunk rows: {e:?}");
    assert!(
        e.worst_offset_m < 0.06 && e.worst_heading_deg < 1.0,
        "{e:?}"
    );
}

#[test]
fn jittered_trunk_rows_give_offset_and_heading_to_the_rows_spread() {
    // Trees 5 cm off their sites (the built-in worlds): the ~8 trunks in view define the row
    // only to a few centimetres, and the offset at the rear axle is extrapolated from them.
    let e = errors(40, |rng, p| trunk_scene(rng, p, 0.05));
    eprintln!("jittered trunk rows: {e:?}");
    assert!(
        e.rms_offset_m < 0.05 && e.worst_offset_m < 0.10 && e.worst_heading_deg < 1.0,
        "{e:?}"
    );
}

#[test]
fn porous_canopy_hedges_give_offset_and_heading() {
    // Canopies of radius 0.75 m on trees 1.2 m apart: a scalloped face, returns 0.4 m deep on
    // average; the window cuts the scallops at different phases on the two sides, which tilts
    // the fit by a few tenths of a degree.
    let e = errors(40, |rng, p| {
        let block = Block::new(rng, 5.0, 1.2, 0.0, 60.0, 0.02, 0.05);
        let mut pts = canopy_returns(rng, &block.left, 0.75, 0.4, 60.0, p, SENSOR);
        pts.extend(canopy_returns(
            rng,
            &block.right,
            0.75,
            0.4,
            60.0,
            p,
            SENSOR,
        ));
        let n = pts.len() / 10;
        pts.extend(clutter(rng, n));
        pts
    });
    eprintln!("canopy hedges: {e:?}");
    assert!(e.rms_offset_m < 0.05 && e.rms_heading_deg < 0.5, "{e:?}");
    assert!(
        e.worst_offset_m < 0.12 && e.worst_heading_deg < 1.2,
        "{e:?}"
    );
}

#[test]
fn headland_with_one_row_end_is_not_a_row() {
    // The vehicle in the headland, past the end of the rows, turned 90° toward the right row's
    // end: only the right row's last trunks are in the window, on one side.
    let mut rng = Pcg64Mcg::seed_from_u64(9);
    let block = Block::new(&mut rng, 5.0, 1.2, 0.0, 30.0, 0.05, 0.0);
    let p = Iso2::new(Vec2::new(34.0, 2.5), -std::f64::consts::FRAC_PI_2);
    let mut pts = trunk_returns(&mut rng, &block.left, 0.06, &p, SENSOR, 0.02);
    pts.extend(trunk_returns(
        &mut rng,
        &block.right,
        0.06,
        &p,
        SENSOR,
        0.02,
    ));
    let err = detect_rows(&pts, &RowConfig::default()).unwrap_err();
    assert!(
        matches!(
            err,
            RowError::TooFewPoints { .. } | RowError::NoConsensus { .. }
        ),
        "{err}"
    );
}

#[test]
fn last_row_of_the_block_is_one_sided() {
    let mut rng = Pcg64Mcg::seed_from_u64(10);
    let block = Block::new(&mut rng, 5.0, 1.2, 0.0, 60.0, 0.05, 0.0);
    let p = pose(20.0, 0.0, 0.0);
    let pts = trunk_returns(&mut rng, &block.left, 0.06, &p, SENSOR, 0.02);
    assert!(matches!(
        detect_rows(&pts, &RowConfig::default()),
        Err(RowError::TooFewPoints {
            side: Side::Right,
            ..
        })
    ));
}

#[test]
fn a_seeded_scene_gives_the_same_rows_every_time() {
    let run = || {
        let mut rng = Pcg64Mcg::seed_from_u64(11);
        let block = Block::new(&mut rng, 5.0, 1.2, 0.0, 60.0, 0.05, 0.1);
        let p = pose(15.0, 0.3, 0.05);
        let mut pts = trunk_returns(&mut rng, &block.left, 0.06, &p, SENSOR, 0.03);
        pts.extend(trunk_returns(
            &mut rng,
            &block.right,
            0.06,
            &p,
            SENSOR,
            0.03,
        ));
        pts.extend(clutter(&mut rng, 100));
        detect_rows(
            &pts,
            &RowConfig {
                seed: 5,
                ..RowConfig::default()
            },
        )
        .unwrap()
    };
    assert_eq!(run(), run());
}
