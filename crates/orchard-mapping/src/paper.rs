//! The first paper's map correction ("Loop Closure" and "Dealing with Irregular Terrain").
//!
//! **Loop closure.** The drive starts and ends at the same block corner, so the first landmark
//! seen (the *anchor*) is seen again each time the vehicle comes back to that corner: once per
//! lap. With γ_x, γ_y, γ_θ the gap between the anchor's first sighting and a later one as
//! estimated by the odometry, S the driving distance between the two and S' the distance from
//! the first to the current sighting, the paper corrects by c = γ·S'/S on x, y and θ. Our
//! reading, with the reasons:
//! - **The correction is applied to the path** ("post-optimize the encoder odometry by smoothing
//!   the vehicle's path"): c_θ corrects the vehicle heading and the positions are re-integrated
//!   from the encoder distances with the corrected heading; c_x, c_y then close what is left of
//!   the anchor's gap. Correcting only the final ray by c_θ leaves the position error that the
//!   heading error has already integrated into the path (metres after one lap of a 110 m
//!   block, `tests::path_correction_removes_a_steady_heading_bias`).
//! - **One loop per lap**, each closed in turn on the anchor's first sighting ([`close_loops`]):
//!   the drive returns to the start corner after every lap, so the drift to bridge is one
//!   lap's (1.3-3.1 m on `flat`), not the whole drive's. Before a later loop is closed the previous loop's heading-correction rate is
//!   extrapolated (the heading drift is dominated by steady causes: steering-encoder offset,
//!   understeer), so the anchor is looked for where it is expected; the final correction over
//!   each loop is still one linear ramp in distance.
//! - **A later loop may close on another post**: when the anchor is not seen again at the end
//!   of a later lap (the first landmark was seen some way into the drive, and the drive stops
//!   at the start corner short of it), that loop is closed on a post seen at the end of the
//!   previous loop, whose place that loop's closure has already fixed. Without it the second
//!   lap stays uncorrected, and its posts, no longer meeting the first lap's, are dropped as
//!   seen once.
//! - **The laps judge the first loop** ([`close_loops_consistently`]): the paper's knowledge
//!   that each landmark appears at one place on every lap is used as a check. When the
//!   loop-closed drive leaves posts seen in one visit only, the first loop is closed again on
//!   each other post seen at the start of the drive, and the closure leaving the fewest such
//!   posts is kept.
//! - **The anchor is recognised by the posts around it** ([`find_anchor`]): the paper knows
//!   that its first and last landmark are one post because the drive starts and stops beside
//!   it. The heading drift of one lap (a 0.03° steering-encoder offset alone turns the
//!   odometry 1.6° per 100 m) moves the anchor's later sighting by more than half the post
//!   spacing, so it is not simply the nearest post: it is the candidate, up to
//!   [`LOOP_SEARCH_RADIUS_M`] away, around which the posts seen at the start of the drive fit
//!   best, counting a post as missing only where the lidar had it in view. A shift of one post
//!   fits the row seen at the start as well, but leaves the end of the row unmatched.
//! - **γ_θ from the landmarks seen at both ends of the loop**: one landmark has no orientation;
//!   the landmarks seen at the start of the drive and again at the end of the loop form a
//!   constellation whose rotation about the anchor is the heading gap (least squares over all
//!   pairs found, so the longest baselines dominate). Without any pair it falls back to the
//!   odometry heading gap between the two anchor sightings (whole turns removed).
//!
//! **Corner landmarks.** On steep blocks four extra landmarks stand beside the outermost row
//! ends, on the line of the row ends (perpendicular to the rows). One side at a time, the
//! heading drift along the side is removed by forcing the segment from the first extra
//! landmark to its row end to be parallel to the segment from the last row end to the other
//! extra landmark: both are turned to their mean direction, the rotation is spread linearly
//! over the segments in between, and the other landmarks are re-chained from odometry
//! ([`straighten_side`]). The two sides are then placed on the map parallel to each other
//! ([`place_sides`]), and, the rows being parallel, with the same span between the outer rows
//! ([`equalise_spans`]): the paper places "the landmarks on both sides of the block" without
//! saying how, and the grade slip makes a side driven uphill come out long and one driven
//! downhill short, which the loop's gap hardly shows.
//!
//! Known failure cases, as in the paper:
//! - without posts seen around the anchor at the start, its later sighting is found by
//!   nearest odometry position; when the drift over one lap exceeds half the landmark spacing
//!   another post is taken and the whole map is bent
//!   (`paper::tests::a_lone_anchor_is_mistaken_when_drift_exceeds_half_spacing`);
//! - the correction is linear in distance, so drift concentrated in one place (slip on a steep
//!   headland, understeer in the corners) is spread over the whole loop and landmarks between
//!   are misplaced (`paper::tests::concentrated_drift_is_only_partly_corrected`);
//! - without a sighting of the anchor at the end of the first lap there is no loop closure at
//!   all ([`PaperError::NoLoop`]).

use orchard_core::{wrap_angle, Vec2};

use crate::odometry::PlanarPose;
use crate::registration::{pose_at, Pass, Sighting};

/// Gate for recognising the anchor at the end of a lap by its position alone (m): half the
/// usual 5 m distance between row-end posts, beyond which the nearest post is as likely
/// another one. Also the gate of each constellation point's match.
pub const LOOP_GATE_M: f64 = 2.5;
/// How far from its first sighting the anchor is looked for at the end of a lap (m) when the
/// landmarks around it identify it: the drift of one lap on a slippery slope.
pub const LOOP_SEARCH_RADIUS_M: f64 = 10.0;
/// Fewest posts seen around the anchor at the start that a candidate further than
/// [`LOOP_GATE_M`] must match: one neighbour fits a post one along as well as the anchor.
pub const MIN_MATCHED_NEIGHBOURS: usize = 2;
/// Passes of one visit whose positions are closer than this (m) are of one post: well under
/// the row spacing.
pub const SAME_POST_M: f64 = 1.0;
/// Distance ahead of the vehicle within which a taped post is taken to be in the lidar's view
/// (m): the scan sweeps the half-space ahead, and posts beside a lane or headland, 2-4 m off
/// the path, are seen on every pass.
pub const VIEW_RANGE_M: f64 = 6.0;
/// Smallest distance from the anchor of a landmark used for the rotation gap (m): below it the
/// ~2 cm landmark noise makes the pair's direction uncertain by more than half a degree.
pub const MIN_PAIR_DISTANCE_M: f64 = 3.0;
/// Half-width of the window, as a share of one lap's distance, around the expected end of a lap
/// in which the anchor's later sighting is looked for.
pub const LOOP_SEARCH_FRACTION: f64 = 0.25;
/// Share of one lap's distance, from the anchor's sightings, within which passes belong to the
/// constellation that fixes the rotation gap: the start headland, driven in ~12 % of a lap.
pub const CONSTELLATION_FRACTION: f64 = 0.15;
/// Without landmark pairs to measure it, the heading gap of a loop is the odometry heading's
/// difference between the anchor's two sightings only when the vehicle passed it the same way
/// both times: within this (rad, 45°; one lap's drift is a few degrees on `flat`, up to ~17°
/// on `steep`). A pass driven another way (down the outer lane, square to the start headland,
/// on the 3-row block of `tests/paper_mapping.rs`) measures the route's turn, not the drift,
/// and the previous loop's rate is carried on instead.
pub const MAX_LOOP_HEADING_GAP_RAD: f64 = std::f64::consts::FRAC_PI_4;

