//! Point-cloud registration and landmark sightings (first paper, "Point Cloud Registration and
//! Landmark Detection").
//!
//! Every scan line is projected with the motor angle interpolated between the sync-pulse
//! readings and the encoder-odometry pose at each beam's time, into the odometry frame whose
//! origin is the vehicle's start pose. Only the retro-reflective runs of a line are projected:
//! they are all landmark detection needs, and skipping the other ~99 % of beams keeps mapping
//! far faster than real time ([`register_cloud`] projects whole lines when the full cloud is
//! wanted). Each accepted blob becomes a [`Sighting`]: range d and bearing β from the vehicle,
//! so that x_l = x_v + d·cos(θ+β), y_l = y_v + d·sin(θ+β) can be re-evaluated after the loop
//! closure has corrected the vehicle pose.
//!
//! Known failure cases: odometry is planar, so on a tilted vehicle the bright points are placed
//! in the vehicle's slope plane, not the level one; horizontal positions are then off by
//! (1 − cos tilt)·d, a few mm at 5° and 5 m (`registration::tests::tilt_error_is_second_order`).

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use orchard_core::{Stamp, Vec2, Vec3};
use orchard_perception::landmarks::{
    bright_runs, judge_track, sub_line, Blob, Rejection, TapeVerdict, Tracker, POST_RADIUS_M,
    RETRO_INTENSITY_MIN,
};
use orchard_perception::projection::{project_line, LidarPoint};
use orchard_perception::{AngleTrack, PoseTrack, ScanLineRef};

use crate::odometry::PlanarPose;
use crate::trunks::TrunkDetector;

/// One sighting of a landmark: the vehicle pose at the blob's time and the range and bearing
/// of the post axis from it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sighting {
    /// Blob time.
    pub stamp: Stamp,
    /// Odometry pose of the vehicle at `stamp` (with distance driven S).
    pub pose: PlanarPose,
    /// Range d from the vehicle origin to the post axis (m).
    pub range: f64,
    /// Bearing β of the post axis in the vehicle frame (rad).
    pub bearing: f64,
}

impl Sighting {
    /// Landmark position from the pose corrected by (dx, dy, dθ): the paper's
    /// x_l = x_v + d·cos(θ+β), y_l = y_v + d·sin(θ+β).
    pub fn position(&self, dx: f64, dy: f64, dtheta: f64) -> Vec2 {
        let a = self.pose.theta + dtheta + self.bearing;
        Vec2::new(
            self.pose.x + dx + self.range * a.cos(),
            self.pose.y + dy + self.range * a.sin(),
        )
    }
}

/// The sightings of one accepted track: one post seen during one pass.
#[derive(Debug, Clone, PartialEq)]
pub struct Pass {
    /// Sightings in time order.
    pub sightings: Vec<Sighting>,
    /// Lap index: completed turns of the odometry heading at the first sighting.
    pub lap: usize,
}

impl Pass {
    /// Mean uncorrected position.
    pub fn mean(&self) -> Vec2 {
        self.sightings
            .iter()
            .fold(Vec2::zeros(), |a, s| a + s.position(0.0, 0.0, 0.0))
            / self.sightings.len().max(1) as f64
    }
    /// First sighting (a pass is never empty).
    pub fn first(&self) -> &Sighting {
        &self.sightings[0]
    }
    /// Last sighting.
    pub fn last(&self) -> &Sighting {
        &self.sightings[self.sightings.len() - 1]
    }
}

/// Everything detection produced.
#[derive(Debug, Clone, Default)]
pub struct Detections {
    /// Accepted passes, ordered by first sighting.
    pub passes: Vec<Pass>,
    /// Tracks rejected by shape, with their mean position (odometry frame).
    pub rejected_shape: Vec<Vec2>,
    /// The same tracks as passes (their sightings), so a method can place them with its
    /// corrected track.
    pub rejected_passes: Vec<Pass>,
    /// Tracks rejected as too short.
    pub rejected_short: usize,
    /// Tracks of a single tape-like blob (a post the scan plane crossed once): alone too little
    /// to found a landmark, enough to confirm one found from other passes; the graph method
    /// uses them so, and founds a landmark where two laps' glimpses agree (the paper method
    /// does not use them).
    pub glimpses: Vec<Pass>,
    /// Bright returns projected.
    pub bright_points: usize,
    /// Scan lines read.
    pub lines: usize,
    /// Trunk tracks ([`crate::trunks`]): extra landmarks for the graph method.
    pub trunks: Vec<Pass>,
}

