//! Odometry and block mapping from recorded bags.
//!
//! - [`odometry`]: the first paper's encoder odometry (v_x = v·cos θ, v_y = v·sin θ,
//!   θ̇ = α·v/L) from drive-wheel and steering encoder streams.
#![warn(missing_docs)]

pub mod odometry;
pub mod streams;

pub use odometry::{encoder_odometry, EncoderSample, OdometryParams, PlanarPose};
