//! Typed input streams for mapping, read from a bag: encoder samples from `JointState`
//! messages, the lidar mount from the static transforms, vehicle constants from the bag's
//! metadata or given by the user (a bag recorded with `ros2 bag record` has no such record).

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
    /// A vehicle constant is in neither the bag's metadata nor the options.
    #[error("{path}: no vehicle constant {key:?}: the bag has no `vehicle` metadata record holding it (a bag recorded with `ros2 bag record` has none); give it with {flag}")]
    MissingVehicle {
        /// Bag path.
        path: String,
        /// Metadata key.
        key: &'static str,
        /// The command-line option that gives it.
        flag: &'static str,
    },
    /// No chain of static transforms joins the base frame to the lidar mount.
    #[error("{path}: {topic}: no chain of transforms from {base:?} to the lidar mount {mount:?} (the motor messages' frame); transforms present: {present}")]
    NoMountTransform {
        /// Bag path.
        path: String,
        /// Static transform topic.
        topic: String,
        /// Base frame.
        base: String,
        /// Mount frame.
        mount: String,
        /// The parent → child pairs present.
        present: String,
    },
    /// No chain of static transforms joins the base frame to a sensor frame.
    #[error("{path}: {topic}: no chain of transforms from {base:?} to {frame:?}; transforms present: {present}")]
    NoStaticTransform {
        /// Bag path.
        path: String,
        /// Static transform topic.
        topic: String,
        /// Base frame.
        base: String,
        /// Sensor frame.
        frame: String,
        /// The parent → child pairs present.
        present: String,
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

/// Vehicle constants given by the user; each, when set, is used in place of the bag's
/// `vehicle` metadata.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VehicleConstants {
    /// Wheelbase L (m).
    pub wheelbase_m: Option<f64>,
    /// Drive-wheel radius (m).
    pub wheel_radius_m: Option<f64>,
    /// Wheel track, left to right contact (m).
    pub track_m: Option<f64>,
}

/// Vehicle constants (`wheelbase_m`, `wheel_radius_m`): those `given`, else the bag's `vehicle`
/// metadata record's.
pub fn odometry_params(
    bag: &BagReader,
    given: &VehicleConstants,
) -> Result<OdometryParams, StreamError> {
    let required = |key: &'static str, flag: &'static str, given: Option<f64>| {
        given_or_metadata(bag, key, given)?.ok_or_else(|| StreamError::MissingVehicle {
            path: bag.path().display().to_string(),
            key,
            flag,
        })
    };
    Ok(OdometryParams {
        wheelbase: required("wheelbase_m", "--wheelbase-m", given.wheelbase_m)?,
        wheel_radius: required("wheel_radius_m", "--wheel-radius-m", given.wheel_radius_m)?,
    })
}

/// The wheel track (left to right contact, m): `given`, else the bag's `vehicle` metadata;
/// `None` when neither has it; present but not a positive number is an error.
pub fn wheel_track(bag: &BagReader, given: Option<f64>) -> Result<Option<f64>, StreamError> {
    given_or_metadata(bag, "track_m", given)
}

/// `given` when set (a positive finite number, else an error naming `key`), else the bag's
/// metadata value of `key`.
fn given_or_metadata(
    bag: &BagReader,
    key: &'static str,
    given: Option<f64>,
) -> Result<Option<f64>, StreamError> {
    match given {
        Some(v) if v.is_finite() && v > 0.0 => Ok(Some(v)),
        Some(v) => Err(StreamError::Metadata {
            path: bag.path().display().to_string(),
            record: "options".into(),
            key: key.into(),
            expected: "a positive number",
            found: Some(v.to_string()),
        }),
        None => vehicle_number(bag, key),
    }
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
    /// `tf2_msgs/TFMessage` holding the base frame → lidar mount chain.
    pub tf_static: String,
    /// The vehicle's base frame, the frame of the odometry (`base_link`).
    pub base_frame: String,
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
            base_frame: "base_link".into(),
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
    Ok(motor_stream(bag, topic, joint)?.0)
}

/// [`motor_readings`], and the frame the messages are in (the first non-empty
/// `header.frame_id`): the mount that the motor turns the scanner on.
pub fn motor_stream(bag: &BagReader, topic: &str, joint: &str) -> Result<MotorStream, StreamError> {
    let msgs = bag.messages::<JointState>(topic)?;
    let frame = msgs
        .iter()
        .map(|(_, m)| &m.header.frame_id)
        .find(|f| !f.is_empty())
        .cloned();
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
    Ok((out, frame))
}

/// Motor readings `(stamp, cumulative angle)` and the frame of their messages.
pub type MotorStream = (Vec<(orchard_core::Stamp, f64)>, Option<String>);

