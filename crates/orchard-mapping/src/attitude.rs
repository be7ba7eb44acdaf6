//! The vehicle's tilt (roll and pitch against gravity) along the drive, and what the mapping
//! does with it: the paper's odometry is planar, so on a slope it integrates the distance
//! driven *along the ground* as horizontal distance and the lidar's returns are placed in the
//! vehicle's slope plane. Across an 8° slope both are 1 % long (0.4 m over a 40 m headland).
//! With the tilt known, each odometry step is levelled to its horizontal length
//! ds·cos(pitch) ([`level_odometry`]) and every beam is projected with the full attitude
//! R_z(θ)·R_y(pitch)·R_x(roll) ([`tilted_pose_track`]), so the map is horizontal as a survey is.
//!
//! **Tilt from the trunks** ([`cut_pairs`], [`tilt_from_pairs`]). The sensors are a lidar and wheel encoders, no
//! inclinometer; but tree trunks stand vertical, and the rotating scan plane cuts each trunk
//! at several heights within a fraction of a second. In the vehicle frame a vertical trunk
//! leans by the vehicle's tilt: for roll φ and pitch p, a cut at height z above the vehicle's
//! plane lies at
//!
//! x_b = X − z·tan p,  y_b = Y + z·tan φ
//!
//! (to first order), so the horizontal difference between two cuts of one trunk, Δ_b, and
//! their height difference Δz give u = (−tan p, tan φ) from Δ_b = u·Δz. Pairs are taken from
//! cuts of the same trunk less than [`PAIR_MAX_DT_S`] apart (the odometry's error over that
//! time is millimetres, so the wheel slip that drives the odometry astray does not enter) and
//! at least [`PAIR_MIN_DZ_M`] apart in height; u is their pooled least-squares slope over a
//! window of [`WINDOW_HALF_S`] either side of each sample, with the pairs whose residual
//! exceeds [`PAIR_RESIDUAL_GATE_M`] dropped and the slope refitted once.
//!
//! **Side slip.** On a cross slope the tyres carry part of the vehicle's weight sideways and
//! it slides towards the low side at a slip angle proportional to that side load (the linear
//! tyre model: slip angle = side force / cornering stiffness, Wong, "Theory of Ground
//! Vehicles", §1.4): v_lat = −k·v·tan(roll). The encoders cannot see it; over a 100 m row on
//! an 8° cross slope with k = 0.2 it is 2.8 m. [`with_side_slip`] adds it to the odometry for
//! a given gain k, which the graph method estimates per drive from the trunks.
//!
//! **Grade slip.** A drive wheel's slip follows its traction force (drawbar pull on soft
//! ground: Wong, "Theory of Ground Vehicles", §2.1): climbing, the wheels spin and the ground
//! covered is less than the encoder counts; going down, they hold the vehicle back and skid,
//! so it is more. With γ = −tan(pitch) the grade climbed (pitch is positive nose down), the
//! ground covered is 1 − g·γ of what the encoder counts; and since the heading changes by
//! steer·ds/L over the ground actually covered, the encoder miscounts the turns alike: a
//! corner taken climbing one of `steep`'s headland humps comes out too large, one taken coming
//! down too small.
//! [`with_grade_slip`] scales each step's length and heading change by that factor; the graph
//! method estimates g per drive.
//!
//! Known limits: leaning trees bias the estimate by their mean lean (a planted block's trunks
//! are staked upright); where no trunk is in view (a bare headland) the tilt is interpolated
//! between the nearest estimates, in the ground's frame so that the lanes' pitch becomes the
//! headland's roll ([`AttitudeTrack::with_headings`]), and a hump crossed there is not seen.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use orchard_core::{Stamp, Vec2};
use orchard_perception::{AngleTrack, PoseTrack, ScanLineRef};

use crate::odometry::PlanarPose;
use crate::registration::pose_track;
use crate::trunks::{detect_line, TrunkHit};

