//! `std_msgs`: the message header and the plain string message.

use serde::{Deserialize, Serialize};

use super::builtin_interfaces::{time_msg, Time};
use super::{impl_ros_message, ros2msg};

/// `.msg` text of `std_msgs/Header`.
macro_rules! header_msg {
    () => {
        "builtin_interfaces/Time stamp\nstring frame_id\n"
    };
}
pub(crate) use header_msg;

/// `std_msgs/msg/Header`: acquisition time and coordinate frame of the data.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Header {
    /// Time the data was taken.
    pub stamp: Time,
    /// Frame the data is expressed in.
    #[serde(with = "crate::cdr::ros_string")]
    pub frame_id: String,
}

impl Header {
    /// Header with the given stamp and frame.
    pub fn new(stamp: impl Into<Time>, frame_id: impl Into<String>) -> Self {
        Header {
            stamp: stamp.into(),
            frame_id: frame_id.into(),
        }
    }
}

/// `std_msgs/msg/String` (named `StringMsg` to stay clear of [`std::string::String`]).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct StringMsg {
    /// The text.
    #[serde(with = "crate::cdr::ros_string")]
    pub data: String,
}

impl_ros_message!(
    Header,
    "std_msgs/msg/Header",
    ros2msg!(header_msg!(), "builtin_interfaces/Time": time_msg!())
);
impl_ros_message!(StringMsg, "std_msgs/msg/String", ros2msg!("string data\n"));
