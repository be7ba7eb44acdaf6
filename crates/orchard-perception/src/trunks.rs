//! Trunk tracking by particle filter for fixed-distance driving (first paper, "Autonomous
//! Navigation", "Tree Row Detection and Following", second driving mode, after Zhang et al.
//! 2003).
//!
//! The state is the tracked trunk's position t in the vehicle frame (x forward, y left). Each
//! sweep:
//! - **motion** (odometry as the motion model): with the vehicle's motion between sweeps
//!   u = (Δx, Δy, Δθ) (the new vehicle frame in the old), every particle draws a noisy
//!   ũ = u + ε, ε ~ N(0, diag(σ_t², σ_t², σ_θ²)), σ_t = max(σ_t,min, k_t·|Δ|),
//!   σ_θ = max(σ_θ,min, k_θ·|Δ|), and moves as a fixed world point does: t' = R(−Δθ̃)·(t − Δ̃);
//! - **jump**: when the estimate passes behind `jump_x_m` (abeam of the scanner, about to leave
//!   its field of view) the filter re-initialises on the nearest trunk candidate ahead along
//!   the row, at least half a tree spacing beyond the old trunk and close to the trunk line
//!   (the paper's "jump" from one tree to the next); candidates are clusters of the sweep's
//!   points;
//! - **measurement** (the Gaussian point model): the scanner sees the sensor-facing side of a
//!   trunk of radius r, so points scatter about the face f(t) = t − r·(t − s)/|t − s| (s: the
//!   scanner). With the points p_j gated around the estimate, a particle's log-likelihood is
//!   ℓ(t) = Σ_j ln(β + exp(−|p_j − f(t)|² / 2σ²)), a Gaussian-plus-background mixture per point
//!   (β: the background weight), so grass and canopy points near the trunk cannot drag it;
//! - **resampling**: systematic (low-variance) when the effective sample size
//!   N_eff = 1 / Σ wᵢ² falls below a fraction of the particle count.
//!
//! The estimate is the weighted mean with its covariance; the trunk line is the total least
//! squares line through the estimate and the last trunks passed (moved by odometry; parallel to
//! the vehicle's x axis through their mean while they span too little), and the lateral
//! distance is the vehicle origin's distance from that line.
//!
//! Known failure cases:
//! - a missing tree is skipped at the jump: the filter moves to the next trunk present and
//!   reports the number of empty tree sites passed (`tests::a_missing_tree_is_skipped_and_counted`);
//! - with no candidate ahead within the largest jump the tracker drops to searching
//!   (`tests::the_end_of_the_row_drops_to_searching`);
//! - updates must come often enough that the vehicle moves less than about half a tree spacing
//!   between them; trunks passed between two updates are never tracked (the jump goes to the
//!   nearest trunk still ahead), though they are not counted as missing
//!   (`tests::trunks_passed_between_updates_are_not_counted_missing`).

use std::collections::VecDeque;

use nalgebra::Matrix2;
use orchard_core::{Iso2, Vec2};
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64Mcg;

use crate::rows::Side;

