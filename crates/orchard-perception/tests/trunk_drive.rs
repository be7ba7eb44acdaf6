//! Trunk tracking on a simulated drive down an alley: noisy trunk returns, grass clutter, noisy
//! odometry. Checks the tracking error against the true trunks, that the filter jumps to each
//! trunk in order without skipping one, and what it does at a missing tree.

mod common;

use common::{n01, to_vehicle, trunk_returns, Block};
use orchard_core::{Iso2, Vec2};
use orchard_perception::rows::Side;
use orchard_perception::trunks::{TrackStatus, TrunkConfig, TrunkEstimate, TrunkTracker};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

const SENSOR: Vec2 = Vec2::new(2.3, 0.0);
/// Time between updates (s) and speed (m/s): 0.24 m per update, a fifth of the tree spacing.
const DT: f64 = 0.2;
const SPEED: f64 = 1.2;

/// One update of the drive: the true pose and the tracker's estimate.
struct Step {
    pose: Iso2,
    estimate: Option<TrunkEstimate>,
}

/// The vehicle weaving gently along the alley (±0.15 m, heading within ±3°), from x = −3 m for
/// `steps` updates. Per update: trunk returns of both rows (2 cm range noise), 20 grass points
/// at trunk height near the tracked row, odometry with 2 % scale noise, 1 cm lateral and 0.003
/// rad heading noise.
fn drive(block: &Block, side: Side, steps: usize, seed: u64) -> Vec<Step> {
    drive_with(
        block,
        TrunkConfig {
            side,
            seed,
            ..TrunkConfig::default()
        },
        steps,
        seed,
    )
}

fn drive_with(block: &Block, cfg: TrunkConfig, steps: usize, seed: u64) -> Vec<Step> {
    let side = cfg.side;
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let pose_at = |t: f64| {
        let x = -3.0 + SPEED * t;
        let y = 0.15 * (0.3 * t).sin();
        let heading = (0.15 * 0.3 * (0.3 * t).cos() / SPEED).atan();
        Iso2::new(Vec2::new(x, y), heading)
    };
    let mut tracker = TrunkTracker::new(cfg).unwrap();
    let mut out = Vec::new();
    let mut prev = pose_at(0.0);
    for k in 0..steps {
        let pose = pose_at(k as f64 * DT);
        let truth = prev.inverse() * pose;
        let t = truth.translation.vector;
        let odom = Iso2::new(
            Vec2::new(
                t.x * (1.0 + 0.02 * n01(&mut rng)),
                t.y + 0.01 * n01(&mut rng),
            ),
            truth.rotation.angle() + 0.003 * n01(&mut rng),
        );
        let mut pts = trunk_returns(
            &mut rng,
            &block.left,
            block.trunk_radius_m,
            &pose,
            SENSOR,
            0.02,
        );
        pts.extend(trunk_returns(
            &mut rng,
            &block.right,
            block.trunk_radius_m,
            &pose,
            SENSOR,
            0.02,
        ));
        let sign = if side == Side::Left { 1.0 } else { -1.0 };
        pts.extend((0..20).map(|_| {
            Vec2::new(
                rng.random_range(2.3..10.0),
                sign * rng.random_range(1.0..4.0),
            )
        }));
        let estimate = tracker.update(&odom, &pts).cloned();
        out.push(Step { pose, estimate });
        prev = pose;
    }
    out
}

