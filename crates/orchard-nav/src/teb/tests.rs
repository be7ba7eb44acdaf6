use super::*;
use crate::costmap::{Costmap, InflationParams};
use crate::vehicle::SteeringModel;
use orchard_perception::grid::{GridGeometry, OccupancyGrid, FREE, OCCUPIED};

/// A 20 m × 12 m grid at 5 cm with the given occupied discs `(x, y, radius)`.
fn costmap(posts: &[(f64, f64, f64)]) -> Costmap {
    let res = 0.05;
    let (w, h) = (400, 240);
    let origin = Vec2::new(-2.0, -6.0);
    let mut cells = vec![FREE; w * h];
    for y in 0..h {
        for x in 0..w {
            let c = origin + Vec2::new((x as f64 + 0.5) * res, (y as f64 + 0.5) * res);
            if posts
                .iter()
                .any(|&(px, py, r)| (c - Vec2::new(px, py)).norm() <= r)
            {
                cells[y * w + x] = OCCUPIED;
            }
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

fn planner() -> TebPlanner {
    let v = vehicle();
    TebPlanner::new(TebParams::paper(&v), Footprint::covering(&v, 5)).unwrap()
}

/// Plans from `start` at rest to `goal` (stopping there) along the Hybrid A* path, `cycles`
/// times without moving, so the band converges.
fn converge(map: &Costmap, start: Vector3<f64>, goal: Vector3<f64>, cycles: usize) -> Band {
    let field = DistanceField::new(map);
    let mut t = planner();
    let reference =
        crate::hybrid_astar::plan_hybrid(map, &vehicle(), start, goal, &Default::default())
            .expect("a global path")
            .points();
    for _ in 0..cycles {
        t.plan(
            &field,
            &VehicleState {
                pose: start,
                speed: 0.0,
                curvature: 0.0,
            },
            &reference,
            goal,
            true,
        );
    }
    t.band().unwrap().clone()
}

/// Every segment drives forwards within 5 % of the turning radius's curvature.
fn assert_forward_within_turning_radius(band: &Band) {
    let kappa_max = 1.0 / vehicle().min_turning_radius();
    for i in 0..band.dts.len() {
        let s = band.segment(i);
        assert!(
            s.curvature.abs() <= kappa_max * 1.05,
            "segment {i} curvature {:.3} > {kappa_max:.3}",
            s.curvature
        );
        assert!(s.speed > -1e-3, "segment {i} reverses");
    }
}

fn accelerations(band: &Band) -> Vec<f64> {
    let v: Vec<f64> = (0..band.dts.len()).map(|i| band.segment(i).speed).collect();
    let mut a = vec![v[0] / band.dts[0]];
    for i in 1..v.len() {
        a.push(2.0 * (v[i] - v[i - 1]) / (band.dts[i - 1] + band.dts[i]));
    }
    a.push(-v[v.len() - 1] / band.dts[v.len() - 1]);
    a
}

#[test]
fn footprint_circles_cover_the_rectangle() {
    let v = vehicle();
    let f = Footprint::covering(&v, 5);
    let pose = Vector3::new(1.0, 2.0, 0.7);
    let iso = orchard_core::se2::from_xytheta(pose.x, pose.y, pose.z);
    for corner in v.footprint(&iso) {
        let inside = f
            .centres(&pose)
            .any(|(c, r)| (c - corner).norm() <= r + 1e-9);
        assert!(inside, "corner {corner:?} uncovered");
    }
}

#[test]
fn a_free_straight_band_accelerates_cruises_and_stops_in_the_least_time() {
    let map = costmap(&[]);
    let band = converge(
        &map,
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(8.0, 0.0, 0.0),
        15,
    );
    // Bang-coast-bang at 0.5 m/s and 0.2 m/s²: 8/0.5 + 0.5/0.2 = 18.5 s.
    let t = band.duration();
    assert!((t - 18.5).abs() < 0.05 * 18.5, "took {t:.2} s");
    let vmax = (0..band.dts.len())
        .map(|i| band.segment(i).speed)
        .fold(f64::MIN, f64::max);
    assert!(vmax <= 0.5 * 1.05 && vmax > 0.45, "top speed {vmax:.3}");
    let amax = accelerations(&band)
        .iter()
        .fold(0.0f64, |m, a| m.max(a.abs()));
    assert!(amax <= 0.2 * 1.15, "largest acceleration {amax:.3}");
    let lateral = band.poses.iter().map(|p| p.y.abs()).fold(0.0, f64::max);
    assert!(lateral < 0.03, "strayed {lateral:.3} m off the line");
    // The intervals were resized towards dt_ref.
    let mean_dt = t / band.dts.len() as f64;
    assert!((mean_dt - 0.3).abs() < 0.1, "mean interval {mean_dt:.3} s");
}

#[test]
fn the_band_bends_round_a_post_and_keeps_its_distance() {
    let map = costmap(&[(6.0, 0.3, 0.15)]);
    let field = DistanceField::new(&map);
    let band = converge(
        &map,
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(14.0, 0.0, 0.0),
        100,
    );
    let fp = Footprint::covering(&vehicle(), 5);
    let clearance = band
        .poses
        .iter()
        .map(|p| fp.clearance(&field, p))
        .fold(f64::INFINITY, f64::min);
    assert!(clearance > 0.25 - 0.05, "closest {clearance:.3} m");
    assert_forward_within_turning_radius(&band);
}

#[test]
fn a_sideways_goal_is_reached_within_the_turning_radius() {
    let map = costmap(&[]);
    let band = converge(
        &map,
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(10.0, 2.5, 0.0),
        25,
    );
    assert_forward_within_turning_radius(&band);
    // Consecutive poses lie on common arcs: heading matches the chord's direction.
    for w in band.poses.windows(2) {
        let d = w[1].xy() - w[0].xy();
        let mean = w[0].z + 0.5 * wrap_angle(w[1].z - w[0].z);
        let sideways = (d.y * mean.cos() - d.x * mean.sin()).abs();
        assert!(sideways < 0.005, "{w:?} {sideways}");
    }
}

#[test]
fn resizing_splits_long_and_merges_short_intervals() {
    let p = TebParams::paper(&vehicle());
    let mut band = Band {
        poses: (0..4).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect(),
        dts: vec![1.0, 0.05, 0.3],
    };
    band.resize(&p);
    assert_eq!(band.poses.len(), band.dts.len() + 1);
    assert!((band.duration() - 1.35).abs() < 1e-12);
    assert!(band.dts.len() >= 3);
    assert_eq!(band.poses[0].x, 0.0);
    assert_eq!(band.poses[band.len() - 1].x, 3.0);
}

#[test]
fn bad_settings_are_refused_by_name() {
    let mut p = TebParams::paper(&vehicle());
    p.acc_lim_x = 0.0;
    assert!(p.validate().unwrap_err().contains("acc_lim_x"));
    let mut p = TebParams::paper(&vehicle());
    p.dt_hysteresis_s = 0.5;
    assert!(p.validate().unwrap_err().contains("dt_hysteresis_s"));
}
