//! Block coverage: a route that drives every lane of a mapped block exactly once, joined by
//! headland turns — the first paper's "Path Generation and Turning" (Figure 3, left: row
//! following segments concatenated with end-of-row turning segments), with its optional
//! lateral offset "to make the autonomous vehicle perform row following closer to one of the
//! tree rows".
//!
//! Lanes. A [`BlockMap`] row is a *tree row*, from its start-side end post to its end-side end
//! post. The vehicle drives the *lanes* between adjacent tree rows: lane i lies between tree
//! rows i and i + 1, its centre line running from the midpoint of their start posts to the
//! midpoint of their end posts, so both ends lie on the row-end lines where the headlands begin
//! (a block of n rows has n − 1 lanes; the outer alleys beyond rows 0 and n − 1 are not lanes).
//! A lane's lateral offset is positive toward tree row i + 1. On a map of curved rows (rows
//! with a `bow_m`) the centre line bows by the mean of its two rows' bows, and the lane is
//! driven along the circular arc through its ends with that bow at its middle
//! ([`Lane::driving_path`]); the turns leave and enter with the arc's headings.
//!
//! Order. Lanes are driven in alternating directions (lane 1 of the order from the start
//! headland to the end headland, the next back), so turns alternate between the two headlands.
//! The order is a depth-first search, nearest feasible lane first, where a transition is
//! feasible when [`plan_turn`] plans and checks it in that headland. With adjacent turns
//! (simple U or bulb) this is the plain back-and-forth order 0, 1, 2, …; when only skip-row
//! turns by k fit it interleaves (for k = 2 and 7 lanes: 0, 2, 4, 6, 3, 1, 5). Such an order
//! exists for n ≥ 2k lanes; with 2 ≤ n < 2k a lane has no partner and planning fails
//! (`coverage::tests::too_few_lanes_for_the_skip_fail`).

use std::collections::HashMap;

use orchard_core::{Iso2, Vec2};
use orchard_io::map::BlockMap;

use crate::check::Corridor;
use crate::path::{Path, PathPoint, Piece};
use crate::turns::{plan_turn, Turn, TurnConfig, TurnError, TurnRequest};
use crate::vehicle::VehicleParams;

/// Most depth-first expansions before the row-order search gives up.
const MAX_EXPANSIONS: usize = 200_000;

/// A lane between two adjacent tree rows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lane {
    /// Lane index i: between tree rows i and i + 1.
    pub index: usize,
    /// Centre of the lane on the start-side row-end line (m, block frame).
    pub start: Vec2,
    /// Centre of the lane on the end-side row-end line (m).
    pub end: Vec2,
    /// Distance between the two tree-row lines (m).
    pub width_m: f64,
    /// Unit vector across the lane, toward tree row i + 1.
    pub toward_next_row: Vec2,
    /// How far the lane's centre line bows at its middle (m, to the left of start → end): the
    /// mean of its two tree rows' `bow_m`. 0 for a straight lane.
    pub bow_m: f64,
}

