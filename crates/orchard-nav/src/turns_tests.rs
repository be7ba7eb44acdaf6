//! Tests of the turn planner against the built-in worlds' numbers and infeasible cases.

use super::*;
use crate::vehicle::SteeringModel;

/// Built-in worlds (`crates/orchard-world/worlds/*.toml`): name, row spacing W, headland S,
/// vehicle width.
const WORLDS: [(&str, f64, f64, f64); 3] = [
    ("flat", 5.0, 8.0, 1.5),
    ("steep", 5.0, 9.0, 1.5),
    ("narrow", 3.0, 12.0, 1.3),
];

fn vehicle(model: SteeringModel, width: f64) -> VehicleParams {
    VehicleParams {
        width_m: width,
        ..VehicleParams::orchard_default(model)
    }
}

/// Every property a planned turn must have, checked from its samples alone.
fn assert_drivable(t: &Turn, req: &TurnRequest, v: &VehicleParams, cfg: &TurnConfig) {
    let samples = t.samples(cfg.sample_step_m);
    let again = check_path(&samples, v, &req.headland, &req.corridors, cfg.clearance_m);
    assert!(again.ok(), "{:?}", again.violations.first());
    assert!(again.max_curvature <= v.max_curvature() * (1.0 + 1e-9));
    assert!(again.max_sharpness <= v.max_sharpness() * (1.0 + 1e-6));
    assert!(again.max_depth_m <= req.headland.depth_m - cfg.clearance_m);
    let first = samples[0];
    assert!((first.position - req.exit.translation.vector).norm() < 1e-12);
    let last = samples.last().unwrap();
    assert!(
        (last.position - req.entry.translation.vector).norm() < 1e-4,
        "ends {} from the entry",
        (last.position - req.entry.translation.vector).norm()
    );
    assert!(wrap_angle(last.heading - req.entry.rotation.angle()).abs() < 1e-6);
    // Straight run-in on the entry line: zero curvature and no lateral offset over its length.
    let dir = req.entry.rotation * Vec2::x();
    for p in samples
        .iter()
        .filter(|p| p.s >= last.s - cfg.run_in_m + 1e-9)
    {
        assert_eq!(p.curvature, 0.0);
        let d = p.position - req.entry.translation.vector;
        assert!((d.x * dir.y - d.y * dir.x).abs() < 1e-4);
    }
    assert!(t.run_in_m >= cfg.run_in_m - 1e-9 && t.run_out_m >= 0.0);
}

#[test]
fn built_in_worlds_get_verified_turns() {
    let cfg = TurnConfig::default();
    // (world, model) → (kind, rows apart), as measured.
    let expect = |name: &str, model| match (name, model) {
        ("narrow", _) => (TurnKind::Bulb, 1),
        _ => (TurnKind::SkipRow, 2),
    };
    for model in [SteeringModel::Paper, SteeringModel::Bicycle] {
        for (name, w, s, width) in WORLDS {
            let v = vehicle(model, width);
            let t = select_turn(w, s, &v, &cfg).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(
                (t.kind, t.rows_apart),
                expect(name, model),
                "{name} {model:?}"
            );
            for left in [true, false] {
                let req = TurnRequest::between_rows(w, s, t.rows_apart, left);
                let t = plan_turn(&req, &v, &cfg).unwrap();
                assert_eq!(t.left, left);
                assert_drivable(&t, &req, &v, &cfg);
            }
        }
    }
}

#[test]
fn every_reachable_row_of_each_world_is_checked() {
    let cfg = TurnConfig::default();
    for model in [SteeringModel::Paper, SteeringModel::Bicycle] {
        for (_, w, s, width) in WORLDS {
            let v = vehicle(model, width);
            for k in 1..=4 {
                let req = TurnRequest::between_rows(w, s, k, k % 2 == 0);
                match plan_turn(&req, &v, &cfg) {
                    Ok(t) => assert_drivable(&t, &req, &v, &cfg),
                    Err(TurnError::DoesNotFit { needed_s_m, .. }) => assert!(needed_s_m > s),
                    Err(TurnError::TooClose {
                        lateral_m,
                        min_lateral_m,
                        ..
                    }) => assert!(k > 1 && lateral_m < min_lateral_m),
                    Err(e) => panic!("{e}"),
                }
            }
        }
    }
}

#[test]
fn wide_rows_get_a_simple_u_turn_within_the_limits() {
    let v = VehicleParams::orchard_default(SteeringModel::Paper);
    let cfg = TurnConfig::default();
    let two_r_eff = 2.0 * effective_radius(&v);
    let t = select_turn(two_r_eff + 0.5, 8.0, &v, &cfg).unwrap();
    assert_eq!((t.kind, t.rows_apart), (TurnKind::SimpleU, 1));
    assert_drivable(
        &t,
        &TurnRequest::between_rows(two_r_eff + 0.5, 8.0, 1, true),
        &v,
        &cfg,
    );
    // Depth of a U-turn: run-out + R_eff + the footprint's swing beyond the path.
    assert!(t.headland_used_m() > 1.5 + effective_radius(&v));
}

