//! Planning and control for driving an orchard block: headland turns ([`turns`]), coverage
//! routes over a mapped block ([`coverage`]) and pure-pursuit steering ([`pure_pursuit`]), as
//! described in the first paper's "Autonomous Navigation" and "Path Generation and Turning"
//! sections (Figure 3, Table 1).
//!
//! The second paper's global planning: an inflated costmap over a height-filtered occupancy
//! grid ([`costmap`]), A* on it ([`astar`]) and the Timed Elastic Band local planner for an
//! Ackermann vehicle ([`teb`]), driven together from a start to a goal ([`drive`]).
//!
//! Paths are chains of straight, arc and clothoid pieces ([`path`]); every planned turn is
//! checked for the curvature and sharpness limits of the vehicle and for footprint containment
//! in the headland ([`check`]).
#![warn(missing_docs)]

pub mod astar;
pub mod autopilot;
pub mod check;
pub mod costmap;
pub mod coverage;
pub mod drive;
pub mod hybrid_astar;
pub mod localization;
pub mod path;
pub mod pure_pursuit;
pub mod teb;
pub mod turns;
pub mod vehicle;

pub use autopilot::{
    Autopilot, AutopilotConfig, AutopilotError, PilotCommand, PilotEvent, PoseReport,
};
pub use check::{check_path, Corridor, Headland, PathCheck, Violation};
pub use coverage::{
    lanes_from_map, order_lanes, plan_coverage, CoverageConfig, CoverageError, CoverageRoute,
    HeadlandSide, Lane, RouteSegment,
};
pub use path::{Path, PathPoint, Piece};
pub use pure_pursuit::{
    CanopySide, PathTracker, PurePursuit, RowLine, SteerCommand, PAPER_LOOKAHEAD_M,
};
pub use turns::{
    effective_radius, plan_turn, select_turn, Turn, TurnConfig, TurnError, TurnKind, TurnRequest,
};
pub use vehicle::{SteeringModel, VehicleParams};