impl Lane {
    /// Unit direction from start to end.
    pub fn direction(&self) -> Vec2 {
        (self.end - self.start).normalize()
    }
    /// Distance from the start line to the end line along the chord (m).
    pub fn length(&self) -> f64 {
        (self.end - self.start).norm()
    }
    /// Where the centre line stands off the chord, `along` metres from the start (m, to the
    /// left of start → end): 4·bow·t·(1 − t) at t = along / length, held at 0 beyond the ends.
    pub fn centre_offset(&self, along: f64) -> f64 {
        let t = (along / self.length()).clamp(0.0, 1.0);
        4.0 * self.bow_m * t * (1.0 - t)
    }
    /// Slope of the centre line against the chord, `along` metres from the start: d(offset) /
    /// d(along), 0 beyond the ends.
    pub fn centre_slope(&self, along: f64) -> f64 {
        let len = self.length();
        let t = along / len;
        if (0.0..=1.0).contains(&t) {
            4.0 * self.bow_m * (1.0 - 2.0 * t) / len
        } else {
            0.0
        }
    }
    /// The path along the lane's driving line `offset` metres toward row i + 1, forward (start
    /// to end) or back: a straight piece, or for a bowed lane the circular arc through both
    /// ends with the bow at its middle.
    pub fn driving_path(&self, offset: f64, forward: bool) -> Path {
        let (s, e) = driving_line(self, offset);
        let (from, to) = if forward { (s, e) } else { (e, s) };
        let d = to - from;
        let chord = d.norm();
        match self.arc(offset, forward) {
            None => {
                let mut path = Path::new(from, d.y.atan2(d.x));
                path.push(Piece::straight(chord));
                path
            }
            Some((half, r)) => {
                let mut path = Path::new(from, d.y.atan2(d.x) + half);
                path.push(Piece::arc(2.0 * r * half.abs(), -half.signum() / r));
                path
            }
        }
    }
    /// For a bowed lane, the arc of [`Lane::driving_path`]: how far its heading leaves the
    /// chord's at its start (rad, signed; it comes back by as much at its end) and its radius
    /// (m), from the chord and the bow (the sagitta). `None` for a straight lane.
    fn arc(&self, offset: f64, forward: bool) -> Option<(f64, f64)> {
        let (s, e) = driving_line(self, offset);
        let chord = (e - s).norm();
        // The bow to the left of the driving direction.
        let h = if forward { self.bow_m } else { -self.bow_m };
        if h.abs() < 1e-6 || chord < 1e-6 {
            return None;
        }
        let r = (0.25 * chord * chord + h * h) / (2.0 * h.abs());
        let half = (0.5 * chord / r).clamp(-1.0, 1.0).asin();
        Some((h.signum() * half, r))
    }
    /// The heading the lane's driving path leaves with (`at_end` false) or arrives with: the
    /// lane direction (turned by π when driven back), on a bowed lane turned by the arc's
    /// half angle.
    fn path_heading(&self, offset: f64, forward: bool, at_end: bool) -> f64 {
        let u = self.direction();
        let base = u.y.atan2(u.x) + if forward { 0.0 } else { std::f64::consts::PI };
        match self.arc(offset, forward) {
            None => base,
            Some((half, _)) => base + if at_end { -half } else { half },
        }
    }
}

/// Which headland a turn is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum HeadlandSide {
    /// Beyond the start-side posts.
    Start,
    /// Beyond the end-side posts.
    End,
}

/// Coverage settings.
#[derive(Debug, Clone, PartialEq)]
pub struct CoverageConfig {
    /// Headland length S beyond the start-side posts (m).
    pub headland_start_m: f64,
    /// Headland length S beyond the end-side posts (m).
    pub headland_end_m: f64,
    /// Lateral offset of each lane's driving line, toward tree row i + 1 (m); empty means 0.
    pub lane_offsets_m: Vec<f64>,
    /// Turn planner settings.
    pub turn: TurnConfig,
}

impl CoverageConfig {
    /// Both headlands of length `headland_m`, no offsets, default turn settings.
    pub fn new(headland_m: f64) -> Self {
        CoverageConfig {
            headland_start_m: headland_m,
            headland_end_m: headland_m,
            lane_offsets_m: Vec::new(),
            turn: TurnConfig::default(),
        }
    }
}

/// One piece of a coverage route.
#[derive(Debug, Clone, PartialEq)]
pub enum RouteSegment {
    /// Row following along a lane's driving line.
    Row {
        /// Lane index.
        lane: usize,
        /// True when driven from the start side to the end side.
        forward: bool,
        /// The straight path.
        path: Path,
    },
    /// A headland turn.
    Turn {
        /// Lane left.
        from: usize,
        /// Lane entered.
        to: usize,
        /// Headland.
        side: HeadlandSide,
        /// The planned, checked turn.
        turn: Box<Turn>,
    },
}

