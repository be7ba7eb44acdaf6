//! Tests of lanes from block maps, row orders and coverage routes on the built-in worlds'
//! geometry.

use super::*;
use crate::check::check_path;
use crate::turns::TurnKind;
use crate::vehicle::SteeringModel;

/// A block map like the simulator's worlds: tree row i at y = i·W, end posts 1 m beyond the
/// first and last tree (x = −1 and x = L + 1); `jitter` moves every post by a fixed
/// pseudo-random amount up to that size, like mapping error.
fn block_map(rows: usize, w: f64, length: f64, jitter: f64) -> BlockMap {
    let ys: Vec<f64> = (0..rows).map(|i| i as f64 * w).collect();
    let mut m = BlockMap::straight_rows(&ys, -1.0, length + 1.0, 0.1);
    for l in &mut m.landmarks {
        let j = |a: f64| jitter * (a * (l.id as f64 + 1.0)).sin();
        l.position_m = [l.position_m[0] + j(1.7), l.position_m[1] + j(2.3)];
    }
    m
}

/// Built-in worlds: name, tree rows, W, row length, S, vehicle width.
const WORLDS: [(&str, usize, f64, f64, f64, f64); 3] = [
    ("flat", 8, 5.0, 110.0, 8.0, 1.5),
    ("steep", 8, 5.0, 100.0, 9.0, 1.5),
    ("narrow", 10, 3.0, 80.0, 12.0, 1.3),
];

/// Every lane once, turns alternating headlands and each re-checked, the whole route
/// continuous.
fn assert_route(route: &CoverageRoute, lanes: &[Lane], v: &VehicleParams, cfg: &CoverageConfig) {
    let mut seen = route.order.clone();
    seen.sort();
    assert_eq!(
        seen,
        (0..lanes.len()).collect::<Vec<_>>(),
        "every lane exactly once"
    );
    assert_eq!(route.segments.len(), 2 * lanes.len() - 1);
    for (i, seg) in route.segments.iter().enumerate() {
        match seg {
            RouteSegment::Row { lane, forward, .. } => {
                assert_eq!(i % 2, 0);
                assert_eq!(*lane, route.order[i / 2]);
                assert_eq!(*forward, (i / 2) % 2 == 0, "directions alternate");
            }
            RouteSegment::Turn {
                from,
                to,
                side,
                turn,
            } => {
                assert_eq!((*from, *to), (route.order[i / 2], route.order[i / 2 + 1]));
                assert_eq!(
                    *side,
                    if (i / 2) % 2 == 0 {
                        HeadlandSide::End
                    } else {
                        HeadlandSide::Start
                    }
                );
                let req = turn_request(
                    lanes,
                    &if cfg.lane_offsets_m.is_empty() {
                        vec![0.0; lanes.len()]
                    } else {
                        cfg.lane_offsets_m.clone()
                    },
                    *from,
                    *to,
                    *side,
                    cfg,
                );
                let c = check_path(
                    &turn.samples(0.05),
                    v,
                    &req.headland,
                    &req.corridors,
                    cfg.turn.clearance_m,
                );
                assert!(c.ok(), "{:?}", c.violations.first());
            }
        }
    }
    let pts = route.sample(0.05);
    for w in pts.windows(2) {
        let ds = w[1].s - w[0].s;
        assert!(ds > 0.0 && ds <= 0.05 + 1e-9);
        assert!(
            (w[1].position - w[0].position).norm() <= ds + 1e-4,
            "position jump at s = {}",
            w[0].s
        );
        assert!(
            (w[1].heading - w[0].heading).abs() <= v.max_curvature() * ds + 1e-4,
            "heading jump at s = {}",
            w[0].s
        );
    }
    assert!((pts.last().unwrap().s - route.length()).abs() < 1e-6);
}

