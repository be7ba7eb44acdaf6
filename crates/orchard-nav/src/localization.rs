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
        if !(self.ambiguity_ratio >= 1.0) {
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
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_distr::StandardNormal;
    use rand_pcg::Pcg64Mcg;
    use std::f64::consts::PI;

    /// The synthetic block: 8 tree rows at y = 5·i, 110 m long (x ∈ [0, 110]), taped posts 1 m
    /// beyond the first and last tree.
    const ROWS: usize = 8;
    const W: f64 = 5.0;
    const ROW_LEN: f64 = 110.0;
    const POST_X: [f64; 2] = [-1.0, ROW_LEN + 1.0];
    /// Mapping error of every post (1-σ per axis, m), also the map's ellipse.
    const MAP_SIGMA_M: f64 = 0.03;
    /// Wheelbase and lidar position of the simulated vehicle.
    const L: f64 = 1.9;
    const SENSOR: [f64; 3] = [1.2, 0.0, 0.0];
    /// 1.5 m/s at 40 Hz.
    const STEP_M: f64 = 0.0375;
    const RANGE_LIMIT_M: f64 = 30.0;

    fn gauss(rng: &mut Pcg64Mcg, sigma: f64) -> f64 {
        sigma * rng.sample::<f64, _>(StandardNormal)
    }

    /// True post positions (id 2i at the start side of row i, 2i + 1 at the end side) and the map
    /// of them with a mapping error of `MAP_SIGMA_M`.
    fn block(seed: u64) -> (Vec<Vec2>, BlockMap) {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let ys: Vec<f64> = (0..ROWS).map(|i| i as f64 * W).collect();
        let mut m = BlockMap::straight_rows(&ys, POST_X[0], POST_X[1], MAP_SIGMA_M);
        let mut truth = Vec::new();
        for l in &mut m.landmarks {
            let p = Vec2::new(l.position_m[0], l.position_m[1]);
            truth.push(p);
            l.position_m = [
                p.x + gauss(&mut rng, MAP_SIGMA_M),
                p.y + gauss(&mut rng, MAP_SIGMA_M),
            ];
        }
        (truth, m)
    }

    /// A row detection that puts the vehicle on its lane's centre line, heading along it.
    fn centred_rows() -> RowObservation {
        RowObservation {
            lateral_offset_m: 0.0,
            heading_error_rad: 0.0,
            confidence: 0.9,
            row_width_m: None,
        }
    }

    fn config() -> LocalizerConfig {
        LocalizerConfig {
            wheelbase_m: L,
            sensor_pose: SENSOR,
            ..LocalizerConfig::default()
        }
    }

    /// The sighting of `post` from the true pose (x, y, θ), noise-free.
    fn sight(pose: [f64; 3], post: Vec2) -> Sighting {
        let (c, s) = (pose[2].cos(), pose[2].sin());
        let ps = Vec2::new(
            pose[0] + c * SENSOR[0] - s * SENSOR[1],
            pose[1] + s * SENSOR[0] + c * SENSOR[1],
        );
        let d = post - ps;
        Sighting {
            range_m: d.norm(),
            bearing_rad: wrap_angle(d.y.atan2(d.x) - pose[2] - SENSOR[2]),
        }
    }

    /// Lane index of a y between the first and last tree row.
    fn lane_of(y: f64) -> Option<usize> {
        let i = (y / W).floor();
        (0.0..(ROWS - 1) as f64).contains(&i).then_some(i as usize)
    }

    /// Simulation switches.
    struct Scenario {
        cfg: LocalizerConfig,
        /// Distance after which no more measurements arrive (m).
        sensors_until_m: f64,
        seed: u64,
    }

    impl Scenario {
        fn new(seed: u64) -> Self {
            Scenario {
                cfg: config(),
                sensors_until_m: f64::INFINITY,
                seed,
            }
        }
    }

    /// One encoder step of the run.
    struct Sample {
        truth: [f64; 3],
        est: PoseEstimate,
        /// Truth between the trees of a lane.
        in_rows: bool,
        /// A landmark update was applied in the last 0.2 s.
        post_fix: bool,
        /// Direction the errors are split along: the lane in rows, the heading elsewhere.
        direction: Vec2,
        health: Health,
        distance_m: f64,
    }

    impl Sample {
        fn error(&self) -> AlongAcross {
            along_across(
                self.est.position() - Vec2::new(self.truth[0], self.truth[1]),
                self.direction,
            )
        }
        fn nees(&self) -> f64 {
            let e = Vector3::new(
                self.est.x - self.truth[0],
                self.est.y - self.truth[1],
                wrap_angle(self.est.theta - self.truth[2]),
            );
            e.dot(&(self.est.covariance.try_inverse().unwrap() * e))
        }
    }

    struct Run {
        samples: Vec<Sample>,
        /// Associations with the post actually sighted, with another post, with clutter.
        right: usize,
        wrong: usize,
        clutter_used: usize,
        clutter_seen: usize,
        landmark_fixes: usize,
        row_fixes: usize,
    }

    /// Drives lane 0 from the start headland to the end headland (x = −8 → 116), a skip-row
    /// headland turn of radius 5 m into lane 2, and lane 2 back to x = −8; the driver follows the
    /// lane centre lines by pure pursuit (4 m look-ahead) with a slow steering wobble. The
    /// drive encoder reads 0.5 % long with 0.3 mm noise per step, the steering encoder 0.2°
    /// off with 0.1° noise; the wheels slip sideways 0.3 mm per step (1-σ). Every 0.1 s the
    /// lidar (1.2 m ahead of the rear axle, 180° forward field) sights the posts within 30 m
    /// (inside the trees only those of the lane's own two rows) with 2 cm / 0.17° noise, plus a
    /// false reflector in 15 % of the scans; every 0.1 s inside the trees a row detection gives
    /// the lane offset and heading error with 4 cm / 0.86° noise at confidence 0.8.
    fn simulate(sc: &Scenario) -> Run {
        let (posts, map) = block(sc.seed);
        let mut rng = Pcg64Mcg::seed_from_u64(sc.seed.wrapping_mul(7919).wrapping_add(1));
        let mut t = [-8.0, 2.5, 0.0];
        let init = PoseEstimate::new(t[0] + 0.15, t[1] - 0.1, t[2] + 0.01, 0.2, 0.02);
        let mut loc = EkfLocalizer::new(&map, sc.cfg.clone(), init).unwrap();
        let mut run = Run {
            samples: Vec::new(),
            right: 0,
            wrong: 0,
            clutter_used: 0,
            clutter_seen: 0,
            landmark_fixes: 0,
            row_fixes: 0,
        };
        // Phase 0: lane 0 forward; 1: turn; 2: lane 2 back.
        let (mut phase, mut s, mut since_post) = (0, 0.0f64, usize::MAX);
        for step in 0usize.. {
            let pursuit = |t: &[f64; 3], y0: f64, dir: f64| {
                let target = Vec2::new(t[0] + dir * 4.0, y0) - Vec2::new(t[0], t[1]);
                let eta = target.y.atan2(target.x) - t[2];
                L * 2.0 * eta.sin() / 4.0
            };
            let alpha: f64 = match phase {
                0 if t[0] >= 116.0 => {
                    phase = 1;
                    L / 5.0
                }
                0 => pursuit(&t, 2.5, 1.0),
                1 if t[2] >= PI => {
                    phase = 2;
                    pursuit(&t, 12.5, -1.0)
                }
                1 => L / 5.0,
                _ if t[0] <= -8.0 => break,
                _ => pursuit(&t, 12.5, -1.0),
            };
            let alpha = (alpha
                + if phase == 1 {
                    0.0
                } else {
                    0.02 * (s / 6.0).sin()
                })
            .clamp(-0.5, 0.5);
            // Truth: the paper's model, plus sideways slip.
            let dth = alpha * STEP_M / L;
            let tm = t[2] + 0.5 * dth;
            let slip = gauss(&mut rng, 3e-4);
            t = [
                t[0] + STEP_M * tm.cos() - slip * tm.sin(),
                t[1] + STEP_M * tm.sin() + slip * tm.cos(),
                t[2] + dth,
            ];
            s += STEP_M;
            loc.predict(
                STEP_M * 1.005 + gauss(&mut rng, 3e-4),
                alpha + 0.2f64.to_radians() + gauss(&mut rng, 0.1f64.to_radians()),
            )
            .unwrap();

            let in_rows = (0.0..=ROW_LEN).contains(&t[0]) && lane_of(t[1]).is_some();
            let sensing = s <= sc.sensors_until_m;
            if sensing && step % 4 == 0 {
                let visible_rows = if in_rows {
                    lane_of(t[1]).map(|l| [l, l + 1])
                } else {
                    None
                };
                let mut group = Vec::new();
                let mut ids = Vec::new();
                for (id, p) in posts.iter().enumerate() {
                    let z = sight(t, *p);
                    let row = id / 2;
                    if z.range_m <= RANGE_LIMIT_M
                        && z.bearing_rad.abs() <= PI / 2.0
                        && visible_rows.is_none_or(|r| r.contains(&row))
                    {
                        group.push(Sighting {
                            range_m: z.range_m + gauss(&mut rng, 0.02),
                            bearing_rad: z.bearing_rad + gauss(&mut rng, 0.003),
                        });
                        ids.push(Some(id));
                    }
                }
                if rng.random::<f64>() < 0.15 {
                    let (r, b) = (rng.random_range(3.0..25.0), rng.random_range(-1.2..1.2));
                    let q = Vec2::new(t[0] + r * (t[2] + b).cos(), t[1] + r * (t[2] + b).sin());
                    if posts.iter().all(|p| (p - q).norm() > 1.5) {
                        group.push(sight(t, q));
                        ids.push(None);
                        run.clutter_seen += 1;
                    }
                }
                let u = loc.update_landmarks(&group).unwrap();
                for a in &u.used {
                    match ids[a.sighting] {
                        Some(id) if id == a.landmark => run.right += 1,
                        Some(_) => run.wrong += 1,
                        None => run.clutter_used += 1,
                    }
                }
                if u.applied() {
                    run.landmark_fixes += 1;
                    since_post = 0;
                }
            }
            let dir = if t[2].cos() >= 0.0 {
                Vec2::x()
            } else {
                -Vec2::x()
            };
            if sensing && step % 4 == 2 && in_rows {
                let psi = wrap_angle(t[2] - dir.y.atan2(dir.x));
                if psi.abs() < 25f64.to_radians() {
                    let centre = W * lane_of(t[1]).unwrap() as f64 + 0.5 * W;
                    let lat = dir.x * (t[1] - centre);
                    let obs = RowObservation {
                        lateral_offset_m: lat + gauss(&mut rng, 0.04),
                        heading_error_rad: psi + gauss(&mut rng, 0.015),
                        confidence: 0.8,
                        row_width_m: None,
                    };
                    if loc.update_row(&obs).unwrap().applied() {
                        run.row_fixes += 1;
                    }
                }
            }
            since_post = since_post.saturating_add(1);
            let direction = if in_rows {
                dir
            } else {
                Vec2::new(t[2].cos(), t[2].sin())
            };
            run.samples.push(Sample {
                truth: [t[0], t[1], wrap_angle(t[2])],
                est: loc.estimate(),
                in_rows,
                post_fix: since_post <= 8,
                direction,
                health: loc.health(),
                distance_m: s,
            });
        }
        run
    }

    fn median(mut v: Vec<f64>) -> f64 {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }

    fn max(v: impl IntoIterator<Item = f64>) -> f64 {
        v.into_iter().fold(0.0, f64::max)
    }

    struct Figures {
        lateral_median_rows: f64,
        lateral_max: f64,
        longitudinal_median_posts: f64,
        longitudinal_median_all: f64,
        longitudinal_max: f64,
        nees_mean: f64,
        nees_over_99: f64,
    }

    fn figures(run: &Run) -> Figures {
        let e: Vec<AlongAcross> = run.samples.iter().map(Sample::error).collect();
        let nees: Vec<f64> = run.samples.iter().map(Sample::nees).collect();
        let pick = |f: &dyn Fn(&Sample) -> bool, g: &dyn Fn(&AlongAcross) -> f64| {
            run.samples
                .iter()
                .zip(&e)
                .filter(|(s, _)| f(s))
                .map(|(_, e)| g(e).abs())
                .collect::<Vec<_>>()
        };
        Figures {
            lateral_median_rows: median(pick(&|s| s.in_rows, &|e| e.lateral_m)),
            lateral_max: max(pick(&|_| true, &|e| e.lateral_m)),
            longitudinal_median_posts: median(pick(&|s| s.post_fix, &|e| e.longitudinal_m)),
            longitudinal_median_all: median(pick(&|_| true, &|e| e.longitudinal_m)),
            longitudinal_max: max(pick(&|_| true, &|e| e.longitudinal_m)),
            nees_mean: nees.iter().sum::<f64>() / nees.len() as f64,
            // χ²₃(0.99) = 11.34.
            nees_over_99: nees.iter().filter(|&&n| n > 11.345).count() as f64 / nees.len() as f64,
        }
    }

    fn print(name: &str, run: &Run, f: &Figures) {
        println!(
            "{name}: {} steps, {:.0} m; lateral median in rows {:.3} m, max {:.3} m; longitudinal median with posts in view {:.3} m, overall {:.3} m, max {:.3} m; NEES mean {:.2}, above χ²₃(0.99) {:.1} %; landmark fixes {}, row fixes {}; associations right {}, wrong {}, clutter used {} of {}",
            run.samples.len(),
            run.samples.last().unwrap().distance_m,
            f.lateral_median_rows,
            f.lateral_max,
            f.longitudinal_median_posts,
            f.longitudinal_median_all,
            f.longitudinal_max,
            f.nees_mean,
            100.0 * f.nees_over_99,
            run.landmark_fixes,
            run.row_fixes,
            run.right,
            run.wrong,
            run.clutter_used,
            run.clutter_seen
        );
    }

    #[test]
    fn drives_a_lane_and_a_headland_turn_within_the_paper_errors() {
        for seed in [1, 2, 3] {
            let run = simulate(&Scenario::new(seed));
            let f = figures(&run);
            print(&format!("seed {seed}"), &run, &f);
            assert!(
                f.lateral_median_rows < 0.05,
                "lateral median {}",
                f.lateral_median_rows
            );
            assert!(
                f.longitudinal_median_posts < 0.10,
                "longitudinal median near the posts {}",
                f.longitudinal_median_posts
            );
            assert!(
                f.longitudinal_median_all < 0.30 && f.longitudinal_max < 0.80,
                "longitudinal median {} max {}",
                f.longitudinal_median_all,
                f.longitudinal_max
            );
            assert!(f.lateral_max < 0.50, "lateral max {}", f.lateral_max);
            assert!(
                f.nees_mean > 0.5 && f.nees_mean < 6.0,
                "NEES mean {}",
                f.nees_mean
            );
            assert!(
                f.nees_over_99 < 0.05,
                "NEES above the 99 % bound {} of the time",
                f.nees_over_99
            );
            assert_eq!(
                (run.wrong, run.clutter_used),
                (0, 0),
                "every association with the post actually sighted"
            );
            assert!(run.clutter_seen > 10 && run.right > 1000);
            assert!(
                run.samples.iter().all(|s| !s.health.is_lost()),
                "never lost"
            );
        }
    }

    #[test]
    fn the_papers_two_landmark_rule_also_localizes() {
        let paper = simulate(&Scenario {
            cfg: LocalizerConfig {
                allow_single_landmark: false,
                ..config()
            },
            ..Scenario::new(1)
        });
        let ours = simulate(&Scenario::new(1));
        let (fp, fo) = (figures(&paper), figures(&ours));
        print("two-landmark rule", &paper, &fp);
        assert!(fp.longitudinal_max < 0.80 && fp.lateral_median_rows < 0.05);
        assert!(
            paper.landmark_fixes < ours.landmark_fixes,
            "single sightings add fixes"
        );
        assert!(fo.longitudinal_median_all <= fp.longitudinal_median_all + 0.01);
    }

    #[test]
    fn same_seed_gives_the_same_estimate() {
        let (a, b) = (simulate(&Scenario::new(4)), simulate(&Scenario::new(4)));
        assert_eq!(a.samples.len(), b.samples.len());
        assert!(a
            .samples
            .iter()
            .zip(&b.samples)
            .all(|(x, y)| x.est == y.est));
    }

    #[test]
    fn lost_when_measurements_stop() {
        let run = simulate(&Scenario {
            sensors_until_m: 30.0,
            ..Scenario::new(5)
        });
        assert!(run
            .samples
            .iter()
            .filter(|s| s.distance_m <= 30.0)
            .all(|s| s.health == Health::Ok));
        let lost = run
            .samples
            .iter()
            .find(|s| s.health.is_lost())
            .expect("raised Lost");
        let reason = lost.health.reason().unwrap();
        println!(
            "lost {:.1} m after the last measurement: {reason}",
            lost.distance_m - 30.0
        );
        assert!(
            reason.contains("1-sigma") && reason.contains("since the last fix"),
            "{reason}"
        );
        assert!(
            lost.distance_m > 40.0 && lost.distance_m < 150.0,
            "lost at {} m",
            lost.distance_m
        );
        let degraded = run
            .samples
            .iter()
            .position(|s| matches!(s.health, Health::Degraded { .. }))
            .unwrap();
        assert!(
            run.samples[degraded].distance_m < lost.distance_m,
            "degraded before lost"
        );
        // Lost is latched.
        let i = run.samples.iter().position(|s| s.health.is_lost()).unwrap();
        assert!(run.samples[i..].iter().all(|s| s.health.is_lost()));
    }

    /// A localizer in lane 1 (y = 7.5) at x = 95, heading +x, with a 1-σ of `sigma` m.
    fn at(x: f64, y: f64, theta: f64, sigma: f64) -> (Vec<Vec2>, EkfLocalizer) {
        let (posts, map) = block(9);
        let loc =
            EkfLocalizer::new(&map, config(), PoseEstimate::new(x, y, theta, sigma, 0.01)).unwrap();
        (posts, loc)
    }

    #[test]
    fn clutter_far_from_every_post_does_not_make_the_filter_lost() {
        // A sign 8 m beside the headland seen on 40 scan lines in a row, no post in view: each
        // update is rejected, none counts towards Lost.
        let (_, mut loc) = at(50.0, 7.5, 0.0, 0.05);
        let sign = Sighting {
            range_m: 8.0,
            bearing_rad: 1.2,
        };
        for _ in 0..40 {
            let u = loc.update_landmarks(&[sign]).unwrap();
            assert!(!u.applied());
        }
        assert_eq!(loc.health(), Health::Ok);
    }

    #[test]
    fn consistent_row_detections_widen_an_overconfident_estimate() {
        // The estimate sits 0.35 m off the lane's centre line with σ 3 cm; every detection says
        // so. The first five are gated out, then the covariance is widened and they are fused.
        let (_, mut loc) = at(50.0, 7.5, 0.0, 0.03);
        let truth = RowObservation {
            lateral_offset_m: -0.35,
            heading_error_rad: 0.0,
            confidence: 1.0,
            row_width_m: Some(5.0),
        };
        let mut applied = Vec::new();
        for _ in 0..10 {
            applied.push(loc.update_row(&truth).unwrap().applied());
        }
        assert_eq!(&applied[..4], &[false; 4], "{applied:?}");
        assert!(applied[5..].iter().all(|a| *a), "{applied:?}");
        assert_eq!(loc.health(), Health::Ok);
        let lane = loc.lane_at(loc.estimate().position()).unwrap();
        let off = along_across(
            loc.estimate().position() - lane.start,
            lane.end - lane.start,
        )
        .lateral_m;
        assert!((off + 0.35).abs() < 0.05, "offset {off:.3}");
    }

    #[test]
    fn posts_seen_consistently_outside_the_gate_widen_an_overconfident_estimate() {
        // The estimate's heading is 2.5° off the truth with σ 0.57° (a turn whose yaw the
        // encoder over-counted): the far row-end posts of lanes 1 and 2 fall outside the gate,
        // until six groups in a row have missed them and the covariance is widened.
        let (posts, mut loc) = at(95.0, 7.5, 0.0, 0.05);
        let truth = [95.0, 7.5, -2.5f64.to_radians()];
        let far: Vec<Vec2> = posts
            .iter()
            .copied()
            .filter(|p| p.x > 100.0 && (p.y - 7.5).abs() < 6.0)
            .collect();
        assert_eq!(far.len(), 2);
        let group: Vec<Sighting> = far.iter().map(|&p| sight(truth, p)).collect();
        let first = loc.update_landmarks(&group).unwrap();
        assert!(!first.applied());
        assert!(first.rejected.iter().all(|(_, r)| matches!(r, Rejection::NoLandmarkInGate { nearest: Some((_, d2)) } if *d2 > CHI2_2_99 && *d2 <= 50.0)), "{:?}", first.rejected);
        let mut applied = vec![false];
        for _ in 0..7 {
            applied.push(loc.update_landmarks(&group).unwrap().applied());
        }
        assert_eq!(&applied[..5], &[false; 5], "{applied:?}");
        assert!(applied[6..].iter().all(|a| *a), "{applied:?}");
        assert!(
            (loc.estimate().theta - truth[2]).abs() < 0.5f64.to_radians(),
            "heading {}",
            loc.estimate().theta.to_degrees()
        );
        // One post alone (a single reflector, always the same nearest post) never widens it.
        let (_, mut loc) = at(95.0, 7.5, 0.0, 0.05);
        for _ in 0..20 {
            assert!(!loc.update_landmarks(&group[..1]).unwrap().applied());
            assert!(
                loc.near_misses.len() <= loc.cfg.landmark_reset_after,
                "only the last groups are kept"
            );
        }
    }

    #[test]
    fn row_detections_of_the_wrong_width_are_ignored_not_counted() {
        // A detector locked onto a hump in the trunk band: rows 2 m apart in a 5 m lane.
        let (_, mut loc) = at(50.0, 7.5, 0.0, 0.05);
        let before = loc.estimate();
        let narrow = RowObservation {
            lateral_offset_m: 0.9,
            heading_error_rad: 0.0,
            confidence: 1.0,
            row_width_m: Some(2.0),
        };
        for _ in 0..40 {
            let u = loc.update_row(&narrow).unwrap();
            assert!(
                matches!(u.rejection, Some(Rejection::RowWidth { .. })),
                "{u:?}"
            );
        }
        assert_eq!(loc.health(), Health::Ok);
        assert_eq!(loc.estimate(), before);
    }

    #[test]
    fn many_rejected_updates_are_lost() {
        let (_, mut loc) = at(50.0, 7.5, 0.0, 0.05);
        let before = loc.estimate();
        let wrong = RowObservation {
            lateral_offset_m: 2.0,
            heading_error_rad: 0.0,
            confidence: 1.0,
            row_width_m: None,
        };
        for k in 1..=25 {
            let u = loc.update_row(&wrong).unwrap();
            assert!(
                matches!(u.rejection, Some(Rejection::RowGate { lane: 1, .. })),
                "{u:?}"
            );
            match k {
                1..=4 => assert_eq!(loc.health(), Health::Ok),
                5..=24 => assert!(matches!(loc.health(), Health::Degraded { .. })),
                _ => {}
            }
        }
        let h = loc.health();
        assert!(
            h.is_lost()
                && h.reason()
                    .unwrap()
                    .contains("25 consecutive updates rejected"),
            "{h:?}"
        );
        assert!(h.reason().unwrap().contains("lane 1"), "{h:?}");
        assert_eq!(
            loc.estimate(),
            before,
            "rejected updates leave the pose alone"
        );
        loc.reinitialize(before).unwrap();
        assert_eq!(loc.health(), Health::Ok);
    }

    #[test]
    fn gate_rejects_a_false_reflector_and_a_wrong_lane() {
        let (posts, mut loc) = at(95.0, 7.5, 0.0, 0.1);
        let truth = [95.0, 7.5, 0.0];
        let before = loc.estimate();
        // A reflector halfway between the end posts of rows 1 and 2, 2.5 m from each.
        let u = loc
            .update_landmarks(&[sight(truth, Vec2::new(111.0, 7.5))])
            .unwrap();
        assert!(
            !u.applied()
                && matches!(
                    u.rejected[0].1,
                    Rejection::NoLandmarkInGate { nearest: Some(_) }
                ),
            "{u:?}"
        );
        assert_eq!(loc.estimate(), before);
        // The post of row 2 seen from half a row (2.5 m) to the right of the estimate: it would
        // pull the estimate 2.5 m sideways, and matches no post.
        let u = loc
            .update_landmarks(&[sight([95.0, 5.0, 0.0], posts[5])])
            .unwrap();
        assert!(
            !u.applied() && matches!(u.rejected[0].1, Rejection::NoLandmarkInGate { .. }),
            "{u:?}"
        );
        assert_eq!(loc.estimate(), before);
        // Truth in lane 2's centre, the estimate 1 m off lane 1's centre toward row 2: the
        // detection (0 m offset in its lane) is inconsistent with lane 1.
        let (_, mut loc) = at(50.0, 8.5, 0.0, 0.1);
        let u = loc.update_row(&centred_rows()).unwrap();
        assert!(
            matches!(u.rejection, Some(Rejection::RowGate { lane: 1, .. })),
            "{u:?}"
        );
        // In the headland no lane applies, and a low confidence is ignored.
        let (_, mut loc) = at(116.0, 7.5, PI / 2.0, 0.1);
        assert_eq!(
            loc.update_row(&RowObservation {
                lateral_offset_m: 0.0,
                heading_error_rad: 0.0,
                confidence: 0.9,
                row_width_m: None
            })
            .unwrap()
            .rejection,
            Some(Rejection::NotInLane)
        );
        let u = loc
            .update_row(&RowObservation {
                lateral_offset_m: 0.0,
                heading_error_rad: 0.0,
                confidence: 0.05,
                row_width_m: None,
            })
            .unwrap();
        assert!(matches!(u.rejection, Some(Rejection::LowConfidence { .. })));
        assert_eq!(loc.health(), Health::Ok, "neither counts as a rejection");
    }

    #[test]
    fn ambiguous_and_contested_sightings_are_rejected() {
        let truth = [95.0, 7.5, 0.0];
        // With a 4 m 1-σ the posts of rows 1, 2 (5 m apart) both fall in the gate.
        let (posts, mut loc) = at(95.0, 7.5, 0.0, 4.0);
        let u = loc.update_landmarks(&[sight(truth, posts[5])]).unwrap();
        match &u.rejected[..] {
            [(0, Rejection::Ambiguous { ids, .. })] => assert!(
                ids.contains(&5) && ids.iter().any(|&i| i == 3 || i == 7),
                "{ids:?}"
            ),
            r => panic!("{r:?}"),
        }
        // Two sightings claiming the same post are both dropped; the third is used.
        let (posts, mut loc) = at(95.0, 7.5, 0.0, 0.1);
        let z = sight(truth, posts[3]);
        let u = loc
            .update_landmarks(&[
                z,
                Sighting {
                    range_m: z.range_m + 0.05,
                    ..z
                },
                sight(truth, posts[5]),
            ])
            .unwrap();
        assert_eq!(
            u.rejected.iter().map(|(i, _)| *i).collect::<Vec<_>>(),
            vec![0, 1]
        );
        assert!(u
            .rejected
            .iter()
            .all(|(_, r)| *r == Rejection::Contested { landmark: 3 }));
        assert_eq!(
            u.used
                .iter()
                .map(|a| (a.sighting, a.landmark))
                .collect::<Vec<_>>(),
            vec![(2, 5)]
        );
    }

    #[test]
    fn two_sightings_each_nearest_one_post_are_fused_though_both_posts_are_in_their_gates() {
        // Heading σ 8° after a long turn, 1-σ 0.4 m: at 15 m the posts 5 m apart are both in
        // each sighting's gate, but each sighting is far nearer one of them.
        let truth = [95.0, 7.5, 0.0];
        let (posts, mut loc) = at(95.0, 7.5, 0.0, 0.4);
        loc.p[(2, 2)] = 8f64.to_radians().powi(2);
        let pair = [sight(truth, posts[3]), sight(truth, posts[5])];
        let u = loc.update_landmarks(&pair).unwrap();
        assert_eq!(
            u.used.iter().map(|a| a.landmark).collect::<Vec<_>>(),
            vec![3, 5],
            "{:?}",
            u.rejected
        );
        // Alone, the same sighting stays ambiguous.
        let (posts, mut loc) = at(95.0, 7.5, 0.0, 0.4);
        loc.p[(2, 2)] = 8f64.to_radians().powi(2);
        let u = loc.update_landmarks(&[sight(truth, posts[3])]).unwrap();
        assert!(
            !u.applied() && matches!(u.rejected[..], [(0, Rejection::Ambiguous { .. })]),
            "{:?}",
            u.rejected
        );
    }

    #[test]
    fn a_single_landmark_corrects_only_when_well_separated() {
        let truth = [95.0, 7.5, 0.0];
        // Estimate 0.4 m ahead of the truth, 1-σ 0.3 m: the next post is d² ≈ 280 away.
        let (posts, mut loc) = at(95.4, 7.5, 0.0, 0.3);
        let u = loc.update_landmarks(&[sight(truth, posts[3])]).unwrap();
        assert_eq!(u.used.len(), 1);
        assert_eq!(u.used[0].landmark, 3);
        assert!(
            (loc.estimate().x - 95.0).abs() < 0.1,
            "{:?}",
            loc.estimate()
        );
        // The paper's rule: no single-landmark correction.
        let (posts, mut loc) = at(95.4, 7.5, 0.0, 0.3);
        loc.cfg.allow_single_landmark = false;
        let u = loc.update_landmarks(&[sight(truth, posts[3])]).unwrap();
        assert_eq!(u.rejected, vec![(0, Rejection::SingleDisabled)]);
        assert_eq!(loc.estimate().x, 95.4);
        // With a 1.2 m 1-σ the next post is outside the gate but not by enough.
        let (posts, mut loc) = at(95.0, 7.5, 0.0, 1.2);
        let u = loc.update_landmarks(&[sight(truth, posts[3])]).unwrap();
        assert!(
            matches!(u.rejected[..], [(0, Rejection::SingleNotSeparated { landmark: 3, next_d2 })] if next_d2 > CHI2_2_99 && next_d2 < 50.0),
            "{u:?}"
        );
    }

    #[test]
    fn a_joint_update_uses_every_associated_sighting() {
        let truth = [95.0, 7.5, 0.0];
        let (posts, mut one) = at(95.0, 7.5, 0.0, 0.3);
        let mut two = one.clone();
        one.update_landmarks(&[sight(truth, posts[3])]).unwrap();
        let u = two
            .update_landmarks(&[sight(truth, posts[3]), sight(truth, posts[5])])
            .unwrap();
        assert_eq!(
            u.used.iter().map(|a| a.landmark).collect::<Vec<_>>(),
            vec![3, 5]
        );
        assert!(
            u.nis.unwrap() < chi2_99(4),
            "noise-free sightings, mapping error only"
        );
        let lat = |l: &EkfLocalizer| l.estimate().sigma_along_across(Vec2::x()).lateral_m;
        assert!(
            lat(&two) < 0.9 * lat(&one),
            "two posts fix the lateral better: {} vs {}",
            lat(&two),
            lat(&one)
        );
        assert!(two.estimate().heading_sigma_rad() < one.estimate().heading_sigma_rad());
    }

    #[test]
    fn a_whole_lane_error_is_invisible_to_rows() {
        // Truth at lane 2's centre, the estimate at lane 1's: the detection (0 m offset) agrees
        // with the wrong lane and is accepted. Only the posts reveal the error.
        let (posts, mut loc) = at(60.0, 7.5, 0.0, 0.1);
        let u = loc.update_row(&centred_rows()).unwrap();
        assert!(u.applied() && u.lane == Some(1));
        assert!(
            (loc.estimate().y - 7.5).abs() < 0.05,
            "{:?}",
            loc.estimate()
        );
        let z = sight([60.0, 12.5, 0.0], posts[5]);
        assert!(
            z.range_m > RANGE_LIMIT_M,
            "the posts are out of reach mid-row"
        );
    }

    #[test]
    fn rows_are_measured_from_a_bowed_lanes_curved_centre_line() {
        // Every row bows 0.8 m to the left of start → end. A vehicle on lane 1's curved centre
        // line, heading along it, sees the rows at 0 m and 0 rad: the update keeps it there,
        // where the straight chord's centre line would pull it 0.6-0.8 m across.
        let (_, mut map) = block(9);
        for r in &mut map.rows {
            r.bow_m = 0.8;
        }
        let init = |map: &BlockMap, x: f64, y: f64, th: f64| {
            EkfLocalizer::new(map, config(), PoseEstimate::new(x, y, th, 0.3, 0.05)).unwrap()
        };
        let lane = *init(&map, 50.0, 7.5, 0.0).lanes().nth(1).unwrap();
        let (u, len) = (lane.direction(), lane.length());
        let n = Vec2::new(-u.y, u.x);
        for (t, forward) in [(0.5, true), (0.25, true), (0.7, false)] {
            let along = t * len;
            let p = lane.start + u * along + n * lane.centre_offset(along);
            let tangent = u + n * lane.centre_slope(along);
            let th = tangent.y.atan2(tangent.x) + if forward { 0.0 } else { PI };
            let mut loc = init(&map, p.x, p.y, th);
            let upd = loc.update_row(&centred_rows()).unwrap();
            assert!(upd.applied() && upd.lane == Some(1), "{upd:?}");
            let e = loc.estimate();
            assert!(
                (e.position() - p).norm() < 1e-6,
                "t = {t}: {e:?} against {p:?}"
            );
            assert!(
                wrap_angle(e.theta - th).abs() < 1e-6,
                "t = {t}: heading {}",
                e.theta
            );
        }
        // The same detection on the straight map moves the estimate toward the chord.
        for r in &mut map.rows {
            r.bow_m = 0.0;
        }
        let mut loc = init(&map, lane.start.x + 0.5 * len * u.x, 8.3, 0.0);
        loc.update_row(&centred_rows()).unwrap();
        assert!(loc.estimate().y < 8.0, "{:?}", loc.estimate());
    }

    #[test]
    fn observation_jacobians_match_finite_differences() {
        let (_, mut loc) = at(95.0, 7.5, 0.3, 0.1);
        loc.cfg.sensor_pose = [1.2, -0.3, 0.1];
        let m = Vector2::new(111.0, 10.0);
        let (h0, hx, hm) = loc.observe(&m).unwrap();
        let eps = 1e-6;
        for k in 0..3 {
            let mut l2 = loc.clone();
            l2.x[k] += eps;
            let col = (l2.observe(&m).unwrap().0 - h0) / eps;
            assert!(
                (col - hx.column(k)).norm() < 1e-5,
                "state {k}: {col} vs {}",
                hx.column(k)
            );
        }
        for k in 0..2 {
            let mut m2 = m;
            m2[k] += eps;
            let col = (loc.observe(&m2).unwrap().0 - h0) / eps;
            assert!((col - hm.column(k)).norm() < 1e-5, "landmark {k}");
        }
    }

    #[test]
    fn predict_follows_the_papers_model() {
        // A full circle at α = 0.38 rad (R = L/α = 5 m) comes back to the start, covariance up.
        let (_, mut loc) = at(-8.0, 2.5, 0.0, 0.01);
        let n = 1000;
        let alpha = L / 5.0;
        for _ in 0..n {
            loc.predict(2.0 * PI * 5.0 / n as f64, alpha).unwrap();
        }
        let e = loc.estimate();
        assert!(
            (e.x + 8.0).abs() < 1e-3 && (e.y - 2.5).abs() < 1e-3 && e.theta.abs() < 1e-9,
            "{e:?}"
        );
        assert!(e.position_sigma_m() > 0.1);
        // Reversing undoes a straight move.
        let (_, mut loc) = at(10.0, 2.5, 0.0, 0.01);
        loc.predict(3.0, 0.0).unwrap();
        loc.predict(-3.0, 0.0).unwrap();
        assert!((loc.estimate().x - 10.0).abs() < 1e-12);
    }

    #[test]
    fn side_slip_moves_the_pose_sideways_and_its_jacobian_matches() {
        // Heading +y, 1 m ahead and 0.03 m to the right (the low side of a cross slope).
        let (_, mut loc) = at(50.0, 7.5, PI / 2.0, 0.01);
        loc.predict_with_side_slip(1.0, 0.0, 1e-3, -0.03).unwrap();
        let e = loc.estimate();
        assert!(
            (e.x - 50.03).abs() < 1e-12
                && (e.y - 8.5).abs() < 1e-12
                && (e.theta - PI / 2.0).abs() < 1e-12,
            "{e:?}"
        );
        // The heading's lever arm acts through the side step too: with heading variance σ²θ
        // the x–θ covariance gains −lat·σ²θ, the y–θ one is unchanged (heading +x).
        let (_, mut a) = at(50.0, 7.5, 0.0, 0.01);
        let (_, mut b) = at(50.0, 7.5, 0.0, 0.01);
        a.predict_with_side_slip(2.0, 0.0, 0.0, 0.5).unwrap();
        b.predict_with_side_slip(2.0, 0.0, 0.0, 0.0).unwrap();
        let (pa, pb) = (a.estimate().covariance, b.estimate().covariance);
        assert!(
            (pa[(0, 2)] - (pb[(0, 2)] - 0.5 * 1e-4)).abs() < 1e-9,
            "{pa} {pb}"
        );
        assert!((pa[(1, 2)] - pb[(1, 2)]).abs() < 1e-12);
        assert!(
            matches!(a.predict_with_side_slip(1.0, 0.0, 1e-3, f64::NAN), Err(LocalizationError::NonFinite { ref input, .. }) if input == "lateral_m")
        );
    }

    #[test]
    fn bad_inputs_are_errors_not_panics() {
        let (_, mut loc) = at(50.0, 7.5, 0.0, 0.1);
        let before = loc.estimate();
        assert!(
            matches!(loc.predict(f64::NAN, 0.0), Err(LocalizationError::NonFinite { ref input, .. }) if input == "distance_m")
        );
        assert!(
            matches!(loc.predict(0.1, f64::INFINITY), Err(LocalizationError::NonFinite { ref input, .. }) if input == "steer_rad")
        );
        assert!(matches!(
            loc.predict(0.1, 2.0),
            Err(LocalizationError::OutOfRange { .. })
        ));
        let ok = Sighting {
            range_m: 10.0,
            bearing_rad: 0.0,
        };
        let e = loc
            .update_landmarks(&[
                ok,
                Sighting {
                    range_m: 10.0,
                    bearing_rad: f64::NAN,
                },
            ])
            .unwrap_err();
        assert_eq!(e.to_string(), "sighting[1].bearing_rad is not finite: NaN");
        assert!(matches!(
            loc.update_landmarks(&[Sighting {
                range_m: -1.0,
                bearing_rad: 0.0
            }]),
            Err(LocalizationError::OutOfRange { .. })
        ));
        let row = RowObservation {
            lateral_offset_m: f64::NEG_INFINITY,
            heading_error_rad: 0.0,
            confidence: 1.0,
            row_width_m: None,
        };
        assert!(loc
            .update_row(&row)
            .unwrap_err()
            .to_string()
            .contains("row.lateral_offset_m"));
        assert!(loc
            .update_row(&RowObservation {
                lateral_offset_m: 0.0,
                confidence: 1.5,
                ..row
            })
            .is_err());
        assert!(loc
            .update_row(&RowObservation {
                lateral_offset_m: 0.0,
                row_width_m: Some(f64::NAN),
                ..row
            })
            .unwrap_err()
            .to_string()
            .contains("row.row_width_m"));
        assert_eq!(loc.estimate(), before, "nothing changed");
        assert_eq!(loc.health(), Health::Ok);
        let mut bad = before;
        bad.covariance[(1, 1)] = f64::NAN;
        assert!(loc
            .reinitialize(bad)
            .unwrap_err()
            .to_string()
            .contains("pose.covariance[4]"));
        bad.covariance[(1, 1)] = -1.0;
        assert!(matches!(
            loc.reinitialize(bad),
            Err(LocalizationError::OutOfRange { .. })
        ));
        assert_eq!(loc.estimate(), before);
        // Config and map errors name what is wrong.
        let (_, mut map) = block(9);
        let e = EkfLocalizer::new(
            &map,
            LocalizerConfig {
                wheelbase_m: 0.0,
                ..config()
            },
            before,
        )
        .unwrap_err();
        assert!(e.to_string().contains("wheelbase_m"), "{e}");
        let e = EkfLocalizer::new(
            &map,
            LocalizerConfig {
                ambiguity_ratio: 0.5,
                ..config()
            },
            before,
        )
        .unwrap_err();
        assert!(e.to_string().contains("ambiguity_ratio"), "{e}");
        map.landmarks[3].covariance_m2[0] = f64::NAN;
        assert!(EkfLocalizer::new(&map, config(), before)
            .unwrap_err()
            .to_string()
            .contains("landmark 3"));
        map.rows.truncate(1);
        assert!(matches!(
            EkfLocalizer::new(&map, config(), before),
            Err(LocalizationError::Map(_))
        ));
    }

    #[test]
    fn along_and_across_a_lane() {
        let e = PoseEstimate {
            covariance: Matrix3::new(0.09, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.001),
            ..PoseEstimate::new(0.0, 0.0, 0.0, 1.0, 1.0)
        };
        let s = e.sigma_along_across(Vec2::new(-1.0, 0.0));
        assert!((s.longitudinal_m - 0.3).abs() < 1e-12 && (s.lateral_m - 0.1).abs() < 1e-12);
        assert!((e.position_sigma_m() - 0.3).abs() < 1e-12);
        let a = along_across(Vec2::new(0.0, 1.0), Vec2::new(1.0, 0.0));
        assert_eq!((a.longitudinal_m, a.lateral_m), (0.0, 1.0));
    }
}
