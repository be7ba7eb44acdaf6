//! The simulation loop of a scripted drive: vehicle physics at 1 kHz, sensors at their own
//! rates and instants, everything recorded into a ROS 2 bag with the world and its ground truth.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{Isometry3, Translation3};
use orchard_core::{Stamp, Vec2};
use orchard_io::BagWriter;
use orchard_world::World;
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use serde::Serialize;

use crate::driver::HumanDriver;
use crate::encoders::Encoders;
use crate::error::SimError;
use crate::lidar::{RotatingLidar, MOTOR_RATE, SCAN_RATE_HZ};
use crate::record::Topics;
use crate::route::{mapping_route, Route};
use crate::vehicle::{body_pose, footprint_distance, Vehicle, VehicleParams};

/// Physics step (ns): 1 kHz.
const PHYSICS_DT_NS: u64 = 1_000_000;
/// Driver (human or controller) update period (ns): 100 Hz.
const DRIVER_PERIOD_NS: u64 = 10_000_000;
/// Ground-truth period (ns): 100 Hz.
const TRUTH_PERIOD_NS: u64 = 10_000_000;
/// Encoder period (ns): 50 Hz.
const ENCODER_PERIOD_NS: u64 = 20_000_000;
/// Scan period (ns): 40 Hz.
const SCAN_PERIOD_NS: u64 = 25_000_000;
/// First sync pulse after the start (ns), so sensor instants do not all coincide.
const SCAN_PHASE_NS: u64 = 500_000;
/// Bag time of the simulation's t = 0 (ns): a fixed epoch keeps bags reproducible.
pub const START_NS: u64 = 1_700_000_000_000_000_000;
/// Seconds the vehicle stands still before driving and after stopping.
const STANDSTILL_S: f64 = 2.0;
/// Clearance sampling period (ns).
const CLEARANCE_PERIOD_NS: u64 = 100_000_000;

/// Which scripted drive to simulate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RouteKind {
    /// The paper's mapping drive around the block.
    Mapping,
}

impl std::str::FromStr for RouteKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "mapping" => Ok(RouteKind::Mapping),
            other => Err(format!("unknown route {other:?}: expected `mapping`")),
        }
    }
}

/// Options of a simulated drive.
#[derive(Debug, Clone)]
pub struct SimOptions {
    /// The route.
    pub route: RouteKind,
    /// Laps around the block.
    pub laps: u32,
    /// Cruise speed (m/s); the vehicle's limit caps it.
    pub cruise_mps: f64,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions { route: RouteKind::Mapping, laps: 2, cruise_mps: 1.8 }
    }
}

/// What a simulated drive produced.
#[derive(Debug, Clone, Serialize)]
pub struct SimReport {
    /// The bag written.
    pub bag: PathBuf,
    /// World name.
    pub world: String,
    /// Seed used.
    pub seed: u64,
    /// Simulated duration (s).
    pub sim_seconds: f64,
    /// Wall-clock time of the simulation (s).
    pub wall_seconds: f64,
    /// Real-time factor: sim_seconds / wall_seconds.
    pub real_time_factor: f64,
    /// Messages written.
    pub messages: u64,
    /// Scan lines written.
    pub scans: u64,
    /// Route length (m).
    pub route_length_m: f64,
    /// Horizontal distance actually driven (m).
    pub distance_m: f64,
    /// Smallest distance from the vehicle footprint to any trunk, post or reflector (m).
    pub min_clearance_m: f64,
    /// Bag size (bytes).
    pub bytes: u64,
}

/// Recent vehicle poses, for the pose at any beam's instant.
struct History {
    poses: VecDeque<(u64, Isometry3<f64>)>,
}

impl History {
    /// Pose at `t_ns`: linear in position, normalised linear in the quaternion (the two
    /// samples are 1 ms apart, where nlerp and slerp agree to far below a micro-radian).
    fn pose_at(&self, t_ns: f64) -> Isometry3<f64> {
        let first = self.poses.front().map_or(0, |s| s.0) as f64;
        let idx = ((t_ns - first) / PHYSICS_DT_NS as f64).max(0.0);
        let i = (idx.floor() as usize).min(self.poses.len().saturating_sub(2));
        let (ta, a) = &self.poses[i];
        let (tb, b) = &self.poses[(i + 1).min(self.poses.len() - 1)];
        let u = if tb > ta { ((t_ns - *ta as f64) / (*tb - *ta) as f64).clamp(0.0, 1.0) } else { 0.0 };
        let tr = a.translation.vector.lerp(&b.translation.vector, u);
        let rot = a.rotation.nlerp(&b.rotation, u);
        Isometry3::from_parts(Translation3::from(tr), rot)
    }
}

/// Obstacles for the clearance statistic, bucketed on a coarse grid.
struct Obstacles {
    cell: f64,
    buckets: BTreeMap<(i64, i64), Vec<(Vec2, f64)>>,
}

