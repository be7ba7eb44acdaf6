//! Tree trunks as extra point landmarks for the graph method: the trunks beside the alleys,
//! cut by the rotating scanner's scan planes in a low height band, tracked over one pass and
//! given to the back end as range-bearing sightings (trees as landmarks, as in Guivant & Nebot,
//! "Optimization of the simultaneous localization and map-building algorithm for real-time
//! implementation", IEEE T-RA 2001, on the Victoria Park data).
//!
//! Why: the end-of-row posts are 110 m apart along the rows, and between two headlands the
//! encoders alone carry the pose, so the rows' length inherits the encoder distance scale and
//! the far headland the heading error of the alley. Trunks stand every metre or so along the
//! outer alleys and are seen from up to [`MAX_RANGE_M`] ahead: their sightings make distance
//! and heading along the alleys lidar-measured.
//!
//! Detection, per scan line (one plane through the scanner's forward axis, tilted by the motor
//! angle): beams whose return lies in the band [`BAND_MIN_M`]–[`BAND_MAX_M`] above the vehicle's
//! ground plane (below the lowest branches, above grass and ground roughness), widened by
//! [`BAND_SLACK_PER_M`] per metre of range for the unmodelled tilt, within [`MAX_RANGE_M`]; runs of consecutive such beams closer than [`JOIN_GAP_M`] to each other are
//! one object; an object is a trunk when it is narrower than [`MAX_WIDTH_M`] and stands in front
//! of its background: both neighbouring beams return at least [`DEPTH_STEP_M`] farther, or not
//! at all (a partly occluded trunk, whose visible part is biased, is rejected). The returns lie
//! on the trunk's near surface, so the axis is taken [`TRUNK_RADIUS_M`] beyond the centroid
//! along the line of sight. [`detect_line`] is this step alone; the autopilot uses it too.
//!
//! Tracking: a sighting joins the nearest trunk track seen within [`TRACK_TIMEOUT_S`] whose
//! latest sighting lies within [`TRACK_GATE_M`] (about a quarter of the tree spacing), else
//! starts a track. The gate is against the latest sighting, not the track's mean, because the
//! sightings are placed with the encoder odometry: a vehicle crabbing down a cross slope (2-3 %
//! of the distance driven, invisible to the encoders) moves a trunk seen over 15 m by ~0.4 m
//! in the odometry frame, which the graph corrects but a gate on the mean would split into
//! fragments. For the same reason the scatter of a track is measured between consecutive
//! sightings: tracks with fewer than [`MIN_TRACK_SIGHTINGS`] sightings or whose consecutive
//! sightings differ by more than [`MAX_TRACK_STEP_RMS_M`] (RMS) are dropped.
//!
//! Known limits: trunks are only associated within one pass (they are not re-identified across
//! laps; the posts close the loops), and the trunk radius is a nominal one: a trunk of radius r
//! is placed `r − TRUNK_RADIUS_M` too near along the line of sight (±1.5 cm for 3-6 cm trunks).

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion};
use orchard_core::{Stamp, Vec2, Vec3};
use orchard_perception::landmarks::sub_line;
use orchard_perception::projection::{project_line, LidarPoint};
use orchard_perception::{AngleTrack, PoseTrack, ScanLineRef};

use crate::odometry::PlanarPose;
use crate::registration::{pose_at, Pass, Sighting};

