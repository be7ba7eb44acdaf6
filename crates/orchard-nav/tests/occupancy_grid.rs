//! The second paper's height-filtered grid end to end on a small simulated block, built from
//! the bag's lidar with the simulator's true trajectory: trunks are kept under every filter,
//! the canopy a short robot passes beneath is dropped by the filter for its height, and A*
//! plans along the headland on the result.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use orchard_core::{Stamp, Vec2};
use orchard_io::ros::Odometry;
use orchard_mapping::occupancy::{grid_from_bag, GridError};
use orchard_mapping::streams::TopicNames;
use orchard_nav::astar::{plan, PlannerParams};
use orchard_nav::costmap::{Costmap, InflationParams};
use orchard_perception::grid::{GridParams, HeightBands, OccupancyGrid, OCCUPIED};

/// Three rows of 24 m, trees with canopies hanging down to 0.7-0.9 m.
const TINY: &str = r#"
name = "tiny-canopy"
seed = 5
[block]
rows = 3
row_length_m = 24.0
row_spacing_m = 5.0
headland_m = 8.0
[trees]
lowest_branch_m = [0.7, 0.9]
"#;

fn simulate(w: &orchard_world::World, dir: &std::path::Path) -> std::path::PathBuf {
    let path = dir.join("tiny.mcap");
    let opts = orchard_sim::SimOptions {
        laps: 1,
        ..Default::default()
    };
    orchard_sim::simulate(w, &opts, &path, &mut |_| {}).expect("simulation runs");
    path
}

fn truth_poses(bag: &std::path::Path) -> Vec<(Stamp, Isometry3<f64>)> {
    let r = orchard_io::BagReader::open(bag).unwrap();
    r.messages::<Odometry>("/ground_truth/odom")
        .unwrap()
        .into_iter()
        .map(|(log, m)| {
            let p = m.pose.pose;
            let q = UnitQuaternion::from_quaternion(Quaternion::new(
                p.orientation.w,
                p.orientation.x,
                p.orientation.y,
                p.orientation.z,
            ));
            (
                m.header.stamp.to_stamp().unwrap_or(log),
                Isometry3::from_parts(
                    Translation3::new(p.position.x, p.position.y, p.position.z),
                    q,
                ),
            )
        })
        .collect()
}

/// Fraction of the cells whose centres lie between `r0` and `r1` of `p` that are occupied.
fn occupied_between(g: &OccupancyGrid, p: Vec2, r0: f64, r1: f64) -> f64 {
    let (mut n, mut occ) = (0usize, 0usize);
    let geo = &g.geometry;
    let k = (r1 / geo.resolution_m).ceil() as i64;
    let Some((cx, cy)) = geo.cell_of(p) else {
        return 0.0;
    };
    for dy in -k..=k {
        for dx in -k..=k {
            let (x, y) = (cx as i64 + dx, cy as i64 + dy);
            if x < 0 || y < 0 || x >= geo.width as i64 || y >= geo.height as i64 {
                continue;
            }
            let d = (geo.center(x as usize, y as usize) - p).norm();
            if d < r0 || d > r1 {
                continue;
            }
            n += 1;
            occ += (g.get(x as usize, y as usize) == OCCUPIED) as usize;
        }
    }
    occ as f64 / n.max(1) as f64
}

