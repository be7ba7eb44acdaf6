//! `orchard map`: build a block map from a bag.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use orchard_mapping::streams::TopicNames;
use orchard_mapping::{map_bag, MapOptions, Method};

/// Mapping method.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum MethodArg {
    /// The first paper: encoder odometry, linear loop closure, corner-landmark constraints.
    Paper,
    /// Landmark graph SLAM (Grisetti et al. 2010): pose graph with odometry and range-bearing
    /// factors, association across laps by Mahalanobis gating, marginal covariances.
    Graph,
}

/// Arguments of `orchard map`.
#[derive(clap::Args)]
pub struct Args {
    /// Input bag (.mcap).
    bag: PathBuf,
    /// Output map file (JSON).
    #[arg(long)]
    out: PathBuf,
    /// Mapping method: `graph` (default; lower mean landmark error than `paper` on the flat
    /// benchmark bags, see docs/BENCHMARKS.md) or `paper`.
    #[arg(long, value_enum, default_value = "graph")]
    method: MethodArg,
    /// The block has the four extra corner landmarks (steep blocks, as in the paper).
    #[arg(long)]
    corner_landmarks: bool,
    /// Tilt from the trunk lean alone, without the ground under the wheels (graph method; for
    /// ground the lidar cannot see, such as tall grass).
    #[arg(long)]
    no_ground_attitude: bool,
    /// Do not hold the rows straight and the row ends on two lines (graph method; for blocks
    /// with curved rows on a slope: ragged row ends, and bowed rows on level ground, are found
    /// and left off their lines without it).
    #[arg(long)]
    no_straight_rows: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    lidar: super::LidarTopicArgs,
    /// Vehicle encoder topic (sensor_msgs/JointState).
    #[arg(long, default_value = "/vehicle/joint_states")]
    joints_topic: String,
    /// Drive-wheel joint name.
    #[arg(long, default_value = "rear_wheel_joint")]
    wheel_joint: String,
    /// Steering joint name.
    #[arg(long, default_value = "steering_joint")]
    steer_joint: String,
    /// Wheelbase L (m), in place of the bag's `vehicle` metadata (which a bag recorded with
    /// `ros2 bag record` does not have).
    #[arg(long)]
    wheelbase_m: Option<f64>,
    /// Drive-wheel radius (m), in place of the bag's `vehicle` metadata.
    #[arg(long)]
    wheel_radius_m: Option<f64>,
    /// Wheel track, left to right contact (m), in place of the bag's `vehicle` metadata
    /// (optional: without it the ground under the wheels is not used for the tilt).
    #[arg(long)]
    track_m: Option<f64>,
}

/// Runs `orchard map`.
pub fn run(a: Args) -> anyhow::Result<()> {
    super::check_output_folder(&a.out, "--out")?;
    let topics = TopicNames {
        joints: a.joints_topic,
        wheel_joint: a.wheel_joint,
        steer_joint: a.steer_joint,
        ..a.lidar.topics()
    };
    let method = match a.method {
        MethodArg::Paper => Method::Paper,
        MethodArg::Graph => Method::Graph,
    };
    let opts = MapOptions {
        method,
        topics,
        corner_landmarks: a.corner_landmarks,
        ground_attitude: !a.no_ground_attitude,
        straight_rows: !a.no_straight_rows,
        vehicle: orchard_mapping::streams::VehicleConstants {
            wheelbase_m: a.wheelbase_m,
            wheel_radius_m: a.wheel_radius_m,
            track_m: a.track_m,
        },
    };
    let t0 = Instant::now();
    let out = map_bag(&a.bag, &opts).with_context(|| format!("mapping {}", a.bag.display()))?;
    let wall = t0.elapsed().as_secs_f64();
    out.map
        .write(&a.out)
        .with_context(|| format!("writing the map to {}", a.out.display()))?;
    let duration = match (out.odometry.first(), out.odometry.last()) {
        (Some(f), Some(l)) => (l.stamp.0.saturating_sub(f.stamp.0)) as f64 * 1e-9,
        _ => 0.0,
    };
    let m = &out.map;
    if a.json {
        let v = serde_json::json!({
            "map": a.out,
            "method": method.name(),
            "landmarks": m.landmarks.len(),
            "rows": m.rows.len(),
            "laps": out.laps,
            "trunk_tracks": out.trunk_tracks,
            "loop_gap_m": out.loop_gap_m,
            "distance_m": out.odometry.last().map(|p| p.distance),
            "bag_seconds": duration,
            "wall_seconds": wall,
            "real_time_factor": duration / wall.max(1e-9),
            "warnings": m.warnings,
        });
        println!("{v}");
    } else {
        println!("map          {}", a.out.display());
        println!("method       {}", method.name());
        println!("landmarks    {} ({} rows)", m.landmarks.len(), m.rows.len());
        println!("laps         {}", out.laps);
        if method == Method::Graph {
            println!(
                "trunks       {} tracks (lidar-aided odometry)",
                out.trunk_tracks
            );
        }
        if let Some(g) = out.loop_gap_m {
            println!("loop gap     {g:.2} m before correction");
        }
        println!(
            "wall time    {wall:.2} s ({:.0}x real time)",
            duration / wall.max(1e-9)
        );
        for w in &m.warnings {
            println!("warning      {w}");
        }
    }
    Ok(())
}
