//! Tree-row detection on one lidar sweep by RANSAC (first paper, "Autonomous Navigation", "Tree
//! Row Detection and Following", after Zhang et al. 2003 and Fischler & Bolles 1981).
//!
//! The rows on both sides of the vehicle are two parallel lines. In the vehicle frame (x forward,
//! y left) a line is the set of points p with n·p = c, n = (−sin φ, cos φ) its left normal and φ
//! the row direction. Each RANSAC iteration draws two points on one side and one on the other:
//! the pair gives the direction, d = (p₂ − p₁)/|p₂ − p₁|, its line c₁ = n·p₁, and the parallel
//! line passes through the third point, c₂ = n·p₃. Points closer than the inlier threshold to
//! either line are inliers. The count of iterations adapts to the best inlier ratios so far,
//! N = ln(1 − P)/ln(1 − w), with w the chance that a draw is all inliers, up to a cap. The best
//! model is refined by least squares of two parallel lines on its inliers: with μ_L, μ_R the
//! side means and S = Σ_L (p − μ_L)(p − μ_L)ᵀ + Σ_R (p − μ_R)(p − μ_R)ᵀ the pooled scatter,
//! φ = ½·atan2(2·S_xy, S_xx − S_yy) and c_L = n·μ_L, c_R = n·μ_R (re-selecting inliers between
//! rounds).
//!
//! Porous canopies: foliage returns scatter over the canopy's inner face and some way into it;
//! the fitted lines then sit at the mean face, so the row width is the clear gap between
//! canopies, while the centre line stays between the rows as long as both sides are alike.
//!
//! Known failure cases:
//! - one side only (the headland, a row edge of the block): no detection
//!   (`tests::one_sided_rows_are_not_detected`);
//! - the vehicle outside the two lines (it must be between the rows): no detection
//!   (`tests::vehicle_outside_the_rows_is_not_detected`);
//! - a canopy much fuller on one side than the other biases the centre line toward the thinner
//!   side by half the difference in face depth (`tests::lopsided_canopy_biases_the_centre_line`).

use std::fmt;

use nalgebra::Point3;
use orchard_core::{Iso3, Vec2};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::projection::LidarPoint;

/// Gate of a side during refinement, in standard deviations of its inlier residuals.
const REFINE_GATE_SIGMAS: f64 = 3.0;

/// A side of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// y > 0 in the vehicle frame.
    Left,
    /// y < 0 in the vehicle frame.
    Right,
}

impl Side {
    /// Whether `p` (vehicle frame) lies on this side.
    pub fn contains(self, p: &Vec2) -> bool {
        match self {
            Side::Left => p.y > 0.0,
            Side::Right => p.y < 0.0,
        }
    }
}

impl fmt::Display for Side {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Side::Left => "left",
            Side::Right => "right",
        })
    }
}

/// Points of one sweep in the vehicle frame, as used by [`detect_rows`] and the trunk tracker:
/// each point p (fixed frame) is moved into the vehicle frame, q = T_fixed←base⁻¹ · p, and kept
/// when its height q_z lies in `z_band_m` = [lo, hi] (m above `base_link`, which sits on the
/// ground). `vehicle` is the pose of `base_link` at the instant the sweep is referred to.
pub fn points_in_band(points: &[LidarPoint], vehicle: &Iso3, z_band_m: [f64; 2]) -> Vec<Vec2> {
    let inv = vehicle.inverse();
    points
        .iter()
        .filter_map(|lp| {
            let q = inv * Point3::from(lp.p);
            (q.z >= z_band_m[0] && q.z <= z_band_m[1]).then(|| Vec2::new(q.x, q.y))
        })
        .collect()
}

/// A line in the vehicle frame: a point on it and its unit direction (pointing forward, +x).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Line2 {
    /// The point of the line closest to the vehicle origin (m).
    pub point: Vec2,
    /// Unit direction, with a non-negative x component.
    pub direction: Vec2,
}

