//! Distance to the nearest obstacle anywhere in the plane, from a costmap's per-cell distance
//! transform: bilinear between cell centres, and outside the grid the distance at its edge less
//! the distance past the edge, so the edge of the map acts as a wall. The local planner's
//! obstacle and costmap terms read it; it is continuous, so their numerical derivatives are
//! well defined.

use orchard_core::Vec2;

use crate::costmap::Costmap;

/// Obstacle distance field over a costmap.
#[derive(Debug, Clone)]
pub struct DistanceField<'a> {
    map: &'a Costmap,
    /// Distance used where the grid holds no obstacle at all (m).
    far_m: f64,
}

impl<'a> DistanceField<'a> {
    /// The field of `map`'s occupied cells.
    pub fn new(map: &'a Costmap) -> Self {
        let g = map.geometry;
        let far_m = (g.width.max(g.height) as f64 + 1.0) * g.resolution_m;
        DistanceField { map, far_m }
    }

    /// The costmap the field was made from.
    pub fn costmap(&self) -> &Costmap {
        self.map
    }

    /// Distance (m) from `p` to the nearest occupied cell centre, negative past the grid's edge
    /// by as much as `p` lies outside it.
    pub fn distance(&self, p: Vec2) -> f64 {
        let g = self.map.geometry;
        let r = g.resolution_m;
        // Continuous cell coordinates, 0 at the first cell's centre.
        let u = (p.x - g.origin.x) / r - 0.5;
        let v = (p.y - g.origin.y) / r - 0.5;
        let (wmax, hmax) = ((g.width - 1) as f64, (g.height - 1) as f64);
        let (uc, vc) = (u.clamp(0.0, wmax), v.clamp(0.0, hmax));
        let outside = ((u - uc).powi(2) + (v - vc).powi(2)).sqrt() * r;
        let (x0, y0) = (uc.floor() as usize, vc.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(g.width - 1), (y0 + 1).min(g.height - 1));
        let (fx, fy) = (uc - x0 as f64, vc - y0 as f64);
        let d = |x: usize, y: usize| {
            let d = self.map.distance_m[g.index(x, y)];
            if d.is_finite() {
                d.min(self.far_m)
            } else {
                self.far_m
            }
        };
        let top = d(x0, y0) * (1.0 - fx) + d(x1, y0) * fx;
        let bottom = d(x0, y1) * (1.0 - fx) + d(x1, y1) * fx;
        top * (1.0 - fy) + bottom * fy - outside
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::costmap::InflationParams;
    use orchard_perception::grid::{GridGeometry, OccupancyGrid, FREE, OCCUPIED};

    fn one_post() -> Costmap {
        let (w, h) = (41, 41);
        let mut cells = vec![FREE; w * h];
        cells[20 * w + 20] = OCCUPIED;
        let grid = OccupancyGrid {
            geometry: GridGeometry {
                resolution_m: 0.1,
                origin: Vec2::new(-2.05, -2.05),
                width: w,
                height: h,
            },
            cells,
        };
        Costmap::inflate(&grid, &InflationParams::paper(0.2)).unwrap()
    }

    #[test]
    fn distance_is_euclidean_at_cell_centres_and_continuous_between() {
        let map = one_post();
        let f = DistanceField::new(&map);
        assert!(f.distance(Vec2::new(0.0, 0.0)).abs() < 1e-9);
        assert!((f.distance(Vec2::new(1.0, 0.0)) - 1.0).abs() < 1e-9);
        assert!((f.distance(Vec2::new(0.3, 0.4)) - 0.5).abs() < 1e-9);
        // Between centres the interpolation stays within a cell's diagonal of the truth.
        let p = Vec2::new(0.73, -0.61);
        assert!((f.distance(p) - p.norm()).abs() < 0.05);
        let (a, b) = (f.distance(p), f.distance(p + Vec2::new(1e-6, 0.0)));
        assert!((a - b).abs() < 1e-5);
    }

    #[test]
    fn the_edge_of_the_map_is_a_wall() {
        let map = one_post();
        let f = DistanceField::new(&map);
        let inside = f.distance(Vec2::new(2.0, 0.0));
        let outside = f.distance(Vec2::new(2.5, 0.0));
        assert!(outside < inside - 0.4, "{inside} {outside}");
        assert!(f.distance(Vec2::new(10.0, 0.0)) < 0.0);
    }
}