/// Longest time between two cuts of a trunk paired for the tilt (s): the scan plane's sweep
/// across the trunk band takes about a tenth of a second.
pub const PAIR_MAX_DT_S: f64 = 0.3;
/// Smallest height difference of a pair (m).
pub const PAIR_MIN_DZ_M: f64 = 0.04;
/// Largest horizontal distance between two cuts taken as the same trunk (m): a cut's
/// placement noise (~2 cm) plus a 20° lean over the band, well below the tree spacing.
pub const PAIR_MAX_DISTANCE_M: f64 = 0.15;
/// Half-width of the estimation window (s).
pub const WINDOW_HALF_S: f64 = 1.5;
/// Spacing of the tilt samples (s).
pub const SAMPLE_STEP_S: f64 = 0.5;
/// Fewest pairs in a window for a tilt sample.
pub const MIN_PAIRS: usize = 8;
/// Pairs whose horizontal residual exceeds this after the first fit are dropped (m).
pub const PAIR_RESIDUAL_GATE_M: f64 = 0.04;
/// Largest tilt accepted from a window (rad): 30°, beyond any drivable slope.
pub const MAX_TILT_RAD: f64 = 0.52;

/// The vehicle's tilt at one time (rad; ROS convention: roll about the body's forward axis,
/// pitch about its left axis, positive nose down).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tilt {
    /// Time.
    pub stamp: Stamp,
    /// Roll (rad).
    pub roll: f64,
    /// Pitch (rad).
    pub pitch: f64,
}

/// Tilt samples in time order, linearly interpolated and held at the ends.
///
/// With the drive's headings attached ([`AttitudeTrack::with_headings`]) the interpolation is
/// made in the ground's frame, not the vehicle's: each sample's lean u = (−tan p, tan φ) is
/// turned by its heading into the direction gravity leans the trunks over the ground, that is
/// interpolated, and turned back by the heading at the time asked. Across a bare headland the
/// vehicle turns a right angle into it and another out of it: the slope it climbed along the
/// lane is now across its path, so its pitch there becomes roll. Interpolated in the vehicle's
/// frame between the lane before (heading +x) and the lane after (heading −x), roll and pitch
/// both pass through 0 in the middle of the headland, however steep it is.
#[derive(Debug, Clone, Default)]
pub struct AttitudeTrack {
    samples: Vec<Tilt>,
    /// (time, heading) of the drive, in time order; empty for the vehicle-frame interpolation.
    headings: Vec<(Stamp, f64)>,
}

impl AttitudeTrack {
    /// From samples; they are sorted by time and non-finite ones dropped.
    pub fn new(samples: impl IntoIterator<Item = Tilt>) -> Self {
        let mut s: Vec<Tilt> = samples
            .into_iter()
            .filter(|t| t.roll.is_finite() && t.pitch.is_finite())
            .collect();
        s.sort_by_key(|t| t.stamp);
        s.dedup_by_key(|t| t.stamp);
        Self {
            samples: s,
            headings: Vec::new(),
        }
    }

    /// The track interpolated in the ground's frame, with the headings of `odometry` (see the
    /// type's documentation).
    pub fn with_headings(mut self, odometry: &[PlanarPose]) -> Self {
        self.headings = odometry.iter().map(|p| (p.stamp, p.theta)).collect();
        self
    }

    /// The heading at `t`, interpolated; `None` without headings.
    fn heading_at(&self, t: Stamp) -> Option<f64> {
        match bracket(&self.headings, |h| h.0, t) {
            Bracket::Empty => None,
            Bracket::One(h) => Some(h.1),
            Bracket::Two(a, b, u) => Some(a.1 + (b.1 - a.1) * u),
        }
    }

    /// The lean of sample `x` turned into the ground's frame by its heading.
    fn ground_lean(&self, x: &Tilt) -> Option<Vec2> {
        let h = self.heading_at(x.stamp)?;
        let (s, c) = h.sin_cos();
        let (ux, uy) = (-x.pitch.tan(), x.roll.tan());
        Some(Vec2::new(c * ux - s * uy, s * ux + c * uy))
    }

    /// (roll, pitch) of the ground-frame lean `u` for the heading at `t`.
    fn tilt_of_lean(&self, u: Vec2, t: Stamp) -> Option<(f64, f64)> {
        let h = self.heading_at(t)?;
        let (s, c) = h.sin_cos();
        let (bx, by) = (c * u.x + s * u.y, -s * u.x + c * u.y);
        Some((by.atan(), (-bx).atan()))
    }

