//! Map-based localization on a block map: an extended Kalman filter over the planar pose
//! x = (x, y, θ) in the block frame, with covariance P (3×3), following the first paper's
//! "Autonomous Navigation" section (the vehicle corrects its pose from the taped end-of-row posts
//! when it exits or enters a row; its errors were median 15 cm lateral and 30 cm longitudinal).
//!
//! Predict, from encoder increments (the paper's model θ̇ = α·v/L, integrated with the midpoint
//! heading over the increment Δs of the drive wheel):
//!
//! Δθ = α·Δs/L,  θₘ = θ + Δθ/2,  x' = x + Δs·cos θₘ,  y' = y + Δs·sin θₘ,  θ' = θ + Δθ
//!
//! P' = F·P·Fᵀ + G·diag(q_s·|Δs|, q_θ·|Δs| + q_α·|Δθ|)·Gᵀ + q_n·|Δs|·n·nᵀ, with F = ∂x'/∂x,
//! G = ∂x'/∂(Δs, Δθ) and n = (−sin θₘ, cos θₘ, 0) the sideways slip direction: process noise
//! grows with the distance driven and the angle turned ([`LocalizerConfig`]).
//!
//! Landmark update, from range-bearing sightings of one scan group taken by a sensor at
//! s = (s_x, s_y, s_θ) in the vehicle frame: with p_s = p + R(θ)·(s_x, s_y) and d = m − p_s,
//!
//! h(x, m) = (|d|, atan2(d_y, d_x) − θ − s_θ)
//!
//! Each sighting is associated with its nearest map landmark in the Mahalanobis distance
//! d² = νᵀS⁻¹ν, S = H·P·Hᵀ + R + H_m·Σ_m·H_mᵀ (Σ_m the landmark's map covariance), and kept
//! when d² ≤ χ²₂(0.99) = 9.21 and no second landmark lies inside the gate (ambiguous); two
//! sightings claiming one landmark are both dropped. All kept sightings of the group are fused
//! in one joint update, which is refused when its NIS exceeds χ²₂ₖ(0.99). The paper corrects
//! only with two or more posts; here a single sighting is also used, but only when the next
//! nearest landmark lies beyond `single_separation_chi2` (default 50, about 7σ), so a lone
//! sighting cannot be pinned on the wrong post ([`LocalizerConfig::allow_single_landmark`]
//! switches back to the paper's rule). A sighting with two posts in its gate is still used when
//! its nearest is `ambiguity_ratio` times nearer in d² than the next and the group holds at
//! least two sightings so placed on different posts: after a long turn (a bulb turn in 3 m
//! rows leaves the heading σ at 8°) every post is in two gates, while the joint update of two
//! or more, with its NIS test, tells the placements apart.
//!
//! Row update, from a tree-row detection (`orchard_perception::rows`): the lateral offset from
//! the centre line of the current lane and the heading error relative to the rows, where lane i
//! lies between tree rows i and i + 1 ([`lanes_from_map`]). With d = ±u the lane direction
//! nearer the heading and n_d its left normal, h = (n_d·(p − a), θ − ∠d); on a bowed lane the
//! centre line stands c(s) off the chord s metres along it and turns by atan c'(s), which h
//! takes off both (sign·c(s) and atan c'(s), [`Lane::centre_offset`]); the measurement
//! covariance is diag(σ_l², σ_ψ²)/confidence plus the lane's own uncertainty from its four end
//! posts. A detection outside the χ²₂(0.99) gate of the predicted pose (the wrong lane, a
//! detection locked onto other rows) is rejected. A detection whose two rows are not the lane's
//! width apart (within `row_width_tolerance_m`: a hump of ground or a line of posts in the
//! trunk band) is ignored without counting as a rejection. When `row_reset_after` consecutive
//! detections are gated out but agree with each other (lateral innovations within
//! `row_reset_spread_m`, their mean within `row_reset_max_m` and 3°), the estimate is taken to
//! be overconfident — placed on a map a few decimetres off, or carried through a slipping turn —
//! and its covariance is widened by their mean innovation (covariance inflation) so the rows
//! are fused again instead of gated out until the filter is Lost. The posts get the same
//! treatment: when `landmark_reset_after` consecutive sighting groups are all outside the gate
//! but each within `landmark_reset_max_d2` of its nearest post, and those nearest posts are at
//! least two different ones (a lone false reflector cannot make that), the heading and
//! position are taken to be off by more than the covariance says — a turn on wet grass whose
//! yaw the encoder over-counts by 5 % leaves the heading 4-5° off after 90° — and the
//! covariance is scaled by twice the largest d² over the gate before the group is associated again;
//! the joint update's consistency test still applies.
//!
//! Trunk update, from the trunks of one scan line against the map's trunks (graph-method maps
//! hold them): each trunk is a point landmark, and the line's sightings are fused jointly
//! with the map error shared by all of them, once per metre driven ([`EkfLocalizer::update_trunks`],
//! module `trunk_fix`). Between the row ends this is the only absolute measurement along the
//! lane: the rows give the lateral offset and heading, the encoder (corrected by the trunk
//! odometry) the motion, and the trunks where along the row the vehicle is. The inner rows,
//! which the mapping drive round the block sees only near the headlands, are learned on the
//! drive: their trunks placed from one lane's sightings with that lane's pose covariance, and
//! used from the other lanes (module `trunk_learning`). The trees repeat every spacing, so a
//! sighting is matched to its nearest trunk only while the pose is certain to within half a
//! spacing; less certain than that, the line's trunks are matched as a whole along the lane
//! (their irregular spacing tells the aliases apart; [`EkfLocalizer::update_trunks`]).
//!
//! Why an EKF and not a particle filter: the vehicle starts at a known corner, so the posterior
//! is unimodal from the first step and stays so while the gates hold; the EKF costs a few
//! 3×3 products per encoder step, far within the 40 Hz budget on an embedded computer; and it
//! gives the covariance the planner and the health check need directly. A particle filter
//! would buy global localization and multimodal beliefs in the periodic block, at hundreds of
//! times the cost.
//!
//! [`Health`] turns the covariance and the run of rejected updates into `Ok`, `Degraded` or a
//! latched `Lost` with a reason, so the vehicle can stop and say why.
//!
//! Known failure cases:
//! - a whole-lane error (the estimate one lane width off, with a small covariance) is
//!   invisible to row detections, which look the same in every lane; only the posts can fix it
//!   (`tests::a_whole_lane_error_is_invisible_to_rows`);
//! - between the row ends, in a lane whose neighbouring rows the map holds no trunks of (a map
//!   made by the paper method, or the first lane driven between two inner rows, before either
//!   row has been learned from its other lane), only the rows
//!   are seen, so the longitudinal error grows with the encoder scale error until the far
//!   posts come into view (over a map without trunks the autopilot corrects the distance it
//!   predicts with from the trunks beside the lane; over one with trunks, the grade-slip
//!   model is all there is until a learned row is seen)
//!   (`tests::drives_a_lane_and_a_headland_turn_within_the_paper_errors`, bounded there);
//! - a row detector biased consistently by less than `row_reset_max_m` (a tree row leaning
//!   into the lane, a canopy cut back on one side only) is followed once the covariance is
//!   widened for it: the estimate then sits on the detected centre line, not the mapped one
//!   (`tests::consistent_row_detections_widen_an_overconfident_estimate` shows the mechanism);
//! - no global localization: a start far from the given pose, or a kidnapped vehicle, is not
//!   recovered; the gates reject everything and the health goes `Lost`
//!   (`tests::many_rejected_updates_are_lost`, `tests::lost_when_measurements_stop`).

use std::fmt;

use nalgebra::{DMatrix, DVector, Matrix2, Matrix2x3, Matrix3, Vector2, Vector3};
use orchard_core::{wrap_angle, Vec2};
use orchard_io::map::BlockMap;
use orchard_perception::rows::RowDetection;

use crate::coverage::{lanes_from_map, CoverageError, Lane};

