//! ROS 2 message types as serde structs, one module per ROS package.
//!
//! Every struct mirrors the fields of its ROS 2 message in declaration order, so that the
//! `cdr` crate's little-endian serializer produces exactly the bytes a ROS 2 node publishes
//! (see [`crate::cdr`]). Each type implements [`RosMessage`], which names the type the way
//! rosbag2 stores it in an MCAP schema (`pkg/msg/Type`) and carries its `ros2msg` definition
//! text including every nested type.

pub mod builtin_interfaces;
pub mod geometry_msgs;
pub mod nav_msgs;
pub mod sensor_msgs;
pub mod std_msgs;
pub mod tf2_msgs;

use serde::de::DeserializeOwned;
use serde::Serialize;

pub use builtin_interfaces::Time;
pub use geometry_msgs::{
    Point, Pose, PoseStamped, PoseWithCovariance, Quaternion, Transform, TransformStamped, Twist,
    TwistWithCovariance, Vector3,
};
pub use nav_msgs::Odometry;
pub use sensor_msgs::{CameraInfo, Image, JointState, LaserScan, RegionOfInterest};
pub use std_msgs::{Header, StringMsg};
pub use tf2_msgs::TFMessage;

/// A ROS 2 message type that can be stored in a bag.
pub trait RosMessage: Serialize + DeserializeOwned {
    /// Full type name as rosbag2 writes it into the MCAP schema, e.g. `sensor_msgs/msg/LaserScan`.
    const TYPE_NAME: &'static str;
    /// The `ros2msg` definition: the message's own `.msg` text followed by each nested type,
    /// every one after a line of 80 `=` and a `MSG: pkg/Type` line, as rosbag2 stores it.
    const DEFINITION: &'static str;
}

/// The line that separates nested definitions in a `ros2msg` schema.
macro_rules! msg_separator {
    () => {
        "================================================================================\n"
    };
}

/// Builds a `ros2msg` definition at compile time: the main text, then `"pkg/Type": text` pairs.
macro_rules! ros2msg {
    ($main:expr $(, $dep:literal : $text:expr)* $(,)?) => {
        concat!($main $(, $crate::ros::msg_separator!(), "MSG: ", $dep, "\n", $text)*)
    };
}

/// Implements [`RosMessage`] for a type.
macro_rules! impl_ros_message {
    ($ty:ty, $name:literal, $def:expr) => {
        impl $crate::ros::RosMessage for $ty {
            const TYPE_NAME: &'static str = $name;
            const DEFINITION: &'static str = $def;
        }
    };
}

pub(crate) use {impl_ros_message, msg_separator, ros2msg};

#[cfg(test)]
mod tests {
    use super::*;

    fn sections(def: &str) -> Vec<String> {
        def.split(concat!(
            "================================================================================",
            "\n"
        ))
        .map(|s| s.to_string())
        .collect()
    }

    fn check<M: RosMessage>(nested: &[&str]) {
        let parts = sections(M::DEFINITION);
        assert_eq!(parts.len(), nested.len() + 1, "{}", M::TYPE_NAME);
        for (part, name) in parts[1..].iter().zip(nested) {
            assert!(
                part.starts_with(&format!("MSG: {name}\n")),
                "{}: {part}",
                M::TYPE_NAME
            );
        }
        assert_eq!(M::TYPE_NAME.split('/').nth(1), Some("msg"));
        // Every referenced complex type is itself defined in the schema.
        for line in M::DEFINITION.lines() {
            let Some(ty) = line.split_whitespace().next() else {
                continue;
            };
            if ty.starts_with("MSG:") || ty.starts_with('=') {
                continue;
            }
            let base = ty.split('[').next().unwrap_or(ty);
            if base.contains('/') {
                assert!(
                    nested.contains(&base),
                    "{}: {base} not nested",
                    M::TYPE_NAME
                );
            }
        }
    }

    #[test]
    fn definitions_name_every_nested_type_once() {
        check::<Time>(&[]);
        check::<Header>(&["builtin_interfaces/Time"]);
        check::<StringMsg>(&[]);
        check::<LaserScan>(&["std_msgs/Header", "builtin_interfaces/Time"]);
        check::<JointState>(&["std_msgs/Header", "builtin_interfaces/Time"]);
        check::<Image>(&["std_msgs/Header", "builtin_interfaces/Time"]);
        check::<CameraInfo>(&[
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "sensor_msgs/RegionOfInterest",
        ]);
        check::<Point>(&[]);
        check::<Quaternion>(&[]);
        check::<Vector3>(&[]);
        check::<Pose>(&["geometry_msgs/Point", "geometry_msgs/Quaternion"]);
        check::<Twist>(&["geometry_msgs/Vector3"]);
        check::<PoseWithCovariance>(&[
            "geometry_msgs/Pose",
            "geometry_msgs/Point",
            "geometry_msgs/Quaternion",
        ]);
        check::<TwistWithCovariance>(&["geometry_msgs/Twist", "geometry_msgs/Vector3"]);
        check::<Transform>(&["geometry_msgs/Vector3", "geometry_msgs/Quaternion"]);
        check::<TransformStamped>(&[
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/Transform",
            "geometry_msgs/Vector3",
            "geometry_msgs/Quaternion",
        ]);
        check::<TFMessage>(&[
            "geometry_msgs/TransformStamped",
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/Transform",
            "geometry_msgs/Vector3",
            "geometry_msgs/Quaternion",
        ]);
        check::<PoseStamped>(&[
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/Pose",
            "geometry_msgs/Point",
            "geometry_msgs/Quaternion",
        ]);
        check::<Odometry>(&[
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/PoseWithCovariance",
            "geometry_msgs/Pose",
            "geometry_msgs/Point",
            "geometry_msgs/Quaternion",
            "geometry_msgs/TwistWithCovariance",
            "geometry_msgs/Twist",
            "geometry_msgs/Vector3",
        ]);
    }
}
