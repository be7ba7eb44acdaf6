//! `orchard grid`: the second paper's height-filtered occupancy grid from a bag and a
//! trajectory, saved in the `map_server` format, and A* global paths over its inflated costmap.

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

fn parse_point(s: &str) -> Result<Vec2, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("expected `x,y` in metres, got {s:?}"))?;
    match v.as_slice() {
        [x, y] if x.is_finite() && y.is_finite() => Ok(Vec2::new(*x, *y)),
        _ => Err(format!("expected `x,y` in metres, got {s:?}")),
    }
}

/// Runs an `orchard grid` subcommand.
pub fn run(c: Command) -> anyhow::Result<()> {
    match c {
        Command::Build(a) => build(a),
        Command::Plan(a) => plan_cmd(a),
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

fn plan_cmd(a: PlanArgs) -> anyhow::Result<()> {
    if let Some(out) = &a.out {
        super::check_output_folder(out, "--out")?;
    }
    let f = read_map_server(&a.map)?;
    let grid = OccupancyGrid {
        geometry: GridGeometry {
            resolution_m: f.resolution_m,
            origin: Vec2::new(f.origin[0], f.origin[1]),
            width: f.width,
            height: f.height,
        },
        cells: f.cells,
    };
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