impl Line2 {
    /// The line n·p = c for direction angle φ (n = (−sin φ, cos φ)).
    fn from_angle_offset(phi: f64, c: f64) -> Line2 {
        let n = Vec2::new(-phi.sin(), phi.cos());
        Line2 {
            point: n * c,
            direction: Vec2::new(phi.cos(), phi.sin()),
        }
    }

    /// Signed distance of `p` from the line, positive to its left: n·(p − point).
    pub fn signed_distance(&self, p: &Vec2) -> f64 {
        let n = Vec2::new(-self.direction.y, self.direction.x);
        n.dot(&(p - self.point))
    }

    /// The line's y at a given x (vehicle frame); `None` for a line parallel to the y axis.
    pub fn y_at(&self, x: f64) -> Option<f64> {
        (self.direction.x.abs() > 1e-12)
            .then(|| self.point.y + (x - self.point.x) * self.direction.y / self.direction.x)
    }
}

/// Parameters of [`detect_rows`]. Defaults suit the paper's Wexford block (rows W = 5 m apart,
/// the built-in `flat` world); the paper gives no numbers for the detector itself.
#[derive(Debug, Clone, PartialEq)]
pub struct RowConfig {
    /// Forward window [x_min, x_max] in the vehicle frame (m). Default [0, 12]: ahead of the rear
    /// axle, where the forward-looking scanner sees both rows; a longer window steadies the
    /// heading, but far returns are sparse and the rows leave `max_lateral_m` under a heading
    /// error.
    pub window_x_m: [f64; 2],
    /// Largest |y| of a point used (m). Default 4.0: the two adjacent rows at ±W/2 = ±2.5 m plus
    /// 1.5 m of vehicle offset, short of the next rows at ±7.5 m.
    pub max_lateral_m: f64,
    /// Distance from a line within which a point is an inlier (m). Default 0.3: trunks are tight,
    /// a porous canopy's returns spread ~0.5 m deep.
    pub inlier_threshold_m: f64,
    /// Accepted row width range [min, max] between the two lines (m). Default [1.0, 8.0].
    pub row_width_m: [f64; 2],
    /// Largest angle between the rows and the vehicle's x axis (rad). Default 35°.
    pub max_heading_rad: f64,
    /// Smallest distance between the two same-side sample points (m). Default 1.0: closer pairs
    /// give a poor direction.
    pub min_pair_separation_m: f64,
    /// Fewest window points each side needs before any sampling. Default 10.
    pub min_points_per_side: usize,
    /// Fewest inliers each line needs for a detection. Default 10.
    pub min_inliers_per_side: usize,
    /// Inliers per side at which support counts as full in the confidence. Default 40.
    pub full_support_inliers: usize,
    /// Probability P that at least one draw was all inliers when adaptive sampling stops.
    /// Default 0.99.
    pub success_probability: f64,
    /// Fewest RANSAC iterations. Default 20.
    pub min_iterations: usize,
    /// Most RANSAC iterations (the paper's "pre-defined number"). Default 500.
    pub max_iterations: usize,
    /// Least-squares refinement rounds on the inliers. Default 8 (rounds stop early once the
    /// lines and gates settle).
    pub refine_rounds: usize,
    /// Largest inlier gate of a side during refinement (m). Each round a side's gate becomes 3σ
    /// of its inlier residuals, at least `inlier_threshold_m` and at most this. Default 0.75: a
    /// porous canopy's returns fill a band up to ~0.75 m deep, which a fixed 0.3 m gate would
    /// cut, letting the lines tilt within the band.
    pub max_gate_m: f64,
    /// Weight each point by its range (at least 1 m) in the least-squares refinement. A scanning
    /// lidar's returns thin out as 1/range, so unweighted fits lean on the nearest metres of
    /// row; weighting spreads the fit over the window and steadies the heading. Default true.
    pub range_weighted: bool,
    /// Seed of the sampler: the same points and seed give the same answer. Default 0.
    pub seed: u64,
}

