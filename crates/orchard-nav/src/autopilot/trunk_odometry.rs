//! Along-lane motion from the trunks beside the lane: the encoder's slip rate and its
//! accumulated along-track error, estimated online, so the localizer's predict uses the
//! distance the lidar saw rather than the one the slipping wheel reports.
//!
//! Between the row-end posts (seen within about 30 m) nothing else measures the motion along
//! the lane, and a wheel that slips by a few per cent (more uphill than downhill, most just
//! after a turn on wet headland grass, and with a random part correlated over seconds) moves
//! the estimate along the lane. The trunks are fixed in the world and the rotating scanner's
//! low band slices each of them on many scan lines while it is within
//! [`orchard_mapping::trunks::MAX_RANGE_M`]: their apparent motion against the encoder distance
//! measures the slip (a visual-odometry-like chain along one axis).
//!
//! Frame: a lane frame fixed at the last reset, x along the localizer's heading θ_ref then;
//! the encoder displacement in it is (P, Q) = Σ Δs_enc·(cos, sin)(θₘ − θ_ref), θₘ the heading
//! over each increment: the localizer's, which the rows and posts correct in steps (by 1-2°
//! just after a turn, whose yaw the encoder over-counts on wet grass). Placed with the new
//! heading, every trunk already tracked would jump by −a_y·Δθ along (6 cm per degree at
//! 2.5 m to the side) and the jumps would read as slip; so at each step the open tracks are
//! turned with the heading about the vehicle ([`TrunkOdometry::realign`]): they stay where
//! the next sightings put them. A heading held from the reset on the encoder's yaw alone
//! would keep the error the localizer had at the reset for the whole lane, while the rows
//! bring the localizer's back within metres; through the trunks of the farther rows
//! (a_y·δ: 0.28 m for 2° at 8 m to the side) that error would be handed on as slip. An error in
//! θ_ref only turns the lane frame, in which the trunks stay fixed all the same. A trunk
//! sighting at l in the vehicle frame lies at (P, Q) + R(θ − θ_ref)·l; its x coordinate X,
//! for trunk j fixed at X*ⱼ, is
//!
//! X = X*ⱼ + e + c·ℓ,
//!
//! where e = P − S is the encoder's accumulated along error (S the true displacement),
//! ℓ = [R(θ − θ_ref)·(l − o)]ₓ/|l − o| the along component of the line of sight from the sensor
//! origin o, and c the mean error of the nominal trunk radius (the axis is placed c too far
//! along the line of sight; that direction turns from ahead to behind as the vehicle passes,
//! so left out c would read as a slip of about 2c over 30 m: 10⁻³ for c = 1.5 cm).
//!
//! Filter: a one-dimensional EKF-SLAM (Smith, Self & Cheeseman's stochastic map) over
//! z = (e, b, c, X*₁ … X*ₙ), b = de/dP the slip rate and X*ⱼ the open trunk tracks. Predict per
//! encoder increment Δs: e += b·Δs, with process noise [`SLIP_VAR_PER_M`]·|Δs| on e (the random
//! slip) and `slip_rate_var_per_m`·|Δs| on b (the slip rate changes with the grade and the
//! ground). A sighting of track j updates z with H = (1, 0, ℓ, 0 … 1ⱼ … 0) and variance
//! [`SIGHTING_SIGMA_M`]²; a new track is added with X*ⱼ = X − e − c·ℓ and its covariance and
//! cross-covariances from (e, c) (so a trunk first seen while ê lags the truth is corrected
//! when ê is, and the lag is not handed down the chain of trunks, as a filter on e alone with
//! X*ⱼ fixed at first sight does). The localizer is fed Δs = Δs_enc − Δê.
//!
//! The state is reset (tracks dropped, e = 0, b and c at their priors, θ_ref = θ) when the
//! heading leaves θ_ref by more than [`RESET_HEADING_RAD`]: each lane, driven in its own
//! direction and on its own grade, gets its own slip. Sightings are only used while the
//! steering angle is below [`MAX_STEER_RAD`] (row following on a cross slope steers a few
//! degrees; the lane frame's along axis must stay the direction of travel). The autopilot runs
//! it on the row legs only ([`TrunkOdometry::pause`] elsewhere), and corrects the predict with
//! it only when the localizer has no map trunks to use
//! ([`TrunkOdometryConfig::with_map_trunks`]): with them the along position is measured at
//! every burst of trunk cuts, and this chain's per-burst steps only add their errors.
//!
//! Sightings nearer than [`MIN_LATERAL_M`] to the line of travel are not used: trunks stand
//! beside the lane, and what the low band finds on the driving line is ground rising into it
//! as the vehicle pitches off a hump (on `steep` seed 3 one such sighting set the slip rate to
//! −9 % at a lane entry) or an obstacle.
//!
//! Tracking: tracks are predicted at X*ⱼ + ê + ĉ·ℓ, where a fixed trunk stays put however far
//! the encoder has run. A line's sightings are first shifted by their common along drift
//! against the open tracks (the mode of the offsets, counted in distinct sightings and
//! tracks, [`TrunkOdometry::line_shift`]; the
//! scanner slices the two rows in bursts 2.7 m apart, and right after a turn the slip is not
//! yet known), then each joins the nearest track within [`TRACK_GATE_M`] not yet joined by the
//! same line, else starts one. A joined sighting whose innovation exceeds the
//! χ²₁(0.999) gate is not used. A track not seen over [`TRACK_CLOSE_M`] of driving is dropped
//! from the state (marginalised).
//!
//! Known failure cases: a tree row with few trunks (gaps, young plantings) gives fewer
//! sightings, and with none there is no correction: the encoder's nominal scale and the
//! localizer's default distance noise apply (`tests::no_estimate_from_too_few_sightings`). The
//! slip in the turn, before the lane's trunks are in view, is not measured here; the posts of
//! the row end and the localizer's along noise cover it. The along error is relative to the
//! trunks seen since the lane was entered: it drifts slowly with the chain of trunk handovers,
//! which the localizer's along noise while tracking
//! ([`TrunkOdometryConfig::tracked_distance_var_per_m`]) covers.

