//! Closed loop: the autonomy stack under test (an [`Autopilot`]) drives the simulated vehicle
//! through the same sensors a mapping drive records, instead of the scripted driver.
//!
//! The physics, slip, encoders, lidar (every beam cast from the pose at its own instant), noise
//! and rates are those of the mapping drive ([`crate::run`]); both run on one shared core. At
//! each 1 ms physics tick the pilot is given, in order of arrival (a recorder's log time):
//!
//! - `/vehicle/joint_states` at 50 Hz (stamp t, frame `base_link`, joints `rear_wheel_joint`
//!   and `steering_joint`), the instant it is read;
//! - `/lidar/motor` at each sync pulse, 40 Hz (stamp of the pulse, frame `lidar_mount`), at the
//!   first tick at or after the pulse;
//! - `/lidar/scan` at 40 Hz (stamp of the first beam, frame `laser`), at the first tick after its
//!   last beam, 12.5 ms after its sync pulse;
//!
//! and `/tf_static`'s lidar mount once before anything else. Every 20 ms, after the messages of
//! that tick, [`Autopilot::control`] returns the speed and steering set-points for the next
//! 20 ms; they go through the vehicle's PI loops and its speed, acceleration, steering and
//! steering-rate limits, as the human driver's commands do (speed is clamped to
//! [0, max speed]: no reverse). Control starts at t = 0 with the vehicle at rest.
//!
//! After [`Control::Stop`] or [`Control::Done`] (or a non-finite command, which stops the run
//! with a reason saying so) the vehicle brakes at its acceleration limit with the steering held,
//! the pilot keeps receiving messages but is no longer asked for control, and the run ends
//! 1 s after the wheels stop. A run that reaches `max_sim_s` ends at once as
//! [`EndReason::TimedOut`].
//!
//! Collisions: at 100 Hz the vehicle footprint is checked against every trunk, post, reflector
//! and placed obstacle ([`crate::obstacles`]); a collision is an event where the footprint
//! starts overlapping one of them (a trunk scraped along for a second is one collision). The vehicle
//! is not stopped by a collision: the pilot is expected to notice.
//!
//! Recording (when [`ClosedLoopOptions::record`] is set): the mapping drive's topics with the
//! same messages (`/tf_static`, `/tf`, `/ground_truth/odom`, `/vehicle/joint_states`,
//! `/lidar/motor`, `/lidar/scan`), the world and truth attachments, plus
//! - `/estimate/pose` (`nav_msgs/Odometry`, frame `map` = the block map's frame, child
//!   `base_link`): each new [`Autopilot::estimate`] (a stamp other than the last one written)
//!   after a scan, logged at the tick it was read, its 3 × 3 (x, y, yaw) covariance in the
//!   (x, y, rotation about z) entries of the 6 × 6 matrix;
//! - `/cmd/drive` (`sensor_msgs/JointState`, frame `base_link`): every control tick's speed
//!   (m/s) and steering angle (rad) set-points as the positions of joints `cmd_speed` and
//!   `cmd_steer`, as asked before the vehicle's limits; 0 m/s and the held steering angle for
//!   the tick that stops.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use orchard_core::Stamp;
use orchard_io::ros::{JointState, LaserScan, Odometry, TFMessage};
use orchard_io::{BagWriter, TopicId};
use orchard_world::World;
use serde::Serialize;

use crate::error::SimError;
use crate::lidar::MOTOR_RATE;
use crate::obstacles::{Obstacles, Struck};
use crate::record::{self, Topics, TOPIC_CMD_DRIVE, TOPIC_ESTIMATE_POSE};
use crate::run::{write_vehicle_metadata, write_world_attachments};
use crate::stepper::{Sensed, SimCore, ENCODER_PERIOD_NS, START_NS, TRUTH_PERIOD_NS};

/// Standstill after a stop before the run ends (s).
const END_STANDSTILL_S: f64 = 1.0;
/// Wheel speed below which the vehicle counts as stopped (m/s).
const STOPPED_SPEED_M_S: f64 = 0.02;
/// Default simulated-time budget (s).
pub const DEFAULT_MAX_SIM_S: f64 = 600.0;

