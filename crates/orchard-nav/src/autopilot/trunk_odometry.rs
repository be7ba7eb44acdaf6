//! Along-lane motion from the trunks beside the lane: the encoder's distance scale and its
//! accumulated along-track error, estimated online, so the localizer's predict uses the
//! distance the lidar saw rather than the one the slipping wheel reports.
//!
//! Between the row-end posts (seen within about 30 m) nothing else measures the motion along
//! the lane, and a wheel that slips by a fraction of a percent (more uphill than downhill, and
//! with a random part correlated over seconds) moves the estimate along the lane. The trunks
//! are fixed in the world and the rotating scanner's low band slices each of them on many scan
//! lines while it is within [`orchard_mapping::trunks::MAX_RANGE_M`]: their apparent motion
//! against the encoder distance measures the slip (a visual-odometry-like chain along one
//! axis).
//!
//! Frame: a lane frame fixed at the last reset, x along the heading θ_ref then; the encoder
//! displacement in it is (P, Q) = Σ Δs_enc·(cos, sin)(θₘ − θ_ref), θₘ the localizer's heading
//! over each increment (corrected by the rows, so it does not drift as the odometry's own
//! heading does). A trunk sighting at l in the vehicle frame lies at (P, Q) + R(θ − θ_ref)·l;
//! its x coordinate X, for a trunk fixed at X*, is
//!
//! X = X* + e(P) + c·ℓ,
//!
//! where e(P) = P − S(P) is the encoder's accumulated along error (S the true displacement),
//! ℓ = [R(θ − θ_ref)·(l − o)]ₓ/|l − o| the along component of the line of sight from the sensor
//! origin o, and c the mean error of the nominal trunk radius (the axis is placed c too far
//! along the line of sight; that direction turns from ahead to behind as the vehicle passes,
//! so left out c would look like a slope of about 2c over 30 m: 10⁻³ for c = 1.5 cm).
//!
//! Scale: with e(P) ≈ b·P + const over the forgetting length, b = 1 − s (s the true distance
//! per encoder distance), least squares for (b, c) with a free intercept per trunk track
//! (profiled out by centring each track's sums), each sighting's weight decaying as
//! exp(−D/L) over the distance D driven since (L = [`TrunkOdometryConfig::forget_m`]), and a
//! weak prior c ~ N(0, [`RADIUS_PRIOR_SIGMA_M`]²):
//!
//! (b, c) = M⁻¹·v,  M = Σⱼ Cⱼ[(P, ℓ)(P, ℓ)ᵀ] + diag(0, σ_n²/σ_c²),  v = Σⱼ Cⱼ[(P, ℓ)·X],
//!
//! Cⱼ[·] the weighted centred sums of track j; σ(b)² = σ̂²·(M⁻¹)₀₀, σ̂² the residual variance
//! (at least [`MIN_RESIDUAL_SIGMA_M`]²) over the degrees of freedom left by the intercepts.
//!
//! Along error: a scalar Kalman filter on e. Predict per increment: ê += b̂·Δs_enc (b̂ = 0
//! until the fit is usable), V += [`SLIP_VAR_PER_M`]·|Δs_enc| (the random slip). Update per
//! scan line: a sighting of track j measures e as mⱼ = X − c·ℓ − X̂*ⱼ, with X̂*ⱼ the mean of
//! X − ê − c·ℓ over the track's earlier sightings and variance Rⱼ = σ̂²·(1 + 1/nⱼ); the line's
//! measurements within [`OUTLIER_M`] of their median are fused as their inverse-variance mean
//! (not gated against ê, so an ê that has run off is pulled back; variance at least
//! [`MIN_LINE_SIGMA_M`]², since the tracks share the past ê they were placed with). The
//! localizer is then fed Δs = Δs_enc − Δê.
//!
//! The state is reset (tracks and sums cleared, P = Q = ê = V = 0, θ_ref = θ) when the
//! heading leaves θ_ref by more than [`RESET_HEADING_RAD`]: each lane, driven in its own
//! direction and on its own grade, gets its own scale. Sightings are only used while the
//! steering angle is below [`MAX_STEER_RAD`] (in the turns the slip differs).
//!
//! Tracking: a sighting joins the nearest track within [`TRACK_GATE_M`] not yet joined by the
//! same line, else starts one; a sighting more than [`OUTLIER_M`] from its track's fit is not
//! used (the fit's slope enters that prediction only once it is known to [`PREDICT_MAX_SIGMA`]:
//! a slope fitted over the first few metres of a lane is no reason to reject what follows, and
//! on `steep` such a fit, b = −1.9 from 2 m, once rejected every later sighting and left the
//! lane's 2.8 % slip uncorrected); a track not seen
//! over [`TRACK_CLOSE_M`] of driving is closed (its centred sums stay
//! in the scale fit, decaying).
//!
//! Known failure cases: a tree row with few trunks (gaps, young plantings) gives fewer
//! sightings, and with none there is no correction: the encoder's nominal scale and the
//! localizer's default distance noise apply (`tests::no_estimate_from_too_few_sightings`). The
//! along error is relative to the trunks seen since the lane was entered: it drifts slowly
//! with the chain of trunk handovers, which the localizer's along noise while tracking
//! ([`TrunkOdometryConfig::tracked_distance_var_per_m`]) covers.

