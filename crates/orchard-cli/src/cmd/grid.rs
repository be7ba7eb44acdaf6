//! `orchard grid`: the second paper's height-filtered occupancy grid from a bag and a
//! trajectory, saved in the `map_server` format, A* global paths over its inflated costmap, and
//! drives from a start to a goal with A* and the TEB local planner.

use std::path::PathBuf;

use anyhow::Context;
use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion};
use orchard_core::{Stamp, Vec2};
use orchard_io::map_server::{read_map_server, write_map_server, GridFile};
use orchard_mapping::occupancy::grid_from_bag;
use orchard_nav::astar::{plan, PlannerParams};
use orchard_nav::costmap::{Costmap, InflationParams};
use orchard_perception::grid::{
    GridGeometry, GridParams, HeightBands, OccupancyGrid, FREE, OCCUPIED, UNKNOWN,
};

/// `orchard grid` subcommands.
#[derive(clap::Subcommand)]
pub enum Command {
    /// Build a height-filtered occupancy grid from a bag's lidar and a trajectory.
    Build(BuildArgs),
    /// Plan an A* path over a grid's inflated costmap.
    Plan(PlanArgs),
    /// Drive a vehicle (by default the project's 1.5 m × 3 m one) from a start to a goal: A*
    /// global path, TEB local planner.
    Drive(DriveArgs),
}

/// Height filter presets.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Filter {
    /// The second paper's Table A2: returns from 0.2 m to 0.6 m are ground, above is obstacle.
    Paper,
    /// No height filter: every return above `--max-ground-height` is an obstacle, canopy included.
    None,
    /// For a vehicle of `--vehicle-height`: ground below `--max-ground-height`, obstacles up to
    /// the vehicle's height plus `--margin`, the canopy above it dropped.
    Vehicle,
}

/// Arguments of `orchard grid build`.
#[derive(clap::Args)]
pub struct BuildArgs {
    /// Bag (.mcap) with the lidar's scan lines, motor angle and `/tf_static`.
    bag: PathBuf,
    /// The vehicle's trajectory (TUM: `t x y z qx qy qz qw`, base_link in the map frame), e.g.
    /// `orchard export traj BAG --topic /ground_truth/odom`.
    #[arg(long)]
    poses: PathBuf,
    /// Output YAML (`map_server` format); the PGM image is written beside it.
    #[arg(long)]
    out: PathBuf,
    /// Height filter. The default, `vehicle`, sees the real ground; the paper's band drops
    /// everything below 0.2 m, so on a lidar the ground is free only where beams crossed it
    /// (docs/BENCHMARKS.md, "Occupancy grid and A*").
    #[arg(long, value_enum, default_value_t = Filter::Vehicle)]
    filter: Filter,
    /// Override: returns below this height (m) are dropped.
    #[arg(long, allow_negative_numbers = true)]
    min_ground_height: Option<f64>,
    /// Override: returns up to this height (m) are ground.
    #[arg(long)]
    max_ground_height: Option<f64>,
    /// Override: returns above this height (m) are overhead and dropped.
    #[arg(long)]
    max_obstacle_height: Option<f64>,
    /// Vehicle height (m), for `--filter vehicle`.
    #[arg(long, default_value_t = 1.9)]
    vehicle_height: f64,
    /// Clearance above the vehicle (m), for `--filter vehicle`.
    #[arg(long, default_value_t = 0.2)]
    margin: f64,
    /// Cell size (m).
    #[arg(long, default_value_t = 0.05)]
    resolution: f64,
    /// Obstacle returns that make a cell occupied.
    #[arg(long, default_value_t = 2)]
    min_obstacle_hits: u32,
    /// Least share of obstacle returns among them and the beams that crossed the cell.
    #[arg(long, default_value_t = 0.1)]
    min_hit_fraction: f64,
    /// Tilt of the vehicle against the ground around it allowed for (degrees): the ground
    /// band's top rises by the return's distance times its tangent; 0 for a fixed band.
    #[arg(long, default_value_t = 2.0)]
    tilt_allowance_deg: f64,
    /// Returns farther than this from the sensor are not used (m).
    #[arg(long, default_value_t = 15.0)]
    max_range: f64,
    /// Cells crossed by a beam to a return this near the sensor are seen free (m); 0: off.
    #[arg(long, default_value_t = 3.0)]
    raytrace_range: f64,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    lidar: super::LidarTopicArgs,
}