/// Lowest height of the trunk band above the vehicle's ground plane (m).
pub const BAND_MIN_M: f64 = 0.12;
/// Highest height of the trunk band (m): below the lowest branches (0.4 m and up).
pub const BAND_MAX_M: f64 = 0.35;
/// The band widens by this much per metre of range on both sides (m/m): tan 1.15°, the pitch
/// and roll of the vehicle on rough ground that the planar odometry does not model. Without it
/// the band is lost beyond a few metres on a bumpy alley and half the trunks go untracked.
pub const BAND_SLACK_PER_M: f64 = 0.02;
/// Largest horizontal range of a trunk sighting (m).
pub const MAX_RANGE_M: f64 = 15.0;
/// Consecutive in-band returns closer than this are one object (m).
pub const JOIN_GAP_M: f64 = 0.12;
/// Widest object accepted as a trunk (m).
pub const MAX_WIDTH_M: f64 = 0.2;
/// A trunk's neighbouring beams must return at least this much farther (m).
pub const DEPTH_STEP_M: f64 = 0.3;
/// Nominal trunk radius (m): the axis is this far beyond the near-surface centroid.
pub const TRUNK_RADIUS_M: f64 = 0.045;
/// Gate for a sighting to join a track (m).
pub const TRACK_GATE_M: f64 = 0.3;
/// A track not seen for this long is closed (s).
pub const TRACK_TIMEOUT_S: f64 = 20.0;
/// Fewest sightings of a kept track.
pub const MIN_TRACK_SIGHTINGS: usize = 3;
/// Largest RMS difference between consecutive sightings of a kept track (m): ~3 cm per
/// sighting of range and placement noise, with margin; a track that alternates between two
/// objects differs by their spacing.
pub const MAX_TRACK_STEP_RMS_M: f64 = 0.1;

/// One trunk track during detection.
#[derive(Debug, Clone)]
struct TrunkTrack {
    points: Vec<Vec2>,
    sightings: Vec<Sighting>,
    last: Stamp,
}

impl TrunkTrack {
    fn last_point(&self) -> Vec2 {
        self.points[self.points.len() - 1]
    }
    /// RMS difference between consecutive sightings (m); 0 for a single sighting.
    fn step_rms(&self) -> f64 {
        let n = self.points.len();
        if n < 2 {
            return 0.0;
        }
        (self
            .points
            .windows(2)
            .map(|w| (w[1] - w[0]).norm_squared())
            .sum::<f64>()
            / (n - 1) as f64)
            .sqrt()
    }
}

/// Trunk detection and tracking over the scan lines of a drive, in time order.
#[derive(Debug, Default)]
pub struct TrunkDetector {
    open: Vec<TrunkTrack>,
    closed: Vec<TrunkTrack>,
    scratch: LineScratch,
    hits: Vec<TrunkHit>,
    /// Trunk objects detected in single scan lines.
    pub detections: usize,
}

impl TrunkDetector {
    /// An empty detector.
    pub fn new() -> Self {
        Self::default()
    }

    /// Detects the trunks in one scan line and adds them to the tracks. `poses` (the dense
    /// track) and `track` (the same as a [`PoseTrack`]) place the beams.
    pub fn push_line(
        &mut self,
        line: &ScanLineRef<'_>,
        mount: &Isometry3<f64>,
        motor: &AngleTrack,
        track: &PoseTrack,
        poses: &[PlanarPose],
    ) {
        let mut hits = std::mem::take(&mut self.hits);
        hits.clear();
        // All trunks of a line share the line's middle stamp (one keyframe per line in the
        // graph); the axis is in the odometry frame, so the sighting from the pose at that
        // stamp places it exactly where the beams' own poses did.
        if let Some(stamp) = detect_line(line, mount, motor, track, &mut self.scratch, &mut hits) {
            self.add_hits(stamp, &hits, poses);
        }
        self.hits = hits;
    }

    fn add_hits(&mut self, stamp: Stamp, hits: &[TrunkHit], poses: &[PlanarPose]) {
        for hit in hits {
            let Some(pose) = pose_at(poses, stamp) else {
                return;
            };
            let rel = hit.axis - Vec2::new(pose.x, pose.y);
            let range = rel.norm();
            if !(range.is_finite() && range > 0.0) {
                continue;
            }
            let s = Sighting {
                stamp,
                pose,
                range,
                bearing: orchard_core::wrap_angle(rel.y.atan2(rel.x) - pose.theta),
            };
            self.detections += 1;
            self.add(s, hit.axis);
        }
    }

