//! Sensor inputs of the autopilot: encoder increments for the first paper's odometry model
//! ("Encoder Odometry": Δs = Δφ·r, θ̇ = α·v/L with α the mean steering angle of the period),
//! a short dead-reckoning track in the vehicle's own odometry frame (the frame scan lines are
//! projected and motion-compensated in), and the lidar motor angle interpolated between the
//! sync-pulse readings (the paper's "Point Cloud Registration").
//!
//! Known failure cases: beyond the newest reading both tracks extrapolate linearly, for at most
//! [`MAX_EXTRAPOLATION_NS`]; a later beam is dropped.

use std::collections::VecDeque;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use orchard_core::{Stamp, Vec2, Vec3};
use orchard_io::ros::{JointState, TFMessage};

/// Longest extrapolation of a track beyond its newest sample (ns): 0.1 s.
pub const MAX_EXTRAPOLATION_NS: u64 = 100_000_000;
/// Samples kept in each track (2.4 s at 50 Hz, 3 s at 40 Hz).
const TRACK_LEN: usize = 120;

/// Stamp of a message header, `None` when out of range.
pub fn header_stamp(h: &orchard_io::ros::Header) -> Option<Stamp> {
    h.stamp.to_stamp()
}

/// Position of `joint` in `msg`, or why not.
pub fn joint_position(msg: &JointState, joint: &str) -> Result<f64, String> {
    let k = msg
        .name
        .iter()
        .position(|n| n == joint)
        .ok_or_else(|| format!("no joint {joint:?} (joints: {:?})", msg.name))?;
    let v = *msg.position.get(k).ok_or_else(|| {
        format!(
            "joint {joint:?} has no position ({} positions for {} names)",
            msg.position.len(),
            msg.name.len()
        )
    })?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("joint {joint:?} position is not finite: {v}"))
    }
}

/// base_link → lidar_mount from a `/tf_static` message, if it holds a usable transform with
/// child frame `lidar_mount`.
pub fn lidar_mount(msg: &TFMessage) -> Option<Isometry3<f64>> {
    let t = msg
        .transforms
        .iter()
        .find(|t| t.child_frame_id == orchard_core::frames::LIDAR_MOUNT)?;
    let (tr, q) = (t.transform.translation, t.transform.rotation);
    if ![tr.x, tr.y, tr.z, q.x, q.y, q.z, q.w]
        .iter()
        .all(|v| v.is_finite())
    {
        return None;
    }
    let rot = UnitQuaternion::try_new(Quaternion::new(q.w, q.x, q.y, q.z), 1e-9)?;
    Some(Isometry3::from_parts(
        Translation3::new(tr.x, tr.y, tr.z),
        rot,
    ))
}

/// A planar pose at a time, in the odometry frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdomPose {
    /// Time (ns).
    pub t: u64,
    /// Position (m).
    pub p: Vec2,
    /// Heading, unwrapped (rad).
    pub theta: f64,
}

impl OdomPose {
    /// The pose as a planar-z 3D isometry.
    pub fn iso3(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(self.p.x, self.p.y, 0.0),
            UnitQuaternion::from_axis_angle(&Vec3::z_axis(), self.theta),
        )
    }

    /// `q` (odometry frame) in this pose's vehicle frame.
    pub fn local(&self, q: Vec2) -> Vec2 {
        let (s, c) = self.theta.sin_cos();
        let d = q - self.p;
        Vec2::new(c * d.x + s * d.y, -s * d.x + c * d.y)
    }
}

/// Linear interpolation (or extrapolation from the last two samples) in a time-ordered deque.
fn interpolate<T: Copy>(
    buf: &VecDeque<(u64, T)>,
    t: u64,
    lerp: impl Fn(&T, &T, f64) -> T,
) -> Option<T> {
    let n = buf.len();
    let (first, last) = (buf.front()?, buf.back()?);
    if t < first.0 {
        return None;
    }
    if t >= last.0 {
        if t == last.0 {
            return Some(last.1);
        }
        if n < 2 || t - last.0 > MAX_EXTRAPOLATION_NS {
            return None;
        }
        let prev = buf[n - 2];
        let u = (t - prev.0) as f64 / (last.0 - prev.0) as f64;
        return Some(lerp(&prev.1, &last.1, u));
    }
    let k = buf.partition_point(|s| s.0 <= t);
    let (a, b) = (buf[k - 1], buf[k]);
    let u = (t - a.0) as f64 / (b.0 - a.0) as f64;
    Some(lerp(&a.1, &b.1, u))
}