#[test]
fn lanes_lie_between_tree_rows_on_the_row_end_lines() {
    let lanes = lanes_from_map(&block_map(8, 5.0, 110.0, 0.0)).unwrap();
    assert_eq!(lanes.len(), 7);
    let l = lanes[2];
    assert!(
        (l.start - Vec2::new(-1.0, 12.5)).norm() < 1e-12
            && (l.end - Vec2::new(111.0, 12.5)).norm() < 1e-12
    );
    assert!((l.width_m - 5.0).abs() < 1e-12 && (l.toward_next_row - Vec2::y()).norm() < 1e-12);
}

#[test]
fn built_in_worlds_are_covered_with_their_turns() {
    for (name, rows, w, length, s, width) in WORLDS {
        let v = VehicleParams {
            width_m: width,
            ..VehicleParams::orchard_default(SteeringModel::Paper)
        };
        let lanes = lanes_from_map(&block_map(rows, w, length, 0.0)).unwrap();
        let cfg = CoverageConfig::new(s);
        let route = plan_coverage(&lanes, &v, &cfg).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_route(&route, &lanes, &v, &cfg);
        let kinds: Vec<TurnKind> = route
            .segments
            .iter()
            .filter_map(|s| {
                if let RouteSegment::Turn { turn, .. } = s {
                    Some(turn.kind)
                } else {
                    None
                }
            })
            .collect();
        match name {
            "narrow" => {
                assert_eq!(route.order, (0..9).collect::<Vec<_>>());
                assert!(kinds.iter().all(|k| *k == TurnKind::Bulb));
            }
            _ => {
                assert_eq!(route.order, vec![0, 2, 4, 6, 3, 1, 5], "{name}");
                assert!(kinds.iter().all(|k| *k == TurnKind::SkipRow));
            }
        }
    }
}

#[test]
fn mapping_error_in_the_posts_is_tolerated() {
    let v = VehicleParams::orchard_default(SteeringModel::Paper);
    let lanes = lanes_from_map(&block_map(8, 5.0, 100.0, 0.2)).unwrap();
    let cfg = CoverageConfig::new(9.0);
    let route = plan_coverage(&lanes, &v, &cfg).unwrap();
    assert_route(&route, &lanes, &v, &cfg);
}

#[test]
fn lane_offsets_move_the_driving_lines() {
    let v = VehicleParams::orchard_default(SteeringModel::Paper);
    let lanes = lanes_from_map(&block_map(8, 5.0, 110.0, 0.0)).unwrap();
    let mut cfg = CoverageConfig::new(8.0);
    cfg.lane_offsets_m = vec![0.5, -0.5, 0.3, 0.0, -0.2, 0.4, -0.4];
    let route = plan_coverage(&lanes, &v, &cfg).unwrap();
    assert_route(&route, &lanes, &v, &cfg);
    for seg in &route.segments {
        if let RouteSegment::Row { lane, path, .. } = seg {
            assert!(
                (path.start.y - (lanes[*lane].start.y + cfg.lane_offsets_m[*lane])).abs() < 1e-12
            );
        }
    }
    cfg.lane_offsets_m[3] = 2.0;
    let e = plan_coverage(&lanes, &v, &cfg).unwrap_err().to_string();
    assert!(
        e.contains("lane 3 offset 2.00 m") && e.contains("at most ±1.45 m"),
        "{e}"
    );
    cfg.lane_offsets_m.pop();
    assert!(plan_coverage(&lanes, &v, &cfg)
        .unwrap_err()
        .to_string()
        .contains("6 offsets given for 7 lanes"));
}

