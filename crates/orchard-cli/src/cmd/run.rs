//! `orchard run`: the autonomy stack (`orchard_nav::autopilot`) driving the simulated vehicle
//! in closed loop over a block map (the first paper's "Autonomous Navigation" and Figures 9-10):
//! sensors in, steering and speed out, at the simulator's sensor rates; the report compares the
//! run with the simulator's truth.
//!
//! The map and the world are tied together by the best rigid fit of the mapped posts to the
//! true ones (as `orchard eval map --json` reports it). That fit is used for two things only:
//! placing the vehicle at the start (an operator parks it at the start corner; the filter starts
//! with 0.1 m and 0.6° of uncertainty) and scoring the run. The stack itself sees only the map
//! and its sensors.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::{Isometry2, Point2, Vector2};
use orchard_io::map::BlockMap;
use orchard_io::ros::{JointState, LaserScan, TFMessage};
use orchard_nav::autopilot::{Autopilot, AutopilotConfig, PilotCommand, PilotEvent};
use orchard_nav::localization::PoseEstimate;
use orchard_nav::{lanes_from_map, Lane};
use orchard_sim::obstacles::Struck;
use orchard_sim::{
    run_closed_loop, ClosedLoopOptions, ClosedLoopReport, Control, EndReason, EstimatedPose,
};
use orchard_world::world::RowEnd;
use orchard_world::World;
use serde::Serialize;

/// Largest mean distance of the matched posts from the true ones after the fit for the fit to
/// place the vehicle (m). A map of part of the block passes: the autopilot itself must then
/// find where the map stops matching the block.
const MAX_FIT_MEAN_M: f64 = 0.5;
/// Or: this fraction of the map's posts matched, however poorly (a poor map of this block).
const MOST_MATCHED_FRACTION: f64 = 0.75;

/// Task to run.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Task {
    /// Drive every lane of the block once, with headland turns between them.
    Coverage,
}

/// Arguments of `orchard run`.
#[derive(clap::Args)]
pub struct Args {
    /// Built-in world name (flat, steep, narrow) or a world TOML file.
    #[arg(long)]
    pub world: String,
    /// Block map of that world (from `orchard map`).
    #[arg(long)]
    pub map: PathBuf,
    /// What to do.
    #[arg(long, value_enum, default_value = "coverage")]
    pub task: Task,
    /// Seed of the run's noise; overrides the world file's.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Record the run (sensors, truth, estimates, commands) as a bag.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Perception-only variant: no landmark updates from the map (row ends from the posts seen,
    /// lanes from the map's geometry).
    #[arg(long)]
    pub no_map: bool,
    /// Place the returns in the vehicle's plane, not levelled with the roll and pitch the
    /// trunks show (the variant before levelling, for comparison).
    #[arg(long)]
    pub no_level: bool,
    /// Do not correct the pose with the map's trunks (the variant with the posts and rows
    /// only; a map without trunks is the same).
    #[arg(long)]
    pub no_trunks: bool,
    /// Do not learn the trunks the map lacks from the drive's own sightings (the variant with
    /// the map's trunks only).
    #[arg(long)]
    pub no_learned_trunks: bool,
    /// Correct the predict with the trunk odometry even where the map's trunks (and those
    /// learned on the drive) fix the pose (by default it corrects only where no trunk fix
    /// came for a few metres: over a map without trunks, and between inner rows not yet
    /// learned).
    #[arg(long)]
    pub trunk_odometry: bool,
    /// Side-slip gain of the predict; default: the one the map was made with (its
    /// provenance's `side_slip_gain`), or 0. `--side-slip-gain 0` is the variant without it.
    #[arg(long)]
    pub side_slip_gain: Option<f64>,
    /// Grade-slip gain of the predict; default: the map's `grade_slip_gain`, or 0.
    /// `--grade-slip-gain 0` is the variant without it.
    #[arg(long)]
    pub grade_slip_gain: Option<f64>,
    /// Give up after this much simulated time (s).
    #[arg(long, default_value_t = 3600.0)]
    pub max_sim_s: f64,
    /// Write the localization-error histograms (the paper's Figure 10) as PNG into DIR.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// The nav autopilot seen through the simulator's trait.
struct Adapter(Autopilot);

impl orchard_sim::Autopilot for Adapter {
    fn on_static_tf(&mut self, msg: &TFMessage) {
        self.0.on_static_tf(msg)
    }
    fn on_joint_states(&mut self, msg: &JointState) {
        self.0.on_joint_states(msg)
    }
    fn on_motor(&mut self, msg: &JointState) {
        self.0.on_motor(msg)
    }
    fn on_scan(&mut self, msg: &LaserScan) {
        self.0.on_scan(msg)
    }
    fn control(&mut self, stamp: orchard_core::Stamp) -> Control {
        match self.0.control(stamp) {
            PilotCommand::Drive {
                speed_m_s,
                steer_rad,
            } => Control::Drive {
                speed_m_s,
                steer_rad,
            },
            PilotCommand::Stop { reason } => Control::Stop { reason },
            PilotCommand::Done => Control::Done,
        }
    }
    fn estimate(&self) -> Option<EstimatedPose> {
        self.0.estimate().map(|e| EstimatedPose {
            stamp: e.stamp,
            x: e.x,
            y: e.y,
            yaw: e.yaw,
            covariance: e.covariance_row_major(),
        })
    }
}

/// Percentiles of a sample.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Spread {
    /// Samples.
    pub n: usize,
    /// Median (m).
    pub median_m: f64,
    /// 95th percentile (m).
    pub p95_m: f64,
    /// 99th percentile (m).
    pub p99_m: f64,
    /// Largest (m).
    pub max_m: f64,
}