/// Why the paper's correction could not be applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PaperError {
    /// No landmark was detected at all.
    #[error("no landmark detected: nothing to close the loop on")]
    NoLandmarks,
    /// The first landmark was not seen again at the end of the first lap.
    #[error("loop closure: the first landmark (seen at {first_x:.2}, {first_y:.2} m) was not seen within {gate:.1} m around the end of the first lap (±{fraction:.0} % of a lap); the drive must come back to its start corner")]
    NoLoop {
        /// Its first position (odometry frame).
        first_x: f64,
        /// Its first position (odometry frame).
        first_y: f64,
        /// Gate used.
        gate: f64,
        /// Searched share of a lap on either side of its expected end, percent.
        fraction: f64,
    },
}

/// A function of the distance driven, linear between knots `(S, value)` (S increasing), zero
/// before the first knot and constant after the last: the shape of c = γ·S'/S chained over
/// loops.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Ramp {
    /// Knots `(S, value)`, S increasing.
    pub knots: Vec<(f64, f64)>,
}

impl Ramp {
    /// Value at distance `s`.
    pub fn at(&self, s: f64) -> f64 {
        let Some(&(s0, _)) = self.knots.first() else {
            return 0.0;
        };
        if s <= s0 {
            return 0.0;
        }
        let k = self.knots.partition_point(|&(x, _)| x <= s);
        if k >= self.knots.len() {
            return self.knots[self.knots.len() - 1].1;
        }
        let ((a, va), (b, vb)) = (self.knots[k - 1], self.knots[k]);
        if b > a {
            va + (vb - va) * (s - a) / (b - a)
        } else {
            vb
        }
    }
    /// Value at the last knot (0 without knots).
    pub fn last(&self) -> f64 {
        self.knots.last().map_or(0.0, |k| k.1)
    }
    /// A copy with one more knot at `s` (ignored unless beyond the last knot).
    pub fn with(&self, s: f64, value: f64) -> Ramp {
        let mut r = self.clone();
        if r.knots.last().is_none_or(|k| s > k.0) {
            r.knots.push((s, value));
        }
        r
    }
}

/// Odometry poses with the heading corrected by `heading(S)` and the positions re-integrated
/// from the encoder distances with that heading, then shifted by `(shift_x(S), shift_y(S))`.
pub fn corrected_path(
    poses: &[PlanarPose],
    heading: &Ramp,
    shift_x: &Ramp,
    shift_y: &Ramp,
) -> Vec<PlanarPose> {
    let mut out = Vec::with_capacity(poses.len());
    let Some(first) = poses.first() else {
        return out;
    };
    let (mut x, mut y) = (first.x, first.y);
    let mut th_prev = first.theta + heading.at(first.distance);
    out.push(PlanarPose {
        x: x + shift_x.at(first.distance),
        y: y + shift_y.at(first.distance),
        theta: th_prev,
        ..*first
    });
    for w in poses.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        // The odometry moved by ds along its midpoint heading: recover the signed ds exactly.
        let mid = 0.5 * (a.theta + b.theta);
        let ds = (b.x - a.x) * mid.cos() + (b.y - a.y) * mid.sin();
        let th = b.theta + heading.at(b.distance);
        let mid_c = 0.5 * (th_prev + th);
        x += ds * mid_c.cos();
        y += ds * mid_c.sin();
        th_prev = th;
        out.push(PlanarPose {
            x: x + shift_x.at(b.distance),
            y: y + shift_y.at(b.distance),
            theta: th,
            ..*b
        });
    }
    out
}

/// One closed loop: the anchor seen again at the end of a lap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closure {
    /// Index of the pass the loop is closed on: the anchor's first sighting, or, when the
    /// anchor is not seen again at the end of a later lap, a post seen at the end of the
    /// previous loop ([`close_loops`]).
    pub reference_pass: usize,
    /// Index of the pass holding the reference's later sighting.
    pub closing_pass: usize,
    /// Mean distance driven at that pass (m): the loop ends here.
    pub s_end: f64,
    /// γ_x, γ_y (m) and γ_θ (rad) of this loop (the increments it adds to the correction).
    pub gamma: [f64; 3],
    /// Anchor gap found when looking for it, before this loop's correction (m).
    pub gap_m: f64,
    /// Landmark pairs that fixed γ_θ (0: the odometry heading gap was used).
    pub pairs: usize,
}

/// The paper's loop-closure correction over every lap that could be closed.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopCorrection {
    /// Index of the pass the first loop was closed on: 0, the anchor (the first landmark's
    /// first sighting), unless [`close_loops_consistently`] chose another post.
    pub anchor: usize,
    /// Mean distance driven at the anchor's first pass (m): the correction starts here.
    pub s_start: f64,
    /// The loops closed, in order.
    pub closures: Vec<Closure>,
    /// Corrected odometry poses.
    pub poses: Vec<PlanarPose>,
    /// Heading correction c_θ(S) (rad).
    pub heading: Ramp,
    /// Position corrections c_x(S), c_y(S) (m).
    pub shift: [Ramp; 2],
}

impl LoopCorrection {
    /// Corrected landmark position of a sighting: the paper's range-bearing equations from the
    /// corrected pose at its time.
    pub fn corrected(&self, s: &Sighting) -> Vec2 {
        sighting_on(&self.poses, s)
    }
    /// Lap boundaries (distances where loops were closed), for [`assign_laps`].
    pub fn boundaries(&self) -> Vec<f64> {
        self.closures.iter().map(|c| c.s_end).collect()
    }
}