/// Dead reckoning from encoder increments, with a short history for per-beam poses.
#[derive(Debug, Clone, Default)]
pub struct OdomTrack {
    poses: VecDeque<(u64, (Vec2, f64))>,
    last_reading: Option<(u64, f64, f64)>,
}

/// One encoder increment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Increment {
    /// Distance driven by the drive wheel, Δs = Δφ·r (m).
    pub distance_m: f64,
    /// Mean steering angle α of the period (rad).
    pub steer_rad: f64,
    /// Period (s).
    pub dt_s: f64,
}

impl OdomTrack {
    /// Adds a reading (wheel angle, steering angle) at `t`; returns the increment since the last
    /// reading (`None` for the first) or why the reading was refused (time not increasing).
    pub fn push(
        &mut self,
        t: u64,
        wheel_rad: f64,
        steer_rad: f64,
        radius_m: f64,
        wheelbase_m: f64,
    ) -> Result<Option<Increment>, String> {
        let Some((t0, w0, a0)) = self.last_reading else {
            self.last_reading = Some((t, wheel_rad, steer_rad));
            self.poses.push_back((t, (Vec2::zeros(), 0.0)));
            return Ok(None);
        };
        if t <= t0 {
            return Err(format!(
                "encoder stamp {t} ns is not after the previous {t0} ns"
            ));
        }
        let ds = (wheel_rad - w0) * radius_m;
        let alpha = 0.5 * (a0 + steer_rad);
        let (p, th) = self.poses.back().map_or((Vec2::zeros(), 0.0), |s| s.1);
        let dth = alpha * ds / wheelbase_m;
        let mid = th + 0.5 * dth;
        let p1 = p + Vec2::new(mid.cos(), mid.sin()) * ds;
        self.poses.push_back((t, (p1, th + dth)));
        while self.poses.len() > TRACK_LEN {
            self.poses.pop_front();
        }
        self.last_reading = Some((t, wheel_rad, steer_rad));
        Ok(Some(Increment {
            distance_m: ds,
            steer_rad: alpha,
            dt_s: (t - t0) as f64 * 1e-9,
        }))
    }

    /// Keeps the newest reading as the new base but undoes its motion (a glitch).
    pub fn undo_last(&mut self) {
        if self.poses.len() >= 2 {
            if let Some((t, _)) = self.poses.pop_back() {
                let prev = self.poses.back().map_or((Vec2::zeros(), 0.0), |s| s.1);
                self.poses.push_back((t, prev));
            }
        }
    }

    /// The newest pose.
    pub fn latest(&self) -> Option<OdomPose> {
        self.poses
            .back()
            .map(|&(t, (p, theta))| OdomPose { t, p, theta })
    }

    /// Pose at `t`, interpolated or extrapolated for at most [`MAX_EXTRAPOLATION_NS`].
    pub fn at(&self, t: u64) -> Option<OdomPose> {
        interpolate(&self.poses, t, |a, b, u| {
            (a.0 + (b.0 - a.0) * u, a.1 + (b.1 - a.1) * u)
        })
        .map(|(p, theta)| OdomPose { t, p, theta })
    }
}

/// Lidar motor readings (cumulative angle) at the sync pulses.
#[derive(Debug, Clone, Default)]
pub struct MotorTrack {
    readings: VecDeque<(u64, f64)>,
}

impl MotorTrack {
    /// Adds a reading; refuses one not after the previous.
    pub fn push(&mut self, t: u64, angle_rad: f64) -> Result<(), String> {
        if let Some(&(t0, _)) = self.readings.back() {
            if t <= t0 {
                return Err(format!(
                    "motor stamp {t} ns is not after the previous {t0} ns"
                ));
            }
        }
        self.readings.push_back((t, angle_rad));
        while self.readings.len() > TRACK_LEN {
            self.readings.pop_front();
        }
        Ok(())
    }

    /// Angle at `t`: interpolated between readings, extrapolated at the last rate beyond them.
    pub fn at(&self, t: u64) -> Option<f64> {
        interpolate(&self.readings, t, |a, b, u| a + (b - a) * u)
    }
}
