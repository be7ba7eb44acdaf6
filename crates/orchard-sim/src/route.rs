//! Routes as chains of straight lines and circular arcs, and the mapping route of the first
//! paper ("Loop Closure", its Figure 6): start at a block corner, circle the whole block in the
//! headlands and the outer alleys `laps` times, stop at the start corner.
//!
//! A route is refused, with the numbers, when the vehicle cannot drive it: a turn tighter than
//! the turning radius R, or a footprint that leaves the free space or comes closer than the
//! safety margin to a trunk, post, reflector or placed obstacle.

use orchard_core::Vec2;
use orchard_world::World;

/// Clearance the route keeps between the footprint and any obstacle (m).
pub const SAFETY_MARGIN_M: f64 = 0.3;
/// Corner turns use this multiple of the minimum turning radius.
pub const CORNER_RADIUS_FACTOR: f64 = 1.25;
/// Route sampling step of the feasibility check (m).
const CHECK_STEP_M: f64 = 0.25;

/// One piece of a route.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Segment {
    /// Straight line from `a` to `b`.
    Line {
        /// Start.
        a: Vec2,
        /// End.
        b: Vec2,
    },
    /// Circular arc around `center` from angle `start` sweeping `sweep` (rad; > 0 is left).
    Arc {
        /// Centre.
        center: Vec2,
        /// Radius.
        radius: f64,
        /// Start angle of the radius vector.
        start: f64,
        /// Signed sweep.
        sweep: f64,
    },
}

impl Segment {
    /// Length (m).
    pub fn length(&self) -> f64 {
        match *self {
            Segment::Line { a, b } => (b - a).norm(),
            Segment::Arc { radius, sweep, .. } => radius * sweep.abs(),
        }
    }
    /// Point, heading and signed curvature at arc length `s` from the start.
    pub fn at(&self, s: f64) -> (Vec2, f64, f64) {
        match *self {
            Segment::Line { a, b } => {
                let d = b - a;
                let len = d.norm().max(1e-12);
                (a + d * (s / len), d.y.atan2(d.x), 0.0)
            }
            Segment::Arc {
                center,
                radius,
                start,
                sweep,
            } => {
                let ang = start + sweep.signum() * s / radius;
                let p = center + Vec2::new(ang.cos(), ang.sin()) * radius;
                let heading = ang + sweep.signum() * std::f64::consts::FRAC_PI_2;
                (p, heading, sweep.signum() / radius)
            }
        }
    }
}

/// A drivable route: segments end to end.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    /// The segments.
    pub segments: Vec<Segment>,
    cumulative: Vec<f64>,
}

/// Why a route cannot be driven.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RouteError {
    /// Unknown route name.
    #[error("unknown route {0:?}: expected `mapping`")]
    Unknown(String),
    /// At least one lap is needed.
    #[error("laps must be at least 1, got {0}")]
    Laps(u32),
    /// The headland or margins are too small for the vehicle and its turns.
    #[error("route {route:?} cannot be driven: {reason}")]
    Infeasible {
        /// Route name.
        route: String,
        /// What does not fit, with the numbers.
        reason: String,
    },
}