fn sighting_on(poses: &[PlanarPose], s: &Sighting) -> Vec2 {
    match pose_at(poses, s.stamp) {
        Some(p) => Sighting { pose: p, ..*s }.position(0.0, 0.0, 0.0),
        None => s.position(0.0, 0.0, 0.0),
    }
}

fn pass_mean(poses: &[PlanarPose], p: &Pass) -> Vec2 {
    p.sightings
        .iter()
        .fold(Vec2::zeros(), |a, s| a + sighting_on(poses, s))
        / p.sightings.len().max(1) as f64
}

/// Mean distance driven over a pass's sightings (m).
pub fn pass_distance(p: &Pass) -> f64 {
    p.sightings.iter().map(|s| s.pose.distance).sum::<f64>() / p.sightings.len().max(1) as f64
}

/// Sets each pass's lap: the number of loop ends at or before its mean distance.
pub fn assign_laps(passes: &mut [Pass], boundaries: &[f64]) {
    for p in passes {
        let s = pass_distance(p);
        p.lap = boundaries.iter().filter(|&&b| s >= b - 1e-9).count();
    }
}

/// Closes one loop per lap on the first pass's landmark (module header): for lap k = 1..=laps
/// the anchor is looked for around S = S_anchor + k·lap length, γ_θ is taken from the
/// constellation of landmarks seen at both ends, the heading is corrected linearly over the
/// loop and the path re-integrated, then γ_x, γ_y close the anchor's remaining gap linearly.
/// A loop after the first whose anchor is not seen again is closed on a post seen at the end of
/// the previous loop, latest first (module header). Loops after the first that cannot be closed
/// either way are left out (the correction stays constant after the last loop closed).
pub fn close_loops(
    passes: &[Pass],
    odometry: &[PlanarPose],
    laps: usize,
) -> Result<LoopCorrection, PaperError> {
    close_loops_on(passes, odometry, laps, 0)
}

/// [`close_loops`] with the first loop closed on the post of pass `first_reference` (the
/// anchor's pass is 0; [`first_loop_references`] lists the others that can serve).
pub fn close_loops_on(
    passes: &[Pass],
    odometry: &[PlanarPose],
    laps: usize,
    first_reference: usize,
) -> Result<LoopCorrection, PaperError> {
    let first = passes.first().ok_or(PaperError::NoLandmarks)?;
    let total = odometry.last().map_or(0.0, |p| p.distance);
    let lap_len = total / laps.max(1) as f64;
    let sbar: Vec<f64> = passes.iter().map(pass_distance).collect();
    let s_start = sbar[0];
    let (mut heading, mut sx, mut sy) = (
        Ramp::default().with(s_start, 0.0),
        Ramp::default().with(s_start, 0.0),
        Ramp::default().with(s_start, 0.0),
    );
    let mut closures = Vec::new();
    let mut poses = odometry.to_vec();
    let heading_at = |s: &Sighting| pose_at(odometry, s.stamp).map_or(s.pose.theta, |p| p.theta);
    let (mut prev_end, mut rate) = (s_start, 0.0);
    for k in 1..=laps.max(1) {
        // Provisional path: the previous loop's heading-correction rate carried on.
        let provisional = heading.with(
            total.max(prev_end + 1.0),
            heading.last() + rate * (total - prev_end).max(0.0),
        );
        let trial = corrected_path(odometry, &provisional, &sx, &sy);
        let means: Vec<Vec2> = passes.iter().map(|p| pass_mean(&trial, p)).collect();
        let window = CONSTELLATION_FRACTION * lap_len;
        // The anchor first; after the first loop, the posts seen at the end of the previous
        // loop (latest first), already placed by its closure.
        let mut references: Vec<usize> = (1..passes.len())
            .filter(|&i| k > 1 && sbar[i] <= prev_end && sbar[i] > prev_end - window)
            .collect();
        references.sort_by(|&a, &b| sbar[b].total_cmp(&sbar[a]));
        references.insert(0, if k == 1 { first_reference } else { 0 });
        let found = references.into_iter().find_map(|a| {
            let expected = if a == 0 {
                s_start + k as f64 * lap_len
            } else {
                sbar[a] + lap_len
            };
            let candidates: Vec<usize> = (1..passes.len())
                .filter(|&i| {
                    i != a
                        && (sbar[i] - expected).abs() <= LOOP_SEARCH_FRACTION * lap_len
                        && sbar[i] > prev_end
                })
                .collect();
            find_anchor(&means, &sbar, &trial, a, expected, window, &candidates)
                .map(|(j, gap)| (a, j, gap))
        });
        let Some((a, j, gap_m)) = found else {
            if k == 1 {
                let p0 = first.mean();
                return Err(PaperError::NoLoop {
                    first_x: p0.x,
                    first_y: p0.y,
                    gate: LOOP_SEARCH_RADIUS_M,
                    fraction: 100.0 * LOOP_SEARCH_FRACTION,
                });
            }
            break;
        };
        let s_end = sbar[j];
        // γ_θ: rotation about the anchor taking the constellation seen at the loop's end onto
        // the one seen at the start of the drive.
        let (mut num, mut den, mut pairs) = (0.0, 0.0, 0usize);
        for i in (0..passes.len()).filter(|&i| i != a && (sbar[i] - sbar[a]).abs() < window) {
            let v0 = means[i] - means[a];
            if v0.norm() < MIN_PAIR_DISTANCE_M {
                continue;
            }
            let q = (0..passes.len())
                .filter(|&q| q != j && (sbar[q] - s_end).abs() < window)
                .map(|q| (q, ((means[q] - means[j]) - v0).norm()))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((q, _)) = q.filter(|&(_, d)| d <= LOOP_GATE_M) {
                let v1 = means[q] - means[j];
                num += v1.x * v0.y - v1.y * v0.x;
                den += v1.dot(&v0);
                pairs += 1;
            }
        }
        let loop_len = (s_end - prev_end).max(1e-9);
        let gamma_theta = if pairs > 0 {
            rate * loop_len + num.atan2(den)
        } else {
            let raw = wrap_angle(heading_at(passes[a].first()) - heading_at(passes[j].last()));
            if raw.abs() <= MAX_LOOP_HEADING_GAP_RAD {
                raw - heading.last()
            } else {
                rate * loop_len
            }
        };
        heading = heading.with(s_end, heading.last() + gamma_theta);
        poses = corrected_path(odometry, &heading, &sx, &sy);
        // The shift ramps in from the loop's start: a reference seen after that start (the
        // first loop closed on another post than the anchor) gets part of it too.
        let f = ((sbar[a] - prev_end) / loop_len).clamp(0.0, 0.5);
        let gap = (pass_mean(&poses, &passes[a]) - pass_mean(&poses, &passes[j])) / (1.0 - f);
        sx = sx.with(s_end, sx.last() + gap.x);
        sy = sy.with(s_end, sy.last() + gap.y);
        poses = corrected_path(odometry, &heading, &sx, &sy);
        closures.push(Closure {
            reference_pass: a,
            closing_pass: j,
            s_end,
            gamma: [gap.x, gap.y, gamma_theta],
            gap_m,
            pairs,
        });
        rate = gamma_theta / loop_len;
        prev_end = s_end;
    }
    Ok(LoopCorrection {
        anchor: closures.first().map_or(0, |c: &Closure| c.reference_pass),
        s_start,
        closures,
        poses,
        heading,
        shift: [sx, sy],
    })
}

