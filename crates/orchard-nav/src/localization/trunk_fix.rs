//! Trunk update: the mapped tree trunks as point landmarks of the EKF, fixing the position
//! along the lane between the row ends, where the posts are out of view and only the rows
//! (lateral offset, heading) are seen.
//!
//! A trunk seen at l in the vehicle frame is predicted at h = R(θ)ᵀ·(m − p) for a mapped trunk
//! m. Each sighting is associated with its nearest mapped trunk in d² = νᵀS⁻¹ν,
//! S = H·P·Hᵀ + σ_s²·I + σ_m²·I, and kept when d² ≤ `trunk_gate_chi2` and the next nearest
//! trunk is at least `ambiguity_ratio` times farther in d² (the trees of a row stand 1.2 m
//! apart: the gate and the ratio keep a sighting off the neighbouring tree). Two sightings on
//! one trunk are both dropped.
//!
//! The mapped trunks' errors are not independent: the trunks of one stretch of row were placed
//! from the same stretch of the mapping drive and share its error. So the kept sightings of one
//! scan line are fused jointly with the map error σ_m common to all of them (R = σ_s²·I +
//! σ_m²·𝟙𝟙ᵀ ⊗ I₂: many trunks in one line are worth one map error, not a fraction of it), and
//! only once per `trunk_every_m` of driving: lines a few centimetres apart see the same trunks
//! through the same map error. A joint update whose NIS exceeds χ²₂ₖ(0.99) is refused.
//!
//! The trees repeat every spacing along a row, and a pose off by about a spacing fits the next
//! tree as well as its own, consistently for every trunk of the line (the NIS cannot tell). So
//! nearest-tree association is only used while 3σ of the position (its major semi-axis) stays
//! within half the tree spacing, the median nearest-neighbour distance of the mapped trunks.
//!
//! Less certain than that, inside a lane, the line's trunks are matched as a whole
//! ([`EkfLocalizer::unaliased_shift`]): the pose is slid along the lane by τ, and
//! cost(τ) = Σᵢ min(d²ᵢ(τ), gate) + τ²/σ²_along is the line's −2 log-likelihood, dᵢ each
//! sighting's distance to its nearest trunk with the pose certain along the lane, σ_along the
//! pose's along-lane σ. Rows are not perfectly periodic: trees stand a few centimetres off
//! their sites and some are missing, so the aliases a spacing apart fit less well, and the
//! prior weighs how far each one is. The best τ is used when every τ at least half a spacing
//! from it costs [`ALIAS_MARGIN`] more (odds of 100 to 1); the sightings are then associated
//! with the pose slid by τ and fused as above, against the unslid pose with its full
//! covariance (so the NIS still checks the jump). A pose with σ_along beyond
//! [`MAX_ALONG_SIGMA_SPACINGS`] spacings, or outside the lanes, waits for the posts.
//!
//! Trunks the map does not hold (the inner rows, which the mapping drive round the block does
//! not see) find no trunk in the gate and are simply not used; they neither count as rejected
//! updates nor move the health.
//!
//! When the map assigns its trunks to rows, the trunks it assigns to none (more than half a
//! metre off every row's line, `orchard_mapping`'s `ROW_LINE_GATE_M`) are not used: in a block
//! of straight rows they are not trees but clusters the mapping's trunk band found in the
//! ground or the canopy. On `steep` seed 1 two such, 0.7 m off row 2's line at its far end, were
//! the only mapped trunks there: the real trunks of the row were associated with them, and the
//! fix turned the vehicle 3° entering lane 2, which stopped it at the row.

use nalgebra::{DMatrix, DVector, Matrix2, Matrix2x3, Matrix3, Vector2, Vector3};
use orchard_core::Vec2;
use orchard_io::map::BlockMap;

use super::cell_grid::CellGrid;
use super::{chi2_99, finite, trunk_learning, EkfLocalizer, LocalizationError};

/// How much more (in −2 log-likelihood) every alias of the best along-lane shift must cost
/// for the shift to be used: 2·ln 100, odds of 100 to 1 (module docs).
pub const ALIAS_MARGIN: f64 = 9.21;
/// Largest along-lane σ, in tree spacings, for which the line's trunks are matched as a whole
/// (module docs); beyond it the ±3σ search would span several trees either way.
pub const MAX_ALONG_SIGMA_SPACINGS: f64 = 0.5;
/// Step of the along-lane search (m).
const SHIFT_STEP_M: f64 = 0.01;

/// The mapped trunks, indexed by grid cell for nearest-neighbour queries.
#[derive(Debug, Clone, Default)]
pub(super) struct TrunkIndex {
    points: Vec<Vector2<f64>>,
    cells: CellGrid,
    /// The tree spacing: the median distance from a mapped trunk to its nearest neighbour (m).
    spacing_m: f64,
}

