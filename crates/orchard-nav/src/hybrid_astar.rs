//! Hybrid A* global planning for an Ackermann vehicle (Dolgov, Thrun, Montemerlo & Diebel,
//! "Path planning for autonomous vehicles in unknown semi-structured environments", 2010, the
//! planner ROS 2's Smac Hybrid-A* implements): the better one beside the second paper's
//! grid A* ([`crate::astar`]), whose 8-connected paths hug row ends more tightly than a vehicle
//! with a 3.6 m turning radius can follow, so a local planner following them can be trapped at
//! the corner.
//!
//! The search runs over continuous poses binned in (x, y, θ) cells: each expansion drives a
//! short arc at one of five curvatures between ±κ_max (forwards, and backwards when allowed),
//! kept only if every footprint circle ([`crate::teb::Footprint`]) stays a clearance away from
//! the obstacles along it. A step costs its length, weighted by the costmap's cost as the grid
//! A*'s, plus penalties for curvature and for changing curvature. The heuristic is the larger
//! of the Euclidean distance and the obstacle-aware distance to the goal from a Dijkstra search
//! on a coarse grid (0.25 m cells, one passable where any of its cells lets the vehicle's centre
//! through, which is also what a pose needs of the ground under it); every few expansions a Dubins path to the goal (forwards) is tried and, if
//! clear, ends the search (the "analytic expansion").

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};

use nalgebra::Vector3;
use orchard_core::{wrap_angle, Vec2};
use ordered_float::OrderedFloat;

use crate::astar::{PlanError, STEPS};
use crate::costmap::{Costmap, INSCRIBED, NO_INFORMATION};
use crate::teb::{arc_step as arc, DistanceField, Footprint};
use crate::vehicle::VehicleParams;

/// Search settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HybridParams {
    /// Size of the (x, y) bins (m).
    pub xy_resolution_m: f64,
    /// Number of heading bins.
    pub heading_bins: usize,
    /// Arc length of one expansion (m).
    pub step_m: f64,
    /// Least distance between the footprint and an obstacle along the path (m).
    pub clearance_m: f64,
    /// Weight of a cell's cost against distance, as the grid A*'s.
    pub cost_weight: f64,
    /// Extra cost per metre driven at full lock, in metres (smoothness).
    pub curvature_penalty: f64,
    /// Extra cost per change of curvature between steps, in metres.
    pub curvature_change_penalty: f64,
    /// Driving backwards is allowed, at this factor on its length (0: forwards only).
    pub reverse_factor: f64,
    /// Try a Dubins path to the goal every this many expansions.
    pub analytic_every: usize,
    /// Give up after this many expansions.
    pub max_expansions: usize,
    /// Unknown cells may be crossed.
    pub allow_unknown: bool,
}

impl Default for HybridParams {
    fn default() -> Self {
        HybridParams {
            xy_resolution_m: 0.5,
            heading_bins: 72,
            step_m: 0.75,
            clearance_m: 0.25,
            cost_weight: 3.0,
            curvature_penalty: 0.1,
            curvature_change_penalty: 0.2,
            reverse_factor: 0.0,
            analytic_every: 10,
            max_expansions: 300_000,
            allow_unknown: false,
        }
    }
}

/// A planned path: poses (x, y, θ) about 0.1 m apart, with the driving direction of each.
#[derive(Debug, Clone, PartialEq)]
pub struct HybridPath {
    /// Poses from the start to the goal.
    pub poses: Vec<Vector3<f64>>,
    /// Whether the step into each pose is driven backwards (false for the first).
    pub reverse: Vec<bool>,
    /// Length driven (m).
    pub length_m: f64,
    /// Expansions the search took.
    pub expanded: usize,
}

impl HybridPath {
    /// The positions alone.
    pub fn points(&self) -> Vec<Vec2> {
        self.poses.iter().map(|p| p.xy()).collect()
    }
}

/// Spacing of the poses of the path returned (m).
const OUTPUT_SPACING_M: f64 = 0.1;
/// Spacing at which an expansion's footprint is checked (m).
const CHECK_SPACING_M: f64 = 0.2;
/// Cell size of the heuristic's Dijkstra grid (m).
const HEURISTIC_CELL_M: f64 = 0.25;

