//! `orchard sim`: simulate a scripted drive and record it as a ROS 2 bag.

use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use orchard_sim::{RouteKind, SimOptions};

/// Arguments of `orchard sim`.
#[derive(clap::Args)]
pub struct Args {
    /// Built-in world name (flat, steep, narrow) or a world TOML file.
    #[arg(long, default_value = "flat")]
    world: String,
    /// Scripted drive.
    #[arg(long, default_value = "mapping")]
    route: RouteKind,
    /// Laps around the block (the paper drives at least two).
    #[arg(long, default_value_t = 2)]
    laps: u32,
    /// Cruise speed of the driver (m/s).
    #[arg(long, default_value_t = 1.8)]
    speed: f64,
    /// Output bag (.mcap).
    #[arg(long)]
    out: PathBuf,
    /// Record the RGB-D camera (grey image, aligned depth and calibration; docs/bag-format.md).
    #[arg(long)]
    camera: bool,
    /// Camera frame rate (Hz), with `--camera`.
    #[arg(long, default_value_t = orchard_sim::camera::DEFAULT_RATE_HZ)]
    camera_rate: f64,
    /// Seed; overrides the world file's.
    #[arg(long)]
    seed: Option<u64>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `orchard sim`.
pub fn run(a: Args) -> anyhow::Result<()> {
    super::check_output_folder(&a.out, "--out")?;
    if !(a.speed.is_finite() && a.speed > 0.0) {
        anyhow::bail!("--speed expects a positive number of m/s, got {}", a.speed);
    }
    let world = orchard_world::load(&a.world, a.seed)
        .with_context(|| format!("loading world {:?}", a.world))?;
    let opts = SimOptions {
        route: a.route,
        laps: a.laps,
        cruise_mps: a.speed,
        camera_rate_hz: a.camera.then_some(a.camera_rate),
    };
    if !(a.camera_rate.is_finite() && a.camera_rate > 0.0 && a.camera_rate <= 1000.0) {
        anyhow::bail!(
            "--camera-rate expects a rate in (0, 1000] Hz, got {}",
            a.camera_rate
        );
    }
    let bar = if a.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(1000)
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} simulating [{bar:40}] {percent}% {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let report = orchard_sim::simulate(&world, &opts, &a.out, &mut |f| {
        bar.set_position((f * 1000.0) as u64)
    })
    .with_context(|| format!("simulating world {:?} into {}", a.world, a.out.display()))?;
    bar.finish_and_clear();
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!("bag           {}", report.bag.display());
        println!("world         {} (seed {})", report.world, report.seed);
        println!(
            "route         {:.1} m planned, {:.1} m driven",
            report.route_length_m, report.distance_m
        );
        println!("sim time      {:.1} s", report.sim_seconds);
        println!(
            "wall time     {:.2} s ({:.0}x real time)",
            report.wall_seconds, report.real_time_factor
        );
        println!(
            "messages      {} ({} scan lines)",
            report.messages, report.scans
        );
        if report.camera_frames > 0 {
            println!("camera frames {}", report.camera_frames);
        }
        println!("min clearance {:.2} m", report.min_clearance_m);
        println!(
            "size          {:.1} MiB",
            report.bytes as f64 / (1024.0 * 1024.0)
        );
    }
    Ok(())
}