    fn add(&mut self, s: Sighting, at: Vec2) {
        let timeout = (TRACK_TIMEOUT_S * 1e9) as u64;
        // Close the tracks not seen for a while.
        let mut k = 0;
        while k < self.open.len() {
            if s.stamp.0.saturating_sub(self.open[k].last.0) > timeout {
                let t = self.open.swap_remove(k);
                self.closed.push(t);
            } else {
                k += 1;
            }
        }
        let best = self
            .open
            .iter()
            .enumerate()
            .map(|(j, t)| (j, (t.last_point() - at).norm()))
            .filter(|(_, d)| *d <= TRACK_GATE_M)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        match best {
            Some((j, _)) => {
                let t = &mut self.open[j];
                t.points.push(at);
                t.sightings.push(s);
                t.last = s.stamp;
            }
            None => self.open.push(TrunkTrack {
                points: vec![at],
                sightings: vec![s],
                last: s.stamp,
            }),
        }
    }

    /// The kept trunk tracks as passes (one pass = one trunk seen during one pass), ordered by
    /// first sighting.
    pub fn finish(mut self) -> Vec<Pass> {
        self.closed.append(&mut self.open);
        let mut out: Vec<Pass> = self
            .closed
            .into_iter()
            .filter(|t| {
                t.sightings.len() >= MIN_TRACK_SIGHTINGS && t.step_rms() <= MAX_TRACK_STEP_RMS_M
            })
            .map(|mut t| {
                t.sightings.sort_by_key(|s| s.stamp);
                Pass {
                    sightings: t.sightings,
                    lap: 0,
                }
            })
            .collect();
        out.sort_by_key(|p| p.first().stamp);
        out
    }
}

/// One trunk found in a single scan line, in the frame of the pose track that placed the beams.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrunkHit {
    /// Trunk axis: the near-surface centroid moved [`TRUNK_RADIUS_M`] on along the line of sight.
    pub axis: Vec2,
    /// Mean sensor origin of the trunk's beams: the line of sight is `axis − origin`.
    pub origin: Vec2,
    /// Centroid of the trunk's beams in the vehicle frame (the cut's height above the
    /// vehicle's ground plane is its z), for the tilt estimate of [`crate::attitude`].
    pub body: Vec3,
}

/// Reusable buffers of [`detect_line`]: the projected beams of a candidate object and the
/// beams' unit directions in the laser plane, kept while successive lines share their angles
/// (every line of one scanner does), so each beam costs no sine or cosine.
#[derive(Debug, Clone, Default)]
pub struct LineScratch {
    points: Vec<LidarPoint>,
    directions: Vec<(f64, f64)>,
    angles: (u64, u64),
}

impl LineScratch {
    /// Empty buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// Makes `directions` hold (cos aᵢ, sin aᵢ) for every beam of `line`.
    fn directions_for(&mut self, line: &ScanLineRef<'_>) {
        let angles = (line.angle_min.to_bits(), line.angle_increment.to_bits());
        if angles != self.angles || self.directions.len() != line.ranges.len() {
            self.directions.clear();
            self.directions.extend((0..line.ranges.len()).map(|i| {
                let (s, c) = (line.angle_min + i as f64 * line.angle_increment).sin_cos();
                (c, s)
            }));
            self.angles = angles;
        }
    }
}

