//! Odometry and block mapping from recorded bags.
//!
//! - [`odometry`]: the first paper's encoder odometry (v_x = v·cos θ, v_y = v·sin θ,
//!   θ̇ = α·v/L) from drive-wheel and steering encoder streams.
//! - [`attitude`]: the vehicle's roll and pitch, to level the odometry and the lidar returns.
//! - [`ground_attitude`]: the attitude from the ground under the wheels, fused with the trunks.
//! - [`registration`]: bright returns registered with odometry poses, landmark sightings as
//!   range and bearing (x_l = x_v + d·cos(θ+β), y_l = y_v + d·sin(θ+β)).
//! - [`paper`]: the paper's loop closure (c = γ·S'/S) and four-corner-landmark constraints.
//! - [`trunks`]: tree trunks as extra point landmarks for the graph method.
//! - [`landmark_map`]: merging sightings, consistency across laps, block structure and frame.
//! - [`graph_method`]: the graph-optimised method (landmark graph SLAM over the detections).
//! - [`occupancy`]: bag and trajectory → the second paper's height-filtered occupancy grid.
//! - [`pipeline`]: bag → map, with the method chosen by [`pipeline::Method`].
#![warn(missing_docs)]

pub mod attitude;
pub mod graph_method;
pub mod graph_slam;
pub mod ground_attitude;
pub mod landmark_map;
pub mod occupancy;
pub mod odometry;
pub mod paper;
pub mod pipeline;
pub mod registration;
pub mod streams;
pub mod trunks;
pub mod victoria_park;
pub mod visual_odometry;
pub mod visual_slam;

pub use odometry::{encoder_odometry, EncoderSample, OdometryParams, PlanarPose};
pub use pipeline::{map_bag, MapError, MapOptions, MapOutput, Method};