mod cell_grid;
mod trunk_fix;
mod trunk_learning;
pub use trunk_fix::TrunkUpdate;
pub use trunk_learning::{BESIDE_LANE_MAX_M, BESIDE_LANE_MIN_M};

/// χ²₂(0.99) = −2·ln 0.01, the 99 % gate of a 2-dof innovation.
pub const CHI2_2_99: f64 = 9.210_340_371_976_184;
/// χ²₁(0.99).
const CHI2_1_99: f64 = 6.634_896_601_021_214;
/// Largest spread of the heading innovations of the row detections a covariance widening is
/// based on (rad): 1.5°.
const ROW_RESET_HEADING_SPREAD_RAD: f64 = 0.026;
/// Largest mean heading innovation the covariance is widened for (rad): 3°; a larger one is a
/// detection at a row end or in a turn, not an overconfident heading.
const ROW_RESET_MAX_HEADING_RAD: f64 = 0.052;
/// The 0.99 quantile of the standard normal distribution.
const Z_99: f64 = 2.326_347_874_040_841;
/// Shortest predicted range of a landmark that is linearised (m).
const MIN_RANGE_M: f64 = 1e-3;

/// The 0.99 quantile of χ² with `dof` degrees of freedom: exact for 1 and 2, the
/// Wilson–Hilferty approximation k·(1 − 2/(9k) + z·√(2/(9k)))³ above (within 0.5 %).
///
/// ```
/// use orchard_nav::localization::chi2_99;
/// assert!((chi2_99(2) - 9.2103).abs() < 1e-4);
/// assert!((chi2_99(4) - 13.2767).abs() < 0.05);
/// ```
pub fn chi2_99(dof: usize) -> f64 {
    match dof {
        0 => 0.0,
        1 => CHI2_1_99,
        2 => CHI2_2_99,
        k => {
            let k = k as f64;
            let a = 2.0 / (9.0 * k);
            k * (1.0 - a + Z_99 * a.sqrt()).powi(3)
        }
    }
}

/// Settings of [`EkfLocalizer`]. Defaults suit the paper's vehicle and block (wheelbase 1.9 m,
/// a drive encoder with a scale error of about 0.5 %, posts within 30 m of a lidar).
#[derive(Debug, Clone, PartialEq)]
pub struct LocalizerConfig {
    /// Wheelbase L of θ̇ = α·v/L (m). Default 1.9.
    pub wheelbase_m: f64,
    /// q_s: variance of the driven distance per metre driven (m²/m). Default 2·10⁻³, which covers
    /// a 0.5 % scale error over the 60 m of a 110 m row where no post is in view.
    pub distance_var_per_m: f64,
    /// q_n: variance of sideways slip per metre driven (m²/m). Default 10⁻⁴.
    pub lateral_var_per_m: f64,
    /// q_θ: heading variance per metre driven (rad²/m), for steering-angle noise and offset.
    /// Default 10⁻⁴ (a 0.2° steering offset on L = 1.9 m drifts about 10⁻³ rad/m).
    pub heading_var_per_m: f64,
    /// q_α: heading variance per radian turned (rad²/rad), for scale error and slip in turns.
    /// Default 5·10⁻³: 5° (1σ) over a 90° turn, the spread of the encoder's turn error on wet
    /// humped headlands (3-9 % too large on `steep`, where the wheels slip); on firm ground the
    /// turns are good to about 1 %, and the posts after the turn then simply weigh more.
    pub heading_var_per_rad: f64,
    /// Pose (x, y, yaw) of the range-bearing sensor in the vehicle frame (m, m, rad).
    pub sensor_pose: [f64; 3],
    /// σ of a sighting's range (m). Default 0.05.
    pub range_sigma_m: f64,
    /// σ of a sighting's bearing (rad). Default 0.5°.
    pub bearing_sigma_rad: f64,
    /// Association gate on d² (2 dof). Default [`CHI2_2_99`].
    pub landmark_gate_chi2: f64,
    /// Whether a scan group with a single associated sighting may correct the pose (the paper
    /// requires two). Default true.
    pub allow_single_landmark: bool,
    /// A lone sighting is used only when the next nearest landmark's d² exceeds this. Default 50.
    pub single_separation_chi2: f64,
    /// A sighting with two landmarks in its gate joins a group of two or more when its nearest
    /// is this many times nearer in d² than the next (module docs). Default 4.
    pub ambiguity_ratio: f64,
    /// σ of a row detection's lateral offset at confidence 1 (m). Default 0.05.
    pub row_lateral_sigma_m: f64,
    /// σ of a row detection's heading error at confidence 1 (rad). Default 0.02.
    pub row_heading_sigma_rad: f64,
    /// Row detections below this confidence are ignored. Default 0.1.
    pub min_row_confidence: f64,
    /// Row gate on d² (2 dof). Default [`CHI2_2_99`].
    pub row_gate_chi2: f64,
    /// Largest difference between a row detection's width and its lane's for the detection to
    /// be used (m). Default 1.0: the lane width varies by a few centimetres along a row, and a
    /// detector locked onto a hump or a line of posts reports half the width or less.
    pub row_width_tolerance_m: f64,
    /// Consecutive gated row detections, agreeing within [`Self::row_reset_spread_m`], after
    /// which the pose covariance is widened to take them (module docs). Default 5 (half a
    /// second at the default detection rate).
    pub row_reset_after: usize,
    /// Largest spread of the lateral innovations of those detections about their mean (m).
    /// Default 0.1.
    pub row_reset_spread_m: f64,
    /// Largest mean lateral innovation the covariance is widened for (m). Default 0.5, a tenth
    /// of a 5 m lane: a larger disagreement is not overconfidence but a wrong lane or a wrong
    /// detection, and stays gated until the filter is Lost.
    pub row_reset_max_m: f64,
    /// Consecutive sighting groups outside the landmark gate but within
    /// [`Self::landmark_reset_max_d2`] of their nearest posts (at least two different ones),
    /// after which the pose covariance is widened to take them (module docs). Default 6.
    pub landmark_reset_after: usize,
    /// Largest d² to the nearest post of a sighting counted towards the widening. Default 50
    /// (about 7σ): farther is clutter or a lost filter, not overconfidence.
    pub landmark_reset_max_d2: f64,
    /// Largest position 1-σ (major semi-axis) before the health is `Degraded` (m). Default 0.5.
    pub degraded_sigma_m: f64,
    /// Largest position 1-σ before the health is `Lost` (m). Default 1.0, a fifth of a 5 m lane.
    pub lost_sigma_m: f64,
    /// Largest heading 1-σ before the health is `Lost` (rad). Default 10°.
    pub lost_heading_sigma_rad: f64,
    /// Consecutive rejected updates before the health is `Degraded`. Default 5.
    pub degraded_after_rejections: usize,
    /// Consecutive rejected updates before the health is `Lost`. Default 25.
    pub lost_after_rejections: usize,
    /// A landmark update whose every sighting is farther than this (d²) from every map landmark
    /// is clutter — a sign, a vest, a reflector the map does not hold — and neither counts as
    /// a rejection nor resets the count. Default 100 (10 σ). A filter that has really drifted
    /// that far is caught by its covariance growth (`lost_sigma_m`).
    pub clutter_d2: f64,
    /// Correct the pose with the map's trunks ([`EkfLocalizer::update_trunks`]). Default true;
    /// a map without trunks changes nothing.
    pub use_trunks: bool,
    /// σ of a trunk sighting's axis, each axis in the vehicle frame (m). Default 0.03.
    pub trunk_sigma_m: f64,
    /// σ of a mapped trunk's position, each axis, shared by the trunks of one scan line (m).
    /// Default 0.08.
    pub trunk_map_sigma_m: f64,
    /// Trunk association gate on d² (2 dof). Default [`CHI2_2_99`].
    pub trunk_gate_chi2: f64,
    /// Driving between two trunk updates (m). Default 1.0.
    pub trunk_every_m: f64,
    /// Fewest associated trunks in a line for an update. Default 2.
    pub min_trunks: usize,
    /// Learn the trunks the map does not hold from the drive's own sightings in one lane and
    /// use them from the others (module `trunk_learning`). Default true; needs `use_trunks`
    /// and a map with trunks.
    pub learn_trunks: bool,
}