    /// The samples.
    pub fn samples(&self) -> &[Tilt] {
        &self.samples
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// (roll, pitch) at `t`: interpolated between samples, the nearest end sample outside them,
    /// level when there are none.
    pub fn at(&self, t: Stamp) -> (f64, f64) {
        let near = bracket(&self.samples, |x| x.stamp, t);
        if !self.headings.is_empty() {
            let lean = match near {
                Bracket::Empty => None,
                Bracket::One(a) => self.ground_lean(a),
                Bracket::Two(a, b, u) => self
                    .ground_lean(a)
                    .zip(self.ground_lean(b))
                    .map(|(la, lb)| la + (lb - la) * u),
            };
            if let Some(tilt) = lean.and_then(|u| self.tilt_of_lean(u, t)) {
                return tilt;
            }
        }
        match near {
            Bracket::Empty => (0.0, 0.0),
            Bracket::One(a) => (a.roll, a.pitch),
            Bracket::Two(a, b, u) => (
                a.roll + (b.roll - a.roll) * u,
                a.pitch + (b.pitch - a.pitch) * u,
            ),
        }
    }
}

/// Where a time falls among items in time order.
enum Bracket<'a, T> {
    /// No items.
    Empty,
    /// Before the first or after the last: that one, held.
    One(&'a T),
    /// Between two, at the fraction `u` of the way from the first.
    Two(&'a T, &'a T, f64),
}

/// The items of `items` (in time order, `stamp` their time) either side of `t`.
fn bracket<T>(items: &[T], stamp: impl Fn(&T) -> Stamp, t: Stamp) -> Bracket<'_, T> {
    let k = items.partition_point(|x| stamp(x) <= t);
    match (k.checked_sub(1).map(|i| &items[i]), items.get(k)) {
        (None, None) => Bracket::Empty,
        (Some(a), None) => Bracket::One(a),
        (None, Some(b)) => Bracket::One(b),
        (Some(a), Some(b)) => {
            let (ta, tb) = (stamp(a).0, stamp(b).0);
            let u = if tb > ta {
                (t.0 - ta) as f64 / (tb - ta) as f64
            } else {
                0.0
            };
            Bracket::Two(a, b, u)
        }
    }
}

/// The odometry with every step's displacement (dx, dy) replaced by `step(dx, dy, roll, pitch)`,
/// the tilt taken at the step's midpoint; headings and distances driven unchanged.
fn restep(
    poses: &[PlanarPose],
    tilt: &AttitudeTrack,
    step: impl Fn(f64, f64, f64, f64) -> (f64, f64),
) -> Vec<PlanarPose> {
    let Some(first) = poses.first() else {
        return Vec::new();
    };
    let mut out = Vec::with_capacity(poses.len());
    out.push(*first);
    let (mut x, mut y) = (first.x, first.y);
    for w in poses.windows(2) {
        let (a, b) = (w[0], w[1]);
        let (roll, pitch) = tilt.at(Stamp(a.stamp.0 + (b.stamp.0 - a.stamp.0) / 2));
        let (dx, dy) = step(b.x - a.x, b.y - a.y, roll, pitch);
        x += dx;
        y += dy;
        out.push(PlanarPose { x, y, ..b });
    }
    out
}

/// The odometry with every step levelled: the step's displacement scaled by cos(pitch) at its
/// midpoint, headings unchanged; the distance driven stays the distance along the ground.
pub fn level_odometry(poses: &[PlanarPose], tilt: &AttitudeTrack) -> Vec<PlanarPose> {
    restep(poses, tilt, |dx, dy, _, pitch| {
        (dx * pitch.cos(), dy * pitch.cos())
    })
}

/// The odometry with the vehicle's slide down a cross slope added: each step of length ds gets
/// a lateral component −k·ds·tan(roll) (towards the low side), `k` the side-slip gain
/// ([`crate::graph_method`] estimates it). Headings and distances driven are unchanged.
pub fn with_side_slip(poses: &[PlanarPose], tilt: &AttitudeTrack, k: f64) -> Vec<PlanarPose> {
    restep(poses, tilt, |dx, dy, roll, _| {
        let lat = -k * roll.tan();
        (dx - lat * dy, dy + lat * dx)
    })
}

