//! Bag → height-filtered occupancy grid (second paper, "Height filtering of the point cloud"):
//! every scan line of the rotating lidar projected with the motor angle interpolated between
//! sync pulses and the vehicle's pose at each beam's instant, taken from a trajectory the
//! caller gives (a SLAM result, or the simulator's ground truth for a reference grid), and
//! sorted by its height above the vehicle's plane into ground, obstacle or overhead
//! ([`orchard_perception::grid`]).
//!
//! The trajectory must be 3D (roll and pitch included) for the heights to be right on a
//! slope; a planar one puts a cross slope's far side in the obstacle band.

use std::path::Path;

use nalgebra::Isometry3;
use orchard_core::{Stamp, Vec2};
use orchard_io::ros::LaserScan;
use orchard_perception::grid::{Band, GridBuilder, GridParams, HeightBands, OccupancyGrid};
use orchard_perception::projection::{project_line, LidarPoint};
use orchard_perception::{AngleTrack, PoseTrack};

use crate::streams::{lidar_mount, motor_stream, scan_line, StreamError, TopicNames};

/// Why no grid was built.
#[derive(Debug, thiserror::Error)]
pub enum GridError {
    /// Reading the bag's streams failed.
    #[error(transparent)]
    Stream(#[from] StreamError),
    /// The trajectory is unusable.
    #[error("{path}: {what}")]
    Trajectory {
        /// The trajectory's file (or description).
        path: String,
        /// What is wrong.
        what: String,
    },
    /// The grid's settings are inconsistent.
    #[error("grid settings: {0}")]
    Settings(String),
    /// No scan line overlaps the trajectory in time.
    #[error("{path}: no scan line on {topic} falls within the trajectory's time span ({from:.3}-{to:.3} s)")]
    NoOverlap {
        /// The bag.
        path: String,
        /// The scan topic.
        topic: String,
        /// Trajectory start (s).
        from: f64,
        /// Trajectory end (s).
        to: f64,
    },
}

/// What went into a grid.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GridCounts {
    /// Scan lines read.
    pub lines: usize,
    /// Returns projected (within the trajectory's span).
    pub returns: usize,
    /// Returns in the ground band.
    pub ground: usize,
    /// Returns in the obstacle band.
    pub obstacle: usize,
    /// Returns above the ceiling.
    pub overhead: usize,
    /// Returns below the ground band or beyond the range.
    pub dropped: usize,
}

/// Builds the grid of `bag_path` with the vehicle's poses `poses` (world ← base_link, in time
/// order; `label` names them in errors). The grid covers the trajectory's extent plus the
/// range limit.
pub fn grid_from_bag(
    bag_path: &Path,
    topics: &TopicNames,
    poses: &[(Stamp, Isometry3<f64>)],
    label: &str,
    bands: HeightBands,
    params: GridParams,
) -> Result<(OccupancyGrid, GridCounts), GridError> {
    if poses.len() < 2 {
        return Err(GridError::Trajectory {
            path: label.into(),
            what: format!("{} poses: at least 2 are needed", poses.len()),
        });
    }
    if let Some(w) = poses.windows(2).position(|w| w[1].0 < w[0].0) {
        return Err(GridError::Trajectory {
            path: label.into(),
            what: format!("time goes backwards at pose {}", w + 2),
        });
    }
    if let Some(i) = poses.iter().position(|(_, p)| {
        !p.translation.vector.iter().all(|v| v.is_finite())
            || !p.rotation.coords.iter().all(|v| v.is_finite())
    }) {
        return Err(GridError::Trajectory {
            path: label.into(),
            what: format!("pose {} is not finite", i + 1),
        });
    }
    let bag = crate::streams::open(bag_path)?;
    let (readings, mount_frame) = motor_stream(&bag, &topics.motor, &topics.motor_joint)?;
    let motor = AngleTrack::new(readings);
    let mount = lidar_mount(
        &bag,
        &topics.tf_static,
        &topics.base_frame,
        mount_frame.as_deref(),
    )?;
    let track = PoseTrack::new(poses.iter().copied());
    let (mut lo, mut hi) = (Vec2::repeat(f64::INFINITY), Vec2::repeat(f64::NEG_INFINITY));
    for (_, p) in poses {
        let v = p.translation.vector.xy();
        lo = lo.inf(&v);
        hi = hi.sup(&v);
    }
    let reach = Vec2::repeat(params.max_range_m);
    let mut builder =
        GridBuilder::new(bands, params, lo - reach, hi + reach).map_err(GridError::Settings)?;
    let scans = bag
        .messages::<LaserScan>(&topics.scan)
        .map_err(StreamError::from)?;
    let mut counts = GridCounts::default();
    let mut points: Vec<LidarPoint> = Vec::new();
    for (log, s) in &scans {
        let stamp = s.header.stamp.to_stamp().unwrap_or(*log);
        counts.lines += 1;
        points.clear();
        project_line(&scan_line(s, stamp), &mount, &motor, &track, &mut points);
        // Each return is placed with the pose at its own beam's instant (`project_line`); its
        // height is measured from the base plane at the middle of its line. A line lasts 25 ms,
        // in which the plane moves a few centimetres: under 5 mm of height on an 8° slope.
        let (Some(first), Some(last)) = (points.first(), points.last()) else {
            continue;
        };
        let Some(base) = track.at(Stamp(first.stamp.0 + (last.stamp.0 - first.stamp.0) / 2)) else {
            continue;
        };
        for q in &points {
            counts.returns += 1;
            match builder.add(q.p, q.origin, &base) {
                Band::Ground => counts.ground += 1,
                Band::Obstacle => counts.obstacle += 1,
                Band::Overhead => counts.overhead += 1,
                Band::Dropped => counts.dropped += 1,
            }
        }
    }
    if counts.returns == 0 {
        let s = |t: Stamp| t.0 as f64 * 1e-9;
        return Err(GridError::NoOverlap {
            path: bag_path.display().to_string(),
            topic: topics.scan.clone(),
            from: s(poses[0].0),
            to: s(poses[poses.len() - 1].0),
        });
    }
    Ok((builder.finish(), counts))
}
