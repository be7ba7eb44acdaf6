//! The simulation core shared by the scripted drive ([`crate::run`]) and the closed loop
//! ([`crate::closed_loop`]): vehicle physics at 1 kHz, the encoders at 50 Hz, ground truth at
//! 100 Hz, the rotating lidar, every beam cast from the pose at its own instant, and the
//! optional RGB-D camera.
//!
//! Each physics tick is [`SimCore::sense`] (what the sensors produce at this instant, in a
//! fixed order) followed by [`SimCore::step`] (advance the vehicle by 1 ms under a command).
//! The caller decides the command between the two; every random draw comes from one generator
//! in a fixed order, so the same seed and commands give the same run.

use std::collections::VecDeque;

use nalgebra::{Isometry3, Translation3};
use orchard_core::Stamp;
use orchard_world::World;
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

use crate::camera::{RgbdCamera, RgbdFrame};
use crate::encoders::{EncoderReading, Encoders};
use crate::error::SimError;
use crate::lidar::{RotatingLidar, ScanLine, BEAMS, BEAM_DT};
use crate::vehicle::{body_pose, Vehicle, VehicleParams, VehicleState};

/// Physics step (ns): 1 kHz.
pub(crate) const PHYSICS_DT_NS: u64 = 1_000_000;
/// Ground-truth period (ns): 100 Hz.
pub(crate) const TRUTH_PERIOD_NS: u64 = 10_000_000;
/// Encoder period (ns): 50 Hz.
pub(crate) const ENCODER_PERIOD_NS: u64 = 20_000_000;
/// Scan period (ns): 40 Hz.
pub(crate) const SCAN_PERIOD_NS: u64 = 25_000_000;
/// First sync pulse after the start (ns), so sensor instants do not all coincide.
pub(crate) const SCAN_PHASE_NS: u64 = 500_000;
/// First camera frame after the start (ns).
pub(crate) const CAMERA_PHASE_NS: u64 = 3_000_000;
/// Bag time of the simulation's t = 0 (ns): a fixed epoch keeps bags reproducible.
pub const START_NS: u64 = 1_700_000_000_000_000_000;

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
        let u = if tb > ta {
            ((t_ns - *ta as f64) / (*tb - *ta) as f64).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let tr = a.translation.vector.lerp(&b.translation.vector, u);
        let rot = a.rotation.nlerp(&b.rotation, u);
        Isometry3::from_parts(Translation3::from(tr), rot)
    }
}

/// What the sensors produce at one physics tick, in the order [`SimCore::sense`] reports it.
pub(crate) enum Sensed {
    /// Ground truth (100 Hz).
    Truth(Stamp, VehicleState),
    /// Drive and steering encoders (50 Hz).
    Encoders(Stamp, EncoderReading),
    /// An RGB-D frame, exposed at this tick (global shutter).
    Frame(Stamp, Box<RgbdFrame>),
    /// A lidar sync pulse has passed: the motor encoder read at `sync` (reported at the first
    /// tick at or after the pulse).
    SyncPulse {
        /// Instant of the pulse (the first beam of the line).
        sync: Stamp,
        /// Motor encoder reading (rad).
        reading: f64,
    },
    /// A scan line whose last beam is in the past.
    Scan {
        /// The tick at which the line is complete.
        log: Stamp,
        /// Instant of its sync pulse (its first beam).
        sync: Stamp,
        /// Motor encoder reading at the pulse (rad).
        reading: f64,
        /// The line.
        line: ScanLine,
    },
}

/// Vehicle, sensors and clock of one simulated run.
pub(crate) struct SimCore<'w> {
    world: &'w World,
    /// The vehicle.
    pub vehicle: Vehicle,
    /// The one generator of every draw outside the per-beam hashes.
    pub rng: Pcg64Mcg,
    /// The lidar.
    pub lidar: RotatingLidar,
    encoders: Encoders,
    scratch: orchard_world::CastScratch,
    history: History,
    /// Simulated time since the start (ns).
    pub t_ns: u64,
    next_scan: u64,
    next_pulse: u64,
    /// Scan lines cast so far.
    pub scan_index: u64,
    scan_span_ns: u64,
    /// The RGB-D camera, when the run records one.
    pub camera: Option<RgbdCamera>,
    /// Camera frames rendered so far.
    pub frame_index: u64,
}