fn spread(mut v: Vec<f64>) -> Spread {
    if v.is_empty() {
        return Spread::default();
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| orchard_eval::stats::nearest_rank(&v, p);
    Spread {
        n: v.len(),
        median_m: q(0.5),
        p95_m: q(0.95),
        p99_m: q(0.99),
        max_m: v[v.len() - 1],
    }
}

/// The run's figures.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// World name.
    pub world: String,
    /// Seed.
    pub seed: u64,
    /// Whether the map's posts were used for localization.
    pub use_map: bool,
    /// How the run ended: "done", "stopped" or "timed out".
    pub end: String,
    /// Why the autopilot stopped (empty when done).
    pub stop_reason: String,
    /// Lanes of the block (between adjacent tree rows of the world).
    pub rows_total: usize,
    /// Lanes the map describes (fewer when it missed a row's posts).
    pub rows_mapped: usize,
    /// Lanes of the block the truth drove along at least 90 % of their length.
    pub rows_covered: usize,
    /// Row entries the autopilot started.
    pub entries_attempted: usize,
    /// Entries the autopilot reported as entered, in lanes the truth then covered.
    pub entries_succeeded: usize,
    /// Footprint contacts with trunks, posts, reflectors or obstacles.
    pub collisions: usize,
    /// Each contact: what was struck, when and where.
    pub collisions_at: Vec<CollisionAt>,
    /// Smallest footprint clearance to any of them (m).
    pub min_clearance_m: f64,
    /// Lateral localization error inside the rows: median (m).
    pub lateral_median_m: f64,
    /// Lateral: 99th percentile (m).
    pub lateral_p99_m: f64,
    /// Longitudinal localization error inside the rows: median (m).
    pub longitudinal_median_m: f64,
    /// Longitudinal: 99th percentile (m).
    pub longitudinal_p99_m: f64,
    /// Lateral error spread inside the rows.
    pub lateral: Spread,
    /// Longitudinal error spread inside the rows.
    pub longitudinal: Spread,
    /// Position error over the whole run (headlands included).
    pub position_all: Spread,
    /// Distance of the true rear axle from the planned route (path-tracking error).
    pub tracking: Spread,
    /// Distance driven (m).
    pub distance_m: f64,
    /// Simulated time (s).
    pub sim_seconds: f64,
    /// Wall time of the whole run (s).
    pub wall_seconds: f64,
    /// Wall time spent inside the autopilot (s).
    pub autopilot_seconds: f64,
    /// Mean autopilot time per scan line (perception + localization + control), µs.
    pub cycle_mean_us: f64,
    /// Largest single perception step (µs).
    pub perception_max_us: f64,
    /// Longest cycle, bounded as the longest scan line (perception + localization) plus the
    /// longest control step (µs).
    pub cycle_max_us: f64,
    /// The same bound as the thread's CPU time (µs), which leaves out the time the operating
    /// system gave the core to other processes; null where the platform has no thread clock.
    pub cycle_max_cpu_us: Option<f64>,
    /// 99th percentile of a scan line's perception + localization time, to 0.1 ms (µs); null
    /// when above 5 ms.
    pub scan_line_p99_us: Option<f64>,
    /// Posts the autopilot reported missing.
    pub posts_missing: usize,
    /// The bag written, if any.
    pub bag: Option<PathBuf>,
    /// Figures written.
    pub figures: Vec<PathBuf>,
    /// The autopilot's events (rows entered and completed, posts missing, stops), in order.
    pub events: Vec<String>,
}