#[test]
fn trunks_stay_the_canopy_over_a_short_robot_goes_and_a_star_plans_on_the_grid() {
    let c = orchard_world::parse(TINY, "tiny").unwrap();
    let w = orchard_world::World::build(c).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let bag = simulate(&w, dir.path());
    let poses = truth_poses(&bag);
    let topics = TopicNames::default();
    let build = |bands| {
        grid_from_bag(&bag, &topics, &poses, "truth", bands, GridParams::default())
            .unwrap()
            .0
    };
    // Everything above grass height is an obstacle; the second paper's robot (0.425 m) with
    // 0.1 m to spare drops what is above 0.525 m.
    let unfiltered = build(HeightBands::unfiltered(0.15));
    let short_robot = build(HeightBands::for_vehicle(0.15, 0.425, 0.1));

    // Trees the drive passed within a few metres of: the outer rows' trees, seen from the
    // flanks, and the row-end trees, seen from the headlands.
    let near: Vec<&orchard_world::world::Tree> = w
        .trees
        .iter()
        .filter(|t| {
            poses.iter().step_by(50).any(|(_, p)| {
                (Vec2::new(t.world[0], t.world[1]) - p.translation.vector.xy()).norm() < 4.0
            })
        })
        .collect();
    assert!(near.len() >= 20, "{} trees near the drive", near.len());
    let trunk_kept = |g: &OccupancyGrid| {
        near.iter()
            .filter(|t| {
                occupied_between(
                    g,
                    Vec2::new(t.world[0], t.world[1]),
                    0.0,
                    t.trunk_radius + 0.1,
                ) > 0.0
            })
            .count() as f64
            / near.len() as f64
    };
    let (ku, ks) = (trunk_kept(&unfiltered), trunk_kept(&short_robot));
    assert!(
        ku > 0.9 && ks > 0.9,
        "trunks kept: unfiltered {ku:.2}, short robot {ks:.2}"
    );

    // The canopy ring: between the trunk and the canopy's edge.
    let ring = |g: &OccupancyGrid| {
        near.iter()
            .map(|t| {
                let c = Vec2::new(t.world[0], t.world[1]);
                occupied_between(g, c, t.trunk_radius + 0.15, t.canopy_radius)
            })
            .sum::<f64>()
            / near.len() as f64
    };
    let (ru, rs) = (ring(&unfiltered), ring(&short_robot));
    assert!(
        rs < 0.5 * ru,
        "occupied canopy around the trunks: unfiltered {ru:.3}, short robot {rs:.3}"
    );

    // A* from the start headland round to the end headland on the unfiltered grid, for a
    // vehicle of 0.5 m inscribed radius, over known cells only.
    let cm = Costmap::inflate(&unfiltered, &InflationParams::paper(0.5)).unwrap();
    let start = poses[poses.len() / 4].1.translation.vector.xy();
    let goal = poses[poses.len() / 2].1.translation.vector.xy();
    let path = plan(&cm, start, goal, &PlannerParams::default())
        .unwrap_or_else(|e| panic!("{e}: from {start} to {goal}"));
    assert!(path.min_clearance_m > 0.5, "{}", path.min_clearance_m);
    assert!(path.length_m >= (goal - start).norm());
}

#[test]
fn a_trajectory_outside_the_bag_s_time_and_a_short_one_are_clear_errors() {
    let c = orchard_world::parse(TINY, "tiny").unwrap();
    let w = orchard_world::World::build(c).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let bag = simulate(&w, dir.path());
    let topics = TopicNames::default();
    let later: Vec<(Stamp, Isometry3<f64>)> = truth_poses(&bag)
        .into_iter()
        .map(|(t, p)| (Stamp(t.0 + 10_000_000_000_000), p))
        .collect();
    let e = grid_from_bag(
        &bag,
        &topics,
        &later,
        "late.tum",
        HeightBands::paper(),
        GridParams::default(),
    )
    .unwrap_err();
    assert!(matches!(e, GridError::NoOverlap { .. }), "{e}");
    assert!(e.to_string().contains("/lidar/scan"), "{e}");
    let e = grid_from_bag(
        &bag,
        &topics,
        &later[..1],
        "one.tum",
        HeightBands::paper(),
        GridParams::default(),
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("one.tum") && e.to_string().contains("at least 2"),
        "{e}"
    );
    let mut spun = truth_poses(&bag);
    spun[7].1.rotation = UnitQuaternion::new_unchecked(Quaternion::new(f64::NAN, 0.0, 0.0, 0.0));
    let e = grid_from_bag(
        &bag,
        &topics,
        &spun,
        "spun.tum",
        HeightBands::paper(),
        GridParams::default(),
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("spun.tum: pose 8 is not finite"),
        "{e}"
    );
    let mut back = later.clone();
    back.swap(3, 4);
    let e = grid_from_bag(
        &bag,
        &topics,
        &back,
        "back.tum",
        HeightBands::paper(),
        GridParams::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("backwards at pose 5"), "{e}");
}