use nalgebra::{DMatrix, DVector};
use orchard_core::{wrap_angle, Vec2};

/// Tracks more than this apart from a sighting are not joined (m): a quarter of the 1.2 m
/// tree spacing.
pub const TRACK_GATE_M: f64 = 0.3;
/// Sightings nearer than this to the vehicle's own line of travel (m) are not trunks beside
/// the lane but something on the driving line (ground rising into the low band as the
/// vehicle pitches off a hump, an obstacle): trunks stand half a lane width (2.5 m on a 5 m
/// lane) either side.
pub const MIN_LATERAL_M: f64 = 1.0;
/// Offsets to the open tracks that agree within this make a line's common along drift (m).
pub const SHIFT_AGREEMENT_M: f64 = 0.05;
/// Largest along drift searched for between a line and a track (m): under half the 1.2 m
/// tree spacing, so the neighbouring trunk is never the nearer match.
pub const MAX_SHIFT_M: f64 = 0.5;
/// A track not seen over this much driving is dropped (m).
pub const TRACK_CLOSE_M: f64 = 12.0;
/// The state resets when the heading leaves the lane frame's by more than this (rad): 15°.
pub const RESET_HEADING_RAD: f64 = 0.2618;
/// Sightings are used only while |steering angle| is below this (rad): 10°.
pub const MAX_STEER_RAD: f64 = 0.1745;
/// σ of the prior on the radius error c (m).
pub const RADIUS_PRIOR_SIGMA_M: f64 = 0.03;
/// σ of the prior on the slip rate b at a reset: 4 %, the slip of a wet 4-8° grade.
pub const SLIP_RATE_PRIOR_SIGMA: f64 = 0.04;
/// σ of one sighting's along coordinate (m): 1 cm of range noise, the trunk's shape and the
/// heading's error over the 2.5 m to the row.
pub const SIGHTING_SIGMA_M: f64 = 0.02;
/// Largest |b| = |1 − s| believed for the scale handed on: 8 %, the slip of a wet 4-8° grade
/// (3.5-7 % on `steep`) plus the wheel-radius error, with margin.
pub const MAX_SCALE_ERROR: f64 = 0.08;
/// Growth of the along error's variance per metre from the random slip (m²/m): an
/// Ornstein–Uhlenbeck slip of σ 0.4 % and 3 s correlation at 1.5 m/s, 2·σ²·τ·v.
pub const SLIP_VAR_PER_M: f64 = 1.5e-4;
/// Innovation gate of one sighting: χ²₁(0.999).
pub const SIGHTING_GATE_CHI2: f64 = 10.83;
/// Fewest sightings of earlier-seen tracks in a line for it to count as tracking.
pub const MIN_LINE_TRACKS: usize = 3;
/// The along error counts as tracked for this long after the last line that measured it (m).
pub const TRACKED_FOR_M: f64 = 6.0;
/// Most open tracks kept in the state; the oldest-seen beyond it are dropped.
pub const MAX_TRACKS: usize = 80;