#[derive(Debug, Clone, Copy)]
struct Node {
    pose: Vector3<f64>,
    g: f64,
    kappa: f64,
    reverse: bool,
    parent: Option<usize>,
}

struct Search<'a> {
    map: &'a Costmap,
    field: DistanceField<'a>,
    footprint: Footprint,
    params: HybridParams,
    heuristic: Heuristic,
    /// Where the vehicle stands, and how far around it unseen ground is taken as ground: a
    /// lidar ahead of the vehicle never saw what the vehicle stood on when it started.
    start: Vec2,
    standing_m: f64,
}

impl Search<'_> {
    fn pose_clear(&self, p: &Vector3<f64>) -> bool {
        (self.heuristic.passable(p.xy()) || (p.xy() - self.start).norm() <= self.standing_m)
            && self.footprint.clearance(&self.field, p) >= self.params.clearance_m
    }

    /// Mean costmap cost (0-1) at the pose's reference point.
    fn cost_at(&self, p: &Vector3<f64>) -> f64 {
        match self.map.geometry.cell_of(p.xy()) {
            Some((cx, cy)) => {
                let c = self.map.cost(cx, cy);
                if c == NO_INFORMATION {
                    0.0
                } else {
                    c.min(252) as f64 / 252.0
                }
            }
            None => 1.0,
        }
    }

    fn key(&self, p: &Vector3<f64>) -> (i64, i64, i64) {
        let r = self.params.xy_resolution_m;
        let n = self.params.heading_bins as f64;
        let h = ((wrap_angle(p.z) + std::f64::consts::PI) / std::f64::consts::TAU * n).floor()
            as i64
            % self.params.heading_bins as i64;
        ((p.x / r).floor() as i64, (p.y / r).floor() as i64, h)
    }
}

/// Obstacle-aware distance to the goal on a coarse grid (Dijkstra, 8-connected), a coarse
/// cell passable when some fine cell in it lets the vehicle's centre through.
struct Heuristic {
    origin: Vec2,
    width: usize,
    height: usize,
    dist: Vec<f64>,
    passable: Vec<bool>,
}

impl Heuristic {
    fn new(map: &Costmap, goal: Vec2, allow_unknown: bool) -> Heuristic {
        let g = map.geometry;
        let k = ((HEURISTIC_CELL_M / g.resolution_m).round() as usize).max(1);
        let (width, height) = (g.width.div_ceil(k), g.height.div_ceil(k));
        let mut passable = vec![false; width * height];
        for y in 0..g.height {
            for x in 0..g.width {
                let c = map.cost(x, y);
                let ok = if c == NO_INFORMATION {
                    allow_unknown
                } else {
                    c < INSCRIBED
                };
                if ok {
                    passable[(y / k) * width + x / k] = true;
                }
            }
        }
        let cell = g.resolution_m * k as f64;
        let mut dist = vec![f64::INFINITY; width * height];
        let gx = ((goal.x - g.origin.x) / cell).floor();
        let gy = ((goal.y - g.origin.y) / cell).floor();
        let mut heap = BinaryHeap::new();
        if gx >= 0.0 && gy >= 0.0 && (gx as usize) < width && (gy as usize) < height {
            let i = gy as usize * width + gx as usize;
            dist[i] = 0.0;
            heap.push(Reverse((OrderedFloat(0.0), i)));
        }
        while let Some(Reverse((OrderedFloat(d), i))) = heap.pop() {
            if d > dist[i] {
                continue;
            }
            let (x, y) = ((i % width) as i64, (i / width) as i64);
            for (dx, dy) in STEPS {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= width as i64 || ny >= height as i64 {
                    continue;
                }
                let j = ny as usize * width + nx as usize;
                if !passable[j] {
                    continue;
                }
                let step = if dx != 0 && dy != 0 {
                    std::f64::consts::SQRT_2
                } else {
                    1.0
                } * cell;
                if d + step < dist[j] {
                    dist[j] = d + step;
                    heap.push(Reverse((OrderedFloat(d + step), j)));
                }
            }
        }
        Heuristic {
            origin: Vec2::new(g.origin.x, g.origin.y),
            width,
            height,
            dist,
            passable,
        }
    }