/// Parameters of the [`TrunkTracker`]. Defaults suit the built-in worlds (trunk radius
/// 4–8 cm, trees 1.2 m apart, rows 5 m apart, scanner 2.3 m ahead of `base_link`); the paper
/// gives no numbers for the filter.
#[derive(Debug, Clone, PartialEq)]
pub struct TrunkConfig {
    /// The row tracked. Default left.
    pub side: Side,
    /// Number of particles. Default 300.
    pub particles: usize,
    /// Standard deviation σ of the Gaussian point model about the trunk face (m). Default 0.04:
    /// range noise, bark and the spread of the lit arc.
    pub point_sigma_m: f64,
    /// Trunk radius r: the point model is centred on the sensor-facing side, r in front of the
    /// axis (m). Default 0.06. For canopy tracking use the canopy radius and a larger σ.
    pub trunk_radius_m: f64,
    /// Background weight β of the per-point mixture (relative to the Gaussian's peak).
    /// Default 0.05.
    pub background_weight: f64,
    /// Radius around the predicted trunk within which points enter the likelihood (m).
    /// Default 0.35: wider than the filter's spread, under half the tree spacing.
    pub gate_m: f64,
    /// Scanner position in the vehicle frame (m). Default (2.3, 0), the built-in worlds' mount.
    pub sensor_xy_m: [f64; 2],
    /// Vehicle-frame x behind which the tracked trunk is passed and the filter jumps (m).
    /// Default 2.3: abeam of the scanner, whose field of view is the half-plane ahead of it.
    pub jump_x_m: f64,
    /// Forward window [x_min, x_max] for trunk candidates (m). Default [2.3, 10].
    pub window_x_m: [f64; 2],
    /// Lateral range [min, max] of |y| for trunk candidates on the tracked side (m).
    /// Default [0.8, 4.0]: the adjacent row at W/2 = 2.5 m, with 1.5 m of vehicle offset.
    pub lateral_m: [f64; 2],
    /// Expected tree spacing along the row (m), if known. Default Some(1.2). Used to bound the
    /// jump (at least half a spacing, at most `max_missing + 1.5` spacings) and to count
    /// missing trees; with None the jump takes the nearest candidate ahead beyond `jump_x_m`.
    pub tree_spacing_m: Option<f64>,
    /// Largest distance of the next trunk from the trunk line at a jump (m). Default 0.3: trunks
    /// stand within a few centimetres of their row; grass or a branch off the line is refused.
    pub jump_lateral_gate_m: f64,
    /// Most consecutive missing trees a jump may pass over. Default 2.
    pub max_missing: usize,
    /// Points closer than this are one candidate cluster (m). Default 0.2.
    pub cluster_radius_m: f64,
    /// Fewest points of a candidate cluster. Default 3.
    pub min_cluster_points: usize,
    /// Largest extent of a candidate cluster (m). Default 0.5: a trunk, not a hedge or a wall.
    pub max_cluster_extent_m: f64,
    /// Standard deviation of the particles about a new candidate (m). Default 0.05.
    pub init_sigma_m: f64,
    /// Odometry translation noise per metre travelled, k_t. Default 0.05.
    pub odom_trans_noise_per_m: f64,
    /// Odometry translation noise floor σ_t,min (m). Default 0.005.
    pub odom_trans_noise_min_m: f64,
    /// Odometry heading noise per metre travelled, k_θ (rad/m). Default 0.01.
    pub odom_rot_noise_per_m: f64,
    /// Odometry heading noise floor σ_θ,min (rad). Default 0.002.
    pub odom_rot_noise_min_rad: f64,
    /// Resample when N_eff < this fraction of the particles. Default 0.5.
    pub resample_ess_fraction: f64,
    /// Trunks passed kept for the trunk line, besides the tracked one. Default 5.
    pub line_history: usize,
    /// Shortest span of the trunks (tracked and passed) to take the trunk line's direction
    /// from them (m); below it the line is taken parallel to the vehicle's x axis through their
    /// mean. Default 3.0: two neighbouring trunks 1.2 m apart, each ~5 cm off its site, give a
    /// direction only to ~3°.
    pub min_line_span_m: f64,
    /// Seed of the filter's generator. Default 0.
    pub seed: u64,
}

impl Default for TrunkConfig {
    fn default() -> Self {
        TrunkConfig {
            side: Side::Left,
            particles: 300,
            point_sigma_m: 0.04,
            trunk_radius_m: 0.06,
            background_weight: 0.05,
            gate_m: 0.35,
            sensor_xy_m: [2.3, 0.0],
            jump_x_m: 2.3,
            window_x_m: [2.3, 10.0],
            lateral_m: [0.8, 4.0],
            tree_spacing_m: Some(1.2),
            jump_lateral_gate_m: 0.3,
            max_missing: 2,
            cluster_radius_m: 0.2,
            min_cluster_points: 3,
            max_cluster_extent_m: 0.5,
            init_sigma_m: 0.05,
            odom_trans_noise_per_m: 0.05,
            odom_trans_noise_min_m: 0.005,
            odom_rot_noise_per_m: 0.01,
            odom_rot_noise_min_rad: 0.002,
            resample_ess_fraction: 0.5,
            line_history: 5,
            min_line_span_m: 3.0,
            seed: 0,
        }
    }
}

/// A parameter of [`TrunkConfig`] is out of range.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("trunk tracker config: `{key}` {reason}")]
pub struct TrunkConfigError {
    /// The field.
    pub key: &'static str,
    /// What is wrong with it.
    pub reason: &'static str,
}

