//! `orchard vo`: the second paper's RGB-D visual odometry over a bag's camera streams, written
//! as a TUM trajectory of the base frame and, when the bag has ground truth, evaluated as the
//! paper does (APE after a similarity alignment, RPE between consecutive frames, evo's
//! definitions).

use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use orchard_eval::align::AlignOptions;
use orchard_eval::pipeline::{CommonOptions, RpeOptions};
use orchard_eval::pose::{Pose, Trajectory};
use orchard_io::ros::Odometry;
use orchard_io::tum::{write_tum, TumPose};
use orchard_io::BagReader;
use orchard_mapping::visual_odometry::{visual_odometry, CameraTopics};
use orchard_mapping::visual_slam::{visual_slam, SlamParams};
use orchard_vision::odometry::{TrackState, VoParams};
use serde::Serialize;

/// Arguments of `orchard vo`.
#[derive(clap::Args)]
pub struct Args {
    /// Bag (.mcap) with an RGB-D camera (`orchard sim --camera`, or a RealSense recording).
    bag: PathBuf,
    /// Output trajectory of the base frame (TUM).
    #[arg(long)]
    out: PathBuf,
    /// Image topic (mono8, rgb8, bgr8, rgba8 or bgra8).
    #[arg(long, default_value = "/camera/color/image_raw")]
    image_topic: String,
    /// Depth topic aligned to the image (16UC1 mm or 32FC1 m).
    #[arg(long, default_value = "/camera/aligned_depth_to_color/image_raw")]
    depth_topic: String,
    /// Calibration topic of the image.
    #[arg(long, default_value = "/camera/color/camera_info")]
    info_topic: String,
    /// Base frame of the vehicle (the trajectory is this frame's).
    #[arg(long, default_value = "base_link")]
    base_frame: String,
    /// Ground-truth topic to evaluate against, if the bag has it.
    #[arg(long, default_value = "/ground_truth/odom")]
    truth_topic: String,
    /// ORB features per image (the paper's Table A1: 1000).
    #[arg(long, default_value_t = 1000)]
    features: usize,
    /// Ratio τ of the matching test (the paper: 0.7-0.8).
    #[arg(long, default_value_t = 0.8)]
    ratio: f64,
    /// Local bundle-adjustment window in keyframes (Table A1: 10).
    #[arg(long, default_value_t = 10)]
    ba_window: usize,
    /// Also run the back end (bag-of-words loop closure, pose-graph optimisation) and write
    /// its trajectory here (TUM).
    #[arg(long)]
    slam_out: Option<PathBuf>,
    /// Also integrate the wheel encoders (the first paper's odometry, from the bag's
    /// `/vehicle/joint_states` and `vehicle` metadata) and evaluate it the same way, side by side.
    #[arg(long)]
    compare_wheel_odometry: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Evaluated {
    ape_rmse_m: f64,
    ape_mean_m: f64,
    ape_median_m: f64,
    ape_max_m: f64,
    ape_std_m: f64,
    rpe_mean_m: f64,
    rpe_rmse_m: f64,
    rpe_max_m: f64,
    rpe_1m_mean_m: f64,
    rpe_1m_rmse_m: f64,
    scale: f64,
    path_length_m: f64,
}

#[derive(Serialize)]
struct Report {
    bag: PathBuf,
    out: PathBuf,
    frames: usize,
    tracked: usize,
    lost: usize,
    keyframes: usize,
    map_points: usize,
    unpaired_images: usize,
    cpu_median_ms: f64,
    cpu_p99_ms: f64,
    cpu_max_ms: f64,
    truth: Option<Evaluated>,
    slam: Option<SlamReport>,
    wheel_odometry: Option<Evaluated>,
}

#[derive(Serialize)]
struct SlamReport {
    out: PathBuf,
    loops: usize,
    /// Each loop's two keyframe image stamps (s) and its inliers.
    loop_stamps: Vec<(f64, f64, usize)>,
    rejected: usize,
    vocabulary: usize,
    cpu_s: f64,
    truth: Option<Evaluated>,
}

fn tum_rows(samples: &[orchard_mapping::visual_odometry::VisualSample]) -> Vec<TumPose> {
    samples
        .iter()
        .map(|s| {
            let t = s.pose.translation.vector;
            let q = s.pose.rotation;
            TumPose {
                t: s.stamp.secs(),
                xyz: [t.x, t.y, t.z],
                q: [q.i, q.j, q.k, q.w],
            }
        })
        .collect()
}

/// The wheel encoders integrated with the first paper's equations, as TUM rows (planar, z = 0).
fn wheel_rows(bag: &BagReader) -> anyhow::Result<Vec<TumPose>> {
    use orchard_mapping::streams::{encoder_samples, odometry_params};
    let samples = encoder_samples(
        bag,
        orchard_sim::record::TOPIC_JOINT_STATES,
        orchard_sim::record::JOINT_REAR_WHEEL,
        orchard_sim::record::JOINT_STEERING,
    )?;
    let params = odometry_params(bag, &Default::default())?;
    let odo = orchard_mapping::encoder_odometry(&samples, params, (0.0, 0.0, 0.0))?;
    Ok(odo
        .iter()
        .map(|p| TumPose {
            t: p.stamp.secs(),
            xyz: [p.x, p.y, 0.0],
            q: [0.0, 0.0, (0.5 * p.theta).sin(), (0.5 * p.theta).cos()],
        })
        .collect())
}

/// APE after a Sim(3) alignment and frame-to-frame RPE of `rows` against `reference`.
fn evaluate(reference: &Trajectory, rows: &[TumPose]) -> anyhow::Result<Evaluated> {
    let estimate = Trajectory {
        stamps: Some(rows.iter().map(|r| r.t).collect()),
        poses: rows
            .iter()
            .map(|r| Pose::from_quat_wxyz(r.xyz, [r.q[3], r.q[0], r.q[1], r.q[2]]))
            .collect(),
    };
    let path_length_m = estimate
        .accumulated_distances()
        .last()
        .copied()
        .unwrap_or(0.0);
    let sim3 = CommonOptions {
        align: AlignOptions {
            align: true,
            correct_scale: true,
            ..AlignOptions::default()
        },
        ..CommonOptions::default()
    };
    let ape = orchard_eval::pipeline::ape(reference.clone(), estimate.clone(), &sim3)
        .context("APE against the ground truth")?;
    let rpe = orchard_eval::pipeline::rpe(
        reference.clone(),
        estimate.clone(),
        &CommonOptions::default(),
        &RpeOptions::default(),
    )
    .context("RPE against the ground truth")?;
    // Per metre driven too: comparable between estimates at different rates.
    let per_metre = RpeOptions {
        pairing: orchard_eval::pairs::PairOptions {
            delta: 1.0,
            unit: orchard_eval::pairs::DeltaUnit::Meters,
            ..Default::default()
        },
        ..RpeOptions::default()
    };
    let rpe_1m = orchard_eval::pipeline::rpe(
        reference.clone(),
        estimate,
        &CommonOptions::default(),
        &per_metre,
    )
    .context("RPE per metre against the ground truth")?;
    Ok(Evaluated {
        ape_rmse_m: ape.stats.rmse,
        ape_mean_m: ape.stats.mean,
        ape_median_m: ape.stats.median,
        ape_max_m: ape.stats.max,
        ape_std_m: ape.stats.std,
        rpe_mean_m: rpe.stats.mean,
        rpe_rmse_m: rpe.stats.rmse,
        rpe_max_m: rpe.stats.max,
        rpe_1m_mean_m: rpe_1m.stats.mean,
        rpe_1m_rmse_m: rpe_1m.stats.rmse,
        scale: match ape.applied {
            orchard_eval::align::Applied::Umeyama(s) => s.c,
            _ => 1.0,
        },
        path_length_m,
    })
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

/// Runs `orchard vo`.
pub fn run(a: Args) -> anyhow::Result<()> {
    super::check_output_folder(&a.out, "--out")?;
    if let Some(p) = &a.slam_out {
        super::check_output_folder(p, "--slam-out")?;
    }
    if a.features < 50 {
        anyhow::bail!(
            "--features expects at least 50 features, got {}",
            a.features
        );
    }
    if !(a.ratio > 0.0 && a.ratio <= 1.0) {
        anyhow::bail!("--ratio expects a ratio in (0, 1], got {}", a.ratio);
    }
    if a.ba_window < 2 {
        anyhow::bail!(
            "--ba-window expects at least 2 keyframes, got {}",
            a.ba_window
        );
    }
    let bag = BagReader::open(&a.bag).with_context(|| format!("opening {}", a.bag.display()))?;
    let topics = CameraTopics {
        image: a.image_topic.clone(),
        depth: a.depth_topic.clone(),
        info: a.info_topic.clone(),
        tf_static: "/tf_static".into(),
        base_frame: a.base_frame.clone(),
    };
    let mut params = VoParams::default();
    params.orb.features = a.features;
    params.ratio = a.ratio;
    params.ba_window = a.ba_window;
    let bar = if a.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(1000)
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} visual odometry [{bar:40}] {percent}% {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let run = visual_odometry(&bag, &topics, &params, &mut |f| {
        bar.set_position((f * 1000.0) as u64)
    })
    .with_context(|| format!("visual odometry on {}", a.bag.display()))?;
    bar.finish_and_clear();

    let rows = tum_rows(&run.samples);
    write_tum(&a.out, &rows).with_context(|| format!("writing {}", a.out.display()))?;
    let reference = if bag.topics().iter().any(|t| t.topic == a.truth_topic) {
        let msgs = bag.messages::<Odometry>(&a.truth_topic)?;
        Some(Trajectory {
            stamps: Some(
                msgs.iter()
                    .map(|(_, m)| m.header.stamp.to_stamp().map_or(0.0, |s| s.secs()))
                    .collect(),
            ),
            poses: msgs
                .iter()
                .map(|(_, m)| {
                    let (p, q) = (m.pose.pose.position, m.pose.pose.orientation);
                    Pose::from_quat_wxyz([p.x, p.y, p.z], [q.w, q.x, q.y, q.z])
                })
                .collect(),
        })
    } else {
        None
    };
    let truth = reference.as_ref().map(|r| evaluate(r, &rows)).transpose()?;
    let slam = match &a.slam_out {
        None => None,
        Some(path) => {
            let s = visual_slam(&run, &SlamParams::default()).context("pose-graph back end")?;
            let slam_rows = tum_rows(&s.samples);
            write_tum(path, &slam_rows).with_context(|| format!("writing {}", path.display()))?;
            Some(SlamReport {
                out: path.clone(),
                loops: s.loops.len(),
                loop_stamps: s
                    .loops
                    .iter()
                    .map(|l| (l.from_stamp.secs(), l.to_stamp.secs(), l.inliers))
                    .collect(),
                rejected: s.rejected,
                vocabulary: s.vocabulary,
                cpu_s: s.cpu_s,
                truth: reference
                    .as_ref()
                    .map(|r| evaluate(r, &slam_rows))
                    .transpose()?,
            })
        }
    };

    let wheel_odometry = match (&reference, a.compare_wheel_odometry) {
        (Some(r), true) => Some(evaluate(r, &wheel_rows(&bag)?)?),
        (None, true) => anyhow::bail!(
            "--compare-wheel-odometry needs ground truth on {} in {}",
            a.truth_topic,
            a.bag.display()
        ),
        _ => None,
    };
    let mut cpu: Vec<f64> = run.samples.iter().map(|s| s.cpu_s * 1e3).collect();
    cpu.sort_by(f64::total_cmp);
    let report = Report {
        bag: a.bag.clone(),
        out: a.out.clone(),
        frames: run.samples.len(),
        tracked: run
            .samples
            .iter()
            .filter(|s| s.state == TrackState::Tracked)
            .count(),
        lost: run
            .samples
            .iter()
            .filter(|s| s.state == TrackState::Lost)
            .count(),
        keyframes: run.keyframes,
        map_points: run.map_points,
        unpaired_images: run.unpaired_images,
        cpu_median_ms: percentile(&cpu, 0.5),
        cpu_p99_ms: percentile(&cpu, 0.99),
        cpu_max_ms: cpu.last().copied().unwrap_or(0.0),
        truth,
        slam,
        wheel_odometry,
    };
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!("trajectory    {}", report.out.display());
    println!(
        "frames        {} ({} tracked, {} lost), {} keyframes, {} map points",
        report.frames, report.tracked, report.lost, report.keyframes, report.map_points
    );
    println!(
        "cpu per frame median {:.1} ms, p99 {:.1} ms, max {:.1} ms",
        report.cpu_median_ms, report.cpu_p99_ms, report.cpu_max_ms
    );
    if let Some(t) = &report.truth {
        println!(
            "APE (Sim(3) aligned) rmse {:.3} m, mean {:.3} m, max {:.3} m over {:.1} m",
            t.ape_rmse_m, t.ape_mean_m, t.ape_max_m, t.path_length_m
        );
        println!(
            "RPE (frame to frame) mean {:.4} m, rmse {:.4} m; over 1 m mean {:.4} m",
            t.rpe_mean_m, t.rpe_rmse_m, t.rpe_1m_mean_m
        );
    }
    if let Some(t) = &report.wheel_odometry {
        println!(
            "wheel odometry APE rmse {:.3} m, mean {:.3} m, max {:.3} m; RPE over 1 m mean {:.4} m",
            t.ape_rmse_m, t.ape_mean_m, t.ape_max_m, t.rpe_1m_mean_m
        );
    }
    if let Some(s) = &report.slam {
        println!(
            "back end      {} ({} loops, {} rejected, {} words, {:.2} s CPU)",
            s.out.display(),
            s.loops,
            s.rejected,
            s.vocabulary,
            s.cpu_s
        );
        if let Some(t) = &s.truth {
            println!(
                "APE (Sim(3) aligned) rmse {:.3} m, mean {:.3} m, max {:.3} m; RPE mean {:.4} m, over 1 m {:.4} m",
                t.ape_rmse_m, t.ape_mean_m, t.ape_max_m, t.rpe_mean_m, t.rpe_1m_mean_m
            );
        }
    }
    Ok(())
}