impl Default for LocalizerConfig {
    fn default() -> Self {
        LocalizerConfig {
            wheelbase_m: 1.9,
            distance_var_per_m: 2e-3,
            lateral_var_per_m: 1e-4,
            heading_var_per_m: 1e-4,
            heading_var_per_rad: 5e-3,
            sensor_pose: [0.0; 3],
            range_sigma_m: 0.05,
            bearing_sigma_rad: 0.5f64.to_radians(),
            landmark_gate_chi2: CHI2_2_99,
            allow_single_landmark: true,
            single_separation_chi2: 50.0,
            ambiguity_ratio: 4.0,
            row_lateral_sigma_m: 0.05,
            row_heading_sigma_rad: 0.02,
            min_row_confidence: 0.1,
            row_gate_chi2: CHI2_2_99,
            row_width_tolerance_m: 1.0,
            row_reset_after: 5,
            landmark_reset_after: 6,
            landmark_reset_max_d2: 50.0,
            row_reset_spread_m: 0.1,
            row_reset_max_m: 0.5,
            degraded_sigma_m: 0.5,
            lost_sigma_m: 1.0,
            lost_heading_sigma_rad: 10f64.to_radians(),
            degraded_after_rejections: 5,
            lost_after_rejections: 25,
            clutter_d2: 100.0,
            use_trunks: true,
            trunk_sigma_m: 0.03,
            trunk_map_sigma_m: 0.08,
            trunk_gate_chi2: CHI2_2_99,
            trunk_every_m: 1.0,
            min_trunks: 2,
            learn_trunks: true,
        }
    }
}

impl LocalizerConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), LocalizationError> {
        let bad = |key: &'static str, message: String| {
            Err(LocalizationError::InvalidConfig { key, message })
        };
        let positive = [
            ("wheelbase_m", self.wheelbase_m),
            ("range_sigma_m", self.range_sigma_m),
            ("bearing_sigma_rad", self.bearing_sigma_rad),
            ("landmark_gate_chi2", self.landmark_gate_chi2),
            ("clutter_d2", self.clutter_d2),
            ("single_separation_chi2", self.single_separation_chi2),
            ("ambiguity_ratio", self.ambiguity_ratio),
            ("row_lateral_sigma_m", self.row_lateral_sigma_m),
            ("row_heading_sigma_rad", self.row_heading_sigma_rad),
            ("row_gate_chi2", self.row_gate_chi2),
            ("landmark_reset_max_d2", self.landmark_reset_max_d2),
            ("row_width_tolerance_m", self.row_width_tolerance_m),
            ("row_reset_spread_m", self.row_reset_spread_m),
            ("row_reset_max_m", self.row_reset_max_m),
            ("degraded_sigma_m", self.degraded_sigma_m),
            ("lost_sigma_m", self.lost_sigma_m),
            ("lost_heading_sigma_rad", self.lost_heading_sigma_rad),
            ("trunk_sigma_m", self.trunk_sigma_m),
            ("trunk_map_sigma_m", self.trunk_map_sigma_m),
            ("trunk_gate_chi2", self.trunk_gate_chi2),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(key, format!("must be finite and > 0, found {v}"));
            }
        }
        let non_negative = [
            ("distance_var_per_m", self.distance_var_per_m),
            ("lateral_var_per_m", self.lateral_var_per_m),
            ("heading_var_per_m", self.heading_var_per_m),
            ("heading_var_per_rad", self.heading_var_per_rad),
            ("trunk_every_m", self.trunk_every_m),
        ];
        for (key, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return bad(key, format!("must be finite and ≥ 0, found {v}"));
            }
        }
        if self.sensor_pose.iter().any(|v| !v.is_finite()) {
            return bad(
                "sensor_pose",
                format!("must be finite, found {:?}", self.sensor_pose),
            );
        }
        if !(0.0..=1.0).contains(&self.min_row_confidence) {
            return bad(
                "min_row_confidence",
                format!("must lie in [0, 1], found {}", self.min_row_confidence),
            );
        }
        if self.degraded_sigma_m > self.lost_sigma_m {
            return bad(
                "degraded_sigma_m",
                format!(
                    "{} exceeds lost_sigma_m {}",
                    self.degraded_sigma_m, self.lost_sigma_m
                ),
            );
        }
        if self.lost_after_rejections == 0
            || self.degraded_after_rejections > self.lost_after_rejections
        {
            return bad(
                "lost_after_rejections",
                format!(
                    "must be ≥ 1 and ≥ degraded_after_rejections ({}), found {}",
                    self.degraded_after_rejections, self.lost_after_rejections
                ),
            );
        }
        if self.ambiguity_ratio.is_nan() || self.ambiguity_ratio < 1.0 {
            return bad(
                "ambiguity_ratio",
                format!(
                    "must be ≥ 1 (the nearest post at least as near as the next), found {}",
                    self.ambiguity_ratio
                ),
            );
        }
        if self.landmark_reset_after == 0 {
            return bad("landmark_reset_after", "must be ≥ 1, found 0".into());
        }
        if self.row_reset_after == 0 {
            return bad("row_reset_after", "must be ≥ 1, found 0".into());
        }
        if self.min_trunks == 0 {
            return bad("min_trunks", "must be ≥ 1, found 0".into());
        }
        Ok(())
    }
}

/// A pose estimate in the block frame with its covariance (order x, y, θ; m and rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseEstimate {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading θ in (−π, π] (rad).
    pub theta: f64,
    /// Covariance of (x, y, θ).
    pub covariance: Matrix3<f64>,
}

impl PoseEstimate {
    /// A pose with a diagonal covariance of the given 1-σ values.
    pub fn new(x: f64, y: f64, theta: f64, sigma_xy_m: f64, sigma_theta_rad: f64) -> Self {
        let (a, b) = (sigma_xy_m * sigma_xy_m, sigma_theta_rad * sigma_theta_rad);
        PoseEstimate {
            x,
            y,
            theta,
            covariance: Matrix3::from_diagonal(&Vector3::new(a, a, b)),
        }
    }

    /// Position (m).
    pub fn position(&self) -> Vec2 {
        Vec2::new(self.x, self.y)
    }

    /// Major semi-axis of the 1-σ position ellipse (m).
    pub fn position_sigma_m(&self) -> f64 {
        let c = &self.covariance;
        let (a, b, d) = (c[(0, 0)], c[(0, 1)], c[(1, 1)]);
        (0.5 * (a + d) + (0.25 * (a - d) * (a - d) + b * b).sqrt())
            .max(0.0)
            .sqrt()
    }

    /// Heading 1-σ (rad).
    pub fn heading_sigma_rad(&self) -> f64 {
        self.covariance[(2, 2)].max(0.0).sqrt()
    }

    /// 1-σ of the position along and across `direction` (e.g. a lane's).
    pub fn sigma_along_across(&self, direction: Vec2) -> AlongAcross {
        let u = direction.normalize();
        let n = Vec2::new(-u.y, u.x);
        let c = self.covariance.fixed_view::<2, 2>(0, 0).into_owned();
        AlongAcross {
            longitudinal_m: u.dot(&(c * u)).max(0.0).sqrt(),
            lateral_m: n.dot(&(c * n)).max(0.0).sqrt(),
        }
    }
}

/// A vector split along a direction (longitudinal) and across it (lateral, positive to its left).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlongAcross {
    /// Component along the direction (m).
    pub longitudinal_m: f64,
    /// Component across it, positive to the left (m).
    pub lateral_m: f64,
}

