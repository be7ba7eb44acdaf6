//! Projection of the rotating lidar's scan lines into 3D (first paper, "Vehicle, Sensors, and
//! Landmarks" and "Point Cloud Registration and Landmark Detection").
//!
//! Beam i of a line stamped t₀ was fired at tᵢ = t₀ + i·Δt in direction (cos aᵢ, sin aᵢ, 0) of
//! the laser frame, aᵢ = a_min + i·δa. The laser frame is the motor mount rotated by φ(tᵢ) about
//! its x axis, where φ is interpolated linearly between the motor-encoder readings taken at the
//! sync pulses (the paper's method). The point in the fixed frame is
//! p = T_fixed←base(tᵢ) · T_base←mount · R_x(φ(tᵢ)) · rᵢ·(cos aᵢ, sin aᵢ, 0).
//!
//! Known failure cases: a beam before the first or after the last pose or motor reading is
//! dropped rather than extrapolated (`projection::tests::beams_outside_tracks_are_dropped`).

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion};
use orchard_core::{Stamp, Vec3};

/// A projected lidar return.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LidarPoint {
    /// Position in the fixed frame (m).
    pub p: Vec3,
    /// Sensor origin at the beam's time, fixed frame (m).
    pub origin: Vec3,
    /// Range (m).
    pub range: f64,
    /// Intensity (device units).
    pub intensity: f32,
    /// Beam time.
    pub stamp: Stamp,
    /// Beam index in its line.
    pub beam: u32,
}

/// One scan line, borrowed from a `LaserScan`.
#[derive(Debug, Clone, Copy)]
pub struct ScanLineRef<'a> {
    /// Time of the first beam.
    pub stamp: Stamp,
    /// Angle of the first beam (rad).
    pub angle_min: f64,
    /// Angle step (rad).
    pub angle_increment: f64,
    /// Time between beams (s).
    pub time_increment: f64,
    /// Minimum valid range (m).
    pub range_min: f64,
    /// Maximum valid range (m).
    pub range_max: f64,
    /// Ranges (m).
    pub ranges: &'a [f32],
    /// Intensities (may be empty).
    pub intensities: &'a [f32],
}

/// Time series of a scalar angle (the motor encoder), linearly interpolated.
#[derive(Debug, Clone, Default)]
pub struct AngleTrack {
    t: Vec<u64>,
    a: Vec<f64>,
}

impl AngleTrack {
    /// From (stamp, cumulative angle) readings in time order.
    pub fn new(readings: impl IntoIterator<Item = (Stamp, f64)>) -> Self {
        let mut s = AngleTrack::default();
        for (t, a) in readings {
            if s.t.last().is_some_and(|&l| t.0 <= l) {
                continue;
            }
            s.t.push(t.0);
            s.a.push(a);
        }
        s
    }
    /// Interpolated angle at `t`, `None` outside the readings.
    pub fn at(&self, t: Stamp) -> Option<f64> {
        let k = self.t.partition_point(|&x| x <= t.0);
        if k == 0 || k >= self.t.len() {
            return (k >= 1 && self.t.get(k - 1) == Some(&t.0)).then(|| self.a[k - 1]);
        }
        let (t0, t1) = (self.t[k - 1] as f64, self.t[k] as f64);
        let u = (t.0 as f64 - t0) / (t1 - t0);
        Some(self.a[k - 1] + (self.a[k] - self.a[k - 1]) * u)
    }
}

/// Time series of poses of `base_link` in a fixed frame, interpolated (lerp + slerp).
#[derive(Debug, Clone, Default)]
pub struct PoseTrack {
    t: Vec<u64>,
    pose: Vec<Isometry3<f64>>,
}

impl PoseTrack {
    /// From (stamp, pose) samples in time order; repeated or earlier stamps are skipped.
    pub fn new(samples: impl IntoIterator<Item = (Stamp, Isometry3<f64>)>) -> Self {
        let mut s = PoseTrack::default();
        for (t, p) in samples {
            if s.t.last().is_some_and(|&l| t.0 <= l) {
                continue;
            }
            s.t.push(t.0);
            s.pose.push(p);
        }
        s
    }
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }
    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }
    /// Interpolated pose at `t`, `None` outside the samples.
    pub fn at(&self, t: Stamp) -> Option<Isometry3<f64>> {
        let k = self.t.partition_point(|&x| x <= t.0);
        if k == 0 || k >= self.t.len() {
            return (k >= 1 && self.t.get(k - 1) == Some(&t.0)).then(|| self.pose[k - 1]);
        }
        let (t0, t1) = (self.t[k - 1] as f64, self.t[k] as f64);
        let u = (t.0 as f64 - t0) / (t1 - t0);
        let (a, b) = (&self.pose[k - 1], &self.pose[k]);
        let tr = a.translation.vector.lerp(&b.translation.vector, u);
        let rot = a
            .rotation
            .try_slerp(&b.rotation, u, 1e-12)
            .unwrap_or(a.rotation);
        Some(Isometry3::from_parts(Translation3::from(tr), rot))
    }
}

