//! Trunks learned on the drive: the trunks of the inner rows, which the mapping drive round the
//! block does not see, placed in the map frame from the coverage drive's own sightings in one
//! lane and used as point landmarks from the next lane over.
//!
//! The map holds the trunks of the outer rows along their whole length but those of the inner
//! rows only near the headlands (`trunk_fix`). In a lane between two inner rows nothing then
//! measures the position along the lane between the row ends, and its error grows with the
//! distance from the last post (the encoder's slip, less the grade-slip model). Each inner row is seen from both its
//! lanes, though, and the coverage route drives them at different times (one after the other,
//! or with a skip-row turn two or three lanes apart). So, while the pose is certain enough for
//! trunk updates (three σ within half the tree spacing), each trunk sighting beside the lane
//! (the two rows either side) that no mapped trunk explains is placed in the map frame at
//! q = p + R(θ)·l, with covariance J·P·Jᵀ, J = [I₂ | ∂R(θ)/∂θ·l], and merged with the earlier
//! sightings of that trunk from the same lane. From any other lane the trunk is then a point
//! landmark like a mapped one, with its own covariance in place of the map's σ.
//!
//! The sightings of one lane share that lane's pose error: a learned trunk's covariance is the
//! mean of its sightings' pose covariances (not their fusion), plus the sighting noise over
//! their number, and the trunks of one scan line are fused with their mean covariance common
//! to all of them (as `trunk_fix` does with the map's σ). A trunk is never used from the lane
//! it was learned in: there it would only hand the filter its own estimate back.
//!
//! Known limits: the learned trunk carries the error the pose had in its lane, so the error of
//! the first inner lane driven is handed on to its neighbours (bounded by the posts at each
//! lane's ends, which fix both). The cross-correlation between that error and the current pose
//! (both fixed by the same row-end posts) is not kept, which makes the fusion slightly
//! overconfident. With no trunks in the map (a paper-method map) nothing is learned: the tree
//! spacing that guards the association comes from the mapped trunks.

use nalgebra::{Matrix2, Vector2};

use super::cell_grid::CellGrid;

/// Sightings farther than this to the side of the vehicle are not of the lane's own two rows
/// (m): those stand at 2.5 m either side of a 5 m lane; the ones beyond are seen at a longer
/// lever arm (the heading error moves them further along) and are not learned.
pub const BESIDE_LANE_MAX_M: f64 = 4.0;
/// Sightings nearer than this to the line of travel are something on the driving line (an
/// obstacle, ground rising into the trunk band), not a trunk beside the lane (m).
pub const BESIDE_LANE_MIN_M: f64 = 1.0;
/// Sightings of one lane within this of a learned trunk are that trunk (m): a quarter of the
/// usual 1.2 m tree spacing.
pub const LEARN_MERGE_M: f64 = 0.3;
/// Fewest sightings before a learned trunk is used.
pub const LEARN_MIN_SIGHTINGS: usize = 3;
/// Most trunks learned; beyond it nothing new is added (a block of 1 000 trees learns about
/// 2 000: each inner-row tree once from each of its two lanes).
pub const LEARN_MAX_TRUNKS: usize = 20_000;

/// One learned trunk: its sightings from one lane.
#[derive(Debug, Clone)]
struct Learned {
    sum: Vector2<f64>,
    cov_sum: Matrix2<f64>,
    n: usize,
    lane: usize,
}

/// The trunks learned so far, indexed by grid cell.
#[derive(Debug, Clone, Default)]
pub(super) struct LearnedTrunks {
    items: Vec<Learned>,
    cells: CellGrid,
}

impl LearnedTrunks {
    /// Number of learned trunks with enough sightings to be used.
    pub(super) fn usable(&self) -> usize {
        self.items
            .iter()
            .filter(|t| t.n >= LEARN_MIN_SIGHTINGS)
            .count()
    }

    fn near(&self, p: &Vector2<f64>) -> impl Iterator<Item = usize> + '_ {
        self.cells.near(p)
    }

    /// Adds a sighting at `q` (map frame) with pose-derived covariance `cov`, seen from
    /// `lane`: merged into that lane's trunk within [`LEARN_MERGE_M`], else a new trunk.
    pub(super) fn observe(&mut self, q: Vector2<f64>, cov: Matrix2<f64>, lane: usize) {
        let nearest = self
            .near(&q)
            .filter(|&k| self.items[k].lane == lane)
            .map(|k| (k, (self.items[k].sum / self.items[k].n as f64 - q).norm()))
            .filter(|&(_, d)| d < LEARN_MERGE_M)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        match nearest {
            Some((k, _)) => {
                let t = &mut self.items[k];
                t.sum += q;
                t.cov_sum += cov;
                t.n += 1;
            }
            None if self.items.len() < LEARN_MAX_TRUNKS => {
                self.cells.insert(&q, self.items.len());
                self.items.push(Learned {
                    sum: q,
                    cov_sum: cov,
                    n: 1,
                    lane,
                });
            }
            None => {}
        }
    }

    /// The usable trunks near `q` learned from a lane other than `lane`: (position,
    /// covariance with the sighting noise `r` over their number).
    pub(super) fn candidates(
        &self,
        q: &Vector2<f64>,
        lane: Option<usize>,
        r: Matrix2<f64>,
    ) -> impl Iterator<Item = (Vector2<f64>, Matrix2<f64>)> + '_ {
        self.near(q)
            .map(|k| &self.items[k])
            .filter(move |t| t.n >= LEARN_MIN_SIGHTINGS && Some(t.lane) != lane)
            .map(move |t| {
                let n = t.n as f64;
                (t.sum / n, (t.cov_sum + r) / n)
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sightings_from_one_lane_merge_and_are_used_only_from_another() {
        let mut l = LearnedTrunks::default();
        let cov = Matrix2::identity() * 0.01;
        for k in 0..3 {
            l.observe(Vector2::new(10.0 + 0.01 * k as f64, 2.5), cov, 1);
        }
        // The next tree, and the same tree seen from the other lane: kept apart.
        l.observe(Vector2::new(11.2, 2.5), cov, 1);
        l.observe(Vector2::new(10.02, 2.52), cov, 2);
        assert_eq!(l.items.len(), 3);
        assert_eq!(l.usable(), 1);
        let r = Matrix2::identity() * 9e-4;
        let q = Vector2::new(10.0, 2.4);
        assert_eq!(
            l.candidates(&q, Some(1), r).count(),
            0,
            "never from its own lane"
        );
        let got: Vec<_> = l.candidates(&q, Some(2), r).collect();
        assert_eq!(got.len(), 1);
        assert!((got[0].0 - Vector2::new(10.01, 2.5)).norm() < 1e-12);
        // The lane's pose error is shared by the sightings: the mean, not the fusion.
        assert!((got[0].1 - (cov + r / 3.0)).norm() < 1e-12, "{}", got[0].1);
        assert_eq!(l.candidates(&q, None, r).count(), 1);
    }
}