use orchard_core::{wrap_angle, Vec2};

/// Tracks more than this apart from a sighting are not joined (m): a quarter of the 1.2 m
/// tree spacing.
pub const TRACK_GATE_M: f64 = 0.3;
/// A track not seen over this much driving is closed (m).
pub const TRACK_CLOSE_M: f64 = 12.0;
/// A sighting farther than this from its track's fit is not used (m).
pub const OUTLIER_M: f64 = 0.08;
/// The state resets when the heading leaves the lane frame's by more than this (rad): 15°.
pub const RESET_HEADING_RAD: f64 = 0.2618;
/// Sightings are used only while |steering angle| is below this (rad): 3°.
pub const MAX_STEER_RAD: f64 = 0.0524;
/// σ of the prior on the radius error c (m).
pub const RADIUS_PRIOR_SIGMA_M: f64 = 0.03;
/// Nominal σ of a sighting's along coordinate, for the weight of the radius prior (m).
const NOMINAL_SIGHTING_SIGMA_M: f64 = 0.02;
/// Floor of the residual σ of a sighting (m).
pub const MIN_RESIDUAL_SIGMA_M: f64 = 0.01;
/// Fewest degrees of freedom (weighted sightings less one per track) of a usable scale fit.
pub const MIN_DOF: f64 = 30.0;
/// Largest |b| = |1 − s| believed; beyond it the scale fit is not used: 8 %, the slip of a
/// wet 4-8° grade (3.5-5 % on `steep`) plus the wheel-radius error, with margin.
pub const MAX_SCALE_ERROR: f64 = 0.08;
/// The scale fit's slope predicts a track's next sighting (for the outlier test) only once its
/// σ is below this (1 %).
pub const PREDICT_MAX_SIGMA: f64 = 0.01;
/// Growth of the along error's variance per metre from the random slip (m²/m): an
/// Ornstein–Uhlenbeck slip of σ 0.4 % and 3 s correlation at 1.5 m/s, 2·σ²·τ·v.
pub const SLIP_VAR_PER_M: f64 = 1.5e-4;
/// Floor of the σ of one line's fused along measurement (m).
pub const MIN_LINE_SIGMA_M: f64 = 0.005;
/// Fewest earlier-seen tracks in a line for its along measurement to count as tracking.
pub const MIN_LINE_TRACKS: usize = 3;
/// The along error counts as tracked for this long after the last line that measured it (m).
pub const TRACKED_FOR_M: f64 = 6.0;

/// Settings of the trunk odometry and of how the localizer uses it.
#[derive(Debug, Clone, PartialEq)]
pub struct TrunkOdometryConfig {
    /// Correct the localizer's predict (true), or predict with the raw encoder distance.
    /// Default true.
    pub enabled: bool,
    /// Forgetting length L of the scale fit: a sighting's weight is exp(−D/L) after D metres
    /// (m). Default 60, about half a row.
    pub forget_m: f64,
    /// The scale fit is used while σ(s) is below this. Default 1.5·10⁻³ (15 cm over 100 m).
    pub max_sigma: f64,
    /// q_s with only the scale fit in use: tracked_distance_var_per_m + σ(s)²·gap_m, the
    /// random walk whose variance after `gap_m` equals the scale's, (σ(s)·gap_m)². Default
    /// 60 m, the stretch of a 110 m row where no post is in view.
    pub gap_m: f64,
    /// q_s while the along error is tracked (m²/m): the drift of the trunk chain. Default
    /// 2·10⁻⁴ (11 cm 1-σ over 60 m), a tenth of the localizer's default.
    pub tracked_distance_var_per_m: f64,
}

impl Default for TrunkOdometryConfig {
    fn default() -> Self {
        TrunkOdometryConfig { enabled: true, forget_m: 60.0, max_sigma: 1.5e-3, gap_m: 60.0, tracked_distance_var_per_m: 2e-4 }
    }
}