/// Settings of the trunk odometry and of how the localizer uses it.
#[derive(Debug, Clone, PartialEq)]
pub struct TrunkOdometryConfig {
    /// Correct the localizer's predict (true), or predict with the raw encoder distance.
    /// Default true.
    pub enabled: bool,
    /// Correct it also while the localizer uses the map's trunks. Default false: those (with
    /// the inner rows' trunks learned on the drive) fix the position along the lane directly
    /// at every burst of trunk cuts, and the trunk chain's own per-burst steps (a few per cent
    /// of slip rate, up to 0.2 m of along error between bursts on `steep`) then only add their
    /// errors (docs/BENCHMARKS.md, "Learned trunks, row-line screen, trunk odometry only
    /// without map trunks"). The autopilot then corrects with it only where no trunk fix came
    /// for [`TRUNK_FIX_GAP_M`] ([`Self::corrects`]).
    pub with_map_trunks: bool,
    /// Random walk of the slip rate b (1/m): its variance grows by this per metre. Default
    /// 10⁻⁵ (b may move by 1 % over 10 m, as it does in the first metres after a turn on wet
    /// grass).
    pub slip_rate_var_per_m: f64,
    /// The slip rate is handed on as a scale while its σ is below this. Default 1.5·10⁻³
    /// (15 cm over 100 m).
    pub max_sigma: f64,
    /// q_s with only the slip rate in use: tracked_distance_var_per_m + σ(b)²·gap_m, the
    /// random walk whose variance after `gap_m` equals the rate's, (σ(b)·gap_m)². Default
    /// 60 m, the stretch of a 110 m row where no post is in view.
    pub gap_m: f64,
    /// q_s while the along error is tracked (m²/m): the drift of the trunk chain. Default
    /// 2·10⁻⁴ (11 cm 1-σ over 60 m), a tenth of the localizer's default. The slip rate's own
    /// variance times [`TRACKED_FOR_M`] is added to it: between the lines that measure it the
    /// along error is extrapolated with b, so a rate still near its prior (a lane's first
    /// metres) leaves the localizer's along noise loose for the posts and the map's trunks.
    pub tracked_distance_var_per_m: f64,
}

impl Default for TrunkOdometryConfig {
    fn default() -> Self {
        TrunkOdometryConfig {
            enabled: true,
            with_map_trunks: false,
            slip_rate_var_per_m: 1e-5,
            max_sigma: 1.5e-3,
            gap_m: 60.0,
            tracked_distance_var_per_m: 2e-4,
        }
    }
}