/// World frame from the truth block frame of the map: origin at the start-side post of row 0,
/// x along the mean row direction (how `orchard map` sets its frame).
fn truth_block_frame(w: &World) -> anyhow::Result<Isometry2<f64>> {
    let mut dir = Vector2::zeros();
    for row in 0..w.config.block.rows {
        if let (Some(a), Some(b)) = (
            w.row_end_post(row, RowEnd::Start),
            w.row_end_post(row, RowEnd::End),
        ) {
            dir += (b - a).normalize();
        }
    }
    let origin = w
        .row_end_post(0, RowEnd::Start)
        .context("the world has no start post on row 0")?;
    if dir.norm() < 1e-9 {
        bail!("the world has no complete row");
    }
    Ok(Isometry2::new(origin, dir.y.atan2(dir.x)))
}

/// World-from-map transform: the truth block frame composed with the best rigid fit of the map's
/// posts onto the true ones, the number of posts matched within 2.5 m and their mean error.
fn world_from_map(w: &World, map: &BlockMap) -> anyhow::Result<(Isometry2<f64>, usize, f64)> {
    let frame = truth_block_frame(w)?;
    let inv = frame.inverse();
    let truth: Vec<Vector2<f64>> = w
        .landmarks
        .iter()
        .chain(&w.missing_landmarks)
        .map(|l| (inv * Point2::from(Vector2::from(l.world))).coords)
        .collect();
    let mapped: Vec<Vector2<f64>> = map
        .landmarks
        .iter()
        .map(|l| Vector2::from(l.position_m))
        .collect();
    let ev = orchard_eval::map::evaluate(&mapped, &truth, 2.5);
    let [theta, tx, ty] = ev.alignment;
    Ok((
        frame * Isometry2::new(Vector2::new(tx, ty), theta),
        ev.aligned.matched,
        ev.aligned.mean_m,
    ))
}

/// Where lane `lane` is in map coordinates: along (0 at the start line) and across (0 on the
/// centre line).
fn lane_coords(l: &Lane, p: Vector2<f64>) -> (f64, f64) {
    let u = l.direction();
    let d = p - l.start;
    (u.dot(&d), u.x * d.y - u.y * d.x)
}

/// The lane whose corridor (between its tree rows, between its row-end lines) holds `p`.
fn lane_at(lanes: &[Lane], p: Vector2<f64>) -> Option<(usize, f64, f64)> {
    lanes.iter().enumerate().find_map(|(i, l)| {
        let (along, across) = lane_coords(l, p);
        let length = (l.end - l.start).norm();
        (along >= 0.0 && along <= length && across.abs() <= 0.5 * l.width_m)
            .then_some((i, along, across))
    })
}