/// Passes other than the anchor's that can close the first loop: the other posts seen at the
/// start of the drive (within [`CONSTELLATION_FRACTION`] of a lap of the anchor), in the order
/// driven.
pub fn first_loop_references(passes: &[Pass], odometry: &[PlanarPose], laps: usize) -> Vec<usize> {
    let Some(first) = passes.first() else {
        return Vec::new();
    };
    let total = odometry.last().map_or(0.0, |p| p.distance);
    let window = CONSTELLATION_FRACTION * total / laps.max(1) as f64;
    let s0 = pass_distance(first);
    let p0 = pass_mean(odometry, first);
    let mut out: Vec<usize> = (1..passes.len())
        .filter(|&i| {
            pass_distance(&passes[i]) < s0 + window
                && (pass_mean(odometry, &passes[i]) - p0).norm() > SAME_POST_M
        })
        .collect();
    out.sort_by(|&a, &b| pass_distance(&passes[a]).total_cmp(&pass_distance(&passes[b])));
    out
}

/// [`close_loops`], checked by the consistency the paper relies on: each post should come out
/// at one place on every lap. When some posts of the loop-closed drive are seen in one visit
/// only (visits `min_visit_gap` metres of driving apart), the first loop is closed again on
/// each other post seen at the start ([`first_loop_references`]), and the closure leaving the
/// fewest such posts is kept (the anchor's on a tie). This mends a first loop closed one post
/// along when the anchor itself was not detected at the lap's end: its neighbour, a post
/// spacing away, can fit the posts around it as well as the anchor's true place does
/// (`tests::a_first_loop_closed_one_post_along_is_told_by_the_second_lap`).
pub fn close_loops_consistently(
    passes: &[Pass],
    odometry: &[PlanarPose],
    laps: usize,
    min_visit_gap: f64,
) -> Result<LoopCorrection, PaperError> {
    let base = close_loops(passes, odometry, laps)?;
    if laps < 2 {
        return Ok(base);
    }
    let seen_once = |lc: &LoopCorrection| {
        crate::landmark_map::merge(passes, |s| lc.corrected(s))
            .iter()
            .filter(|m| m.visits(min_visit_gap) < 2)
            .count()
    };
    let mut best = (seen_once(&base), base);
    if best.0 == 0 {
        return Ok(best.1);
    }
    for r in first_loop_references(passes, odometry, laps) {
        if let Ok(lc) = close_loops_on(passes, odometry, laps, r) {
            let n = seen_once(&lc);
            if n < best.0 {
                best = (n, lc);
            }
        }
    }
    Ok(best.1)
}

/// The anchor's later sighting among `candidates` (pass indices near the expected end of a
/// lap), with its distance from the anchor's first sighting (module header). `means` are the
/// passes' positions and `path` the vehicle's poses, both on the provisional path.
///
/// Each candidate up to [`LOOP_SEARCH_RADIUS_M`] away is scored by how well the posts seen
/// around it fit those seen around the anchor at the start of the drive, with their rotation
/// fitted: a post that one visit saw and the other did not, though it was in the lidar's view
/// then (within [`VIEW_RANGE_M`] ahead of the vehicle), costs the squared gate, and so does a
/// candidate at the search radius. A candidate one post along the row fits every post seen at
/// the start but leaves a post at the end of the row unmatched; between fits alike, the nearer
/// wins. A candidate beyond [`LOOP_GATE_M`] must match at least [`MIN_MATCHED_NEIGHBOURS`] of
/// the posts seen at the start. With no other post seen at the start, the nearest candidate
/// within [`LOOP_GATE_M`]. Of the chosen post's passes, the one nearest the lap's `expected`
/// end closes the loop.
fn find_anchor(
    means: &[Vec2],
    sbar: &[f64],
    path: &[PlanarPose],
    anchor: usize,
    expected: f64,
    window: f64,
    candidates: &[usize],
) -> Option<(usize, f64)> {
    let start: Vec<Vec2> = (0..means.len())
        .filter(|&i| i != anchor && (sbar[i] - sbar[anchor]).abs() < window)
        .map(|i| means[i] - means[anchor])
        .filter(|v| v.norm() >= 1.0)
        .collect();
    let best = if start.is_empty() {
        candidates
            .iter()
            .map(|&i| (i, (means[i] - means[anchor]).norm()))
            .filter(|&(_, d)| d <= LOOP_GATE_M)
            .min_by(|a, b| a.1.total_cmp(&b.1))?
            .0
    } else {
        best_fit(means, sbar, path, anchor, window, candidates, &start)?
    };
    // The post may have been seen in more than one pass of the visit (the scan plane loses
    // its tape in a turn and finds it again): the loop ends at the pass nearest the lap's
    // expected end.
    candidates
        .iter()
        .filter(|&&c| (means[c] - means[best]).norm() < SAME_POST_M)
        .min_by(|&&a, &&b| {
            (sbar[a] - expected)
                .abs()
                .total_cmp(&(sbar[b] - expected).abs())
        })
        .map(|&c| (c, (means[c] - means[anchor]).norm()))
}