    fn cell(&self, p: Vec2) -> Option<usize> {
        let x = ((p.x - self.origin.x) / HEURISTIC_CELL_M).floor();
        let y = ((p.y - self.origin.y) / HEURISTIC_CELL_M).floor();
        if x < 0.0 || y < 0.0 || x as usize >= self.width || y as usize >= self.height {
            return None;
        }
        Some(y as usize * self.width + x as usize)
    }

    fn at(&self, p: Vec2) -> f64 {
        // One coarse cell's diagonal of slack keeps it from overestimating much.
        self.cell(p).map_or(f64::INFINITY, |i| {
            (self.dist[i] - 2.0 * HEURISTIC_CELL_M).max(0.0)
        })
    }

    /// Whether the coarse cell of `p` holds a fine cell the vehicle's centre may enter: a
    /// few unknown cells the sensor missed inside seen ground do not block a pose.
    fn passable(&self, p: Vec2) -> bool {
        self.cell(p).is_some_and(|i| self.passable[i])
    }
}

/// Plans a drivable path from `start` to `goal` (x, y, θ) on `map` for `vehicle`.
pub fn plan_hybrid(
    map: &Costmap,
    vehicle: &VehicleParams,
    start: Vector3<f64>,
    goal: Vector3<f64>,
    params: &HybridParams,
) -> Result<HybridPath, PlanError> {
    let search = Search {
        map,
        field: DistanceField::new(map),
        footprint: Footprint::covering(vehicle, 5),
        params: *params,
        heuristic: Heuristic::new(map, goal.xy(), params.allow_unknown),
        start: start.xy(),
        standing_m: vehicle.length_m,
    };
    for (which, p) in [("start", start), ("goal", goal)] {
        if map.geometry.cell_of(p.xy()).is_none() {
            return Err(PlanError::Outside {
                which,
                x: p.x,
                y: p.y,
            });
        }
        // The vehicle stands on its start: an unknown cell there is only unseen.
        let fp = search.footprint.clearance(&search.field, &p);
        if (which == "goal" && !search.pose_clear(&p)) || fp < 0.0 {
            let (cx, cy) = map.geometry.cell_of(p.xy()).expect("inside");
            return Err(PlanError::Blocked {
                which,
                x: p.x,
                y: p.y,
                cost: map.cost(cx, cy),
            });
        }
    }
    let h = |p: &Vector3<f64>| {
        let euclid = (p.xy() - goal.xy()).norm();
        let grid = search.heuristic.at(p.xy());
        if grid.is_finite() {
            grid.max(euclid)
        } else if (p.xy() - search.start).norm() <= search.standing_m {
            // Unseen ground the vehicle stands on: the Dijkstra did not reach it.
            euclid
        } else {
            f64::INFINITY
        }
    };
    if !h(&start).is_finite() {
        return Err(PlanError::NoPath { expanded: 0 });
    }
    let kappa_max = vehicle.max_curvature();
    let radius = 1.0 / kappa_max;
    let curvatures = [
        -kappa_max,
        -0.5 * kappa_max,
        0.0,
        0.5 * kappa_max,
        kappa_max,
    ];
    let mut directions = vec![false];
    if params.reverse_factor > 0.0 {
        directions.push(true);
    }
    let mut nodes = vec![Node {
        pose: start,
        g: 0.0,
        kappa: 0.0,
        reverse: false,
        parent: None,
    }];
    let mut closed: HashMap<(i64, i64, i64), f64> = HashMap::new();
    let mut open = BinaryHeap::new();
    open.push(Reverse((OrderedFloat(h(&start)), 0usize)));
    let mut expanded = 0usize;
    let steps = (params.step_m / CHECK_SPACING_M).ceil().max(1.0) as usize;
    while let Some(Reverse((_, i))) = open.pop() {
        let node = nodes[i];
        let key = search.key(&node.pose);
        if closed.get(&key).is_some_and(|&g| g <= node.g + 1e-9) && i != 0 {
            continue;
        }
        closed.insert(key, node.g);
        expanded += 1;
        if expanded > params.max_expansions {
            break;
        }
        // Analytic expansion: a clear Dubins path from here to the goal ends the search.
        if expanded % params.analytic_every.max(1) == 1
            || (node.pose.xy() - goal.xy()).norm() < 4.0 * radius
        {
            if let Some(tail) = dubins_tail(&search, &node.pose, &goal, radius) {
                return Ok(assemble(&nodes, i, tail, expanded));
            }
        }
        for &reverse in &directions {
            for &kappa in &curvatures {
                let ds = if reverse {
                    -params.step_m
                } else {
                    params.step_m
                };
                let mut ok = true;
                let mut p = node.pose;
                for _ in 0..steps {
                    p = arc(&p, kappa, ds / steps as f64);
                    if !search.pose_clear(&p) {
                        ok = false;
                        break;
                    }
                }
                if !ok {
                    continue;
                }
                let k = search.key(&p);
                let mut cost = params.step_m
                    * (1.0 + params.cost_weight * search.cost_at(&p))
                    * if reverse {
                        params.reverse_factor.max(1.0)
                    } else {
                        1.0
                    };
                cost += params.curvature_penalty * params.step_m * (kappa / kappa_max).abs();
                cost += params.curvature_change_penalty * ((kappa - node.kappa) / kappa_max).abs();
                if reverse != node.reverse {
                    cost += 2.0 * radius;
                }
                let g = node.g + cost;
                if closed.get(&k).is_some_and(|&gc| gc <= g) {
                    continue;
                }
                let f = g + h(&p);
                if !f.is_finite() {
                    continue;
                }
                nodes.push(Node {
                    pose: p,
                    g,
                    kappa,
                    reverse,
                    parent: Some(i),
                });
                open.push(Reverse((OrderedFloat(f), nodes.len() - 1)));
            }
        }
    }
    Err(PlanError::NoPath { expanded })
}