/// Splits `offset` (e.g. estimate − truth) into its components along and across `direction`,
/// for the paper's longitudinal and lateral errors.
///
/// ```
/// use orchard_core::Vec2;
/// use orchard_nav::localization::along_across;
/// // A lane running toward −x: 0.3 m behind and 0.1 m to the right of the truth.
/// let e = along_across(Vec2::new(0.3, 0.1), Vec2::new(-2.0, 0.0));
/// assert!((e.longitudinal_m + 0.3).abs() < 1e-12 && (e.lateral_m + 0.1).abs() < 1e-12);
/// ```
pub fn along_across(offset: Vec2, direction: Vec2) -> AlongAcross {
    let u = direction.normalize();
    AlongAcross {
        longitudinal_m: u.dot(&offset),
        lateral_m: u.x * offset.y - u.y * offset.x,
    }
}

/// A range-bearing sighting of a landmark in the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sighting {
    /// Range from the sensor (m).
    pub range_m: f64,
    /// Bearing from the sensor's x axis, counter-clockwise (rad).
    pub bearing_rad: f64,
}

/// A tree-row detection as the localizer uses it (vehicle frame, see `RowDetection`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowObservation {
    /// Signed distance of the vehicle from the lane's centre line, positive when it is left of it
    /// (m).
    pub lateral_offset_m: f64,
    /// Vehicle heading minus row direction, positive when it points left of the rows (rad).
    pub heading_error_rad: f64,
    /// Detection confidence in [0, 1].
    pub confidence: f64,
    /// Distance between the two detected rows (m), when the detector reports it.
    pub row_width_m: Option<f64>,
}

impl From<&RowDetection> for RowObservation {
    fn from(d: &RowDetection) -> Self {
        RowObservation {
            lateral_offset_m: d.lateral_offset_m,
            heading_error_rad: d.heading_error_rad,
            confidence: d.confidence,
            row_width_m: Some(d.row_width_m),
        }
    }
}

/// Why a measurement did not correct the pose.
#[derive(Debug, Clone, PartialEq)]
pub enum Rejection {
    /// No map landmark within the gate; the nearest id and its d², if any.
    NoLandmarkInGate {
        /// Nearest landmark id and d².
        nearest: Option<(usize, f64)>,
    },
    /// Two map landmarks within the gate.
    Ambiguous {
        /// The two nearest ids.
        ids: [usize; 2],
        /// Their d².
        d2: [f64; 2],
    },
    /// Another sighting of the same scan group claims the same landmark.
    Contested {
        /// The landmark id.
        landmark: usize,
    },
    /// A lone sighting while single-landmark updates are disabled.
    SingleDisabled,
    /// A lone sighting whose next nearest landmark is too close in d².
    SingleNotSeparated {
        /// The associated landmark id.
        landmark: usize,
        /// d² of the next nearest landmark.
        next_d2: f64,
    },
    /// The joint update of the group fails its χ²₂ₖ(0.99) consistency test.
    GroupInconsistent {
        /// Normalised innovation squared of the group.
        nis: f64,
        /// The bound.
        bound: f64,
    },
    /// The innovation covariance is not positive definite.
    Singular,
    /// The predicted position lies in no lane.
    NotInLane,
    /// Row detection confidence below the minimum.
    LowConfidence {
        /// The confidence.
        confidence: f64,
    },
    /// The two detected rows are not as far apart as the lane's rows: the detector locked onto
    /// something else (a hump of ground in the trunk band, a row-end line of posts).
    RowWidth {
        /// Detected width (m).
        width: f64,
        /// The lane's width (m).
        expected: f64,
    },
    /// Row detection outside the gate of the predicted pose.
    RowGate {
        /// The lane of the predicted pose.
        lane: usize,
        /// d² of the detection.
        d2: f64,
        /// The gate.
        bound: f64,
    },
}

impl fmt::Display for Rejection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Rejection::NoLandmarkInGate {
                nearest: Some((id, d2)),
            } => write!(f, "no landmark in the gate (nearest {id} at d² {d2:.1})"),
            Rejection::NoLandmarkInGate { nearest: None } => write!(f, "no landmark in the gate"),
            Rejection::Ambiguous { ids, d2 } => write!(
                f,
                "ambiguous: landmarks {} and {} both in the gate (d² {:.1}, {:.1})",
                ids[0], ids[1], d2[0], d2[1]
            ),
            Rejection::Contested { landmark } => {
                write!(f, "two sightings claim landmark {landmark}")
            }
            Rejection::SingleDisabled => {
                write!(f, "a single landmark while single-landmark updates are off")
            }
            Rejection::SingleNotSeparated { landmark, next_d2 } => write!(
                f,
                "single landmark {landmark} not separated (next at d² {next_d2:.1})"
            ),
            Rejection::GroupInconsistent { nis, bound } => {
                write!(f, "scan group inconsistent (NIS {nis:.1} > {bound:.1})")
            }
            Rejection::Singular => write!(f, "innovation covariance not positive definite"),
            Rejection::NotInLane => write!(f, "predicted pose in no lane"),
            Rejection::LowConfidence { confidence } => {
                write!(f, "row confidence {confidence:.2} too low")
            }
            Rejection::RowWidth { width, expected } => write!(
                f,
                "detected rows {width:.2} m apart, the lane's are {expected:.2} m"
            ),
            Rejection::RowGate { lane, d2, bound } => write!(
                f,
                "row detection inconsistent with lane {lane} (d² {d2:.1} > {bound:.1})"
            ),
        }
    }
}

/// A sighting used in a landmark update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Association {
    /// Index of the sighting in the scan group.
    pub sighting: usize,
    /// Map landmark id.
    pub landmark: usize,
    /// Its d² before the update.
    pub d2: f64,
}

/// What a landmark update did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LandmarkUpdate {
    /// Sightings fused into the pose, in sighting order.
    pub used: Vec<Association>,
    /// Sightings not used and why, in sighting order.
    pub rejected: Vec<(usize, Rejection)>,
    /// Normalised innovation squared of the joint update, when one was computed.
    pub nis: Option<f64>,
}

impl LandmarkUpdate {
    /// Whether the pose was corrected.
    pub fn applied(&self) -> bool {
        !self.used.is_empty()
    }
}

/// What a row update did.
#[derive(Debug, Clone, PartialEq)]
pub struct RowUpdate {
    /// The lane of the predicted pose, if any.
    pub lane: Option<usize>,
    /// d² of the detection, when computed.
    pub d2: Option<f64>,
    /// Why it was not used; `None` when the pose was corrected.
    pub rejection: Option<Rejection>,
}

impl RowUpdate {
    /// Whether the pose was corrected.
    pub fn applied(&self) -> bool {
        self.rejection.is_none()
    }
}

/// Whether the estimate can be trusted.
#[derive(Debug, Clone, PartialEq)]
pub enum Health {
    /// Within limits.
    Ok,
    /// Usable, but the covariance or the run of rejected updates approaches the limits.
    Degraded {
        /// Why.
        reason: String,
    },
    /// Not usable: the vehicle must stop. Latched until [`EkfLocalizer::reinitialize`].
    Lost {
        /// Why.
        reason: String,
    },
}

impl Health {
    /// The reason, unless `Ok`.
    pub fn reason(&self) -> Option<&str> {
        match self {
            Health::Ok => None,
            Health::Degraded { reason } | Health::Lost { reason } => Some(reason),
        }
    }

    /// Whether the vehicle must stop.
    pub fn is_lost(&self) -> bool {
        matches!(self, Health::Lost { .. })
    }
}

/// Why an input was refused; the localizer state is unchanged.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LocalizationError {
    /// A configuration field is out of range.
    #[error("localizer config {key}: {message}")]
    InvalidConfig {
        /// The field.
        key: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The map has no usable lanes or a landmark has a bad covariance.
    #[error("block map: {0}")]
    Map(String),
    /// An input is NaN or infinite.
    #[error("{input} is not finite: {value}")]
    NonFinite {
        /// Which input, e.g. `sighting[2].range_m`.
        input: String,
        /// Its value.
        value: f64,
    },
    /// An input is finite but out of range.
    #[error("{input} out of range: {message}")]
    OutOfRange {
        /// Which input.
        input: String,
        /// What is wrong.
        message: String,
    },
}

