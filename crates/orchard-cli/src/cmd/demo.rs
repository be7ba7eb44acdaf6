//! `orchard demo`: the main job on the built-in worlds. Simulates the paper's two-lap mapping
//! drive of `flat` and `steep`, integrates encoder odometry from each bag and evaluates it
//! against the ground truth (APE, evo's definition), maps each bag with every mapping method and
//! evaluates the maps against the true landmarks (beside the paper's 19 cm / 26 cm), and writes
//! a report folder: bags, maps, TUM trajectories, figures and `summary.json`.

use std::path::{Path, PathBuf};

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use orchard_eval::{CommonOptions, Pose, PoseRelation, Trajectory};
use orchard_io::ros::Odometry;
use orchard_io::tum::{write_tum, TumPose};
use orchard_io::BagReader;
use orchard_mapping::streams::{encoder_samples, odometry_params};
use orchard_mapping::{encoder_odometry, PlanarPose};
use orchard_sim::SimOptions;
use serde::Serialize;

/// Arguments of `orchard demo`.
#[derive(clap::Args)]
pub struct Args {
    /// Report folder (created; existing files in it are replaced).
    #[arg(long, default_value = "orchard-demo")]
    out: PathBuf,
    /// Worlds to run (built-in names or TOML files), comma-separated.
    #[arg(long, default_value = "flat,steep", value_delimiter = ',')]
    worlds: Vec<String>,
    /// Laps of the mapping drive.
    #[arg(long, default_value_t = 2)]
    laps: u32,
    /// Seed; overrides each world's own.
    #[arg(long)]
    seed: Option<u64>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
}

/// One world's results.
#[derive(Serialize)]
struct WorldResult {
    world: String,
    seed: u64,
    bag: PathBuf,
    distance_m: f64,
    sim_seconds: f64,
    sim_wall_seconds: f64,
    odometry_ape_rmse_m: f64,
    odometry_ape_max_m: f64,
    odometry_final_error_m: f64,
    odometry_final_heading_error_deg: f64,
    plots: Vec<PathBuf>,
    maps: Vec<MapResult>,
}

/// One map's evaluation.
#[derive(Serialize)]
struct MapResult {
    method: String,
    map: PathBuf,
    landmarks: usize,
    matched: usize,
    missed: usize,
    spurious: usize,
    mean_m: f64,
    max_m: f64,
    aligned_mean_m: f64,
    aligned_max_m: f64,
    paper_reported_mean_m: f64,
    figures: Vec<PathBuf>,
    warnings: Vec<String>,
}

/// Mean landmark error the first paper reports (its Figure 8): flat and steep blocks (m).
const PAPER_FLAT_MEAN_M: f64 = 0.19;
const PAPER_STEEP_MEAN_M: f64 = 0.26;

/// Mapping methods the demo runs.
const METHODS: [orchard_mapping::Method; 2] = [
    orchard_mapping::Method::Graph,
    orchard_mapping::Method::Paper,
];

fn map_and_evaluate(
    bag_path: &Path,
    dir: &Path,
    world: &orchard_world::World,
    method: orchard_mapping::Method,
) -> anyhow::Result<MapResult> {
    let corner_landmarks = world.config.landmarks.corner_landmarks;
    let opts = orchard_mapping::MapOptions {
        method,
        corner_landmarks,
        ..Default::default()
    };
    let out = orchard_mapping::map_bag(bag_path, &opts).with_context(|| {
        format!(
            "mapping {} with the {} method",
            bag_path.display(),
            method.name()
        )
    })?;
    let map_path = dir.join(format!("{}.map.json", method.name()));
    out.map.write(&map_path)?;
    let fig_dir = dir.join(method.name());
    let o = crate::cmd::eval_map::evaluate_against_bag(
        &out.map,
        bag_path,
        orchard_eval::map::DEFAULT_GATE_M,
        orchard_sim::record::TOPIC_GROUND_TRUTH,
        Some(&fig_dir),
    )?;
    let paper = if corner_landmarks {
        PAPER_STEEP_MEAN_M
    } else {
        PAPER_FLAT_MEAN_M
    };
    Ok(MapResult {
        method: method.name().to_string(),
        map: map_path,
        landmarks: out.map.landmarks.len(),
        matched: o.ev.block.matched,
        missed: o.ev.block.missed,
        spurious: o.ev.block.spurious,
        mean_m: o.ev.block.mean_m,
        max_m: o.ev.block.max_m,
        aligned_mean_m: o.ev.aligned.mean_m,
        aligned_max_m: o.ev.aligned.max_m,
        paper_reported_mean_m: paper,
        figures: o.figures,
        warnings: out.map.warnings.clone(),
    })
}

fn yaw_of(q: &orchard_io::ros::Quaternion) -> f64 {
    (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z))
}

fn planar_pose(x: f64, y: f64, yaw: f64) -> Pose {
    let h = 0.5 * yaw;
    Pose::from_quat_wxyz([x, y, 0.0], [h.cos(), 0.0, 0.0, h.sin()])
}

fn tum_rows(poses: &[(f64, f64, f64, f64)]) -> Vec<TumPose> {
    poses
        .iter()
        .map(|&(t, x, y, yaw)| TumPose {
            t,
            xyz: [x, y, 0.0],
            q: [0.0, 0.0, (0.5 * yaw).sin(), (0.5 * yaw).cos()],
        })
        .collect()
}

