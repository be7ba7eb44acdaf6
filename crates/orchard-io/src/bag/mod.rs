//! ROS 2 bags in MCAP storage: a writer, a reader and the summary both report.
//!
//! Files follow what rosbag2's MCAP storage plugin writes: profile `ros2`, one `ros2msg`
//! schema per message type, one `cdr` channel per topic, zstd-compressed chunks with message
//! indexes and a summary section. Writing is deterministic: the same calls give the same bytes.

mod reader;
mod summary;
mod writer;

pub use reader::BagReader;
pub use summary::{BagSummary, TopicSummary};
pub use writer::{BagWriter, TopicId};

/// Value of the MCAP header's `library` field in files this crate writes (fixed, so that output
/// does not change with the version of the MCAP library).
pub const LIBRARY: &str = "orchard-io";

/// MCAP profile of ROS 2 bags.
pub const PROFILE: &str = "ros2";

/// Schema encoding of ROS 2 message definitions.
pub const SCHEMA_ENCODING: &str = "ros2msg";

/// Message encoding of ROS 2 messages.
pub const MESSAGE_ENCODING: &str = "cdr";
