//! Generic 2D landmark graph SLAM: keyframes on a dense odometry track, SE(2) odometry factors
//! from an encoder-noise model, robust range-bearing factors to unlabelled point landmarks
//! (posts, trunks), data association with Mahalanobis gating, and marginal covariances.
//!
//! Method (Grisetti, Kümmerle, Stachniss & Burgard, "A tutorial on graph-based SLAM", IEEE ITS
//! Magazine 2010): the poses of [`keyframes`] are linked by between-factors whose covariance is
//! [`noise::OdometryNoise`]; each sighting is a range-bearing factor (robust Cauchy kernel) to a
//! landmark variable; a weak prior anchors the first keyframe. Sightings without a given
//! association are associated incrementally by nearest neighbour under individual-compatibility
//! gating (Neira & Tardós, "Data association in stochastic mapping using the joint compatibility
//! test", IEEE T-RA 2001; χ²₂ at 99 %), with a drift bound from the odometry model so a
//! revisited landmark can still be recognised, and the graph is re-optimised every
//! [`SlamConfig::reoptimize_every`] keyframes so the correction from a re-observed landmark
//! propagates before the next association. At the end: optimisation, one re-association pass
//! against the optimised map (duplicate landmarks merged), removal of landmarks seen fewer than
//! [`SlamConfig::min_sightings`] times, a final optimisation and the marginal covariance of
//! every landmark (`orchard_graph::marginal_covariances`).
//!
//! Known failure cases (pinned by the named tests `failure_large_drift_breaks_nearest_neighbour_association`
//! and `planted_wrong_association_is_down_weighted`): with nearest-neighbour association a
//! landmark revisited after drift larger than the landmark spacing is associated to the wrong
//! neighbour or duplicated — the drift bound is capped at [`association::MAX_DRIFT_SIGMA_M`]; a
//! wrong association given explicitly is only down-weighted by the kernel, not removed, and
//! shifts its landmark slightly.

pub mod association;
pub mod build;
pub mod keyframes;
pub mod noise;
pub mod solve;

pub use noise::{OdometryNoise, SightingNoise};
pub use solve::run;

use nalgebra::{Matrix2, Vector2};
use orchard_core::{Iso2, Stamp};
use orchard_graph::{GraphError, RobustKernel};

/// One sighting of an unlabelled point landmark.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sighting {
    /// Time of the sighting.
    pub stamp: Stamp,
    /// Range from the sensor (m).
    pub range: f64,
    /// Bearing in the sensor frame, whose axes are aligned with the body frame (rad, CCW from
    /// the body's forward axis).
    pub bearing: f64,
    /// Sensor position in the body frame (m): forward.
    pub sensor_x: f64,
    /// Sensor position in the body frame (m): left.
    pub sensor_y: f64,
    /// A given association (any label, same label = same landmark); `None` to let the back end
    /// associate.
    pub landmark: Option<u64>,
}

/// Default keyframe spacing in distance (m).
pub const KEYFRAME_DISTANCE_M: f64 = 1.0;
/// Default keyframe spacing in turned angle (rad): 5°.
pub const KEYFRAME_ANGLE_RAD: f64 = 5.0 * std::f64::consts::PI / 180.0;
/// χ²₂ at 99 %: the individual-compatibility gate for associating to an existing landmark.
pub const ASSOCIATION_GATE_CHI2: f64 = 9.21;
/// χ²₂ at 99.99 %: a sighting farther than this from every landmark starts a new landmark; in
/// between the two gates it is ambiguous and rejected.
pub const NEW_LANDMARK_GATE_CHI2: f64 = 18.42;
/// Default re-optimisation period (keyframes).
pub const REOPTIMIZE_EVERY: usize = 25;
/// Default minimum number of sightings for a landmark to be kept.
pub const MIN_SIGHTINGS: usize = 3;
/// Default robust kernel width: Cauchy with k = √9.21, so a sighting at the association gate
/// keeps half its weight.
pub const ROBUST_KERNEL_WIDTH: f64 = 3.035;
/// Prior σ on the first keyframe's position (m): weak, it only fixes the gauge.
pub const FIRST_POSE_PRIOR_SIGMA_XY: f64 = 0.01;
/// Prior σ on the first keyframe's heading (rad).
pub const FIRST_POSE_PRIOR_SIGMA_THETA: f64 = 0.001;
/// Sightings whose landmark is closer than this to the body origin are rejected (m).
pub const MIN_BODY_RANGE_M: f64 = 0.05;