impl TrunkIndex {
    /// The trunks of `map` (only those assigned to a row, when any is: module docs); a
    /// non-finite position is an error naming it.
    pub(super) fn from_map(map: &BlockMap) -> Result<Self, LocalizationError> {
        let mut idx = TrunkIndex::default();
        let rows_known = map.trunks.iter().any(|t| t.row.is_some());
        for (i, t) in map.trunks.iter().enumerate() {
            if !t.position_m.iter().all(|v| v.is_finite()) {
                return Err(LocalizationError::Map(format!(
                    "trunks[{i}]: position not finite ({:?})",
                    t.position_m
                )));
            }
            if rows_known && t.row.is_none() {
                continue;
            }
            let p = Vector2::new(t.position_m[0], t.position_m[1]);
            idx.cells.insert(&p, idx.points.len());
            idx.points.push(p);
        }
        let mut nearest: Vec<f64> = (0..idx.points.len())
            .filter_map(|i| {
                idx.near(&idx.points[i])
                    .filter(|&k| k != i)
                    .map(|k| (idx.points[k] - idx.points[i]).norm())
                    .min_by(f64::total_cmp)
            })
            .collect();
        nearest.sort_by(f64::total_cmp);
        idx.spacing_m = nearest.get(nearest.len() / 2).copied().unwrap_or(0.0);
        Ok(idx)
    }

    /// Number of trunks.
    pub(super) fn len(&self) -> usize {
        self.points.len()
    }

    /// Trunks within one cell of `p`'s cell (every trunk within the cell size of `p`).
    fn near(&self, p: &Vector2<f64>) -> impl Iterator<Item = usize> + '_ {
        self.cells.near(p)
    }
}

/// What a trunk update did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrunkUpdate {
    /// Sightings kept and fused (or refused with the group).
    pub associated: usize,
    /// Whether the pose was corrected.
    pub applied: bool,
    /// NIS of the joint update, when one was computed.
    pub nis: Option<f64>,
    /// Whether the sightings were associated with trunks learned on the drive (module
    /// `trunk_learning`) rather than the map's.
    pub learned: bool,
    /// The along-lane shift (m) the line's trunks chose as a whole, when the pose was too
    /// uncertain for nearest-tree association (module docs).
    pub shift_m: Option<f64>,
}

impl EkfLocalizer {
    /// Number of mapped trunks the filter holds.
    pub fn mapped_trunks(&self) -> usize {
        self.trunks.len()
    }