/// Distance driven without a trunk fix (map or learned trunks) after which the trunk odometry
/// corrects the predict again (m): the localizer tries a trunk update once per metre
/// (`LocalizerConfig::trunk_every_m`), so three metres without one mean no trunks of the map
/// are beside the lane there (between two inner rows not yet learned).
pub const TRUNK_FIX_GAP_M: f64 = 3.0;

impl TrunkOdometryConfig {
    /// Whether the trunk odometry corrects the predict `since_trunk_fix_m` after the
    /// localizer's last trunk fix: when it is enabled, and either allowed beside the map's
    /// trunks ([`Self::with_map_trunks`]) or without a fix for more than [`TRUNK_FIX_GAP_M`].
    pub fn corrects(&self, since_trunk_fix_m: f64) -> bool {
        self.enabled && (self.with_map_trunks || since_trunk_fix_m > TRUNK_FIX_GAP_M)
    }

    /// Checks the fields; the error names the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        for (key, v) in [("max_sigma", self.max_sigma), ("gap_m", self.gap_m)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "autopilot config trunk_odometry.{key} must be finite and > 0, found {v}"
                ));
            }
        }
        for (key, v) in [
            (
                "tracked_distance_var_per_m",
                self.tracked_distance_var_per_m,
            ),
            ("slip_rate_var_per_m", self.slip_rate_var_per_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!(
                    "autopilot config trunk_odometry.{key} must be finite and ≥ 0, found {v}"
                ));
            }
        }
        Ok(())
    }
}

/// A usable scale estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScaleEstimate {
    /// s: true distance per encoder distance.
    pub scale: f64,
    /// 1-σ of s.
    pub sigma: f64,
    /// c: mean radius error of the trunk axes (m, positive when placed too far).
    pub radius_error_m: f64,
}

/// What the localizer's predict is fed for one encoder increment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correction {
    /// Distance driven (m).
    pub distance_m: f64,
    /// q_s for the increment (m²/m).
    pub distance_var_per_m: f64,
}

impl Correction {
    /// The encoder's distance as it is, with the localizer's own q_s `default_q`.
    pub fn uncorrected(distance_m: f64, default_q: f64) -> Self {
        Correction {
            distance_m,
            distance_var_per_m: default_q,
        }
    }
}

/// Indices of e, b and c in the state; tracks follow.
const E: usize = 0;
const B: usize = 1;
const C: usize = 2;
const FIXED: usize = 3;

/// One open trunk track: its state index is FIXED + its position in `TrunkOdometry::tracks`.
#[derive(Debug, Clone)]
struct Track {
    /// Lateral coordinate of the last sighting in the lane frame (m).
    last_y: f64,
    /// P at the last sighting.
    last_p: f64,
    /// Index of the line that last joined it.
    line: u64,
}

/// The trunk odometry (module docs).
#[derive(Debug, Clone)]
pub struct TrunkOdometry {
    theta_ref: Option<f64>,
    /// The heading the sightings are placed with: the localizer's at the start of each
    /// increment, advanced by the encoder's heading change over it (module docs, "Frame").
    theta: f64,
    /// Encoder displacement (P, Q) in the lane frame.
    pq: Vec2,
    steering: bool,
    tracks: Vec<Track>,
    lines: u64,
    /// State z and covariance.
    z: DVector<f64>,
    p: DMatrix<f64>,
    /// Corrections of ê by the sightings not yet handed to the localizer.
    pending: f64,
    /// P of the last line that measured ê.
    measured_at: Option<f64>,
    /// Sightings of earlier-seen tracks used since the reset.
    used: usize,
}

impl Default for TrunkOdometry {
    fn default() -> Self {
        TrunkOdometry::new()
    }
}

impl TrunkOdometry {
    /// An estimator with no lane frame yet (the first [`TrunkOdometry::drive`] sets one).
    pub fn new() -> Self {
        let mut t = TrunkOdometry {
            theta_ref: None,
            theta: 0.0,
            pq: Vec2::zeros(),
            steering: false,
            tracks: Vec::new(),
            lines: 0,
            z: DVector::zeros(FIXED),
            p: DMatrix::zeros(FIXED, FIXED),
            pending: 0.0,
            measured_at: None,
            used: 0,
        };
        t.reset_state();
        t
    }

