//! `orchard export`: data out of bags in the formats other tools read.

use std::path::PathBuf;

use anyhow::Context;
use orchard_io::ros::{Odometry, PoseStamped};
use orchard_io::tum::{write_tum, TumPose};
use orchard_io::BagReader;

/// `orchard export` subcommands.
#[derive(clap::Subcommand)]
pub enum Command {
    /// Write a pose topic (nav_msgs/Odometry or geometry_msgs/PoseStamped) as a trajectory file.
    Traj(TrajArgs),
    /// Write a block map as GeoJSON (WGS84), given where its block frame sits on the Earth.
    Geojson(GeojsonArgs),
}

/// Arguments of `orchard export geojson`.
#[derive(clap::Args)]
pub struct GeojsonArgs {
    /// Map file written by `orchard map`.
    map: PathBuf,
    /// Latitude of the block-frame origin (the start-corner post), degrees WGS84.
    #[arg(long, allow_negative_numbers = true)]
    lat: f64,
    /// Longitude of the block-frame origin, degrees WGS84.
    #[arg(long, allow_negative_numbers = true)]
    lon: f64,
    /// Direction of the rows (block x axis), degrees counter-clockwise from east.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    heading_deg: f64,
    /// Output file (.geojson).
    #[arg(long)]
    out: PathBuf,
}

/// Arguments of `orchard export traj`.
#[derive(clap::Args)]
pub struct TrajArgs {
    /// Bag (.mcap).
    bag: PathBuf,
    /// Topic to export.
    #[arg(long, default_value = "/ground_truth/odom")]
    topic: String,
    /// Output format (only `tum` for now).
    #[arg(long, default_value = "tum")]
    format: String,
    /// Output file.
    #[arg(long)]
    out: PathBuf,
}

/// Runs an `orchard export` subcommand.
pub fn run(c: Command) -> anyhow::Result<()> {
    match c {
        Command::Traj(a) => traj(a),
        Command::Geojson(a) => geojson(a),
    }
}

fn geojson(a: GeojsonArgs) -> anyhow::Result<()> {
    let map = orchard_io::map::BlockMap::read(&a.map)?;
    let origin = orchard_io::geojson::GeodeticOrigin {
        lat_deg: a.lat,
        lon_deg: a.lon,
        heading_deg: a.heading_deg,
    };
    let doc = orchard_io::geojson::to_geojson(&map, &origin)?;
    let tmp = a.out.with_extension("geojson.partial");
    std::fs::write(&tmp, serde_json::to_string_pretty(&doc)?)
        .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &a.out).with_context(|| format!("renaming into {}", a.out.display()))?;
    eprintln!(
        "wrote {} landmarks and {} rows to {}",
        map.landmarks.len(),
        map.rows.len(),
        a.out.display()
    );
    Ok(())
}

fn traj(a: TrajArgs) -> anyhow::Result<()> {
    if a.format != "tum" {
        anyhow::bail!("--format expects `tum`, got {:?}", a.format);
    }
    let bag = BagReader::open(&a.bag)?;
    let ty = bag
        .topics()
        .into_iter()
        .find(|t| t.topic == a.topic)
        .map(|t| t.type_name)
        .with_context(|| format!("{}: no topic {:?}", a.bag.display(), a.topic))?;
    let poses: Vec<(orchard_io::ros::Header, orchard_io::ros::Pose)> = match ty.as_str() {
        "nav_msgs/msg/Odometry" => bag.messages::<Odometry>(&a.topic)?.into_iter().map(|(_, m)| (m.header, m.pose.pose)).collect(),
        "geometry_msgs/msg/PoseStamped" => bag.messages::<PoseStamped>(&a.topic)?.into_iter().map(|(_, m)| (m.header, m.pose)).collect(),
        other => anyhow::bail!("{}: topic {:?} has type {other}; expected nav_msgs/msg/Odometry or geometry_msgs/msg/PoseStamped", a.bag.display(), a.topic),
    };
    let rows: Vec<TumPose> = poses
        .iter()
        .map(|(h, p)| TumPose {
            t: h.stamp.sec as f64 + h.stamp.nanosec as f64 * 1e-9,
            xyz: [p.position.x, p.position.y, p.position.z],
            q: [
                p.orientation.x,
                p.orientation.y,
                p.orientation.z,
                p.orientation.w,
            ],
        })
        .collect();
    write_tum(&a.out, &rows)?;
    eprintln!(
        "wrote {} poses of {} to {}",
        rows.len(),
        a.topic,
        a.out.display()
    );
    Ok(())
}