/// Arguments of `orchard grid plan`.
#[derive(clap::Args)]
pub struct PlanArgs {
    /// Grid YAML written by `orchard grid build` (or any `map_server` map).
    map: PathBuf,
    /// Start `x,y` (m, map frame).
    #[arg(long, value_parser = parse_point, allow_hyphen_values = true)]
    from: Vec2,
    /// Goal `x,y` (m, map frame).
    #[arg(long, value_parser = parse_point, allow_hyphen_values = true)]
    to: Vec2,
    /// The vehicle's inscribed radius (m).
    #[arg(long, default_value_t = 0.6)]
    inscribed_radius: f64,
    /// Inflation radius (m); the second paper's 0.7.
    #[arg(long, default_value_t = 0.7)]
    inflation_radius: f64,
    /// Cost decay rate beyond the inscribed radius (1/m).
    #[arg(long, default_value_t = 10.0)]
    cost_scaling_factor: f64,
    /// Weight of a cell's cost against distance.
    #[arg(long, default_value_t = 3.0)]
    cost_weight: f64,
    /// Unknown cells may be crossed.
    #[arg(long)]
    allow_unknown: bool,
    /// Write the path as CSV (`x,y` per line).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// Arguments of `orchard grid drive`.
#[derive(clap::Args)]
pub struct DriveArgs {
    /// Grid YAML written by `orchard grid build` (or any `map_server` map).
    map: PathBuf,
    /// Start `x,y` or `x,y,heading_deg` (m, map frame); without a heading, the global path's.
    #[arg(long, value_parser = parse_pose, allow_hyphen_values = true)]
    from: PoseArg,
    /// Goal `x,y` or `x,y,heading_deg`; without a heading, the global path's at its end.
    #[arg(long, value_parser = parse_pose, allow_hyphen_values = true)]
    to: PoseArg,
    /// Inscribed radius for the global planner (m); default half the vehicle's width.
    #[arg(long)]
    inscribed_radius: Option<f64>,
    /// Inflation radius (m).
    #[arg(long, default_value_t = 1.5)]
    inflation_radius: f64,
    /// Cost decay rate beyond the inscribed radius (1/m).
    #[arg(long, default_value_t = 10.0)]
    cost_scaling_factor: f64,
    /// Weight of a cell's cost against distance in A*.
    #[arg(long, default_value_t = 3.0)]
    cost_weight: f64,
    /// Unknown cells may be crossed by the global path.
    #[arg(long)]
    allow_unknown: bool,
    /// Top speed (m/s); the second paper's `max_vel_x` 0.5.
    #[arg(long, default_value_t = 0.5)]
    max_speed: f64,
    /// Reverse speed allowed (m/s); 0 drives forwards only.
    #[arg(long, default_value_t = 0.0)]
    reverse_speed: f64,
    /// Acceleration limit (m/s²); the paper's `acc_lim_x` 0.2.
    #[arg(long, default_value_t = 0.2)]
    acc_lim: f64,
    /// Least distance between the footprint and an obstacle (m); the paper's 0.25.
    #[arg(long, default_value_t = 0.25)]
    min_obstacle_dist: f64,
    /// Distance along the global path to the local goal (m).
    #[arg(long, default_value_t = 10.0)]
    lookahead: f64,
    /// Global planner: `hybrid` (Hybrid A* over poses within the turning radius) or `grid`
    /// (the second paper's 8-connected A*).
    #[arg(long, value_enum, default_value_t = GlobalArg::Hybrid)]
    global_planner: GlobalArg,
    /// Vehicle width (m); the default vehicle's 1.5.
    #[arg(long, default_value_t = 1.5)]
    vehicle_width: f64,
    /// Vehicle length (m).
    #[arg(long, default_value_t = 3.0)]
    vehicle_length: f64,
    /// Rear axle to the front of the vehicle (m).
    #[arg(long, default_value_t = 2.5)]
    front_overhang: f64,
    /// Wheelbase (m).
    #[arg(long, default_value_t = 1.9)]
    wheelbase: f64,
    /// Largest steering angle (degrees); with the wheelbase it sets the turning radius
    /// (θ̇ = α·v/L, the first paper's model).
    #[arg(long, default_value_t = 30.0)]
    max_steer_deg: f64,
    /// Give up after this long (s); default 3 × the path at top speed + 60 s.
    #[arg(long)]
    max_time: Option<f64>,
    /// Write the drive as CSV (`t,x,y,heading,speed,steer,clearance,plan_cpu_ms`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// `--global-planner` values.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum GlobalArg {
    /// Hybrid A* (Dolgov et al.), drivable by the vehicle.
    Hybrid,
    /// The paper's grid A*.
    Grid,
}

/// A start or goal: position, and the heading if given.
#[derive(Debug, Clone, Copy)]
pub struct PoseArg {
    xy: Vec2,
    heading_rad: Option<f64>,
}

fn parse_pose(s: &str) -> Result<PoseArg, String> {
    let bad = || format!("expected `x,y` or `x,y,heading_deg` in metres and degrees, got {s:?}");
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad())?;
    if v.iter().any(|x| !x.is_finite()) {
        return Err(bad());
    }
    match v.as_slice() {
        [x, y] => Ok(PoseArg {
            xy: Vec2::new(*x, *y),
            heading_rad: None,
        }),
        [x, y, h] => Ok(PoseArg {
            xy: Vec2::new(*x, *y),
            heading_rad: Some(h.to_radians()),
        }),
        _ => Err(bad()),
    }
}