/// What the stack under test tells the vehicle at each control tick.
#[derive(Debug, Clone, PartialEq)]
pub enum Control {
    /// Drive with these set-points for the next control period.
    Drive {
        /// Speed set-point (m/s); clamped to [0, the vehicle's limit].
        speed_m_s: f64,
        /// Road-wheel steering set-point α (rad, > 0 turns left); clamped to ±α_max.
        steer_rad: f64,
    },
    /// Stop now, for a reason (an obstacle, lost localisation); ends the run.
    Stop {
        /// Why.
        reason: String,
    },
    /// The task is complete; stop and end the run.
    Done,
}

/// A pose estimate of the stack under test in the frame it works in (the block map's frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EstimatedPose {
    /// Instant the estimate holds for.
    pub stamp: Stamp,
    /// Position (m).
    pub x: f64,
    /// See `x`.
    pub y: f64,
    /// Heading (rad).
    pub yaw: f64,
    /// Covariance of (x, y, yaw), row-major 3 × 3 (m², m·rad, rad²).
    pub covariance: [f64; 9],
}

/// The stack under test. Messages arrive in time order (module doc), exactly the messages
/// (types, stamps, frame ids, joint names) the mapping drive records on
/// `/vehicle/joint_states` (50 Hz), `/lidar/motor` (each sync pulse) and `/lidar/scan`
/// (40 Hz); `/tf_static`'s lidar mount is given once before the first message.
pub trait Autopilot {
    /// `/tf_static`: base_link → lidar_mount, once, first.
    fn on_static_tf(&mut self, msg: &TFMessage);
    /// `/vehicle/joint_states`: drive-wheel and steering encoders.
    fn on_joint_states(&mut self, msg: &JointState);
    /// `/lidar/motor`: the motor encoder at a sync pulse.
    fn on_motor(&mut self, msg: &JointState);
    /// `/lidar/scan`: one complete scan line.
    fn on_scan(&mut self, msg: &LaserScan);
    /// Called at 50 Hz after the messages up to `stamp`.
    fn control(&mut self, stamp: Stamp) -> Control;
    /// The latest pose estimate, for the record, in the frame the autopilot works in (the block
    /// map's frame).
    fn estimate(&self) -> Option<EstimatedPose>;
}

/// Options of a closed-loop run.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopOptions {
    /// Start pose of the rear axle: x, y (m) and heading (rad), world frame.
    pub start_xy_yaw: [f64; 3],
    /// Simulated-time budget (s); the run ends as [`EndReason::TimedOut`] when it is spent.
    pub max_sim_s: f64,
    /// Record a bag here (module doc for its topics).
    pub record: Option<PathBuf>,
    /// Seed of the run's draws (slip, encoder noise, lidar noise); the world's own seed built
    /// the scene.
    pub seed: u64,
}

impl ClosedLoopOptions {
    /// Options starting at `start_xy_yaw` with the world's seed, the default time budget and no
    /// recording.
    pub fn new(world: &World, start_xy_yaw: [f64; 3]) -> Self {
        ClosedLoopOptions {
            start_xy_yaw,
            max_sim_s: DEFAULT_MAX_SIM_S,
            record: None,
            seed: world.config.seed,
        }
    }
}

/// How a closed-loop run ended.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum EndReason {
    /// The pilot said [`Control::Done`].
    Done,
    /// The pilot said [`Control::Stop`] (or sent a non-finite command).
    Stopped {
        /// The pilot's reason.
        reason: String,
    },
    /// The time budget ran out first.
    TimedOut,
}

/// The true vehicle state at one instant (world frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TruthSample {
    /// Instant.
    pub stamp: Stamp,
    /// Rear-axle position (m).
    pub x: f64,
    /// See `x`.
    pub y: f64,
    /// Heading (rad).
    pub yaw: f64,
    /// Ground speed along the heading (m/s).
    pub speed: f64,
    /// Road-wheel steering angle (rad).
    pub steer: f64,
}