/// `base` → lidar mount from the static transforms on `topic` (`/tf_static`), chained parent to
/// child as a robot's transform tree holds them (base_link → chassis → mast → mount, say).
/// `mount` is the frame the motor messages are in ([`motor_stream`]); without one, the single
/// transform out of `base` is taken if there is only one.
pub fn lidar_mount(
    bag: &BagReader,
    topic: &str,
    base: &str,
    mount: Option<&str>,
) -> Result<nalgebra::Isometry3<f64>, StreamError> {
    let transforms = static_transforms(bag, topic)?;
    let transforms: Vec<&orchard_io::ros::TransformStamped> = transforms.iter().collect();
    let no_chain = |mount: &str| StreamError::NoMountTransform {
        path: bag.path().display().to_string(),
        topic: topic.into(),
        base: base.into(),
        mount: mount.into(),
        present: parent_child_pairs(&transforms),
    };
    let Some(mount) = mount else {
        let mut out_of_base = transforms.iter().filter(|t| t.header.frame_id == base);
        return match (out_of_base.next(), out_of_base.next()) {
            (Some(t), None) => Ok(transform_iso(t)),
            _ => Err(no_chain("(unknown: the motor messages name no frame)")),
        };
    };
    chain(&transforms, base, mount).ok_or_else(|| no_chain(mount))
}

fn transform_iso(t: &orchard_io::ros::TransformStamped) -> nalgebra::Isometry3<f64> {
    let (tr, q) = (t.transform.translation, t.transform.rotation);
    let rot =
        nalgebra::UnitQuaternion::try_new(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z), 1e-9)
            .unwrap_or_else(nalgebra::UnitQuaternion::identity);
    nalgebra::Isometry3::from_parts(nalgebra::Translation3::new(tr.x, tr.y, tr.z), rot)
}

/// `base` → `frame` by walking up from `frame` to `base`; a tree has one parent per frame.
fn chain(
    transforms: &[&orchard_io::ros::TransformStamped],
    base: &str,
    frame: &str,
) -> Option<nalgebra::Isometry3<f64>> {
    let mut pose = nalgebra::Isometry3::identity();
    let mut frame = frame;
    for _ in 0..=transforms.len() {
        if frame == base {
            return Some(pose);
        }
        let t = transforms.iter().find(|t| t.child_frame_id == frame)?;
        pose = transform_iso(t) * pose;
        frame = &t.header.frame_id;
    }
    None
}

/// `base` → `frame` from the static transforms on `topic`, chained parent to child (a
/// camera's optical frame under `camera_link` under `base_link`, say).
pub fn static_transform(
    bag: &BagReader,
    topic: &str,
    base: &str,
    frame: &str,
) -> Result<nalgebra::Isometry3<f64>, StreamError> {
    let transforms = static_transforms(bag, topic)?;
    let transforms: Vec<&orchard_io::ros::TransformStamped> = transforms.iter().collect();
    chain(&transforms, base, frame).ok_or_else(|| StreamError::NoStaticTransform {
        path: bag.path().display().to_string(),
        topic: topic.into(),
        base: base.into(),
        frame: frame.into(),
        present: parent_child_pairs(&transforms),
    })
}

/// Every transform of every message on `topic`.
fn static_transforms(
    bag: &BagReader,
    topic: &str,
) -> Result<Vec<orchard_io::ros::TransformStamped>, StreamError> {
    Ok(bag
        .messages::<orchard_io::ros::TFMessage>(topic)?
        .into_iter()
        .flat_map(|(_, m)| m.transforms)
        .collect())
}

