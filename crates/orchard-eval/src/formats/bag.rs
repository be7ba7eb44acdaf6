//! Trajectories from ROS 2 bags (MCAP, CDR) through orchard-io, read as evo 1.38.1's
//! `read_bag_trajectory` does for `geometry_msgs/msg/PoseStamped`,
//! `geometry_msgs/msg/TransformStamped` and `nav_msgs/msg/Odometry` topics: messages in log-time
//! order, stamps from the header (`sec + nanosec · 1e-9`), poses from position and orientation
//! (the quaternion normalised like any other).

use std::path::Path;

use orchard_io::bag::BagReader;
use orchard_io::ros::{Odometry, PoseStamped, TransformStamped};

use crate::error::{EvalError, Result};
use crate::pose::{Pose, Trajectory};

fn bag_err(path: &Path, message: impl std::fmt::Display) -> EvalError {
    EvalError::Bag {
        path: path.to_path_buf(),
        message: message.to_string(),
    }
}

fn stamp(sec: i32, nanosec: u32) -> f64 {
    f64::from(sec) + f64::from(nanosec) * 1e-9
}

fn topic_of(reader: &BagReader, path: &Path, topic: &str) -> Result<Trajectory> {
    let Some(summary) = reader.topics().into_iter().find(|t| t.topic == topic) else {
        let names: Vec<String> = reader.topics().into_iter().map(|t| t.topic).collect();
        return Err(bag_err(
            path,
            format!(
                "no messages for topic '{topic}' in bag (topics: {})",
                names.join(", ")
            ),
        ));
    };
    let mut stamps = Vec::new();
    let mut poses = Vec::new();
    let mut push = |t: f64, p: [f64; 3], q: [f64; 4]| {
        stamps.push(t);
        poses.push(Pose::from_quat_wxyz(p, q));
    };
    match summary.type_name.as_str() {
        "geometry_msgs/msg/PoseStamped" => {
            for (_, m) in reader
                .messages::<PoseStamped>(topic)
                .map_err(|e| bag_err(path, e))?
            {
                let (p, o) = (&m.pose.position, &m.pose.orientation);
                push(
                    stamp(m.header.stamp.sec, m.header.stamp.nanosec),
                    [p.x, p.y, p.z],
                    [o.w, o.x, o.y, o.z],
                );
            }
        }
        "nav_msgs/msg/Odometry" => {
            for (_, m) in reader
                .messages::<Odometry>(topic)
                .map_err(|e| bag_err(path, e))?
            {
                let (p, o) = (&m.pose.pose.position, &m.pose.pose.orientation);
                push(
                    stamp(m.header.stamp.sec, m.header.stamp.nanosec),
                    [p.x, p.y, p.z],
                    [o.w, o.x, o.y, o.z],
                );
            }
        }
        "geometry_msgs/msg/TransformStamped" => {
            for (_, m) in reader
                .messages::<TransformStamped>(topic)
                .map_err(|e| bag_err(path, e))?
            {
                let (p, o) = (&m.transform.translation, &m.transform.rotation);
                push(
                    stamp(m.header.stamp.sec, m.header.stamp.nanosec),
                    [p.x, p.y, p.z],
                    [o.w, o.x, o.y, o.z],
                );
            }
        }
        other => {
            return Err(bag_err(
                path,
                format!(
                    "topic '{topic}' has unsupported message type {other} (expected PoseStamped, \
                     TransformStamped or Odometry)"
                ),
            ))
        }
    }
    if poses.is_empty() {
        return Err(bag_err(
            path,
            format!("no messages for topic '{topic}' in bag"),
        ));
    }
    Ok(Trajectory {
        stamps: Some(stamps),
        poses,
    })
}

/// Reads one pose topic of a bag as a timestamped trajectory.
pub fn read_bag_topic(path: &Path, topic: &str) -> Result<Trajectory> {
    let reader = BagReader::open(path).map_err(|e| bag_err(path, e))?;
    topic_of(&reader, path, topic)
}

/// Reads two pose topics of one bag (reference, estimate), opening the bag once.
pub fn read_bag_topics(
    path: &Path,
    reference: &str,
    estimate: &str,
) -> Result<(Trajectory, Trajectory)> {
    let reader = BagReader::open(path).map_err(|e| bag_err(path, e))?;
    Ok((
        topic_of(&reader, path, reference)?,
        topic_of(&reader, path, estimate)?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_stamps_as_evo_sums_them() {
        assert_eq!(
            stamp(1_700_000_000, 500_000_000),
            1_700_000_000.0 + 500_000_000.0 * 1e-9
        );
    }

    #[test]
    fn missing_bag_is_an_error() {
        assert!(matches!(
            read_bag_topic(Path::new("/nonexistent.mcap"), "/t"),
            Err(EvalError::Bag { .. })
        ));
    }
}