fn parse_point(s: &str) -> Result<Vec2, String> {
    match parse_pose(s) {
        Ok(PoseArg {
            xy,
            heading_rad: None,
        }) => Ok(xy),
        _ => Err(format!("expected `x,y` in metres, got {s:?}")),
    }
}

/// Runs an `orchard grid` subcommand.
pub fn run(c: Command) -> anyhow::Result<()> {
    match c {
        Command::Build(a) => build(a),
        Command::Plan(a) => plan_cmd(a),
        Command::Drive(a) => drive_cmd(a),
    }
}

fn bands(a: &BuildArgs) -> HeightBands {
    let mut b = match a.filter {
        Filter::Paper => HeightBands::paper(),
        Filter::None => HeightBands::unfiltered(a.max_ground_height.unwrap_or(0.15)),
        Filter::Vehicle => HeightBands::for_vehicle(
            a.max_ground_height.unwrap_or(0.15),
            a.vehicle_height,
            a.margin,
        ),
    };
    if let Some(v) = a.min_ground_height {
        b.min_ground_m = v;
    }
    if let Some(v) = a.max_ground_height {
        b.max_ground_m = v;
    }
    if let Some(v) = a.max_obstacle_height {
        b.max_obstacle_m = Some(v);
    }
    b
}

fn build(a: BuildArgs) -> anyhow::Result<()> {
    super::check_output_folder(&a.out, "--out")?;
    let traj = orchard_eval::formats::read_tum(&a.poses)?;
    let stamps = traj.stamps.as_deref().unwrap_or(&[]);
    let mut poses = Vec::with_capacity(traj.poses.len());
    for (i, (t, p)) in stamps.iter().zip(&traj.poses).enumerate() {
        if !(t.is_finite() && *t >= 0.0) {
            anyhow::bail!(
                "{}: line {}: time {t} is not a time",
                a.poses.display(),
                i + 1
            );
        }
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(p.r));
        poses.push((
            Stamp((t * 1e9).round() as u64),
            Isometry3::from_parts(Translation3::from(p.t), rot),
        ));
    }
    let bands = bands(&a);
    let params = GridParams {
        resolution_m: a.resolution,
        min_obstacle_hits: a.min_obstacle_hits,
        min_hit_fraction: a.min_hit_fraction,
        tilt_allowance_rad: a.tilt_allowance_deg.to_radians(),
        max_range_m: a.max_range,
        raytrace_range_m: a.raytrace_range,
    };
    let topics = a.lidar.topics();
    let (grid, counts) = grid_from_bag(
        &a.bag,
        &topics,
        &poses,
        &a.poses.display().to_string(),
        bands,
        params,
    )?;
    let image = write_map_server(
        &a.out,
        &GridFile {
            resolution_m: grid.geometry.resolution_m,
            origin: [grid.geometry.origin.x, grid.geometry.origin.y],
            width: grid.geometry.width,
            height: grid.geometry.height,
            cells: grid.cells.clone(),
        },
    )?;
    let summary = serde_json::json!({
        "map": a.out.display().to_string(),
        "image": image.display().to_string(),
        "width": grid.geometry.width,
        "height": grid.geometry.height,
        "resolution_m": grid.geometry.resolution_m,
        "origin_m": [grid.geometry.origin.x, grid.geometry.origin.y],
        "bands": {
            "min_ground_m": finite_or_null(bands.min_ground_m),
            "max_ground_m": bands.max_ground_m,
            "max_obstacle_m": bands.max_obstacle_m,
        },
        "cells": {
            "occupied": grid.count(OCCUPIED),
            "free": grid.count(FREE),
            "unknown": grid.count(UNKNOWN),
        },
        "returns": {
            "lines": counts.lines,
            "projected": counts.returns,
            "ground": counts.ground,
            "obstacle": counts.obstacle,
            "overhead": counts.overhead,
            "dropped": counts.dropped,
        },
    });
    if a.json {
        println!("{summary}");
    } else {
        println!(
            "grid {} × {} at {} m: {} occupied, {} free, {} unknown cells; {} returns ({} ground, {} obstacle, {} overhead, {} dropped)",
            grid.geometry.width,
            grid.geometry.height,
            grid.geometry.resolution_m,
            grid.count(OCCUPIED),
            grid.count(FREE),
            grid.count(UNKNOWN),
            counts.returns,
            counts.ground,
            counts.obstacle,
            counts.overhead,
            counts.dropped
        );
        eprintln!("wrote {} and {}", a.out.display(), image.display());
    }
    Ok(())
}