    fn reset_state(&mut self) {
        self.tracks.clear();
        self.z = DVector::zeros(FIXED);
        self.p = DMatrix::zeros(FIXED, FIXED);
        self.p[(B, B)] = SLIP_RATE_PRIOR_SIGMA * SLIP_RATE_PRIOR_SIGMA;
        self.p[(C, C)] = RADIUS_PRIOR_SIGMA_M * RADIUS_PRIOR_SIGMA_M;
        self.pq = Vec2::zeros();
        self.pending = 0.0;
        self.measured_at = None;
        self.used = 0;
    }

    fn reset(&mut self, theta: f64) {
        self.reset_state();
        self.theta_ref = Some(theta);
        self.theta = theta;
    }

    /// Stops the estimate until the next [`TrunkOdometry::drive`], which starts a new lane
    /// frame (the autopilot pauses it off the row legs).
    pub fn pause(&mut self) {
        if self.theta_ref.is_some() {
            self.reset_state();
            self.theta_ref = None;
        }
    }

    /// The slip rate b and its σ, once it is known well enough to hand on.
    fn slip_rate(&self, max_sigma: f64) -> Option<(f64, f64)> {
        let (b, s) = (self.z[B], self.p[(B, B)].max(0.0).sqrt());
        (self.used >= MIN_LINE_TRACKS && s <= max_sigma && b.abs() <= MAX_SCALE_ERROR)
            .then_some((b, s))
    }

    /// One encoder increment: `distance_m` as the encoder reports it, `heading_rad` the
    /// localizer's heading over the increment (it sets the lane frame, says when to reset it, and
    /// the sightings are placed with it), `heading_change_rad` the encoder's heading change over it, `steer_rad` the steering
    /// angle; returns what the localizer should predict with (`default_q` its q_s without
    /// trunks).
    pub fn drive(
        &mut self,
        distance_m: f64,
        heading_rad: f64,
        heading_change_rad: f64,
        steer_rad: f64,
        cfg: &TrunkOdometryConfig,
        default_q: f64,
    ) -> Correction {
        let Some(r) = self
            .theta_ref
            .filter(|r| wrap_angle(heading_rad - r).abs() <= RESET_HEADING_RAD)
        else {
            self.reset(heading_rad - 0.5 * heading_change_rad);
            self.theta += heading_change_rad;
            return Correction::uncorrected(distance_m, default_q);
        };
        self.realign(heading_rad - 0.5 * heading_change_rad);
        let mid = self.theta + 0.5 * heading_change_rad;
        self.theta += heading_change_rad;
        let (s, c) = wrap_angle(mid - r).sin_cos();
        self.pq += Vec2::new(c, s) * distance_m;
        self.steering = steer_rad.abs() > MAX_STEER_RAD;
        // e += b·Δs: F = I + Δs·(row e, column b).
        let ds = distance_m;
        let de = self.z[B].clamp(-MAX_SCALE_ERROR, MAX_SCALE_ERROR) * ds;
        self.z[E] += de;
        let n = self.z.len();
        for k in 0..n {
            let v = self.p[(B, k)];
            self.p[(E, k)] += ds * v;
        }
        for k in 0..n {
            let v = self.p[(k, B)];
            self.p[(k, E)] += ds * v;
        }
        self.p[(E, E)] += SLIP_VAR_PER_M * ds.abs();
        self.p[(B, B)] += cfg.slip_rate_var_per_m * ds.abs();
        let handed = de + self.pending;
        self.pending = 0.0;
        if !cfg.enabled {
            return Correction::uncorrected(distance_m, default_q);
        }
        let tracked = self
            .measured_at
            .is_some_and(|p| (self.pq.x - p).abs() <= TRACKED_FOR_M);
        let sb2 = self.p[(B, B)].max(0.0);
        let q = match self.slip_rate(cfg.max_sigma) {
            _ if tracked => cfg.tracked_distance_var_per_m + sb2 * TRACKED_FOR_M,
            Some((_, sb)) => cfg.tracked_distance_var_per_m + sb * sb * cfg.gap_m,
            None => default_q,
        };
        Correction {
            distance_m: distance_m - handed,
            distance_var_per_m: q,
        }
    }

