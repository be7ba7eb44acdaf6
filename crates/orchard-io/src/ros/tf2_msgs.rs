//! `tf2_msgs`: the `/tf` and `/tf_static` message.

use serde::{Deserialize, Serialize};

use super::builtin_interfaces::time_msg;
use super::geometry_msgs::{
    quaternion_msg, transform_msg, transform_stamped_msg, vector3_msg, TransformStamped,
};
use super::std_msgs::header_msg;
use super::{impl_ros_message, ros2msg};

/// `tf2_msgs/msg/TFMessage`: a batch of stamped transforms.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TFMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

impl_ros_message!(
    TFMessage,
    "tf2_msgs/msg/TFMessage",
    ros2msg!(
        "geometry_msgs/TransformStamped[] transforms\n",
        "geometry_msgs/TransformStamped": transform_stamped_msg!(),
        "std_msgs/Header": header_msg!(),
        "builtin_interfaces/Time": time_msg!(),
        "geometry_msgs/Transform": transform_msg!(),
        "geometry_msgs/Vector3": vector3_msg!(),
        "geometry_msgs/Quaternion": quaternion_msg!(),
    )
);