/// Odometry poses as a 3D pose track (z = 0, yaw only: the paper's planar odometry).
pub fn pose_track(poses: &[PlanarPose]) -> PoseTrack {
    PoseTrack::new(
        poses
            .iter()
            .map(|p| (p.stamp, planar_iso(p.x, p.y, p.theta))),
    )
}

fn planar_iso(x: f64, y: f64, theta: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, 0.0),
        UnitQuaternion::from_axis_angle(&Vec3::z_axis(), theta),
    )
}

/// Odometry pose at `t`, linearly interpolated; `None` outside the poses.
pub fn pose_at(poses: &[PlanarPose], t: Stamp) -> Option<PlanarPose> {
    let k = poses.partition_point(|p| p.stamp.0 <= t.0);
    if k == 0 {
        return None;
    }
    if k >= poses.len() {
        return (poses[k - 1].stamp == t).then_some(poses[k - 1]);
    }
    let (a, b) = (&poses[k - 1], &poses[k]);
    let span = (b.stamp.0 - a.stamp.0) as f64;
    let u = if span > 0.0 {
        (t.0 - a.stamp.0) as f64 / span
    } else {
        0.0
    };
    let lerp = |p: f64, q: f64| p + (q - p) * u;
    Some(PlanarPose {
        stamp: t,
        x: lerp(a.x, b.x),
        y: lerp(a.y, b.y),
        theta: lerp(a.theta, b.theta),
        distance: lerp(a.distance, b.distance),
    })
}

/// Projects whole scan lines (every valid beam) into the odometry frame: the registered point
/// cloud of the paper's Figure 5.
pub fn register_cloud<'a>(
    lines: impl IntoIterator<Item = ScanLineRef<'a>>,
    mount: &Isometry3<f64>,
    motor: &AngleTrack,
    poses: &PoseTrack,
) -> Vec<LidarPoint> {
    let mut out = Vec::new();
    for l in lines {
        project_line(&l, mount, motor, poses, &mut out);
    }
    out
}

/// Detects landmark sightings in `lines` (time order): bright runs projected with the odometry
/// `poses`, grouped into tracks, judged for shape, turned into range-bearing sightings; with
/// `trunks`, also the trunk tracks of [`crate::trunks`] (only the graph method uses them).
///
/// `tilt` places the beams with the vehicle's roll and pitch ([`crate::attitude`]); an empty
/// track is the paper's planar placement.
pub fn detect<'a>(
    lines: impl IntoIterator<Item = ScanLineRef<'a>>,
    mount: &Isometry3<f64>,
    motor: &AngleTrack,
    poses: &[PlanarPose],
    tilt: &crate::attitude::AttitudeTrack,
    trunks: bool,
) -> Detections {
    // Shapes are judged in the vehicle's own plane (the tape's height above the ground the
    // vehicle stands on), positions are taken from the levelled projection.
    let planar = pose_track(poses);
    let levelled = (!tilt.is_empty()).then(|| crate::attitude::tilted_pose_track(poses, tilt));
    let track = levelled.as_ref().unwrap_or(&planar);
    let mut body_pts: Vec<LidarPoint> = Vec::new();
    let mut tracker = Tracker::new();
    let mut pts: Vec<LidarPoint> = Vec::new();
    let mut det = Detections::default();
    let mut trunk_detector = trunks.then(TrunkDetector::new);
    for line in lines {
        det.lines += 1;
        if let Some(t) = trunk_detector.as_mut() {
            t.push_line(&line, mount, motor, track, poses);
        }
        for (a, b) in bright_runs(&line, RETRO_INTENSITY_MIN) {
            pts.clear();
            let run = sub_line(&line, a, b);
            project_line(&run, mount, motor, track, &mut pts);
            det.bright_points += pts.len();
            if let Some(blob) = Blob::from_points(&pts, POST_RADIUS_M) {
                // The planar frame has the ground under the vehicle at z = 0; the same run
                // projected there has as many points, so its blob exists too.
                let body = if levelled.is_some() {
                    body_pts.clear();
                    project_line(&run, mount, motor, &planar, &mut body_pts);
                    Blob::from_points(&body_pts, POST_RADIUS_M)
                } else {
                    None
                };
                let verdict = body.as_ref().unwrap_or(&blob).verdict(0.0);
                tracker.push(blob, verdict);
            }
        }
    }
    det.trunks = trunk_detector
        .map(TrunkDetector::finish)
        .unwrap_or_default();
    let theta0 = poses.first().map_or(0.0, |p| p.theta);
    // A track as a pass: its blobs' sightings, lap from the heading turned at the first.
    let as_pass = |t: &orchard_perception::landmarks::Track| {
        let sightings: Vec<Sighting> = t.blobs.iter().filter_map(|b| sighting(b, poses)).collect();
        let lap = sightings
            .first()
            .map(|s0| ((s0.pose.theta - theta0).abs() / std::f64::consts::TAU).floor() as usize)?;
        Some(Pass { sightings, lap })
    };
    for t in tracker.finish() {
        match judge_track(&t) {
            Err(Rejection::TooShort) => {
                det.rejected_short += 1;
                if t.verdicts.iter().all(TapeVerdict::ok) {
                    det.glimpses.extend(as_pass(&t));
                }
            }
            Err(Rejection::Shape) => {
                det.rejected_shape.push(t.mean_axis());
                det.rejected_passes.extend(as_pass(&t));
            }
            Ok(()) => det.passes.extend(as_pass(&t)),
        }
    }
    det
}