impl TrunkOdometryConfig {
    /// Checks the fields; the error names the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        for (key, v) in [("forget_m", self.forget_m), ("max_sigma", self.max_sigma), ("gap_m", self.gap_m)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("autopilot config trunk_odometry.{key} must be finite and > 0, found {v}"));
            }
        }
        if !(self.tracked_distance_var_per_m.is_finite() && self.tracked_distance_var_per_m >= 0.0) {
            return Err(format!("autopilot config trunk_odometry.tracked_distance_var_per_m must be finite and ≥ 0, found {}", self.tracked_distance_var_per_m));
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

/// Weighted raw sums of (P, ℓ, X) over one track's sightings.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    w: f64,
    d: f64,
    l: f64,
    x: f64,
    dd: f64,
    dl: f64,
    ll: f64,
    dx: f64,
    lx: f64,
    xx: f64,
}

impl Sums {
    fn add(&mut self, d: f64, l: f64, x: f64) {
        self.w += 1.0;
        self.d += d;
        self.l += l;
        self.x += x;
        self.dd += d * d;
        self.dl += d * l;
        self.ll += l * l;
        self.dx += d * x;
        self.lx += l * x;
        self.xx += x * x;
    }

    fn scale(&mut self, f: f64) {
        for v in [&mut self.w, &mut self.d, &mut self.l, &mut self.x, &mut self.dd, &mut self.dl, &mut self.ll, &mut self.dx, &mut self.lx, &mut self.xx] {
            *v *= f;
        }
    }

    /// Centred sums C[a·b] = S_ab − S_a·S_b/W; `n` sightings (unweighted) give the degrees of
    /// freedom W·(n − 1)/n.
    fn centred(&self, n: usize) -> Centred {
        if n < 2 || self.w <= 0.0 {
            return Centred::default();
        }
        let w = self.w;
        Centred {
            dd: self.dd - self.d * self.d / w,
            dl: self.dl - self.d * self.l / w,
            ll: self.ll - self.l * self.l / w,
            dx: self.dx - self.d * self.x / w,
            lx: self.lx - self.l * self.x / w,
            xx: self.xx - self.x * self.x / w,
            dof: w * (n - 1) as f64 / n as f64,
        }
    }
}

/// Centred sums of one or more tracks.
#[derive(Debug, Clone, Copy, Default)]
struct Centred {
    dd: f64,
    dl: f64,
    ll: f64,
    dx: f64,
    lx: f64,
    xx: f64,
    dof: f64,
}

impl Centred {
    fn add(&mut self, o: &Centred) {
        self.dd += o.dd;
        self.dl += o.dl;
        self.ll += o.ll;
        self.dx += o.dx;
        self.lx += o.lx;
        self.xx += o.xx;
        self.dof += o.dof;
    }

    fn scale(&mut self, f: f64) {
        for v in [&mut self.dd, &mut self.dl, &mut self.ll, &mut self.dx, &mut self.lx, &mut self.xx, &mut self.dof] {
            *v *= f;
        }
    }
}

/// One trunk track in the lane frame.
#[derive(Debug, Clone)]
struct Track {
    /// Decaying sums for the scale fit.
    sums: Sums,
    /// Sightings used.
    n: usize,
    /// Σ (X − ê) and Σ ℓ over the sightings used, for X̂* = mean(X − ê) − c·mean(ℓ).
    sum_x_minus_e: f64,
    sum_l: f64,
    /// Last position in the lane frame.
    last: Vec2,
    /// P at the last sighting.
    last_p: f64,
    /// Index of the line that last joined it.
    line: u64,
}

/// Fit of the scale: (b, c, σ(b), σ̂).
#[derive(Debug, Clone, Copy)]
struct Fit {
    b: f64,
    c: f64,
    sigma_b: f64,
    sigma_n: f64,
}

/// The trunk odometry (module docs).
#[derive(Debug, Clone, Default)]
pub struct TrunkOdometry {
    forget_m: f64,
    theta_ref: Option<f64>,
    /// Encoder displacement (P, Q) in the lane frame.
    pq: Vec2,
    steering: bool,
    tracks: Vec<Track>,
    closed: Centred,
    lines: u64,
    fit: Option<Fit>,
    /// ê and its variance V.
    e: f64,
    v: f64,
    /// Line corrections of ê not yet handed to the localizer.
    pending: f64,
    /// P of the last line that measured ê.
    measured_at: Option<f64>,
}

