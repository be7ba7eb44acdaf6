//! A* global planner on a costmap (second paper, "Navigation path planning", Equation (7):
//! f(n) = g(n) + h(n), g the accumulated cost from the start, h the Euclidean distance to the
//! goal).
//!
//! The search is 8-connected over the costmap's cells. A step of length ℓ (one cell or √2
//! cells) into a cell of cost c costs ℓ·(1 + w·c/252), the `costmap_2d` cost read as a
//! per-metre penalty with weight w ([`PlannerParams::cost_weight`]); cells at or above
//! [`INSCRIBED`] cannot be entered, nor can unknown ones unless allowed (the start cell excepted:
//! the vehicle stands there, where a lidar mounted ahead of it may never have looked). As every step costs at
//! least its length, the Euclidean h never overestimates and the path found is the cheapest.
//! A diagonal step may not cut the corner of a blocked cell. The search itself is the
//! `pathfinding` crate's A*.

use orchard_core::Vec2;
use ordered_float::OrderedFloat;
use pathfinding::prelude::astar;

use crate::costmap::{Costmap, INSCRIBED, NO_INFORMATION};

/// Planner settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerParams {
    /// Weight w of a cell's cost against distance.
    pub cost_weight: f64,
    /// Unknown cells may be crossed (at the cost of a free cell).
    pub allow_unknown: bool,
}

impl Default for PlannerParams {
    fn default() -> Self {
        PlannerParams {
            cost_weight: 3.0,
            allow_unknown: false,
        }
    }
}

/// Why no path was planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The start or the goal lies outside the costmap.
    #[error("the {which} ({x:.2}, {y:.2}) m is outside the costmap")]
    Outside {
        /// "start" or "goal".
        which: &'static str,
        /// x (m).
        x: f64,
        /// y (m).
        y: f64,
    },
    /// The start or the goal is in a cell the vehicle cannot stand in.
    #[error("the {which} ({x:.2}, {y:.2}) m is in a blocked cell (cost {cost})")]
    Blocked {
        /// "start" or "goal".
        which: &'static str,
        /// x (m).
        x: f64,
        /// y (m).
        y: f64,
        /// The cell's cost.
        cost: u8,
    },
    /// The goal cannot be reached from the start.
    #[error("no path: the goal cannot be reached from the start ({expanded} cells searched)")]
    NoPath {
        /// Cells expanded before the search ran out.
        expanded: usize,
    },
}

/// A planned path.
#[derive(Debug, Clone, PartialEq)]
pub struct GridPath {
    /// Cell centres from start to goal (m).
    pub points: Vec<Vec2>,
    /// Length along the cell centres (m).
    pub length_m: f64,
    /// The path's total cost g at the goal.
    pub cost: f64,
    /// Cells expanded.
    pub expanded: usize,
    /// Smallest distance from a path cell to an obstacle (m).
    pub min_clearance_m: f64,
}

/// The eight neighbours of a cell.
pub(crate) const STEPS: [(i64, i64); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (1, -1),
    (-1, 1),
    (-1, -1),
];

fn passable(cost: u8, p: &PlannerParams) -> bool {
    if cost == NO_INFORMATION {
        p.allow_unknown
    } else {
        cost < INSCRIBED
    }
}