#[test]
fn the_bulb_turns_away_before_looping_back() {
    let v = vehicle(SteeringModel::Paper, 1.3);
    let cfg = TurnConfig::default();
    let req = TurnRequest::between_rows(3.0, 12.0, 1, true);
    let t = plan_turn(&req, &v, &cfg).unwrap();
    assert_eq!(t.kind, TurnKind::Bulb);
    let samples = t.samples(0.05);
    let min_y = samples
        .iter()
        .map(|p| p.position.y)
        .fold(f64::INFINITY, f64::min);
    let max_y = samples
        .iter()
        .map(|p| p.position.y)
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(
        min_y < -1.0 && max_y > 3.0 + 1.0,
        "swings out on both sides: {min_y:.2} .. {max_y:.2}"
    );
    assert!(samples
        .iter()
        .any(|p| p.curvature < -0.99 * v.max_curvature()));
    // Asymmetric: no run-out, so shallower than a bulb that first drives out by its run-in.
    assert_eq!(t.run_out_m, 0.0);
}

#[test]
fn general_poses_with_small_misalignment_are_planned_exactly() {
    let v = VehicleParams::orchard_default(SteeringModel::Paper);
    let cfg = TurnConfig::default();
    let base = Iso2::new(Vec2::new(30.0, -12.0), 0.7);
    // Mapped rows are not perfectly parallel and their ends not in line.
    for (dy, dx, mis_deg) in [(10.0, 0.3, 2.0), (10.4, -0.4, -3.0), (-10.0, 0.0, 1.0)] {
        let exit = base;
        let entry = base * Iso2::new(Vec2::new(dx, dy), PI + f64::to_radians(mis_deg));
        let req = TurnRequest::at_row_ends(exit, entry, 5.0, 9.0);
        let t = plan_turn(&req, &v, &cfg).unwrap();
        assert_eq!(t.kind, TurnKind::SkipRow);
        assert_drivable(&t, &req, &v, &cfg);
    }
}

#[test]
fn short_headland_is_refused_with_the_numbers() {
    let v = VehicleParams::orchard_default(SteeringModel::Paper);
    let e = select_turn(5.0, 5.0, &v, &TurnConfig::default()).unwrap_err();
    assert!(matches!(e, TurnError::NoFeasibleTurn { .. }));
    let msg = e.to_string();
    for part in [
        "W = 5.00 m",
        "S = 5.00 m",
        "R = 3.63 m",
        "2·R_eff = 7.93 m",
        "bulb turn to row 1 away needs S ≥",
        "skip-row U-turn to row 2 away needs S ≥",
    ] {
        assert!(msg.contains(part), "{part:?} missing from {msg}");
    }
}

#[test]
fn misaligned_entry_is_refused() {
    let v = VehicleParams::orchard_default(SteeringModel::Paper);
    let req = TurnRequest::at_row_ends(
        Iso2::identity(),
        Iso2::new(Vec2::new(0.0, 10.0), PI - 0.5),
        5.0,
        9.0,
    );
    let e = plan_turn(&req, &v, &TurnConfig::default()).unwrap_err();
    assert!(matches!(e, TurnError::Misaligned { .. }), "{e}");
    let same = TurnRequest::at_row_ends(
        Iso2::identity(),
        Iso2::new(Vec2::new(0.0, 1.0), PI),
        5.0,
        9.0,
    );
    assert!(matches!(
        plan_turn(&same, &v, &TurnConfig::default()),
        Err(TurnError::SameRow { .. })
    ));
}

#[test]
fn rows_closer_than_two_effective_radii_need_a_bulb() {
    let v = VehicleParams::orchard_default(SteeringModel::Paper);
    let e = plan_turn(
        &TurnRequest::between_rows(3.0, 12.0, 2, true),
        &v,
        &TurnConfig::default(),
    )
    .unwrap_err();
    assert!(
        e.to_string()
            .contains("closer than a forward U-turn reaches (2·R_eff = 7.93 m"),
        "{e}"
    );
}

#[test]
fn slower_steering_lengthens_the_clothoids() {
    let fast = VehicleParams::orchard_default(SteeringModel::Paper);
    let slow = VehicleParams {
        max_steer_rate_rad_s: fast.max_steer_rate_rad_s / 4.0,
        ..fast
    };
    assert!(effective_radius(&slow) > effective_radius(&fast) + 0.3);
    let cfg = TurnConfig::default();
    let t = select_turn(5.0, 9.0, &slow, &cfg).unwrap();
    assert_drivable(
        &t,
        &TurnRequest::between_rows(5.0, 9.0, t.rows_apart, true),
        &slow,
        &cfg,
    );
}