impl RouteSegment {
    /// The segment's path.
    pub fn path(&self) -> &Path {
        match self {
            RouteSegment::Row { path, .. } => path,
            RouteSegment::Turn { turn, .. } => &turn.path,
        }
    }
}

/// A coverage route: lane order and the segments in driving order.
#[derive(Debug, Clone, PartialEq)]
pub struct CoverageRoute {
    /// Lane indices in driving order, each exactly once.
    pub order: Vec<usize>,
    /// Row, turn, row, …, row.
    pub segments: Vec<RouteSegment>,
}

impl CoverageRoute {
    /// Total length (m).
    pub fn length(&self) -> f64 {
        self.segments.iter().map(|s| s.path().length()).sum()
    }

    /// The whole route sampled every `step` metres within each segment, arc length and heading
    /// continuous across segment joins.
    pub fn sample(&self, step: f64) -> Vec<PathPoint> {
        let mut out: Vec<PathPoint> = Vec::new();
        for seg in &self.segments {
            let pts = seg.path().sample(step);
            let (s0, turns) = match out.last() {
                Some(last) => (
                    last.s,
                    ((last.heading - pts[0].heading) / std::f64::consts::TAU).round(),
                ),
                None => (0.0, 0.0),
            };
            let skip = usize::from(!out.is_empty());
            out.extend(pts.into_iter().skip(skip).map(|p| PathPoint {
                s: p.s + s0,
                heading: p.heading + turns * std::f64::consts::TAU,
                ..p
            }));
        }
        out
    }
}

/// Why no coverage route was made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CoverageError {
    /// The map does not describe a block of lanes.
    #[error("block map: {0}")]
    Map(String),
    /// Offsets do not match the lanes or push the vehicle into a tree row.
    #[error("lane offsets: {0}")]
    Offsets(String),
    /// No order drives every lane once with feasible turns.
    #[error("no order drives all {lanes} lanes once with feasible turns: {reason}")]
    NoOrder {
        /// Lane count.
        lanes: usize,
        /// Why, with the turn planner's message for the nearest transitions.
        reason: String,
    },
}

/// The lanes between adjacent tree rows of `map` (module docs).
pub fn lanes_from_map(map: &BlockMap) -> Result<Vec<Lane>, CoverageError> {
    let mut rows: Vec<_> = map.rows.iter().collect();
    rows.sort_by_key(|r| r.index);
    if rows.len() < 2 {
        return Err(CoverageError::Map(format!(
            "{} rows mapped; lanes need at least 2 tree rows",
            rows.len()
        )));
    }
    let post = |id: usize, row: usize| {
        map.landmark(id)
            .map(|l| Vec2::new(l.position_m[0], l.position_m[1]))
            .ok_or_else(|| CoverageError::Map(format!("row {row}: no landmark with id {id}")))
    };
    let mut ends = Vec::new();
    for (i, r) in rows.iter().enumerate() {
        if r.index != i {
            return Err(CoverageError::Map(format!(
                "row indices must run 0, 1, 2, … without gaps; found {} where {i} was expected",
                r.index
            )));
        }
        ends.push((
            post(r.start_landmark, r.index)?,
            post(r.end_landmark, r.index)?,
        ));
    }
    let mut lanes = Vec::new();
    for i in 0..ends.len() - 1 {
        let ((s0, e0), (s1, e1)) = (ends[i], ends[i + 1]);
        let (start, end) = (0.5 * (s0 + s1), 0.5 * (e0 + e1));
        let dir = (end - start)
            .try_normalize(1e-9)
            .ok_or_else(|| CoverageError::Map(format!("lane {i} has zero length")))?;
        if (e0 - s0).dot(&dir) <= 0.0 || (e1 - s1).dot(&dir) <= 0.0 {
            return Err(CoverageError::Map(format!(
                "tree rows {i} and {} run in opposite directions",
                i + 1
            )));
        }
        let across = 0.5 * ((s1 - s0) + (e1 - e0));
        let normal = Vec2::new(-dir.y, dir.x);
        let width = across.dot(&normal);
        let toward_next_row = normal * width.signum();
        if width.abs() < 1e-6 {
            return Err(CoverageError::Map(format!(
                "tree rows {i} and {} coincide",
                i + 1
            )));
        }
        lanes.push(Lane {
            index: i,
            start,
            end,
            width_m: width.abs(),
            toward_next_row,
            bow_m: 0.5 * (rows[i].bow_m + rows[i + 1].bow_m),
        });
    }
    Ok(lanes)
}