/// The poses of a forward Dubins path from `from` to `goal`, if every one is clear.
fn dubins_tail(
    search: &Search,
    from: &Vector3<f64>,
    goal: &Vector3<f64>,
    radius: f64,
) -> Option<Vec<Vector3<f64>>> {
    use dubins_paths::f64::{DubinsPath, PosRot};
    let q0 = PosRot::from_floats(from.x, from.y, from.z);
    let q1 = PosRot::from_floats(goal.x, goal.y, goal.z);
    let path = DubinsPath::shortest_from(q0, q1, radius).ok()?;
    let length = path.length();
    let n = (length / OUTPUT_SPACING_M).ceil().max(1.0) as usize;
    let mut out = Vec::with_capacity(n);
    for k in 1..=n {
        let q = path.sample(length * k as f64 / n as f64);
        let p = Vector3::new(q.x(), q.y(), wrap_angle(q.rot()));
        if !search.pose_clear(&p) {
            return None;
        }
        out.push(p);
    }
    Some(out)
}

/// The path from the start to node `last`, then `tail`, resampled about 0.1 m apart.
fn assemble(nodes: &[Node], last: usize, tail: Vec<Vector3<f64>>, expanded: usize) -> HybridPath {
    let mut chain = vec![last];
    while let Some(p) = nodes[*chain.last().expect("non-empty")].parent {
        chain.push(p);
    }
    chain.reverse();
    let mut poses = vec![nodes[chain[0]].pose];
    let mut reverse = vec![false];
    for w in chain.windows(2) {
        let (a, b) = (&nodes[w[0]], &nodes[w[1]]);
        let step = (b.pose.xy() - a.pose.xy()).norm();
        let n = (step / OUTPUT_SPACING_M).ceil().max(1.0) as usize;
        let ds = if b.reverse { -1.0 } else { 1.0 } * arc_length(a, b);
        for k in 1..=n {
            poses.push(arc(&a.pose, b.kappa, ds * k as f64 / n as f64));
            reverse.push(b.reverse);
        }
    }
    for p in tail {
        poses.push(p);
        reverse.push(false);
    }
    let length_m = poses
        .windows(2)
        .map(|w| (w[1].xy() - w[0].xy()).norm())
        .sum();
    HybridPath {
        poses,
        reverse,
        length_m,
        expanded,
    }
}

