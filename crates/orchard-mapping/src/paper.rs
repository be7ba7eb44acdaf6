//! The first paper's map correction ("Loop Closure" and "Dealing with Irregular Terrain").
//!
//! **Loop closure.** The drive starts and ends at the same block corner, so the first landmark
//! seen is seen again at the end. With γ_x, γ_y, γ_θ the gap between its first and its last
//! sighting as estimated by the odometry, S the driving distance between those two sightings
//! and S' the distance from the first sighting to the current one, every sighting's vehicle pose
//! is corrected by c = γ·S'/S on x, y and θ, and the landmark re-registered from it. Our
//! reading of the gaps: a single landmark carries no orientation, so γ_θ is the rotation
//! between the odometry directions from the first landmark to a second one seen at the start
//! and seen again at the end (falling back to the heading gap between the end and the start of
//! the drive when no second landmark is seen twice: the protocol ends the drive at the start
//! corner, roughly in the start orientation); γ_x, γ_y is the landmark position gap once γ_θ is
//! applied at the last sighting, so that the first and last sightings of the first landmark
//! coincide exactly, as the paper requires.
//!
//! **Corner landmarks.** On steep blocks four extra landmarks stand beside the outermost row
//! ends, on the line of the row ends (perpendicular to the rows). One side at a time, the
//! heading drift along the side is removed by forcing the segment from the first extra
//! landmark to its row end to be parallel to the segment from the last row end to the other
//! extra landmark: the rotation needed is spread linearly over the segments in between, and the
//! other landmarks are re-chained from odometry ([`straighten_side`]). The two sides are then
//! placed on the map parallel to each other ([`place_sides`]).
//!
//! Known failure cases, as in the paper:
//! - the first landmark's last sighting is found by nearest odometry position; when drift at
//!   the end exceeds half the landmark spacing another post is taken and the whole map is
//!   bent (`paper::tests::loop_closure_takes_the_wrong_post_when_drift_exceeds_half_spacing`);
//! - the correction is linear in distance, so drift concentrated in one place (slip on a steep
//!   headland) is spread over the whole drive and landmarks between are misplaced
//!   (`paper::tests::concentrated_drift_is_only_partly_corrected`);
//! - without a sighting of the first landmark at the end there is no loop closure at all
//!   ([`PaperError::NoLoop`]).

use orchard_core::{wrap_angle, Vec2};

use crate::registration::{Pass, Sighting};

/// Gate for recognising the first landmark at the end of the drive (m): half the usual 5 m
/// distance between row-end posts, beyond which the nearest post is as likely another one.
pub const LOOP_GATE_M: f64 = 2.5;
/// Smallest distance between the two landmarks that fix the rotation gap (m).
pub const MIN_PAIR_DISTANCE_M: f64 = 3.0;
/// Share of the last lap (by distance) searched for the first landmark's last sighting.
pub const LOOP_SEARCH_FRACTION: f64 = 0.5;

/// Why the paper's correction could not be applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PaperError {
    /// No landmark was detected at all.
    #[error("no landmark detected: nothing to close the loop on")]
    NoLandmarks,
    /// The first landmark was not seen again near the end of the drive.
    #[error("loop closure: the first landmark (seen at {first_x:.2}, {first_y:.2} m) was not seen within {gate:.1} m during the last {fraction:.0} % of the final lap; the drive must end at its start corner")]
    NoLoop {
        /// Its first position (odometry frame).
        first_x: f64,
        /// Its first position (odometry frame).
        first_y: f64,
        /// Gate used.
        gate: f64,
        /// Searched share of the final lap, percent.
        fraction: f64,
    },
}

/// The loop-closure gaps and distances.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopClosure {
    /// Index of the pass holding the first landmark's first sighting.
    pub first_pass: usize,
    /// Index of the pass holding its last sighting.
    pub last_pass: usize,
    /// γ_x, γ_y (m) and γ_θ (rad).
    pub gamma: [f64; 3],
    /// Odometry distance at the first sighting (m).
    pub s_first: f64,
    /// S: distance between the first and last sightings (m).
    pub s_total: f64,
    /// Distance between the two odometry positions of the first landmark before correction (m).
    pub gap_m: f64,
}

impl LoopClosure {
    /// Correction (c_x, c_y, c_θ) = γ·S'/S at a sighting, S' clamped to [0, S].
    pub fn correction(&self, s: &Sighting) -> (f64, f64, f64) {
        let f = if self.s_total > 0.0 { ((s.pose.distance - self.s_first) / self.s_total).clamp(0.0, 1.0) } else { 0.0 };
        (self.gamma[0] * f, self.gamma[1] * f, self.gamma[2] * f)
    }
    /// Corrected landmark position of a sighting.
    pub fn corrected(&self, s: &Sighting) -> Vec2 {
        let (dx, dy, dt) = self.correction(s);
        s.position(dx, dy, dt)
    }
}