/// Projects every valid return of `line` into the fixed frame of `poses`; `mount` is
/// base_link → motor mount, `motor` the motor angle track. Invalid ranges (NaN, ±∞, outside
/// [range_min, range_max]) and beams outside the tracks are skipped.
pub fn project_line(
    line: &ScanLineRef<'_>,
    mount: &Isometry3<f64>,
    motor: &AngleTrack,
    poses: &PoseTrack,
    out: &mut Vec<LidarPoint>,
) {
    for (i, &r) in line.ranges.iter().enumerate() {
        let r = r as f64;
        if !r.is_finite() || r < line.range_min || r > line.range_max {
            continue;
        }
        let t = Stamp(line.stamp.0 + (i as f64 * line.time_increment * 1e9).round() as u64);
        let (Some(phi), Some(body)) = (motor.at(t), poses.at(t)) else {
            continue;
        };
        let a = line.angle_min + i as f64 * line.angle_increment;
        let laser = Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_axis_angle(&Vec3::x_axis(), phi)),
        );
        let sensor = body * mount * laser;
        let p = sensor * nalgebra::Point3::new(r * a.cos(), r * a.sin(), 0.0);
        out.push(LidarPoint {
            p: p.coords,
            origin: sensor.translation.vector,
            range: r,
            intensity: line.intensities.get(i).copied().unwrap_or(0.0),
            stamp: t,
            beam: i as u32,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line<'a>(ranges: &'a [f32]) -> ScanLineRef<'a> {
        ScanLineRef {
            stamp: Stamp(1_000),
            angle_min: -std::f64::consts::FRAC_PI_2,
            angle_increment: std::f64::consts::FRAC_PI_2,
            time_increment: 1e-6,
            range_min: 0.1,
            range_max: 30.0,
            ranges,
            intensities: &[],
        }
    }

    #[test]
    fn horizontal_scan_from_identity_pose_lands_on_the_axes() {
        let motor = AngleTrack::new([(Stamp(0), 0.0), (Stamp(1_000_000), 0.0)]);
        let poses = PoseTrack::new([
            (Stamp(0), Isometry3::identity()),
            (Stamp(1_000_000), Isometry3::identity()),
        ]);
        let mut out = Vec::new();
        project_line(
            &line(&[2.0, 3.0, 4.0]),
            &Isometry3::identity(),
            &motor,
            &poses,
            &mut out,
        );
        assert_eq!(out.len(), 3);
        assert!((out[0].p - Vec3::new(0.0, -2.0, 0.0)).norm() < 1e-9);
        assert!((out[1].p - Vec3::new(3.0, 0.0, 0.0)).norm() < 1e-9);
        assert!((out[2].p - Vec3::new(0.0, 4.0, 0.0)).norm() < 1e-9);
    }

    #[test]
    fn motor_at_ninety_degrees_turns_the_left_beam_upwards() {
        let q = std::f64::consts::FRAC_PI_2;
        let motor = AngleTrack::new([(Stamp(0), q), (Stamp(1_000_000), q)]);
        let poses = PoseTrack::new([
            (Stamp(0), Isometry3::identity()),
            (Stamp(1_000_000), Isometry3::identity()),
        ]);
        let mut out = Vec::new();
        project_line(
            &line(&[f32::NAN, f32::INFINITY, 4.0]),
            &Isometry3::identity(),
            &motor,
            &poses,
            &mut out,
        );
        assert_eq!(out.len(), 1);
        assert!((out[0].p - Vec3::new(0.0, 0.0, 4.0)).norm() < 1e-9);
    }

    #[test]
    fn motor_angle_is_interpolated_between_sync_pulses() {
        let motor = AngleTrack::new([(Stamp(0), 0.0), (Stamp(100), 1.0)]);
        assert!((motor.at(Stamp(25)).unwrap() - 0.25).abs() < 1e-12);
    }

    #[test]
    fn beams_outside_tracks_are_dropped() {
        let motor = AngleTrack::new([(Stamp(0), 0.0), (Stamp(1_001), 0.0)]);
        let poses = PoseTrack::new([
            (Stamp(0), Isometry3::identity()),
            (Stamp(1_001), Isometry3::identity()),
        ]);
        let mut out = Vec::new();
        // Beams at 1000, 2000 and 3000 ns: only the first is covered by the tracks.
        project_line(
            &line(&[1.0, 1.0, 1.0]),
            &Isometry3::identity(),
            &motor,
            &poses,
            &mut out,
        );
        assert_eq!(out.len(), 1);
    }
}