impl From<CoverageError> for LocalizationError {
    fn from(e: CoverageError) -> Self {
        LocalizationError::Map(e.to_string())
    }
}

fn finite(input: impl FnOnce() -> String, value: f64) -> Result<f64, LocalizationError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(LocalizationError::NonFinite {
            input: input(),
            value,
        })
    }
}

/// A map landmark as the filter uses it.
#[derive(Debug, Clone, Copy)]
struct Landmark {
    id: usize,
    position: Vector2<f64>,
    covariance: Matrix2<f64>,
}

/// A lane with the covariances of its two end midpoints (from its four posts).
#[derive(Debug, Clone, Copy)]
struct LaneGeometry {
    lane: Lane,
    start_cov: Matrix2<f64>,
    end_cov: Matrix2<f64>,
}

/// The EKF localizer (module docs).
#[derive(Debug, Clone)]
pub struct EkfLocalizer {
    cfg: LocalizerConfig,
    landmarks: Vec<Landmark>,
    lanes: Vec<LaneGeometry>,
    x: Vector3<f64>,
    p: Matrix3<f64>,
    since_fix_m: f64,
    rejections: usize,
    last_rejection: Option<String>,
    lost: Option<String>,
    /// Innovations (lateral, heading) of the row detections gated out since the last accepted
    /// row update, in the lane's frame.
    gated_rows: Vec<Vector2<f64>>,
    /// The last (at most `landmark_reset_after`) consecutive sighting groups gated out near
    /// posts: their nearest post ids and largest d².
    near_misses: Vec<(Vec<usize>, f64)>,
    /// The map's trunks ([`EkfLocalizer::update_trunks`]).
    trunks: trunk_fix::TrunkIndex,
    /// The trunks learned on the drive ([`EkfLocalizer::learned_trunks`]).
    learned: trunk_learning::LearnedTrunks,
    /// Driving since the last trunk update (m).
    since_trunks_m: f64,
}

impl EkfLocalizer {
    /// A localizer on `map` starting from `initial` (the known start corner).
    pub fn new(
        map: &BlockMap,
        cfg: LocalizerConfig,
        initial: PoseEstimate,
    ) -> Result<Self, LocalizationError> {
        cfg.validate()?;
        let mut landmarks = Vec::with_capacity(map.landmarks.len());
        for l in &map.landmarks {
            let [a, b, c] = l.covariance_m2;
            if ![a, b, c, l.position_m[0], l.position_m[1]]
                .iter()
                .all(|v| v.is_finite())
                || a < 0.0
                || c < 0.0
                || a * c - b * b < -1e-12
            {
                return Err(LocalizationError::Map(format!("landmark {}: position or covariance not finite and positive semi-definite ({:?}, {:?})", l.id, l.position_m, l.covariance_m2)));
            }
            landmarks.push(Landmark {
                id: l.id,
                position: Vector2::new(l.position_m[0], l.position_m[1]),
                covariance: Matrix2::new(a, b, b, c),
            });
        }
        let mut rows: Vec<_> = map.rows.iter().collect();
        rows.sort_by_key(|r| r.index);
        let cov = |id: usize| {
            landmarks
                .iter()
                .find(|l| l.id == id)
                .map(|l| l.covariance)
                .unwrap_or_else(Matrix2::zeros)
        };
        let lanes = lanes_from_map(map)?
            .into_iter()
            .map(|lane| {
                let (r0, r1) = (rows[lane.index], rows[lane.index + 1]);
                LaneGeometry {
                    lane,
                    start_cov: (cov(r0.start_landmark) + cov(r1.start_landmark)) / 4.0,
                    end_cov: (cov(r0.end_landmark) + cov(r1.end_landmark)) / 4.0,
                }
            })
            .collect();
        let trunks = trunk_fix::TrunkIndex::from_map(map)?;
        let mut loc = EkfLocalizer {
            cfg,
            landmarks,
            lanes,
            x: Vector3::zeros(),
            p: Matrix3::zeros(),
            since_fix_m: 0.0,
            rejections: 0,
            last_rejection: None,
            lost: None,
            gated_rows: Vec::new(),
            near_misses: Vec::new(),
            trunks,
            learned: Default::default(),
            since_trunks_m: f64::INFINITY,
        };
        loc.reinitialize(initial)?;
        Ok(loc)
    }

    /// Restarts from `pose` (e.g. after an operator placed the vehicle at a corner); clears a
    /// latched `Lost`.
    pub fn reinitialize(&mut self, pose: PoseEstimate) -> Result<(), LocalizationError> {
        for (i, v) in [pose.x, pose.y, pose.theta]
            .into_iter()
            .chain(pose.covariance.iter().copied())
            .enumerate()
        {
            finite(
                || {
                    if i < 3 {
                        ["pose.x", "pose.y", "pose.theta"][i].to_string()
                    } else {
                        format!("pose.covariance[{}]", i - 3)
                    }
                },
                v,
            )?;
        }
        let c = 0.5 * (pose.covariance + pose.covariance.transpose());
        if c.cholesky().is_none() {
            return Err(LocalizationError::OutOfRange {
                input: "pose.covariance".into(),
                message: "not positive definite".into(),
            });
        }
        self.x = Vector3::new(pose.x, pose.y, wrap_angle(pose.theta));
        self.p = c;
        self.since_fix_m = 0.0;
        self.rejections = 0;
        self.last_rejection = None;
        self.lost = None;
        self.gated_rows.clear();
        self.near_misses.clear();
        self.refresh_health();
        Ok(())
    }

    /// The settings.
    pub fn config(&self) -> &LocalizerConfig {
        &self.cfg
    }

    /// The current pose and covariance.
    pub fn estimate(&self) -> PoseEstimate {
        PoseEstimate {
            x: self.x[0],
            y: self.x[1],
            theta: self.x[2],
            covariance: self.p,
        }
    }

    /// The lanes of the map.
    pub fn lanes(&self) -> impl Iterator<Item = &Lane> {
        self.lanes.iter().map(|g| &g.lane)
    }

    /// The lane containing `p`: between its two row-end lines and within half its width of the
    /// centre line.
    pub fn lane_at(&self, p: Vec2) -> Option<&Lane> {
        self.lane_index_at(p).map(|i| &self.lanes[i].lane)
    }

    fn lane_index_at(&self, p: Vec2) -> Option<usize> {
        self.lanes.iter().position(|g| {
            let l = &g.lane;
            let (u, len) = ((l.end - l.start).normalize(), (l.end - l.start).norm());
            let q = p - l.start;
            let t = u.dot(&q);
            let lat = u.x * q.y - u.y * q.x;
            (0.0..=len).contains(&t) && lat.abs() <= 0.5 * l.width_m
        })
    }

    /// Distance driven since the last accepted update (m).
    pub fn distance_since_fix_m(&self) -> f64 {
        self.since_fix_m
    }

    /// The health of the estimate (module docs).
    pub fn health(&self) -> Health {
        if let Some(reason) = &self.lost {
            return Health::Lost {
                reason: reason.clone(),
            };
        }
        let est = self.estimate();
        if est.position_sigma_m() > self.cfg.degraded_sigma_m {
            return Health::Degraded {
                reason: format!(
                    "position 1-sigma {:.2} m exceeds {:.2} m, {:.1} m since the last fix",
                    est.position_sigma_m(),
                    self.cfg.degraded_sigma_m,
                    self.since_fix_m
                ),
            };
        }
        if self.rejections >= self.cfg.degraded_after_rejections {
            return Health::Degraded {
                reason: format!(
                    "{} consecutive updates rejected, last: {}",
                    self.rejections,
                    self.last_rejection.as_deref().unwrap_or("?")
                ),
            };
        }
        Health::Ok
    }

