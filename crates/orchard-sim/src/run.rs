//! The simulation loop of a scripted drive: the human-like driver on a route at 100 Hz, on the
//! simulation core shared with [`crate::closed_loop`] (physics at 1 kHz, sensors at their own
//! rates and instants, the RGB-D camera when asked for), everything recorded into a ROS 2 bag with the world and its ground truth.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use orchard_core::Stamp;
use orchard_io::BagWriter;
use orchard_world::World;
use serde::Serialize;

use crate::camera::{self, Intrinsics, RgbdCamera};
use crate::driver::HumanDriver;
use crate::error::SimError;
use crate::lidar::{mount_isometry, MOTOR_RATE, SCAN_RATE_HZ};
use crate::obstacles::Obstacles;
use crate::record::{camera_tf_msg, CameraTopics, Topics};
use crate::route::{mapping_route, Route};
pub use crate::stepper::START_NS;
use crate::stepper::{Sensed, SimCore};

/// Driver (human or controller) update period (ns): 100 Hz.
const DRIVER_PERIOD_NS: u64 = 10_000_000;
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
    /// Frame rate of the RGB-D camera (Hz); `None` records no camera.
    pub camera_rate_hz: Option<f64>,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            route: RouteKind::Mapping,
            laps: 2,
            cruise_mps: 1.8,
            camera_rate_hz: None,
        }
    }
}

/// What a simulated drive produced.
#[derive(Debug, Clone, Serialize)]
pub struct SimReport {
    /// Camera frames recorded (0 without a camera).
    pub camera_frames: u64,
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
    /// Smallest distance from the vehicle footprint to any trunk, post, reflector or placed
    /// obstacle (m).
    pub min_clearance_m: f64,
    /// Bag size (bytes).
    pub bytes: u64,
}

/// Builds the route of `opts` in `world`.
pub fn build_route(world: &World, opts: &SimOptions) -> Result<Route, SimError> {
    match opts.route {
        RouteKind::Mapping => Ok(mapping_route(world, opts.laps)?),
    }
}