    /// Turns the heading the sightings are placed with to `heading` (the localizer's before
    /// the increment), and every open track with it about the vehicle: a turn by Δ places a
    /// trunk at (a_x, a_y) from the vehicle Δ·(−a_y, a_x) further, so each track's X* moves by
    /// −Δ·a_y and its lateral coordinate by Δ·a_x, and the trunks already seen stay where the
    /// next sightings put them (module docs, "Frame").
    fn realign(&mut self, heading: f64) {
        let d = wrap_angle(heading - self.theta);
        if d == 0.0 || !d.is_finite() {
            return;
        }
        for j in 0..self.tracks.len() {
            let ax = self.z[FIXED + j] + self.z[E] - self.pq.x;
            let ay = self.tracks[j].last_y - self.pq.y;
            self.z[FIXED + j] -= d * ay;
            self.tracks[j].last_y += d * ax;
        }
        self.theta += d;
    }

    /// Scalar EKF update with measurement row `h` (sparse: (index, coefficient)), innovation
    /// `nu` and variance `r`; `None` (and no update) when the innovation is outside the gate.
    fn update(&mut self, h: &[(usize, f64)], nu: f64, r: f64) -> Option<f64> {
        let n = self.z.len();
        let mut ph = DVector::zeros(n);
        for &(k, v) in h {
            ph.axpy(v, &self.p.column(k), 1.0);
        }
        let s = h.iter().map(|&(k, v)| v * ph[k]).sum::<f64>() + r;
        if s.is_nan() || s <= 0.0 || nu * nu / s > SIGHTING_GATE_CHI2 {
            return None;
        }
        let k = ph / s;
        let de = k[E] * nu;
        self.z.axpy(nu, &k, 1.0);
        self.p.ger(-s, &k, &k, 1.0);
        Some(de)
    }

    /// Adds a track at X* = X − e − c·ℓ.
    fn add_track(&mut self, x: f64, ell: f64, y: f64, var_x: f64, p: f64, line: u64) {
        if self.tracks.len() >= MAX_TRACKS {
            let oldest = (0..self.tracks.len())
                .min_by(|&a, &b| self.tracks[a].line.cmp(&self.tracks[b].line))
                .unwrap_or(0);
            self.drop_track(oldest);
        }
        let n = self.z.len();
        // J = ∂X*/∂(e, c) = (−1, −ℓ); the new row is −(P_e· + ℓ·P_c·).
        let cross: DVector<f64> = -(self.p.column(E) + self.p.column(C) * ell);
        let var = self.p[(E, E)] + ell * ell * self.p[(C, C)] + 2.0 * ell * self.p[(E, C)] + var_x;
        let mut pn = DMatrix::zeros(n + 1, n + 1);
        pn.view_mut((0, 0), (n, n)).copy_from(&self.p);
        for k in 0..n {
            pn[(n, k)] = cross[k];
            pn[(k, n)] = cross[k];
        }
        pn[(n, n)] = var;
        self.p = pn;
        let x_star = x - self.z[E] - self.z[C] * ell;
        self.z = std::mem::take(&mut self.z).insert_row(n, x_star);
        self.tracks.push(Track {
            last_y: y,
            last_p: p,
            line,
        });
    }

    fn drop_track(&mut self, j: usize) {
        let k = FIXED + j;
        self.p = std::mem::take(&mut self.p).remove_row(k).remove_column(k);
        self.z = std::mem::take(&mut self.z).remove_row(k);
        self.tracks.remove(j);
    }

