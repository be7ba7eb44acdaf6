//! Safety checks of the autopilot: an obstacle in the driving corridor, and the map disagreeing
//! with what is seen at a row end. The first paper does not describe obstacle handling; its
//! "Autonomous Navigation" localizes on the row-end posts "when it exits or enters a row", which
//! is what the post check watches.
//!
//! Obstacle rule: a lidar return in the obstacle height band is a corridor point when its
//! nearest route sample lies between the front bumper and [`SafetyConfig::obstacle_distance_m`]
//! beyond it along the route, within half the vehicle width plus the corridor margin of it. It
//! is explained by the map when it lies within `row_band_half_width_m` of a tree-row line (the
//! segment between the row's end posts, extended by 1 m at each end), widened by
//! `row_band_per_height` per metre of the return's height above the vehicle's plane, or within
//! `landmark_radius_m` of a mapped landmark. The widening is the unmodelled tilt: returns are
//! placed in the vehicle's plane, and on a slope of θ a return z above it lies up to z·sin θ
//! from where it is placed (on `steep`, 8° across the rows, canopy 2 m up is placed 0.28 m into
//! the lane, and stopped the vehicle at row entries); an obstacle standing in the lane is still
//! seen by its lower returns, where the band is narrow. The corridor is blocked when the unexplained
//! corridor points of the last `obstacle_lines` scan lines number at least
//! `obstacle_min_points` (single spurious returns never reach that).
//!
//! Post rule: a map post is expected while it is predicted within `post_view_range_m` and
//! ±80° of the vehicle heading. A post expected over `missing_post_after_m` of driving on one
//! leg without being associated once is reported missing. When both posts of the row end the
//! vehicle is entering or leaving are missing and the position 1-σ along the lane exceeds
//! `max_sigma_without_posts_m`, localization cannot place the row end and the vehicle stops.
//!
//! Known failure cases: the obstacle band is measured from the vehicle's own ground plane (or
//! the local ground where it rises), and a return counts only where its scan line crosses a
//! face steeper than 45° (`scan::OBSTACLE_MIN_STEEPNESS`); a ground step or a bank steeper than
//! that within the corridor, as at the foot of a steep hump, still reads as an obstacle
//! (`steep` seed 1 stops on such returns at the front bumper on its humped far headland).

use std::collections::{BTreeMap, VecDeque};

use orchard_core::Vec2;
use orchard_io::map::BlockMap;

use super::config::SafetyConfig;
use crate::path::PathPoint;

/// Extension of each tree-row line beyond its end posts for the explanation test (m).
const ROW_LINE_EXTENSION_M: f64 = 1.0;
/// Every this many route samples are used for the corridor.
const SAMPLE_STRIDE: usize = 2;
/// Half the spacing of the corridor samples, plus a margin for curvature (m).
const SAMPLE_SPACING_M: f64 = 0.5 * SAMPLE_STRIDE as f64 * super::plan::STEP_M + 0.01;
/// Half angle of the view in which a post is expected (rad): 80°.
const POST_VIEW_HALF_ANGLE_RAD: f64 = 80.0 * std::f64::consts::PI / 180.0;

/// Map geometry that explains lidar returns.
#[derive(Debug, Clone)]
pub struct MapGeometry {
    rows: Vec<(Vec2, Vec2)>,
    landmarks: Vec<(usize, Vec2)>,
}

fn segment_distance(p: Vec2, a: Vec2, b: Vec2) -> f64 {
    let d = b - a;
    let l2 = d.norm_squared();
    let t = if l2 > 0.0 {
        ((p - a).dot(&d) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + d * t)).norm()
}

impl MapGeometry {
    /// From the map's rows and landmarks.
    pub fn new(map: &BlockMap) -> Self {
        let pos = |id: usize| {
            map.landmark(id)
                .map(|l| Vec2::new(l.position_m[0], l.position_m[1]))
        };
        let rows = map
            .rows
            .iter()
            .filter_map(|r| {
                let (a, b) = (pos(r.start_landmark)?, pos(r.end_landmark)?);
                let u = (b - a).try_normalize(1e-9)?;
                Some((a - u * ROW_LINE_EXTENSION_M, b + u * ROW_LINE_EXTENSION_M))
            })
            .collect();
        let landmarks = map
            .landmarks
            .iter()
            .map(|l| (l.id, Vec2::new(l.position_m[0], l.position_m[1])))
            .collect();
        MapGeometry { rows, landmarks }
    }