/// Runs the command.
pub fn run(a: Args) -> anyhow::Result<()> {
    if let Some(out) = &a.out {
        super::check_output_folder(out, "--out")?;
    }
    let w = orchard_world::load(&a.world, a.seed)
        .with_context(|| format!("loading world {:?}", a.world))?;
    let map = BlockMap::read(&a.map)?;
    let Task::Coverage = a.task;
    let lanes = lanes_from_map(&map)
        .with_context(|| format!("{}: the map does not describe lanes", a.map.display()))?;
    let (world_from_map, matched, fit_mean_m) = world_from_map(&w, &map)?;
    let most = matched as f64 >= MOST_MATCHED_FRACTION * map.landmarks.len() as f64;
    if matched < 3 || (fit_mean_m > MAX_FIT_MEAN_M && !most) {
        bail!(
            "{}: {matched} of its {} posts lie within 2.5 m of a post of world {:?} after the best rigid fit, {:.2} m off on average (the vehicle is placed from at least 3 posts that fit within {MAX_FIT_MEAN_M} m on average, or from most of the map's posts): the map is not of this world",
            a.map.display(),
            map.landmarks.len(),
            w.config.name,
            fit_mean_m
        );
    }
    let map_from_world = world_from_map.inverse();

    let mut cfg = AutopilotConfig::new(w.config.block.headland_m);
    let v = &w.config.vehicle;
    cfg.vehicle.wheelbase_m = v.wheelbase_m;
    cfg.vehicle.max_steer_rad = v.max_steer_deg.to_radians();
    cfg.vehicle.max_steer_rate_rad_s = v.max_steer_rate_deg_s.to_radians();
    cfg.vehicle.width_m = v.width_m;
    cfg.encoders.wheel_radius_m = v.wheel_radius_m;
    cfg.use_map = !a.no_map;
    cfg.perception.level_returns = !a.no_level;
    cfg.localization.use_trunks = !a.no_trunks;
    cfg.localization.learn_trunks = !a.no_learned_trunks;
    cfg.trunk_odometry.with_map_trunks = a.trunk_odometry;
    for (flag, gain) in [
        ("--side-slip-gain", a.side_slip_gain),
        ("--grade-slip-gain", a.grade_slip_gain),
    ] {
        if let Some(k) = gain.filter(|k| !(k.is_finite() && (0.0..=1.0).contains(k))) {
            bail!("{flag} {k}: expected a slip gain in [0, 1]");
        }
    }
    cfg.side_slip_gain = a.side_slip_gain;
    cfg.grade_slip_gain = a.grade_slip_gain;

    // Start: rear axle 5 m before the first lane's row-end line, on its centre line.
    let route = orchard_nav::plan_coverage(&lanes, &cfg.vehicle, &cfg.coverage)
        .with_context(|| format!("{}: no coverage route", a.map.display()))?;
    let first = &lanes[route.order[0]];
    let start_map = first.start - first.direction() * 5.0;
    let heading_map = first.direction().y.atan2(first.direction().x);
    let start_world = world_from_map * Point2::from(start_map);
    let yaw_world = heading_map + world_from_map.rotation.angle();
    let pilot = Autopilot::new(
        &map,
        cfg,
        PoseEstimate::new(start_map.x, start_map.y, heading_map, 0.1, 0.01),
    )
    .with_context(|| format!("{}: the autopilot refused the map", a.map.display()))?;
    let mut adapter = Adapter(pilot);
    let opts = ClosedLoopOptions {
        max_sim_s: a.max_sim_s,
        record: a.out.clone(),
        ..ClosedLoopOptions::new(&w, [start_world.x, start_world.y, yaw_world])
    };

    let bar = if a.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new_spinner()
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} driving the block {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    let report = run_closed_loop(&w, &opts, &mut adapter, &mut |_| bar.tick())
        .with_context(|| format!("closed-loop run on world {:?}", a.world))?;
    bar.finish_and_clear();

    let out = score(&w, &lanes, &adapter.0, &report, &map_from_world, &a)?;
    if a.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        print_report(&out);
    }
    Ok(())
}

