//! `nav_msgs`: odometry.

use serde::{Deserialize, Serialize};

use super::builtin_interfaces::time_msg;
use super::geometry_msgs::{
    point_msg, pose_msg, pose_with_covariance_msg, quaternion_msg, twist_msg,
    twist_with_covariance_msg, vector3_msg, PoseWithCovariance, TwistWithCovariance,
};
use super::std_msgs::{header_msg, Header};
use super::{impl_ros_message, ros2msg};

/// `nav_msgs/msg/Odometry`: pose in `header.frame_id`, twist in `child_frame_id`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Odometry {
    /// Stamp and the frame of the pose (usually `odom`).
    pub header: Header,
    /// Frame of the twist (usually `base_link`).
    #[serde(with = "crate::cdr::ros_string")]
    pub child_frame_id: String,
    /// Pose estimate with covariance.
    pub pose: PoseWithCovariance,
    /// Velocity estimate with covariance.
    pub twist: TwistWithCovariance,
}

impl_ros_message!(
    Odometry,
    "nav_msgs/msg/Odometry",
    ros2msg!(
        concat!(
            "std_msgs/Header header\n",
            "string child_frame_id\n",
            "geometry_msgs/PoseWithCovariance pose\n",
            "geometry_msgs/TwistWithCovariance twist\n",
        ),
        "std_msgs/Header": header_msg!(),
        "builtin_interfaces/Time": time_msg!(),
        "geometry_msgs/PoseWithCovariance": pose_with_covariance_msg!(),
        "geometry_msgs/Pose": pose_msg!(),
        "geometry_msgs/Point": point_msg!(),
        "geometry_msgs/Quaternion": quaternion_msg!(),
        "geometry_msgs/TwistWithCovariance": twist_with_covariance_msg!(),
        "geometry_msgs/Twist": twist_msg!(),
        "geometry_msgs/Vector3": vector3_msg!(),
    )
);