/// One control tick's set-points, as the pilot asked them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CommandSample {
    /// Control instant.
    pub stamp: Stamp,
    /// Speed set-point (m/s).
    pub speed_m_s: f64,
    /// Steering set-point (rad).
    pub steer_rad: f64,
}

/// The footprint starting to overlap something.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CollisionEvent {
    /// Instant (100 Hz resolution).
    pub stamp: Stamp,
    /// What was touched.
    pub struck: Struck,
    /// Rear-axle position then (m, world frame).
    pub x: f64,
    /// See `x`.
    pub y: f64,
}

/// What a closed-loop run produced.
#[derive(Debug, Clone, Serialize)]
pub struct ClosedLoopReport {
    /// World name.
    pub world: String,
    /// Seed of the run.
    pub seed: u64,
    /// Simulated duration (s).
    pub sim_seconds: f64,
    /// Wall-clock time of the run (s), the pilot's share included.
    pub wall_seconds: f64,
    /// Wall-clock time spent inside the pilot's methods (s).
    pub autopilot_wall_seconds: f64,
    /// How it ended.
    pub end: EndReason,
    /// Collision events (the footprint starting to overlap a trunk, post, reflector or placed
    /// obstacle).
    pub collisions: usize,
    /// The events, in time order.
    pub collision_events: Vec<CollisionEvent>,
    /// Smallest clearance between the footprint and any trunk, post, reflector or placed
    /// obstacle (m, sampled at 100 Hz; negative inside a trunk, post or person).
    pub min_clearance_m: f64,
    /// Horizontal distance driven (m).
    pub distance_m: f64,
    /// Scan lines delivered.
    pub scans: u64,
    /// Ground truth at 100 Hz.
    pub truth: Vec<TruthSample>,
    /// What [`Autopilot::estimate`] returned after each scan (when `Some`).
    pub estimates: Vec<EstimatedPose>,
    /// Every control tick's set-points.
    pub commands: Vec<CommandSample>,
    /// The bag written, when recording.
    pub bag: Option<PathBuf>,
    /// Messages written to the bag (0 without one).
    pub messages: u64,
}

/// The bag of a recorded run and its topics.
struct Recorder {
    bag: BagWriter,
    topics: Topics,
    estimate: TopicId,
    cmd: TopicId,
    last_estimate: Option<Stamp>,
}

impl Recorder {
    fn create(path: &Path, world: &World, opts: &ClosedLoopOptions) -> Result<Self, SimError> {
        let mut bag = BagWriter::create(path)?;
        let topics = Topics::register(&mut bag)?;
        let estimate = bag.add_topic::<Odometry>(TOPIC_ESTIMATE_POSE)?;
        let cmd = bag.add_topic::<JointState>(TOPIC_CMD_DRIVE)?;
        write_world_attachments(&mut bag, world)?;
        let [x, y, yaw] = opts.start_xy_yaw;
        let mut meta = BTreeMap::new();
        meta.insert("world".to_string(), world.config.name.clone());
        meta.insert("seed".to_string(), opts.seed.to_string());
        meta.insert("route".to_string(), "closed_loop".to_string());
        meta.insert(
            "start_xy_yaw".to_string(),
            format!("{x:.3},{y:.3},{yaw:.6}"),
        );
        meta.insert("max_sim_s".to_string(), opts.max_sim_s.to_string());
        meta.insert(
            "software".to_string(),
            format!("orchard-sim {}", env!("CARGO_PKG_VERSION")),
        );
        bag.metadata("orchard", &meta)?;
        write_vehicle_metadata(&mut bag, world)?;
        Ok(Recorder {
            bag,
            topics,
            estimate,
            cmd,
            last_estimate: None,
        })
    }
}

/// Wall-clock seconds `f` takes.
fn timed(f: impl FnOnce()) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64()
}