/// The block's true lanes (between adjacent tree rows of the world, missing posts included),
/// in map coordinates: coverage is scored against these, not against the lanes the map found.
fn true_lanes(w: &World, map_from_world: &Isometry2<f64>) -> Vec<Lane> {
    let end = |row: usize, e: RowEnd| {
        w.row_end_post(row, e)
            .map(|p| (map_from_world * Point2::from(p)).coords)
    };
    let ends: Vec<(Vector2<f64>, Vector2<f64>)> = (0..w.config.block.rows)
        .map_while(|row| end(row, RowEnd::Start).zip(end(row, RowEnd::End)))
        .collect();
    ends.windows(2)
        .enumerate()
        .filter_map(|(index, p)| {
            let ((s0, e0), (s1, e1)) = (p[0], p[1]);
            let (start, end) = (0.5 * (s0 + s1), 0.5 * (e0 + e1));
            let dir = (end - start).try_normalize(1e-9)?;
            let normal = Vector2::new(-dir.y, dir.x);
            let across = 0.5 * ((s1 - s0) + (e1 - e0));
            let toward_next_row = if across.dot(&normal) >= 0.0 {
                normal
            } else {
                -normal
            };
            Some(Lane {
                index,
                start,
                end,
                width_m: across.dot(&toward_next_row).abs(),
                toward_next_row,
                // Lane membership and the along / across split of the errors only.
                bow_m: 0.0,
            })
        })
        .collect()
}

/// Along-lane extent the truth drove inside each of `lanes` (map coordinates), and whether it
/// covers at least 90 % of each lane's length.
fn coverage(
    lanes: &[Lane],
    r: &ClosedLoopReport,
    to_map: &dyn Fn(f64, f64) -> Vector2<f64>,
) -> Vec<bool> {
    let mut extent = vec![(f64::INFINITY, f64::NEG_INFINITY); lanes.len()];
    for t in &r.truth {
        if let Some((i, along, _)) = lane_at(lanes, to_map(t.x, t.y)) {
            extent[i] = (extent[i].0.min(along), extent[i].1.max(along));
        }
    }
    lanes
        .iter()
        .zip(&extent)
        .map(|(l, e)| e.1 - e.0 >= 0.9 * (l.end - l.start).norm())
        .collect()
}