    /// Whether `p` (map frame), `z` above the vehicle's plane, is explained by a tree row or a
    /// landmark.
    pub fn explains(&self, p: Vec2, z: f64, cfg: &SafetyConfig) -> bool {
        let band = cfg.row_band_half_width_m + cfg.row_band_per_height * z.max(0.0);
        self.landmarks
            .iter()
            .any(|(_, q)| (p - q).norm() <= cfg.landmark_radius_m)
            || self
                .rows
                .iter()
                .any(|(a, b)| segment_distance(p, *a, *b) <= band)
    }

    /// Every landmark: (id, position).
    pub fn landmarks(&self) -> impl Iterator<Item = (usize, Vec2)> + '_ {
        self.landmarks.iter().copied()
    }

    /// Position of landmark `id`.
    pub fn landmark(&self, id: usize) -> Option<Vec2> {
        self.landmarks
            .iter()
            .find(|(i, _)| *i == id)
            .map(|(_, p)| *p)
    }
}

/// An obstacle in the corridor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blocked {
    /// Unexplained corridor points over the last lines.
    pub points: usize,
    /// Lines counted.
    pub lines: usize,
    /// Distance of the nearest one ahead of the front bumper, along the route (m).
    pub distance_m: f64,
    /// Its distance from the route (m).
    pub off_route_m: f64,
}

/// Counts unexplained corridor points per scan line.
#[derive(Debug, Clone, Default)]
pub struct ObstacleMonitor {
    recent: VecDeque<(usize, f64, f64)>,
}

impl ObstacleMonitor {
    /// Adds one line's obstacle-band points (map frame, with their height above the vehicle's
    /// plane); `samples` is the route ahead of the
    /// vehicle (starting at the closest sample) and `s_bumper` the arc length of the front
    /// bumper. Returns the blockage over the last lines, if any.
    pub fn push_line(
        &mut self,
        points: impl Iterator<Item = (Vec2, f64)>,
        samples: &[PathPoint],
        s_bumper: f64,
        half_width_m: f64,
        geo: &MapGeometry,
        cfg: &SafetyConfig,
    ) -> Option<Blocked> {
        let s_max = s_bumper + cfg.obstacle_distance_m;
        let ahead: Vec<&PathPoint> = samples
            .iter()
            .filter(|q| q.s >= s_bumper - 0.5 * super::plan::STEP_M)
            .take_while(|q| q.s <= s_max)
            .step_by(SAMPLE_STRIDE)
            .collect();
        let (mut count, mut nearest, mut off) = (0usize, f64::INFINITY, 0.0);
        if let Some(first) = ahead.first() {
            let reach = cfg.obstacle_distance_m + half_width_m + 1.0;
            for (p, z) in points {
                if (p - first.position).norm() > reach {
                    continue;
                }
                let Some((q, _)) = ahead
                    .iter()
                    .map(|q| (q, (p - q.position).norm_squared()))
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                else {
                    continue;
                };
                // Beyond either end of the corridor the nearest sample is an end sample, and the
                // point lies more than half a sample spacing along it.
                let (t, r) = (q.tangent(), p - q.position);
                let d = (t.x * r.y - t.y * r.x).abs();
                if t.dot(&r).abs() > SAMPLE_SPACING_M || d > half_width_m || geo.explains(p, z, cfg)
                {
                    continue;
                }
                count += 1;
                let along = (q.s - s_bumper).max(0.0);
                if along < nearest {
                    nearest = along;
                    off = d;
                }
            }
        }
        self.recent.push_back((count, nearest, off));
        while self.recent.len() > cfg.obstacle_lines {
            self.recent.pop_front();
        }
        let total: usize = self.recent.iter().map(|r| r.0).sum();
        if total < cfg.obstacle_min_points {
            return None;
        }
        let (_, d, o) = self
            .recent
            .iter()
            .copied()
            .filter(|r| r.0 > 0)
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        Some(Blocked {
            points: total,
            lines: self.recent.len(),
            distance_m: d,
            off_route_m: o,
        })
    }
}

/// Driving while a post is out of view that ends its pass (m).
const PASS_GAP_M: f64 = 5.0;

/// One pass of a post through the view.
#[derive(Debug, Clone, Copy, Default)]
struct PostPass {
    in_view_m: f64,
    out_of_view_m: f64,
    seen: bool,
    reported: bool,
}

/// Expected-post bookkeeping (module docs): per post, the current pass through the view.
#[derive(Debug, Clone, Default)]
pub struct PostMonitor {
    passes: BTreeMap<usize, PostPass>,
}