impl TrunkConfig {
    /// Checks the parameters; the error names the field.
    pub fn validate(&self) -> Result<(), TrunkConfigError> {
        let check = |ok: bool, key: &'static str, reason: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(TrunkConfigError { key, reason })
            }
        };
        check(self.particles >= 2, "particles", "needs at least 2")?;
        check(
            self.point_sigma_m > 0.0,
            "point_sigma_m",
            "must be positive",
        )?;
        check(
            self.trunk_radius_m >= 0.0,
            "trunk_radius_m",
            "must not be negative",
        )?;
        check(
            self.background_weight > 0.0,
            "background_weight",
            "must be positive",
        )?;
        check(self.gate_m > 0.0, "gate_m", "must be positive")?;
        check(
            self.window_x_m[0] < self.window_x_m[1],
            "window_x_m",
            "needs min < max",
        )?;
        check(
            0.0 <= self.lateral_m[0] && self.lateral_m[0] < self.lateral_m[1],
            "lateral_m",
            "needs 0 ≤ min < max",
        )?;
        check(
            self.tree_spacing_m.is_none_or(|s| s > 0.0),
            "tree_spacing_m",
            "must be positive",
        )?;
        check(
            self.jump_lateral_gate_m > 0.0,
            "jump_lateral_gate_m",
            "must be positive",
        )?;
        check(
            self.cluster_radius_m > 0.0,
            "cluster_radius_m",
            "must be positive",
        )?;
        check(
            self.min_cluster_points >= 1,
            "min_cluster_points",
            "needs at least 1",
        )?;
        check(self.init_sigma_m > 0.0, "init_sigma_m", "must be positive")?;
        check(
            self.odom_trans_noise_per_m >= 0.0 && self.odom_trans_noise_min_m >= 0.0,
            "odom_trans_noise_per_m",
            "must not be negative",
        )?;
        check(
            self.odom_rot_noise_per_m >= 0.0 && self.odom_rot_noise_min_rad >= 0.0,
            "odom_rot_noise_per_m",
            "must not be negative",
        )?;
        check(
            (0.0..=1.0).contains(&self.resample_ess_fraction),
            "resample_ess_fraction",
            "must be in [0, 1]",
        )?;
        Ok(())
    }

    fn sensor(&self) -> Vec2 {
        Vec2::new(self.sensor_xy_m[0], self.sensor_xy_m[1])
    }
}

/// A cluster of sweep points that may be a trunk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrunkCandidate {
    /// Estimated trunk axis: the cluster centroid moved r further along the line of sight from
    /// the scanner (vehicle frame, m).
    pub position: Vec2,
    /// Points in the cluster.
    pub points: usize,
}

