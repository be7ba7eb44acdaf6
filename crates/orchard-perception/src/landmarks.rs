//! Landmark detection in the registered point cloud (first paper, "Point Cloud Registration and
//! Landmark Detection"): retro-reflective tape returns far brighter than anything else, so
//! landmarks are clusters of the highest-intensity returns, checked for the shape of a taped
//! post.
//!
//! Three levels:
//! - a **run**: consecutive bright beams of one scan line ([`bright_runs`]);
//! - a **blob**: one run projected to 3D, with its horizontal width and vertical span
//!   ([`Blob::from_points`]); the post axis lies one post radius behind the blob's centroid
//!   along the horizontal line of sight;
//! - a **track**: blobs of consecutive scan lines on the same object during one pass
//!   ([`Tracker`]), judged as a whole by [`judge_track`]: a taped post is narrow (its diameter,
//!   ~10 cm) and its tape band short (~30 cm); a sign or a vest is wider and its band taller.
//!   The band's height is judged where the post was seen nearest: the ground under the vehicle
//!   is the reference, and a farther post may stand on ground that rises or falls from it (a
//!   hump in the headland) by more than any tilt allowance.
//!
//! Known failure cases:
//! - a reflector as narrow as a post and with a band no taller than the tape is accepted here;
//!   only consistency across laps (in the mapper) can reject it if it moves
//!   (`tests::narrow_false_reflector_passes_the_shape_check`);
//! - a track seen in a single scan line cannot be judged for its band and is rejected as too
//!   short (`tests::single_blob_tracks_are_rejected`).

use orchard_core::{Stamp, Vec2, Vec3};

use crate::projection::{LidarPoint, ScanLineRef};

/// Intensity above which a return is taken as retro-reflective. The simulated scanner (like the
/// Hokuyo units of the paper) returns > ~4000 from retro-reflective tape and < ~1500 from bark,
/// foliage, ground and painted surfaces; 2500 sits near the geometric mean of the two levels so
/// either may move by ~40 % before returns are misclassified.
pub const RETRO_INTENSITY_MIN: f32 = 2500.0;
/// Largest range step between neighbouring bright beams of one run (m).
pub const RUN_RANGE_JUMP_M: f64 = 0.3;
/// Post radius assumed when moving from the lit surface to the post axis (m): the paper's end
/// posts, ~10 cm in diameter.
pub const POST_RADIUS_M: f64 = 0.05;
/// Widest horizontal extent of one blob still taken as a post (m): the post diameter plus
/// range noise and one beam of angular quantisation at 10 m.
pub const MAX_POST_WIDTH_M: f64 = 0.22;
/// Tallest vertical extent of one blob still taken as tape (m): the ~30 cm tape band plus
/// margin; a sign or vest band is 60 cm.
pub const MAX_TAPE_SPAN_M: f64 = 0.45;
/// Nominal tape height above the ground at the vehicle (m); the paper puts the tape at the
/// scanner's height, about 50 cm.
pub const TAPE_HEIGHT_M: f64 = 0.5;
/// Allowed deviation of a blob's centre from the nominal tape height at zero range (m): the
/// half band plus margin.
pub const TAPE_HEIGHT_TOLERANCE_M: f64 = 0.45;
/// Largest vehicle tilt the height check allows for (deg). Planar odometry does not know the
/// vehicle's pitch and roll, so a tilted vehicle sees the tape at a height off by
/// range·tan(tilt); 12° covers an 8° cross slope plus headland humps.
pub const MAX_UNMODELLED_TILT_DEG: f64 = 12.0;
/// Largest distance between a blob and a track for the blob to join it (m).
pub const TRACK_GATE_M: f64 = 0.5;
/// Longest time without a blob before a track is closed (s). The scan plane sweeps through a
/// post's tape band once per half turn of the motor (180° at 100°/s: 1.8 s); 4 s tolerates one
/// missed sweep.
pub const TRACK_MAX_GAP_S: f64 = 4.0;
/// Fewest points a blob needs to be used: a single beam carries no width and, at long range,
/// may be a partial hit on the band's edge.
pub const MIN_BLOB_POINTS: usize = 2;
/// Fewest blobs a track needs to be judged.
pub const MIN_TRACK_BLOBS: usize = 2;
/// Largest fraction of a track's blobs that may fail the shape check.
pub const MAX_BAD_BLOB_FRACTION: f64 = 0.25;