fn check_options(opts: &ClosedLoopOptions) -> Result<(), SimError> {
    if !opts.start_xy_yaw.iter().all(|v| v.is_finite()) {
        return Err(SimError::InvalidOption {
            name: "start_xy_yaw",
            expected: "finite numbers",
            got: format!("{:?}", opts.start_xy_yaw),
        });
    }
    if !(opts.max_sim_s.is_finite() && opts.max_sim_s > 0.0) {
        return Err(SimError::InvalidOption {
            name: "max_sim_s",
            expected: "a finite number of seconds > 0",
            got: opts.max_sim_s.to_string(),
        });
    }
    Ok(())
}

/// Runs `pilot` in closed loop on `world` from `opts.start_xy_yaw` until it is done, stops or
/// the time budget runs out; `progress(fraction)` is called now and then with the fraction of
/// the time budget used.
pub fn run_closed_loop(
    world: &World,
    opts: &ClosedLoopOptions,
    pilot: &mut dyn Autopilot,
    progress: &mut dyn FnMut(f64),
) -> Result<ClosedLoopReport, SimError> {
    check_options(opts)?;
    let wall = Instant::now();
    let [x0, y0, yaw0] = opts.start_xy_yaw;
    let mut core = SimCore::new(world, x0, y0, yaw0, opts.seed);
    let obstacles = Obstacles::new(world);
    let mut rec = match &opts.record {
        Some(path) => Some(Recorder::create(path, world, opts)?),
        None => None,
    };
    let mut pilot_wall = 0.0;

    let mount_msg = record::static_tf_msg(Stamp(START_NS), &core.lidar.mount);
    pilot_wall += timed(|| pilot.on_static_tf(&mount_msg));
    if let Some(r) = rec.as_mut() {
        r.bag
            .write(r.topics.tf_static, Stamp(START_NS), &mount_msg)?;
    }

    let max_ns = (opts.max_sim_s * 1e9).round() as u64;
    let standstill_ns = (END_STANDSTILL_S * 1e9) as u64;
    let mut truth = Vec::new();
    let mut estimates = Vec::new();
    let mut commands = Vec::new();
    let mut events = Vec::new();
    let mut touching_before: Vec<Struck> = Vec::new();
    let mut touching = Vec::new();
    let mut min_clearance = f64::INFINITY;
    let mut set_point = (0.0, core.vehicle.state.steer);
    let mut ending: Option<EndReason> = None;
    let mut stopped_at: Option<u64> = None;
    let mut last_progress = 0.0;
    let end = loop {
        let t_ns = core.t_ns;
        let mut deliver = |ev: Sensed| -> Result<(), SimError> {
            match ev {
                Sensed::Truth(t, s) => {
                    truth.push(TruthSample {
                        stamp: t,
                        x: s.x,
                        y: s.y,
                        yaw: s.yaw,
                        speed: s.ground_speed,
                        steer: s.steer,
                    });
                    if let Some(r) = rec.as_mut() {
                        r.topics.write_truth(&mut r.bag, t, &s)?;
                    }
                }
                Sensed::Encoders(t, e) => {
                    let msg = record::encoders_msg(t, &e);
                    pilot_wall += timed(|| pilot.on_joint_states(&msg));
                    if let Some(r) = rec.as_mut() {
                        r.bag.write(r.topics.joints, t, &msg)?;
                    }
                }
                // The closed loop runs no camera (`core.camera` stays `None`).
                Sensed::Frame(..) => {}
                Sensed::SyncPulse { sync, reading } => {
                    let msg = record::motor_msg(sync, reading, MOTOR_RATE);
                    pilot_wall += timed(|| pilot.on_motor(&msg));
                    if let Some(r) = rec.as_mut() {
                        r.bag.write(r.topics.motor, sync, &msg)?;
                        r.topics.write_laser_tf(&mut r.bag, sync, sync, reading)?;
                    }
                }
                Sensed::Scan {
                    log, sync, line, ..
                } => {
                    let msg = record::scan_msg(sync, line);
                    let mut est = None;
                    pilot_wall += timed(|| {
                        pilot.on_scan(&msg);
                        est = pilot.estimate();
                    });
                    if let Some(r) = rec.as_mut() {
                        r.bag.write(r.topics.scan, log, &msg)?;
                    }
                    if let Some(e) = est {
                        estimates.push(e);
                        if let Some(r) = rec.as_mut().filter(|r| r.last_estimate != Some(e.stamp)) {
                            r.last_estimate = Some(e.stamp);
                            r.bag.write(
                                r.estimate,
                                log,
                                &record::estimate_msg(e.stamp, e.x, e.y, e.yaw, &e.covariance),
                            )?;
                        }
                    }
                }
            }
            Ok(())
        };
        core.sense(&mut deliver)?;

        if t_ns.is_multiple_of(TRUTH_PERIOD_NS) {
            touching.clear();
            min_clearance =
                min_clearance.min(obstacles.check(&core.vehicle.footprint(), &mut touching));
            touching.sort_unstable();
            touching.dedup();
            let s = &core.vehicle.state;
            for what in touching
                .iter()
                .filter(|w| touching_before.binary_search(w).is_err())
            {
                events.push(CollisionEvent {
                    stamp: core.stamp(),
                    struck: *what,
                    x: s.x,
                    y: s.y,
                });
            }
            std::mem::swap(&mut touching, &mut touching_before);
        }
        if let Some(t_stop) = stopped_at {
            if t_ns >= t_stop + standstill_ns {
                break ending.take().unwrap_or(EndReason::Done);
            }
        }
        if t_ns >= max_ns {
            break EndReason::TimedOut;
        }
        if ending.is_none() && t_ns.is_multiple_of(ENCODER_PERIOD_NS) {
            let stamp = core.stamp();
            let mut control = Control::Done;
            pilot_wall += timed(|| control = pilot.control(stamp));
            let held = core.vehicle.state.steer;
            set_point = match control {
                Control::Drive {
                    speed_m_s,
                    steer_rad,
                } if speed_m_s.is_finite() && steer_rad.is_finite() => (speed_m_s, steer_rad),
                Control::Drive {
                    speed_m_s,
                    steer_rad,
                } => {
                    let reason = format!("invalid command from the autopilot: speed {speed_m_s} m/s, steer {steer_rad} rad");
                    ending = Some(EndReason::Stopped { reason });
                    (0.0, held)
                }
                Control::Stop { reason } => {
                    ending = Some(EndReason::Stopped { reason });
                    (0.0, held)
                }
                Control::Done => {
                    ending = Some(EndReason::Done);
                    (0.0, held)
                }
            };
            commands.push(CommandSample {
                stamp,
                speed_m_s: set_point.0,
                steer_rad: set_point.1,
            });
            if let Some(r) = rec.as_mut() {
                r.bag.write(
                    r.cmd,
                    stamp,
                    &record::command_msg(stamp, set_point.0, set_point.1),
                )?;
            }
        }
        core.step(set_point.0, set_point.1);
        if ending.is_some()
            && stopped_at.is_none()
            && core.vehicle.state.wheel_speed < STOPPED_SPEED_M_S
        {
            stopped_at = Some(core.t_ns);
        }
        let frac = core.t_ns as f64 / max_ns as f64;
        if frac - last_progress > 0.01 {
            last_progress = frac;
            progress(frac);
        }
    };
    progress(1.0);
    let (bag, messages) = match rec {
        Some(r) => {
            let summary = r.bag.finish()?;
            (Some(summary.path.clone()), summary.messages)
        }
        None => (None, 0),
    };
    Ok(ClosedLoopReport {
        world: world.config.name.clone(),
        seed: opts.seed,
        sim_seconds: core.t_ns as f64 * 1e-9,
        wall_seconds: wall.elapsed().as_secs_f64(),
        autopilot_wall_seconds: pilot_wall,
        end,
        collisions: events.len(),
        collision_events: events,
        min_clearance_m: min_clearance,
        distance_m: core.vehicle.state.odometer,
        scans: core.scan_index,
        truth,
        estimates,
        commands,
        bag,
        messages,
    })
}

#[cfg(test)]
mod tests;