impl PostMonitor {
    /// Accounts `ds` of driving from pose (p, θ) for every map post; returns the posts newly
    /// found missing with the distance driven while they were expected.
    pub fn drive(
        &mut self,
        p: Vec2,
        theta: f64,
        ds: f64,
        geo: &MapGeometry,
        cfg: &SafetyConfig,
    ) -> Vec<(usize, f64)> {
        let mut out = Vec::new();
        for &(id, q) in &geo.landmarks {
            let d = q - p;
            let bearing = orchard_core::wrap_angle(d.y.atan2(d.x) - theta);
            let pass = self.passes.entry(id).or_default();
            if d.norm() <= cfg.post_view_range_m && bearing.abs() <= POST_VIEW_HALF_ANGLE_RAD {
                pass.in_view_m += ds.abs();
                pass.out_of_view_m = 0.0;
                if !pass.seen && !pass.reported && pass.in_view_m >= cfg.missing_post_after_m {
                    pass.reported = true;
                    out.push((id, pass.in_view_m));
                }
            } else {
                pass.out_of_view_m += ds.abs();
                if pass.out_of_view_m > PASS_GAP_M {
                    *pass = PostPass::default();
                }
            }
        }
        out
    }

    /// Marks post `id` as associated in its current pass.
    pub fn seen(&mut self, id: usize) {
        let pass = self.passes.entry(id).or_default();
        pass.seen = true;
        pass.reported = false;
    }

    /// Whether post `id` is missing in its current pass.
    pub fn missing(&self, id: usize) -> bool {
        self.passes.get(&id).is_some_and(|p| p.reported && !p.seen)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two rows 5 m apart along x from 0 to 50 m (posts at the ends), the lane between them
    /// along y = 2.5.
    fn lane() -> (MapGeometry, Vec<PathPoint>) {
        let m = BlockMap::straight_rows(&[0.0, 5.0], 0.0, 50.0, 0.01);
        let samples = (0..200)
            .map(|i| PathPoint {
                s: 0.1 * i as f64,
                position: Vec2::new(10.0 + 0.1 * i as f64, 2.5),
                heading: 0.0,
                curvature: 0.0,
            })
            .collect();
        (MapGeometry::new(&m), samples)
    }

    #[test]
    fn the_row_band_widens_with_height_for_the_unmodelled_tilt() {
        let (geo, _) = lane();
        let cfg = SafetyConfig::default();
        // 1.5 m from the row line: canopy 2 m up (placed up to 0.36 m off on a 10° slope) is
        // the row's; the same place at knee height is not.
        let p = Vec2::new(20.0, 1.5);
        assert!(geo.explains(p, 2.0, &cfg));
        assert!(!geo.explains(p, 0.5, &cfg));
        // Without the widening, neither is.
        let flat = SafetyConfig {
            row_band_per_height: 0.0,
            ..cfg.clone()
        };
        assert!(!geo.explains(p, 2.0, &flat));
    }

    #[test]
    fn a_person_in_the_corridor_beside_a_row_still_blocks_it() {
        let (geo, samples) = lane();
        let cfg = SafetyConfig::default();
        let half = 1.05;
        // The bumper at x = 12. A person 1.5 m ahead of it, 0.9 m off the route towards the row
        // (1.6 m from the row line): returns from the shins to the head, a few per line.
        let person: Vec<(Vec2, f64)> = (0..8)
            .map(|k| (Vec2::new(13.5 + 0.02 * k as f64, 1.6), 0.3 + 0.2 * k as f64))
            .collect();
        let mut mon = ObstacleMonitor::default();
        let mut blocked = None;
        for _ in 0..cfg.obstacle_lines {
            blocked = mon.push_line(person.iter().copied(), &samples, 2.0, half, &geo, &cfg);
        }
        let b = blocked.expect("the person blocks the corridor");
        assert!(
            b.points >= cfg.obstacle_min_points && (b.distance_m - 1.5).abs() < 0.2,
            "{b:?}"
        );
        // Canopy hanging 1.9-2 m up 1.0 m off the route (inside the corridor) does not.
        let canopy: Vec<(Vec2, f64)> = (0..8)
            .map(|k| {
                (
                    Vec2::new(13.5 + 0.05 * k as f64, 1.5),
                    1.9 + 0.01 * k as f64,
                )
            })
            .collect();
        let mut mon = ObstacleMonitor::default();
        let mut blocked = None;
        for _ in 0..cfg.obstacle_lines {
            blocked = mon.push_line(canopy.iter().copied(), &samples, 2.0, half, &geo, &cfg);
        }
        assert!(blocked.is_none(), "{blocked:?}");
    }
}