    /// Corrects the pose with the trunks of one scan line, `axes` in the vehicle frame (module
    /// `trunk_fix`): used at most once per `trunk_every_m` of driving, and only when the map
    /// holds trunks and `use_trunks` is set.
    pub fn update_trunks(&mut self, axes: &[Vec2]) -> Result<TrunkUpdate, LocalizationError> {
        for (i, a) in axes.iter().enumerate() {
            finite(|| format!("trunk[{i}].x"), a.x)?;
            finite(|| format!("trunk[{i}].y"), a.y)?;
        }
        let mut out = TrunkUpdate::default();
        if !self.cfg.use_trunks || self.trunks.len() == 0 || axes.is_empty() {
            return Ok(out);
        }
        let (c, s) = (self.x[2].cos(), self.x[2].sin());
        let p = Vector2::new(self.x[0], self.x[1]);
        let r = Matrix2::identity() * self.cfg.trunk_sigma_m.powi(2);
        let lane = self.lane_index_at(p);
        // The trees repeat every spacing along a row, and a pose off by most of a spacing fits
        // the next tree as well as its own: nearest-tree association (and the learning) only
        // while three σ of the position stay within half a spacing; beyond, inside a lane,
        // the line's trunks are matched as a whole (module docs).
        let unique = 6.0 * self.estimate().position_sigma_m() <= self.trunks.spacing_m;
        let along = match (unique, lane) {
            (true, _) => None,
            (false, Some(k)) => {
                let u = self.lanes[k].lane.direction();
                let sigma = u.dot(&(self.p.fixed_view::<2, 2>(0, 0) * u)).sqrt();
                if sigma.is_nan() || sigma > MAX_ALONG_SIGMA_SPACINGS * self.trunks.spacing_m {
                    return Ok(out);
                }
                Some((u, sigma))
            }
            (false, None) => return Ok(out),
        };
        if unique && self.cfg.learn_trunks {
            if let Some(lane) = lane {
                self.learn(axes, lane);
            }
        }
        if self.since_trunks_m < self.cfg.trunk_every_m {
            return Ok(out);
        }
        // Nearest-tree association with the pose as it is, or with the pose slid along the
        // lane to where the line's trunks fit as a whole and certain along it.
        let associate = |near: &NearTrunks, shift: &mut Option<f64>| -> Vec<Kept> {
            match along {
                None => self.associate(axes, Vector2::zeros(), &self.p, near),
                Some((u, sigma)) => {
                    let across = along_removed(&self.p, u);
                    *shift = self.unaliased_shift(axes, &across, near, u, sigma);
                    match *shift {
                        Some(tau) => self.associate(axes, u * tau, &across, near),
                        None => Vec::new(),
                    }
                }
            }
        };
        let rm = Matrix2::identity() * self.cfg.trunk_map_sigma_m.powi(2);
        let map_near = |q: &Vector2<f64>| -> Vec<(Vector2<f64>, Matrix2<f64>)> {
            self.trunks
                .near(q)
                .map(|k| (self.trunks.points[k], rm))
                .collect()
        };
        let mut shift = None;
        let mapped = associate(&map_near, &mut shift);
        let (kept, common) = if mapped.len() >= self.cfg.min_trunks || !self.cfg.learn_trunks {
            (mapped, rm)
        } else {
            let learned_near = |q: &Vector2<f64>| -> Vec<(Vector2<f64>, Matrix2<f64>)> {
                self.learned.candidates(q, lane, r).collect()
            };
            let learned = associate(&learned_near, &mut shift);
            // The learned trunks of one line share their lanes' pose errors: their mean
            // covariance, turned into the vehicle frame, is common to all of them.
            let rot = Matrix2::new(c, s, -s, c);
            let mean =
                learned.iter().fold(Matrix2::zeros(), |a, e| a + e.2) / learned.len().max(1) as f64;
            out.learned = true;
            (learned, rot * mean * rot.transpose())
        };
        out.associated = kept.len();
        if kept.len() < self.cfg.min_trunks {
            out.learned = false;
            return Ok(out);
        }
        out.shift_m = shift;
        let n = kept.len();
        let mut h = DMatrix::zeros(2 * n, 3);
        let mut nu = DVector::zeros(2 * n);
        let mut rr = DMatrix::zeros(2 * n, 2 * n);
        for (i, (v, hx, _)) in kept.iter().enumerate() {
            h.view_mut((2 * i, 0), (2, 3)).copy_from(hx);
            nu.rows_mut(2 * i, 2).copy_from(v);
            for j in 0..n {
                rr.view_mut((2 * i, 2 * j), (2, 2)).copy_from(&common);
            }
            let block = rr.view((2 * i, 2 * i), (2, 2)) + r;
            rr.view_mut((2 * i, 2 * i), (2, 2)).copy_from(&block);
        }
        let Some((nis, dx, pn)) = self.kalman(&h, &nu, &rr) else {
            return Ok(out);
        };
        out.nis = Some(nis);
        if nis > chi2_99(2 * n) {
            return Ok(out);
        }
        self.apply(dx, pn);
        self.since_trunks_m = 0.0;
        self.since_fix_m = 0.0;
        out.applied = true;
        self.refresh_health();
        Ok(out)
    }

    /// How far each trunk sighting (vehicle frame) lies from the nearer of the current lane's
    /// two tree-row lines, in the map frame with the current pose, beyond three σ of where the
    /// pose's covariance places it across the lane (after a turn the heading is a degree or
    /// two off, which moves a trunk 14 m ahead 0.25-0.5 m across): `None` for a sighting not
    /// beside the lane ([`BESIDE_LANE_MIN_M`](trunk_learning::BESIDE_LANE_MIN_M) to
    /// [`BESIDE_LANE_MAX_M`](trunk_learning::BESIDE_LANE_MAX_M) to the side), and `None`
    /// altogether outside the lanes.
    pub fn row_line_offsets(&self, axes: &[Vec2]) -> Option<Vec<Option<f64>>> {
        let p = Vector2::new(self.x[0], self.x[1]);
        let lane = &self.lanes[self.lane_index_at(p)?].lane;
        let u = lane.direction();
        let (c, s) = (self.x[2].cos(), self.x[2].sin());
        let band = trunk_learning::BESIDE_LANE_MIN_M..=trunk_learning::BESIDE_LANE_MAX_M;
        Some(
            axes.iter()
                .map(|l| {
                    band.contains(&l.y.abs()).then(|| {
                        let rl = Vector2::new(c * l.x - s * l.y, s * l.x + c * l.y);
                        let d = p + rl - lane.start;
                        // Across from the lane's centre line (bowed or straight).
                        let across = u.x * d.y - u.y * d.x - lane.centre_offset(u.dot(&d));
                        let off = (across.abs() - 0.5 * lane.width_m).abs();
                        // across = n·(p + R(θ)·l), n = (−u.y, u.x): J = [nᵀ | n·(−rl.y, rl.x)].
                        let j = Vector3::new(-u.y, u.x, u.y * rl.y + u.x * rl.x);
                        (off - 3.0 * j.dot(&(self.p * j)).max(0.0).sqrt()).max(0.0)
                    })
                })
                .collect(),
        )
    }