    fn refresh_health(&mut self) {
        if self.lost.is_some() {
            return;
        }
        let est = self.estimate();
        let (s, sh) = (est.position_sigma_m(), est.heading_sigma_rad());
        self.lost = if s > self.cfg.lost_sigma_m {
            Some(format!(
                "position 1-sigma {s:.2} m exceeds the {:.2} m limit, {:.1} m since the last fix",
                self.cfg.lost_sigma_m, self.since_fix_m
            ))
        } else if sh > self.cfg.lost_heading_sigma_rad {
            Some(format!(
                "heading 1-sigma {:.1}° exceeds the {:.1}° limit, {:.1} m since the last fix",
                sh.to_degrees(),
                self.cfg.lost_heading_sigma_rad.to_degrees(),
                self.since_fix_m
            ))
        } else if self.rejections >= self.cfg.lost_after_rejections {
            Some(format!(
                "{} consecutive updates rejected, last: {}",
                self.rejections,
                self.last_rejection.as_deref().unwrap_or("?")
            ))
        } else {
            None
        };
    }

    fn record(&mut self, accepted: bool, rejection: Option<&Rejection>) {
        if accepted {
            self.rejections = 0;
            self.since_fix_m = 0.0;
        } else {
            self.rejections += 1;
            self.last_rejection = rejection.map(|r| r.to_string());
        }
        self.refresh_health();
    }

    /// Predicts over one encoder increment: `distance_m` driven by the drive wheel (negative when
    /// reversing) at steering angle `steer_rad` (module docs).
    pub fn predict(&mut self, distance_m: f64, steer_rad: f64) -> Result<(), LocalizationError> {
        self.predict_with_distance_var(distance_m, steer_rad, self.cfg.distance_var_per_m)
    }

    /// [`Self::predict`] with q_s = `distance_var_per_m` for this increment in place of
    /// [`LocalizerConfig::distance_var_per_m`] (e.g. while the encoder scale is estimated online
    /// and the distance known better than the default assumes).
    pub fn predict_with_distance_var(
        &mut self,
        distance_m: f64,
        steer_rad: f64,
        distance_var_per_m: f64,
    ) -> Result<(), LocalizationError> {
        self.predict_with_side_slip(distance_m, steer_rad, distance_var_per_m, 0.0)
    }

    /// [`Self::predict_with_distance_var`] with the vehicle also moved `lateral_m` sideways
    /// (positive to its left) over the increment: the side slip on a cross slope that the
    /// encoders do not see (`orchard_mapping::attitude`, "Side slip").
    pub fn predict_with_side_slip(
        &mut self,
        distance_m: f64,
        steer_rad: f64,
        distance_var_per_m: f64,
        lateral_m: f64,
    ) -> Result<(), LocalizationError> {
        let ds = finite(|| "distance_m".into(), distance_m)?;
        let lat = finite(|| "lateral_m".into(), lateral_m)?;
        let qs = finite(|| "distance_var_per_m".into(), distance_var_per_m)?;
        if qs < 0.0 {
            return Err(LocalizationError::OutOfRange {
                input: "distance_var_per_m".into(),
                message: format!("{qs} < 0"),
            });
        }
        let steer = finite(|| "steer_rad".into(), steer_rad)?;
        if steer.abs() >= std::f64::consts::FRAC_PI_2 {
            return Err(LocalizationError::OutOfRange {
                input: "steer_rad".into(),
                message: format!("|{steer}| ≥ π/2"),
            });
        }
        let c = &self.cfg;
        let dth = steer * ds / c.wheelbase_m;
        let tm = self.x[2] + 0.5 * dth;
        let (co, si) = (tm.cos(), tm.sin());
        let f = Matrix3::new(
            1.0,
            0.0,
            -ds * si - lat * co,
            0.0,
            1.0,
            ds * co - lat * si,
            0.0,
            0.0,
            1.0,
        );
        let g = nalgebra::Matrix3x2::new(co, -0.5 * ds * si, si, 0.5 * ds * co, 0.0, 1.0);
        let a = ds.abs();
        let qu = Matrix2::new(
            qs * a,
            0.0,
            0.0,
            c.heading_var_per_m * a + c.heading_var_per_rad * dth.abs(),
        );
        let n = Vector3::new(-si, co, 0.0);
        self.p = f * self.p * f.transpose()
            + g * qu * g.transpose()
            + n * n.transpose() * (c.lateral_var_per_m * a);
        self.p = 0.5 * (self.p + self.p.transpose());
        self.x = Vector3::new(
            self.x[0] + ds * co - lat * si,
            self.x[1] + ds * si + lat * co,
            wrap_angle(self.x[2] + dth),
        );
        self.since_fix_m += a;
        self.since_trunks_m += a;
        self.refresh_health();
        Ok(())
    }

    /// The sighting of landmark `id` predicted from the current estimate, if the landmark exists
    /// and is not at the sensor.
    pub fn predicted_sighting(&self, id: usize) -> Option<Sighting> {
        let l = self.landmarks.iter().find(|l| l.id == id)?;
        let (h, _, _) = self.observe(&l.position)?;
        Some(Sighting {
            range_m: h[0],
            bearing_rad: h[1],
        })
    }

    /// h(x, m) and its Jacobians in the state and in the landmark position.
    fn observe(&self, m: &Vector2<f64>) -> Option<(Vector2<f64>, Matrix2x3<f64>, Matrix2<f64>)> {
        let [sx, sy, sth] = self.cfg.sensor_pose;
        let (c, s) = (self.x[2].cos(), self.x[2].sin());
        let ps = Vector2::new(self.x[0] + c * sx - s * sy, self.x[1] + s * sx + c * sy);
        let dps_dth = Vector2::new(-s * sx - c * sy, c * sx - s * sy);
        let d = m - ps;
        let r2 = d.norm_squared();
        let r = r2.sqrt();
        if r < MIN_RANGE_M {
            return None;
        }
        let h = Vector2::new(r, wrap_angle(d.y.atan2(d.x) - self.x[2] - sth));
        // ∂r/∂d = dᵀ/r, ∂β/∂d = (−d_y, d_x)/r²; ∂d/∂p = −I, ∂d/∂θ = −∂p_s/∂θ.
        let dr = Vector2::new(d.x / r, d.y / r);
        let db = Vector2::new(-d.y / r2, d.x / r2);
        let hx = Matrix2x3::new(
            -dr.x,
            -dr.y,
            -dr.dot(&dps_dth),
            -db.x,
            -db.y,
            -db.dot(&dps_dth) - 1.0,
        );
        let hm = Matrix2::new(dr.x, dr.y, db.x, db.y);
        Some((h, hx, hm))
    }

    /// NIS, state correction and updated covariance of a measurement with Jacobian `h`,
    /// innovation `nu` and covariance `r` (Joseph form); `None` if S is not positive definite.
    fn kalman(
        &self,
        h: &DMatrix<f64>,
        nu: &DVector<f64>,
        r: &DMatrix<f64>,
    ) -> Option<(f64, Vector3<f64>, Matrix3<f64>)> {
        let p = DMatrix::from_column_slice(3, 3, self.p.as_slice());
        let s = h * &p * h.transpose() + r;
        let chol = s.clone().cholesky()?;
        let nis = nu.dot(&chol.solve(nu));
        // K = P·Hᵀ·S⁻¹ = (S⁻¹·H·P)ᵀ.
        let k = chol.solve(&(h * &p)).transpose();
        let dx = &k * nu;
        let ikh = DMatrix::identity(3, 3) - &k * h;
        let pn = &ikh * &p * ikh.transpose() + &k * r * k.transpose();
        let pn = Matrix3::from_fn(|i, j| 0.5 * (pn[(i, j)] + pn[(j, i)]));
        Some((nis, Vector3::new(dx[0], dx[1], dx[2]), pn))
    }

    fn apply(&mut self, dx: Vector3<f64>, p: Matrix3<f64>) {
        self.x = Vector3::new(
            self.x[0] + dx[0],
            self.x[1] + dx[1],
            wrap_angle(self.x[2] + dx[2]),
        );
        self.p = p;
    }