impl Obstacles {
    fn new(world: &World) -> Self {
        let cell = 4.0;
        let mut buckets: BTreeMap<(i64, i64), Vec<(Vec2, f64)>> = BTreeMap::new();
        let mut add = |p: Vec2, r: f64| {
            buckets.entry(((p.x / cell).floor() as i64, (p.y / cell).floor() as i64)).or_default().push((p, r));
        };
        for t in &world.trees {
            add(Vec2::from(t.world), t.trunk_radius);
        }
        for l in &world.landmarks {
            add(Vec2::from(l.world), world.config.landmarks.post_radius_m);
        }
        for (i, r) in world.reflectors.iter().enumerate() {
            add(Vec2::from(r.world), world.config.landmarks.extra_reflectors[i].radius_m);
        }
        Obstacles { cell, buckets }
    }

    fn clearance(&self, fp: &[Vec2; 4]) -> f64 {
        let c = (fp[0] + fp[2]) * 0.5;
        let (ci, cj) = ((c.x / self.cell).floor() as i64, (c.y / self.cell).floor() as i64);
        let mut best = f64::INFINITY;
        for di in -1..=1 {
            for dj in -1..=1 {
                if let Some(b) = self.buckets.get(&(ci + di, cj + dj)) {
                    for (p, r) in b {
                        best = best.min(footprint_distance(fp, *p) - r);
                    }
                }
            }
        }
        best
    }
}

/// Builds the route of `opts` in `world`.
pub fn build_route(world: &World, opts: &SimOptions) -> Result<Route, SimError> {
    match opts.route {
        RouteKind::Mapping => Ok(mapping_route(world, opts.laps)?),
    }
}

/// Simulates the drive of `opts` in `world` and records it to `out`; `progress(fraction)` is
/// called now and then with the fraction of the route driven.
pub fn simulate(world: &World, opts: &SimOptions, out: &Path, progress: &mut dyn FnMut(f64)) -> Result<SimReport, SimError> {
    let wall = Instant::now();
    let route = build_route(world, opts)?;
    let noise = &world.noise;
    let seed = world.config.seed;
    let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0xD21E_5EED);
    let params = VehicleParams::new(&world.config.vehicle, noise);
    let (p0, h0, _) = route.at(0.0);
    let terrain = world.scene.terrain();
    let mut vehicle = Vehicle::new(params.clone(), noise.clone(), p0.x, p0.y, h0, terrain);
    let cruise = opts.cruise_mps.min(params.max_speed);
    let mut driver = HumanDriver::new(route.clone(), cruise, noise.driver_lateral_std_m, params.wheelbase, params.max_steer);
    let mut encoders = Encoders::new(noise);
    let lidar = RotatingLidar::new(&world.config.vehicle.lidar_mount, noise, seed);
    let obstacles = Obstacles::new(world);
    let mut scratch = world.scene.scratch();

    let mut bag = BagWriter::create(out)?;
    let topics = Topics::register(&mut bag)?;
    write_attachments(&mut bag, world, opts, &route)?;
    topics.write_static(&mut bag, Stamp(START_NS), &lidar.mount)?;

    let max_sim_s = STANDSTILL_S * 2.0 + 3.0 * route.length() / cruise.max(0.1) + 120.0;
    let standstill_ns = (STANDSTILL_S * 1e9) as u64;
    let mut history = History { poses: VecDeque::with_capacity(64) };
    history.poses.push_back((0, body_pose(&vehicle.state)));
    let mut cmd = crate::driver::Command { speed: 0.0, steer: 0.0 };
    let mut t_ns: u64 = 0;
    let mut next_scan: u64 = SCAN_PHASE_NS;
    let mut scan_index: u64 = 0;
    let mut stopped_at: Option<u64> = None;
    let mut min_clearance = f64::INFINITY;
    let mut last_progress = 0.0;
    let scan_span_ns = (crate::lidar::BEAMS as f64 * crate::lidar::BEAM_DT * 1e9).ceil() as u64;
    loop {
        let stamp = Stamp(START_NS + t_ns);
        if t_ns.is_multiple_of(TRUTH_PERIOD_NS) {
            topics.write_truth(&mut bag, stamp, &vehicle.state)?;
        }
        if t_ns.is_multiple_of(ENCODER_PERIOD_NS) {
            let e = encoders.read(t_ns as f64 * 1e-9, vehicle.state.wheel_angle, vehicle.state.steer, &mut rng);
            topics.write_encoders(&mut bag, stamp, &e)?;
        }
        if t_ns.is_multiple_of(CLEARANCE_PERIOD_NS) {
            min_clearance = min_clearance.min(obstacles.clearance(&vehicle.footprint()));
        }
        // A scan line whose last beam is in the past: cast it from the recorded poses.
        while next_scan + scan_span_ns <= t_ns {
            let t0 = next_scan as f64 * 1e-9;
            let body_at = |t: f64| history.pose_at(t * 1e9);
            let line = lidar.scan(scan_index, t0, &body_at, &world.scene, &mut scratch);
            let sync = Stamp(START_NS + next_scan);
            let reading = lidar.motor.encoder(t0);
            topics.write_motor(&mut bag, sync, sync, reading, MOTOR_RATE)?;
            topics.write_laser_tf(&mut bag, sync, sync, reading)?;
            topics.write_scan(&mut bag, stamp, sync, line)?;
            scan_index += 1;
            next_scan += SCAN_PERIOD_NS;
        }
        if let Some(t_stop) = stopped_at {
            if t_ns >= t_stop + standstill_ns {
                break;
            }
        }
        if t_ns as f64 * 1e-9 > max_sim_s {
            return Err(SimError::DidNotFinish { seconds: max_sim_s, progress_m: driver.progress(), route_m: route.length() });
        }

        let dt = PHYSICS_DT_NS as f64 * 1e-9;
        if t_ns.is_multiple_of(DRIVER_PERIOD_NS) {
            cmd = if t_ns < standstill_ns || stopped_at.is_some() {
                crate::driver::Command { speed: 0.0, steer: vehicle.state.steer }
            } else {
                driver.command(&vehicle.state, DRIVER_PERIOD_NS as f64 * 1e-9, &mut rng)
            };
        }
        vehicle.step(dt, cmd.speed, cmd.steer, terrain, &mut rng);
        t_ns += PHYSICS_DT_NS;
        if stopped_at.is_none() && t_ns > standstill_ns && driver.finished(&vehicle.state) {
            stopped_at = Some(t_ns);
        }
        history.poses.push_back((t_ns, body_pose(&vehicle.state)));
        while history.poses.len() > 2 && history.poses[1].0 + 2 * PHYSICS_DT_NS < next_scan {
            history.poses.pop_front();
        }
        let frac = driver.progress() / route.length();
        if frac - last_progress > 0.01 {
            last_progress = frac;
            progress(frac);
        }
    }
    progress(1.0);
    let summary = bag.finish()?;
    let wall_seconds = wall.elapsed().as_secs_f64();
    let sim_seconds = t_ns as f64 * 1e-9;
    Ok(SimReport {
        bag: summary.path.clone(),
        world: world.config.name.clone(),
        seed,
        sim_seconds,
        wall_seconds,
        real_time_factor: sim_seconds / wall_seconds.max(1e-9),
        messages: summary.messages,
        scans: scan_index,
        route_length_m: route.length(),
        distance_m: vehicle.state.odometer,
        min_clearance_m: min_clearance,
        bytes: summary.bytes,
    })
}