impl TrunkOdometry {
    /// An estimator whose scale fit forgets over `forget_m` metres.
    pub fn new(forget_m: f64) -> Self {
        TrunkOdometry { forget_m, ..TrunkOdometry::default() }
    }

    fn reset(&mut self, theta: f64) {
        *self = TrunkOdometry { forget_m: self.forget_m, theta_ref: Some(theta), ..TrunkOdometry::default() };
    }

    fn scale_fit(&self) -> Option<Fit> {
        self.fit.filter(|f| f.b.abs() <= MAX_SCALE_ERROR)
    }

    /// One encoder increment: `distance_m` as the encoder reports it, `heading_rad` the
    /// localizer's heading over the increment, `steer_rad` the steering angle; returns what
    /// the localizer should predict with (`default_q` its q_s without trunks).
    pub fn drive(&mut self, distance_m: f64, heading_rad: f64, steer_rad: f64, cfg: &TrunkOdometryConfig, default_q: f64) -> Correction {
        let Some(r) = self.theta_ref.filter(|r| wrap_angle(heading_rad - r).abs() <= RESET_HEADING_RAD) else {
            self.reset(heading_rad);
            return Correction { distance_m, distance_var_per_m: default_q };
        };
        let (s, c) = wrap_angle(heading_rad - r).sin_cos();
        self.pq += Vec2::new(c, s) * distance_m;
        self.steering = steer_rad.abs() > MAX_STEER_RAD;
        let f = (-distance_m.abs() / self.forget_m).exp();
        self.tracks.iter_mut().for_each(|t| t.sums.scale(f));
        self.closed.scale(f);
        let fit = self.scale_fit().filter(|f| f.sigma_b <= cfg.max_sigma);
        let de = fit.map_or(0.0, |f| f.b) * distance_m + self.pending;
        self.e += de;
        self.v += SLIP_VAR_PER_M * distance_m.abs();
        self.pending = 0.0;
        if !cfg.enabled {
            return Correction { distance_m, distance_var_per_m: default_q };
        }
        let tracked = self.measured_at.is_some_and(|p| (self.pq.x - p).abs() <= TRACKED_FOR_M);
        let q = match fit {
            _ if tracked => cfg.tracked_distance_var_per_m,
            Some(f) => cfg.tracked_distance_var_per_m + f.sigma_b * f.sigma_b * cfg.gap_m,
            None => default_q,
        };
        Correction { distance_m: distance_m - de, distance_var_per_m: q }
    }