    /// Number of trunks learned on the drive so far and usable from another lane (module
    /// `trunk_learning`).
    pub fn learned_trunks(&self) -> usize {
        self.learned.usable()
    }

    /// The sightings of one line associated with the trunks `near` returns for a point (each
    /// with its position's covariance, map frame), for the pose moved by `shift` (map frame)
    /// with covariance `pose_cov`: the nearest in d² = ν'ᵀS⁻¹ν', S = H·P·Hᵀ + σ_s²·I + C, ν'
    /// the innovation at the moved pose, kept when within the gate, the next nearest at least
    /// `ambiguity_ratio` times farther, and no other sighting of the line on the same trunk.
    /// Per kept sighting: (innovation and H at the pose as it is, C).
    fn associate(
        &self,
        axes: &[Vec2],
        shift: Vector2<f64>,
        pose_cov: &Matrix3<f64>,
        near: &NearTrunks,
    ) -> Vec<Kept> {
        let (c, s) = (self.x[2].cos(), self.x[2].sin());
        let p = Vector2::new(self.x[0], self.x[1]);
        let r = Matrix2::identity() * self.cfg.trunk_sigma_m.powi(2);
        let rot = Matrix2::new(c, s, -s, c);
        // The innovation at the moved pose is ν + R(θ)ᵀ·shift.
        let moved = rot * shift;
        // Per kept sighting: (trunk position, innovation, H, C).
        let mut kept: Vec<(Vector2<f64>, Kept)> = Vec::new();
        for l in axes {
            let q = p + shift + Vector2::new(c * l.x - s * l.y, s * l.x + c * l.y);
            // h = R(θ)ᵀ·(m − p); ∂h/∂p = −R(θ)ᵀ, ∂h/∂θ = ∂R(θ)ᵀ/∂θ·(m − p).
            let none = (
                Vector2::zeros(),
                f64::INFINITY,
                Vector2::zeros(),
                Matrix2x3::zeros(),
                Matrix2::zeros(),
            );
            let mut best = [none; 2];
            for (m, cm) in near(&q) {
                let d = m - p;
                let h = Vector2::new(c * d.x + s * d.y, -s * d.x + c * d.y);
                let hx = Matrix2x3::new(-c, -s, -s * d.x + c * d.y, s, -c, -c * d.x - s * d.y);
                let nu = Vector2::new(l.x, l.y) - h;
                let Some(sinv) =
                    (hx * pose_cov * hx.transpose() + r + rot * cm * rot.transpose()).try_inverse()
                else {
                    continue;
                };
                let at_moved = nu + moved;
                let d2 = at_moved.dot(&(sinv * at_moved));
                if d2 < best[0].1 {
                    best[1] = best[0];
                    best[0] = (m, d2, nu, hx, cm);
                } else if d2 < best[1].1 {
                    best[1] = (m, d2, nu, hx, cm);
                }
            }
            let [a, b] = best;
            if a.1 <= self.cfg.trunk_gate_chi2 && b.1 >= self.cfg.ambiguity_ratio * a.1 {
                kept.push((a.0, (a.2, a.3, a.4)));
            }
        }
        let claims = |m: &Vector2<f64>| kept.iter().filter(|e| e.0 == *m).count();
        kept.iter()
            .filter(|e| claims(&e.0) == 1)
            .map(|e| e.1)
            .collect()
    }

