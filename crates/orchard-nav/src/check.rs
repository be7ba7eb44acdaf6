//! Drivability check of any sampled path: the curvature limit κ ≤ κ_max = 1/R, the sharpness
//! limit |dκ/ds| ≤ δ̇_max/(L·v) (continuity of curvature), and containment of the vehicle
//! footprint in the free space of one headland — the constraints of the first paper's
//! "Path Generation and Turning" and its Table 1 (row width W, headland length S, turning
//! radius R).
//!
//! Free space: the headland is the strip between the row-end line (the line through the
//! end-of-row posts) and a boundary S beyond it. Every footprint corner must stay at least the
//! clearance inside the boundary. Behind the row-end line, among the trees, a corner is only
//! allowed inside one of the given lane corridors (the lanes the turn leaves and enters),
//! again with the clearance to the tree-row lines. The footprint is a rectangle, so checking
//! its corners against these straight boundaries is exact at each sample.

use orchard_core::Vec2;

use crate::path::PathPoint;
use crate::vehicle::VehicleParams;

/// Relative tolerance on the curvature and sharpness limits (numerical noise only).
pub const LIMIT_TOLERANCE: f64 = 1e-6;

/// One headland: the row-end line and the depth S of free ground beyond it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Headland {
    /// A point on the row-end line (m).
    pub edge_point: Vec2,
    /// Unit normal of the row-end line pointing out of the rows into the headland.
    pub outward: Vec2,
    /// Headland length S: free ground beyond the row-end line (m).
    pub depth_m: f64,
}

impl Headland {
    /// Signed distance of `p` beyond the row-end line (> 0 in the headland).
    pub fn depth_of(&self, p: Vec2) -> f64 {
        (p - self.edge_point).dot(&self.outward)
    }
}

/// A lane between two tree rows where the footprint may be behind the row-end line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corridor {
    /// A point on the lane centre line (m).
    pub point: Vec2,
    /// Unit direction of the lane.
    pub direction: Vec2,
    /// Half the distance between the two tree-row lines (m).
    pub half_width_m: f64,
}

impl Corridor {
    /// Distance of `p` from the lane centre line (m).
    pub fn lateral_of(&self, p: Vec2) -> f64 {
        let d = p - self.point;
        (d.x * self.direction.y - d.y * self.direction.x).abs()
    }
}

/// What is wrong at one sample.
#[derive(Debug, Clone, PartialEq)]
pub enum Violation {
    /// |κ| above κ_max.
    Curvature {
        /// Arc length (m).
        s: f64,
        /// Curvature found (1/m).
        kappa: f64,
        /// Limit (1/m).
        limit: f64,
    },
    /// |dκ/ds| above the sharpness limit (or a curvature jump).
    Sharpness {
        /// Arc length (m).
        s: f64,
        /// Sharpness found (1/m²).
        sharpness: f64,
        /// Limit (1/m²).
        limit: f64,
    },
    /// Consecutive samples further apart than their arc length, or a heading jump.
    Discontinuity {
        /// Arc length (m).
        s: f64,
    },
    /// A footprint corner closer than the clearance to the headland boundary, or beyond it.
    Headland {
        /// Arc length (m).
        s: f64,
        /// Depth of the corner beyond the row-end line (m).
        depth_m: f64,
        /// Allowed depth S − clearance (m).
        limit_m: f64,
    },
    /// A footprint corner behind the row-end line outside every lane corridor.
    Trees {
        /// Arc length (m).
        s: f64,
        /// The corner (m).
        corner: Vec2,
    },
}

/// Result of [`check_path`]: the extreme values found and every violation.
#[derive(Debug, Clone, PartialEq)]
pub struct PathCheck {
    /// Largest |κ| (1/m).
    pub max_curvature: f64,
    /// Largest |dκ/ds| between consecutive samples (1/m²).
    pub max_sharpness: f64,
    /// Deepest footprint corner beyond the row-end line (m).
    pub max_depth_m: f64,
    /// Violations, in path order (at most one of each kind per sample).
    pub violations: Vec<Violation>,
}

impl PathCheck {
    /// True when nothing is violated.
    pub fn ok(&self) -> bool {
        self.violations.is_empty()
    }
}