impl Default for RowConfig {
    fn default() -> Self {
        RowConfig {
            window_x_m: [0.0, 12.0],
            max_lateral_m: 4.0,
            inlier_threshold_m: 0.3,
            row_width_m: [1.0, 8.0],
            max_heading_rad: 35f64.to_radians(),
            min_pair_separation_m: 1.0,
            min_points_per_side: 10,
            min_inliers_per_side: 10,
            full_support_inliers: 40,
            success_probability: 0.99,
            min_iterations: 20,
            max_iterations: 500,
            refine_rounds: 8,
            max_gate_m: 0.75,
            range_weighted: true,
            seed: 0,
        }
    }
}

impl RowConfig {
    /// Checks the parameters; the error names the field.
    pub fn validate(&self) -> Result<(), RowError> {
        // Each check is written so that NaN fails it.
        let check = |ok: bool, key: &'static str, reason: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(RowError::InvalidConfig { key, reason })
            }
        };
        check(
            self.window_x_m[0] < self.window_x_m[1],
            "window_x_m",
            "needs min < max",
        )?;
        check(
            self.max_lateral_m > 0.0,
            "max_lateral_m",
            "must be positive",
        )?;
        check(
            self.inlier_threshold_m > 0.0,
            "inlier_threshold_m",
            "must be positive",
        )?;
        check(
            self.max_gate_m >= self.inlier_threshold_m,
            "max_gate_m",
            "must be at least inlier_threshold_m",
        )?;
        check(
            0.0 < self.row_width_m[0] && self.row_width_m[0] < self.row_width_m[1],
            "row_width_m",
            "needs 0 < min < max",
        )?;
        check(
            self.max_heading_rad > 0.0 && self.max_heading_rad < std::f64::consts::FRAC_PI_2,
            "max_heading_rad",
            "must be in (0, π/2)",
        )?;
        check(
            self.min_pair_separation_m > 0.0,
            "min_pair_separation_m",
            "must be positive",
        )?;
        check(
            self.success_probability > 0.0 && self.success_probability < 1.0,
            "success_probability",
            "must be in (0, 1)",
        )?;
        check(
            self.max_iterations > 0 && self.min_iterations <= self.max_iterations,
            "max_iterations",
            "must be positive and at least min_iterations",
        )?;
        check(
            self.min_points_per_side >= 2,
            "min_points_per_side",
            "needs at least 2",
        )?;
        check(
            self.min_inliers_per_side >= 2,
            "min_inliers_per_side",
            "needs at least 2",
        )?;
        check(
            self.full_support_inliers > 0,
            "full_support_inliers",
            "must be positive",
        )?;
        Ok(())
    }
}

/// Why [`detect_rows`] found no rows.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RowError {
    /// A parameter is out of range.
    #[error("row detector config: `{key}` {reason}")]
    InvalidConfig {
        /// The field.
        key: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// One side of the window has too few points (the headland, the edge of the block).
    #[error("too few points on the {side} side of the window: {actual} < {required}")]
    TooFewPoints {
        /// The side lacking points.
        side: Side,
        /// Points found there.
        actual: usize,
        /// Points required.
        required: usize,
    },
    /// No pair of parallel lines had enough inliers on both sides.
    #[error("no two parallel rows with {required} inliers each after {iterations} iterations (best: {left} left, {right} right)")]
    NoConsensus {
        /// Inliers required per side.
        required: usize,
        /// Left inliers of the best model.
        left: usize,
        /// Right inliers of the best model.
        right: usize,
        /// Iterations run.
        iterations: usize,
    },
}

