//! Everything the vehicle must not touch — trunks, posts and reflectors — as plan-view shapes
//! on a coarse grid, for the clearance statistic and collision detection against the vehicle
//! footprint.
//!
//! Clearance of a circle (c, r): d(footprint, c) − r. Only shapes in the 3 × 3 grid cells
//! around the footprint's centre are looked at (4 m cells), so clearances beyond about 2 m are
//! +∞ or an upper bound; overlaps are always found.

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
}

#[derive(Debug, Clone)]
enum Footprint {
    Circle { center: Vec2, radius: f64 },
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

impl Obstacles {
    /// Every trunk, post, reflector and placed obstacle of `world`.
    pub fn new(world: &World) -> Self {
        let mut items = Vec::new();
        for (i, t) in world.trees.iter().enumerate() {
            items.push((Struck::Trunk(i), Footprint::Circle { center: Vec2::from(t.world), radius: t.trunk_radius }));
        }
        for (i, l) in world.landmarks.iter().enumerate() {
            items.push((Struck::Post(i), Footprint::Circle { center: Vec2::from(l.world), radius: world.config.landmarks.post_radius_m }));
        }
        for (i, r) in world.reflectors.iter().enumerate() {
            let radius = world.config.landmarks.extra_reflectors[i].radius_m;
            items.push((Struck::Reflector(i), Footprint::Circle { center: Vec2::from(r.world), radius }));
        }
        let mut buckets: BTreeMap<(i64, i64), Vec<usize>> = BTreeMap::new();
        for (k, (_, shape)) in items.iter().enumerate() {
            let c = match shape {
                Footprint::Circle { center, .. } => *center,
            };
            buckets.entry(cell_of(c)).or_default().push(k);
        }
        Obstacles { items, buckets }
    }

    /// Clearance of the footprint `fp` (corners in order, as [`crate::vehicle::Vehicle::footprint`])
    /// to the nearest shape (m, negative inside a circle); every shape it overlaps is pushed
    /// onto `touching`.
    pub fn check(&self, fp: &[Vec2; 4], touching: &mut Vec<Struck>) -> f64 {
        let (ci, cj) = cell_of((fp[0] + fp[2]) * 0.5);
        let mut best = f64::INFINITY;
        for di in -1..=1 {
            for dj in -1..=1 {
                let Some(b) = self.buckets.get(&(ci + di, cj + dj)) else { continue };
                for &k in b {
                    let (what, shape) = &self.items[k];
                    let (d, overlap) = match shape {
                        Footprint::Circle { center, radius } => {
                            let d = footprint_distance(fp, *center) - radius;
                            (d, d < 0.0)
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