/// The trunks of one scan line (module docs, "Detection"), appended to `out` in beam order;
/// `scratch` holds reusable buffers. Returns the line's middle stamp, or `None` (and nothing
/// appended) when the line has fewer than 3 beams or the motor track does not cover it.
pub fn detect_line(
    line: &ScanLineRef<'_>,
    mount: &Isometry3<f64>,
    motor: &AngleTrack,
    track: &PoseTrack,
    scratch: &mut LineScratch,
    out: &mut Vec<TrunkHit>,
) -> Option<Stamp> {
    let n = line.ranges.len();
    if n < 3 {
        return None;
    }
    scratch.directions_for(line);
    let LineScratch {
        points, directions, ..
    } = scratch;
    // Coarse placement in the vehicle frame with the motor angle of the line's middle: the
    // motor turns 0.25° during a line, a few millimetres at the band's ranges.
    let mid = Stamp(line.stamp.0 + (0.5 * n as f64 * line.time_increment * 1e9).round() as u64);
    let phi = motor.at(mid)?;
    let laser = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_axis_angle(&Vec3::x_axis(), phi)),
    );
    let sensor = mount * laser;
    let rotation = sensor.rotation.to_rotation_matrix();
    let valid = |i: usize| {
        let r = line.ranges[i] as f64;
        r.is_finite() && r >= line.range_min && r <= line.range_max
    };
    let local = |i: usize| {
        let r = line.ranges[i] as f64;
        let (c, s) = directions[i];
        Point3::from(rotation * Vec3::new(r * c, r * s, 0.0) + sensor.translation.vector)
    };
    // The beam's point in the vehicle frame when it lies in the band (each beam placed once).
    let band_point = |i: usize| {
        if !valid(i) {
            return None;
        }
        let p = local(i);
        let r = p.coords.xy().norm();
        let slack = BAND_SLACK_PER_M * r;
        ((BAND_MIN_M - slack..=BAND_MAX_M + slack).contains(&p.z) && r <= MAX_RANGE_M).then_some(p)
    };
    let mut i = 0;
    while i < n {
        let Some(mut prev) = band_point(i) else {
            i += 1;
            continue;
        };
        // The run of in-band beams that continue the object.
        let start = i;
        let mut sum = prev.coords;
        i += 1;
        while i < n {
            match band_point(i) {
                Some(p) if (p - prev).norm() <= JOIN_GAP_M => {
                    prev = p;
                    sum += p.coords;
                    i += 1;
                }
                _ => break,
            }
        }
        if let Some(mut hit) = try_object(line, start, i, mount, motor, track, points) {
            hit.body = sum / (i - start) as f64;
            out.push(hit);
        }
    }
    Some(mid)
}

