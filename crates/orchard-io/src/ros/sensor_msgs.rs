//! `sensor_msgs`: planar laser scans, joint states, images and camera calibration.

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

/// `sensor_msgs/msg/Image`: an uncompressed image (`mono8`, `rgb8`, `16UC1`, ...).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Image {
    /// Time of exposure and the optical frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding (REP-104 / `sensor_msgs/image_encodings`).
    #[serde(with = "crate::cdr::ros_string")]
    pub encoding: String,
    /// 1 when multi-byte pixels are big-endian.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// Pixels, row-major, `step * height` bytes.
    #[serde(with = "crate::cdr::byte_seq")]
    pub data: Vec<u8>,
}

/// `sensor_msgs/msg/RegionOfInterest`: a window of an image.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RegionOfInterest {
    /// Left column.
    pub x_offset: u32,
    /// Top row.
    pub y_offset: u32,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Whether the window is to be rectified.
    pub do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo`: calibration of a pinhole camera.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CameraInfo {
    /// Time and the optical frame.
    pub header: Header,
    /// Rows of the calibrated image.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Distortion model (`plumb_bob`, ...).
    #[serde(with = "crate::cdr::ros_string")]
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Camera matrix K, row-major.
    pub k: [f64; 9],
    /// Rectification rotation, row-major.
    pub r: [f64; 9],
    /// Projection matrix P, row-major.
    pub p: [f64; 12],
    /// Horizontal binning.
    pub binning_x: u32,
    /// Vertical binning.
    pub binning_y: u32,
    /// Region of interest.
    pub roi: RegionOfInterest,
}

impl_ros_message!(
    Image,
    "sensor_msgs/msg/Image",
    ros2msg!(
        concat!(
            "std_msgs/Header header\n",
            "uint32 height\n",
            "uint32 width\n",
            "string encoding\n",
            "uint8 is_bigendian\n",
            "uint32 step\n",
            "uint8[] data\n",
        ),
        "std_msgs/Header": header_msg!(),
        "builtin_interfaces/Time": time_msg!(),
    )
);
impl_ros_message!(
    CameraInfo,
    "sensor_msgs/msg/CameraInfo",
    ros2msg!(
        concat!(
            "std_msgs/Header header\n",
            "uint32 height\n",
            "uint32 width\n",
            "string distortion_model\n",
            "float64[] d\n",
            "float64[9] k\n",
            "float64[9] r\n",
            "float64[12] p\n",
            "uint32 binning_x\n",
            "uint32 binning_y\n",
            "sensor_msgs/RegionOfInterest roi\n",
        ),
        "std_msgs/Header": header_msg!(),
        "builtin_interfaces/Time": time_msg!(),
        "sensor_msgs/RegionOfInterest": concat!(
            "uint32 x_offset\n",
            "uint32 y_offset\n",
            "uint32 height\n",
            "uint32 width\n",
            "bool do_rectify\n",
        ),
    )
);