    /// The along-lane shift τ (m) of the pose under which one line's sightings fit the trunks
    /// `near` returns best as a whole (module docs): the pose's covariance with its along-lane
    /// part removed is `across`, its σ along the lane direction `u` is `sigma`. `None` when
    /// fewer than `min_trunks` sightings fit at the best τ, or when a τ at least half a
    /// spacing from it costs less than [`ALIAS_MARGIN`] more.
    fn unaliased_shift(
        &self,
        axes: &[Vec2],
        across: &Matrix3<f64>,
        near: &NearTrunks,
        u: Vector2<f64>,
        sigma: f64,
    ) -> Option<f64> {
        let (c, s) = (self.x[2].cos(), self.x[2].sin());
        let p = Vector2::new(self.x[0], self.x[1]);
        let r = Matrix2::identity() * self.cfg.trunk_sigma_m.powi(2);
        let gate = self.cfg.trunk_gate_chi2;
        let spacing = self.trunks.spacing_m;
        // The search spans ±3σ and a spacing beyond, so the aliases of the best τ are in it.
        let reach = 3.0 * sigma + spacing;
        // Per sighting, per trunk within reach, d²(τ) = e₀ᵀAe₀ − 2τ·uᵀAe₀ + τ²·uᵀAu: e₀ the
        // trunk's offset from the sighting placed with τ = 0, A the inverse of their
        // covariance. The trunks are looked up every 1.5 m along the reach (each lookup
        // holds every trunk within 2 m).
        let lookups = (reach / 1.5).ceil() as i64;
        let quads: Vec<Vec<[f64; 3]>> = axes
            .iter()
            .map(|l| {
                let rl = Vector2::new(c * l.x - s * l.y, s * l.x + c * l.y);
                let q = p + rl;
                let j = Matrix2x3::new(1.0, 0.0, -rl.y, 0.0, 1.0, rl.x);
                let base = j * across * j.transpose() + r;
                let mut trunks: Vec<(Vector2<f64>, Matrix2<f64>)> = Vec::new();
                for k in -lookups..=lookups {
                    for t in near(&(q + u * (1.5 * k as f64))) {
                        if !trunks.iter().any(|e| e.0 == t.0) {
                            trunks.push(t);
                        }
                    }
                }
                trunks
                    .into_iter()
                    .filter_map(|(m, cm)| {
                        let a = (base + cm).try_inverse()?;
                        let e0 = m - q;
                        let au = a * u;
                        Some([u.dot(&au), e0.dot(&au), e0.dot(&(a * e0))])
                    })
                    .collect()
            })
            .filter(|v: &Vec<[f64; 3]>| !v.is_empty())
            .collect();
        if quads.len() < self.cfg.min_trunks {
            return None;
        }
        // One sighting's d² to its nearest trunk at τ, at most the gate.
        let d2 = |qs: &[[f64; 3]], tau: f64| {
            qs.iter()
                .map(|[a, b, c0]| c0 - 2.0 * b * tau + a * tau * tau)
                .fold(gate, f64::min)
        };
        let cost =
            |tau: f64| quads.iter().map(|qs| d2(qs, tau)).sum::<f64>() + (tau / sigma).powi(2);
        let steps = (reach / SHIFT_STEP_M).ceil() as i64;
        let grid: Vec<(f64, f64)> = (-steps..=steps)
            .map(|k| {
                let tau = k as f64 * SHIFT_STEP_M;
                (tau, cost(tau))
            })
            .collect();
        let (best, least) = grid.iter().copied().min_by(|a, b| a.1.total_cmp(&b.1))?;
        let fitting = quads.iter().filter(|qs| d2(qs, best) < gate).count();
        if fitting < self.cfg.min_trunks {
            return None;
        }
        let alias = grid
            .iter()
            .filter(|(tau, _)| (tau - best).abs() >= 0.5 * spacing)
            .map(|e| e.1)
            .fold(f64::INFINITY, f64::min);
        (alias - least >= ALIAS_MARGIN).then_some(best)
    }

    /// Learns the sightings of one line beside the lane that no mapped trunk explains (module
    /// `trunk_learning`).
    fn learn(&mut self, axes: &[Vec2], lane: usize) {
        let (c, s) = (self.x[2].cos(), self.x[2].sin());
        let p = Vector2::new(self.x[0], self.x[1]);
        let half = 0.5 * self.trunks.spacing_m;
        for l in axes {
            if !(trunk_learning::BESIDE_LANE_MIN_M..=trunk_learning::BESIDE_LANE_MAX_M)
                .contains(&l.y.abs())
            {
                continue;
            }
            let rl = Vector2::new(c * l.x - s * l.y, s * l.x + c * l.y);
            let q = p + rl;
            if self
                .trunks
                .near(&q)
                .any(|k| (self.trunks.points[k] - q).norm() < half)
            {
                continue;
            }
            // q = p + R(θ)·l: J = [I₂ | ∂R/∂θ·l], ∂R/∂θ·l = (−rl.y, rl.x).
            let j = Matrix2x3::new(1.0, 0.0, -rl.y, 0.0, 1.0, rl.x);
            self.learned.observe(q, j * self.p * j.transpose(), lane);
        }
    }
}

/// The trunks near a point (map frame), each with its position's covariance.
type NearTrunks<'a> = dyn Fn(&Vector2<f64>) -> Vec<(Vector2<f64>, Matrix2<f64>)> + 'a;

/// One kept sighting: (innovation, H, covariance of the trunk's position in the map frame).
type Kept = (Vector2<f64>, Matrix2x3<f64>, Matrix2<f64>);

