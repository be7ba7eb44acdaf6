//! ROS 2 bags for the orchard stack: MCAP files holding CDR-encoded standard ROS 2 messages.
//!
//! A bag written here is what `ros2 bag record` with the MCAP storage plugin writes, so it can be
//! read by ROS 2 tools, the Python `mcap` readers and `rosbags`; and a bag recorded on a real
//! vehicle can be read with [`BagReader`].
//!
//! - [`ros`]: the message types ([`ros::LaserScan`], [`ros::Odometry`], [`ros::TFMessage`], ...)
//!   and the [`RosMessage`] trait that names them and carries their definitions;
//! - [`cdr`]: the wire encoding;
//! - [`bag`]: [`BagWriter`], [`BagReader`] and their [`BagSummary`].
#![warn(missing_docs)]

pub mod atomic;
pub mod bag;
pub mod cdr;
mod error;
pub mod geojson;
pub mod map;
pub mod map_server;
pub mod ros;
pub mod tum;

pub use bag::{BagReader, BagSummary, BagWriter, TopicId, TopicSummary};
pub use error::IoError;
pub use ros::RosMessage;