    /// Corrects the pose with the landmark sightings of one scan group (module docs): each is
    /// associated by nearest neighbour within the gate, and the unambiguous ones are fused in
    /// one joint update. An empty group changes nothing.
    pub fn update_landmarks(
        &mut self,
        sightings: &[Sighting],
    ) -> Result<LandmarkUpdate, LocalizationError> {
        let out = self.associate_and_fuse(sightings)?;
        let near: Vec<(usize, f64)> = out
            .rejected
            .iter()
            .filter_map(|(_, r)| match r {
                Rejection::NoLandmarkInGate {
                    nearest: Some((id, d2)),
                } if *d2 <= self.cfg.landmark_reset_max_d2 => Some((*id, *d2)),
                _ => None,
            })
            .collect();
        if out.applied() || near.len() < out.rejected.len() || near.is_empty() {
            self.near_misses.clear();
            return Ok(out);
        }
        let after = self.cfg.landmark_reset_after;
        if self.near_misses.len() == after {
            self.near_misses.remove(0);
        }
        self.near_misses.push((
            near.iter().map(|n| n.0).collect(),
            near.iter().fold(0.0, |m, n| m.max(n.1)),
        ));
        if self.near_misses.len() < after {
            return Ok(out);
        }
        let recent = &self.near_misses[..];
        let mut ids: Vec<usize> = recent.iter().flat_map(|m| m.0.iter().copied()).collect();
        ids.sort_unstable();
        ids.dedup();
        if ids.len() < 2 {
            return Ok(out);
        }
        let worst = recent.iter().fold(0.0, |m: f64, r| m.max(r.1));
        self.p *= 2.0 * worst / self.cfg.landmark_gate_chi2;
        self.near_misses.clear();
        self.associate_and_fuse(sightings)
    }

    /// The association and joint update of [`Self::update_landmarks`] (module docs).
    fn associate_and_fuse(
        &mut self,
        sightings: &[Sighting],
    ) -> Result<LandmarkUpdate, LocalizationError> {
        for (i, s) in sightings.iter().enumerate() {
            finite(|| format!("sighting[{i}].range_m"), s.range_m)?;
            finite(|| format!("sighting[{i}].bearing_rad"), s.bearing_rad)?;
            if s.range_m <= 0.0 {
                return Err(LocalizationError::OutOfRange {
                    input: format!("sighting[{i}].range_m"),
                    message: format!("{} ≤ 0", s.range_m),
                });
            }
        }
        let mut out = LandmarkUpdate::default();
        if sightings.is_empty() {
            return Ok(out);
        }
        let rm = Matrix2::new(
            self.cfg.range_sigma_m.powi(2),
            0.0,
            0.0,
            self.cfg.bearing_sigma_rad.powi(2),
        );
        let p = self.p;
        // Per sighting: (landmark index, d², next d², innovation, Hx, R_total).
        type Candidate = (usize, f64, f64, Vector2<f64>, Matrix2x3<f64>, Matrix2<f64>);
        let mut tentative: Vec<(usize, Candidate)> = Vec::new();
        // Sightings placed on their nearest post by the ratio test, with the rejection they
        // get when no other sighting of the group joins them.
        let mut resolved: Vec<(usize, Rejection)> = Vec::new();
        for (i, s) in sightings.iter().enumerate() {
            let mut cands: Vec<Candidate> = self
                .landmarks
                .iter()
                .enumerate()
                .filter_map(|(k, l)| {
                    let (h, hx, hm) = self.observe(&l.position)?;
                    let r = rm + hm * l.covariance * hm.transpose();
                    let nu = Vector2::new(s.range_m - h[0], wrap_angle(s.bearing_rad - h[1]));
                    let sinv = (hx * p * hx.transpose() + r).try_inverse()?;
                    Some((k, nu.dot(&(sinv * nu)), f64::INFINITY, nu, hx, r))
                })
                .collect();
            cands.sort_by(|a, b| {
                a.1.total_cmp(&b.1)
                    .then(self.landmarks[a.0].id.cmp(&self.landmarks[b.0].id))
            });
            let gate = self.cfg.landmark_gate_chi2;
            match cands.as_slice() {
                [] => out
                    .rejected
                    .push((i, Rejection::NoLandmarkInGate { nearest: None })),
                [a, ..] if a.1 > gate => out.rejected.push((
                    i,
                    Rejection::NoLandmarkInGate {
                        nearest: Some((self.landmarks[a.0].id, a.1)),
                    },
                )),
                [a, b, ..] if b.1 <= gate && a.1 * self.cfg.ambiguity_ratio <= b.1 => {
                    resolved.push((
                        i,
                        Rejection::Ambiguous {
                            ids: [self.landmarks[a.0].id, self.landmarks[b.0].id],
                            d2: [a.1, b.1],
                        },
                    ));
                    tentative.push((i, (a.0, a.1, b.1, a.3, a.4, a.5)));
                }
                [a, b, ..] if b.1 <= gate => out.rejected.push((
                    i,
                    Rejection::Ambiguous {
                        ids: [self.landmarks[a.0].id, self.landmarks[b.0].id],
                        d2: [a.1, b.1],
                    },
                )),
                [a, rest @ ..] => tentative.push((
                    i,
                    (
                        a.0,
                        a.1,
                        rest.first().map_or(f64::INFINITY, |b| b.1),
                        a.3,
                        a.4,
                        a.5,
                    ),
                )),
            }
        }
        // Two sightings claiming one landmark: drop both.
        let claims =
            |k: usize, t: &[(usize, Candidate)]| t.iter().filter(|(_, c)| c.0 == k).count();
        let (keep, contested): (Vec<_>, Vec<_>) = tentative
            .iter()
            .cloned()
            .partition(|(_, c)| claims(c.0, &tentative) == 1);
        for (i, c) in contested {
            out.rejected.push((
                i,
                Rejection::Contested {
                    landmark: self.landmarks[c.0].id,
                },
            ));
        }
        let mut keep = keep;
        // A sighting placed by the ratio test needs another sighting on a different post.
        if keep.len() < 2 {
            let placed = |i: &usize| {
                resolved
                    .iter()
                    .find(|(j, _)| j == i)
                    .map(|(_, r)| r.clone())
            };
            for (i, _) in &keep {
                if let Some(r) = placed(i) {
                    out.rejected.push((*i, r));
                }
            }
            keep.retain(|(i, _)| placed(i).is_none());
        }
        if let [(i, c)] = keep.as_slice() {
            let reason = if !self.cfg.allow_single_landmark {
                Some(Rejection::SingleDisabled)
            } else if c.2 <= self.cfg.single_separation_chi2 {
                Some(Rejection::SingleNotSeparated {
                    landmark: self.landmarks[c.0].id,
                    next_d2: c.2,
                })
            } else {
                None
            };
            if let Some(r) = reason {
                out.rejected.push((*i, r));
                keep.clear();
            }
        }
        if !keep.is_empty() {
            let k = keep.len();
            let mut h = DMatrix::zeros(2 * k, 3);
            let mut nu = DVector::zeros(2 * k);
            let mut r = DMatrix::zeros(2 * k, 2 * k);
            for (j, (_, c)) in keep.iter().enumerate() {
                h.view_mut((2 * j, 0), (2, 3)).copy_from(&c.4);
                nu.rows_mut(2 * j, 2).copy_from(&c.3);
                r.view_mut((2 * j, 2 * j), (2, 2)).copy_from(&c.5);
            }
            let bound = chi2_99(2 * k);
            match self.kalman(&h, &nu, &r) {
                None => keep
                    .iter()
                    .for_each(|(i, _)| out.rejected.push((*i, Rejection::Singular))),
                Some((nis, _, _)) if nis > bound => {
                    out.nis = Some(nis);
                    keep.iter().for_each(|(i, _)| {
                        out.rejected
                            .push((*i, Rejection::GroupInconsistent { nis, bound }))
                    });
                }
                Some((nis, dx, pn)) => {
                    out.nis = Some(nis);
                    self.apply(dx, pn);
                    out.used = keep
                        .iter()
                        .map(|(i, c)| Association {
                            sighting: *i,
                            landmark: self.landmarks[c.0].id,
                            d2: c.1,
                        })
                        .collect();
                }
            }
        }
        out.rejected.sort_by_key(|(i, _)| *i);
        let first = out.rejected.first().map(|(_, r)| r.clone());
        let clutter = !out.applied()
            && !out.rejected.is_empty()
            && out.rejected.iter().all(|(_, r)| matches!(r, Rejection::NoLandmarkInGate { nearest } if nearest.is_none_or(|(_, d2)| d2 > self.cfg.clutter_d2)));
        if clutter {
            self.refresh_health();
        } else {
            self.record(out.applied(), first.as_ref());
        }
        Ok(out)
    }