#[test]
fn skip_orders_drive_each_lane_once_with_big_enough_jumps() {
    for k in 1..=4usize {
        for n in 1..=25usize {
            let order = order_lanes(n, |a, b, _| a.abs_diff(b) >= k);
            if n == 1 || n >= 2 * k {
                let order = order.unwrap_or_else(|| panic!("k = {k}, n = {n}"));
                let mut s = order.clone();
                s.sort();
                assert_eq!(s, (0..n).collect::<Vec<_>>());
                assert!(
                    order.windows(2).all(|w| w[0].abs_diff(w[1]) >= k),
                    "k = {k}: {order:?}"
                );
            } else {
                assert!(order.is_none(), "k = {k}, n = {n}: {order:?}");
            }
        }
    }
    // Different headlands allow different turns: adjacent only at the end side.
    let order = order_lanes(6, |a, b, side| {
        side == HeadlandSide::End && a.abs_diff(b) == 1 || a.abs_diff(b) >= 2
    })
    .unwrap();
    assert!(
        order
            .windows(2)
            .enumerate()
            .all(|(p, w)| p % 2 == 0 || w[0].abs_diff(w[1]) >= 2),
        "{order:?}"
    );
}

#[test]
fn too_few_lanes_for_the_skip_fail() {
    // 3 tree rows = 2 lanes in the flat world: a skip-row turn needs a lane two away.
    let v = VehicleParams::orchard_default(SteeringModel::Paper);
    let lanes = lanes_from_map(&block_map(3, 5.0, 50.0, 0.0)).unwrap();
    let e = plan_coverage(&lanes, &v, &CoverageConfig::new(8.0))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("all 2 lanes") && e.contains("bulb turn to the row 1 away does not fit"),
        "{e}"
    );
}

#[test]
fn short_headlands_fail_with_the_turn_planner_reason() {
    let v = VehicleParams::orchard_default(SteeringModel::Paper);
    let lanes = lanes_from_map(&block_map(8, 5.0, 110.0, 0.0)).unwrap();
    let e = plan_coverage(&lanes, &v, &CoverageConfig::new(5.0))
        .unwrap_err()
        .to_string();
    assert!(e.contains("S = 5.00 m") && e.contains("R = 3.63 m"), "{e}");
}

#[test]
fn bad_maps_are_refused() {
    let mut m = block_map(4, 5.0, 50.0, 0.0);
    m.rows.remove(2);
    assert!(lanes_from_map(&m)
        .unwrap_err()
        .to_string()
        .contains("without gaps"));
    let m = block_map(1, 5.0, 50.0, 0.0);
    assert!(lanes_from_map(&m)
        .unwrap_err()
        .to_string()
        .contains("at least 2 tree rows"));
}

#[test]
fn a_bowed_lane_is_driven_along_its_arc_and_its_turns_fit() {
    let v = VehicleParams::orchard_default(SteeringModel::Paper);
    let mut map = block_map(8, 5.0, 100.0, 0.0);
    for r in &mut map.rows {
        r.bow_m = 0.8;
    }
    let lanes = lanes_from_map(&map).unwrap();
    assert!(lanes.iter().all(|l| (l.bow_m - 0.8).abs() < 1e-12));
    let l = lanes[3];
    let (len, n) = (l.length(), Vec2::new(-l.direction().y, l.direction().x));
    for forward in [true, false] {
        let path = l.driving_path(0.0, forward);
        let pts = path.sample(0.05);
        let (first, last) = (pts.first().unwrap(), pts.last().unwrap());
        let (a, b) = if forward {
            (l.start, l.end)
        } else {
            (l.end, l.start)
        };
        assert!((first.position - a).norm() < 1e-9 && (last.position - b).norm() < 1e-6);
        // Every point of the arc on the lane's bowed centre line (the arc and the parabola
        // differ by well under a centimetre at this bow).
        for p in &pts {
            let d = p.position - l.start;
            let along = d.dot(&l.direction());
            assert!((d.dot(&n) - l.centre_offset(along)).abs() < 0.01, "{p:?}");
        }
        assert!((l.centre_offset(0.5 * len) - 0.8).abs() < 1e-12);
    }
    let cfg = CoverageConfig::new(9.0);
    let route = plan_coverage(&lanes, &v, &cfg).unwrap_or_else(|e| panic!("{e}"));
    assert_route(&route, &lanes, &v, &cfg);
}