/// The candidate around which the posts fit those seen at the start best ([`find_anchor`]);
/// `start` holds the posts seen at the start, relative to the anchor.
fn best_fit(
    means: &[Vec2],
    sbar: &[f64],
    path: &[PlanarPose],
    anchor: usize,
    window: f64,
    candidates: &[usize],
    start: &[Vec2],
) -> Option<usize> {
    let gate2 = LOOP_GATE_M * LOOP_GATE_M;
    // The vehicle's poses (position and heading) over a visit, relative to a point.
    let poses_near = |s: f64, origin: Vec2| -> Vec<(Vec2, Vec2)> {
        path.iter()
            .filter(|p| (p.distance - s).abs() < window)
            .step_by(5)
            .map(|p| {
                (
                    Vec2::new(p.x, p.y) - origin,
                    Vec2::new(p.theta.cos(), p.theta.sin()),
                )
            })
            .collect()
    };
    let in_view = |poses: &[(Vec2, Vec2)], v: &Vec2| {
        poses.iter().any(|(p, h)| {
            let d = v - p;
            d.norm() <= VIEW_RANGE_M && d.dot(h) > 0.0
        })
    };
    let start_poses = poses_near(sbar[anchor], means[anchor]);
    // The fit's cost and how many posts seen at the start it matches within the gate.
    let score = |j: usize| -> (f64, usize) {
        let around: Vec<Vec2> = (0..means.len())
            .filter(|&q| q != j && (sbar[q] - sbar[j]).abs() < window)
            .map(|q| means[q] - means[j])
            .filter(|v| v.norm() >= 1.0)
            .collect();
        // Match without rotation, fit the rotation on the pairs within the gate.
        let (num, den) = start.iter().fold((0.0, 0.0), |(n, d), v0| {
            match nearest_to(&around, v0).filter(|(_, d2)| *d2 <= gate2) {
                Some((v1, _)) => (n + v0.x * v1.y - v0.y * v1.x, d + v0.dot(&v1)),
                None => (n, d),
            }
        });
        let r = nalgebra::Rotation2::new(if den > 0.0 { num.atan2(den) } else { 0.0 });
        let moved: Vec<Vec2> = start.iter().map(|v0| r * v0).collect();
        let moved_poses: Vec<(Vec2, Vec2)> =
            start_poses.iter().map(|(p, h)| (r * p, r * h)).collect();
        let end_poses = poses_near(sbar[j], means[j]);
        // Posts of `a` that were in view of `b_poses` but have no post of `b` near them.
        let unmatched = |a: &[Vec2], b: &[Vec2], b_poses: &[(Vec2, Vec2)]| -> f64 {
            a.iter()
                .filter(|v| in_view(b_poses, v))
                .map(|v| nearest_to(b, v).map_or(gate2, |(_, d2)| d2.min(gate2)))
                .sum()
        };
        let matched = moved
            .iter()
            .filter(|v| nearest_to(&around, v).is_some_and(|(_, d2)| d2 <= gate2))
            .count();
        (
            unmatched(&moved, &around, &end_poses) + unmatched(&around, &moved, &moved_poses),
            matched,
        )
    };
    let prior = gate2 / (LOOP_SEARCH_RADIUS_M * LOOP_SEARCH_RADIUS_M);
    candidates
        .iter()
        .map(|&j| (j, (means[j] - means[anchor]).norm()))
        .filter(|&(_, d)| d <= LOOP_SEARCH_RADIUS_M)
        .filter_map(|(j, d)| {
            let (cost, matched) = score(j);
            // Beyond the gate the position alone is ambiguous: the posts around must say so.
            (d <= LOOP_GATE_M || matched >= MIN_MATCHED_NEIGHBOURS)
                .then_some((j, cost + prior * d * d))
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|b| b.0)
}

/// The point of `points` nearest to `v`, with its squared distance.
fn nearest_to(points: &[Vec2], v: &Vec2) -> Option<(Vec2, f64)> {
    points
        .iter()
        .map(|p| (*p, (p - v).norm_squared()))
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// Straightens one side's landmarks (ordered along the side, extra landmarks first and last):
/// turns the chain of segments so that its first and last segments become parallel, both
/// turned to their mean direction, spreading the rotation linearly over the segments in
/// between; the first landmark stays put. Neither end is taken as the reference: both corner
/// segments are short (4.5 m on `steep`) and each is sighted in a turn, so each is a few degrees
/// off (docs/BENCHMARKS.md, "Paper method: both corner segments turned, and the sides' spans
/// made equal").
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
        let r = nalgebra::Rotation2::new(delta * (0.5 - k as f64 / (n - 1) as f64));
        p += r * s;
        out.push(p);
    }
    out
}