/// The two rows found in one sweep, in the vehicle frame.
#[derive(Debug, Clone, PartialEq)]
pub struct RowDetection {
    /// The left row line.
    pub left: Line2,
    /// The right row line.
    pub right: Line2,
    /// The centre line between them (the line the vehicle follows, before any task offset).
    pub centre: Line2,
    /// Signed distance of the vehicle origin from the centre line, positive when the vehicle is
    /// left of it (m): −(c_L + c_R)/2.
    pub lateral_offset_m: f64,
    /// Vehicle heading minus row direction, positive when the vehicle points left of the rows
    /// (rad): −φ.
    pub heading_error_rad: f64,
    /// Distance between the two lines, c_L − c_R (m).
    pub row_width_m: f64,
    /// Inliers of the left line.
    pub inliers_left: usize,
    /// Inliers of the right line.
    pub inliers_right: usize,
    /// Points in the window.
    pub window_points: usize,
    /// RMS distance of the inliers from their lines (m).
    pub rms_residual_m: f64,
    /// RANSAC iterations run.
    pub iterations: usize,
    /// Confidence in [0, 1]: min(1, n_L/n_full) · min(1, n_R/n_full) · (n_L + n_R)/n_window.
    pub confidence: f64,
}

/// Two parallel lines: direction angle φ and the offsets c_L > c_R of n·p = c.
#[derive(Debug, Clone, Copy)]
struct Model {
    phi: f64,
    c_left: f64,
    c_right: f64,
}

/// Inlier bookkeeping of one model.
#[derive(Debug, Clone, Copy, Default)]
struct Score {
    left: usize,
    right: usize,
    sq_sum: f64,
}

impl Score {
    fn total(&self) -> usize {
        self.left + self.right
    }
    fn better_than(&self, other: &Score) -> bool {
        self.total() > other.total()
            || (self.total() == other.total() && self.sq_sum < other.sq_sum)
    }
}

/// Which line (if any) `p` is an inlier of: `Some(true)` left, `Some(false)` right; and its
/// residual. A point belongs to the nearer line and is an inlier within that line's gate.
fn classify(m: &Model, p: &Vec2, gates: [f64; 2]) -> Option<(bool, f64)> {
    let s = -m.phi.sin() * p.x + m.phi.cos() * p.y;
    let (rl, rr) = (s - m.c_left, s - m.c_right);
    if rl.abs() <= rr.abs() {
        (rl.abs() <= gates[0]).then_some((true, rl))
    } else {
        (rr.abs() <= gates[1]).then_some((false, rr))
    }
}

fn score(m: &Model, pts: &[Vec2], gates: [f64; 2]) -> Score {
    let mut s = Score::default();
    for p in pts {
        if let Some((is_left, r)) = classify(m, p, gates) {
            if is_left {
                s.left += 1;
            } else {
                s.right += 1;
            }
            s.sq_sum += r * r;
        }
    }
    s
}

/// The model through a same-side pair (p₁, p₂) and a point p₃ of the other side, if it is a
/// plausible pair of rows with the vehicle between them.
fn model_from_sample(p1: &Vec2, p2: &Vec2, p3: &Vec2, cfg: &RowConfig) -> Option<Model> {
    let mut d = p2 - p1;
    if d.norm() < cfg.min_pair_separation_m {
        return None;
    }
    if d.x < 0.0 {
        d = -d;
    }
    let phi = d.y.atan2(d.x);
    if phi.abs() > cfg.max_heading_rad {
        return None;
    }
    let n = Vec2::new(-phi.sin(), phi.cos());
    let (c1, c3) = (n.dot(p1), n.dot(p3));
    let (c_left, c_right) = if c1 > c3 { (c1, c3) } else { (c3, c1) };
    plausible(
        &Model {
            phi,
            c_left,
            c_right,
        },
        cfg,
    )
}

fn plausible(m: &Model, cfg: &RowConfig) -> Option<Model> {
    let width = m.c_left - m.c_right;
    (m.c_left > 0.0
        && m.c_right < 0.0
        && width >= cfg.row_width_m[0]
        && width <= cfg.row_width_m[1]
        && m.phi.abs() <= cfg.max_heading_rad)
        .then_some(*m)
}

