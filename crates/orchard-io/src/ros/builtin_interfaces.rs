//! `builtin_interfaces`: the ROS 2 time stamp.

use orchard_core::Stamp;
use serde::{Deserialize, Serialize};

use super::{impl_ros_message, ros2msg};

/// `.msg` text of `builtin_interfaces/Time`.
macro_rules! time_msg {
    () => {
        "int32 sec\nuint32 nanosec\n"
    };
}
pub(crate) use time_msg;

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds since the epoch.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize,
)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds past `sec`, in `0..1_000_000_000`.
    pub nanosec: u32,
}

impl Time {
    /// The stamp this time denotes; `None` for negative seconds or out-of-range nanoseconds.
    pub fn to_stamp(self) -> Option<Stamp> {
        if self.nanosec >= 1_000_000_000 {
            return None;
        }
        Stamp::from_ros(self.sec, self.nanosec)
    }
}

impl From<Stamp> for Time {
    fn from(s: Stamp) -> Self {
        let (sec, nanosec) = s.to_ros();
        Time { sec, nanosec }
    }
}

impl_ros_message!(Time, "builtin_interfaces/msg/Time", ros2msg!(time_msg!()));

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamp_round_trip() {
        let t = Time::from(Stamp(12_000_000_345));
        assert_eq!(
            t,
            Time {
                sec: 12,
                nanosec: 345
            }
        );
        assert_eq!(t.to_stamp(), Some(Stamp(12_000_000_345)));
        assert_eq!(
            Time {
                sec: -1,
                nanosec: 0
            }
            .to_stamp(),
            None
        );
        assert_eq!(
            Time {
                sec: 0,
                nanosec: 1_000_000_000
            }
            .to_stamp(),
            None
        );
    }
}