fn finite_or_null(v: f64) -> serde_json::Value {
    if v.is_finite() {
        v.into()
    } else {
        serde_json::Value::Null
    }
}

fn read_grid(path: &std::path::Path) -> anyhow::Result<OccupancyGrid> {
    let f = read_map_server(path)?;
    Ok(OccupancyGrid {
        geometry: GridGeometry {
            resolution_m: f.resolution_m,
            origin: Vec2::new(f.origin[0], f.origin[1]),
            width: f.width,
            height: f.height,
        },
        cells: f.cells,
    })
}

fn plan_cmd(a: PlanArgs) -> anyhow::Result<()> {
    if let Some(out) = &a.out {
        super::check_output_folder(out, "--out")?;
    }
    let grid = read_grid(&a.map)?;
    let costmap = Costmap::inflate(
        &grid,
        &InflationParams {
            inscribed_radius_m: a.inscribed_radius,
            inflation_radius_m: a.inflation_radius,
            cost_scaling_factor: a.cost_scaling_factor,
        },
    )
    .map_err(|e| anyhow::anyhow!("costmap: {e}"))?;
    let path = plan(
        &costmap,
        a.from,
        a.to,
        &PlannerParams {
            cost_weight: a.cost_weight,
            allow_unknown: a.allow_unknown,
        },
    )
    .with_context(|| format!("planning on {}", a.map.display()))?;
    if let Some(out) = &a.out {
        let mut text = String::from("x,y\n");
        for p in &path.points {
            text.push_str(&format!("{:.3},{:.3}\n", p.x, p.y));
        }
        orchard_io::atomic::write_atomic(out, text.as_bytes())?;
    }
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "length_m": path.length_m,
                "cost": path.cost,
                "points": path.points.len(),
                "expanded": path.expanded,
                "min_clearance_m": finite_or_null(path.min_clearance_m),
            })
        );
    } else {
        println!(
            "path {:.2} m over {} cells (cost {:.2}, {} cells searched), nearest obstacle {:.2} m",
            path.length_m,
            path.points.len(),
            path.cost,
            path.expanded,
            path.min_clearance_m
        );
    }
    Ok(())
}