/// The trunk made of beams `start..end` of `line`, if it stands in front of its background and
/// is narrow enough.
fn try_object(
    line: &ScanLineRef<'_>,
    start: usize,
    end: usize,
    mount: &Isometry3<f64>,
    motor: &AngleTrack,
    track: &PoseTrack,
    points: &mut Vec<LidarPoint>,
) -> Option<TrunkHit> {
    let near = line.ranges[start..end]
        .iter()
        .fold(0.0f64, |m, &r| m.max(r as f64));
    let behind = |j: Option<usize>| match j {
        None => false,
        Some(j) => {
            let r = line.ranges[j] as f64;
            let no_return = !r.is_finite() || r < line.range_min || r > line.range_max;
            no_return || r >= near + DEPTH_STEP_M
        }
    };
    if !behind(start.checked_sub(1)) || !behind((end < line.ranges.len()).then_some(end)) {
        return None;
    }
    points.clear();
    project_line(&sub_line(line, start, end), mount, motor, track, points);
    let first = points.first()?;
    let last = points[points.len() - 1];
    if (last.p.xy() - first.p.xy()).norm() > MAX_WIDTH_M {
        return None;
    }
    let k = points.len() as f64;
    let centroid = points.iter().fold(Vec2::zeros(), |a, p| a + p.p.xy()) / k;
    let origin = points.iter().fold(Vec2::zeros(), |a, p| a + p.origin.xy()) / k;
    let sight = centroid - origin;
    if sight.norm() < 1e-6 {
        return None;
    }
    Some(TrunkHit {
        axis: centroid + sight.normalize() * TRUNK_RADIUS_M,
        origin,
        body: Vec3::zeros(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A horizontal scan line (motor at 0) from a sensor 0.25 m above the ground, seeing a
    /// trunk of radius 0.05 m at (5, 2) against a far background.
    fn scene_line(trunk: Vec2, radius: f64, background: f32) -> (Vec<f32>, Vec<f32>) {
        let n = 721;
        let mut ranges = vec![background; n];
        for (i, r) in ranges.iter_mut().enumerate() {
            let a = -std::f64::consts::FRAC_PI_2 + i as f64 * 0.25f64.to_radians();
            let d = Vec2::new(a.cos(), a.sin());
            // Ray-circle intersection.
            let b = d.dot(&trunk);
            let c = trunk.norm_squared() - radius * radius;
            let disc = b * b - c;
            if disc >= 0.0 && b > 0.0 {
                *r = (b - disc.sqrt()) as f32;
            }
        }
        (ranges, vec![100.0; n])
    }

    fn run(ranges: &[f32], intens: &[f32], lines: usize) -> Vec<Pass> {
        let mount = Isometry3::translation(0.0, 0.0, 0.25);
        let motor = AngleTrack::new([(Stamp(0), 0.0), (Stamp(100_000_000_000), 0.0)]);
        let poses: Vec<PlanarPose> = [0u64, 100_000_000_000]
            .iter()
            .map(|&t| PlanarPose {
                stamp: Stamp(t),
                x: 0.0,
                y: 0.0,
                theta: 0.0,
                distance: 0.0,
            })
            .collect();
        let track = crate::registration::pose_track(&poses);
        let mut d = TrunkDetector::new();
        for k in 0..lines {
            let line = ScanLineRef {
                stamp: Stamp(1_000_000_000 + k as u64 * 25_000_000),
                angle_min: -std::f64::consts::FRAC_PI_2,
                angle_increment: 0.25f64.to_radians(),
                time_increment: 1.0 / (40.0 * 1440.0),
                range_min: 0.1,
                range_max: 30.0,
                ranges,
                intensities: intens,
            };
            d.push_line(&line, &mount, &motor, &track, &poses);
        }
        d.finish()
    }

    #[test]
    fn a_trunk_in_front_of_its_background_is_placed_at_its_axis() {
        let trunk = Vec2::new(5.0, 2.0);
        let (r, i) = scene_line(trunk, 0.05, 25.0);
        let passes = run(&r, &i, 4);
        assert_eq!(passes.len(), 1);
        let p = passes[0].mean();
        // Nominal radius 0.045 against a true 0.05: within a centimetre.
        assert!((p - trunk).norm() < 0.01, "{p:?}");
        assert_eq!(passes[0].sightings.len(), 4);
    }

    #[test]
    fn a_trunk_drifting_in_the_odometry_frame_stays_one_track() {
        // A vehicle crabbing down a slope: each sighting of the same trunk is placed 3 cm
        // further aside, 0.6 m over the pass, more than the gate about the track's mean.
        let mut d = TrunkDetector::new();
        let pose = PlanarPose {
            stamp: Stamp(0),
            x: 0.0,
            y: 0.0,
            theta: 0.0,
            distance: 0.0,
        };
        for k in 0..20u64 {
            let at = Vec2::new(5.0, 2.0 + 0.03 * k as f64);
            d.add(
                Sighting {
                    stamp: Stamp(k * 25_000_000),
                    pose,
                    range: at.norm(),
                    bearing: at.y.atan2(at.x),
                },
                at,
            );
        }
        let passes = d.finish();
        assert_eq!(passes.len(), 1);
        assert_eq!(passes[0].sightings.len(), 20);
        // Two trunks 0.25 m apart seen alternately are no track of either.
        let mut d = TrunkDetector::new();
        for k in 0..20u64 {
            let at = Vec2::new(5.0, 2.0 + 0.25 * (k % 2) as f64);
            d.add(
                Sighting {
                    stamp: Stamp(k * 25_000_000),
                    pose,
                    range: at.norm(),
                    bearing: at.y.atan2(at.x),
                },
                at,
            );
        }
        assert!(d.finish().is_empty());
    }

    #[test]
    fn a_wall_and_a_single_line_give_no_trunk() {
        // A wall: every beam returns at about the same range, no depth step.
        let (r, i) = (vec![4.0f32; 721], vec![100.0f32; 721]);
        assert!(run(&r, &i, 5).is_empty());
        // A trunk seen on fewer lines than a track needs.
        let (r, i) = scene_line(Vec2::new(5.0, 2.0), 0.05, f32::NAN);
        assert!(run(&r, &i, MIN_TRACK_SIGHTINGS - 1).is_empty());
        assert_eq!(
            run(&r, &i, MIN_TRACK_SIGHTINGS).len(),
            1,
            "no return behind counts as background"
        );
    }
}