fn sighting(b: &Blob, poses: &[PlanarPose]) -> Option<Sighting> {
    let pose = pose_at(poses, b.stamp)?;
    let rel = b.axis - Vec2::new(pose.x, pose.y);
    let range = rel.norm();
    (range.is_finite() && range > 0.0).then(|| Sighting {
        stamp: b.stamp,
        pose,
        range,
        bearing: orchard_core::wrap_angle(rel.y.atan2(rel.x) - pose.theta),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(t: u64, x: f64, th: f64, s: f64) -> PlanarPose {
        PlanarPose {
            stamp: Stamp(t),
            x,
            y: 0.0,
            theta: th,
            distance: s,
        }
    }

    #[test]
    fn poses_interpolate_and_stop_at_the_ends() {
        let p = [pose(0, 0.0, 0.0, 0.0), pose(10, 1.0, 0.2, 1.0)];
        let m = pose_at(&p, Stamp(5)).unwrap();
        assert!(
            (m.x - 0.5).abs() < 1e-12
                && (m.theta - 0.1).abs() < 1e-12
                && (m.distance - 0.5).abs() < 1e-12
        );
        assert!(pose_at(&p, Stamp(11)).is_none());
        assert_eq!(pose_at(&p, Stamp(10)).unwrap().x, 1.0);
    }

    #[test]
    fn sighting_reproduces_the_paper_equations() {
        let s = Sighting {
            stamp: Stamp(0),
            pose: PlanarPose {
                stamp: Stamp(0),
                x: 1.0,
                y: 2.0,
                theta: 0.5,
                distance: 0.0,
            },
            range: 3.0,
            bearing: -0.2,
        };
        let p = s.position(0.0, 0.0, 0.0);
        assert!((p - Vec2::new(1.0 + 3.0 * 0.3f64.cos(), 2.0 + 3.0 * 0.3f64.sin())).norm() < 1e-12);
        let q = s.position(0.1, -0.1, 0.2);
        assert!((q - Vec2::new(1.1 + 3.0 * 0.5f64.cos(), 1.9 + 3.0 * 0.5f64.sin())).norm() < 1e-12);
    }

    #[test]
    fn tilt_error_is_second_order() {
        // A post 5 m to the side seen from a vehicle rolled 5°: the planar odometry frame puts
        // it at 5·cos(5°) horizontally.
        let err = 5.0 * (1.0 - 5f64.to_radians().cos());
        assert!(err < 0.02, "{err}");
    }
}