fn score(
    w: &World,
    lanes: &[Lane],
    pilot: &Autopilot,
    r: &ClosedLoopReport,
    map_from_world: &Isometry2<f64>,
    a: &Args,
) -> anyhow::Result<RunReport> {
    let to_map = |x: f64, y: f64| (map_from_world * Point2::new(x, y)).coords;
    // Coverage of the block's true lanes; entries are judged in the map's lanes, the ones the
    // autopilot entered.
    let block_lanes = true_lanes(w, map_from_world);
    let block_covered = coverage(&block_lanes, r, &to_map);
    let covered = coverage(lanes, r, &to_map);
    let events = pilot.events();
    let entries_attempted = events
        .iter()
        .filter(|e| matches!(e, PilotEvent::RowEntryAttempted { .. }))
        .count();
    let entries_succeeded = events.iter().filter(|e| matches!(e, PilotEvent::RowEntered { lane, .. } if covered.get(*lane).copied().unwrap_or(false))).count();
    let posts_missing = events
        .iter()
        .filter(|e| matches!(e, PilotEvent::PostMissing { .. }))
        .count();

    // Localization error at each estimate, against the truth at the same instant.
    let (mut lateral, mut longitudinal, mut all) = (Vec::new(), Vec::new(), Vec::new());
    for e in &r.estimates {
        let k = r.truth.partition_point(|t| t.stamp.0 <= e.stamp.0);
        let Some(t) = r.truth.get(k.saturating_sub(1)) else {
            continue;
        };
        if e.stamp.0.abs_diff(t.stamp.0) > 10_000_000 {
            continue;
        }
        let dt = (e.stamp.0 as f64 - t.stamp.0 as f64) * 1e-9;
        let truth = to_map(
            t.x + t.speed * dt * t.yaw.cos(),
            t.y + t.speed * dt * t.yaw.sin(),
        );
        let est = Vector2::new(e.x, e.y);
        all.push((est - truth).norm());
        if let Some((i, _, _)) = lane_at(lanes, truth) {
            let u = lanes[i].direction();
            let d = est - truth;
            longitudinal.push(u.dot(&d).abs());
            lateral.push((u.x * d.y - u.y * d.x).abs());
        }
    }
    // Path tracking: distance of the truth from the driven route (approach, coverage, run-out;
    // windowed nearest sample).
    let route: Vec<Vector2<f64>> = pilot.route_samples().iter().map(|p| p.position).collect();
    let mut tracking = Vec::new();
    let mut cursor = 0usize;
    for t in r.truth.iter().step_by(10) {
        if t.speed.abs() < 0.05 || route.is_empty() {
            continue;
        }
        let p = to_map(t.x, t.y);
        let lo = cursor.saturating_sub(200);
        let hi = (cursor + 400).min(route.len());
        if let Some((j, d)) = (lo..hi)
            .map(|j| (j, (route[j] - p).norm()))
            .min_by(|x, y| x.1.total_cmp(&y.1))
        {
            cursor = j;
            tracking.push(d);
        }
    }
    let mut figures = Vec::new();
    if let Some(dir) = &a.plots {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let f = dir.join("figure10_localization_errors.png");
        figure10(&f, &lateral, &longitudinal)?;
        figures.push(f);
    }
    let timing = pilot.timing();
    let cycles = timing.perception.count.max(1) as f64;
    let (end, stop_reason) = match &r.end {
        EndReason::Done => ("done", String::new()),
        EndReason::Stopped { reason } => ("stopped", reason.clone()),
        EndReason::TimedOut => ("timed out", format!("no end after {:.0} s", r.sim_seconds)),
    };
    let (lat, lon) = (spread(lateral), spread(longitudinal));
    Ok(RunReport {
        world: w.config.name.clone(),
        seed: w.config.seed,
        use_map: !a.no_map,
        end: end.into(),
        stop_reason,
        rows_total: block_lanes.len(),
        rows_mapped: lanes.len(),
        rows_covered: block_covered.iter().filter(|c| **c).count(),
        entries_attempted,
        entries_succeeded,
        collisions: r.collisions,
        collisions_at: collisions_at(r, &to_map),
        min_clearance_m: r.min_clearance_m,
        lateral_median_m: lat.median_m,
        lateral_p99_m: lat.p99_m,
        longitudinal_median_m: lon.median_m,
        longitudinal_p99_m: lon.p99_m,
        lateral: lat,
        longitudinal: lon,
        position_all: spread(all),
        tracking: spread(tracking),
        distance_m: r.distance_m,
        sim_seconds: r.sim_seconds,
        wall_seconds: r.wall_seconds,
        autopilot_seconds: r.autopilot_wall_seconds,
        cycle_mean_us: (timing.perception.total_ns
            + timing.localization.total_ns
            + timing.control.total_ns) as f64
            / cycles
            * 1e-3,
        perception_max_us: timing.perception.max_ns as f64 * 1e-3,
        cycle_max_us: (timing.scan_line.max_ns + timing.control.max_ns) as f64 * 1e-3,
        cycle_max_cpu_us: timing.cycle_max_cpu_us(),
        scan_line_p99_us: timing.scan_line_quantile_us(0.99),
        posts_missing,
        bag: r.bag.clone(),
        figures,
        events: events.iter().map(|e| format!("{e:?}")).collect(),
    })
}

/// One footprint contact, as the report gives it.
#[derive(Debug, Clone, Serialize)]
pub struct CollisionAt {
    /// Seconds since the run began.
    pub t_s: f64,
    /// What was struck: `trunk N`, `post N`, `reflector N` or `obstacle N` (indices into the
    /// world's trees, landmarks, reflectors and obstacles).
    pub struck: String,
    /// Rear-axle position then, in the map's block frame (m).
    pub position_m: [f64; 2],
}