/// The odometry with the wheel slip on grades taken out: the ground moves under the wheels by
/// 1 − g·γ of what the encoder counts, γ = −tan(pitch) the grade climbed (less uphill, more
/// downhill), and since the heading changes by
/// steer·ds/L over the ground actually covered, each step's length *and* heading change are
/// scaled by that factor (tilt at the step's midpoint). `g` is the grade-slip gain
/// ([`crate::graph_method`] estimates it); the distance driven (the wheels') is unchanged.
pub fn with_grade_slip(poses: &[PlanarPose], tilt: &AttitudeTrack, g: f64) -> Vec<PlanarPose> {
    crate::odometry::rescale_steps(poses, |a, b| {
        let t = Stamp(a.stamp.0 + (b.stamp.0 - a.stamp.0) / 2);
        let f = grade_slip_factor(g, tilt.at(t).1).max(0.0);
        (f, f)
    })
}

/// The grade-slip model's factor: the ground covered is 1 − g·γ = 1 + g·tan(pitch) of what the
/// encoder counts (γ = −tan(pitch) the grade climbed, pitch positive nose down). Unclamped;
/// callers bound it where the model stops being the ground.
pub fn grade_slip_factor(g: f64, pitch: f64) -> f64 {
    1.0 + g * pitch.tan()
}

/// Odometry poses as a 3D pose track with the tilt: rotation R_z(θ)·R_y(pitch)·R_x(roll),
/// z = 0 (heights stay relative to the vehicle).
pub fn tilted_pose_track(poses: &[PlanarPose], tilt: &AttitudeTrack) -> PoseTrack {
    PoseTrack::new(poses.iter().map(|p| {
        let (roll, pitch) = tilt.at(p.stamp);
        (
            p.stamp,
            Isometry3::from_parts(
                Translation3::new(p.x, p.y, 0.0),
                UnitQuaternion::from_euler_angles(roll, pitch, p.theta),
            ),
        )
    }))
}

/// One pair of cuts of a trunk: time, height difference and horizontal difference in the
/// vehicle's axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CutPair {
    /// Mean time of the two cuts.
    pub stamp: Stamp,
    /// Height difference (m), later minus earlier.
    pub dz: f64,
    /// Horizontal difference in the vehicle's forward and left axes (m).
    pub d: Vec2,
}

/// The pooled slope u (Δ_b = u·Δz) of `pairs`, refitted once without the pairs off by more
/// than [`PAIR_RESIDUAL_GATE_M`]; `None` with fewer than [`MIN_PAIRS`] pairs left.
pub fn slope(pairs: &[CutPair]) -> Option<Vec2> {
    let fit = |keep: &dyn Fn(&CutPair) -> bool| {
        let (mut szz, mut szd, mut n) = (0.0, Vec2::zeros(), 0usize);
        for p in pairs.iter().filter(|p| keep(p)) {
            szz += p.dz * p.dz;
            szd += p.d * p.dz;
            n += 1;
        }
        (n >= MIN_PAIRS && szz > 0.0).then(|| szd / szz)
    };
    let u = fit(&|_| true)?;
    fit(&|p: &CutPair| (p.d - u * p.dz).norm() <= PAIR_RESIDUAL_GATE_M)
}

/// (roll, pitch) from a slope u = (−tan p, tan φ).
pub fn tilt_of_slope(u: Vec2) -> (f64, f64) {
    (u.y.atan(), (-u.x).atan())
}

/// Tilt samples every [`SAMPLE_STEP_S`] from the pairs (in time order) of windows of
/// ±[`WINDOW_HALF_S`]; windows with too few pairs or an implausible tilt give no sample.
pub fn tilt_from_pairs(pairs: &[CutPair]) -> AttitudeTrack {
    let (Some(first), Some(last)) = (pairs.first(), pairs.last()) else {
        return AttitudeTrack::default();
    };
    let (step, half) = ((SAMPLE_STEP_S * 1e9) as u64, (WINDOW_HALF_S * 1e9) as u64);
    let mut out = Vec::new();
    let mut t = first.stamp.0;
    while t <= last.stamp.0 {
        let a = pairs.partition_point(|p| p.stamp.0 + half < t);
        let b = pairs.partition_point(|p| p.stamp.0 <= t + half);
        if let Some(u) = slope(&pairs[a..b]) {
            let (roll, pitch) = tilt_of_slope(u);
            if roll.abs() <= MAX_TILT_RAD && pitch.abs() <= MAX_TILT_RAD {
                out.push(Tilt {
                    stamp: Stamp(t),
                    roll,
                    pitch,
                });
            }
        }
        t += step;
    }
    AttitudeTrack::new(out)
}