/// Makes the two sides span the same width between their outermost row ends, the mean of the
/// two spans: the rows are parallel (the paper's method is for such blocks), so the row ends
/// of the two outer rows are as far apart on one side as on the other. Each side is stretched
/// along `direction` about its `first` row end; `first` and `last` index each side's outermost
/// row ends. Returns the sides unchanged if a span is degenerate.
pub fn equalise_spans(
    start: &[Vec2],
    end: &[Vec2],
    direction: Vec2,
    (start_first, start_last): (usize, usize),
    (end_first, end_last): (usize, usize),
) -> (Vec<Vec2>, Vec<Vec2>) {
    let d = direction.normalize();
    let span_s = (start[start_last] - start[start_first]).dot(&d).abs();
    let span_e = (end[end_last] - end[end_first]).dot(&d).abs();
    if !(span_s > 1e-6 && span_e > 1e-6) {
        return (start.to_vec(), end.to_vec());
    }
    let width = 0.5 * (span_s + span_e);
    let stretch = |side: &[Vec2], first: usize, span: f64| -> Vec<Vec2> {
        let p0 = side[first];
        let k = width / span - 1.0;
        side.iter()
            .map(|p| p + d * ((p - p0).dot(&d) * k))
            .collect()
    };
    (
        stretch(start, start_first, span_s),
        stretch(end, end_first, span_e),
    )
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
    use orchard_core::Stamp;

    const STEP_M: f64 = 0.5;
    const SEE_M: f64 = 8.0;
    const ARC_M: f64 = 3.0;

    /// True and odometry poses of `laps` laps (plus 10 m) around a 40 m × 30 m loop with
    /// rounded corners, driven clockwise from (0, 0) heading +y; the odometry heading is off by
    /// `heading_error(S)`.
    fn drive(
        laps: usize,
        heading_error: impl Fn(f64) -> f64,
    ) -> (Vec<PlanarPose>, Vec<PlanarPose>) {
        let n = (ARC_M * std::f64::consts::FRAC_PI_2 / STEP_M).ceil() as usize;
        let turn = std::f64::consts::FRAC_PI_2 / n as f64;
        let mut seg: Vec<f64> = Vec::new();
        for _ in 0..laps {
            for leg in [40.0, 30.0, 40.0, 30.0] {
                seg.extend(std::iter::repeat_n(0.0, (leg / STEP_M) as usize));
                seg.extend(std::iter::repeat_n(-turn, n));
            }
        }
        seg.extend(std::iter::repeat_n(0.0, (10.0 / STEP_M) as usize));
        let (mut t, mut o) = (
            vec![PlanarPose {
                stamp: Stamp(0),
                x: 0.0,
                y: 0.0,
                theta: std::f64::consts::FRAC_PI_2,
                distance: 0.0,
            }],
            Vec::new(),
        );
        o.push(t[0]);
        for (i, dth) in seg.iter().enumerate() {
            let (a, b) = (t[i], o[i]);
            let s = a.distance + STEP_M;
            let th = a.theta + dth;
            let mid = 0.5 * (a.theta + th);
            let stamp = Stamp((i as u64 + 1) * 100_000_000);
            t.push(PlanarPose {
                stamp,
                x: a.x + STEP_M * mid.cos(),
                y: a.y + STEP_M * mid.sin(),
                theta: th,
                distance: s,
            });
            let tho = th + heading_error(s);
            let mido = 0.5 * (b.theta + tho);
            o.push(PlanarPose {
                stamp,
                x: b.x + STEP_M * mido.cos(),
                y: b.y + STEP_M * mido.sin(),
                theta: tho,
                distance: s,
            });
        }
        (t, o)
    }

    /// Posts 4 m right of the start leg and 4 m left of the far leg (x = 36 m), 5 m apart.
    fn posts() -> Vec<Vec2> {
        (1..8)
            .flat_map(|k| {
                [
                    Vec2::new(4.0, 5.0 * k as f64),
                    Vec2::new(32.0, 5.0 * k as f64),
                ]
            })
            .collect()
    }

    /// Passes: every stretch of driving within [`SEE_M`] of a post, a sighting each metre, with
    /// exact range and bearing from the true pose and the odometry pose recorded.
    fn passes(truth: &[PlanarPose], odo: &[PlanarPose], posts: &[Vec2]) -> Vec<Pass> {
        let mut out = Vec::new();
        for p in posts {
            let mut cur: Vec<Sighting> = Vec::new();
            for (i, (t, o)) in truth.iter().zip(odo).enumerate() {
                let rel = p - Vec2::new(t.x, t.y);
                if rel.norm() <= SEE_M {
                    if i % 2 == 0 {
                        cur.push(Sighting {
                            stamp: o.stamp,
                            pose: *o,
                            range: rel.norm(),
                            bearing: wrap_angle(rel.y.atan2(rel.x) - t.theta),
                        });
                    }
                } else if !cur.is_empty() {
                    out.push(Pass {
                        sightings: std::mem::take(&mut cur),
                        lap: 0,
                    });
                }
            }
            if !cur.is_empty() {
                out.push(Pass {
                    sightings: cur,
                    lap: 0,
                });
            }
        }
        out.sort_by_key(|p| p.first().stamp.0);
        out
    }

    /// Largest distance from a corrected pass mean to its true post.
    fn worst(ps: &[Pass], posts: &[Vec2], place: impl Fn(&Sighting) -> Vec2) -> f64 {
        ps.iter()
            .map(|p| {
                let m = p.sightings.iter().fold(Vec2::zeros(), |a, s| a + place(s))
                    / p.sightings.len() as f64;
                posts
                    .iter()
                    .map(|q| (q - m).norm())
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn ramps_are_zero_before_linear_between_and_constant_after() {
        let r = Ramp::default()
            .with(10.0, 0.0)
            .with(20.0, 2.0)
            .with(15.0, 9.0);
        assert_eq!(r.knots.len(), 2, "knots must be appended in increasing S");
        assert_eq!((r.at(5.0), r.at(15.0), r.at(30.0)), (0.0, 1.0, 2.0));
    }

    #[test]
    fn path_correction_removes_a_steady_heading_bias() {
        // A steering offset: heading error growing by 2.5° per 159 m lap, 1.6 m anchor gap per lap.
        let rate = 2.5f64.to_radians() / 159.0;
        let (truth, odo) = drive(2, |s| -rate * s);
        let posts = posts();
        let ps = passes(&truth, &odo, &posts);
        let raw = worst(&ps, &posts, |s| s.position(0.0, 0.0, 0.0));
        let lc = close_loops(&ps, &odo, 2).unwrap();
        assert_eq!(lc.closures.len(), 2);
        assert!(
            lc.closures.iter().all(|c| c.pairs >= 2),
            "{:?}",
            lc.closures
        );
        let fixed = worst(&ps, &posts, |s| lc.corrected(s));
        // What remains is the drift accrued before the anchor's mean sighting (S ≈ 5 m here),
        // where the correction starts: 0.08° over the 40 m legs.
        assert!(
            raw > 1.5 && fixed < 0.08,
            "raw {raw:.2} m, corrected {fixed:.3} m"
        );
        // The ray-only reading (c_θ rotates the final ray, the path keeps its drift) does not.
        let th = Ramp::default()
            .with(lc.s_start, 0.0)
            .with(lc.closures[0].s_end, lc.heading.at(lc.closures[0].s_end));
        let ray_only = |s: &Sighting| {
            let a = lc.s_start;
            let f = ((s.pose.distance - a) / (lc.closures[0].s_end - a)).clamp(0.0, 1.0);
            s.position(0.0, 0.0, th.at(a + f * (lc.closures[0].s_end - a)))
        };
        let first_lap: Vec<Pass> = ps
            .iter()
            .filter(|p| pass_distance(p) < lc.closures[0].s_end - 1.0)
            .cloned()
            .collect();
        assert!(worst(&first_lap, &posts, ray_only) > 0.5);
    }

    #[test]
    fn loop_closure_aligns_the_anchor_and_laps_follow_the_closures() {
        let (truth, odo) = drive(2, |s| 0.01 * (s / 40.0).sin());
        let posts = posts();
        let mut ps = passes(&truth, &odo, &posts);
        let lc = close_loops(&ps, &odo, 2).unwrap();
        let mean = |p: &Pass| {
            p.sightings
                .iter()
                .fold(Vec2::zeros(), |acc, s| acc + lc.corrected(s))
                / p.sightings.len() as f64
        };
        // Each closing pass coincides with the anchor to within what the kink of the ramp at the
        // loop's end does to the part of the pass driven after its mean (a few millimetres).
        assert_eq!(lc.closures.len(), 2);
        for c in &lc.closures {
            let d = (mean(&ps[0]) - mean(&ps[c.closing_pass])).norm();
            assert!(d < 0.02, "{d}");
        }
        assign_laps(&mut ps, &lc.boundaries());
        assert_eq!(ps.iter().map(|p| p.lap).max(), Some(2));
    }

    /// The pass of the anchor's post (within 2.5 m of its first sighting, on the raw odometry)
    /// whose mean distance driven lies between `lo` and `hi` (m).
    fn anchor_pass_between(ps: &[Pass], lo: f64, hi: f64) -> usize {
        let a0 = ps[0].sightings[0].position(0.0, 0.0, 0.0);
        (1..ps.len())
            .find(|&k| {
                let s = pass_distance(&ps[k]);
                s > lo && s < hi && (ps[k].sightings[0].position(0.0, 0.0, 0.0) - a0).norm() < 2.5
            })
            .expect("a pass of the anchor's post there")
    }

    #[test]
    fn a_later_loop_closes_on_a_post_seen_at_the_previous_loops_end_when_the_anchor_is_not_seen_again(
    ) {
        // 3° of heading drift per lap. Three more posts stand beside the last leg, seen just
        // before the anchor at the end of each lap; the anchor's sighting at the end of the
        // drive is lost (the drive stops short of it, or the tape is missed).
        let rate = 3f64.to_radians() / 159.0;
        let (truth, odo) = drive(2, |s| -rate * s);
        let mut posts = posts();
        posts.extend([10.0, 18.0, 26.0].map(|x| Vec2::new(x, -7.0)));
        let mut ps = passes(&truth, &odo, &posts);
        let end = odo.last().unwrap().distance;
        ps.remove(anchor_pass_between(&ps, end - 30.0, end));
        let lc = close_loops(&ps, &odo, 2).unwrap();
        assert_eq!(lc.closures.len(), 2, "{:?}", lc.closures);
        assert_eq!(lc.closures[0].reference_pass, 0);
        assert_ne!(lc.closures[1].reference_pass, 0);
        let w = worst(&ps, &posts, |s| lc.corrected(s));
        assert!(w < 0.3, "worst landmark: {w} m");
    }

    #[test]
    fn a_first_loop_closed_one_post_along_is_told_by_the_second_lap() {
        // The anchor is not detected at the end of the first lap. Its neighbour, one post
        // along, is taken for it: the first lap's correction is then 5 m out, and the posts
        // seen on that lap no longer meet the second lap's. Closing the first loop on another
        // post seen at the start puts every post at one place again.
        let rate = 1f64.to_radians() / 159.0;
        let (truth, odo) = drive(2, |s| -rate * s);
        let posts = posts();
        let mut ps = passes(&truth, &odo, &posts);
        let lap = odo.last().unwrap().distance / 2.0;
        ps.remove(anchor_pass_between(&ps, 0.5 * lap, 1.5 * lap));
        let plain = close_loops(&ps, &odo, 2).unwrap();
        let w = worst(&ps, &posts, |s| plain.corrected(s));
        assert!(
            w > 2.0,
            "the plain closure should be one post out: worst {w} m"
        );
        let gap = 0.5 * lap;
        let lc = close_loops_consistently(&ps, &odo, 2, gap).unwrap();
        assert_ne!(lc.anchor, 0);
        let w = worst(&ps, &posts, |s| lc.corrected(s));
        assert!(w < 0.3, "worst landmark: {w} m");
    }

    #[test]
    fn the_anchor_is_found_by_its_neighbours_when_drift_exceeds_half_spacing() {
        // 9° of heading drift per lap: the anchor has moved ~5 m, onto its neighbour's place;
        // the posts around it still tell which one it is.
        let rate = 9f64.to_radians() / 159.0;
        let (truth, odo) = drive(1, |s| -rate * s);
        let posts = posts();
        let ps = passes(&truth, &odo, &posts);
        let lc = close_loops(&ps, &odo, 1).unwrap();
        assert!(lc.closures[0].gap_m > LOOP_GATE_M, "{:?}", lc.closures[0]);
        let w = worst(&ps, &posts, |s| lc.corrected(s));
        assert!(
            w < 0.3,
            "worst landmark after closing on the right post: {w} m"
        );
    }

    #[test]
    fn the_anchor_is_told_from_its_neighbour_by_the_posts_in_view() {
        // Posts 5 m apart along y = −4. The drive starts at x = −2 heading +x, so the post at
        // x = −5 is behind it and unseen; the anchor is the post at 0. At the lap's end the
        // drift has moved everything by 2.8 m, so the anchor's neighbour (x = 5) is nearer to
        // where the anchor was than the anchor is. A shift of one post still fits every post
        // seen at the start, but then the end of the row, in view at the lap's end, is
        // missing one post.
        let posts = [-5.0, 0.0, 5.0, 10.0, 15.0, 20.0];
        let drift = Vec2::new(-2.8, 0.0);
        let mut path = straight_path(-2.0, 0.0, 320);
        path.extend(straight_path(-20.0 + drift.x, 100.0, 500));
        let (mut means, mut sbar) = (Vec::new(), Vec::new());
        for &x in &posts[1..] {
            means.push(Vec2::new(x, -4.0));
            sbar.push(x + 2.0);
        }
        for &x in &posts {
            means.push(Vec2::new(x, -4.0) + drift);
            sbar.push(100.0 + x + 20.0);
        }
        let candidates: Vec<usize> = (posts.len() - 1..means.len()).collect();
        let (j, gap) = find_anchor(&means, &sbar, &path, 0, 100.0, 40.0, &candidates).unwrap();
        assert_eq!(means[j], Vec2::new(0.0, -4.0) + drift, "gap {gap}");
        assert!((gap - 2.8).abs() < 1e-9);
    }

    /// Poses along y = 0 heading +x: x from `x0` for `n` steps of 0.1 m, distances from `s0`.
    fn straight_path(x0: f64, s0: f64, n: usize) -> Vec<PlanarPose> {
        (0..=n)
            .map(|k| PlanarPose {
                stamp: Stamp(0),
                x: x0 + 0.1 * k as f64,
                y: 0.0,
                theta: 0.0,
                distance: s0 + 0.1 * k as f64,
            })
            .collect()
    }

    /// Pass positions at `xs` on the line y = −4, beside [`straight_path`].
    fn beside_path(xs: &[f64]) -> Vec<Vec2> {
        xs.iter().map(|&x| Vec2::new(x, -4.0)).collect()
    }

    #[test]
    fn one_neighbour_does_not_identify_a_post_beyond_the_gate() {
        // The start saw the anchor (x = 0) and one neighbour (x = 5); at the lap's end the
        // anchor itself is missed and only its neighbours are seen, 5 m from where the anchor
        // was: nothing says which post one of them is, so no loop is closed.
        let mut path = straight_path(-2.0, 0.0, 100);
        path.extend(straight_path(-20.0, 100.0, 500));
        let means = beside_path(&[0.0, 5.0, -5.0, 5.0]);
        let sbar = vec![0.0, 7.0, 115.0, 125.0];
        assert_eq!(
            find_anchor(&means, &sbar, &path, 0, 120.0, 40.0, &[2, 3]),
            None
        );
    }

    #[test]
    fn the_loop_ends_at_the_post_s_pass_nearest_the_lap_s_end() {
        // The anchor is seen in two passes of one visit (its tape lost in a turn and found
        // again), 16 m apart in distance; the one nearer the lap's expected end closes it.
        let mut path = straight_path(-2.0, 0.0, 300);
        path.extend(straight_path(-20.0, 70.0, 500));
        let means = beside_path(&[0.0, 5.0, 10.0, 0.01, 5.0, 10.0, 0.02]);
        let sbar = vec![0.0, 7.0, 12.0, 72.0, 95.0, 100.0, 88.0];
        let (j, _) = find_anchor(&means, &sbar, &path, 0, 90.0, 20.0, &[3, 4, 5, 6]).unwrap();
        assert_eq!(j, 6);
    }

    #[test]
    fn a_lone_anchor_is_mistaken_when_drift_exceeds_half_spacing() {
        // The same drift with only the far leg's posts and the anchor: nothing is seen around
        // the anchor at the start, so its later sighting is the nearest post.
        let rate = 9f64.to_radians() / 159.0;
        let (truth, odo) = drive(1, |s| -rate * s);
        let posts: Vec<Vec2> = posts()
            .into_iter()
            .filter(|p| p.x > 20.0 || p.y < 6.0)
            .collect();
        let ps = passes(&truth, &odo, &posts);
        match close_loops(&ps, &odo, 1) {
            Err(e) => assert!(matches!(e, PaperError::NoLoop { .. })),
            Ok(lc) => {
                assert!(
                    worst(&ps, &posts, |s| lc.corrected(s)) > 1.0,
                    "the paper's nearest-landmark closure picks the wrong post"
                );
            }
        }
    }

    #[test]
    fn no_loop_without_a_final_sighting() {
        let (truth, odo) = drive(1, |_| 0.0);
        let posts = posts();
        // Drop every pass after the far side: the anchor is never seen again.
        let ps: Vec<Pass> = passes(&truth, &odo, &posts)
            .into_iter()
            .filter(|p| pass_distance(p) < 100.0)
            .collect();
        assert!(matches!(
            close_loops(&ps, &odo, 1),
            Err(PaperError::NoLoop { .. })
        ));
        assert_eq!(close_loops(&[], &odo, 1), Err(PaperError::NoLandmarks));
    }

    #[test]
    fn concentrated_drift_is_only_partly_corrected() {
        // 1.5° of heading lost at once in the third corner (understeer), none elsewhere: the
        // linear correction spreads it over the whole lap and bends the far side.
        let (truth, odo) = drive(1, |s| if s > 125.0 { -1.5f64.to_radians() } else { 0.0 });
        let posts = posts();
        let ps = passes(&truth, &odo, &posts);
        let lc = close_loops(&ps, &odo, 1).unwrap();
        let far: Vec<Pass> = ps
            .iter()
            .filter(|p| (50.0..120.0).contains(&pass_distance(p)))
            .cloned()
            .collect();
        assert!(!far.is_empty());
        assert!(worst(&far, &posts, |s| lc.corrected(s)) > 0.2);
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
        // Both end segments are turned to their mean direction, 4° off the first one.
        let mean = std::f64::consts::FRAC_PI_2 + 4f64.to_radians();
        assert!((d0.y.atan2(d0.x) - mean).abs() < 1e-9);
        assert_eq!(s[0], pts[0], "the first landmark stays put");
        let across = Vec2::new(-mean.sin(), mean.cos());
        for p in &s {
            assert!(
                (p - s[0]).dot(&across).abs() < 1e-6,
                "a steady drift is removed entirely: the side is straight"
            );
        }
        let other: Vec<Vec2> = s
            .iter()
            .map(|p| nalgebra::Rotation2::new(0.1) * p + Vec2::new(100.0, 0.0))
            .collect();
        let placed = place_sides(&s, &other);
        let d = side_direction(&placed).unwrap();
        assert!((d - side_direction(&s).unwrap()).norm() < 1e-9);
    }

    #[test]
    fn equal_spans_share_the_two_sides_length_error() {
        // The start side came out 4 % long (driven up the grade), the end side 2 % short.
        let side = |scale: f64, x: f64| -> Vec<Vec2> {
            (0..8)
                .map(|k| Vec2::new(x, 5.0 * k as f64 * scale))
                .collect()
        };
        let start = side(1.04, 0.0);
        let end = side(0.98, 100.0);
        let (s, e) = equalise_spans(&start, &end, Vec2::new(0.0, 1.0), (0, 7), (0, 7));
        assert_eq!(s[0], start[0], "each side keeps its first row end");
        assert_eq!(e[0], end[0]);
        let span = |v: &[Vec2]| v[7].y - v[0].y;
        assert!((span(&s) - span(&e)).abs() < 1e-9);
        assert!(
            (span(&s) - 35.0 * 1.01).abs() < 1e-9,
            "the mean of the two spans"
        );
        assert!(
            s.iter().chain(&e).all(|p| p.x == 0.0 || p.x == 100.0),
            "nothing moves across the direction of the sides"
        );
        // A degenerate side leaves both as they were.
        let flat = vec![Vec2::new(0.0, 1.0); 8];
        let (s, _) = equalise_spans(&flat, &end, Vec2::new(0.0, 1.0), (0, 7), (0, 7));
        assert_eq!(s, flat);
    }
}