impl<'w> SimCore<'w> {
    /// A vehicle at rest at (x, y, yaw) in the world frame; `seed` keys every draw.
    pub fn new(world: &'w World, x: f64, y: f64, yaw: f64, seed: u64) -> Self {
        let noise = &world.noise;
        let rng = Pcg64Mcg::seed_from_u64(seed ^ 0xD21E_5EED);
        let params = VehicleParams::new(&world.config.vehicle, noise);
        let vehicle = Vehicle::new(params, noise.clone(), x, y, yaw, world.scene.terrain());
        let lidar = RotatingLidar::new(&world.config.vehicle.lidar_mount, noise, seed);
        let mut history = History {
            poses: VecDeque::with_capacity(64),
        };
        history.poses.push_back((0, body_pose(&vehicle.state)));
        SimCore {
            world,
            vehicle,
            rng,
            lidar,
            encoders: Encoders::new(noise),
            scratch: world.scene.scratch(),
            history,
            t_ns: 0,
            next_scan: SCAN_PHASE_NS,
            next_pulse: SCAN_PHASE_NS,
            scan_index: 0,
            scan_span_ns: (BEAMS as f64 * BEAM_DT * 1e9).ceil() as u64,
            camera: None,
            frame_index: 0,
        }
    }

    /// Tick (ns) of camera frame `k`: frame instants at the camera's rate, on the 1 ms tick.
    fn frame_tick(&self, rate_hz: f64, k: u64) -> u64 {
        let t = CAMERA_PHASE_NS as f64 + k as f64 * 1e9 / rate_hz;
        (t / PHYSICS_DT_NS as f64).round() as u64 * PHYSICS_DT_NS
    }

    /// Bag stamp of the current tick.
    pub fn stamp(&self) -> Stamp {
        Stamp(START_NS + self.t_ns)
    }

    /// Reports what the sensors produce at the current tick to `sink`, in this order: ground
    /// truth, encoders, sync pulses passed, completed scan lines.
    pub fn sense(
        &mut self,
        sink: &mut dyn FnMut(Sensed) -> Result<(), SimError>,
    ) -> Result<(), SimError> {
        let t_ns = self.t_ns;
        let stamp = self.stamp();
        if t_ns.is_multiple_of(TRUTH_PERIOD_NS) {
            sink(Sensed::Truth(stamp, self.vehicle.state))?;
        }
        if t_ns.is_multiple_of(ENCODER_PERIOD_NS) {
            let s = &self.vehicle.state;
            let e = self
                .encoders
                .read(t_ns as f64 * 1e-9, s.wheel_angle, s.steer, &mut self.rng);
            sink(Sensed::Encoders(stamp, e))?;
        }
        if let Some(cam) = &self.camera {
            if self.frame_tick(cam.rate_hz, self.frame_index) <= t_ns {
                let body = body_pose(&self.vehicle.state);
                let frame = cam.render(self.frame_index, &body, &self.world.scene);
                sink(Sensed::Frame(stamp, Box::new(frame)))?;
                self.frame_index += 1;
            }
        }
        while self.next_pulse <= t_ns {
            let reading = self.lidar.motor.encoder(self.next_pulse as f64 * 1e-9);
            sink(Sensed::SyncPulse {
                sync: Stamp(START_NS + self.next_pulse),
                reading,
            })?;
            self.next_pulse += SCAN_PERIOD_NS;
        }
        while self.next_scan + self.scan_span_ns <= t_ns {
            let t0 = self.next_scan as f64 * 1e-9;
            let history = &self.history;
            let body_at = |t: f64| history.pose_at(t * 1e9);
            let line = self.lidar.scan(
                self.scan_index,
                t0,
                &body_at,
                &self.world.scene,
                &mut self.scratch,
            );
            let reading = self.lidar.motor.encoder(t0);
            sink(Sensed::Scan {
                log: stamp,
                sync: Stamp(START_NS + self.next_scan),
                reading,
                line,
            })?;
            self.scan_index += 1;
            self.next_scan += SCAN_PERIOD_NS;
        }
        Ok(())
    }

    /// Advances the vehicle by one physics step under a speed and steering set-point.
    pub fn step(&mut self, speed: f64, steer: f64) {
        let dt = PHYSICS_DT_NS as f64 * 1e-9;
        self.vehicle
            .step(dt, speed, steer, self.world.scene.terrain(), &mut self.rng);
        self.t_ns += PHYSICS_DT_NS;
        self.history
            .poses
            .push_back((self.t_ns, body_pose(&self.vehicle.state)));
        while self.history.poses.len() > 2
            && self.history.poses[1].0 + 2 * PHYSICS_DT_NS < self.next_scan
        {
            self.history.poses.pop_front();
        }
    }
}