    /// Corrects the pose with a row detection against the lane of the predicted pose (module
    /// docs). Detections below the minimum confidence, or while the pose is in no lane, are
    /// ignored without counting as rejections; detections outside the gate count.
    pub fn update_row(&mut self, obs: &RowObservation) -> Result<RowUpdate, LocalizationError> {
        finite(|| "row.lateral_offset_m".into(), obs.lateral_offset_m)?;
        finite(|| "row.heading_error_rad".into(), obs.heading_error_rad)?;
        finite(|| "row.confidence".into(), obs.confidence)?;
        if let Some(w) = obs.row_width_m {
            finite(|| "row.row_width_m".into(), w)?;
        }
        if !(0.0..=1.0).contains(&obs.confidence) {
            return Err(LocalizationError::OutOfRange {
                input: "row.confidence".into(),
                message: format!("{} outside [0, 1]", obs.confidence),
            });
        }
        if obs.confidence < self.cfg.min_row_confidence {
            return Ok(RowUpdate {
                lane: None,
                d2: None,
                rejection: Some(Rejection::LowConfidence {
                    confidence: obs.confidence,
                }),
            });
        }
        let Some(li) = self.lane_index_at(Vec2::new(self.x[0], self.x[1])) else {
            return Ok(RowUpdate {
                lane: None,
                d2: None,
                rejection: Some(Rejection::NotInLane),
            });
        };
        let g = self.lanes[li];
        let lane = g.lane;
        // A detection of rows that are not the lane's (wrong width) says nothing about the pose:
        // like a low confidence, it is neither used nor counted as a rejection.
        if let Some(width) = obs.row_width_m {
            if !(width - lane.width_m)
                .abs()
                .le(&self.cfg.row_width_tolerance_m)
            {
                return Ok(RowUpdate {
                    lane: Some(lane.index),
                    d2: None,
                    rejection: Some(Rejection::RowWidth {
                        width,
                        expected: lane.width_m,
                    }),
                });
            }
        }
        let (u, len) = (
            (lane.end - lane.start).normalize(),
            (lane.end - lane.start).norm(),
        );
        let nu_ = Vec2::new(-u.y, u.x);
        // Row direction as the detector reports it: the lane direction nearer the heading.
        let sign = if (u.y.atan2(u.x) - self.x[2]).cos() >= 0.0 {
            1.0
        } else {
            -1.0
        };
        let d = u * sign;
        let nd = nu_ * sign;
        let q = Vec2::new(self.x[0], self.x[1]) - lane.start;
        // A bowed lane's centre line stands c(s) off the chord at s = u·q along it, and turns
        // by atan c'(s) against it: h = (n_d·q − sign·c(s), θ − ∠d − atan c'(s)), and the
        // lateral row of H gains −sign·c'(s)·u (the heading's dependence on s, through c'',
        // is below 1e-3 rad/m for any bow the lane width allows and is left out).
        let along_q = u.dot(&q);
        let (c_off, c_slope) = (lane.centre_offset(along_q), lane.centre_slope(along_q));
        let h = Vector2::new(
            nd.dot(&q) - sign * c_off,
            wrap_angle(self.x[2] - d.y.atan2(d.x) - c_slope.atan()),
        );
        let gx = nd - u * (sign * c_slope);
        let hx = Matrix2x3::new(gx.x, gx.y, 0.0, 0.0, 0.0, 1.0);
        // Lane uncertainty: normal displacements δ_s, δ_e of its end midpoints move the centre
        // line at fraction t by (1 − t)·δ_s + t·δ_e and turn it by (δ_e − δ_s)/len.
        let t = (u.dot(&q) / len).clamp(0.0, 1.0);
        let (vs, ve) = (nu_.dot(&(g.start_cov * nu_)), nu_.dot(&(g.end_cov * nu_)));
        let j = Matrix2::new(-sign * (1.0 - t), -sign * t, 1.0 / len, -1.0 / len);
        let c = obs.confidence;
        let r = Matrix2::new(
            self.cfg.row_lateral_sigma_m.powi(2) / c,
            0.0,
            0.0,
            self.cfg.row_heading_sigma_rad.powi(2) / c,
        ) + j * Matrix2::new(vs, 0.0, 0.0, ve) * j.transpose();
        let innov = Vector2::new(
            obs.lateral_offset_m - h[0],
            wrap_angle(obs.heading_error_rad - h[1]),
        );
        let hd = DMatrix::from_column_slice(2, 3, hx.as_slice());
        let rd = DMatrix::from_column_slice(2, 2, r.as_slice());
        let nd_ = DVector::from_column_slice(innov.as_slice());
        // Row detections that agree with each other but not with the estimate: the estimate is
        // overconfident (a map a few decimetres off where the vehicle was placed, slip the
        // model does not have). After `row_reset_after` of them within `row_reset_spread_m` of
        // their mean, the pose covariance is widened by their mean innovation (covariance
        // inflation) so the next one is fused, instead of gating every row out until Lost.
        let mut result = self.kalman(&hd, &nd_, &rd);
        if result.is_some_and(|(d2, _, _)| d2 > self.cfg.row_gate_chi2) {
            self.gated_rows.push(innov);
            let n = self.gated_rows.len();
            if n >= self.cfg.row_reset_after {
                let recent = &self.gated_rows[n - self.cfg.row_reset_after..];
                let mean = recent.iter().sum::<Vector2<f64>>() / recent.len() as f64;
                let agree = recent.iter().all(|v| {
                    (v[0] - mean[0]).abs() <= self.cfg.row_reset_spread_m
                        && (v[1] - mean[1]).abs() <= ROW_RESET_HEADING_SPREAD_RAD
                });
                if mean[0].abs() <= self.cfg.row_reset_max_m
                    && mean[1].abs() <= ROW_RESET_MAX_HEADING_RAD
                    && agree
                {
                    let n3 = Vector3::new(nd.x, nd.y, 0.0);
                    self.p += n3 * n3.transpose() * (2.0 * mean[0] * mean[0])
                        + Matrix3::from_diagonal(&Vector3::new(0.0, 0.0, 2.0 * mean[1] * mean[1]));
                    self.gated_rows.clear();
                    result = self.kalman(&hd, &nd_, &rd);
                }
            }
        } else {
            self.gated_rows.clear();
        }
        let (update, rejection) = match result {
            None => (
                RowUpdate {
                    lane: Some(lane.index),
                    d2: None,
                    rejection: Some(Rejection::Singular),
                },
                None,
            ),
            Some((d2, _, _)) if d2 > self.cfg.row_gate_chi2 => {
                let rej = Rejection::RowGate {
                    lane: lane.index,
                    d2,
                    bound: self.cfg.row_gate_chi2,
                };
                (
                    RowUpdate {
                        lane: Some(lane.index),
                        d2: Some(d2),
                        rejection: Some(rej.clone()),
                    },
                    Some(rej),
                )
            }
            Some((d2, dx, pn)) => {
                self.apply(dx, pn);
                (
                    RowUpdate {
                        lane: Some(lane.index),
                        d2: Some(d2),
                        rejection: None,
                    },
                    None,
                )
            }
        };
        self.record(
            update.applied(),
            rejection.as_ref().or(update.rejection.as_ref()),
        );
        Ok(update)
    }
}

#[cfg(test)]
mod tests;
