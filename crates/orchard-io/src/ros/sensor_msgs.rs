//! `sensor_msgs`: planar laser scans and joint states.

use serde::{Deserialize, Serialize};

use super::builtin_interfaces::time_msg;
use super::std_msgs::{header_msg, Header};
use super::{impl_ros_message, ros2msg};

/// `sensor_msgs/msg/LaserScan`: one sweep of a planar range finder.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LaserScan {
    /// Time of the first beam and the sensor frame.
    pub header: Header,
    /// Angle of the first beam, rad.
    pub angle_min: f32,
    /// Angle of the last beam, rad.
    pub angle_max: f32,
    /// Angle between beams, rad.
    pub angle_increment: f32,
    /// Time between beams, s.
    pub time_increment: f32,
    /// Time between scans, s.
    pub scan_time: f32,
    /// Minimum valid range, m.
    pub range_min: f32,
    /// Maximum valid range, m.
    pub range_max: f32,
    /// Ranges, m (values outside `[range_min, range_max]` are invalid).
    pub ranges: Vec<f32>,
    /// Intensities (device units); empty when the device has none.
    pub intensities: Vec<f32>,
}

/// `sensor_msgs/msg/JointState`: positions, velocities and efforts of named joints.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointState {
    /// Stamp and frame.
    pub header: Header,
    /// Joint names.
    #[serde(with = "crate::cdr::ros_string_seq")]
    pub name: Vec<String>,
    /// Positions (rad or m).
    pub position: Vec<f64>,
    /// Velocities (rad/s or m/s).
    pub velocity: Vec<f64>,
    /// Efforts (N·m or N).
    pub effort: Vec<f64>,
}

impl_ros_message!(
    LaserScan,
    "sensor_msgs/msg/LaserScan",
    ros2msg!(
        concat!(
            "std_msgs/Header header\n",
            "float32 angle_min\n",
            "float32 angle_max\n",
            "float32 angle_increment\n",
            "float32 time_increment\n",
            "float32 scan_time\n",
            "float32 range_min\n",
            "float32 range_max\n",
            "float32[] ranges\n",
            "float32[] intensities\n",
        ),
        "std_msgs/Header": header_msg!(),
        "builtin_interfaces/Time": time_msg!(),
    )
);
impl_ros_message!(
    JointState,
    "sensor_msgs/msg/JointState",
    ros2msg!(
        concat!(
            "std_msgs/Header header\n",
            "string[] name\n",
            "float64[] position\n",
            "float64[] velocity\n",
            "float64[] effort\n",
        ),
        "std_msgs/Header": header_msg!(),
        "builtin_interfaces/Time": time_msg!(),
    )
);