/// The cut pairs of a drive's scan lines (time order), the trunks found by
/// [`crate::trunks::detect_line`] placed with the planar odometry `poses`.
pub fn cut_pairs<'a>(
    lines: impl IntoIterator<Item = ScanLineRef<'a>>,
    mount: &Isometry3<f64>,
    motor: &AngleTrack,
    poses: &[PlanarPose],
) -> Vec<CutPair> {
    let track = pose_track(poses);
    let (mut scratch, mut hits) = (crate::trunks::LineScratch::new(), Vec::new());
    let mut pairer = CutPairer::default();
    let mut pairs = Vec::new();
    for line in lines {
        hits.clear();
        let Some(stamp) = detect_line(&line, mount, motor, &track, &mut scratch, &mut hits) else {
            continue;
        };
        let Some(pose) = crate::registration::pose_at(poses, stamp) else {
            continue;
        };
        pairer.push(stamp, pose.theta, &hits, &mut pairs);
    }
    pairs.sort_by_key(|p| p.stamp);
    pairs
}

/// Pairs the cuts of each trunk as the scan lines arrive (the incremental form of
/// [`cut_pairs`], also what an online tilt estimate needs): a cut is paired with every
/// earlier cut of another line less than [`PAIR_MAX_DT_S`] before it, within
/// [`PAIR_MAX_DISTANCE_M`] of it and at least [`PAIR_MIN_DZ_M`] above or below it.
#[derive(Debug, Clone, Default)]
pub struct CutPairer {
    /// Recent cuts: (stamp, odometry-frame axis, height, heading).
    recent: std::collections::VecDeque<(Stamp, Vec2, f64, f64)>,
}