/// Index ranges `[start, end)` of consecutive beams with intensity ≥ `threshold` and a valid
/// range, split where the range jumps by more than [`RUN_RANGE_JUMP_M`].
pub fn bright_runs(line: &ScanLineRef<'_>, threshold: f32) -> Vec<(usize, usize)> {
    let mut runs = Vec::new();
    let mut start: Option<usize> = None;
    let n = line.ranges.len().min(line.intensities.len());
    let valid = |i: usize| {
        let r = line.ranges[i] as f64;
        r.is_finite()
            && r >= line.range_min
            && r <= line.range_max
            && line.intensities[i] >= threshold
    };
    for i in 0..n {
        let ok = valid(i);
        if let Some(s) = start {
            let jump =
                ok && (line.ranges[i] as f64 - line.ranges[i - 1] as f64).abs() > RUN_RANGE_JUMP_M;
            if !ok || jump {
                runs.push((s, i));
                start = ok.then_some(i);
            }
        } else if ok {
            start = Some(i);
        }
    }
    if let Some(s) = start {
        runs.push((s, n));
    }
    runs
}

/// The sub-line of beams `[start, end)` of `line`, with stamp and first angle shifted to match.
pub fn sub_line<'a>(line: &ScanLineRef<'a>, start: usize, end: usize) -> ScanLineRef<'a> {
    ScanLineRef {
        stamp: Stamp(line.stamp.0 + (start as f64 * line.time_increment * 1e9).round() as u64),
        angle_min: line.angle_min + start as f64 * line.angle_increment,
        ranges: &line.ranges[start..end],
        intensities: &line.intensities[start..end],
        ..*line
    }
}

/// One run of bright returns projected to 3D.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blob {
    /// Mean beam time.
    pub stamp: Stamp,
    /// Centroid of the lit points (fixed frame, m).
    pub centroid: Vec3,
    /// Sensor origin at the blob's time (fixed frame, m).
    pub sensor: Vec3,
    /// Estimated post axis: the centroid moved one post radius further along the horizontal
    /// line of sight (fixed frame, m).
    pub axis: Vec2,
    /// Horizontal extent (m).
    pub width_m: f64,
    /// Vertical extent (m).
    pub z_span_m: f64,
    /// Number of points.
    pub points: usize,
}

impl Blob {
    /// A blob from the projected points of one run; `None` when there are fewer than
    /// [`MIN_BLOB_POINTS`].
    pub fn from_points(points: &[LidarPoint], post_radius: f64) -> Option<Blob> {
        let n = points.len();
        if n < MIN_BLOB_POINTS {
            return None;
        }
        let inv = 1.0 / n as f64;
        let centroid = points.iter().fold(Vec3::zeros(), |a, p| a + p.p) * inv;
        let sensor = points.iter().fold(Vec3::zeros(), |a, p| a + p.origin) * inv;
        let t = points.iter().map(|p| p.stamp.0 as f64).sum::<f64>() * inv;
        let (first, last) = (points[0].p, points[n - 1].p);
        let width_m = (last.xy() - first.xy()).norm();
        let (zmin, zmax) = points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p.p.z), hi.max(p.p.z))
            });
        let sight = centroid.xy() - sensor.xy();
        let dir = if sight.norm() > 1e-9 {
            sight.normalize()
        } else {
            Vec2::zeros()
        };
        Some(Blob {
            stamp: Stamp(t.round() as u64),
            centroid,
            sensor,
            axis: centroid.xy() + dir * post_radius,
            width_m,
            z_span_m: zmax - zmin,
            points: n,
        })
    }

    /// Horizontal distance from the sensor to the blob (m).
    pub fn range(&self) -> f64 {
        (self.centroid.xy() - self.sensor.xy()).norm()
    }

    /// The blob's verdict: post-shaped (narrow, short band) and at tape height relative to
    /// `ground_z` (the ground under the vehicle, fixed frame) within the tolerance of an
    /// unmodelled tilt of up to [`MAX_UNMODELLED_TILT_DEG`] at the blob's range.
    pub fn verdict(&self, ground_z: f64) -> TapeVerdict {
        let tolerance =
            TAPE_HEIGHT_TOLERANCE_M + self.range() * MAX_UNMODELLED_TILT_DEG.to_radians().tan();
        TapeVerdict {
            post_shaped: self.width_m <= MAX_POST_WIDTH_M && self.z_span_m <= MAX_TAPE_SPAN_M,
            at_tape_height: (self.centroid.z - ground_z - TAPE_HEIGHT_M).abs() <= tolerance,
        }
    }

    /// Whether the blob alone has the shape of taped post: [`Blob::verdict`], both parts.
    pub fn looks_like_tape(&self, ground_z: f64) -> bool {
        self.verdict(ground_z).ok()
    }
}

/// One blob's shape check, its two parts kept apart for [`judge_track`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TapeVerdict {
    /// As narrow as a post, with a band no taller than tape.
    pub post_shaped: bool,
    /// At tape height above the ground under the vehicle, within the tilt allowance.
    pub at_tape_height: bool,
}

