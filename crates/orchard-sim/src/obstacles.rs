//! Everything the vehicle must not touch — trunks, posts, reflectors and the world's placed
//! obstacles (people, bins, fallen posts) — as plan-view shapes on a coarse grid, for the
//! clearance statistic and collision detection against the vehicle footprint.
//!
//! Clearance of a circle (c, r): d(footprint, c) − r; of a box: the distance between the two
//! convex quadrilaterals (0 when they overlap). Only shapes in the 3 × 3 grid cells around the
//! footprint's centre are looked at (4 m cells), so clearances beyond about 1.5 m are +∞ or an
//! upper bound; overlaps are always found.

use std::collections::BTreeMap;

use orchard_core::Vec2;
use orchard_world::World;
use serde::Serialize;

use crate::vehicle::footprint_distance;

/// Grid cell of the index (m).
const CELL_M: f64 = 4.0;

/// What the footprint came near or touched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(tag = "type", content = "index", rename_all = "snake_case")]
pub enum Struck {
    /// Trunk of tree `i` (index into `World::trees`).
    Trunk(usize),
    /// Landmark post `i` (index into `World::landmarks`).
    Post(usize),
    /// False reflector `i` (index into `World::reflectors`).
    Reflector(usize),
    /// Placed obstacle `i` (index into `World::obstacles`).
    Obstacle(usize),
}

#[derive(Debug, Clone)]
enum Footprint {
    Circle { center: Vec2, radius: f64 },
    Quad([Vec2; 4]),
}

/// The shapes, bucketed on a coarse grid.
#[derive(Debug, Clone)]
pub struct Obstacles {
    items: Vec<(Struck, Footprint)>,
    buckets: BTreeMap<(i64, i64), Vec<usize>>,
}

fn cell_of(p: Vec2) -> (i64, i64) {
    ((p.x / CELL_M).floor() as i64, (p.y / CELL_M).floor() as i64)
}

