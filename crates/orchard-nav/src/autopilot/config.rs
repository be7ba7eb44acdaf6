//! Settings of the [`Autopilot`](super::Autopilot): the vehicle, the speed profile of the
//! first paper's block traversal ("Path Generation and Turning": row following at cruise
//! speed, slower end-of-row turns), the perception and localization settings and the
//! distances the safety checks stop at.

use orchard_perception::rows::RowConfig;

use crate::coverage::CoverageConfig;
use crate::localization::LocalizerConfig;
use crate::vehicle::{SteeringModel, VehicleParams};

use super::trunk_odometry::TrunkOdometryConfig;

/// Topic joint names and the encoder's constants.
#[derive(Debug, Clone, PartialEq)]
pub struct EncoderConfig {
    /// Drive-wheel joint in `/vehicle/joint_states`. Default `rear_wheel_joint`.
    pub wheel_joint: String,
    /// Steering joint in `/vehicle/joint_states`. Default `steering_joint`.
    pub steer_joint: String,
    /// Motor joint in `/lidar/motor` (a message with no names and one position is accepted
    /// too). Default `lidar_motor_joint`.
    pub motor_joint: String,
    /// Nominal drive-wheel radius r (m): Δs = Δφ·r. Default 0.3.
    pub wheel_radius_m: f64,
    /// Encoder ticks per wheel revolution; one tick is the resolution of Δs. Default 1024.
    pub wheel_ticks_per_rev: u32,
}

impl Default for EncoderConfig {
    fn default() -> Self {
        EncoderConfig {
            wheel_joint: "rear_wheel_joint".into(),
            steer_joint: "steering_joint".into(),
            motor_joint: "lidar_motor_joint".into(),
            wheel_radius_m: 0.3,
            wheel_ticks_per_rev: 1024,
        }
    }
}

/// Perception settings.
#[derive(Debug, Clone, PartialEq)]
pub struct PerceptionConfig {
    /// Height band of the points the row detector uses, above `base_link` (m). Default
    /// [0.3, 2.2]: trunks and the lower canopy, above the ground and the grass.
    pub row_band_m: [f64; 2],
    /// Seconds of scan lines in the row detector's rolling window. Default 1.0: the motor turns
    /// 100° in that time, enough scan planes near the horizontal to see both rows.
    pub row_window_s: f64,
    /// Run the row detector every this many scan lines. Default 4 (10 Hz at 40 Hz).
    pub row_every_lines: usize,
    /// Most window points handed to the detector (an even subsample of the window). Default 600.
    pub row_max_points: usize,
    /// Level the returns with the roll and pitch the trunks show (`tilt`) before they are
    /// used. Default true; without it a return z above the vehicle's plane is placed
    /// z·sin(roll) across from where it is.
    pub level_returns: bool,
    /// The RANSAC detector's settings.
    pub rows: RowConfig,
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        PerceptionConfig {
            row_band_m: [0.3, 2.2],
            row_window_s: 1.0,
            row_every_lines: 4,
            row_max_points: 600,
            level_returns: true,
            rows: RowConfig {
                max_iterations: 200,
                ..RowConfig::default()
            },
        }
    }
}