/// Plans the cheapest 8-connected path from `start` to `goal` (world metres).
pub fn plan(
    map: &Costmap,
    start: Vec2,
    goal: Vec2,
    params: &PlannerParams,
) -> Result<GridPath, PlanError> {
    let locate = |which: &'static str, p: Vec2| -> Result<(usize, usize), PlanError> {
        let c = map.geometry.cell_of(p).ok_or(PlanError::Outside {
            which,
            x: p.x,
            y: p.y,
        })?;
        let cost = map.cost(c.0, c.1);
        // The vehicle stands on its start: unknown there only means the sensor never saw it.
        let standing = which == "start" && cost == NO_INFORMATION;
        if !standing && !passable(cost, params) {
            return Err(PlanError::Blocked {
                which,
                x: p.x,
                y: p.y,
                cost,
            });
        }
        Ok(c)
    };
    let s = locate("start", start)?;
    let t = locate("goal", goal)?;
    let geo = map.geometry;
    let (w, h) = (geo.width, geo.height);
    let idx = |x: usize, y: usize| geo.index(x, y);
    let r = geo.resolution_m;
    let heuristic = |x: usize, y: usize| {
        let (dx, dy) = (x as f64 - t.0 as f64, y as f64 - t.1 as f64);
        (dx * dx + dy * dy).sqrt() * r
    };
    let step_cost = |cost: u8| {
        let c = if cost == NO_INFORMATION { 0 } else { cost };
        1.0 + params.cost_weight * c as f64 / 252.0
    };
    let goal_cell = idx(t.0, t.1);
    let expanded = std::cell::Cell::new(0usize);
    let successors = |&cell: &usize| {
        expanded.set(expanded.get() + 1);
        let (cx, cy) = ((cell % w) as i64, (cell / w) as i64);
        let mut out = Vec::with_capacity(8);
        for (dx, dy) in STEPS {
            let (nx, ny) = (cx + dx, cy + dy);
            if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                continue;
            }
            let (nx, ny) = (nx as usize, ny as usize);
            let n = idx(nx, ny);
            if !passable(map.costs[n], params) {
                continue;
            }
            let diagonal = dx != 0 && dy != 0;
            if diagonal
                && (!passable(map.costs[idx(nx, cy as usize)], params)
                    || !passable(map.costs[idx(cx as usize, ny)], params))
            {
                continue;
            }
            let len = if diagonal {
                std::f64::consts::SQRT_2 * r
            } else {
                r
            };
            out.push((n, OrderedFloat(len * step_cost(map.costs[n]))));
        }
        out
    };
    let found = astar(
        &idx(s.0, s.1),
        successors,
        |&c| OrderedFloat(heuristic(c % w, c / w)),
        |&c| c == goal_cell,
    );
    let expanded = expanded.get();
    let Some((cells, OrderedFloat(cost))) = found else {
        return Err(PlanError::NoPath { expanded });
    };
    let points: Vec<Vec2> = cells.iter().map(|&c| geo.center(c % w, c / w)).collect();
    let length_m = points.windows(2).map(|p| (p[1] - p[0]).norm()).sum();
    let min_clearance_m = cells
        .iter()
        .map(|&c| map.distance_m[c])
        .fold(f64::INFINITY, f64::min);
    Ok(GridPath {
        points,
        length_m,
        cost,
        expanded,
        min_clearance_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::costmap::InflationParams;
    use orchard_perception::grid::{GridGeometry, OccupancyGrid, FREE, OCCUPIED, UNKNOWN};

    fn grid(w: usize, h: usize, occupied: impl Fn(usize, usize) -> bool) -> OccupancyGrid {
        let mut cells = vec![FREE; w * h];
        for y in 0..h {
            for x in 0..w {
                if occupied(x, y) {
                    cells[y * w + x] = OCCUPIED;
                }
            }
        }
        OccupancyGrid {
            geometry: GridGeometry {
                resolution_m: 0.1,
                origin: Vec2::zeros(),
                width: w,
                height: h,
            },
            cells,
        }
    }

    fn costmap(g: &OccupancyGrid) -> Costmap {
        Costmap::inflate(
            g,
            &InflationParams {
                inscribed_radius_m: 0.2,
                inflation_radius_m: 0.7,
                cost_scaling_factor: 10.0,
            },
        )
        .unwrap()
    }

    #[test]
    fn an_open_field_gives_the_straight_line() {
        let c = costmap(&grid(50, 30, |_, _| false));
        let p = plan(
            &c,
            Vec2::new(0.55, 1.55),
            Vec2::new(4.55, 1.55),
            &PlannerParams::default(),
        )
        .unwrap();
        assert!((p.length_m - 4.0).abs() < 1e-9, "{}", p.length_m);
        assert!((p.cost - 4.0).abs() < 1e-9);
        assert!(p.min_clearance_m.is_infinite());
    }

    #[test]
    fn the_path_goes_round_a_wall_through_its_gap_and_keeps_clear() {
        // A wall at x = 2.5 m with a 1.2 m gap at y = 0.4-1.6 m.
        let g = grid(50, 40, |x, y| x == 25 && !(4..16).contains(&y));
        let c = costmap(&g);
        let p = plan(
            &c,
            Vec2::new(0.55, 3.05),
            Vec2::new(4.55, 3.05),
            &PlannerParams::default(),
        )
        .unwrap();
        let crossing = p.points.iter().find(|q| (q.x - 2.55).abs() < 0.01).unwrap();
        assert!(
            (0.4..1.6).contains(&crossing.y),
            "through the gap: {crossing}"
        );
        assert!(p.min_clearance_m > 0.2, "outside the inscribed radius");
        // The cheapest path is no shorter than the straight line and not absurdly long.
        assert!(p.length_m > 4.0 && p.length_m < 9.0, "{}", p.length_m);
        // Every step is between neighbours.
        for w in p.points.windows(2) {
            assert!((w[1] - w[0]).norm() < 0.1 * 1.5);
        }
    }

    #[test]
    fn a_closed_wall_a_blocked_goal_and_a_point_outside_are_clear_errors() {
        let g = grid(30, 30, |x, _| x == 15);
        let c = costmap(&g);
        let e = plan(
            &c,
            Vec2::new(0.5, 1.5),
            Vec2::new(2.8, 1.5),
            &PlannerParams::default(),
        )
        .unwrap_err();
        assert!(matches!(e, PlanError::NoPath { .. }), "{e}");
        let e = plan(
            &c,
            Vec2::new(0.5, 1.5),
            Vec2::new(1.55, 1.5),
            &PlannerParams::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("goal"), "{e}");
        assert!(matches!(e, PlanError::Blocked { .. }));
        let e = plan(
            &c,
            Vec2::new(-1.0, 1.5),
            Vec2::new(0.5, 1.5),
            &PlannerParams::default(),
        )
        .unwrap_err();
        assert!(
            matches!(e, PlanError::Outside { which: "start", .. }),
            "{e}"
        );
    }

    #[test]
    fn unknown_space_is_crossed_only_when_allowed() {
        let mut g = grid(30, 10, |_, _| false);
        for y in 0..10 {
            g.cells[y * 30 + 15] = UNKNOWN;
        }
        let c = costmap(&g);
        let (a, b) = (Vec2::new(0.55, 0.55), Vec2::new(2.85, 0.55));
        assert!(plan(&c, a, b, &PlannerParams::default()).is_err());
        let p = plan(
            &c,
            a,
            b,
            &PlannerParams {
                allow_unknown: true,
                ..PlannerParams::default()
            },
        )
        .unwrap();
        assert!((p.length_m - 2.3).abs() < 1e-9);
    }

    #[test]
    fn a_star_finds_the_same_cost_as_an_exhaustive_search() {
        // Scattered obstacles; Dijkstra (A* with h = 0) over the same graph gives the optimum.
        let g = grid(40, 40, |x, y| (x * 7 + y * 13) % 47 == 0 && x > 2 && y > 2);
        let c = costmap(&g);
        let (a, b) = (Vec2::new(0.05, 0.05), Vec2::new(3.85, 3.75));
        let p = plan(&c, a, b, &PlannerParams::default()).expect("a path");
        let d = dijkstra(&c, a, b, &PlannerParams::default()).expect("a path");
        assert!(
            (p.cost - d).abs() < 1e-9,
            "A* {} against Dijkstra {d}",
            p.cost
        );
        // The free field's cost is the octile distance; the obstacles' costs add to it.
        let (dx, dy) = (38.0f64, 37.0f64);
        let octile = (dx.max(dy) - dx.min(dy) + std::f64::consts::SQRT_2 * dx.min(dy)) * 0.1;
        assert!(p.cost > octile + 0.1, "{} against {octile}", p.cost);
    }

    fn dijkstra(c: &Costmap, a: Vec2, b: Vec2, params: &PlannerParams) -> Option<f64> {
        let (w, h) = (c.geometry.width, c.geometry.height);
        let s = c.geometry.cell_of(a)?;
        let t = c.geometry.cell_of(b)?;
        let mut dist = vec![f64::INFINITY; w * h];
        let mut done = vec![false; w * h];
        dist[s.1 * w + s.0] = 0.0;
        loop {
            let (u, du) = (0..w * h)
                .filter(|&i| !done[i] && dist[i].is_finite())
                .map(|i| (i, dist[i]))
                .min_by(|x, y| x.1.total_cmp(&y.1))?;
            if u == t.1 * w + t.0 {
                return Some(du);
            }
            done[u] = true;
            let (ux, uy) = ((u % w) as i64, (u / w) as i64);
            for dx in -1i64..=1 {
                for dy in -1i64..=1 {
                    if dx == 0 && dy == 0 {
                        continue;
                    }
                    let (nx, ny) = (ux + dx, uy + dy);
                    if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                        continue;
                    }
                    let n = ny as usize * w + nx as usize;
                    if !passable(c.costs[n], params) {
                        continue;
                    }
                    if dx != 0 && dy != 0 {
                        let sa = c.costs[uy as usize * w + nx as usize];
                        let sb = c.costs[ny as usize * w + ux as usize];
                        if !passable(sa, params) || !passable(sb, params) {
                            continue;
                        }
                    }
                    let len = ((dx * dx + dy * dy) as f64).sqrt() * c.geometry.resolution_m;
                    let nd = du + len * (1.0 + params.cost_weight * c.costs[n] as f64 / 252.0);
                    if nd < dist[n] {
                        dist[n] = nd;
                    }
                }
            }
        }
    }
}