/// Whether two convex quadrilaterals overlap (separating-axis test on their edge normals).
fn quads_overlap(a: &[Vec2; 4], b: &[Vec2; 4]) -> bool {
    for poly in [a, b] {
        for k in 0..4 {
            let e = poly[(k + 1) % 4] - poly[k];
            let n = Vec2::new(-e.y, e.x);
            let (mut a_lo, mut a_hi) = (f64::INFINITY, f64::NEG_INFINITY);
            let (mut b_lo, mut b_hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for p in a {
                let d = n.dot(p);
                a_lo = a_lo.min(d);
                a_hi = a_hi.max(d);
            }
            for p in b {
                let d = n.dot(p);
                b_lo = b_lo.min(d);
                b_hi = b_hi.max(d);
            }
            if a_hi < b_lo || b_hi < a_lo {
                return false;
            }
        }
    }
    true
}

/// Distance between two convex quadrilaterals, 0 when they overlap.
fn quad_distance(a: &[Vec2; 4], b: &[Vec2; 4]) -> f64 {
    if quads_overlap(a, b) {
        return 0.0;
    }
    let ab = b
        .iter()
        .map(|p| footprint_distance(a, *p))
        .fold(f64::INFINITY, f64::min);
    let ba = a
        .iter()
        .map(|p| footprint_distance(b, *p))
        .fold(f64::INFINITY, f64::min);
    ab.min(ba)
}

impl Obstacles {
    /// Every trunk, post, reflector and placed obstacle of `world`.
    pub fn new(world: &World) -> Self {
        let mut items = Vec::new();
        for (i, t) in world.trees.iter().enumerate() {
            items.push((
                Struck::Trunk(i),
                Footprint::Circle {
                    center: Vec2::from(t.world),
                    radius: t.trunk_radius,
                },
            ));
        }
        for (i, l) in world.landmarks.iter().enumerate() {
            items.push((
                Struck::Post(i),
                Footprint::Circle {
                    center: Vec2::from(l.world),
                    radius: world.config.landmarks.post_radius_m,
                },
            ));
        }
        for (i, r) in world.reflectors.iter().enumerate() {
            let radius = world.config.landmarks.extra_reflectors[i].radius_m;
            items.push((
                Struck::Reflector(i),
                Footprint::Circle {
                    center: Vec2::from(r.world),
                    radius,
                },
            ));
        }
        for (i, o) in world.obstacles.iter().enumerate() {
            let shape = match o.footprint {
                orchard_world::ObstacleFootprint::Circle { center, radius } => Footprint::Circle {
                    center: Vec2::from(center),
                    radius,
                },
                orchard_world::ObstacleFootprint::Box { corners } => {
                    Footprint::Quad(corners.map(Vec2::from))
                }
            };
            items.push((Struck::Obstacle(i), shape));
        }
        let mut buckets: BTreeMap<(i64, i64), Vec<usize>> = BTreeMap::new();
        for (k, (_, shape)) in items.iter().enumerate() {
            match shape {
                Footprint::Circle { center, .. } => {
                    buckets.entry(cell_of(*center)).or_default().push(k)
                }
                // A box goes into every cell its bounding rectangle touches, so a large one is
                // found wherever the footprint meets it.
                Footprint::Quad(q) => {
                    let (lo, hi) = q
                        .iter()
                        .fold((q[0], q[0]), |(lo, hi), p| (lo.inf(p), hi.sup(p)));
                    let ((i0, j0), (i1, j1)) = (cell_of(lo), cell_of(hi));
                    for i in i0..=i1 {
                        for j in j0..=j1 {
                            buckets.entry((i, j)).or_default().push(k);
                        }
                    }
                }
            }
        }
        Obstacles { items, buckets }
    }

    /// Clearance of the footprint `fp` (corners in order, as [`crate::vehicle::Vehicle::footprint`])
    /// to the nearest shape (m, negative inside a circle); every shape it overlaps is pushed
    /// onto `touching` (a large box possibly more than once).
    pub fn check(&self, fp: &[Vec2; 4], touching: &mut Vec<Struck>) -> f64 {
        let (ci, cj) = cell_of((fp[0] + fp[2]) * 0.5);
        let mut best = f64::INFINITY;
        for di in -1..=1 {
            for dj in -1..=1 {
                let Some(b) = self.buckets.get(&(ci + di, cj + dj)) else {
                    continue;
                };
                for &k in b {
                    let (what, shape) = &self.items[k];
                    let (d, overlap) = match shape {
                        Footprint::Circle { center, radius } => {
                            let d = footprint_distance(fp, *center) - radius;
                            (d, d < 0.0)
                        }
                        Footprint::Quad(q) => {
                            let overlap = quads_overlap(fp, q);
                            (if overlap { 0.0 } else { quad_distance(fp, q) }, overlap)
                        }
                    };
                    best = best.min(d);
                    if overlap {
                        touching.push(*what);
                    }
                }
            }
        }
        best
    }

    /// Clearance of the footprint `fp` to the nearest shape (m).
    pub fn clearance(&self, fp: &[Vec2; 4]) -> f64 {
        self.check(fp, &mut Vec::new())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(c: Vec2, h: f64) -> [Vec2; 4] {
        [
            c + Vec2::new(-h, h),
            c + Vec2::new(-h, -h),
            c + Vec2::new(h, -h),
            c + Vec2::new(h, h),
        ]
    }

    #[test]
    fn quads_overlap_when_they_share_area_and_are_apart_otherwise() {
        let a = square(Vec2::zeros(), 1.0);
        assert!(quads_overlap(&a, &square(Vec2::new(1.5, 0.5), 1.0)));
        assert!(!quads_overlap(&a, &square(Vec2::new(3.0, 0.0), 0.5)));
        assert!((quad_distance(&a, &square(Vec2::new(3.0, 0.0), 0.5)) - 1.5).abs() < 1e-12);
        // Rotated by 45°, corner first: separated along the diagonal.
        let d = std::f64::consts::FRAC_1_SQRT_2;
        let diamond = [
            Vec2::new(3.0, 0.0),
            Vec2::new(3.0 + d, -d),
            Vec2::new(3.0 + 2.0 * d, 0.0),
            Vec2::new(3.0 + d, d),
        ];
        assert!((quad_distance(&a, &diamond) - 2.0).abs() < 1e-12);
    }
}
