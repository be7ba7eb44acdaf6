//! `geometry_msgs`: points, rotations, poses, twists and transforms.

use serde::{Deserialize, Serialize};

use super::builtin_interfaces::time_msg;
use super::std_msgs::{header_msg, Header};
use super::{impl_ros_message, ros2msg};
use crate::cdr::fixed_array;

macro_rules! point_msg {
    () => {
        "float64 x\nfloat64 y\nfloat64 z\n"
    };
}
macro_rules! quaternion_msg {
    () => {
        "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
    };
}
macro_rules! vector3_msg {
    () => {
        "float64 x\nfloat64 y\nfloat64 z\n"
    };
}
macro_rules! pose_msg {
    () => {
        "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"
    };
}
macro_rules! twist_msg {
    () => {
        "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"
    };
}
macro_rules! pose_with_covariance_msg {
    () => {
        "geometry_msgs/Pose pose\nfloat64[36] covariance\n"
    };
}
macro_rules! twist_with_covariance_msg {
    () => {
        "geometry_msgs/Twist twist\nfloat64[36] covariance\n"
    };
}
macro_rules! transform_msg {
    () => {
        "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n"
    };
}
macro_rules! transform_stamped_msg {
    () => {
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n"
    };
}
pub(crate) use {
    point_msg, pose_msg, pose_with_covariance_msg, quaternion_msg, transform_msg,
    transform_stamped_msg, twist_msg, twist_with_covariance_msg, vector3_msg,
};

/// `geometry_msgs/msg/Point`: a position in metres.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Point {
    /// x coordinate.
    pub x: f64,
    /// y coordinate.
    pub y: f64,
    /// z coordinate.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`; the default is the identity rotation (`w = 1`), as in ROS.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// i component.
    pub x: f64,
    /// j component.
    pub y: f64,
    /// k component.
    pub z: f64,
    /// real component.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/msg/Vector3`: a free vector.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
}

/// `geometry_msgs/msg/Pose`: position and orientation.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// Position.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/Twist`: linear and angular velocity.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Twist {
    /// Linear velocity, m/s.
    pub linear: Vector3,
    /// Angular velocity, rad/s.
    pub angular: Vector3,
}

/// `geometry_msgs/msg/PoseWithCovariance`: pose with a row-major 6×6 covariance
/// (x, y, z, rotation about x, y, z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// Pose.
    pub pose: Pose,
    /// Row-major 6×6 covariance.
    #[serde(with = "fixed_array")]
    pub covariance: [f64; 36],
}

impl Default for PoseWithCovariance {
    fn default() -> Self {
        PoseWithCovariance {
            pose: Pose::default(),
            covariance: [0.0; 36],
        }
    }
}

/// `geometry_msgs/msg/TwistWithCovariance`: twist with a row-major 6×6 covariance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// Twist.
    pub twist: Twist,
    /// Row-major 6×6 covariance.
    #[serde(with = "fixed_array")]
    pub covariance: [f64; 36],
}

impl Default for TwistWithCovariance {
    fn default() -> Self {
        TwistWithCovariance {
            twist: Twist::default(),
            covariance: [0.0; 36],
        }
    }
}

/// `geometry_msgs/msg/Transform`: translation and rotation of a child frame in its parent.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Transform {
    /// Translation, metres.
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`: a transform from `header.frame_id` to `child_frame_id`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Stamp and parent frame.
    pub header: Header,
    /// Child frame.
    #[serde(with = "crate::cdr::ros_string")]
    pub child_frame_id: String,
    /// Pose of the child frame in the parent frame.
    pub transform: Transform,
}

/// `geometry_msgs/msg/PoseStamped`: a pose with a header.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Stamp and frame.
    pub header: Header,
    /// Pose in `header.frame_id`.
    pub pose: Pose,
}

impl_ros_message!(Point, "geometry_msgs/msg/Point", ros2msg!(point_msg!()));
impl_ros_message!(
    Quaternion,
    "geometry_msgs/msg/Quaternion",
    ros2msg!(quaternion_msg!())
);
impl_ros_message!(
    Vector3,
    "geometry_msgs/msg/Vector3",
    ros2msg!(vector3_msg!())
);
impl_ros_message!(
    Pose,
    "geometry_msgs/msg/Pose",
    ros2msg!(
        pose_msg!(),
        "geometry_msgs/Point": point_msg!(),
        "geometry_msgs/Quaternion": quaternion_msg!(),
    )
);
impl_ros_message!(
    Twist,
    "geometry_msgs/msg/Twist",
    ros2msg!(twist_msg!(), "geometry_msgs/Vector3": vector3_msg!())
);
impl_ros_message!(
    PoseWithCovariance,
    "geometry_msgs/msg/PoseWithCovariance",
    ros2msg!(
        pose_with_covariance_msg!(),
        "geometry_msgs/Pose": pose_msg!(),
        "geometry_msgs/Point": point_msg!(),
        "geometry_msgs/Quaternion": quaternion_msg!(),
    )
);
impl_ros_message!(
    TwistWithCovariance,
    "geometry_msgs/msg/TwistWithCovariance",
    ros2msg!(
        twist_with_covariance_msg!(),
        "geometry_msgs/Twist": twist_msg!(),
        "geometry_msgs/Vector3": vector3_msg!(),
    )
);
impl_ros_message!(
    Transform,
    "geometry_msgs/msg/Transform",
    ros2msg!(
        transform_msg!(),
        "geometry_msgs/Vector3": vector3_msg!(),
        "geometry_msgs/Quaternion": quaternion_msg!(),
    )
);
impl_ros_message!(
    TransformStamped,
    "geometry_msgs/msg/TransformStamped",
    ros2msg!(
        transform_stamped_msg!(),
        "std_msgs/Header": header_msg!(),
        "builtin_interfaces/Time": time_msg!(),
        "geometry_msgs/Transform": transform_msg!(),
        "geometry_msgs/Vector3": vector3_msg!(),
        "geometry_msgs/Quaternion": quaternion_msg!(),
    )
);
impl_ros_message!(
    PoseStamped,
    "geometry_msgs/msg/PoseStamped",
    ros2msg!(
        "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
        "std_msgs/Header": header_msg!(),
        "builtin_interfaces/Time": time_msg!(),
        "geometry_msgs/Pose": pose_msg!(),
        "geometry_msgs/Point": point_msg!(),
        "geometry_msgs/Quaternion": quaternion_msg!(),
    )
);