/// Safety settings: when and how the autopilot stops.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyConfig {
    /// Length of the driving corridor checked for obstacles, along the route ahead of the front
    /// bumper (m). Default 4.0: the stopping distance from 1.5 m/s at the deceleration below is
    /// 1.4 m, plus the distance driven in 0.5 s of detection latency and a margin.
    pub obstacle_distance_m: f64,
    /// Margin on each side of the vehicle's width in the corridor (m). Default 0.3.
    pub corridor_margin_m: f64,
    /// Height band of obstacle points above `base_link` (m). Default [0.25, 2.0].
    pub obstacle_band_m: [f64; 2],
    /// Points within this distance of a tree-row line (between its end posts, extended by
    /// 1 m) are explained by the map's rows (m). Default 1.2: canopy radius up to 0.9 m plus
    /// localization error.
    pub row_band_half_width_m: f64,
    /// The row band widens by this much per metre of a point's height above the vehicle's
    /// plane (m/m). Default 0.18 (tan 10°): the horizontal misplacement of a return at that
    /// height on a 10° slope, which the planar projection does not model.
    pub row_band_per_height: f64,
    /// Points within this distance of a map landmark are explained by it (m). Default 0.4.
    pub landmark_radius_m: f64,
    /// Unexplained corridor points over the last [`Self::obstacle_lines`] scan lines that make
    /// an obstacle. Default 6.
    pub obstacle_min_points: usize,
    /// Scan lines the obstacle count spans. Default 4 (0.1 s).
    pub obstacle_lines: usize,
    /// Seconds the corridor must stay clear before driving on after an obstacle stop.
    /// Default 1.0.
    pub obstacle_clear_s: f64,
    /// Deceleration of the speed profile and of stops (m/s²). Default 0.5.
    pub decel_mps2: f64,
    /// Longest time without a valid encoder reading before stopping (s). Default 0.25.
    pub encoder_timeout_s: f64,
    /// Longest time without a valid scan line before stopping (s). Default 0.5.
    pub scan_timeout_s: f64,
    /// Seconds after the first control call within which missing inputs only hold the vehicle
    /// still rather than stop it. Default 1.0.
    pub startup_grace_s: f64,
    /// A map post counts as expected while predicted within this range (m) and ±80° of ahead.
    /// Default 12.
    pub post_view_range_m: f64,
    /// Distance driven with a post expected but never associated before it is reported missing
    /// (m). Default 6.
    pub missing_post_after_m: f64,
    /// With both posts of a row end missing, stop when the position 1-σ along the lane exceeds
    /// this (m): localization cannot place the row end. Default 0.3.
    pub max_sigma_without_posts_m: f64,
    /// A row entry fails when the rear axle crosses the row-end line further than this from
    /// the lane's driving line (m). Default 0.8.
    pub max_entry_offset_m: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            obstacle_distance_m: 4.0,
            corridor_margin_m: 0.3,
            obstacle_band_m: [0.25, 2.0],
            row_band_half_width_m: 1.2,
            row_band_per_height: 0.18,
            landmark_radius_m: 0.4,
            obstacle_min_points: 6,
            obstacle_lines: 4,
            obstacle_clear_s: 1.0,
            decel_mps2: 0.5,
            encoder_timeout_s: 0.25,
            scan_timeout_s: 0.5,
            startup_grace_s: 1.0,
            post_view_range_m: 12.0,
            missing_post_after_m: 6.0,
            max_sigma_without_posts_m: 0.3,
            max_entry_offset_m: 0.8,
        }
    }
}

/// Everything the autopilot needs besides the map and the start pose.
#[derive(Debug, Clone, PartialEq)]
pub struct AutopilotConfig {
    /// Vehicle limits; [`SteeringModel::Paper`] for the simulator's θ̇ = α·v/L.
    pub vehicle: VehicleParams,
    /// Encoders and joint names.
    pub encoders: EncoderConfig,
    /// Cruise speed in the rows (m/s). Default 1.5.
    pub row_speed_mps: f64,
    /// Speed in the headland turns, the approach and the run-out (m/s). Default 0.8.
    pub turn_speed_mps: f64,
    /// Slowest commanded speed before the end of the route (m/s). Default 0.2.
    pub min_speed_mps: f64,
    /// Straight run-out beyond the last lane's row-end line before stopping (m). Default 4.
    pub run_out_m: f64,
    /// The route ends when the remaining distance is below this (m). Default 0.3.
    pub arrive_tolerance_m: f64,
    /// Pure-pursuit look-ahead l_d (m). Default the paper's 1.5 m.
    pub lookahead_m: f64,
    /// Headlands, lane offsets and the turn planner.
    pub coverage: CoverageConfig,
    /// The EKF.
    pub localization: LocalizerConfig,
    /// The along-lane motion estimated from the trunks beside the lane, and its use in the
    /// EKF's predict.
    pub trunk_odometry: TrunkOdometryConfig,
    /// Perception.
    pub perception: PerceptionConfig,
    /// Correct the pose from map posts (true), or only from the rows and unassociated post
    /// sightings at the row ends (false: the perception-only variant).
    pub use_map: bool,
    /// Side-slip gain k of the predict (the vehicle slides towards the low side at k·v·tan(roll),
    /// `orchard_mapping::attitude`, "Side slip"), with the roll the trunks show. Default `None`:
    /// the `side_slip_gain` the graph method estimated when it mapped the block (the map's
    /// provenance), or 0 when the map has none.
    pub side_slip_gain: Option<f64>,
    /// Grade-slip gain g of the predict (on a grade the wheel turns 1/(1 − g·|tan(pitch)|) times
    /// the ground it covers, `orchard_mapping::attitude`, "Grade slip"), with the pitch the
    /// trunks show. Default `None`: the map's `grade_slip_gain`, or 0 when the map has none.
    pub grade_slip_gain: Option<f64>,
    /// Safety.
    pub safety: SafetyConfig,
}