    /// Where the state places track j's axis for a sighting with along line of sight `ell`.
    fn predicted_x(&self, j: usize, ell: f64) -> f64 {
        self.z[FIXED + j] + self.z[E] + self.z[C] * ell
    }

    /// The trunks of one scan line, each as (axis, sensor origin) in the vehicle frame of the
    /// newest encoder pose, placed with the heading of the last increment (module docs,
    /// "Frame"); `heading_sigma_rad` is the localizer's heading 1-σ (a heading error δ moves a
    /// trunk y to the side by −y·δ along, which enters each sighting's variance).
    pub fn push_line(
        &mut self,
        hits: impl IntoIterator<Item = (Vec2, Vec2)>,
        heading_sigma_rad: f64,
    ) {
        let Some(r) = self.theta_ref else { return };
        let heading_rad = self.theta;
        if self.steering || wrap_angle(heading_rad - r).abs() > RESET_HEADING_RAD {
            return;
        }
        self.lines += 1;
        let line = self.lines;
        let (s, c) = wrap_angle(heading_rad - r).sin_cos();
        let rot = |v: Vec2| Vec2::new(c * v.x - s * v.y, s * v.x + c * v.y);
        let p = self.pq.x;
        // The line's sightings in the lane frame: (X, Y, ℓ, variance of X).
        let sightings: Vec<(f64, f64, f64, f64)> = hits
            .into_iter()
            .filter(|(axis, _)| axis.y.abs() >= MIN_LATERAL_M)
            .filter_map(|(axis, origin)| {
                let sight = axis - origin;
                let range = sight.norm();
                (range > 1e-6 && range.is_finite()).then(|| {
                    let a = rot(axis);
                    let q = a + self.pq;
                    (
                        q.x,
                        q.y,
                        rot(sight).x / range,
                        SIGHTING_SIGMA_M * SIGHTING_SIGMA_M + (a.y * heading_sigma_rad).powi(2),
                    )
                })
            })
            .filter(|(x, y, ell, var)| {
                x.is_finite() && y.is_finite() && ell.is_finite() && var.is_finite()
            })
            .collect();
        let shift = self.line_shift(&sightings, line, p);
        // Associate against the predicted positions (shifted by the line's common drift).
        let mut joined: Vec<(usize, f64, f64, f64, f64)> = Vec::new();
        let mut fresh: Vec<(f64, f64, f64, f64)> = Vec::new();
        for &(x, y, ell, var) in &sightings {
            let best = (0..self.tracks.len())
                .filter(|&j| self.tracks[j].line != line)
                .map(|j| {
                    (
                        j,
                        Vec2::new(
                            x - shift - self.predicted_x(j, ell),
                            y - self.tracks[j].last_y,
                        )
                        .norm(),
                    )
                })
                .filter(|(_, d)| *d <= TRACK_GATE_M)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            match best {
                Some((j, _)) => {
                    self.tracks[j].line = line;
                    joined.push((j, x, y, ell, var));
                }
                None => fresh.push((x, y, ell, var)),
            }
        }
        let mut used = 0;
        for &(j, x, y, ell, var) in &joined {
            let nu = x - self.predicted_x(j, ell);
            if let Some(de) = self.update(&[(E, 1.0), (C, ell), (FIXED + j, 1.0)], nu, var) {
                self.pending += de;
                let t = &mut self.tracks[j];
                t.last_y = y;
                t.last_p = p;
                used += 1;
            }
        }
        if used > 0 {
            self.p = 0.5 * (&self.p + self.p.transpose());
        }
        if used >= MIN_LINE_TRACKS {
            self.measured_at = Some(p);
        }
        self.used += used;
        for (x, y, ell, var) in fresh {
            self.add_track(x, ell, y, var, p, line);
        }
        // A state that is no longer finite (it cannot become so from finite sightings, but a
        // filter fed on for hours must not carry it on) starts the lane over.
        if !(self.z.iter().all(|v| v.is_finite()) && self.p.iter().all(|v| v.is_finite())) {
            self.reset_state();
            return;
        }
        let mut j = 0;
        while j < self.tracks.len() {
            if (p - self.tracks[j].last_p).abs() > TRACK_CLOSE_M {
                self.drop_track(j);
            } else {
                j += 1;
            }
        }
    }