/// The arc length of the expansion from `a` to `b` (b's curvature).
fn arc_length(a: &Node, b: &Node) -> f64 {
    let chord = (b.pose.xy() - a.pose.xy()).norm();
    let half = 0.5 * wrap_angle(b.pose.z - a.pose.z);
    if half.abs() < 1e-9 {
        chord
    } else {
        chord * half.abs() / half.sin().abs()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::costmap::InflationParams;
    use crate::vehicle::SteeringModel;
    use orchard_perception::grid::{GridGeometry, OccupancyGrid, FREE, OCCUPIED};

    /// Rows of posts along x ∈ [0, 19.2] at y = 0, 5, 10, 15, headland x < 0.
    fn rows() -> Costmap {
        let res = 0.05;
        let origin = Vec2::new(-12.0, -4.0);
        let (w, h) = (640, 480);
        let mut cells = vec![FREE; w * h];
        for y in 0..h {
            for x in 0..w {
                let c = origin + Vec2::new((x as f64 + 0.5) * res, (y as f64 + 0.5) * res);
                let on_row = (0..4).any(|r| {
                    let ry = 5.0 * r as f64;
                    (0..=16).any(|k| (c - Vec2::new(1.2 * k as f64, ry)).norm() <= 0.1)
                });
                if on_row {
                    cells[y * w + x] = OCCUPIED;
                }
            }
        }
        let grid = OccupancyGrid {
            geometry: GridGeometry {
                resolution_m: res,
                origin,
                width: w,
                height: h,
            },
            cells,
        };
        Costmap::inflate(
            &grid,
            &InflationParams {
                inscribed_radius_m: 0.75,
                inflation_radius_m: 1.5,
                cost_scaling_factor: 10.0,
            },
        )
        .unwrap()
    }

    #[test]
    fn a_skip_row_turn_is_planned_within_the_turning_radius_and_clear() {
        let map = rows();
        let v = VehicleParams::orchard_default(SteeringModel::Paper);
        let start = Vector3::new(12.0, 2.5, std::f64::consts::PI);
        let goal = Vector3::new(12.0, 12.5, 0.0);
        let p = plan_hybrid(&map, &v, start, goal, &HybridParams::default()).unwrap();
        let (first, last) = (p.poses[0], p.poses[p.poses.len() - 1]);
        assert!((first - start).norm() < 1e-9);
        assert!((last.xy() - goal.xy()).norm() < 1e-6 && wrap_angle(last.z - goal.z).abs() < 1e-6);
        let fp = Footprint::covering(&v, 5);
        let field = DistanceField::new(&map);
        let kappa_max = v.max_curvature();
        for w in p.poses.windows(2) {
            assert!(fp.clearance(&field, &w[1]) >= 0.25 - 1e-9);
            let ds = (w[1].xy() - w[0].xy()).norm();
            let dth = wrap_angle(w[1].z - w[0].z).abs();
            assert!(
                dth <= kappa_max * ds * 1.02 + 1e-9,
                "curvature {}",
                dth / ds
            );
        }
        assert!(p.reverse.iter().all(|r| !r));
        // Out of the alley, round the row ends and into the alley two over: longer than the
        // grid A*'s corner-hugging path, not by much.
        assert!(
            p.length_m > 2.0 * 12.0 + 10.0 && p.length_m < 60.0,
            "{}",
            p.length_m
        );
    }

    #[test]
    fn a_goal_inside_a_row_is_refused() {
        let map = rows();
        let v = VehicleParams::orchard_default(SteeringModel::Paper);
        let r = plan_hybrid(
            &map,
            &v,
            Vector3::new(12.0, 2.5, 0.0),
            Vector3::new(6.0, 5.0, 0.0),
            &HybridParams::default(),
        );
        assert!(
            matches!(r, Err(PlanError::Blocked { which: "goal", .. })),
            "{r:?}"
        );
    }
}