fn run_world(name: &str, a: &Args) -> anyhow::Result<WorldResult> {
    let world =
        orchard_world::load(name, a.seed).with_context(|| format!("loading world {name:?}"))?;
    let label = world.config.name.clone();
    let dir = a.out.join(&label);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let bag_path = dir.join("mapping.mcap");
    let bar = if a.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(1000)
    };
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{spinner}} {label:>8} [{{bar:40}}] {{percent}}% {{elapsed}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let opts = SimOptions {
        laps: a.laps,
        ..Default::default()
    };
    let report = orchard_sim::simulate(&world, &opts, &bag_path, &mut |f| {
        bar.set_position((f * 1000.0) as u64)
    })
    .with_context(|| format!("simulating {label}"))?;
    bar.finish_and_clear();

    let bag = BagReader::open(&bag_path)?;
    let truth = bag.messages::<Odometry>(orchard_sim::record::TOPIC_GROUND_TRUTH)?;
    let samples = encoder_samples(
        &bag,
        orchard_sim::record::TOPIC_JOINT_STATES,
        orchard_sim::record::JOINT_REAR_WHEEL,
        orchard_sim::record::JOINT_STEERING,
    )?;
    let params = odometry_params(&bag, &Default::default())?;
    let first = &truth
        .first()
        .context("bag has no ground truth")?
        .1
        .pose
        .pose;
    let start = (
        first.position.x,
        first.position.y,
        yaw_of(&first.orientation),
    );
    let odo: Vec<PlanarPose> = encoder_odometry(&samples, params, start)?;

    let truth_rows: Vec<(f64, f64, f64, f64)> = truth
        .iter()
        .map(|(_, m)| {
            (
                m.header.stamp.to_stamp().map_or(0.0, |s| s.secs()),
                m.pose.pose.position.x,
                m.pose.pose.position.y,
                yaw_of(&m.pose.pose.orientation),
            )
        })
        .collect();
    let odo_rows: Vec<(f64, f64, f64, f64)> = odo
        .iter()
        .map(|p| (p.stamp.secs(), p.x, p.y, p.theta))
        .collect();
    write_tum(&dir.join("truth.tum"), &tum_rows(&truth_rows))?;
    write_tum(&dir.join("odometry.tum"), &tum_rows(&odo_rows))?;

    let to_traj = |rows: &[(f64, f64, f64, f64)]| Trajectory {
        stamps: Some(rows.iter().map(|r| r.0).collect()),
        poses: rows.iter().map(|r| planar_pose(r.1, r.2, r.3)).collect(),
    };
    let ev = orchard_eval::pipeline::ape(
        to_traj(&truth_rows),
        to_traj(&odo_rows),
        &CommonOptions::default(),
    )?;
    let plots =
        orchard_eval::plot::write_plots(&dir, "odometry_ape", &ev, PoseRelation::TransPart)?;
    let last_t = truth.last().context("bag has no ground truth")?.1.pose.pose;
    let end = odo.last().context("no encoder samples")?;
    let final_err =
        ((end.x - last_t.position.x).powi(2) + (end.y - last_t.position.y).powi(2)).sqrt();
    let heading_err =
        orchard_core::wrap_angle(end.theta - yaw_of(&last_t.orientation)).to_degrees();
    let mut maps = Vec::new();
    for m in METHODS {
        maps.push(map_and_evaluate(&bag_path, &dir, &world, m)?);
    }
    Ok(WorldResult {
        world: label,
        seed: world.config.seed,
        bag: bag_path,
        distance_m: end.distance,
        sim_seconds: report.sim_seconds,
        sim_wall_seconds: report.wall_seconds,
        odometry_ape_rmse_m: ev.stats.rmse,
        odometry_ape_max_m: ev.stats.max,
        odometry_final_error_m: final_err,
        odometry_final_heading_error_deg: heading_err,
        plots,
        maps,
    })
}

/// Runs `orchard demo`.
pub fn run(a: Args) -> anyhow::Result<()> {
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("creating report folder {}", a.out.display()))?;
    let mut results = Vec::new();
    for w in &a.worlds {
        results.push(run_world(w, &a)?);
    }
    let summary = serde_json::json!({ "report": a.out, "laps": a.laps, "worlds": results });
    write_atomic(
        &a.out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    if a.json {
        println!("{summary}");
        return Ok(());
    }
    println!("encoder odometry against ground truth");
    println!(
        "{:<8} {:>6} {:>10} {:>16} {:>15} {:>17}",
        "world", "seed", "driven m", "APE rmse m", "APE max m", "final heading °"
    );
    for r in &results {
        println!(
            "{:<8} {:>6} {:>10.1} {:>16.2} {:>15.2} {:>17.2}",
            r.world,
            r.seed,
            r.distance_m,
            r.odometry_ape_rmse_m,
            r.odometry_ape_max_m,
            r.odometry_final_heading_error_deg
        );
    }
    println!();
    println!("block maps against the true landmarks (block frame; paper: 19 cm flat, 26 cm steep)");
    println!(
        "{:<8} {:<7} {:>9} {:>7} {:>6} {:>8} {:>9} {:>8} {:>14} {:>10}",
        "world",
        "method",
        "mapped",
        "matched",
        "missed",
        "spurious",
        "mean m",
        "max m",
        "aligned mean m",
        "paper m"
    );
    for r in &results {
        for m in &r.maps {
            println!(
                "{:<8} {:<7} {:>9} {:>7} {:>6} {:>8} {:>9.3} {:>8.3} {:>14.3} {:>10.2}",
                r.world,
                m.method,
                m.landmarks,
                m.matched,
                m.missed,
                m.spurious,
                m.mean_m,
                m.max_m,
                m.aligned_mean_m,
                m.paper_reported_mean_m
            );
        }
    }
    println!("report: {}", a.out.display());
    Ok(())
}

fn write_atomic(path: &Path, data: &[u8]) -> anyhow::Result<()> {
    let tmp = path.with_extension("partial");
    std::fs::write(&tmp, data).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming into {}", path.display()))?;
    Ok(())
}