fn drive_cmd(a: DriveArgs) -> anyhow::Result<()> {
    use orchard_nav::drive::{drive, DriveOutcome, DriveParams, GlobalPlanner};
    use orchard_nav::hybrid_astar::HybridParams;
    use orchard_nav::teb::TebParams;
    use orchard_nav::{SteeringModel, VehicleParams};

    if let Some(out) = &a.out {
        super::check_output_folder(out, "--out")?;
    }
    let vehicle = VehicleParams {
        wheelbase_m: a.wheelbase,
        max_steer_rad: a.max_steer_deg.to_radians(),
        width_m: a.vehicle_width,
        length_m: a.vehicle_length,
        front_overhang_m: a.front_overhang,
        ..VehicleParams::orchard_default(SteeringModel::Paper)
    };
    vehicle.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    let grid = read_grid(&a.map)?;
    let inscribed = a.inscribed_radius.unwrap_or(0.5 * vehicle.width_m);
    let costmap = Costmap::inflate(
        &grid,
        &InflationParams {
            inscribed_radius_m: inscribed,
            inflation_radius_m: a.inflation_radius,
            cost_scaling_factor: a.cost_scaling_factor,
        },
    )
    .map_err(|e| anyhow::anyhow!("costmap: {e}"))?;
    let planner = PlannerParams {
        cost_weight: a.cost_weight,
        allow_unknown: a.allow_unknown,
    };
    // Headings not given are the grid A* path's at either end (planned only then).
    let (start_heading, goal_heading) = match (a.from.heading_rad, a.to.heading_rad) {
        (Some(s), Some(g)) => (s, g),
        (from, to) => {
            let path = plan(&costmap, a.from.xy, a.to.xy, &planner)
                .with_context(|| format!("planning on {}", a.map.display()))?;
            let direction = |i: usize, j: usize| {
                let (p, q) = (path.points[i], path.points[j]);
                (q.y - p.y).atan2(q.x - p.x)
            };
            let last = path.points.len() - 1;
            let span = 20.min(last);
            (
                from.unwrap_or_else(|| direction(0, span)),
                to.unwrap_or_else(|| direction(last - span, last)),
            )
        }
    };
    let mut teb = TebParams::paper(&vehicle);
    teb.max_vel_x = a.max_speed;
    teb.max_vel_x_backwards = a.reverse_speed;
    teb.acc_lim_x = a.acc_lim;
    teb.min_obstacle_dist_m = a.min_obstacle_dist;
    teb.max_vel_theta = a.max_speed * vehicle.max_curvature();
    teb.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    if let Some(t) = a.max_time {
        if !(t.is_finite() && t > 0.0) {
            anyhow::bail!("--max-time must be a positive number of seconds, got {t}");
        }
    }
    if !(a.lookahead.is_finite() && a.lookahead > 0.0) {
        anyhow::bail!(
            "--lookahead must be a positive distance, got {}",
            a.lookahead
        );
    }
    let global = match a.global_planner {
        GlobalArg::Grid => GlobalPlanner::Grid,
        GlobalArg::Hybrid => GlobalPlanner::Hybrid(HybridParams {
            reverse_factor: if a.reverse_speed > 0.0 { 2.0 } else { 0.0 },
            ..Default::default()
        }),
    };
    let params = DriveParams {
        global,
        lookahead_m: a.lookahead,
        max_time_s: a.max_time,
        ..Default::default()
    };
    let start = nalgebra::Vector3::new(a.from.xy.x, a.from.xy.y, start_heading);
    let goal = nalgebra::Vector3::new(a.to.xy.x, a.to.xy.y, goal_heading);
    let r = drive(&costmap, &vehicle, &teb, &planner, start, goal, &params)
        .with_context(|| format!("driving on {}", a.map.display()))?;
    if let Some(out) = &a.out {
        let mut text = String::from("t,x,y,heading,speed,steer,clearance,plan_cpu_ms\n");
        for s in &r.samples {
            text.push_str(&format!(
                "{:.2},{:.3},{:.3},{:.4},{:.3},{:.4},{:.3},{:.3}\n",
                s.t_s,
                s.pose.x,
                s.pose.y,
                s.pose.z,
                s.speed,
                s.steer_rad,
                s.clearance_m,
                1e3 * s.plan_cpu_s
            ));
        }
        orchard_io::atomic::write_atomic(out, text.as_bytes())?;
    }
    let cpu = r.plan_cpu_sorted();
    let quantile = |q: f64| cpu[((cpu.len() - 1) as f64 * q).round() as usize];
    let mean_cpu = cpu.iter().sum::<f64>() / cpu.len() as f64;
    let end = r.samples.last().expect("a drive has its start sample");
    let outcome = match &r.outcome {
        DriveOutcome::Reached => "reached".to_string(),
        DriveOutcome::Stalled => "stalled".to_string(),
        DriveOutcome::TimedOut => "timed out".to_string(),
        DriveOutcome::Blocked(why) => format!("blocked: {why}"),
    };
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "outcome": outcome,
                "reached": r.outcome == DriveOutcome::Reached,
                "time_s": r.time_s(),
                "length_m": r.length_m(),
                "global_path_m": r.global_path_m,
                "replans": r.replans,
                "recoveries": r.recoveries,
                "min_clearance_m": finite_or_null(r.min_clearance_m()),
                "max_speed_mps": r.samples.iter().map(|s| s.speed.abs()).fold(0.0, f64::max),
                "max_accel_mps2": r.max_accel_mps2(),
                "goal_error_m": (end.pose.xy() - goal.xy()).norm(),
                "plan_cpu_ms": {
                    "mean": 1e3 * mean_cpu,
                    "median": 1e3 * quantile(0.5),
                    "p99": 1e3 * quantile(0.99),
                    "max": 1e3 * quantile(1.0),
                },
            })
        );
    } else {
        println!(
            "{outcome} in {:.1} s over {:.2} m (global path {:.2} m), {} replans, {} recoveries, footprint {:.2} m from the nearest obstacle at closest",
            r.time_s(),
            r.length_m(),
            r.global_path_m,
            r.replans,
            r.recoveries,
            r.min_clearance_m()
        );
        println!(
            "local planner CPU per cycle: mean {:.1} ms, median {:.1}, 99th percentile {:.1}, max {:.1}",
            1e3 * mean_cpu,
            1e3 * quantile(0.5),
            1e3 * quantile(0.99),
            1e3 * quantile(1.0)
        );
    }
    if r.outcome != DriveOutcome::Reached {
        anyhow::bail!(
            "the drive did not reach the goal ({outcome}); it ended at ({:.2}, {:.2}), {:.2} m from it",
            end.pose.x,
            end.pose.y,
            (end.pose.xy() - goal.xy()).norm()
        );
    }
    Ok(())
}
