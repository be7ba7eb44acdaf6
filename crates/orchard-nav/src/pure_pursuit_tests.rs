//! Closed-loop tests of pure pursuit on a kinematic bicycle with a steering-rate limit.

use super::*;
use crate::path::{Path, Piece};
use crate::turns::{plan_turn, TurnConfig, TurnRequest};
use crate::vehicle::SteeringModel;

/// Simulation step (s).
const DT: f64 = 0.01;

/// Kinematic vehicle: x' = v·cos θ, y' = v·sin θ, θ' = v·κ(δ), δ following the command at
/// most at δ̇_max.
struct Bicycle {
    pose: Iso2,
    steer: f64,
}

impl Bicycle {
    fn step(&mut self, v: &VehicleParams, cmd: f64, speed: f64) {
        let max_step = v.max_steer_rate_rad_s * DT;
        self.steer += (cmd - self.steer).clamp(-max_step, max_step);
        let k = v.curvature_of_steer(self.steer);
        let th = self.pose.rotation.angle();
        let ds = speed * DT;
        let mid = th + 0.5 * k * ds;
        let p = self.pose.translation.vector + Vec2::new(mid.cos(), mid.sin()) * ds;
        self.pose = Iso2::new(p, th + k * ds);
    }
}

/// Drives `samples` from `start` at the turn speed; returns (max |cross-track|, final
/// |cross-track|, final heading error).
fn drive(v: &VehicleParams, samples: &[PathPoint], start: Iso2) -> (f64, f64, f64) {
    let pp = PurePursuit::paper(*v);
    let mut tracker = PathTracker::new(samples);
    let mut car = Bicycle {
        pose: start,
        steer: 0.0,
    };
    let mut max_err: f64 = 0.0;
    let mut last = tracker.command(&pp, &car.pose);
    for _ in 0..200_000 {
        last = tracker.command(&pp, &car.pose);
        max_err = max_err.max(last.cross_track_m.abs());
        if tracker.finished() {
            break;
        }
        car.step(v, last.steer_rad, v.turn_speed_mps);
    }
    assert!(tracker.finished(), "reached the end of the path");
    let end = samples.last().unwrap();
    (
        max_err,
        last.cross_track_m.abs(),
        orchard_core::wrap_angle(car.pose.rotation.angle() - end.heading).abs(),
    )
}

#[test]
fn converges_onto_a_line() {
    for model in [SteeringModel::Paper, SteeringModel::Bicycle] {
        let v = VehicleParams::orchard_default(model);
        let mut line = Path::new(Vec2::zeros(), 0.0);
        line.push(Piece::straight(30.0));
        let samples = line.sample(0.05);
        let (max_err, final_err, final_heading) =
            drive(&v, &samples, Iso2::new(Vec2::new(0.0, 1.0), 0.2));
        assert!(
            max_err < 1.3,
            "the error never grows much beyond the initial 1 m: {max_err}"
        );
        assert!(
            final_err < 0.01 && final_heading < 0.01,
            "{final_err} {final_heading}"
        );
    }
}

#[test]
fn tracks_a_planned_turn_closed_loop() {
    let cfg = TurnConfig::default();
    // (W, S, width): flat (skip-row) and narrow (bulb), each turn between 10 m of row.
    for model in [SteeringModel::Paper, SteeringModel::Bicycle] {
        for (w, s, width, k) in [(5.0, 8.0, 1.5, 2), (3.0, 12.0, 1.3, 1)] {
            let v = VehicleParams {
                width_m: width,
                ..VehicleParams::orchard_default(model)
            };
            let turn = plan_turn(&TurnRequest::between_rows(w, s, k, true), &v, &cfg).unwrap();
            let mut path = Path::new(Vec2::new(-10.0, 0.0), 0.0);
            path.push(Piece::straight(10.0));
            path.pieces.extend(turn.path.pieces.iter().copied());
            path.push(Piece::straight(10.0));
            let samples = path.sample(0.05);
            let (max_err, final_err, final_heading) =
                drive(&v, &samples, Iso2::new(Vec2::new(-10.0, 0.0), 0.0));
            assert!(
                max_err < 0.25,
                "{model:?} W = {w}: max cross-track {max_err:.3} m"
            );
            assert!(
                final_err < 0.05 && final_heading < 0.02,
                "{model:?} W = {w}: settled {final_err:.3} m, {final_heading:.3} rad"
            );
        }
    }
}

#[test]
fn keeps_a_fixed_distance_to_the_canopy() {
    let v = VehicleParams::orchard_default(SteeringModel::Bicycle);
    let pp = PurePursuit::paper(v);
    // Canopy row on the left at y = 2.5, measured with its direction pointing backwards; the
    // vehicle must settle 1.8 m from it, at y = 0.7.
    let row = RowLine {
        point: Vec2::new(5.0, 2.5),
        direction: Vec2::new(-2.0, 0.0),
    };
    let mut car = Bicycle {
        pose: Iso2::new(Vec2::new(0.0, -0.5), -0.1),
        steer: 0.0,
    };
    for _ in 0..3000 {
        let cmd = pp.follow_row_line(&car.pose, &row, CanopySide::Left, 1.8);
        car.step(&v, cmd.steer_rad, 1.0);
    }
    assert!(
        (car.pose.translation.vector.y - 0.7).abs() < 0.01,
        "{}",
        car.pose.translation.vector.y
    );
    let cmd = pp.follow_row_line(&car.pose, &row, CanopySide::Left, 1.8);
    assert!(cmd.cross_track_m.abs() < 0.01);
    // A row on the right, 1 m away in the vehicle frame, to be kept 1.5 m away.
    let right = RowLine {
        point: Vec2::new(0.0, -1.0),
        direction: Vec2::new(1.0, 0.0),
    };
    let c = pp.follow_row_line(&Iso2::identity(), &right, CanopySide::Right, 1.5);
    assert!(
        c.steer_rad > 0.0 && (c.cross_track_m + 0.5).abs() < 1e-12,
        "0.5 m too close to the row: steer away, left"
    );
}

#[test]
fn steering_is_clamped_to_the_limit() {
    let v = VehicleParams::orchard_default(SteeringModel::Paper);
    let pp = PurePursuit::paper(v);
    let c = pp.steer_to(&Iso2::identity(), Vec2::new(-1.0, -0.2));
    assert!(c.saturated && c.steer_rad == -v.max_steer_rad);
    assert!((c.curvature + v.max_curvature()).abs() < 1e-12);
}