/// Driving line of a lane: its end points moved by the lane offset.
fn driving_line(lane: &Lane, offset: f64) -> (Vec2, Vec2) {
    (
        lane.start + lane.toward_next_row * offset,
        lane.end + lane.toward_next_row * offset,
    )
}

/// The turn request from lane `a` to lane `b` in headland `side`.
fn turn_request(
    lanes: &[Lane],
    offsets: &[f64],
    a: usize,
    b: usize,
    side: HeadlandSide,
    cfg: &CoverageConfig,
) -> TurnRequest {
    let (la, lb) = (&lanes[a], &lanes[b]);
    let ((sa, ea), (sb, eb)) = (driving_line(la, offsets[a]), driving_line(lb, offsets[b]));
    // The headings the lanes' driving paths leave and enter with (the lane direction, or on a
    // bowed lane the arc's ends).
    let (exit, entry, s) = match side {
        HeadlandSide::End => (
            Iso2::new(ea, la.path_heading(offsets[a], true, true)),
            Iso2::new(eb, lb.path_heading(offsets[b], false, false)),
            cfg.headland_end_m,
        ),
        HeadlandSide::Start => (
            Iso2::new(sa, la.path_heading(offsets[a], false, true)),
            Iso2::new(sb, lb.path_heading(offsets[b], true, false)),
            cfg.headland_start_m,
        ),
    };
    let w = 0.5 * (la.width_m + lb.width_m);
    let mut req = TurnRequest::at_row_ends(exit, entry, w, s);
    // Corridors are the lanes themselves, whatever the driving offset.
    // The lane between its two row-end lines, along its chord (on a bowed lane the path meets
    // the row ends turned by the arc's half angle, but the rows there run along the chord).
    let corridor = |l: &Lane| Corridor {
        point: l.start,
        direction: l.direction(),
        half_width_m: 0.5 * l.width_m,
    };
    req.corridors = [corridor(la), corridor(lb)];
    req
}

/// Depth-first search for an order of lanes `0..n`, each once, where consecutive lanes `a → b`
/// at order position p are joined when `feasible(a, b, side)`; the turn after position p is in
/// the end headland for even p. Nearest candidates first; start lanes tried from 0 up.
pub fn order_lanes(
    n: usize,
    mut feasible: impl FnMut(usize, usize, HeadlandSide) -> bool,
) -> Option<Vec<usize>> {
    fn dfs(
        order: &mut Vec<usize>,
        used: &mut [bool],
        budget: &mut usize,
        feasible: &mut dyn FnMut(usize, usize, HeadlandSide) -> bool,
    ) -> bool {
        let n = used.len();
        if order.len() == n {
            return true;
        }
        if *budget == 0 {
            return false;
        }
        *budget -= 1;
        let a = *order.last().unwrap_or(&0);
        let side = if order.len() % 2 == 1 {
            HeadlandSide::End
        } else {
            HeadlandSide::Start
        };
        let mut cands: Vec<usize> = (0..n).filter(|&b| !used[b]).collect();
        cands.sort_by_key(|&b| (b.abs_diff(a), b));
        for b in cands {
            if feasible(a, b, side) {
                used[b] = true;
                order.push(b);
                if dfs(order, used, budget, feasible) {
                    return true;
                }
                order.pop();
                used[b] = false;
            }
        }
        false
    }
    let mut budget = MAX_EXPANSIONS;
    for first in 0..n {
        let mut used = vec![false; n];
        used[first] = true;
        let mut order = vec![first];
        if dfs(&mut order, &mut used, &mut budget, &mut feasible) {
            return Some(order);
        }
    }
    None
}