/// Simulates the drive of `opts` in `world` and records it to `out`; `progress(fraction)` is
/// called now and then with the fraction of the route driven.
pub fn simulate(
    world: &World,
    opts: &SimOptions,
    out: &Path,
    progress: &mut dyn FnMut(f64),
) -> Result<SimReport, SimError> {
    let wall = Instant::now();
    let route = build_route(world, opts)?;
    let noise = &world.noise;
    let seed = world.config.seed;
    let (p0, h0, _) = route.at(0.0);
    let mut core = SimCore::new(world, p0.x, p0.y, h0, seed);
    if let Some(rate) = opts.camera_rate_hz {
        if !(rate.is_finite() && rate > 0.0 && rate <= 1000.0) {
            return Err(SimError::InvalidOption {
                name: "camera_rate_hz",
                expected: "a rate in (0, 1000] Hz",
                got: rate.to_string(),
            });
        }
        let mount = mount_isometry(&world.config.vehicle.camera_mount);
        let intr = Intrinsics::d455(camera::WIDTH, camera::HEIGHT);
        core.camera = Some(RgbdCamera::new(mount, intr, rate, seed));
    }
    let params = core.vehicle.params.clone();
    let cruise = opts.cruise_mps.min(params.max_speed);
    let mut driver = HumanDriver::new(
        route.clone(),
        cruise,
        noise.driver_lateral_std_m,
        params.wheelbase,
        params.max_steer,
    );
    let obstacles = Obstacles::new(world);

    let mut bag = BagWriter::create(out)?;
    let topics = Topics::register(&mut bag)?;
    let camera_topics = match core.camera {
        Some(_) => Some(CameraTopics::register(&mut bag)?),
        None => None,
    };
    write_world_attachments(&mut bag, world)?;
    let mut meta = BTreeMap::new();
    meta.insert("world".to_string(), world.config.name.clone());
    meta.insert("seed".to_string(), seed.to_string());
    meta.insert(
        "route".to_string(),
        format!("{:?}", opts.route).to_lowercase(),
    );
    meta.insert("laps".to_string(), opts.laps.to_string());
    meta.insert(
        "route_length_m".to_string(),
        format!("{:.3}", route.length()),
    );
    meta.insert(
        "software".to_string(),
        format!("orchard-sim {}", env!("CARGO_PKG_VERSION")),
    );
    bag.metadata("orchard", &meta)?;
    write_vehicle_metadata(&mut bag, world)?;
    topics.write_static(&mut bag, Stamp(START_NS), &core.lidar.mount)?;
    if let Some(cam) = &core.camera {
        bag.write(
            topics.tf_static,
            Stamp(START_NS),
            &camera_tf_msg(Stamp(START_NS), cam),
        )?;
    }
    let intrinsics = core.camera.as_ref().map(|c| c.intrinsics);

    let max_sim_s = STANDSTILL_S * 2.0 + 3.0 * route.length() / cruise.max(0.1) + 120.0;
    let standstill_ns = (STANDSTILL_S * 1e9) as u64;
    let mut cmd = crate::driver::Command {
        speed: 0.0,
        steer: 0.0,
    };
    let mut stopped_at: Option<u64> = None;
    let mut min_clearance = f64::INFINITY;
    let mut last_progress = 0.0;
    loop {
        let t_ns = core.t_ns;
        let mut record = |ev: Sensed| -> Result<(), SimError> {
            match ev {
                Sensed::Truth(t, s) => topics.write_truth(&mut bag, t, &s)?,
                Sensed::Encoders(t, e) => topics.write_encoders(&mut bag, t, &e)?,
                Sensed::Frame(t, frame) => {
                    if let (Some(ct), Some(intr)) = (&camera_topics, &intrinsics) {
                        ct.write_frame(&mut bag, t, intr, &frame)?;
                    }
                }
                Sensed::SyncPulse { .. } => {}
                Sensed::Scan {
                    log,
                    sync,
                    reading,
                    line,
                } => {
                    topics.write_motor(&mut bag, sync, sync, reading, MOTOR_RATE)?;
                    topics.write_laser_tf(&mut bag, sync, sync, reading)?;
                    topics.write_scan(&mut bag, log, sync, line)?;
                }
            }
            Ok(())
        };
        core.sense(&mut record)?;
        if t_ns.is_multiple_of(CLEARANCE_PERIOD_NS) {
            min_clearance = min_clearance.min(obstacles.clearance(&core.vehicle.footprint()));
        }
        if let Some(t_stop) = stopped_at {
            if t_ns >= t_stop + standstill_ns {
                break;
            }
        }
        if t_ns as f64 * 1e-9 > max_sim_s {
            return Err(SimError::DidNotFinish {
                seconds: max_sim_s,
                progress_m: driver.progress(),
                route_m: route.length(),
            });
        }

        if t_ns.is_multiple_of(DRIVER_PERIOD_NS) {
            cmd = if t_ns < standstill_ns || stopped_at.is_some() {
                crate::driver::Command {
                    speed: 0.0,
                    steer: core.vehicle.state.steer,
                }
            } else {
                driver.command(
                    &core.vehicle.state,
                    DRIVER_PERIOD_NS as f64 * 1e-9,
                    &mut core.rng,
                )
            };
        }
        core.step(cmd.speed, cmd.steer);
        if stopped_at.is_none() && core.t_ns > standstill_ns && driver.finished(&core.vehicle.state)
        {
            stopped_at = Some(core.t_ns);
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
    let sim_seconds = core.t_ns as f64 * 1e-9;
    Ok(SimReport {
        bag: summary.path.clone(),
        world: world.config.name.clone(),
        seed,
        sim_seconds,
        wall_seconds,
        real_time_factor: sim_seconds / wall_seconds.max(1e-9),
        messages: summary.messages,
        scans: core.scan_index,
        camera_frames: core.frame_index,
        route_length_m: route.length(),
        distance_m: core.vehicle.state.odometer,
        min_clearance_m: min_clearance,
        bytes: summary.bytes,
    })
}

/// Attaches the world file and its ground truth (`world.toml`, `truth.json`) to `bag`.
pub(crate) fn write_world_attachments(bag: &mut BagWriter, world: &World) -> Result<(), SimError> {
    let t = Stamp(START_NS);
    let world_toml =
        toml::to_string(&world.config).map_err(|e| SimError::Serialize(e.to_string()))?;
    bag.attach(
        crate::ATTACHMENT_WORLD,
        "application/toml",
        world_toml.as_bytes(),
        t,
    )?;
    let truth = serde_json::to_vec_pretty(&world.truth())
        .map_err(|e| SimError::Serialize(e.to_string()))?;
    bag.attach(crate::ATTACHMENT_TRUTH, "application/json", &truth, t)?;
    Ok(())
}

/// Writes the `vehicle` metadata record (geometry and sensor rates) to `bag`.
pub(crate) fn write_vehicle_metadata(bag: &mut BagWriter, world: &World) -> Result<(), SimError> {
    let v = &world.config.vehicle;
    let mut veh = BTreeMap::new();
    veh.insert("wheelbase_m".to_string(), v.wheelbase_m.to_string());
    veh.insert("wheel_radius_m".to_string(), v.wheel_radius_m.to_string());
    veh.insert("track_m".to_string(), v.track_m().to_string());
    veh.insert(
        "wheel_ticks_per_rev".to_string(),
        world.noise.wheel_ticks_per_rev.to_string(),
    );
    veh.insert("max_steer_deg".to_string(), v.max_steer_deg.to_string());
    veh.insert("lidar_scan_rate_hz".to_string(), SCAN_RATE_HZ.to_string());
    veh.insert(
        "lidar_motor_rate_deg_s".to_string(),
        MOTOR_RATE.to_degrees().to_string(),
    );
    veh.insert("lidar_motor_axis".to_string(), "x".to_string());
    bag.metadata("vehicle", &veh)?;
    Ok(())
}