fn collisions_at(
    r: &ClosedLoopReport,
    to_map: &impl Fn(f64, f64) -> Vector2<f64>,
) -> Vec<CollisionAt> {
    let t0 = r.truth.first().map_or(0, |t| t.stamp.0);
    r.collision_events
        .iter()
        .map(|e| {
            let struck = match e.struck {
                Struck::Trunk(i) => format!("trunk {i}"),
                Struck::Post(i) => format!("post {i}"),
                Struck::Reflector(i) => format!("reflector {i}"),
                Struck::Obstacle(i) => format!("obstacle {i}"),
            };
            let p = to_map(e.x, e.y);
            CollisionAt {
                t_s: e.stamp.0.saturating_sub(t0) as f64 * 1e-9,
                struck,
                position_m: [p.x, p.y],
            }
        })
        .collect()
}

fn print_report(o: &RunReport) {
    println!(
        "world           {} (seed {}){}",
        o.world,
        o.seed,
        if o.use_map {
            ""
        } else {
            ", perception only (no map posts)"
        }
    );
    println!(
        "end             {}{}",
        o.end,
        if o.stop_reason.is_empty() {
            String::new()
        } else {
            format!(": {}", o.stop_reason)
        }
    );
    println!(
        "rows            {} of {} covered ({} mapped); entries {} attempted, {} succeeded",
        o.rows_covered, o.rows_total, o.rows_mapped, o.entries_attempted, o.entries_succeeded
    );
    println!(
        "collisions      {} (min clearance {:.2} m)",
        o.collisions, o.min_clearance_m
    );
    for c in &o.collisions_at {
        println!(
            "                {} at ({:.2}, {:.2}) m in the block frame, {:.1} s in",
            c.struck, c.position_m[0], c.position_m[1], c.t_s
        );
    }
    println!(
        "lateral error   median {:.3} m, p99 {:.3} m, max {:.3} m (in rows; paper: 0.15 m median)",
        o.lateral.median_m, o.lateral.p99_m, o.lateral.max_m
    );
    println!(
        "longit. error   median {:.3} m, p99 {:.3} m, max {:.3} m (in rows; paper: 0.30 m median)",
        o.longitudinal.median_m, o.longitudinal.p99_m, o.longitudinal.max_m
    );
    println!(
        "path tracking   median {:.3} m, p99 {:.3} m",
        o.tracking.median_m, o.tracking.p99_m
    );
    println!("time            {:.0} s simulated in {:.1} s ({:.0}x real time); autopilot {:.1} µs per scan line, longest cycle {:.0} µs{}", o.sim_seconds, o.wall_seconds, o.sim_seconds / o.wall_seconds.max(1e-9), o.cycle_mean_us, o.cycle_max_us, o.cycle_max_cpu_us.map_or(String::new(), |c| format!(" ({c:.0} µs of CPU time)")));
    if let Some(b) = &o.bag {
        println!("bag             {}", b.display());
    }
    for f in &o.figures {
        println!("figure          {}", f.display());
    }
}

/// The paper's Figure 10: histograms of the lateral and longitudinal localization errors.
fn figure10(path: &Path, lateral: &[f64], longitudinal: &[f64]) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let root = BitMapBackend::new(path, (1000, 420)).into_drawing_area();
    root.fill(&WHITE)?;
    let halves = root.split_evenly((1, 2));
    for (area, (name, data)) in halves
        .iter()
        .zip([("lateral", lateral), ("longitudinal", longitudinal)])
    {
        let top = data.iter().cloned().fold(0.05f64, f64::max).min(1.0);
        let bins = 30usize;
        let width = top / bins as f64;
        let mut counts = vec![0usize; bins];
        for &e in data {
            counts[((e / width) as usize).min(bins - 1)] += 1;
        }
        let peak = counts.iter().copied().max().unwrap_or(1).max(1);
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("{name} error in rows ({} samples)", data.len()),
                ("sans-serif", 18),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..top, 0usize..peak + peak / 10 + 1)?;
        chart
            .configure_mesh()
            .x_desc("error (m)")
            .y_desc("samples")
            .draw()?;
        chart.draw_series(counts.iter().enumerate().map(|(i, &c)| {
            Rectangle::new(
                [(i as f64 * width, 0), ((i + 1) as f64 * width, c)],
                BLUE.mix(0.6).filled(),
            )
        }))?;
    }
    root.present()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