/// For each update with an estimate: the index of the nearest true trunk and the distance to it.
fn nearest(trunks: &[Vec2], s: &Step) -> Option<(usize, f64)> {
    let e = s.estimate.as_ref()?;
    trunks
        .iter()
        .map(|t| (to_vehicle(&s.pose, t) - e.position).norm())
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

struct Summary {
    order: Vec<usize>,
    rms_error_m: f64,
    max_error_m: f64,
    rms_lateral_error_m: f64,
    missing_reported: usize,
}

fn summarise(block: &Block, side: Side, steps: &[Step]) -> Summary {
    let trunks = if side == Side::Left {
        &block.left
    } else {
        &block.right
    };
    let row_y = if side == Side::Left {
        block.row_spacing_m / 2.0
    } else {
        -block.row_spacing_m / 2.0
    };
    let (mut order, mut sq, mut max, mut lat_sq, mut n, mut missing) =
        (Vec::new(), 0.0, 0.0f64, 0.0, 0usize, 0usize);
    for s in steps {
        let Some((i, d)) = nearest(trunks, s) else {
            continue;
        };
        let e = s.estimate.as_ref().unwrap();
        if order.last() != Some(&i) {
            order.push(i);
        }
        if e.jumped {
            missing += e.missing_trees;
        }
        sq += d * d;
        max = max.max(d);
        lat_sq += (e.lateral_distance_m - (row_y - s.pose.translation.vector.y).abs()).powi(2);
        n += 1;
    }
    Summary {
        order,
        rms_error_m: (sq / n as f64).sqrt(),
        max_error_m: max,
        rms_lateral_error_m: (lat_sq / n as f64).sqrt(),
        missing_reported: missing,
    }
}

#[test]
fn each_trunk_is_tracked_in_order_within_a_few_centimetres() {
    let mut rng = Pcg64Mcg::seed_from_u64(21);
    let block = Block::new(&mut rng, 5.0, 1.2, 0.0, 40.0, 0.05, 0.0);
    for side in [Side::Left, Side::Right] {
        let steps = drive(&block, side, 150, 3);
        let s = summarise(&block, side, &steps);
        eprintln!(
            "{side}: trunks {:?}, rms error {:.3} m, max {:.3} m, lateral rms {:.3} m",
            s.order, s.rms_error_m, s.max_error_m, s.rms_lateral_error_m
        );
        assert!(s.order.len() >= 25, "{:?}", s.order);
        assert!(
            s.order.windows(2).all(|w| w[1] == w[0] + 1),
            "a trunk was skipped or revisited: {:?}",
            s.order
        );
        assert_eq!(s.missing_reported, 0);
        assert!(
            s.rms_error_m < 0.03 && s.max_error_m < 0.08,
            "rms {} max {}",
            s.rms_error_m,
            s.max_error_m
        );
        // Against the nominal row line: the trunks stand ~5 cm off it, and the first trunks
        // span too little to give the line's direction.
        assert!(
            s.rms_lateral_error_m < 0.05,
            "lateral rms {}",
            s.rms_lateral_error_m
        );
        let jumps = steps
            .iter()
            .filter(|s| s.estimate.as_ref().is_some_and(|e| e.jumped))
            .count();
        assert_eq!(jumps, s.order.len() - 1);
        let last = steps.last().and_then(|s| s.estimate.as_ref()).unwrap();
        assert_eq!(last.trunk_index, s.order.len() - 1);
        assert_eq!(last.status, TrackStatus::Tracking);
        assert!(last.covariance.trace().sqrt() < 0.05);
    }
}

#[test]
fn a_missing_tree_is_jumped_over_and_reported() {
    let mut rng = Pcg64Mcg::seed_from_u64(22);
    let mut block = Block::new(&mut rng, 5.0, 1.2, 0.0, 40.0, 0.05, 0.0);
    let gone = block.left.remove(8); // the tree at about x = 9.6 m
    let steps = drive(&block, Side::Left, 100, 4);
    let s = summarise(&block, Side::Left, &steps);
    eprintln!(
        "missing tree: trunks {:?} (indices after removing the one at {:.1} m), rms {:.3} m",
        s.order, gone.x, s.rms_error_m
    );
    assert!(
        s.order.windows(2).all(|w| w[1] == w[0] + 1),
        "{:?}",
        s.order
    );
    assert!(
        s.order.contains(&7) && s.order.contains(&8),
        "{:?}",
        s.order
    );
    assert_eq!(s.missing_reported, 1);
    let jump = steps
        .iter()
        .filter_map(|s| s.estimate.as_ref())
        .find(|e| e.jumped && e.missing_trees == 1)
        .unwrap();
    assert!(jump.trunk_index >= 1);
    assert!(s.rms_error_m < 0.03);
}

#[test]
fn a_seeded_drive_gives_the_same_estimates() {
    let mut rng = Pcg64Mcg::seed_from_u64(23);
    let block = Block::new(&mut rng, 5.0, 1.2, 0.0, 20.0, 0.05, 0.1);
    let a: Vec<_> = drive(&block, Side::Left, 40, 5)
        .into_iter()
        .map(|s| s.estimate)
        .collect();
    let b: Vec<_> = drive(&block, Side::Left, 40, 5)
        .into_iter()
        .map(|s| s.estimate)
        .collect();
    assert_eq!(a, b);
}