    /// The trunks of one scan line, each as (axis, sensor origin) in the vehicle frame of the
    /// newest encoder pose, with `heading_rad` the localizer's heading at that pose.
    pub fn push_line(&mut self, hits: impl IntoIterator<Item = (Vec2, Vec2)>, heading_rad: f64) {
        let Some(r) = self.theta_ref else { return };
        if self.steering || wrap_angle(heading_rad - r).abs() > RESET_HEADING_RAD {
            return;
        }
        self.lines += 1;
        let line = self.lines;
        let (s, c) = wrap_angle(heading_rad - r).sin_cos();
        let rot = |v: Vec2| Vec2::new(c * v.x - s * v.y, s * v.x + c * v.y);
        let p = self.pq.x;
        let fit = self.fit;
        let sigma_n = fit.map_or(NOMINAL_SIGHTING_SIGMA_M, |f| f.sigma_n);
        // Associate; (track, X, ℓ, measured e) per joined sighting, None for new tracks.
        let mut joined: Vec<(Option<usize>, Vec2, f64, Option<(f64, f64)>)> = Vec::new();
        for (axis, origin) in hits {
            let sight = axis - origin;
            let range = sight.norm();
            if !(range > 1e-6 && range.is_finite()) {
                continue;
            }
            let q = rot(axis) + self.pq;
            let ell = rot(sight).x / range;
            let best = self.tracks.iter().enumerate().filter(|(_, t)| t.line != line).map(|(j, t)| (j, (t.last - q).norm())).filter(|(_, d)| *d <= TRACK_GATE_M).min_by(|a, b| a.1.total_cmp(&b.1));
            let Some((j, _)) = best else {
                joined.push((None, q, ell, None));
                continue;
            };
            let t = &mut self.tracks[j];
            t.line = line;
            if let Some(f) = fit {
                // The fit predicts with its slope only once that is known to a per cent and
                // believable; before, with none (an early fit from a few metres is no reason to
                // reject what follows).
                let w = t.sums.w;
                let since = p - t.sums.d / w;
                let known = f.sigma_b <= PREDICT_MAX_SIGMA && f.b.abs() <= MAX_SCALE_ERROR;
                let b = if known { f.b } else { 0.0 };
                let pred = t.sums.x / w + b * since + f.c * (ell - t.sums.l / w);
                if w <= 0.0 || (q.x - pred).abs() > OUTLIER_M {
                    continue;
                }
            }
            let cr = fit.map_or(0.0, |f| f.c);
            let n = t.n as f64;
            let x_star = (t.sum_x_minus_e - cr * t.sum_l) / n;
            let m = q.x - cr * ell - x_star;
            let var = sigma_n * sigma_n * (1.0 + 1.0 / n);
            joined.push((Some(j), q, ell, Some((m, var))));
        }
        // Fuse the line's measurements of e that agree with their median.
        let mut ms: Vec<f64> = joined.iter().filter_map(|j| j.3.map(|m| m.0)).collect();
        ms.sort_by(|a, b| a.total_cmp(b));
        let median = ms.get(ms.len() / 2).copied().unwrap_or(0.0);
        let (mut wsum, mut wm, mut count) = (0.0, 0.0, 0);
        for (_, _, _, meas) in &joined {
            if let Some((m, var)) = meas.filter(|(m, _)| (m - median).abs() <= OUTLIER_M) {
                wsum += 1.0 / var;
                wm += m / var;
                count += 1;
            }
        }
        if count >= MIN_LINE_TRACKS {
            let (m, r) = (wm / wsum, (1.0 / wsum).max(MIN_LINE_SIGMA_M * MIN_LINE_SIGMA_M));
            let k = self.v / (self.v + r);
            let de = k * (m - self.e);
            self.e += de;
            self.pending += de;
            self.v *= 1.0 - k;
            self.measured_at = Some(p);
        }
        // Add the sightings with the updated ê.
        let mut changed = false;
        for (j, q, ell, _) in joined {
            match j {
                Some(j) => {
                    let t = &mut self.tracks[j];
                    t.sums.add(p, ell, q.x);
                    t.n += 1;
                    t.sum_x_minus_e += q.x - self.e;
                    t.sum_l += ell;
                    t.last = q;
                    t.last_p = p;
                    changed = true;
                }
                None => {
                    let mut sums = Sums::default();
                    sums.add(p, ell, q.x);
                    self.tracks.push(Track { sums, n: 1, sum_x_minus_e: q.x - self.e, sum_l: ell, last: q, last_p: p, line });
                }
            }
        }
        let mut k = 0;
        while k < self.tracks.len() {
            if (p - self.tracks[k].last_p).abs() > TRACK_CLOSE_M {
                let t = self.tracks.swap_remove(k);
                self.closed.add(&t.sums.centred(t.n));
            } else {
                k += 1;
            }
        }
        if changed {
            self.fit = self.solve();
        }
    }

    /// The scale fit from the current sums, `None` when there are too few degrees of freedom.
    fn solve(&self) -> Option<Fit> {
        let mut a = self.closed;
        for t in &self.tracks {
            a.add(&t.sums.centred(t.n));
        }
        if a.dof < MIN_DOF {
            return None;
        }
        let prior = (NOMINAL_SIGHTING_SIGMA_M / RADIUS_PRIOR_SIGMA_M).powi(2);
        let m = nalgebra::Matrix2::new(a.dd, a.dl, a.dl, a.ll + prior);
        let mi = m.try_inverse()?;
        let v = nalgebra::Vector2::new(a.dx, a.lx);
        let th = mi * v;
        let rss = (a.xx - th.dot(&v)).max(0.0);
        let var = (rss / (a.dof - 2.0)).max(MIN_RESIDUAL_SIGMA_M * MIN_RESIDUAL_SIGMA_M);
        let sigma_b = (var * mi[(0, 0)]).sqrt();
        (th[0].is_finite() && sigma_b.is_finite()).then_some(Fit { b: th[0], c: th[1], sigma_b, sigma_n: var.sqrt() })
    }

    /// The scale estimate, when there is one and its |1 − s| is plausible.
    pub fn estimate(&self) -> Option<ScaleEstimate> {
        self.scale_fit().map(|f| ScaleEstimate { scale: 1.0 - f.b, sigma: f.sigma_b, radius_error_m: f.c })
    }

    /// ê, the encoder's along error accumulated since the lane frame was set (m), and its 1-σ.
    pub fn along_error(&self) -> (f64, f64) {
        (self.e, self.v.sqrt())
    }
}

#[cfg(test)]
#[path = "trunk_odometry_tests.rs"]
mod tests;