impl TapeVerdict {
    /// Both parts hold.
    pub fn ok(&self) -> bool {
        self.post_shaped && self.at_tape_height
    }
}

/// Blobs of consecutive scan lines on the same object during one pass.
#[derive(Debug, Clone, Default)]
pub struct Track {
    /// The blobs, in time order.
    pub blobs: Vec<Blob>,
    /// Each blob's [`Blob::verdict`].
    pub verdicts: Vec<TapeVerdict>,
}

impl Track {
    /// Mean post-axis estimate.
    pub fn mean_axis(&self) -> Vec2 {
        self.blobs.iter().fold(Vec2::zeros(), |a, b| a + b.axis) / self.blobs.len().max(1) as f64
    }
    /// Time of the first blob.
    pub fn first_stamp(&self) -> Stamp {
        self.blobs.first().map_or(Stamp(0), |b| b.stamp)
    }
    /// Time of the last blob.
    pub fn last_stamp(&self) -> Stamp {
        self.blobs.last().map_or(Stamp(0), |b| b.stamp)
    }
}

/// Why a track is not a taped post.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// Fewer than [`MIN_TRACK_BLOBS`] blobs.
    TooShort,
    /// Too many blobs wider than a post, or with a band taller than tape, or off tape height.
    Shape,
}

/// Judges a whole track: long enough, and nearly all its blobs post-shaped. A blob off tape
/// height counts against the track only when the blob seen nearest is off it too: the height
/// is measured from the ground under the vehicle, which on a humped headland may lie a metre
/// or more above or below the ground of a post 10 m away, and least so at the nearest sighting.
pub fn judge_track(track: &Track) -> Result<(), Rejection> {
    if track.blobs.len() < MIN_TRACK_BLOBS {
        return Err(Rejection::TooShort);
    }
    let nearest_at_height = track
        .blobs
        .iter()
        .zip(&track.verdicts)
        .min_by(|a, b| a.0.range().total_cmp(&b.0.range()))
        .is_some_and(|(_, v)| v.at_tape_height);
    let bad = track
        .verdicts
        .iter()
        .filter(|v| !v.post_shaped || !(v.at_tape_height || nearest_at_height))
        .count();
    if bad as f64 > MAX_BAD_BLOB_FRACTION * track.blobs.len() as f64 {
        return Err(Rejection::Shape);
    }
    Ok(())
}

/// Groups blobs, fed in time order, into tracks.
#[derive(Debug, Default)]
pub struct Tracker {
    open: Vec<Track>,
    closed: Vec<Track>,
}