/// Weighted least-squares refit of two parallel lines on the inliers of `m` within `gates`
/// (point weights from `weight`); also returns each side's weighted RMS residual about the
/// refitted lines.
fn refine(
    m: &Model,
    pts: &[Vec2],
    gates: [f64; 2],
    weight: impl Fn(&Vec2) -> f64,
) -> Option<(Model, [f64; 2])> {
    // Per side: Σw, Σw·p, count.
    let mut acc = [(0.0, Vec2::zeros(), 0usize); 2];
    let side: Vec<Option<usize>> = pts
        .iter()
        .map(|p| {
            let k = classify(m, p, gates).map(|(l, _)| if l { 0 } else { 1 })?;
            let w = weight(p);
            acc[k].0 += w;
            acc[k].1 += p * w;
            acc[k].2 += 1;
            Some(k)
        })
        .collect();
    if acc.iter().any(|a| a.2 < 2 || a.0 <= 0.0) {
        return None;
    }
    let mu = [acc[0].1 / acc[0].0, acc[1].1 / acc[1].0];
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for (p, s) in pts.iter().zip(&side) {
        let Some(k) = *s else { continue };
        let (q, w) = (p - mu[k], weight(p));
        sxx += w * q.x * q.x;
        syy += w * q.y * q.y;
        sxy += w * q.x * q.y;
    }
    let mut phi = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    if phi > std::f64::consts::FRAC_PI_2 {
        phi -= std::f64::consts::PI;
    } else if phi <= -std::f64::consts::FRAC_PI_2 {
        phi += std::f64::consts::PI;
    }
    let n = Vec2::new(-phi.sin(), phi.cos());
    let c = [n.dot(&mu[0]), n.dot(&mu[1])];
    let mut ss = [0.0; 2];
    for (p, s) in pts.iter().zip(&side) {
        if let Some(k) = *s {
            ss[k] += weight(p) * (n.dot(p) - c[k]).powi(2);
        }
    }
    (c[0] > c[1]).then(|| {
        (
            Model {
                phi,
                c_left: c[0],
                c_right: c[1],
            },
            [(ss[0] / acc[0].0).sqrt(), (ss[1] / acc[1].0).sqrt()],
        )
    })
}

/// Iterations needed so that a draw of all inliers has happened with probability `p`, given the
/// inlier ratios of the two sides: w = w_L·w_R·(w_L + w_R)/2 (pair side chosen at random).
fn needed_iterations(w_left: f64, w_right: f64, p: f64) -> f64 {
    let w = (w_left * w_right * (w_left + w_right) / 2.0).clamp(0.0, 1.0);
    if w >= 1.0 - 1e-12 {
        return 0.0;
    }
    if w <= 1e-12 {
        return f64::INFINITY;
    }
    (1.0 - p).ln() / (1.0 - w).ln()
}