fn write_attachments(bag: &mut BagWriter, world: &World, opts: &SimOptions, route: &Route) -> Result<(), SimError> {
    let t = Stamp(START_NS);
    let world_toml = toml::to_string(&world.config).map_err(|e| SimError::Serialize(e.to_string()))?;
    bag.attach(crate::ATTACHMENT_WORLD, "application/toml", world_toml.as_bytes(), t)?;
    let truth = serde_json::to_vec_pretty(&world.truth()).map_err(|e| SimError::Serialize(e.to_string()))?;
    bag.attach(crate::ATTACHMENT_TRUTH, "application/json", &truth, t)?;
    let v = &world.config.vehicle;
    let mut meta = BTreeMap::new();
    meta.insert("world".to_string(), world.config.name.clone());
    meta.insert("seed".to_string(), world.config.seed.to_string());
    meta.insert("route".to_string(), format!("{:?}", opts.route).to_lowercase());
    meta.insert("laps".to_string(), opts.laps.to_string());
    meta.insert("route_length_m".to_string(), format!("{:.3}", route.length()));
    meta.insert("software".to_string(), format!("orchard-sim {}", env!("CARGO_PKG_VERSION")));
    bag.metadata("orchard", &meta)?;
    let mut veh = BTreeMap::new();
    veh.insert("wheelbase_m".to_string(), v.wheelbase_m.to_string());
    veh.insert("wheel_radius_m".to_string(), v.wheel_radius_m.to_string());
    veh.insert("wheel_ticks_per_rev".to_string(), world.noise.wheel_ticks_per_rev.to_string());
    veh.insert("max_steer_deg".to_string(), v.max_steer_deg.to_string());
    veh.insert("lidar_scan_rate_hz".to_string(), SCAN_RATE_HZ.to_string());
    veh.insert("lidar_motor_rate_deg_s".to_string(), MOTOR_RATE.to_degrees().to_string());
    veh.insert("lidar_motor_axis".to_string(), "x".to_string());
    bag.metadata("vehicle", &veh)?;
    Ok(())
}
