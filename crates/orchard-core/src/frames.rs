//! Frame identifiers of REP-105 (`map` → `odom` → `base_link` → sensors) used in bags and maps.

/// Fixed world frame (ENU): the block's frame in the simulator, `map` in REP-105.
pub const MAP: &str = "map";
/// Odometry frame: continuous, drifting.
pub const ODOM: &str = "odom";
/// Vehicle body frame: midpoint of the rear axle on the ground, x forward, y left, z up.
pub const BASE_LINK: &str = "base_link";
/// Rotating-lidar motor base, fixed to the body.
pub const LIDAR_MOUNT: &str = "lidar_mount";
/// The 2D laser scanner's own frame (rotates with the motor).
pub const LASER: &str = "laser";
/// RGB-D camera body frame (REP-103 axes: x forward, z up), fixed to the vehicle.
pub const CAMERA: &str = "camera_link";
/// RGB-D camera optical frame (x right, y down, z forward) of its images.
pub const CAMERA_OPTICAL: &str = "camera_color_optical_frame";
