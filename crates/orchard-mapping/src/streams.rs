//! Typed input streams for mapping, read from a bag: encoder samples from `JointState`
//! messages, vehicle constants from the bag's metadata.

use std::path::Path;

use orchard_io::ros::JointState;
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
    /// A metadata key is missing or not a number.
    #[error("{path}: metadata {record:?} key {key:?}: expected a number, found {found:?}")]
    Metadata {
        /// Bag path.
        path: String,
        /// Metadata record name.
        record: String,
        /// Key.
        key: String,
        /// What was there.
        found: Option<String>,
    },
}

/// Encoder samples from `topic`, taking positions of the joints `wheel_joint` and `steer_joint`.
pub fn encoder_samples(bag: &BagReader, topic: &str, wheel_joint: &str, steer_joint: &str) -> Result<Vec<EncoderSample>, StreamError> {
    let msgs = bag.messages::<JointState>(topic)?;
    let mut out = Vec::with_capacity(msgs.len());
    for (index, (log_time, m)) in msgs.iter().enumerate() {
        let find = |joint: &str| -> Result<f64, StreamError> {
            m.name.iter().position(|n| n == joint).and_then(|k| m.position.get(k).copied()).ok_or_else(|| StreamError::MissingJoint {
                path: bag.path().display().to_string(),
                topic: topic.to_string(),
                index,
                joint: joint.to_string(),
                present: m.name.clone(),
            })
        };
        let stamp = m.header.stamp.to_stamp().unwrap_or(*log_time);
        out.push(EncoderSample { stamp, wheel_angle: find(wheel_joint)?, steer: find(steer_joint)? });
    }
    Ok(out)
}

/// Vehicle constants from the bag's `vehicle` metadata record (`wheelbase_m`, `wheel_radius_m`).
pub fn odometry_params(bag: &BagReader) -> Result<OdometryParams, StreamError> {
    let meta = bag.metadata("vehicle")?;
    let get = |key: &str| -> Result<f64, StreamError> {
        let found = meta.as_ref().and_then(|m| m.get(key).cloned());
        found.as_deref().and_then(|s| s.parse::<f64>().ok()).filter(|v| v.is_finite() && *v > 0.0).ok_or_else(|| StreamError::Metadata {
            path: bag.path().display().to_string(),
            record: "vehicle".into(),
            key: key.into(),
            found,
        })
    };
    Ok(OdometryParams { wheelbase: get("wheelbase_m")?, wheel_radius: get("wheel_radius_m")? })
}

/// Opens a bag, naming the path in errors.
pub fn open(path: &Path) -> Result<BagReader, StreamError> {
    Ok(BagReader::open(path)?)
}