/// Detects the two tree rows beside the vehicle in `points` (vehicle frame, x forward, y left;
/// e.g. from [`points_in_band`]). Only points inside the forward window and within
/// `max_lateral_m` are used; y > 0 is the left side.
///
/// ```
/// use orchard_core::Vec2;
/// use orchard_perception::rows::{detect_rows, RowConfig};
/// // Two rows 5 m apart; the vehicle is 0.3 m left of the centre line, heading along the rows.
/// let mut pts = Vec::new();
/// for k in 0..20 {
///     let x = 0.5 * k as f64;
///     pts.push(Vec2::new(x, 2.2));
///     pts.push(Vec2::new(x, -2.8));
/// }
/// let rows = detect_rows(&pts, &RowConfig::default()).unwrap();
/// assert!((rows.lateral_offset_m - 0.3).abs() < 1e-9);
/// assert!(rows.heading_error_rad.abs() < 1e-9);
/// assert!((rows.row_width_m - 5.0).abs() < 1e-9);
/// assert_eq!((rows.inliers_left, rows.inliers_right), (20, 20));
/// ```
pub fn detect_rows(points: &[Vec2], cfg: &RowConfig) -> Result<RowDetection, RowError> {
    cfg.validate()?;
    let window: Vec<Vec2> = points
        .iter()
        .filter(|p| {
            p.x.is_finite()
                && p.y.is_finite()
                && p.x >= cfg.window_x_m[0]
                && p.x <= cfg.window_x_m[1]
                && p.y.abs() <= cfg.max_lateral_m
                && p.y != 0.0
        })
        .copied()
        .collect();
    let left: Vec<Vec2> = window
        .iter()
        .filter(|p| Side::Left.contains(p))
        .copied()
        .collect();
    let right: Vec<Vec2> = window
        .iter()
        .filter(|p| Side::Right.contains(p))
        .copied()
        .collect();
    for (side, pts) in [(Side::Left, &left), (Side::Right, &right)] {
        if pts.len() < cfg.min_points_per_side {
            return Err(RowError::TooFewPoints {
                side,
                actual: pts.len(),
                required: cfg.min_points_per_side,
            });
        }
    }

    let mut rng = Pcg64Mcg::seed_from_u64(cfg.seed);
    let t = cfg.inlier_threshold_m;
    let mut best: Option<(Model, Score)> = None;
    let mut needed = cfg.max_iterations as f64;
    let mut iterations = 0;
    while iterations < cfg.max_iterations
        && (iterations < cfg.min_iterations || (iterations as f64) < needed)
    {
        iterations += 1;
        let (pair, other) = if rng.random::<bool>() {
            (&left, &right)
        } else {
            (&right, &left)
        };
        let i = rng.random_range(0..pair.len());
        let mut j = rng.random_range(0..pair.len() - 1);
        if j >= i {
            j += 1;
        }
        let k = rng.random_range(0..other.len());
        let Some(m) = model_from_sample(&pair[i], &pair[j], &other[k], cfg) else {
            continue;
        };
        let s = score(&m, &window, [t, t]);
        if best.as_ref().is_none_or(|(_, b)| s.better_than(b)) {
            needed = needed_iterations(
                s.left as f64 / left.len() as f64,
                s.right as f64 / right.len() as f64,
                cfg.success_probability,
            );
            best = Some((m, s));
        }
    }
    let fail = |s: Score| RowError::NoConsensus {
        required: cfg.min_inliers_per_side,
        left: s.left,
        right: s.right,
        iterations,
    };
    let Some((mut model, mut sc)) = best else {
        return Err(fail(Score::default()));
    };
    if sc.left < cfg.min_inliers_per_side || sc.right < cfg.min_inliers_per_side {
        return Err(fail(sc));
    }
    // Refinement: least squares on the inliers, each side's gate growing from the inlier
    // threshold to 3σ of its residuals (capped), so a deep foliage band is fitted whole.
    let mut gates = [t, t];
    let weight = |p: &Vec2| {
        if cfg.range_weighted {
            p.norm().max(1.0)
        } else {
            1.0
        }
    };
    for _ in 0..cfg.refine_rounds {
        let Some((r, rms)) = refine(&model, &window, gates, weight) else {
            break;
        };
        if plausible(&r, cfg).is_none() {
            break;
        }
        let next = rms.map(|s| (REFINE_GATE_SIGMAS * s).clamp(t, cfg.max_gate_m));
        let s = score(&r, &window, next);
        if s.left < cfg.min_inliers_per_side || s.right < cfg.min_inliers_per_side {
            break;
        }
        let settled = (r.phi - model.phi).abs() < 1e-9
            && (r.c_left - model.c_left).abs() < 1e-9
            && (r.c_right - model.c_right).abs() < 1e-9
            && next == gates;
        (model, sc, gates) = (r, s, next);
        if settled {
            break;
        }
    }
    if sc.left < cfg.min_inliers_per_side || sc.right < cfg.min_inliers_per_side {
        return Err(fail(sc));
    }

    let c_centre = 0.5 * (model.c_left + model.c_right);
    let support = |n: usize| (n as f64 / cfg.full_support_inliers as f64).min(1.0);
    let confidence = (support(sc.left) * support(sc.right) * sc.total() as f64
        / window.len() as f64)
        .clamp(0.0, 1.0);
    Ok(RowDetection {
        left: Line2::from_angle_offset(model.phi, model.c_left),
        right: Line2::from_angle_offset(model.phi, model.c_right),
        centre: Line2::from_angle_offset(model.phi, c_centre),
        lateral_offset_m: -c_centre,
        heading_error_rad: -model.phi,
        row_width_m: model.c_left - model.c_right,
        inliers_left: sc.left,
        inliers_right: sc.right,
        window_points: window.len(),
        rms_residual_m: (sc.sq_sum / sc.total() as f64).sqrt(),
        iterations,
        confidence,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::StandardNormal;

    /// Points of two straight rows at y = ±w/2 (row frame) seen from a vehicle at lateral
    /// offset `off` and heading `psi` relative to the rows, trunks every 0.5 m with noise σ.
    fn rows(w: f64, off: f64, psi: f64, sigma: f64, seed: u64, sides: &[f64]) -> Vec<Vec2> {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let (c, s) = (psi.cos(), psi.sin());
        let mut out = Vec::new();
        for k in -4..30 {
            for &side in sides {
                let p = Vec2::new(
                    0.5 * k as f64 + sigma * rng.sample::<f64, _>(StandardNormal),
                    side * w / 2.0 + sigma * rng.sample::<f64, _>(StandardNormal),
                );
                let q = p - Vec2::new(0.0, off);
                out.push(Vec2::new(c * q.x + s * q.y, -s * q.x + c * q.y));
            }
        }
        out
    }

    #[test]
    fn clean_rows_are_recovered_exactly() {
        let pts = rows(5.0, -0.4, 5f64.to_radians(), 0.0, 1, &[1.0, -1.0]);
        let r = detect_rows(&pts, &RowConfig::default()).unwrap();
        assert!((r.lateral_offset_m + 0.4).abs() < 1e-9, "{r:?}");
        assert!((r.heading_error_rad - 5f64.to_radians()).abs() < 1e-9);
        assert!((r.row_width_m - 5.0).abs() < 1e-9);
        assert!((r.centre.signed_distance(&Vec2::zeros()) - r.lateral_offset_m).abs() < 1e-12);
        assert!(r.left.y_at(0.0).unwrap() > 0.0 && r.right.y_at(0.0).unwrap() < 0.0);
        // 24 inliers a side of a full support of 40, no outliers.
        assert_eq!(
            (r.inliers_left, r.inliers_right, r.window_points),
            (24, 24, 48)
        );
        assert!((r.confidence - 0.36).abs() < 1e-12);
    }

    #[test]
    fn one_sided_rows_are_not_detected() {
        let pts = rows(5.0, 0.0, 0.0, 0.03, 2, &[1.0]);
        assert!(matches!(
            detect_rows(&pts, &RowConfig::default()),
            Err(RowError::TooFewPoints {
                side: Side::Right,
                actual: 0,
                ..
            })
        ));
    }

    #[test]
    fn no_points_are_no_rows() {
        assert!(matches!(
            detect_rows(&[], &RowConfig::default()),
            Err(RowError::TooFewPoints {
                side: Side::Left,
                ..
            })
        ));
    }

    #[test]
    fn scattered_clutter_is_no_consensus() {
        let mut rng = Pcg64Mcg::seed_from_u64(3);
        let pts: Vec<Vec2> = (0..200)
            .map(|_| Vec2::new(rng.random_range(0.0..10.0), rng.random_range(-4.0..4.0)))
            .collect();
        let err = detect_rows(
            &pts,
            &RowConfig {
                min_inliers_per_side: 30,
                ..RowConfig::default()
            },
        )
        .unwrap_err();
        assert!(matches!(err, RowError::NoConsensus { .. }), "{err}");
    }

    #[test]
    fn vehicle_outside_the_rows_is_not_detected() {
        // Both rows on the left of the vehicle (it drives beside the block, heading along it):
        // the right side of the window is empty.
        let pts = rows(3.0, -2.0, 0.0, 0.02, 4, &[1.0, -1.0]);
        assert!(pts
            .iter()
            .filter(|p| p.x >= 0.0 && p.x <= 10.0)
            .all(|p| p.y > 0.0));
        assert!(matches!(
            detect_rows(&pts, &RowConfig::default()),
            Err(RowError::TooFewPoints {
                side: Side::Right,
                ..
            })
        ));
    }

    #[test]
    fn lopsided_canopy_biases_the_centre_line() {
        // Left canopy face 0.4 m nearer the vehicle than the trunks, right face on the trunks:
        // the centre moves 0.2 m toward the right, the thinner side.
        let mut pts = rows(5.0, 0.0, 0.0, 0.0, 5, &[1.0, -1.0]);
        for p in pts.iter_mut().filter(|p| p.y > 0.0) {
            p.y -= 0.4;
        }
        let r = detect_rows(&pts, &RowConfig::default()).unwrap();
        assert!((r.lateral_offset_m - 0.2).abs() < 1e-9, "{r:?}");
    }

    #[test]
    fn same_points_and_seed_give_the_same_rows() {
        let mut pts = rows(5.0, 0.3, -0.1, 0.05, 6, &[1.0, -1.0]);
        let mut rng = Pcg64Mcg::seed_from_u64(7);
        pts.extend(
            (0..60).map(|_| Vec2::new(rng.random_range(0.0..10.0), rng.random_range(-4.0..4.0))),
        );
        let cfg = RowConfig {
            seed: 42,
            ..RowConfig::default()
        };
        assert_eq!(
            detect_rows(&pts, &cfg).unwrap(),
            detect_rows(&pts, &cfg).unwrap()
        );
    }

    #[test]
    fn bad_config_names_the_field() {
        let cfg = RowConfig {
            row_width_m: [3.0, 2.0],
            ..RowConfig::default()
        };
        assert!(matches!(
            cfg.validate(),
            Err(RowError::InvalidConfig {
                key: "row_width_m",
                ..
            })
        ));
        let err = detect_rows(
            &[],
            &RowConfig {
                max_iterations: 0,
                ..RowConfig::default()
            },
        )
        .unwrap_err();
        assert!(err.to_string().contains("max_iterations"));
    }

    #[test]
    fn band_keeps_points_at_trunk_height_in_the_vehicle_frame() {
        use nalgebra::{Translation3, UnitQuaternion};
        use orchard_core::{Stamp, Vec3};
        let vehicle = Iso3::from_parts(
            Translation3::new(10.0, 5.0, 1.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2),
        );
        let lp = |p: Vec3| LidarPoint {
            p,
            origin: Vec3::zeros(),
            range: 1.0,
            intensity: 0.0,
            stamp: Stamp(0),
            beam: 0,
        };
        // 2 m ahead of the vehicle (world +y) at 0.3 m, and the same spot at 2 m height.
        let pts = [lp(Vec3::new(10.0, 7.0, 1.3)), lp(Vec3::new(10.0, 7.0, 3.0))];
        let q = points_in_band(&pts, &vehicle, [0.1, 0.6]);
        assert_eq!(q.len(), 1);
        assert!((q[0] - Vec2::new(2.0, 0.0)).norm() < 1e-9);
    }

    #[test]
    fn adaptive_count_shrinks_with_the_inlier_ratio() {
        assert!(needed_iterations(0.9, 0.9, 0.99) < needed_iterations(0.5, 0.5, 0.99));
        assert_eq!(needed_iterations(1.0, 1.0, 0.99), 0.0);
        assert!(needed_iterations(0.0, 0.5, 0.99).is_infinite());
    }
}