/// Finds the loop: the first pass, and among passes starting in the last
/// [`LOOP_SEARCH_FRACTION`] of the final lap the one nearest to it in odometry.
///
/// `heading_gap` is the odometry heading at the start of the drive minus the heading at its
/// end, whole turns removed.
pub fn close_loop(passes: &[Pass], total_distance: f64, laps: usize, heading_gap: f64) -> Result<LoopClosure, PaperError> {
    let first = passes.first().ok_or(PaperError::NoLandmarks)?;
    let p0 = first.mean();
    let lap_len = total_distance / laps.max(1) as f64;
    let s_from = total_distance - LOOP_SEARCH_FRACTION * lap_len;
    let best = passes
        .iter()
        .enumerate()
        .skip(1)
        .filter(|(_, p)| p.last().pose.distance >= s_from)
        .map(|(i, p)| (i, (p.mean() - p0).norm()))
        .filter(|(_, d)| *d <= LOOP_GATE_M)
        .min_by(|a, b| a.1.total_cmp(&b.1));
    let Some((last_pass, gap_m)) = best else {
        return Err(PaperError::NoLoop { first_x: p0.x, first_y: p0.y, gate: LOOP_GATE_M, fraction: 100.0 * LOOP_SEARCH_FRACTION });
    };
    let (a, b) = (first.first(), passes[last_pass].last());
    let end_passes = |skip: usize| passes.iter().enumerate().filter(move |(i, p)| *i != skip && *i != last_pass && p.last().pose.distance >= s_from);
    // A second landmark seen near the start and again at the end fixes the rotation gap.
    let second = passes.iter().enumerate().skip(1).filter(|(_, p)| p.first().pose.distance < a.pose.distance + MIN_PAIR_DISTANCE_M.max(0.1 * lap_len)).find_map(|(i, p)| {
        let v0 = p.mean() - p0;
        if v0.norm() < MIN_PAIR_DISTANCE_M {
            return None;
        }
        let end_l1 = passes[last_pass].mean();
        let q = end_passes(i).map(|(_, q)| q).min_by(|x, y| (x.mean() - p.mean()).norm().total_cmp(&(y.mean() - p.mean()).norm()))?;
        ((q.mean() - p.mean()).norm() <= LOOP_GATE_M).then(|| {
            let v1 = q.mean() - end_l1;
            wrap_angle(v0.y.atan2(v0.x) - v1.y.atan2(v1.x))
        })
    });
    let gamma_theta = wrap_angle(second.unwrap_or(heading_gap));
    let gap = a.position(0.0, 0.0, 0.0) - b.position(0.0, 0.0, gamma_theta);
    Ok(LoopClosure { first_pass: 0, last_pass, gamma: [gap.x, gap.y, gamma_theta], s_first: a.pose.distance, s_total: b.pose.distance - a.pose.distance, gap_m })
}

/// Straightens one side's landmarks (ordered along the side, extra landmarks first and last):
/// rotates the chain of segments so the last segment becomes parallel to the first, spreading
/// the rotation linearly over the segments; the first landmark stays put.
pub fn straighten_side(points: &[Vec2]) -> Vec<Vec2> {
    let m = points.len();
    if m < 4 {
        return points.to_vec();
    }
    let seg: Vec<Vec2> = points.windows(2).map(|w| w[1] - w[0]).collect();
    let ang = |v: &Vec2| v.y.atan2(v.x);
    let delta = wrap_angle(ang(&seg[seg.len() - 1]) - ang(&seg[0]));
    let n = seg.len();
    let mut out = Vec::with_capacity(m);
    let mut p = points[0];
    out.push(p);
    for (k, s) in seg.iter().enumerate() {
        let r = nalgebra::Rotation2::new(-delta * k as f64 / (n - 1) as f64);
        p += r * s;
        out.push(p);
    }
    out
}

/// Direction of a straightened side: its first segment.
pub fn side_direction(points: &[Vec2]) -> Option<Vec2> {
    let d = points.get(1)? - points.first()?;
    (d.norm() > 1e-9).then(|| d.normalize())
}

