//! Orchard vehicle simulator: Ackermann kinematics with slip on terrain ([`vehicle`]), drive
//! and steering encoders ([`encoders`]), the rotating 2D-scanner lidar ([`lidar`]), ground-truth
//! INS, the human-like scripted driver ([`driver`]) on the paper's mapping route ([`route`]),
//! and the loop that records it all as a ROS 2 bag ([`run`], [`record`]); [`closed_loop`] lets
//! an autonomy stack drive the same vehicle through the same sensors instead of the driver.
//!
//! It contains no estimation or planning code: everything here is the world a real vehicle
//! would live in, so algorithms see the same bags a tractor would record.
#![warn(missing_docs)]

pub mod camera;
pub mod closed_loop;
pub mod driver;
pub mod encoders;
pub mod error;
pub mod lidar;
pub mod obstacles;
pub mod record;
pub mod route;
pub mod run;
mod stepper;
pub mod vehicle;

pub use closed_loop::{
    run_closed_loop, Autopilot, ClosedLoopOptions, ClosedLoopReport, Control, EndReason,
    EstimatedPose,
};
pub use error::SimError;
pub use run::{simulate, RouteKind, SimOptions, SimReport};

/// Bag attachment holding the world file the bag was simulated from (TOML).
pub const ATTACHMENT_WORLD: &str = "world.toml";
/// Bag attachment holding the ground truth: landmarks, reflectors, trees (JSON).
pub const ATTACHMENT_TRUTH: &str = "truth.json";