/// A coverage route over `lanes` for `vehicle` (module docs): every lane once, from the start
/// headland, alternating directions, every turn planned and checked.
pub fn plan_coverage(
    lanes: &[Lane],
    vehicle: &VehicleParams,
    cfg: &CoverageConfig,
) -> Result<CoverageRoute, CoverageError> {
    let n = lanes.len();
    if n == 0 {
        return Err(CoverageError::Map("no lanes".into()));
    }
    let offsets = if cfg.lane_offsets_m.is_empty() {
        vec![0.0; n]
    } else {
        cfg.lane_offsets_m.clone()
    };
    if offsets.len() != n {
        return Err(CoverageError::Offsets(format!(
            "{} offsets given for {n} lanes",
            offsets.len()
        )));
    }
    for (l, off) in lanes.iter().zip(&offsets) {
        let room = 0.5 * l.width_m - 0.5 * vehicle.width_m - cfg.turn.clearance_m;
        if !off.is_finite() || off.abs() > room {
            return Err(CoverageError::Offsets(format!(
                "lane {} offset {off:.2} m leaves less than the {:.2} m clearance to a tree row (at most ±{:.2} m in a {:.2} m lane for a {:.2} m wide vehicle)",
                l.index, cfg.turn.clearance_m, room.max(0.0), l.width_m, vehicle.width_m
            )));
        }
    }
    let mut memo: HashMap<(usize, usize, HeadlandSide), Result<Turn, TurnError>> = HashMap::new();
    let order = order_lanes(n, |a, b, side| {
        memo.entry((a, b, side))
            .or_insert_with(|| {
                plan_turn(
                    &turn_request(lanes, &offsets, a, b, side, cfg),
                    vehicle,
                    &cfg.turn,
                )
            })
            .is_ok()
    });
    let Some(order) = order else {
        let mut reasons: Vec<String> = Vec::new();
        for side in [HeadlandSide::End, HeadlandSide::Start] {
            let (a, b) = (0, 1.min(n - 1));
            if a != b {
                if let Err(e) = plan_turn(
                    &turn_request(lanes, &offsets, a, b, side, cfg),
                    vehicle,
                    &cfg.turn,
                ) {
                    reasons.push(format!("{side:?} headland, lane 0 → 1: {e}"));
                }
            }
            if n > 2 {
                if let Err(e) = plan_turn(
                    &turn_request(lanes, &offsets, 0, 2, side, cfg),
                    vehicle,
                    &cfg.turn,
                ) {
                    reasons.push(format!("{side:?} headland, lane 0 → 2: {e}"));
                }
            }
        }
        if reasons.is_empty() {
            reasons.push(format!(
                "{n} lanes are too few to interleave the skip-row turns"
            ));
        }
        return Err(CoverageError::NoOrder {
            lanes: n,
            reason: reasons.join("; "),
        });
    };
    let mut segments = Vec::new();
    for (p, &lane) in order.iter().enumerate() {
        let forward = p % 2 == 0;
        let path = lanes[lane].driving_path(offsets[lane], forward);
        segments.push(RouteSegment::Row {
            lane,
            forward,
            path,
        });
        if let Some(&next) = order.get(p + 1) {
            let side = if forward {
                HeadlandSide::End
            } else {
                HeadlandSide::Start
            };
            let turn = match memo.remove(&(lane, next, side)) {
                Some(Ok(t)) => t,
                _ => {
                    return Err(CoverageError::NoOrder {
                        lanes: n,
                        reason: format!("turn {lane} → {next} was not planned"),
                    })
                }
            };
            segments.push(RouteSegment::Turn {
                from: lane,
                to: next,
                side,
                turn: Box::new(turn),
            });
        }
    }
    Ok(CoverageRoute { order, segments })
}

#[cfg(test)]
#[path = "coverage_tests.rs"]
mod tests;