/// Places the end side parallel to the start side: rotates `end` about its centroid so its
/// direction matches `start`'s (or its opposite, whichever is nearer).
pub fn place_sides(start: &[Vec2], end: &[Vec2]) -> Vec<Vec2> {
    let (Some(ds), Some(de)) = (side_direction(start), side_direction(end)) else {
        return end.to_vec();
    };
    let mut rot = wrap_angle(ds.y.atan2(ds.x) - de.y.atan2(de.x));
    if rot.abs() > std::f64::consts::FRAC_PI_2 {
        rot = wrap_angle(rot + std::f64::consts::PI);
    }
    let c = end.iter().fold(Vec2::zeros(), |a, p| a + p) / end.len() as f64;
    let r = nalgebra::Rotation2::new(rot);
    end.iter().map(|p| c + r * (p - c)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::odometry::PlanarPose;
    use orchard_core::Stamp;

    fn sighting(x: f64, y: f64, theta: f64, s: f64) -> Sighting {
        // A landmark straight ahead, 2 m away.
        Sighting { stamp: Stamp((s * 1e9) as u64), pose: PlanarPose { stamp: Stamp((s * 1e9) as u64), x, y, theta, distance: s }, range: 2.0, bearing: 0.0 }
    }

    fn pass(x: f64, y: f64, theta: f64, s: f64) -> Pass {
        Pass { sightings: vec![sighting(x, y, theta, s), sighting(x, y, theta, s + 0.1)], lap: 0 }
    }

    #[test]
    fn loop_closure_aligns_first_and_last_sighting_and_is_linear_in_distance() {
        let passes = vec![pass(0.0, 0.0, 0.0, 0.0), pass(50.0, 0.0, 0.0, 50.0), pass(0.6, -0.4, 0.02, 100.0)];
        let lc = close_loop(&passes, 100.2, 1, 0.02).unwrap();
        assert_eq!(lc.last_pass, 2);
        let a = lc.corrected(passes[0].first());
        let b = lc.corrected(passes[2].last());
        assert!((a - b).norm() < 1e-9, "first and last sightings must coincide");
        let (cx, _, ct) = lc.correction(passes[1].first());
        assert!((cx - lc.gamma[0] * 0.5).abs() < 1e-3 && (ct - lc.gamma[2] * 0.5).abs() < 1e-3);
    }

    #[test]
    fn loop_closure_takes_the_wrong_post_when_drift_exceeds_half_spacing() {
        // Posts at y = 0 and y = 5; by the end odometry has drifted 3 m: the neighbour post is
        // now the nearest to the first landmark.
        let passes = vec![pass(0.0, 0.0, 0.0, 0.0), pass(0.0, 3.0 - 5.0 + 0.5, 0.0, 99.0), pass(0.0, 3.0, 0.0, 100.0)];
        let lc = close_loop(&passes, 100.2, 1, 0.02).unwrap();
        assert_eq!(lc.last_pass, 1, "the paper's nearest-landmark closure picks the wrong post");
    }

    #[test]
    fn no_loop_without_a_final_sighting() {
        let passes = vec![pass(0.0, 0.0, 0.0, 0.0), pass(40.0, 0.0, 0.0, 40.0)];
        assert!(matches!(close_loop(&passes, 100.0, 1, 0.0), Err(PaperError::NoLoop { .. })));
        assert_eq!(close_loop(&[], 100.0, 1, 0.0), Err(PaperError::NoLandmarks));
    }

    #[test]
    fn concentrated_drift_is_only_partly_corrected() {
        // All 1 m of drift happens at S = 90 m; the linear correction at S = 50 m applies half
        // of it where none was needed.
        let passes = vec![pass(0.0, 0.0, 0.0, 0.0), pass(50.0, 0.0, 0.0, 50.0), pass(0.0, 1.0, 0.0, 100.0)];
        let lc = close_loop(&passes, 100.2, 1, 0.02).unwrap();
        let mid = lc.corrected(passes[1].first());
        assert!((mid - Vec2::new(52.0, 0.0)).norm() > 0.4);
    }

    #[test]
    fn straightening_makes_end_segments_parallel() {
        // A side bent by a steady heading drift of 1° per segment.
        let mut pts = vec![Vec2::zeros()];
        for k in 0..9 {
            let a = std::f64::consts::FRAC_PI_2 + (k as f64).to_radians();
            let l = *pts.last().unwrap();
            pts.push(l + Vec2::new(a.cos(), a.sin()) * 5.0);
        }
        let s = straighten_side(&pts);
        let d0 = s[1] - s[0];
        let d1 = s[9] - s[8];
        assert!((d0.y.atan2(d0.x) - d1.y.atan2(d1.x)).abs() < 1e-9);
        assert!((s[9].x).abs() < 1e-6, "a steady drift is removed entirely: the side is straight");
        let other: Vec<Vec2> = s.iter().map(|p| nalgebra::Rotation2::new(0.1) * p + Vec2::new(100.0, 0.0)).collect();
        let placed = place_sides(&s, &other);
        let d = side_direction(&placed).unwrap();
        assert!((d - side_direction(&s).unwrap()).norm() < 1e-9);
    }
}