/// "parent -> child" of each transform, for error messages ("none" when there is none).
fn parent_child_pairs(transforms: &[&orchard_io::ros::TransformStamped]) -> String {
    if transforms.is_empty() {
        return "none".into();
    }
    transforms
        .iter()
        .map(|t| format!("{} -> {}", t.header.frame_id, t.child_frame_id))
        .collect::<Vec<_>>()
        .join(", ")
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
            wheel_track(&bag_with_vehicle(dir.path(), &[("track_m", "1.3")]), None).unwrap(),
            Some(1.3)
        );
        assert_eq!(
            wheel_track(
                &bag_with_vehicle(dir.path(), &[("wheelbase_m", "1.9")]),
                None
            )
            .unwrap(),
            None
        );
        for bad in ["wide", "-1", "NaN", "0"] {
            let err = wheel_track(&bag_with_vehicle(dir.path(), &[("track_m", bad)]), None)
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("track_m") && err.contains(bad) && err.contains("meta.mcap"),
                "{err}"
            );
        }
    }

    #[test]
    fn vehicle_constants_given_stand_in_for_a_bag_without_them() {
        let dir = tempfile::tempdir().unwrap();
        // A bag as `ros2 bag record` writes it: no `vehicle` record.
        let bare = bag_with_vehicle(dir.path(), &[]);
        let err = odometry_params(&bare, &VehicleConstants::default())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("wheelbase_m")
                && err.contains("--wheelbase-m")
                && err.contains("meta.mcap"),
            "{err}"
        );
        let given = VehicleConstants {
            wheelbase_m: Some(2.1),
            wheel_radius_m: Some(0.35),
            track_m: Some(1.4),
        };
        let p = odometry_params(&bare, &given).unwrap();
        assert_eq!((p.wheelbase, p.wheel_radius), (2.1, 0.35));
        assert_eq!(wheel_track(&bare, given.track_m).unwrap(), Some(1.4));
        // Given values win over the bag's; a bad one is refused.
        let sim = bag_with_vehicle(
            dir.path(),
            &[("wheelbase_m", "1.9"), ("wheel_radius_m", "0.3")],
        );
        assert_eq!(odometry_params(&sim, &given).unwrap().wheelbase, 2.1);
        let bad = VehicleConstants {
            wheel_radius_m: Some(-0.3),
            ..given
        };
        let err = odometry_params(&sim, &bad).unwrap_err().to_string();
        assert!(
            err.contains("wheel_radius_m") && err.contains("-0.3"),
            "{err}"
        );
    }

    fn transform(
        parent: &str,
        child: &str,
        xyz: [f64; 3],
        yaw: f64,
    ) -> orchard_io::ros::TransformStamped {
        use orchard_io::ros::{Header, Quaternion, Transform, TransformStamped, Vector3};
        TransformStamped {
            header: Header {
                frame_id: parent.into(),
                ..Default::default()
            },
            child_frame_id: child.into(),
            transform: Transform {
                translation: Vector3 {
                    x: xyz[0],
                    y: xyz[1],
                    z: xyz[2],
                },
                rotation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: (0.5 * yaw).sin(),
                    w: (0.5 * yaw).cos(),
                },
            },
        }
    }

    /// A bag with one `/tf_static` message holding `transforms`.
    fn bag_with_tf(
        dir: &std::path::Path,
        transforms: Vec<orchard_io::ros::TransformStamped>,
    ) -> BagReader {
        let path = dir.join("tf.mcap");
        let mut w = orchard_io::BagWriter::create(&path).unwrap();
        let topic = w
            .add_latched_topic::<orchard_io::ros::TFMessage>("/tf_static")
            .unwrap();
        w.write(
            topic,
            orchard_core::Stamp(1),
            &orchard_io::ros::TFMessage { transforms },
        )
        .unwrap();
        w.finish().unwrap();
        BagReader::open(&path).unwrap()
    }

    #[test]
    fn the_lidar_mount_is_chained_from_the_base_frame_through_a_robot_s_tree() {
        let dir = tempfile::tempdir().unwrap();
        // A robot's static tree: an IMU and a camera first, the lidar on a mast.
        let bag = bag_with_tf(
            dir.path(),
            vec![
                transform("base_link", "imu_link", [0.1, 0.0, 0.3], 0.0),
                transform("base_link", "camera_link", [1.2, 0.0, 1.0], 0.0),
                transform("mast_link", "lidar_mount", [0.0, 0.0, 0.5], 0.0),
                transform(
                    "base_link",
                    "mast_link",
                    [0.8, 0.1, 0.6],
                    std::f64::consts::FRAC_PI_2,
                ),
            ],
        );
        let m = lidar_mount(&bag, "/tf_static", "base_link", Some("lidar_mount")).unwrap();
        let t = m.translation.vector;
        assert!(
            (t - nalgebra::Vector3::new(0.8, 0.1, 1.1)).norm() < 1e-12,
            "{t}"
        );
        assert!((m.rotation.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // No chain to the mount, or no mount frame and several transforms out of the base:
        // an error that lists what is there.
        for mount in [Some("laser_mount"), None] {
            let err = lidar_mount(&bag, "/tf_static", "base_link", mount)
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("tf.mcap")
                    && err.contains("base_link -> imu_link")
                    && err.contains("mast_link -> lidar_mount"),
                "{err}"
            );
        }
        // The simulator's bags: one transform, found with or without the mount frame.
        let sim = bag_with_tf(
            dir.path(),
            vec![transform("base_link", "lidar_mount", [1.0, 0.0, 0.9], 0.0)],
        );
        for mount in [Some("lidar_mount"), None] {
            let m = lidar_mount(&sim, "/tf_static", "base_link", mount).unwrap();
            assert!((m.translation.vector.z - 0.9).abs() < 1e-12);
        }
    }
}
