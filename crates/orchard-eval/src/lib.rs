//! Trajectory evaluation that reproduces evo 1.38.1 (Grupp, "evo: Python package for the
//! evaluation of odometry and SLAM") to floating-point noise: file parsing, timestamp
//! association, Umeyama alignment, absolute and relative pose error and their statistics, plus
//! PNG plots of the results.
//!
//! The library entry points are [`pipeline::ape`] and [`pipeline::rpe`] on trajectories loaded
//! with [`pipeline::load_pair`] (or the per-format readers in [`formats`]).

pub mod align;
pub mod ape;
pub mod error;
pub mod formats;
pub mod map;
pub mod pairs;
pub mod pipeline;
pub mod plot;
pub mod pose;
pub mod relation;
pub mod rotation;
pub mod rpe;
pub mod stats;
pub mod sync;
pub mod trunks;
pub mod umeyama;

pub use align::AlignOptions;
pub use error::{EvalError, Result};
pub use formats::Format;
pub use pairs::{DeltaUnit, PairOptions};
pub use pipeline::{CommonOptions, Evaluation, RpeOptions};
pub use pose::{Pose, Trajectory};
pub use relation::PoseRelation;
pub use stats::Stats;