impl Route {
    /// A route from its segments.
    pub fn new(segments: Vec<Segment>) -> Self {
        let mut cumulative = Vec::with_capacity(segments.len() + 1);
        let mut acc = 0.0;
        cumulative.push(0.0);
        for s in &segments {
            acc += s.length();
            cumulative.push(acc);
        }
        Route {
            segments,
            cumulative,
        }
    }
    /// Total length (m).
    pub fn length(&self) -> f64 {
        *self.cumulative.last().unwrap_or(&0.0)
    }
    /// Point, heading and curvature at arc length `s` (clamped to the route).
    pub fn at(&self, s: f64) -> (Vec2, f64, f64) {
        let s = s.clamp(0.0, self.length());
        let k = match self
            .cumulative
            .binary_search_by(|c| c.partial_cmp(&s).unwrap_or(std::cmp::Ordering::Less))
        {
            Ok(i) => i.min(self.segments.len() - 1),
            Err(i) => (i - 1).min(self.segments.len() - 1),
        };
        self.segments[k].at(s - self.cumulative[k])
    }
    /// Largest |curvature| in the window [s, s + ahead].
    pub fn max_curvature_ahead(&self, s: f64, ahead: f64) -> f64 {
        let mut k = 0.0f64;
        for (i, seg) in self.segments.iter().enumerate() {
            let (a, b) = (self.cumulative[i], self.cumulative[i + 1]);
            if b < s || a > s + ahead {
                continue;
            }
            if let Segment::Arc { radius, .. } = seg {
                k = k.max(1.0 / radius);
            }
        }
        k
    }
    /// Arc length of the route point nearest to `p`, searched in [s_lo, s_hi].
    pub fn project(&self, p: Vec2, s_lo: f64, s_hi: f64) -> f64 {
        let (s_lo, s_hi) = (s_lo.max(0.0), s_hi.min(self.length()));
        let mut best = (f64::INFINITY, s_lo);
        let mut s = s_lo;
        while s <= s_hi {
            let d = (self.at(s).0 - p).norm_squared();
            if d < best.0 {
                best = (d, s);
            }
            s += 0.05;
        }
        best.1
    }
}

/// Builds the mapping route around the block of `world`: clockwise seen from above when the
/// rows run along +x, starting just past the start corner of row 0, heading along the start
/// headland. Checked for drivability.
pub fn mapping_route(world: &World, laps: u32) -> Result<Route, RouteError> {
    if laps == 0 {
        return Err(RouteError::Laps(laps));
    }
    let b = &world.config.block;
    let v = &world.config.vehicle;
    let width = (b.rows as f64 - 1.0) * b.row_spacing_m;
    let x_s = b.outer_start_post_x() - 0.5 * b.headland_m;
    let x_e = b.outer_end_post_x() + 0.5 * b.headland_m;
    let y_0 = -0.5 * b.row_spacing_m;
    let y_1 = width + 0.5 * b.row_spacing_m;
    let r_min = world.min_turning_radius();
    let r = CORNER_RADIUS_FACTOR * r_min;
    let infeasible = |reason: String| RouteError::Infeasible {
        route: "mapping".into(),
        reason,
    };
    let need = v.width_m + 2.0 * SAFETY_MARGIN_M;
    if b.headland_m < need {
        return Err(infeasible(format!(
            "headland S = {:.2} m is narrower than the vehicle needs to drive along it (width {:.2} m + 2 × {:.2} m margin = {:.2} m)",
            b.headland_m, v.width_m, SAFETY_MARGIN_M, need
        )));
    }
    if 2.0 * r > (x_e - x_s) || 2.0 * r > (y_1 - y_0) {
        return Err(infeasible(format!(
            "block too small for corner turns of radius {r:.2} m"
        )));
    }
    use std::f64::consts::{FRAC_PI_2, PI};
    // Corners in block frame, driving clockwise: (x_s, y_0) → up the start headland → (x_s, y_1)
    // → along the far side → (x_e, y_1) → down the end headland → (x_e, y_0) → back.
    let corners = [
        Vec2::new(x_s, y_1),
        Vec2::new(x_e, y_1),
        Vec2::new(x_e, y_0),
        Vec2::new(x_s, y_0),
    ];
    let dirs = [
        Vec2::new(0.0, 1.0),
        Vec2::new(1.0, 0.0),
        Vec2::new(0.0, -1.0),
        Vec2::new(-1.0, 0.0),
    ];
    let start = Vec2::new(x_s, y_0 + r);
    let mut segs_block = Vec::new();
    let mut pos = start;
    for _ in 0..laps {
        for k in 0..4 {
            let c = corners[k];
            let d_in = dirs[k];
            let d_out = dirs[(k + 1) % 4];
            let arc_start = c - d_in * r;
            segs_block.push(Segment::Line {
                a: pos,
                b: arc_start,
            });
            // Right turn: centre lies to the right of the incoming direction.
            let right = Vec2::new(d_in.y, -d_in.x);
            let center = arc_start + right * r;
            let start_ang = (arc_start - center).y.atan2((arc_start - center).x);
            segs_block.push(Segment::Arc {
                center,
                radius: r,
                start: start_ang,
                sweep: -FRAC_PI_2,
            });
            pos = c + d_out * r;
        }
    }
    // Segments are in the block frame; place them in the world.
    let heading = b.heading_deg.to_radians();
    let segments: Vec<Segment> = segs_block
        .into_iter()
        .map(|s| match s {
            Segment::Line { a, b } => Segment::Line {
                a: world.to_world(a),
                b: world.to_world(b),
            },
            Segment::Arc {
                center,
                radius,
                start,
                sweep,
            } => {
                let mut st = start + heading;
                if st > PI {
                    st -= 2.0 * PI;
                }
                Segment::Arc {
                    center: world.to_world(center),
                    radius,
                    start: st,
                    sweep,
                }
            }
        })
        .collect();
    let route = Route::new(segments);
    check_drivable(world, &route, "mapping")?;
    Ok(route)
}