impl AutopilotConfig {
    /// Defaults for the project's vehicle (`VehicleParams::orchard_default(Paper)`, wheel
    /// radius 0.3 m, 1024 ticks) in a block with headlands of `headland_m`.
    pub fn new(headland_m: f64) -> Self {
        let vehicle = VehicleParams::orchard_default(SteeringModel::Paper);
        AutopilotConfig {
            vehicle,
            encoders: EncoderConfig::default(),
            row_speed_mps: 1.5,
            turn_speed_mps: 0.8,
            min_speed_mps: 0.2,
            run_out_m: 4.0,
            arrive_tolerance_m: 0.3,
            lookahead_m: crate::pure_pursuit::PAPER_LOOKAHEAD_M,
            coverage: CoverageConfig::new(headland_m),
            localization: LocalizerConfig {
                wheelbase_m: vehicle.wheelbase_m,
                ..LocalizerConfig::default()
            },
            trunk_odometry: TrunkOdometryConfig::default(),
            perception: PerceptionConfig::default(),
            use_map: true,
            side_slip_gain: None,
            grade_slip_gain: None,
            safety: SafetyConfig::default(),
        }
    }

    /// Checks the fields the autopilot itself uses; the error names the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        self.vehicle.validate()?;
        let positive = [
            ("row_speed_mps", self.row_speed_mps),
            ("turn_speed_mps", self.turn_speed_mps),
            ("min_speed_mps", self.min_speed_mps),
            ("arrive_tolerance_m", self.arrive_tolerance_m),
            ("lookahead_m", self.lookahead_m),
            ("encoders.wheel_radius_m", self.encoders.wheel_radius_m),
            ("perception.row_window_s", self.perception.row_window_s),
            (
                "safety.obstacle_distance_m",
                self.safety.obstacle_distance_m,
            ),
            ("safety.decel_mps2", self.safety.decel_mps2),
            ("safety.encoder_timeout_s", self.safety.encoder_timeout_s),
            ("safety.scan_timeout_s", self.safety.scan_timeout_s),
            ("safety.post_view_range_m", self.safety.post_view_range_m),
            (
                "safety.missing_post_after_m",
                self.safety.missing_post_after_m,
            ),
            (
                "safety.max_sigma_without_posts_m",
                self.safety.max_sigma_without_posts_m,
            ),
            ("safety.max_entry_offset_m", self.safety.max_entry_offset_m),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "autopilot config {key} must be finite and > 0, found {v}"
                ));
            }
        }
        let non_negative = [
            ("run_out_m", self.run_out_m),
            ("safety.corridor_margin_m", self.safety.corridor_margin_m),
            (
                "safety.row_band_half_width_m",
                self.safety.row_band_half_width_m,
            ),
            (
                "safety.row_band_per_height",
                self.safety.row_band_per_height,
            ),
            ("safety.landmark_radius_m", self.safety.landmark_radius_m),
            ("safety.obstacle_clear_s", self.safety.obstacle_clear_s),
            ("safety.startup_grace_s", self.safety.startup_grace_s),
        ];
        for (key, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!(
                    "autopilot config {key} must be finite and ≥ 0, found {v}"
                ));
            }
        }
        if self.turn_speed_mps > self.vehicle.turn_speed_mps + 1e-9 {
            return Err(format!(
                "autopilot config turn_speed_mps {} exceeds the speed the turns are planned for (vehicle.turn_speed_mps {}): the steering rate could not follow their clothoids",
                self.turn_speed_mps, self.vehicle.turn_speed_mps
            ));
        }
        for (key, gain) in [
            ("side_slip_gain", self.side_slip_gain),
            ("grade_slip_gain", self.grade_slip_gain),
        ] {
            if let Some(k) = gain {
                if !(k.is_finite() && (0.0..=1.0).contains(&k)) {
                    return Err(format!(
                        "autopilot config {key} must be finite and in [0, 1], found {k}"
                    ));
                }
            }
        }
        if self.encoders.wheel_ticks_per_rev == 0 {
            return Err("autopilot config encoders.wheel_ticks_per_rev must be ≥ 1".into());
        }
        let bands = [
            ("perception.row_band_m", self.perception.row_band_m),
            ("safety.obstacle_band_m", self.safety.obstacle_band_m),
        ];
        for (key, b) in bands {
            if !(b[0].is_finite() && b[1].is_finite() && b[0] < b[1]) {
                return Err(format!(
                    "autopilot config {key} needs finite low < high, found {b:?}"
                ));
            }
        }
        if self.perception.row_every_lines == 0 || self.perception.row_max_points < 10 {
            return Err(
                "autopilot config perception.row_every_lines must be ≥ 1 and row_max_points ≥ 10"
                    .into(),
            );
        }
        if self.safety.obstacle_min_points == 0 || self.safety.obstacle_lines == 0 {
            return Err(
                "autopilot config safety.obstacle_min_points and obstacle_lines must be ≥ 1".into(),
            );
        }
        if (self.localization.wheelbase_m - self.vehicle.wheelbase_m).abs() > 1e-9 {
            return Err(format!(
                "autopilot config localization.wheelbase_m {} differs from vehicle.wheelbase_m {}",
                self.localization.wheelbase_m, self.vehicle.wheelbase_m
            ));
        }
        self.perception.rows.validate().map_err(|e| e.to_string())?;
        self.trunk_odometry.validate()?;
        Ok(())
    }
}
