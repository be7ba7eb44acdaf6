//! Typed input streams for mapping, read from a bag: encoder samples from `JointState`
//! messages, vehicle constants from the bag's metadata.

use std::path::Path;

use orchard_io::ros::{JointState, LaserScan};
use orchard_io::{BagReader, IoError};

use crate::odometry::{EncoderSample, OdometryParams};

/// Why a stream could not be extracted.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    /// The bag could not be read.
    #[error(transparent)]
    Io(#[from] IoError),
    /// A joint is missing from a message.
    #[error("{path}: message {index} on {topic} has no joint {joint:?} (joints: {present:?})")]
    MissingJoint {
        /// Bag path.
        path: String,
        /// Topic.
        topic: String,
        /// Message index.
        index: usize,
        /// The joint looked for.
        joint: String,
        /// The joints present.
        present: Vec<String>,
    },
    /// A metadata key is missing or not what it should be.
    #[error("{path}: metadata {record:?} key {key:?}: expected {expected}, found {found:?}")]
    Metadata {
        /// Bag path.
        path: String,
        /// Metadata record name.
        record: String,
        /// Key.
        key: String,
        /// What the key should hold.
        expected: &'static str,
        /// What was there.
        found: Option<String>,
    },
}

/// Encoder samples from `topic`, taking positions of the joints `wheel_joint` and `steer_joint`.
pub fn encoder_samples(
    bag: &BagReader,
    topic: &str,
    wheel_joint: &str,
    steer_joint: &str,
) -> Result<Vec<EncoderSample>, StreamError> {
    let msgs = bag.messages::<JointState>(topic)?;
    let mut out = Vec::with_capacity(msgs.len());
    for (index, (log_time, m)) in msgs.iter().enumerate() {
        let find = |joint: &str| -> Result<f64, StreamError> {
            m.name
                .iter()
                .position(|n| n == joint)
                .and_then(|k| m.position.get(k).copied())
                .ok_or_else(|| StreamError::MissingJoint {
                    path: bag.path().display().to_string(),
                    topic: topic.to_string(),
                    index,
                    joint: joint.to_string(),
                    present: m.name.clone(),
                })
        };
        let stamp = m.header.stamp.to_stamp().unwrap_or(*log_time);
        out.push(EncoderSample {
            stamp,
            wheel_angle: find(wheel_joint)?,
            steer: find(steer_joint)?,
        });
    }
    Ok(out)
}

/// Vehicle constants from the bag's `vehicle` metadata record (`wheelbase_m`, `wheel_radius_m`).
pub fn odometry_params(bag: &BagReader) -> Result<OdometryParams, StreamError> {
    let required = |key: &'static str| -> Result<f64, StreamError> {
        vehicle_number(bag, key)?.ok_or_else(|| bad_vehicle_key(bag, key, None))
    };
    Ok(OdometryParams {
        wheelbase: required("wheelbase_m")?,
        wheel_radius: required("wheel_radius_m")?,
    })
}

/// The wheel track (left to right contact, m) from the bag's `vehicle` metadata, `None` when
/// the record or its `track_m` key is absent; present but not a positive number is an error.
pub fn wheel_track(bag: &BagReader) -> Result<Option<f64>, StreamError> {
    vehicle_number(bag, "track_m")
}

/// A positive number from the bag's `vehicle` metadata record: `None` when the record or the
/// key is absent, an error naming the key and the value when it is not a positive number.
fn vehicle_number(bag: &BagReader, key: &'static str) -> Result<Option<f64>, StreamError> {
    let meta = bag.metadata("vehicle")?;
    let Some(found) = meta.as_ref().and_then(|m| m.get(key).cloned()) else {
        return Ok(None);
    };
    match found.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(Some(v)),
        _ => Err(bad_vehicle_key(bag, key, Some(found))),
    }
}

fn bad_vehicle_key(bag: &BagReader, key: &str, found: Option<String>) -> StreamError {
    StreamError::Metadata {
        path: bag.path().display().to_string(),
        record: "vehicle".into(),
        key: key.into(),
        expected: "a positive number",
        found,
    }
}

/// Opens a bag, naming the path in errors.
pub fn open(path: &Path) -> Result<BagReader, StreamError> {
    Ok(BagReader::open(path)?)
}

/// Topic and joint names the mapper reads; the defaults are the simulator's (and a typical
/// driver stack's) names, so a real recording with other names only needs these changed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicNames {
    /// `sensor_msgs/LaserScan` scan lines of the rotating scanner.
    pub scan: String,
    /// `sensor_msgs/JointState` motor angle at each sync pulse.
    pub motor: String,
    /// Joint name of the motor in `motor`.
    pub motor_joint: String,
    /// `sensor_msgs/JointState` drive-wheel and steering encoders.
    pub joints: String,
    /// Drive-wheel joint name.
    pub wheel_joint: String,
    /// Steering joint name.
    pub steer_joint: String,
    /// `tf2_msgs/TFMessage` holding base_link → lidar mount.
    pub tf_static: String,
}