/// Checks turn radii, free space and obstacle clearance along `route`.
pub fn check_drivable(world: &World, route: &Route, name: &str) -> Result<(), RouteError> {
    let r_min = world.min_turning_radius();
    for s in &route.segments {
        if let Segment::Arc { radius, .. } = s {
            if *radius < r_min {
                return Err(RouteError::Infeasible {
                    route: name.into(),
                    reason: format!("a turn of radius {radius:.2} m is tighter than the turning radius R = {r_min:.2} m"),
                });
            }
        }
    }
    let b = &world.config.block;
    let v = &world.config.vehicle;
    let width = (b.rows as f64 - 1.0) * b.row_spacing_m;
    let (x_lo, x_hi) = b.x_extent();
    let (y_lo, y_hi) = (-b.side_margin_m, width + b.side_margin_m);
    let rear = v.length_m - v.front_overhang_m;
    let mut obstacles: Vec<(Vec2, f64, String)> = Vec::new();
    for l in &world.landmarks {
        obstacles.push((
            Vec2::new(l.world[0], l.world[1]),
            world.config.landmarks.post_radius_m,
            format!("landmark post {}", l.id),
        ));
    }
    for (i, r) in world.config.landmarks.extra_reflectors.iter().enumerate() {
        obstacles.push((
            Vec2::from(world.reflectors[i].world),
            r.radius_m,
            format!("reflector {i} ({})", r.kind),
        ));
    }
    for (i, t) in world.trees.iter().enumerate() {
        obstacles.push((
            Vec2::from(t.world),
            t.trunk_radius,
            format!("tree {i} of row {}", t.row),
        ));
    }
    for (i, o) in world.obstacles.iter().enumerate() {
        // Boxes as their circumscribed circle: conservative.
        let r = match o.footprint {
            orchard_world::ObstacleFootprint::Circle { radius, .. } => radius,
            orchard_world::ObstacleFootprint::Box { corners } => {
                (Vec2::from(corners[0]) - Vec2::from(o.world)).norm()
            }
        };
        obstacles.push((
            Vec2::from(o.world),
            r,
            format!("obstacle {i} ({:?})", o.kind).to_lowercase(),
        ));
    }
    let mut s = 0.0;
    while s <= route.length() {
        let (p, h, _) = route.at(s);
        let fwd = Vec2::new(h.cos(), h.sin());
        let left = Vec2::new(-fwd.y, fwd.x);
        let hw = 0.5 * v.width_m;
        let corners = [
            p - fwd * rear + left * hw,
            p - fwd * rear - left * hw,
            p + fwd * v.front_overhang_m - left * hw,
            p + fwd * v.front_overhang_m + left * hw,
        ];
        for c in corners {
            let cb = world.to_block(c);
            if cb.x < x_lo || cb.x > x_hi || cb.y < y_lo || cb.y > y_hi {
                return Err(RouteError::Infeasible {
                    route: name.into(),
                    reason: format!(
                        "at {s:.1} m along the route the vehicle leaves the free space (block x {:.2}, y {:.2} outside [{x_lo:.2}, {x_hi:.2}] × [{y_lo:.2}, {y_hi:.2}]); headland S = {:.2} m, turning radius R = {r_min:.2} m",
                        cb.x, cb.y, b.headland_m
                    ),
                });
            }
        }
        for (o, rad, what) in &obstacles {
            if (o - p).norm() > 6.0 {
                continue;
            }
            let d = crate::vehicle::footprint_distance(&corners, *o) - rad;
            if d < SAFETY_MARGIN_M {
                return Err(RouteError::Infeasible {
                    route: name.into(),
                    reason: format!(
                        "at {s:.1} m along the route the vehicle passes {d:.2} m from {what} (margin {SAFETY_MARGIN_M} m); headland S = {:.2} m, row spacing W = {:.2} m, turning radius R = {r_min:.2} m",
                        b.headland_m, b.row_spacing_m
                    ),
                });
            }
        }
        s += CHECK_STEP_M;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_mapping_routes_are_drivable_and_closed() {
        for name in ["flat", "steep", "narrow"] {
            let w = orchard_world::load(name, None).unwrap();
            let r = mapping_route(&w, 2).unwrap_or_else(|e| panic!("{name}: {e}"));
            let (a, ha, _) = r.at(0.0);
            let (b, hb, _) = r.at(r.length());
            assert!(
                (a - b).norm() < 1e-9 && orchard_core::wrap_angle(ha - hb).abs() < 1e-9,
                "{name}: route must end where it starts"
            );
        }
    }

    #[test]
    fn short_headland_is_refused_with_the_numbers() {
        let (text, origin) = orchard_world::read_source("flat").unwrap();
        let mut c = orchard_world::parse(&text, &origin).unwrap();
        c.block.headland_m = 1.5;
        c.landmarks.extra_reflectors.clear();
        let w = orchard_world::World::build(c).unwrap();
        let e = mapping_route(&w, 2).unwrap_err().to_string();
        assert!(
            e.contains("headland S = 1.50 m") && e.contains("width 1.50 m"),
            "{e}"
        );
    }

    #[test]
    fn corner_turns_too_close_to_the_posts_are_refused() {
        let (text, origin) = orchard_world::read_source("flat").unwrap();
        let mut c = orchard_world::parse(&text, &origin).unwrap();
        c.block.headland_m = 2.4;
        c.landmarks.extra_reflectors.clear();
        let w = orchard_world::World::build(c).unwrap();
        let e = mapping_route(&w, 1).unwrap_err().to_string();
        assert!(e.contains("turning radius R = 3.63 m"), "{e}");
    }

    #[test]
    fn zero_laps_is_an_error() {
        let w = orchard_world::load("flat", None).unwrap();
        assert_eq!(mapping_route(&w, 0).unwrap_err(), RouteError::Laps(0));
    }

    #[test]
    fn arc_points_have_the_arc_radius_and_tangent_heading() {
        let seg = Segment::Arc {
            center: Vec2::new(1.0, 2.0),
            radius: 3.0,
            start: 0.0,
            sweep: -1.0,
        };
        let (p, h, k) = seg.at(1.5);
        assert!(((p - Vec2::new(1.0, 2.0)).norm() - 3.0).abs() < 1e-12);
        assert!((k + 1.0 / 3.0).abs() < 1e-12);
        // Clockwise: the heading is the radius direction turned by −90°.
        let ang = -0.5f64;
        assert!(orchard_core::wrap_angle(h - (ang - std::f64::consts::FRAC_PI_2)).abs() < 1e-12);
    }
}