    /// The along drift common to one line's trunks since their tracks were last seen: the
    /// mode of the along offsets from the predicted tracks within [`TRACK_GATE_M`] across and
    /// [`TRACK_GATE_M`] plus [`MAX_SCALE_ERROR`] per metre driven since each track's last
    /// sighting along (at most [`MAX_SHIFT_M`]), when the offsets of at least
    /// [`MIN_LINE_TRACKS`] distinct sightings to as many distinct tracks agree within
    /// [`SHIFT_AGREEMENT_M`]; 0 otherwise.
    fn line_shift(&self, sightings: &[(f64, f64, f64, f64)], line: u64, p: f64) -> f64 {
        // (offset, sighting index, track index).
        let mut offsets: Vec<(f64, usize, usize)> = Vec::new();
        for (i, &(x, y, ell, _)) in sightings.iter().enumerate() {
            for (j, t) in self
                .tracks
                .iter()
                .enumerate()
                .filter(|(_, t)| t.line != line)
            {
                let dx = x - self.predicted_x(j, ell);
                let reach =
                    (TRACK_GATE_M + MAX_SCALE_ERROR * (p - t.last_p).abs()).min(MAX_SHIFT_M);
                if (y - t.last_y).abs() <= TRACK_GATE_M && dx.abs() <= reach {
                    offsets.push((dx, i, j));
                }
            }
        }
        offsets.sort_by(|a, b| a.0.total_cmp(&b.0));
        // The window of width 2·SHIFT_AGREEMENT_M over the sorted offsets with the most
        // distinct sightings and distinct tracks in it: one trunk cut twice in a line, or
        // one sighting within reach of two tracks, is one piece of evidence, not two.
        // The windows hold a few offsets each, so the distinct ones are counted in place.
        let distinct = |w: &[(f64, usize, usize)], key: fn(&(f64, usize, usize)) -> usize| {
            (0..w.len())
                .filter(|&k| !w[..k].iter().any(|o| key(o) == key(&w[k])))
                .count()
        };
        let (mut best, mut support, mut lo) = ((0usize, 0usize), 0usize, 0usize);
        for hi in 0..offsets.len() {
            while offsets[hi].0 - offsets[lo].0 > 2.0 * SHIFT_AGREEMENT_M {
                lo += 1;
            }
            let w = &offsets[lo..=hi];
            if w.len() <= support {
                continue;
            }
            let n = distinct(w, |o| o.1).min(distinct(w, |o| o.2));
            if n > support {
                (best, support) = ((lo, hi + 1), n);
            }
        }
        if support < MIN_LINE_TRACKS {
            return 0.0;
        }
        let window = &offsets[best.0..best.1];
        window.iter().map(|o| o.0).sum::<f64>() / window.len() as f64
    }

    /// The scale estimate, when the slip rate is known to 1 % and its |1 − s| is plausible.
    pub fn estimate(&self) -> Option<ScaleEstimate> {
        self.slip_rate(0.01).map(|(b, sigma)| ScaleEstimate {
            scale: 1.0 - b,
            sigma,
            radius_error_m: self.z[C],
        })
    }

    /// ê, the encoder's along error accumulated since the lane frame was set (m), and its 1-σ.
    pub fn along_error(&self) -> (f64, f64) {
        (self.z[E], self.p[(E, E)].max(0.0).sqrt())
    }
}

#[cfg(test)]
#[path = "trunk_odometry_tests.rs"]
mod tests;