impl Default for TopicNames {
    fn default() -> Self {
        TopicNames {
            scan: "/lidar/scan".into(),
            motor: "/lidar/motor".into(),
            motor_joint: "lidar_motor_joint".into(),
            joints: "/vehicle/joint_states".into(),
            wheel_joint: "rear_wheel_joint".into(),
            steer_joint: "steering_joint".into(),
            tf_static: "/tf_static".into(),
        }
    }
}

/// Motor-encoder readings `(stamp, cumulative angle)` from `topic`, joint `joint`, in time
/// order; readings that are not finite are skipped.
pub fn motor_readings(
    bag: &BagReader,
    topic: &str,
    joint: &str,
) -> Result<Vec<(orchard_core::Stamp, f64)>, StreamError> {
    let msgs = bag.messages::<JointState>(topic)?;
    let mut out = Vec::with_capacity(msgs.len());
    for (index, (log_time, m)) in msgs.iter().enumerate() {
        let k = m.name.iter().position(|n| n == joint).or(
            if m.name.is_empty() && !m.position.is_empty() {
                Some(0)
            } else {
                None
            },
        );
        let Some(a) = k.and_then(|k| m.position.get(k).copied()) else {
            return Err(StreamError::MissingJoint {
                path: bag.path().display().to_string(),
                topic: topic.into(),
                index,
                joint: joint.into(),
                present: m.name.clone(),
            });
        };
        if a.is_finite() {
            out.push((m.header.stamp.to_stamp().unwrap_or(*log_time), a));
        }
    }
    Ok(out)
}

/// base_link → lidar mount from the first transform on `topic` (`/tf_static`).
pub fn lidar_mount(bag: &BagReader, topic: &str) -> Result<nalgebra::Isometry3<f64>, StreamError> {
    let msgs = bag.messages::<orchard_io::ros::TFMessage>(topic)?;
    let t = msgs
        .iter()
        .flat_map(|(_, m)| m.transforms.iter())
        .next()
        .ok_or_else(|| StreamError::Metadata {
            path: bag.path().display().to_string(),
            record: topic.into(),
            key: "transforms".into(),
            expected: "the base_link to lidar mount transform",
            found: None,
        })?;
    let (tr, q) = (t.transform.translation, t.transform.rotation);
    let rot =
        nalgebra::UnitQuaternion::try_new(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z), 1e-9)
            .unwrap_or_else(nalgebra::UnitQuaternion::identity);
    Ok(nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(tr.x, tr.y, tr.z),
        rot,
    ))
}

/// Borrowed view of one `LaserScan` scan line at `stamp` (the header's, or the log time when
/// the header's does not convert), for projection (`orchard_perception::projection`).
pub fn scan_line(
    msg: &LaserScan,
    stamp: orchard_core::Stamp,
) -> orchard_perception::ScanLineRef<'_> {
    orchard_perception::ScanLineRef {
        stamp,
        angle_min: msg.angle_min as f64,
        angle_increment: msg.angle_increment as f64,
        time_increment: msg.time_increment as f64,
        range_min: msg.range_min as f64,
        range_max: msg.range_max as f64,
        ranges: &msg.ranges,
        intensities: &msg.intensities,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    /// A bag holding only a `vehicle` metadata record with `entries`.
    fn bag_with_vehicle(dir: &std::path::Path, entries: &[(&str, &str)]) -> BagReader {
        let path = dir.join("meta.mcap");
        let mut w = orchard_io::BagWriter::create(&path).unwrap();
        let meta: BTreeMap<String, String> = entries
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        w.metadata("vehicle", &meta).unwrap();
        w.finish().unwrap();
        BagReader::open(&path).unwrap()
    }

    #[test]
    fn the_wheel_track_is_optional_but_must_be_a_positive_number() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(
            wheel_track(&bag_with_vehicle(dir.path(), &[("track_m", "1.3")])).unwrap(),
            Some(1.3)
        );
        assert_eq!(
            wheel_track(&bag_with_vehicle(dir.path(), &[("wheelbase_m", "1.9")])).unwrap(),
            None
        );
        for bad in ["wide", "-1", "NaN", "0"] {
            let err = wheel_track(&bag_with_vehicle(dir.path(), &[("track_m", bad)]))
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("track_m") && err.contains(bad) && err.contains("meta.mcap"),
                "{err}"
            );
        }
    }
}
