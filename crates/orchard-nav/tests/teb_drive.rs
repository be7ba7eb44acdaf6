//! A* and the TEB local planner driving the default orchard vehicle (1.5 m × 3 m, turning
//! radius 3.63 m) on synthetic blocks: down an alley between two tree rows with a bin left in
//! it, and from one alley round the row ends into the alley two over. Every drive must reach
//! its goal without the footprint touching an occupied cell, within the speed limit.

use nalgebra::Vector3;
use orchard_core::Vec2;
use orchard_nav::astar::PlannerParams;
use orchard_nav::costmap::{Costmap, InflationParams};
use orchard_nav::drive::{drive, DriveError, DriveOutcome, DriveParams, DriveReport};
use orchard_nav::teb::TebParams;
use orchard_nav::{SteeringModel, VehicleParams};
use orchard_perception::grid::{GridGeometry, OccupancyGrid, FREE, OCCUPIED};

/// Rows of trunks (radius 0.1 m, 1.2 m apart) along x from 0 to `length` (a multiple of 1.2), at y = k·5 m, plus
/// occupied boxes `(x0, y0, x1, y1)`; 5 cm cells over x ∈ [−12, length + 0.5] (the far row
/// ends are closed off), y ∈ [−6, rows·5+1].
fn block(rows: usize, length: f64, boxes: &[(f64, f64, f64, f64)]) -> Costmap {
    let res = 0.05;
    let origin = Vec2::new(-12.0, -6.0);
    let w = ((length + 12.5) / res) as usize;
    let h = ((rows as f64 * 5.0 + 7.0) / res) as usize;
    let mut cells = vec![FREE; w * h];
    let mut occupy = |p: Vec2, r: f64| {
        let k = (r / res).ceil() as i64 + 1;
        let (cx, cy) = (
            ((p.x - origin.x) / res) as i64,
            ((p.y - origin.y) / res) as i64,
        );
        for dy in -k..=k {
            for dx in -k..=k {
                let (x, y) = (cx + dx, cy + dy);
                if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
                    continue;
                }
                let c = origin + Vec2::new((x as f64 + 0.5) * res, (y as f64 + 0.5) * res);
                if (c - p).norm() <= r {
                    cells[y as usize * w + x as usize] = OCCUPIED;
                }
            }
        }
    };
    for row in 0..rows {
        let mut x = 0.0;
        while x <= length + 1e-9 {
            occupy(Vec2::new(x, row as f64 * 5.0), 0.1);
            x += 1.2;
        }
    }
    for &(x0, y0, x1, y1) in boxes {
        let mut y = y0;
        while y <= y1 {
            let mut x = x0;
            while x <= x1 {
                occupy(Vec2::new(x, y), 0.04);
                x += res;
            }
            y += res;
        }
    }
    let grid = OccupancyGrid {
        geometry: GridGeometry {
            resolution_m: res,
            origin,
            width: w,
            height: h,
        },
        cells,
    };
    Costmap::inflate(
        &grid,
        &InflationParams {
            inscribed_radius_m: 0.75,
            inflation_radius_m: 1.5,
            cost_scaling_factor: 10.0,
        },
    )
    .unwrap()
}

fn vehicle() -> VehicleParams {
    VehicleParams::orchard_default(SteeringModel::Paper)
}

fn run(map: &Costmap, start: Vector3<f64>, goal: Vector3<f64>) -> Result<DriveReport, DriveError> {
    let v = vehicle();
    drive(
        map,
        &v,
        &TebParams::paper(&v),
        &PlannerParams::default(),
        start,
        goal,
        &DriveParams::default(),
    )
}

fn check_drive(r: &DriveReport, what: &str) {
    let last = r.samples.last().unwrap();
    assert_eq!(
        r.outcome,
        DriveOutcome::Reached,
        "{what}: ended at ({:.2}, {:.2}, {:.2}) after {:.1} s",
        last.pose.x,
        last.pose.y,
        last.pose.z,
        r.time_s()
    );
    assert!(
        r.min_clearance_m() > 0.1,
        "{what}: footprint came within {:.3} m of an obstacle",
        r.min_clearance_m()
    );
    let vmax = r.samples.iter().map(|s| s.speed.abs()).fold(0.0, f64::max);
    assert!(vmax <= 0.5 * 1.02, "{what}: drove at {vmax:.3} m/s");
    // The paper's 0.2 m/s² (acc_lim_x), cycle to cycle.
    assert!(
        r.max_accel_mps2() <= 0.2 * 1.01,
        "{what}: accelerated at {:.3} m/s²",
        r.max_accel_mps2()
    );
}

#[test]
fn down_an_alley_round_a_bin() {
    // Alley between rows at y = 0 and 5; a 1.2 m × 1.2 m bin at x = 12, off the alley's centre.
    let map = block(2, 30.0, &[(12.0, 2.9, 13.2, 4.1)]);
    let r = run(
        &map,
        Vector3::new(-2.0, 2.5, 0.0),
        Vector3::new(28.0, 2.5, 0.0),
    )
    .unwrap();
    check_drive(&r, "alley with a bin");
    // The bin was passed on its free side.
    let at_bin = r
        .samples
        .iter()
        .filter(|s| (s.pose.x - 11.0).abs() < 1.5)
        .map(|s| s.pose.y)
        .fold(f64::INFINITY, f64::min);
    assert!(at_bin < 2.5, "passed the bin at y = {at_bin:.2}");
    // 30 m at 0.5 m/s is 60 s; the swerve and the start and stop add a little.
    assert!(r.time_s() < 75.0, "took {:.1} s", r.time_s());
}

#[test]
fn round_the_row_ends_into_the_alley_two_over() {
    // Alleys at y = 2.5 and 12.5 (rows at 0, 5, 10, 15); the headland is x < 0.
    let map = block(4, 19.2, &[]);
    let r = run(
        &map,
        Vector3::new(12.0, 2.5, std::f64::consts::PI),
        Vector3::new(12.0, 12.5, 0.0),
    )
    .unwrap();
    check_drive(&r, "headland turn");
    let deepest = r
        .samples
        .iter()
        .map(|s| s.pose.x)
        .fold(f64::INFINITY, f64::min);
    assert!(deepest > -11.0, "went {deepest:.2} m into a 12 m headland");
}

#[test]
fn a_goal_walled_in_is_refused_before_moving() {
    let map = block(2, 20.0, &[(8.0, -6.0, 8.2, 11.0)]);
    match run(
        &map,
        Vector3::new(2.0, 2.5, 0.0),
        Vector3::new(15.0, 2.5, 0.0),
    ) {
        Err(DriveError::Plan(e)) => assert!(e.to_string().contains("no path"), "{e}"),
        other => panic!(
            "expected no global path, got {:?}",
            other.map(|r| r.outcome)
        ),
    }
}
