//! Perception on one lidar sweep at a time.
//!
//! - [`projection`]: scan lines of the rotating 2D scanner projected to 3D with the motor angle
//!   linearly interpolated between encoder readings, from the vehicle pose at each beam's time
//!   (the first paper's lidar and "Point Cloud Registration" sections).
//! - [`landmarks`]: retro-reflective landmark detection: bright runs, blobs, tracks and the
//!   taped-post shape check (the first paper's "Landmark Detection").
//! - [`rows`]: the two tree rows beside the vehicle as parallel lines, by RANSAC (the first
//!   paper's "Tree Row Detection and Following").
//! - [`grid`]: the height-filtered 2D occupancy grid (the second paper's "Height filtering",
//!   Formula (6), with RTAB-Map's ground and obstacle heights).
//! - [`trunks`]: the nearest trunk on one side tracked by a particle filter, jumping to the next
//!   trunk as the vehicle passes (the first paper's second driving mode).
#![warn(missing_docs)]

pub mod grid;
pub mod landmarks;
pub mod projection;
pub mod rows;
pub mod trunks;

pub use projection::{AngleTrack, LidarPoint, PoseTrack, ScanLineRef};