/// Back-end parameters; [`Default`] uses the named consts of this module.
#[derive(Debug, Clone, PartialEq)]
pub struct SlamConfig {
    /// Odometry noise model.
    pub odometry_noise: OdometryNoise,
    /// Sighting noise model.
    pub sighting_noise: SightingNoise,
    /// Keyframe spacing in distance (m).
    pub keyframe_distance: f64,
    /// Keyframe spacing in turned angle (rad).
    pub keyframe_angle: f64,
    /// Gate (χ²₂) for associating to an existing landmark.
    pub association_gate: f64,
    /// Gate (χ²₂) beyond which a new landmark is started.
    pub new_landmark_gate: f64,
    /// Re-optimise every this many keyframes during association (≥ 1).
    pub reoptimize_every: usize,
    /// Landmarks with fewer sightings are dropped.
    pub min_sightings: usize,
    /// Kernel on the range-bearing factors.
    pub kernel: Option<RobustKernel>,
    /// Sightings whose label is in this range take this kernel instead of [`Self::kernel`]
    /// (`None`: every sighting takes [`Self::kernel`]).
    pub labelled_kernel: Option<(std::ops::Range<u64>, Option<RobustKernel>)>,
    /// Labels of the landmarks that get a marginal covariance (`None`: every landmark); the
    /// others get a zero matrix. Marginals cost two sparse solves per landmark.
    pub marginal_labels: Option<std::ops::Range<u64>>,
    /// Groups of labelled landmarks known to stand on one straight line each (a planted row),
    /// added to the final graph ([`build::add_line`]); empty for none.
    pub line_priors: Vec<LinePrior>,
    /// Pairs of labelled landmarks whose segment is known to stand at a right angle to one of
    /// the [`Self::line_priors`] (a corner landmark set out square to its row), added to the
    /// final graph with the lines ([`build::add_right_angle`]); empty for none.
    pub right_angle_priors: Vec<RightAnglePrior>,
    /// The optimiser stops when an iteration lowers the cost by less than this fraction
    /// ([`orchard_graph::Params::relative_tol`]; default GTSAM's 10⁻⁵).
    pub relative_tolerance: f64,
    /// With every sighting labelled, optimise the drive in sliding windows this long (m) while
    /// keyframes are added, so that the final solve starts near its optimum
    /// ([`solve::CHAIN_WINDOW_M`], the default); `None` solves once from dead reckoning.
    pub window_m: Option<f64>,
}

/// A prior that some labelled landmarks stand on one straight line: the trunks and end posts
/// of a planted row. The line is a variable of its own (an SE(2) pose whose x axis runs along
/// it), and each landmark's distance from it is a measurement of zero with `sigma_m`
/// ([`build::add_line`]), under the configuration's robust kernel so a trunk taken for the
/// wrong row is down-weighted.
#[derive(Debug, Clone, PartialEq)]
pub struct LinePrior {
    /// Labels of the landmarks on the line (unknown or dropped labels are skipped; a line with
    /// fewer than two of its landmarks kept is not added).
    pub labels: Vec<u64>,
    /// Standard deviation of each landmark's distance from the line (m).
    pub sigma_m: f64,
}

/// A prior that the segment between two labelled landmarks is perpendicular to a line prior:
/// the first paper's extra corner landmark, set out square to the tree rows from the row's end
/// post. The segment is a line variable of its own through both landmarks, and its direction
/// less the line's is a measurement of ±90° with `sigma_rad` ([`build::add_right_angle`]).
#[derive(Debug, Clone, PartialEq)]
pub struct RightAnglePrior {
    /// Index of the line in [`SlamConfig::line_priors`] (a line that was not added, or an index
    /// out of range, skips the prior).
    pub line: usize,
    /// Label of the segment's first landmark (the row's end post).
    pub from: u64,
    /// Label of its second landmark (the corner landmark).
    pub to: u64,
    /// Standard deviation of the angle between the segment and the line's normal (rad).
    pub sigma_rad: f64,
}

impl SlamConfig {
    /// The kernel of a sighting with `label` ([`Self::labelled_kernel`], else [`Self::kernel`]).
    pub fn kernel_for(&self, label: Option<u64>) -> Option<RobustKernel> {
        match (&self.labelled_kernel, label) {
            (Some((range, kernel)), Some(l)) if range.contains(&l) => *kernel,
            _ => self.kernel,
        }
    }
}

impl Default for SlamConfig {
    fn default() -> Self {
        Self {
            odometry_noise: OdometryNoise::default(),
            sighting_noise: SightingNoise::default(),
            keyframe_distance: KEYFRAME_DISTANCE_M,
            keyframe_angle: KEYFRAME_ANGLE_RAD,
            association_gate: ASSOCIATION_GATE_CHI2,
            new_landmark_gate: NEW_LANDMARK_GATE_CHI2,
            reoptimize_every: REOPTIMIZE_EVERY,
            min_sightings: MIN_SIGHTINGS,
            kernel: Some(RobustKernel::Cauchy(ROBUST_KERNEL_WIDTH)),
            marginal_labels: None,
            line_priors: Vec::new(),
            right_angle_priors: Vec::new(),
            window_m: Some(solve::CHAIN_WINDOW_M),
            labelled_kernel: None,
            relative_tolerance: orchard_graph::Params::default().relative_tol,
        }
    }
}