impl CutPairer {
    /// The trunks `hits` of one scan line at `stamp` (axes in the odometry frame the heading
    /// `theta` is in); the new pairs are appended to `out`, each stamped at the mean time of
    /// its cuts.
    pub fn push(&mut self, stamp: Stamp, theta: f64, hits: &[TrunkHit], out: &mut Vec<CutPair>) {
        let max_dt = (PAIR_MAX_DT_S * 1e9) as u64;
        while self
            .recent
            .front()
            .is_some_and(|r| stamp.0.saturating_sub(r.0 .0) > max_dt)
        {
            self.recent.pop_front();
        }
        let n_before = self.recent.len();
        for h in hits.iter().copied() {
            let TrunkHit { axis, body, .. } = h;
            let near = self
                .recent
                .iter()
                .take(n_before)
                .filter(|r| r.0 != stamp && (r.1 - axis).norm() <= PAIR_MAX_DISTANCE_M);
            for r in near {
                let dz = body.z - r.2;
                if dz.abs() < PAIR_MIN_DZ_M {
                    continue;
                }
                let heading = 0.5 * (theta + r.3);
                let (s, c) = heading.sin_cos();
                let w = axis - r.1;
                out.push(CutPair {
                    stamp: Stamp(stamp.0 / 2 + r.0 .0 / 2),
                    dz,
                    d: Vec2::new(c * w.x + s * w.y, -s * w.x + c * w.y),
                });
            }
            self.recent.push_back((stamp, axis, body.z, theta));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(t: u64, x: f64) -> PlanarPose {
        PlanarPose {
            stamp: Stamp(t),
            x,
            y: 0.0,
            theta: 0.0,
            distance: x,
        }
    }

    #[test]
    fn tilt_is_interpolated_and_held_at_the_ends() {
        let a = AttitudeTrack::new([
            Tilt {
                stamp: Stamp(10),
                roll: 0.1,
                pitch: 0.0,
            },
            Tilt {
                stamp: Stamp(20),
                roll: 0.3,
                pitch: -0.2,
            },
        ]);
        let (r, p) = a.at(Stamp(15));
        assert!((r - 0.2).abs() < 1e-12 && (p + 0.1).abs() < 1e-12);
        assert_eq!(a.at(Stamp(0)), (0.1, 0.0));
        assert_eq!(a.at(Stamp(99)), (0.3, -0.2));
        assert_eq!(AttitudeTrack::default().at(Stamp(5)), (0.0, 0.0));
    }

    #[test]
    fn across_a_bare_headland_the_lanes_pitch_becomes_roll() {
        // A 6° slope rising along +x. Lane before: heading +x, climbing (pitch −6°, nose up);
        // lane after: heading −x, going down (+6°). Between them the vehicle drives the
        // headland along +y, across the slope, with the high side (+x) on its right: rolled
        // −6°.
        let g = 6f64.to_radians();
        let track = AttitudeTrack::new([
            Tilt {
                stamp: Stamp(0),
                roll: 0.0,
                pitch: -g,
            },
            Tilt {
                stamp: Stamp(100),
                roll: 0.0,
                pitch: g,
            },
        ]);
        let pose = |t: u64, theta: f64| PlanarPose {
            stamp: Stamp(t),
            x: 0.0,
            y: 0.0,
            theta,
            distance: 0.0,
        };
        let half_pi = std::f64::consts::FRAC_PI_2;
        let odometry = [
            pose(0, 0.0),
            pose(25, half_pi),
            pose(75, half_pi),
            pose(100, 2.0 * half_pi),
        ];
        // In the vehicle's frame the middle of the headland comes out level.
        let (r, p) = track.at(Stamp(50));
        assert!(r.abs() < 1e-12 && p.abs() < 1e-12, "{r} {p}");
        // In the ground's frame it keeps the slope, now across the path.
        let track = track.with_headings(&odometry);
        let (r, p) = track.at(Stamp(50));
        assert!((r + g).abs() < 1e-9 && p.abs() < 1e-9, "{r} {p}");
        // At the samples themselves nothing changes.
        let (r, p) = track.at(Stamp(0));
        assert!(r.abs() < 1e-12 && (p + g).abs() < 1e-12, "{r} {p}");
        let (r, p) = track.at(Stamp(100));
        assert!(r.abs() < 1e-9 && (p - g).abs() < 1e-9, "{r} {p}");
    }

    #[test]
    fn the_slope_of_cut_pairs_is_the_tilt() {
        // Pairs from a vehicle rolled 8° and pitched -3°, with 1 cm noise and two outliers.
        let (roll, pitch) = (8f64.to_radians(), -3f64.to_radians());
        let u = Vec2::new(-pitch.tan(), roll.tan());
        let mut pairs: Vec<CutPair> = (0..40)
            .map(|k| {
                let dz = 0.05 + 0.005 * (k % 30) as f64;
                let noise = Vec2::new(
                    0.01 * ((k * 7 % 11) as f64 / 5.0 - 1.0),
                    0.01 * ((k * 5 % 13) as f64 / 6.0 - 1.0),
                );
                CutPair {
                    stamp: Stamp(k * 50_000_000),
                    dz,
                    d: u * dz + noise,
                }
            })
            .collect();
        pairs[3].d += Vec2::new(0.3, 0.0);
        pairs[17].d += Vec2::new(0.0, -0.4);
        let (r, p) = tilt_of_slope(slope(&pairs).unwrap());
        assert!(
            (r - roll).abs() < 0.5f64.to_radians() && (p - pitch).abs() < 0.5f64.to_radians(),
            "{} {}",
            r.to_degrees(),
            p.to_degrees()
        );
        let track = tilt_from_pairs(&pairs);
        assert!(!track.is_empty());
        assert!((track.at(Stamp(1_000_000_000)).0 - roll).abs() < 1f64.to_radians());
        assert!(slope(&pairs[..MIN_PAIRS - 1]).is_none(), "too few pairs");
    }

    #[test]
    fn levelled_odometry_is_the_horizontal_distance() {
        // 10 m along a 10° grade is 10·cos 10° horizontally; the distance driven is unchanged.
        let poses: Vec<PlanarPose> = (0..=10).map(|k| pose(k * 1_000, k as f64)).collect();
        let tilt = AttitudeTrack::new([Tilt {
            stamp: Stamp(0),
            roll: 0.0,
            pitch: 10f64.to_radians(),
        }]);
        let l = level_odometry(&poses, &tilt);
        assert!((l[10].x - 10.0 * 10f64.to_radians().cos()).abs() < 1e-12);
        assert_eq!(l[10].distance, 10.0);
    }

    #[test]
    fn grade_slip_shortens_steps_and_turns_uphill_and_lengthens_them_downhill() {
        // A quarter circle of radius 5 m driven in 100 steps.
        let n = 100;
        let poses: Vec<PlanarPose> = (0..=n)
            .map(|k| {
                let a = std::f64::consts::FRAC_PI_2 * k as f64 / n as f64;
                PlanarPose {
                    stamp: Stamp(k * 1_000),
                    x: 5.0 * a.sin(),
                    y: 5.0 * (1.0 - a.cos()),
                    theta: a,
                    distance: 5.0 * a,
                }
            })
            .collect();
        let level = with_grade_slip(
            &poses,
            &AttitudeTrack::new([Tilt {
                stamp: Stamp(0),
                roll: 0.0,
                pitch: 0.0,
            }]),
            0.3,
        );
        assert!(
            (level[n as usize].x - 5.0).abs() < 1e-9
                && (level[n as usize].theta - std::f64::consts::FRAC_PI_2).abs() < 1e-12
        );
        // On a 10° grade with g = 0.3 the ground covered and the turn are both 5.3 % short.
        let f = 1.0 - 0.3 * 10f64.to_radians().tan();
        let graded = with_grade_slip(
            &poses,
            &AttitudeTrack::new([Tilt {
                stamp: Stamp(0),
                roll: 0.0,
                pitch: -10f64.to_radians(),
            }]),
            0.3,
        );
        let end = graded[n as usize];
        assert!(
            (end.theta - f * std::f64::consts::FRAC_PI_2).abs() < 1e-9,
            "{}",
            end.theta
        );
        let a = f * std::f64::consts::FRAC_PI_2;
        // Radius unchanged (both scaled alike), so the end lies on the same circle at the shorter angle.
        assert!(
            (end.x - 5.0 * a.sin()).abs() < 1e-4 && (end.y - 5.0 * (1.0 - a.cos())).abs() < 1e-4,
            "{end:?}"
        );
        assert_eq!(end.distance, poses[n as usize].distance);
        // Down the same grade the wheels skid: the turn is 5.3 % longer than the encoder says.
        let downhill = with_grade_slip(
            &poses,
            &AttitudeTrack::new([Tilt {
                stamp: Stamp(0),
                roll: 0.0,
                pitch: 10f64.to_radians(),
            }]),
            0.3,
        );
        let g = 1.0 + 0.3 * 10f64.to_radians().tan();
        assert!((downhill[n as usize].theta - g * std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    }

    #[test]
    fn side_slip_moves_the_vehicle_towards_the_low_side() {
        // Rolled left side up (positive roll): the low side is to the right, −y when driving +x.
        let poses: Vec<PlanarPose> = (0..=100).map(|k| pose(k * 1_000, k as f64)).collect();
        let roll = 8f64.to_radians();
        let s = with_side_slip(
            &poses,
            &AttitudeTrack::new([Tilt {
                stamp: Stamp(0),
                roll,
                pitch: 0.0,
            }]),
            0.2,
        );
        assert!(
            (s[100].y + 0.2 * roll.tan() * 100.0).abs() < 1e-9,
            "{:?}",
            s[100]
        );
        assert!((s[100].x - 100.0).abs() < 1e-12);
        assert_eq!(
            with_side_slip(&poses, &AttitudeTrack::default(), 0.2)[100].y,
            0.0
        );
    }

    #[test]
    fn a_rolled_vehicle_sees_a_point_beside_it_lower() {
        // Rolled 10° to the right (positive roll, left side up): a point 2 m to the left in
        // the body frame is 2·sin 10° higher and 2·cos 10° aside in the level frame.
        let poses = [pose(0, 0.0), pose(1_000, 0.0)];
        let roll = 10f64.to_radians();
        let track = tilted_pose_track(
            &poses,
            &AttitudeTrack::new([Tilt {
                stamp: Stamp(0),
                roll,
                pitch: 0.0,
            }]),
        );
        let p = track.at(Stamp(500)).unwrap() * nalgebra::Point3::new(0.0, 2.0, 0.0);
        assert!(
            (p.y - 2.0 * roll.cos()).abs() < 1e-9 && (p.z - 2.0 * roll.sin()).abs() < 1e-9,
            "{p:?}"
        );
    }
}