/// Clusters of `points` (vehicle frame) inside the candidate window on the tracked side, with
/// at least `min_cluster_points` points and an extent up to `max_cluster_extent_m`, ordered by
/// increasing x. Clusters are single-linkage with `cluster_radius_m`.
pub fn trunk_candidates(points: &[Vec2], cfg: &TrunkConfig) -> Vec<TrunkCandidate> {
    let mut pts: Vec<Vec2> = points
        .iter()
        .filter(|p| {
            p.x >= cfg.window_x_m[0]
                && p.x <= cfg.window_x_m[1]
                && cfg.side.contains(p)
                && p.y.abs() >= cfg.lateral_m[0]
                && p.y.abs() <= cfg.lateral_m[1]
        })
        .copied()
        .collect();
    pts.sort_by(|a, b| a.x.total_cmp(&b.x));
    let mut parent: Vec<usize> = (0..pts.len()).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    let r2 = cfg.cluster_radius_m * cfg.cluster_radius_m;
    for i in 0..pts.len() {
        for j in i + 1..pts.len() {
            if pts[j].x - pts[i].x > cfg.cluster_radius_m {
                break;
            }
            if (pts[j] - pts[i]).norm_squared() <= r2 {
                let (a, b) = (root(&mut parent, i), root(&mut parent, j));
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    let mut groups: Vec<Vec<Vec2>> = Vec::new();
    let mut index = vec![usize::MAX; pts.len()];
    for (i, p) in pts.iter().enumerate() {
        let r = root(&mut parent, i);
        if index[r] == usize::MAX {
            index[r] = groups.len();
            groups.push(Vec::new());
        }
        groups[index[r]].push(*p);
    }
    let sensor = cfg.sensor();
    let mut out: Vec<TrunkCandidate> = groups
        .into_iter()
        .filter(|g| g.len() >= cfg.min_cluster_points)
        .filter_map(|g| {
            let c = g.iter().sum::<Vec2>() / g.len() as f64;
            let extent = g.iter().map(|p| (p - c).norm()).fold(0.0, f64::max) * 2.0;
            let sight = c - sensor;
            let dir = if sight.norm() > 1e-9 {
                sight / sight.norm()
            } else {
                Vec2::zeros()
            };
            (extent <= cfg.max_cluster_extent_m).then_some(TrunkCandidate {
                position: c + dir * cfg.trunk_radius_m,
                points: g.len(),
            })
        })
        .collect();
    out.sort_by(|a, b| a.position.x.total_cmp(&b.position.x));
    out
}

/// What the tracker is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackStatus {
    /// No trunk tracked: waiting for a candidate.
    Searching,
    /// Tracking, with points of the trunk in the last sweep.
    Tracking,
    /// Tracking on odometry alone: no points in the gate in the last sweep.
    Coasting,
}

/// The tracked trunk after one sweep, in the vehicle frame.
#[derive(Debug, Clone, PartialEq)]
pub struct TrunkEstimate {
    /// Trunk axis position (m).
    pub position: Vec2,
    /// Covariance of the position (m²).
    pub covariance: Matrix2<f64>,
    /// Unit direction of the trunk line (non-negative x): fitted through this trunk and the last
    /// trunks passed, or the vehicle's x axis while they span less than `min_line_span_m`.
    pub row_direction: Vec2,
    /// Distance from the vehicle origin to the trunk line (m).
    pub lateral_distance_m: f64,
    /// Trunks tracked so far; 0 for the first, +1 at each jump.
    pub trunk_index: usize,
    /// Whether the filter jumped to a new trunk in this sweep.
    pub jumped: bool,
    /// Empty tree sites passed over at the last jump (needs `tree_spacing_m`).
    pub missing_trees: usize,
    /// Points in the gate in this sweep.
    pub gated_points: usize,
    /// Effective sample size after the update, before any resampling.
    pub effective_sample_size: f64,
    /// Tracking or coasting.
    pub status: TrackStatus,
}

/// Particle filter on the nearest trunk of one row.
///
/// ```
/// use orchard_core::{Iso2, Vec2};
/// use orchard_perception::trunks::{TrunkConfig, TrunkTracker};
/// // Points on the near side of two left-row trunks, 1.2 m apart, 2.5 m to the left.
/// let sweep = |x0: f64| -> Vec<Vec2> {
///     [x0, x0 + 1.2].iter().flat_map(|&x| (0..6).map(move |k| Vec2::new(x - 0.03 + 0.012 * k as f64, 2.45))).collect()
/// };
/// let mut tracker = TrunkTracker::new(TrunkConfig::default()).unwrap();
/// let first = tracker.update(&Iso2::identity(), &sweep(3.0)).unwrap().clone();
/// assert_eq!(first.trunk_index, 0);
/// assert!((first.position - Vec2::new(3.0, 2.5)).norm() < 0.05);
/// // Drive 1 m: the first trunk passes behind the scanner and the filter jumps to the next.
/// let next = tracker.update(&Iso2::new(Vec2::new(1.0, 0.0), 0.0), &sweep(2.0)).unwrap();
/// assert!(next.jumped && next.trunk_index == 1);
/// assert!((next.position - Vec2::new(3.2, 2.5)).norm() < 0.05);
/// ```
#[derive(Debug, Clone)]
pub struct TrunkTracker {
    cfg: TrunkConfig,
    rng: Pcg64Mcg,
    particles: Vec<Vec2>,
    weights: Vec<f64>,
    /// Trunks passed, newest last, in the current vehicle frame.
    passed: VecDeque<Vec2>,
    trunk_index: Option<usize>,
    last: Option<TrunkEstimate>,
}

impl TrunkTracker {
    /// A tracker in the searching state.
    pub fn new(cfg: TrunkConfig) -> Result<Self, TrunkConfigError> {
        cfg.validate()?;
        let rng = Pcg64Mcg::seed_from_u64(cfg.seed);
        Ok(TrunkTracker {
            cfg,
            rng,
            particles: Vec::new(),
            weights: Vec::new(),
            passed: VecDeque::new(),
            trunk_index: None,
            last: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &TrunkConfig {
        &self.cfg
    }

    /// The particles (vehicle frame) and their weights, e.g. for display.
    pub fn particles(&self) -> (&[Vec2], &[f64]) {
        (&self.particles, &self.weights)
    }

    /// The estimate after the last update, `None` while searching.
    pub fn estimate(&self) -> Option<&TrunkEstimate> {
        self.last.as_ref()
    }

    /// Forgets the trunk and its history; the next update searches afresh.
    pub fn reset(&mut self) {
        self.particles.clear();
        self.weights.clear();
        self.passed.clear();
        self.trunk_index = None;
        self.last = None;
    }

    /// One sweep: `motion` is the vehicle's motion since the previous sweep (the new vehicle
    /// frame in the old one, from odometry), `points` the sweep's points in the new vehicle
    /// frame (e.g. [`crate::rows::points_in_band`] at trunk height). Returns the estimate, or
    /// `None` while no trunk is tracked.
    pub fn update(&mut self, motion: &Iso2, points: &[Vec2]) -> Option<&TrunkEstimate> {
        self.move_history(motion);
        let mut jumped = false;
        let mut missing = self.last.as_ref().map_or(0, |e| e.missing_trees);
        if self.particles.is_empty() {
            let first = trunk_candidates(points, &self.cfg)
                .into_iter()
                .find(|c| c.position.x > self.cfg.jump_x_m);
            let Some(c) = first else {
                self.last = None;
                return None;
            };
            self.init_around(c.position);
            self.trunk_index = Some(self.trunk_index.map_or(0, |i| i + 1));
            missing = 0;
            jumped = self.trunk_index != Some(0);
        } else {
            self.predict(motion);
            if self.mean().x < self.cfg.jump_x_m {
                match self.jump(points) {
                    Some(m) => {
                        missing = m;
                        jumped = true;
                    }
                    None => {
                        let passed = self.mean();
                        self.push_passed(passed);
                        self.particles.clear();
                        self.weights.clear();
                        self.last = None;
                        return None;
                    }
                }
            }
        }
        let (gated, ess) = self.correct(points);
        if ess < self.cfg.resample_ess_fraction * self.particles.len() as f64 {
            self.resample();
        }
        let (position, covariance) = self.mean_cov();
        let (row_direction, lateral_distance_m) = self.trunk_line(position);
        self.last = Some(TrunkEstimate {
            position,
            covariance,
            row_direction,
            lateral_distance_m,
            trunk_index: self.trunk_index.unwrap_or(0),
            jumped,
            missing_trees: missing,
            gated_points: gated,
            effective_sample_size: ess,
            status: if gated > 0 {
                TrackStatus::Tracking
            } else {
                TrackStatus::Coasting
            },
        });
        self.last.as_ref()
    }

    fn init_around(&mut self, c: Vec2) {
        let n = self.cfg.particles;
        let s = self.cfg.init_sigma_m;
        self.particles = (0..n)
            .map(|_| c + Vec2::new(s * self.normal(), s * self.normal()))
            .collect();
        self.weights = vec![1.0 / n as f64; n];
    }

    fn normal(&mut self) -> f64 {
        self.rng.sample(StandardNormal)
    }

    /// Moves the passed trunks into the new vehicle frame with the mean odometry.
    fn move_history(&mut self, motion: &Iso2) {
        let inv = motion.inverse();
        for p in self.passed.iter_mut() {
            *p = (inv * nalgebra::Point2::from(*p)).coords;
        }
    }

    fn push_passed(&mut self, p: Vec2) {
        self.passed.push_back(p);
        while self.passed.len() > self.cfg.line_history {
            self.passed.pop_front();
        }
    }

    /// Motion model: every particle moves by its own noisy draw of the odometry.
    fn predict(&mut self, motion: &Iso2) {
        let d = motion.translation.vector;
        let dth = motion.rotation.angle();
        let dist = d.norm();
        let st = self
            .cfg
            .odom_trans_noise_min_m
            .max(self.cfg.odom_trans_noise_per_m * dist);
        let sr = self
            .cfg
            .odom_rot_noise_min_rad
            .max(self.cfg.odom_rot_noise_per_m * dist);
        for k in 0..self.particles.len() {
            let (ex, ey, er) = (st * self.normal(), st * self.normal(), sr * self.normal());
            let th = dth + er;
            let q = self.particles[k] - (d + Vec2::new(ex, ey));
            let (c, s) = (th.cos(), th.sin());
            self.particles[k] = Vec2::new(c * q.x + s * q.y, -s * q.x + c * q.y);
        }
    }

    /// The jump: re-initialise on the nearest candidate ahead along the row. Returns the number
    /// of empty tree sites passed over, `None` when there is no candidate within reach.
    fn jump(&mut self, points: &[Vec2]) -> Option<usize> {
        let old = self.mean();
        let (dir, _) = self.trunk_line(old);
        let (min_step, max_step) = match self.cfg.tree_spacing_m {
            Some(s) => (0.5 * s, (self.cfg.max_missing as f64 + 1.5) * s),
            None => (self.cfg.cluster_radius_m, f64::INFINITY),
        };
        let next = trunk_candidates(points, &self.cfg)
            .into_iter()
            .map(|c| {
                let rel = c.position - old;
                (c, rel.dot(&dir), (rel.x * dir.y - rel.y * dir.x).abs())
            })
            .filter(|(c, along, across)| {
                *along >= min_step
                    && *along <= max_step
                    && *across <= self.cfg.jump_lateral_gate_m
                    && c.position.x > self.cfg.jump_x_m
            })
            .map(|(c, along, _)| (c, along))
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        self.push_passed(old);
        self.init_around(next.0.position);
        self.trunk_index = Some(self.trunk_index.map_or(0, |i| i + 1));
        // Empty sites: the tree sites between the two trunks that the scanner could see (ahead
        // of the jump line); sites already behind it were passed unseen, not found empty.
        let jump_x = self.cfg.jump_x_m;
        Some(self.cfg.tree_spacing_m.map_or(0, |s| {
            let n = (next.1 / s).round() as usize;
            (1..n)
                .filter(|&k| (old + dir * (k as f64 * s)).x > jump_x)
                .count()
        }))
    }

    /// Measurement update with the gated points; returns their count and N_eff.
    fn correct(&mut self, points: &[Vec2]) -> (usize, f64) {
        let centre = self.mean();
        let gate2 = self.cfg.gate_m * self.cfg.gate_m;
        let gated: Vec<Vec2> = points
            .iter()
            .filter(|p| (*p - centre).norm_squared() <= gate2)
            .copied()
            .collect();
        if !gated.is_empty() {
            let (r, beta) = (self.cfg.trunk_radius_m, self.cfg.background_weight);
            let inv2s2 = 0.5 / (self.cfg.point_sigma_m * self.cfg.point_sigma_m);
            let sensor = self.cfg.sensor();
            let ll: Vec<f64> = self
                .particles
                .iter()
                .map(|t| {
                    let sight = t - sensor;
                    let face = if sight.norm() > 1e-9 {
                        t - sight * (r / sight.norm())
                    } else {
                        *t
                    };
                    gated
                        .iter()
                        .map(|p| (beta + (-(p - face).norm_squared() * inv2s2).exp()).ln())
                        .sum()
                })
                .collect();
            let max = ll.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            for (w, l) in self.weights.iter_mut().zip(&ll) {
                *w *= (l - max).exp();
            }
            let total: f64 = self.weights.iter().sum();
            if total > 0.0 && total.is_finite() {
                self.weights.iter_mut().for_each(|w| *w /= total);
            } else {
                let n = self.weights.len() as f64;
                self.weights.iter_mut().for_each(|w| *w = 1.0 / n);
            }
        }
        let ess = 1.0 / self.weights.iter().map(|w| w * w).sum::<f64>();
        (gated.len(), ess)
    }

    /// Systematic (low-variance) resampling: one uniform draw u₀ ∈ [0, 1/N), picks at
    /// u₀ + k/N along the cumulative weights.
    fn resample(&mut self) {
        let n = self.particles.len();
        let step = 1.0 / n as f64;
        let mut u = self.rng.random::<f64>() * step;
        let mut out = Vec::with_capacity(n);
        let (mut i, mut cum) = (0, self.weights[0]);
        for _ in 0..n {
            while u > cum && i + 1 < n {
                i += 1;
                cum += self.weights[i];
            }
            out.push(self.particles[i]);
            u += step;
        }
        self.particles = out;
        self.weights = vec![step; n];
    }

    fn mean(&self) -> Vec2 {
        self.particles
            .iter()
            .zip(&self.weights)
            .map(|(p, w)| p * *w)
            .sum::<Vec2>()
    }

    fn mean_cov(&self) -> (Vec2, Matrix2<f64>) {
        let m = self.mean();
        let cov = self
            .particles
            .iter()
            .zip(&self.weights)
            .map(|(p, w)| (p - m) * (p - m).transpose() * *w)
            .sum::<Matrix2<f64>>();
        (m, cov)
    }

    /// Direction of the trunk line through `t` and the passed trunks (total least squares), and
    /// the vehicle origin's distance from it: |t × d| = |t_x·d_y − t_y·d_x|.
    fn trunk_line(&self, t: Vec2) -> (Vec2, f64) {
        let pts: Vec<Vec2> = self
            .passed
            .iter()
            .copied()
            .chain(std::iter::once(t))
            .collect();
        let span = pts.iter().map(|p| (p - t).norm()).fold(0.0, f64::max);
        let (dir, through) = if pts.len() >= 2 && span >= self.cfg.min_line_span_m {
            let c = pts.iter().sum::<Vec2>() / pts.len() as f64;
            let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
            for p in &pts {
                let q = p - c;
                sxx += q.x * q.x;
                syy += q.y * q.y;
                sxy += q.x * q.y;
            }
            let phi = 0.5 * (2.0 * sxy).atan2(sxx - syy);
            let d = Vec2::new(phi.cos(), phi.sin());
            (if d.x < 0.0 { -d } else { d }, c)
        } else {
            (Vec2::x(), pts.iter().sum::<Vec2>() / pts.len() as f64)
        };
        (dir, (through.x * dir.y - through.y * dir.x).abs())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on the sensor-facing side of a trunk at `c` (vehicle frame), no noise.
    fn face(c: Vec2, r: f64, n: usize) -> Vec<Vec2> {
        let u = (Vec2::new(2.3, 0.0) - c).normalize();
        (0..n)
            .map(|k| {
                let a = -1.0 + 2.0 * k as f64 / (n - 1) as f64;
                c + Vec2::new(u.x * a.cos() - u.y * a.sin(), u.x * a.sin() + u.y * a.cos()) * r
            })
            .collect()
    }

    fn row(xs: &[f64], y: f64) -> Vec<Vec2> {
        xs.iter()
            .flat_map(|&x| face(Vec2::new(x, y), 0.06, 8))
            .collect()
    }

    #[test]
    fn candidates_are_trunk_clusters_on_the_tracked_side() {
        let mut pts = row(&[3.0, 4.2, 5.4], 2.5);
        pts.extend(row(&[3.6], -2.5)); // the other side
        pts.extend((0..30).map(|k| Vec2::new(7.0 + 0.05 * k as f64, 2.0))); // a hedge 1.5 m long
        let c = trunk_candidates(&pts, &TrunkConfig::default());
        assert_eq!(c.len(), 3, "{c:?}");
        for (c, x) in c.iter().zip([3.0, 4.2, 5.4]) {
            assert!((c.position - Vec2::new(x, 2.5)).norm() < 0.03, "{c:?}");
        }
    }

    #[test]
    fn a_static_trunk_converges_with_a_small_covariance() {
        let mut tr = TrunkTracker::new(TrunkConfig::default()).unwrap();
        let pts = row(&[4.0], 2.5);
        for _ in 0..10 {
            tr.update(&Iso2::identity(), &pts);
        }
        let e = tr.estimate().unwrap();
        assert!((e.position - Vec2::new(4.0, 2.5)).norm() < 0.02, "{e:?}");
        assert!(e.covariance.trace().sqrt() < 0.03);
        assert!((e.lateral_distance_m - 2.5).abs() < 0.02);
        assert_eq!(e.status, TrackStatus::Tracking);
    }

    #[test]
    fn without_points_the_filter_coasts_on_odometry() {
        let mut tr = TrunkTracker::new(TrunkConfig::default()).unwrap();
        tr.update(&Iso2::identity(), &row(&[6.0], 2.5));
        let before = tr.estimate().unwrap().clone();
        let e = tr
            .update(&Iso2::new(Vec2::new(0.5, 0.0), 0.0), &[])
            .unwrap();
        assert_eq!(e.status, TrackStatus::Coasting);
        assert!((e.position - (before.position - Vec2::new(0.5, 0.0))).norm() < 0.02);
        assert!(e.covariance.trace() > before.covariance.trace());
    }

    #[test]
    fn a_missing_tree_is_skipped_and_counted() {
        let mut tr = TrunkTracker::new(TrunkConfig::default()).unwrap();
        tr.update(&Iso2::identity(), &row(&[3.0, 5.4], 2.5)); // the tree at 4.2 is missing
        let step = Iso2::new(Vec2::new(0.8, 0.0), 0.0);
        let e = tr.update(&step, &row(&[2.2, 4.6], 2.5)).unwrap();
        assert!(
            e.jumped && e.trunk_index == 1 && e.missing_trees == 1,
            "{e:?}"
        );
        assert!((e.position - Vec2::new(4.6, 2.5)).norm() < 0.03);
    }

    #[test]
    fn trunks_passed_between_updates_are_not_counted_missing() {
        let mut tr = TrunkTracker::new(TrunkConfig::default()).unwrap();
        tr.update(&Iso2::identity(), &row(&[3.0, 4.2, 5.4, 6.6], 2.5));
        // 2 m in one step: the trunk at 4.2 is now at 2.2, behind the jump line, never tracked.
        let e = tr
            .update(
                &Iso2::new(Vec2::new(2.0, 0.0), 0.0),
                &row(&[1.0, 2.2, 3.4, 4.6], 2.5),
            )
            .unwrap();
        assert!(
            e.jumped && e.trunk_index == 1 && e.missing_trees == 0,
            "{e:?}"
        );
        assert!((e.position - Vec2::new(3.4, 2.5)).norm() < 0.03);
    }

    #[test]
    fn the_end_of_the_row_drops_to_searching() {
        let mut tr = TrunkTracker::new(TrunkConfig::default()).unwrap();
        tr.update(&Iso2::identity(), &row(&[3.0], 2.5));
        assert!(tr
            .update(&Iso2::new(Vec2::new(1.0, 0.0), 0.0), &row(&[2.0], 2.5))
            .is_none());
        // A trunk far ahead (a new row after a gap) is picked up again as the next trunk.
        let e = tr.update(&Iso2::identity(), &row(&[8.0], 2.5)).unwrap();
        assert_eq!(e.trunk_index, 1);
    }

    #[test]
    fn the_right_side_tracks_the_right_row() {
        let cfg = TrunkConfig {
            side: Side::Right,
            ..TrunkConfig::default()
        };
        let mut tr = TrunkTracker::new(cfg).unwrap();
        let mut pts = row(&[3.0], 2.5);
        pts.extend(row(&[3.5], -2.0));
        let e = tr.update(&Iso2::identity(), &pts).unwrap();
        assert!((e.position - Vec2::new(3.5, -2.0)).norm() < 0.05, "{e:?}");
    }

    #[test]
    fn systematic_resampling_keeps_heavy_particles() {
        let mut tr = TrunkTracker::new(TrunkConfig {
            particles: 4,
            ..TrunkConfig::default()
        })
        .unwrap();
        tr.particles = vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(2.0, 0.0),
            Vec2::new(3.0, 0.0),
        ];
        tr.weights = vec![0.0, 0.75, 0.25, 0.0];
        tr.resample();
        let xs: Vec<f64> = tr.particles.iter().map(|p| p.x).collect();
        assert_eq!(xs, vec![1.0, 1.0, 1.0, 2.0]);
        assert_eq!(tr.weights, vec![0.25; 4]);
    }

    #[test]
    fn bad_config_names_the_field() {
        let err = TrunkTracker::new(TrunkConfig {
            gate_m: 0.0,
            ..TrunkConfig::default()
        })
        .unwrap_err();
        assert_eq!(err.key, "gate_m");
    }
}