/// An optimised keyframe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeyframeEstimate {
    /// Time.
    pub stamp: Stamp,
    /// Optimised pose.
    pub pose: Iso2,
    /// Dead-reckoned (odometry) pose at the same time.
    pub odometry: Iso2,
}

/// A mapped landmark.
#[derive(Debug, Clone, PartialEq)]
pub struct Landmark {
    /// Index in [`SlamOutput::landmarks`].
    pub id: usize,
    /// Position in the odometry frame of the first keyframe (m).
    pub position: Vector2<f64>,
    /// Marginal covariance of the position (m²).
    pub covariance: Matrix2<f64>,
    /// Number of sightings used.
    pub sightings: usize,
    /// The given label, when sightings carried one.
    pub label: Option<u64>,
}

/// Counts and timings of a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SlamReport {
    /// Keyframes in the graph.
    pub keyframes: usize,
    /// Landmarks kept.
    pub landmarks: usize,
    /// Sightings used as factors in the final graph.
    pub sightings_used: usize,
    /// Sightings outside the odometry time span (skipped).
    pub sightings_outside_span: usize,
    /// Sightings with a non-finite or non-positive range, bearing or offset (rejected).
    pub sightings_non_finite: usize,
    /// Sightings rejected by the gates (ambiguous) or by a dropped landmark.
    pub sightings_rejected: usize,
    /// Landmarks dropped for having fewer than the minimum number of sightings.
    pub landmarks_dropped: usize,
    /// Landmarks merged into another in the re-association pass.
    pub landmarks_merged: usize,
    /// Optimisations run (periodic and final).
    pub optimizations: usize,
    /// Optimiser iterations over all optimisations.
    pub iterations: usize,
    /// χ² (robust) of the final graph.
    pub final_chi2: f64,
    /// Wall time of the whole run (s).
    pub seconds: f64,
}

/// Result of [`run`].
#[derive(Debug, Clone)]
pub struct SlamOutput {
    /// Keyframes in time order.
    pub keyframes: Vec<KeyframeEstimate>,
    /// Landmarks kept.
    pub landmarks: Vec<Landmark>,
    /// For every input sighting, the landmark it was used for (`None`: skipped or rejected).
    pub associations: Vec<Option<usize>>,
    /// Counts and timings.
    pub report: SlamReport,
}

/// Why the back end could not produce a map.
#[derive(Debug, thiserror::Error)]
pub enum SlamError {
    /// No odometry at all.
    #[error("odometry track is empty")]
    EmptyOdometry,
    /// Odometry time stamps decrease.
    #[error("odometry time goes backwards at pose {index}")]
    OdometryTimeBackwards {
        /// Index of the later pose.
        index: usize,
    },
    /// An odometry pose has a NaN or infinite field.
    #[error("odometry pose {index} is not finite")]
    OdometryNotFinite {
        /// Index of the pose.
        index: usize,
    },
    /// A parameter is out of range.
    #[error("invalid configuration: {0}")]
    BadConfig(String),
    /// Nothing survived to be a landmark.
    #[error(
        "no landmarks: {sightings} sighting(s), {outside_span} outside the odometry time span, \
         {non_finite} non-finite, {rejected} rejected, {dropped} landmark(s) seen too few times"
    )]
    NoLandmarks {
        /// Input sightings.
        sightings: usize,
        /// Of which outside the odometry span.
        outside_span: usize,
        /// Of which non-finite.
        non_finite: usize,
        /// Of which rejected by gating.
        rejected: usize,
        /// Landmarks dropped for too few sightings.
        dropped: usize,
    },
    /// The optimiser failed.
    #[error("optimiser: {0}")]
    Graph(#[from] GraphError),
}

impl SlamOutput {
    /// The odometry track corrected by the optimised keyframes: each pose is moved with the
    /// correction of the last keyframe at or before it (`x_k · odom_k⁻¹ · odom(t)`); poses before
    /// the first keyframe use the first keyframe's correction.
    pub fn corrected_track(
        &self,
        odometry: &[crate::odometry::PlanarPose],
    ) -> Vec<crate::odometry::PlanarPose> {
        let mut out = Vec::with_capacity(odometry.len());
        for p in odometry {
            let k = self.keyframes.partition_point(|k| k.stamp <= p.stamp);
            let Some(kf) = self.keyframes.get(k.saturating_sub(1)) else {
                out.push(*p);
                continue;
            };
            let odom = orchard_core::se2::from_xytheta(p.x, p.y, p.theta);
            let corrected = kf.pose * kf.odometry.inverse() * odom;
            let dtheta =
                orchard_core::wrap_angle(corrected.rotation.angle() - odom.rotation.angle());
            out.push(crate::odometry::PlanarPose {
                stamp: p.stamp,
                x: corrected.translation.vector.x,
                y: corrected.translation.vector.y,
                theta: p.theta + dtheta,
                distance: p.distance,
            });
        }
        out
    }
}

#[cfg(test)]
mod tests;