impl Tracker {
    /// A tracker with no tracks.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one blob with its own shape verdict.
    pub fn push(&mut self, blob: Blob, verdict: TapeVerdict) {
        let now = blob.stamp.0;
        let gap_ns = (TRACK_MAX_GAP_S * 1e9) as u64;
        let mut k = 0;
        while k < self.open.len() {
            if now.saturating_sub(self.open[k].last_stamp().0) > gap_ns {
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
            .map(|(i, t)| (i, (t.blobs[t.blobs.len() - 1].axis - blob.axis).norm()))
            .filter(|(_, d)| *d <= TRACK_GATE_M)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        match best {
            Some((i, _)) => {
                self.open[i].blobs.push(blob);
                self.open[i].verdicts.push(verdict);
            }
            None => self.open.push(Track {
                blobs: vec![blob],
                verdicts: vec![verdict],
            }),
        }
    }

    /// Closes every track and returns them ordered by first blob time.
    pub fn finish(mut self) -> Vec<Track> {
        self.closed.append(&mut self.open);
        self.closed.sort_by_key(|t| t.first_stamp().0);
        self.closed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OK: TapeVerdict = TapeVerdict {
        post_shaped: true,
        at_tape_height: true,
    };

    fn blob(t: u64, x: f64, width: f64, span: f64, z: f64) -> Blob {
        Blob {
            stamp: Stamp(t),
            centroid: Vec3::new(x, 0.0, z),
            sensor: Vec3::new(x - 5.0, 0.0, 0.5),
            axis: Vec2::new(x + POST_RADIUS_M, 0.0),
            width_m: width,
            z_span_m: span,
            points: 4,
        }
    }

    #[test]
    fn runs_split_at_dim_beams_and_range_jumps() {
        let ranges = [5.0, 5.0, 5.0, 5.0, 9.0, 9.0, f32::NAN, 4.0];
        let intens = [
            5000.0, 5000.0, 100.0, 5000.0, 5000.0, 5000.0, 5000.0, 5000.0,
        ];
        let line = ScanLineRef {
            stamp: Stamp(0),
            angle_min: 0.0,
            angle_increment: 0.01,
            time_increment: 1e-5,
            range_min: 0.1,
            range_max: 30.0,
            ranges: &ranges,
            intensities: &intens,
        };
        assert_eq!(
            bright_runs(&line, RETRO_INTENSITY_MIN),
            vec![(0, 2), (3, 4), (4, 6), (7, 8)]
        );
        let s = sub_line(&line, 3, 4);
        assert_eq!(s.stamp, Stamp(30_000));
        assert!((s.angle_min - 0.03).abs() < 1e-12);
    }

    #[test]
    fn a_post_passes_and_a_sign_fails_the_shape_check() {
        assert!(blob(0, 5.0, 0.08, 0.05, 0.5).looks_like_tape(0.0));
        assert!(
            !blob(0, 5.0, 0.6, 0.05, 0.9).looks_like_tape(0.0),
            "a sign is wider than a post"
        );
        assert!(
            !blob(0, 5.0, 0.08, 0.6, 0.5).looks_like_tape(0.0),
            "a vest's band is taller than tape"
        );
        assert!(
            !blob(0, 5.0, 0.08, 0.05, 2.5).looks_like_tape(0.0),
            "above the tape height"
        );
        assert!(
            blob(0, 5.0, 0.08, 0.05, -0.5).looks_like_tape(0.0),
            "a tilted vehicle sees the tape low"
        );
    }

    #[test]
    fn tracker_separates_objects_and_passes() {
        let mut tr = Tracker::new();
        for k in 0..5 {
            tr.push(blob(k * 25_000_000, 5.0, 0.08, 0.05, 0.5), OK);
            tr.push(blob(k * 25_000_000 + 1, 10.0, 0.08, 0.05, 0.5), OK);
        }
        // Same place, 100 s later: another pass.
        tr.push(blob(100_000_000_000, 5.0, 0.08, 0.05, 0.5), OK);
        let tracks = tr.finish();
        assert_eq!(tracks.len(), 3);
        assert_eq!(tracks[0].blobs.len(), 5);
        assert!(judge_track(&tracks[0]).is_ok());
    }

    #[test]
    fn single_blob_tracks_are_rejected() {
        let t = Track {
            blobs: vec![blob(0, 5.0, 0.08, 0.05, 0.5)],
            verdicts: vec![OK],
        };
        assert_eq!(judge_track(&t), Err(Rejection::TooShort));
    }

    #[test]
    fn narrow_false_reflector_passes_the_shape_check() {
        // A reflective strip on a thin pole at tape height is indistinguishable by shape.
        let t = Track {
            blobs: vec![blob(0, 5.0, 0.06, 0.1, 0.6), blob(1, 5.0, 0.06, 0.1, 0.6)],
            verdicts: vec![OK, OK],
        };
        assert!(judge_track(&t).is_ok());
    }

    #[test]
    fn mostly_wide_tracks_are_rejected() {
        let blobs: Vec<Blob> = (0..4)
            .map(|k| blob(k, 5.0, if k == 0 { 0.1 } else { 0.5 }, 0.1, 0.9))
            .collect();
        let verdicts = blobs.iter().map(|b| b.verdict(0.0)).collect();
        assert_eq!(
            judge_track(&Track { blobs, verdicts }),
            Err(Rejection::Shape)
        );
    }

    /// A post seen at 4.5-9.4 m while the vehicle climbs a hump, as on `steep` seed 30: at
    /// 9.4 m the ground under the vehicle is 2.5 m off the ground at the post, beyond the tilt
    /// allowance; at the nearest sighting it is at tape height.
    fn across_a_hump(near_z: f64) -> Track {
        let b = |t: u64, range: f64, z: f64| {
            let mut b = blob(t, 0.0, 0.08, 0.03, z);
            b.sensor = Vec3::new(-range, 0.0, 0.5);
            b
        };
        let blobs = vec![b(0, 9.4, -2.6), b(1, 7.0, 1.9), b(2, 4.5, near_z)];
        let verdicts = blobs.iter().map(|b| b.verdict(0.0)).collect();
        Track { blobs, verdicts }
    }

    #[test]
    fn tape_height_is_judged_where_the_post_is_seen_nearest() {
        let t = across_a_hump(0.4);
        assert!(
            !t.verdicts[0].at_tape_height,
            "the far blob is off tape height"
        );
        assert!(judge_track(&t).is_ok());
        let off = across_a_hump(2.6);
        assert!(!off.verdicts[2].at_tape_height);
        assert_eq!(
            judge_track(&off),
            Err(Rejection::Shape),
            "off tape height where seen nearest"
        );
        // The allowance for the height does not extend to the width.
        let mut wide = across_a_hump(0.4);
        wide.blobs[0].width_m = 0.5;
        wide.verdicts[0] = wide.blobs[0].verdict(0.0);
        assert_eq!(judge_track(&wide), Err(Rejection::Shape));
    }
}
