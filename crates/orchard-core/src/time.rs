//! ROS time stamps: nanoseconds since the epoch of the recording (ROS `builtin_interfaces/Time`).

use serde::{Deserialize, Serialize};

/// A time stamp in nanoseconds, as ROS 2 bags store them.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize,
)]
pub struct Stamp(pub u64);

impl Stamp {
    /// Stamp from seconds (rounded to the nearest nanosecond; negative inputs clamp to zero).
    ///
    /// ```
    /// use orchard_core::Stamp;
    /// assert_eq!(Stamp::from_secs(1.5).0, 1_500_000_000);
    /// ```
    pub fn from_secs(s: f64) -> Self {
        Stamp((s.max(0.0) * 1e9).round() as u64)
    }
    /// Seconds as `f64`.
    pub fn secs(self) -> f64 {
        self.0 as f64 * 1e-9
    }
    /// Split into ROS `(sec, nanosec)` fields.
    ///
    /// ```
    /// use orchard_core::Stamp;
    /// assert_eq!(Stamp(3_000_000_007).to_ros(), (3, 7));
    /// ```
    pub fn to_ros(self) -> (i32, u32) {
        (
            (self.0 / 1_000_000_000) as i32,
            (self.0 % 1_000_000_000) as u32,
        )
    }
    /// Build from ROS `(sec, nanosec)` fields; `None` for negative seconds.
    pub fn from_ros(sec: i32, nanosec: u32) -> Option<Self> {
        if sec < 0 {
            return None;
        }
        Some(Stamp(sec as u64 * 1_000_000_000 + nanosec as u64))
    }
}