/// Checks the sampled path `samples` for `vehicle` in `headland`, with `clearance_m` to the
/// headland boundary and to the tree-row lines of `corridors`.
pub fn check_path(
    samples: &[PathPoint],
    vehicle: &VehicleParams,
    headland: &Headland,
    corridors: &[Corridor],
    clearance_m: f64,
) -> PathCheck {
    let kappa_limit = vehicle.max_curvature();
    let sigma_limit = vehicle.max_sharpness();
    let depth_limit = headland.depth_m - clearance_m;
    let mut out = PathCheck {
        max_curvature: 0.0,
        max_sharpness: 0.0,
        max_depth_m: f64::NEG_INFINITY,
        violations: Vec::new(),
    };
    for (i, p) in samples.iter().enumerate() {
        out.max_curvature = out.max_curvature.max(p.curvature.abs());
        if p.curvature.abs() > kappa_limit * (1.0 + LIMIT_TOLERANCE) {
            out.violations.push(Violation::Curvature {
                s: p.s,
                kappa: p.curvature,
                limit: kappa_limit,
            });
        }
        if i > 0 {
            let q = &samples[i - 1];
            let ds = p.s - q.s;
            let jump = (p.position - q.position).norm() > ds + 1e-6
                || (p.heading - q.heading).abs()
                    > kappa_limit * ds * (1.0 + LIMIT_TOLERANCE) + 1e-9;
            if ds <= 0.0 || jump {
                out.violations.push(Violation::Discontinuity { s: p.s });
            } else {
                let sharp = (p.curvature - q.curvature).abs() / ds;
                out.max_sharpness = out.max_sharpness.max(sharp);
                if sharp > sigma_limit * (1.0 + LIMIT_TOLERANCE) + 1e-9 {
                    out.violations.push(Violation::Sharpness {
                        s: p.s,
                        sharpness: sharp,
                        limit: sigma_limit,
                    });
                }
            }
        }
        let corners = vehicle.footprint(&p.pose());
        let deepest = corners
            .iter()
            .map(|c| headland.depth_of(*c))
            .fold(f64::NEG_INFINITY, f64::max);
        out.max_depth_m = out.max_depth_m.max(deepest);
        if deepest > depth_limit {
            out.violations.push(Violation::Headland {
                s: p.s,
                depth_m: deepest,
                limit_m: depth_limit,
            });
        }
        let stray = corners.iter().find(|c| {
            headland.depth_of(**c) < 0.0
                && !corridors
                    .iter()
                    .any(|k| k.lateral_of(**c) <= k.half_width_m - clearance_m)
        });
        if let Some(c) = stray {
            out.violations.push(Violation::Trees { s: p.s, corner: *c });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::path::{Path, Piece};
    use crate::vehicle::SteeringModel;

    fn setup() -> (VehicleParams, Headland, Corridor) {
        let v = VehicleParams::orchard_default(SteeringModel::Paper);
        let h = Headland {
            edge_point: Vec2::zeros(),
            outward: Vec2::new(1.0, 0.0),
            depth_m: 8.0,
        };
        let c = Corridor {
            point: Vec2::zeros(),
            direction: Vec2::new(1.0, 0.0),
            half_width_m: 2.5,
        };
        (v, h, c)
    }

    #[test]
    fn a_step_in_curvature_is_a_sharpness_violation() {
        let (v, h, c) = setup();
        let mut p = Path::new(Vec2::new(-3.0, 0.0), 0.0);
        p.push(Piece::straight(3.0));
        p.push(Piece::arc(1.0, 0.2));
        let r = check_path(&p.sample(0.05), &v, &h, &[c], 0.3);
        assert!(
            r.violations
                .iter()
                .any(|x| matches!(x, Violation::Sharpness { .. })),
            "{r:?}"
        );
        assert!(!r
            .violations
            .iter()
            .any(|x| matches!(x, Violation::Curvature { .. })));
    }

    #[test]
    fn too_tight_an_arc_and_too_deep_a_path_are_found() {
        let (v, h, c) = setup();
        let mut p = Path::new(Vec2::new(-3.0, 0.0), 0.0);
        p.push(Piece::straight(9.0));
        let r = check_path(&p.sample(0.05), &v, &h, &[c], 0.3);
        assert!(matches!(r.violations[0], Violation::Headland { .. }));
        assert!(
            (r.max_depth_m - 8.5).abs() < 1e-9,
            "front bumper 2.5 m ahead of the rear axle at x = 6"
        );
        let mut q = Path::new(Vec2::zeros(), 0.0);
        q.push(Piece::clothoid(0.0, 0.4, 0.3));
        let r = check_path(&q.sample(0.05), &v, &h, &[c], 0.3);
        assert!(r
            .violations
            .iter()
            .any(|x| matches!(x, Violation::Curvature { .. })));
    }

    #[test]
    fn leaving_the_lane_among_the_trees_is_found() {
        let (v, h, c) = setup();
        let mut p = Path::new(Vec2::new(-10.0, 0.0), 0.0);
        p.push(Piece::clothoid(0.0, 0.2, 0.3));
        p.push(Piece::arc(3.0, 0.2));
        let r = check_path(&p.sample(0.05), &v, &h, &[c], 0.3);
        assert!(
            r.violations
                .iter()
                .any(|x| matches!(x, Violation::Trees { .. })),
            "{r:?}"
        );
    }
}