/// The pose covariance `p` with its position's component along the unit vector `u` taken out:
/// Q·P·Qᵀ, Q = diag(I₂ − u·uᵀ, 1).
fn along_removed(p: &Matrix3<f64>, u: Vector2<f64>) -> Matrix3<f64> {
    let mut q = Matrix3::identity();
    q.fixed_view_mut::<2, 2>(0, 0)
        .copy_from(&(Matrix2::identity() - u * u.transpose()));
    q * p * q.transpose()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::localization::{LocalizerConfig, PoseEstimate};
    use orchard_io::map::MapTrunk;

    const SPACING_M: f64 = 1.2;

    /// Two tree rows at y = ±2.5 m between posts at x = −1 and 60 m, trunks every 1.2 m from
    /// x = 0 (the posts are never sighted here).
    fn map() -> (BlockMap, Vec<Vec2>) {
        rows_map(&[-2.5, 2.5], &[true, true])
    }

    /// Tree rows at `ys` between posts at x = −1 and 60 m, 50 trunks every 1.2 m from x = 0 in
    /// each; the map holds the trunks of the rows `mapped` marks. Returns the map and the true
    /// trunks of every row.
    fn rows_map(ys: &[f64], mapped: &[bool]) -> (BlockMap, Vec<Vec2>) {
        let mut m = BlockMap::straight_rows(ys, -1.0, 60.0, 0.01);
        let mut truth = Vec::new();
        for (&y, &in_map) in ys.iter().zip(mapped) {
            for k in 0..50 {
                let p = Vec2::new(k as f64 * SPACING_M, y);
                truth.push(p);
                if in_map {
                    m.trunks.push(MapTrunk {
                        position_m: [p.x, p.y],
                        row: None,
                    });
                }
            }
        }
        (m, truth)
    }

    #[test]
    fn trunks_the_map_assigns_to_no_row_are_not_used_when_it_assigns_any() {
        let (mut m, _) = map();
        let n = m.trunks.len();
        // Unassigned throughout: all are used.
        assert_eq!(localizer(&m, 10.0, 0.05).mapped_trunks(), n);
        // Assigned to their rows, with two clusters 0.7 m off a row that the map left out.
        for t in m.trunks.iter_mut() {
            t.row = Some(usize::from(t.position_m[1] > 0.0));
        }
        for x in [20.0, 30.0] {
            m.trunks.push(MapTrunk {
                position_m: [x, 3.2],
                row: None,
            });
        }
        assert_eq!(localizer(&m, 10.0, 0.05).mapped_trunks(), n);
    }

    /// The trunks within 8 m of the true pose (x, y, θ), in its vehicle frame.
    fn seen(truth: &[Vec2], pose: [f64; 3]) -> Vec<Vec2> {
        let (c, s) = (pose[2].cos(), pose[2].sin());
        truth
            .iter()
            .map(|t| t - Vec2::new(pose[0], pose[1]))
            .filter(|d| d.norm() < 8.0)
            .map(|d| Vec2::new(c * d.x + s * d.y, -s * d.x + c * d.y))
            .collect()
    }

    fn localizer(m: &BlockMap, x0: f64, sigma: f64) -> EkfLocalizer {
        let cfg = LocalizerConfig {
            distance_var_per_m: 1e-4,
            ..LocalizerConfig::default()
        };
        EkfLocalizer::new(m, cfg, PoseEstimate::new(x0, 0.0, 0.0, sigma, 0.01)).unwrap()
    }

    #[test]
    fn mapped_trunks_take_out_an_along_error() {
        let (m, truth) = map();
        // Estimate 0.3 m ahead of the truth, σ 0.15 m (3σ within half the 1.2 m spacing);
        // drive 30 m along the lane.
        let mut loc = localizer(&m, 10.3, 0.15);
        assert_eq!(loc.mapped_trunks(), 100);
        let mut applied = 0;
        for k in 1..=240 {
            loc.predict(0.125, 0.0).unwrap();
            let x = 10.0 + 0.125 * k as f64;
            applied += usize::from(
                loc.update_trunks(&seen(&truth, [x, 0.0, 0.0]))
                    .unwrap()
                    .applied,
            );
        }
        let err = loc.estimate().x - 40.0;
        assert!(err.abs() < 0.02, "along error {err}");
        // Once per metre driven.
        assert!((29..=31).contains(&applied), "{applied} updates");
    }

    /// Three tree rows at y = −2.5, 2.5 and 7.5 m (lanes 0 and 1 between them); the map holds
    /// the trunks of row 0 only.
    fn map_with_inner_rows_unmapped() -> (BlockMap, Vec<Vec2>) {
        rows_map(&[-2.5, 2.5, 7.5], &[true, false, false])
    }

    #[test]
    fn trunks_learned_from_one_lane_fix_the_along_error_in_the_next() {
        let (m, truth) = map_with_inner_rows_unmapped();
        // Only the lane's own two rows are seen (the mapped row 0 is out of view from lane 1).
        let beside = |pose: [f64; 3]| -> Vec<Vec2> {
            seen(&truth, pose)
                .into_iter()
                .filter(|l| l.y.abs() < 3.0)
                .collect()
        };
        let drive_lane_1 = |loc: &mut EkfLocalizer| {
            loc.reinitialize(PoseEstimate::new(10.3, 5.0, 0.0, 0.1, 0.01))
                .unwrap();
            for k in 1..=240 {
                loc.predict(0.125, 0.0).unwrap();
                loc.update_trunks(&beside([10.0 + 0.125 * k as f64, 5.0, 0.0]))
                    .unwrap();
            }
            loc.estimate().x - 40.0
        };
        for learn in [true, false] {
            let cfg = LocalizerConfig {
                distance_var_per_m: 1e-4,
                learn_trunks: learn,
                ..LocalizerConfig::default()
            };
            // Lane 0, well localized: row 0 is mapped, row 1 is learned.
            let mut loc =
                EkfLocalizer::new(&m, cfg, PoseEstimate::new(5.0, 0.0, 0.0, 0.02, 0.005)).unwrap();
            for k in 1..=280 {
                loc.predict(0.125, 0.0).unwrap();
                loc.update_trunks(&beside([5.0 + 0.125 * k as f64, 0.0, 0.0]))
                    .unwrap();
            }
            if learn {
                // Row 1's trees from x = 0 to about 47 m (seen up to 8 m ahead).
                assert!(
                    (38..=41).contains(&loc.learned_trunks()),
                    "{} learned",
                    loc.learned_trunks()
                );
            } else {
                assert_eq!(loc.learned_trunks(), 0);
            }
            // Lane 1, 0.3 m ahead: only row 1's learned trunks can take the error out.
            let err = drive_lane_1(&mut loc);
            if learn {
                assert!(
                    err.abs() < 0.05,
                    "along error {err} with the learned trunks"
                );
            } else {
                assert!((err - 0.3).abs() < 0.01, "along error {err} without");
            }
        }
    }

    #[test]
    fn a_learned_trunk_is_not_used_in_the_lane_it_was_learned_in() {
        let (m, truth) = map_with_inner_rows_unmapped();
        let cfg = LocalizerConfig {
            distance_var_per_m: 1e-4,
            // Nothing corrects the pose here: keep it certain enough to learn the whole lane.
            lateral_var_per_m: 1e-7,
            heading_var_per_m: 1e-8,
            ..LocalizerConfig::default()
        };
        let beside = |pose: [f64; 3]| -> Vec<Vec2> {
            seen(&truth, pose)
                .into_iter()
                .filter(|l| l.y.abs() < 3.0)
                .collect()
        };
        // Lane 1's rows are both unmapped: the drive learns them and uses none of them.
        let mut loc =
            EkfLocalizer::new(&m, cfg, PoseEstimate::new(10.3, 5.0, 0.0, 0.1, 0.001)).unwrap();
        let mut applied = 0;
        for k in 1..=240 {
            loc.predict(0.125, 0.0).unwrap();
            applied += usize::from(
                loc.update_trunks(&beside([10.0 + 0.125 * k as f64, 5.0, 0.0]))
                    .unwrap()
                    .applied,
            );
        }
        assert_eq!(applied, 0);
        assert!(
            loc.learned_trunks() > 60,
            "{} learned",
            loc.learned_trunks()
        );
    }

    #[test]
    fn the_row_line_offsets_measure_sightings_beside_the_lane_from_their_row() {
        let (m, _) = map();
        let loc = localizer(&m, 10.0, 0.05);
        let off = loc
            .row_line_offsets(&[
                Vec2::new(3.0, 3.1),
                Vec2::new(1.0, -2.1),
                Vec2::new(2.0, 0.5),
                Vec2::new(2.0, 6.0),
            ])
            .unwrap();
        // σ 0.05 m across and 0.01 rad: 3·√(0.05² + (0.01·x)²) comes off each offset.
        let three_sigma = |x: f64| 3.0 * (0.05f64.powi(2) + (0.01 * x).powi(2)).sqrt();
        assert!(
            (off[0].unwrap() - (0.6 - three_sigma(3.0))).abs() < 1e-9,
            "{off:?}"
        );
        assert!(
            (off[1].unwrap() - (0.4 - three_sigma(1.0))).abs() < 1e-9,
            "{off:?}"
        );
        let near_line = loc.row_line_offsets(&[Vec2::new(3.0, 2.6)]).unwrap();
        assert_eq!(
            near_line,
            vec![Some(0.0)],
            "within what the pose's covariance explains"
        );
        assert_eq!(
            (off[2], off[3]),
            (None, None),
            "on the driving line, beyond the lane's rows"
        );
        let outside = localizer(&m, -5.0, 0.05);
        assert_eq!(
            outside.row_line_offsets(&[Vec2::new(3.0, 2.5)]),
            None,
            "in the headland"
        );
    }

    /// Two tree rows at y = ±2.5 m as in [`map`], but as trees stand: each a few centimetres
    /// off its site along the row, and one site in thirteen empty.
    fn irregular_map() -> (BlockMap, Vec<Vec2>) {
        let mut m = BlockMap::straight_rows(&[-2.5, 2.5], -1.0, 60.0, 0.01);
        let mut truth = Vec::new();
        for y in [-2.5f64, 2.5] {
            for k in (0..50).filter(|k| k % 13 != 5) {
                let p = Vec2::new(k as f64 * SPACING_M + 0.05 * (1.7 * k as f64 + y).sin(), y);
                truth.push(p);
                m.trunks.push(MapTrunk {
                    position_m: [p.x, p.y],
                    row: None,
                });
            }
        }
        (m, truth)
    }

    #[test]
    fn the_line_of_trunks_as_a_whole_fixes_a_pose_too_uncertain_for_the_nearest_tree() {
        let (m, truth) = irregular_map();
        // 0.4 m ahead with σ 0.3 m: three σ exceed half the spacing, so no single trunk can be
        // told from its neighbour, but the line's pattern of trunks can.
        let mut loc = localizer(&m, 20.4, 0.3);
        let mut shifts = Vec::new();
        for k in 1..=80 {
            loc.predict(0.125, 0.0).unwrap();
            let u = loc
                .update_trunks(&seen(&truth, [20.0 + 0.125 * k as f64, 0.0, 0.0]))
                .unwrap();
            if let Some(t) = u.shift_m.filter(|_| u.applied) {
                shifts.push(t);
            }
        }
        let err = loc.estimate().x - 30.0;
        assert!(err.abs() < 0.03, "along error {err}");
        // The first fix came from the line as a whole and slid the pose back about 0.4 m.
        assert!(
            shifts.first().is_some_and(|t| (t + 0.4).abs() < 0.1),
            "{shifts:?}"
        );
    }

    #[test]
    fn half_a_tree_spacing_off_is_not_pulled_onto_the_neighbouring_tree() {
        let (m, truth) = map();
        // 0.6 m ahead, half the spacing: every sighting is as near the next tree as its own.
        // With σ 0.5 m the position is too uncertain to tell the trees apart, and these rows
        // are perfectly periodic, so neither can the line as a whole: no update.
        let mut loc = localizer(&m, 20.6, 0.5);
        let mut applied = 0;
        for k in 1..=50 {
            loc.predict(0.1, 0.0).unwrap();
            applied += usize::from(
                loc.update_trunks(&seen(&truth, [20.0 + 0.1 * k as f64, 0.0, 0.0]))
                    .unwrap()
                    .applied,
            );
        }
        assert_eq!(applied, 0, "updates between two equally likely trees");
        let err = loc.estimate().x - 25.0;
        assert!(
            err.abs() < 0.7,
            "along error {err}: the estimate was pulled a whole tree off"
        );
        // Told it is within 0.1 m while 0.6 m off (overconfident), it must still not settle on
        // the neighbouring tree: the gate rejects sightings that fit no tree well.
        let mut loc = localizer(&m, 20.6, 0.1);
        for k in 1..=50 {
            loc.predict(0.1, 0.0).unwrap();
            loc.update_trunks(&seen(&truth, [20.0 + 0.1 * k as f64, 0.0, 0.0]))
                .unwrap();
        }
        let err = loc.estimate().x - 25.0;
        assert!(
            err.abs() < 0.7,
            "along error {err}: the overconfident estimate was pulled a whole tree off"
        );
    }

    #[test]
    fn no_trunks_or_no_driving_changes_nothing() {
        let (mut m, truth) = map();
        let mut loc = localizer(&m, 10.3, 0.15);
        loc.predict(1.0, 0.0).unwrap();
        assert!(
            loc.update_trunks(&seen(&truth, [11.0, 0.0, 0.0]))
                .unwrap()
                .applied
        );
        let before = loc.estimate();
        assert!(
            !loc.update_trunks(&seen(&truth, [11.0, 0.0, 0.0]))
                .unwrap()
                .applied,
            "a second update without driving"
        );
        assert_eq!(loc.estimate(), before);
        m.trunks.clear();
        let mut plain = localizer(&m, 10.3, 0.15);
        plain.predict(1.0, 0.0).unwrap();
        let before = plain.estimate();
        assert!(
            !plain
                .update_trunks(&seen(&truth, [11.0, 0.0, 0.0]))
                .unwrap()
                .applied
        );
        assert_eq!(plain.estimate(), before);
    }

    #[test]
    fn bad_input_names_the_sighting_and_the_map_trunk() {
        let (mut m, _) = map();
        let mut loc = localizer(&m, 0.0, 0.2);
        let e = loc
            .update_trunks(&[Vec2::new(1.0, 2.0), Vec2::new(f64::NAN, 0.0)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("trunk[1].x"), "{e}");
        m.trunks[3].position_m[1] = f64::INFINITY;
        let cfg = LocalizerConfig::default();
        let e = EkfLocalizer::new(&m, cfg, PoseEstimate::new(0.0, 0.0, 0.0, 0.1, 0.01))
            .unwrap_err()
            .to_string();
        assert!(e.contains("trunks[3]"), "{e}");
    }
}
