//! Per-scan-line perception (first paper, "Point Cloud Registration and Landmark Detection" and
//! "Tree Row Detection and Following"): each line is projected with the motor angle
//! interpolated between sync-pulse readings and the dead-reckoned pose at each beam's instant,
//! into the vehicle's odometry frame (planar, z = 0 on the ground under the vehicle). From the
//! projected points come
//! - post sightings: bright runs → blobs (`orchard_perception::landmarks`) that pass the
//!   taped-post shape check, as post-axis positions;
//! - row points: returns in the trunk/canopy height band, for the rolling row window;
//! - obstacle candidates: returns in the obstacle height band near the vehicle that a
//!   neighbouring beam confirms; the band is measured from the local ground where it is known
//!   to rise above the vehicle's plane — the lowest return of a descending beam over the last
//!   [`GROUND_MEMORY_S`] in the [`GROUND_CELL_M`] cell and its eight neighbours, a
//!   height-filtered grid in the spirit of the second paper's occupancy map — so a hump or a
//!   rise of grade ahead is not an obstacle (the vehicle's own ground plane does not follow
//!   it); elsewhere from the vehicle's plane; and only where the scan line crosses a face
//!   steeper than [`OBSTACLE_MIN_STEEPNESS`], since on bumps and humps the planar frame does
//!   not follow the vehicle's pitch and ground ahead can appear inside the band;
//! - trunks: narrow objects in the low trunk band standing in front of their background
//!   (`orchard_mapping::trunks::detect_line`, the mapping's detector), as axis positions, for
//!   the trunk odometry (`trunk_odometry`) and, as cut, for the tilt (`tilt`).
//!
//! With a tilt known (`tilt`), the returns the localization uses (row points, posts, trunk
//! axes) are levelled: moved horizontally to where they lie under the vehicle's roll and
//! pitch, their height above the vehicle's plane kept for the bands. The obstacle check keeps
//! the vehicle's plane (its row band allows for the tilt, `safety`), so a tilt that is stale
//! on a hump cannot move a return into the corridor.
//!
//! Known failure cases: a single blob is judged alone, without the band check over a track of
//! lines that mapping does, so a narrow reflector at tape height is taken for a post and left
//! to the localizer's association gate (`landmarks::tests::narrow_false_reflector_passes_the_shape_check`).

use orchard_core::{Stamp, Vec2};
use orchard_io::ros::LaserScan;
use orchard_mapping::trunks::{detect_line, LineScratch, TrunkHit};
use orchard_perception::landmarks::{
    bright_runs, sub_line, Blob, POST_RADIUS_M, RETRO_INTENSITY_MIN,
};
use orchard_perception::projection::{project_line, LidarPoint};
use orchard_perception::{AngleTrack, PoseTrack, ScanLineRef};

use super::inputs::{MotorTrack, OdomPose, OdomTrack};
use super::tilt::TiltTrig;

/// Longest span of one scan line accepted (s).
const MAX_LINE_SPAN_S: f64 = 0.1;
/// Points farther than this from the vehicle are not kept for rows or obstacles (m).
const KEEP_RANGE_M: f64 = 16.0;

/// Cell size of the local ground grid (m).
pub const GROUND_CELL_M: f64 = 0.5;
/// A cell's lowest return is forgotten after this long (s): the ground under a cell is seen
/// again within one motor half-turn (1.8 s).
pub const GROUND_MEMORY_S: f64 = 3.0;
/// An obstacle return needs a face steeper than this (rise over horizontal run, 45°) along its
/// scan line: drivable ground, even a hump seen from a vehicle tilted the other way, rises
/// less; a person, a bin or a post's side rises more wherever the scan plane is tilted by more
/// than 45° (half of every motor half-turn, so a standing obstacle is seen within 0.9 s).
pub const OBSTACLE_MIN_STEEPNESS: f64 = 1.0;
/// Beams either side searched for the face (a few centimetres of surface at 2-10 m).
const STEEP_SEARCH_BEAMS: u32 = 8;
/// Horizontal reach of that search (m) and the smallest rise that counts (m).
const STEEP_SEARCH_M: f64 = 0.3;
const STEEP_MIN_RISE_M: f64 = 0.04;
/// Only returns of beams descending at least this steeply (rad, 2°) are ground evidence: a
/// level beam's return is an object's side, never the ground under it.
pub const GROUND_BEAM_DESCENT_RAD: f64 = 2.0 * std::f64::consts::PI / 180.0;

/// Lowest ground-evidence return per grid cell over the last [`GROUND_MEMORY_S`] (odometry
/// frame).
#[derive(Debug, Default)]
struct GroundGrid {
    cells: std::collections::HashMap<(i64, i64), (f64, u64)>,
}

impl GroundGrid {
    fn key(q: Vec2) -> (i64, i64) {
        (
            (q.x / GROUND_CELL_M).floor() as i64,
            (q.y / GROUND_CELL_M).floor() as i64,
        )
    }
    fn add(&mut self, q: Vec2, z: f64, t: u64) {
        let memory = (GROUND_MEMORY_S * 1e9) as u64;
        let c = self.cells.entry(Self::key(q)).or_insert((z, t));
        if t.saturating_sub(c.1) > memory || z <= c.0 {
            *c = (z, t);
        }
    }
    /// Lowest remembered return in the cell of `q` and its neighbours; `None` when none.
    fn ground(&self, q: Vec2, t: u64) -> Option<f64> {
        let memory = (GROUND_MEMORY_S * 1e9) as u64;
        let (i, j) = Self::key(q);
        let mut lo: Option<f64> = None;
        for di in -1..=1 {
            for dj in -1..=1 {
                if let Some(&(z, s)) = self.cells.get(&(i + di, j + dj)) {
                    if t.saturating_sub(s) <= memory {
                        lo = Some(lo.map_or(z, |l: f64| l.min(z)));
                    }
                }
            }
        }
        lo
    }
    fn forget_before(&mut self, t: u64) {
        let memory = (GROUND_MEMORY_S * 1e9) as u64;
        self.cells.retain(|_, c| t.saturating_sub(c.1) <= memory);
    }
}

/// Range step to a neighbouring beam still on the same surface: absolute part (m).
const NEIGHBOUR_RANGE_TOLERANCE_M: f64 = 0.1;
/// Range step to a neighbouring beam still on the same surface: part per metre of range.
const NEIGHBOUR_RANGE_FRACTION: f64 = 0.02;

/// What one scan line gave.
#[derive(Debug, Clone, Default)]
pub struct LineResult {
    /// Time of the line's last beam (ns).
    pub end_ns: u64,
    /// Post-axis positions of the tape-like blobs (odometry frame).
    pub posts: Vec<Vec2>,
    /// Points in the row band (odometry frame).
    pub row_points: Vec<Vec2>,
    /// Points in the obstacle band within reach (odometry frame), with their height above the
    /// vehicle's plane (m).
    pub obstacle_points: Vec<(Vec2, f64)>,
    /// Trunks as cut, placed in the vehicle's plane (odometry frame): for the tilt.
    pub trunks: Vec<TrunkHit>,
    /// Trunk axes, levelled with the tilt, and sensor origins (odometry frame): for the trunk
    /// odometry.
    pub trunk_axes: Vec<(Vec2, Vec2)>,
}

/// Checks a scan message; the error says what is wrong.
pub fn check_scan(msg: &LaserScan) -> Result<Stamp, String> {
    let stamp = msg
        .header
        .stamp
        .to_stamp()
        .ok_or_else(|| format!("scan stamp out of range: {:?}", msg.header.stamp))?;
    let fields = [
        ("angle_min", msg.angle_min),
        ("angle_increment", msg.angle_increment),
        ("time_increment", msg.time_increment),
        ("range_min", msg.range_min),
        ("range_max", msg.range_max),
    ];
    for (k, v) in fields {
        if !v.is_finite() {
            return Err(format!("scan {k} is not finite: {v}"));
        }
    }
    if msg.ranges.is_empty() {
        return Err("scan has no ranges".into());
    }
    if !msg.intensities.is_empty() && msg.intensities.len() != msg.ranges.len() {
        return Err(format!(
            "scan has {} intensities for {} ranges",
            msg.intensities.len(),
            msg.ranges.len()
        ));
    }
    let span = msg.time_increment as f64 * (msg.ranges.len() - 1) as f64;
    if !(0.0..=MAX_LINE_SPAN_S).contains(&span) {
        return Err(format!("scan spans {span:.4} s (time_increment {} s × {} beams), outside [0, {MAX_LINE_SPAN_S}] s", msg.time_increment, msg.ranges.len()));
    }
    if !(msg.range_min >= 0.0 && msg.range_max > msg.range_min) {
        return Err(format!(
            "scan range limits [{}, {}] m are not 0 ≤ min < max",
            msg.range_min, msg.range_max
        ));
    }
    Ok(stamp)
}

/// Borrowed view of a checked scan (the mapping pipeline's own view of a `LaserScan`).
pub use orchard_mapping::streams::scan_line as line_ref;

/// Reusable buffers of the line processor.
#[derive(Debug, Default)]
pub struct LineProcessor {
    points: Vec<LidarPoint>,
    bright: Vec<LidarPoint>,
    trunk: LineScratch,
    ground: GroundGrid,
    lines: u64,
}

/// Bands the processor sorts points into.
#[derive(Debug, Clone, Copy)]
pub struct Bands {
    /// Row band [lo, hi] above base_link (m).
    pub row: [f64; 2],
    /// Obstacle band [lo, hi] above base_link (m).
    pub obstacle: [f64; 2],
}

impl LineProcessor {
    /// Projects `line`, levelled with `tilt` (roll, pitch) when there is one, and sorts its
    /// points; `None` when the tracks do not cover the line (no motor reading or encoder pose
    /// near it).
    pub fn process(
        &mut self,
        line: &ScanLineRef<'_>,
        mount: &nalgebra::Isometry3<f64>,
        motor: &MotorTrack,
        odom: &OdomTrack,
        bands: Bands,
        tilt: Option<(f64, f64)>,
    ) -> Option<LineResult> {
        let t0 = line.stamp.0;
        let span_ns = (line.time_increment * (line.ranges.len().saturating_sub(1)) as f64 * 1e9)
            .ceil() as u64
            + 1;
        let t1 = t0 + span_ns;
        let (m0, m1) = (motor.at(t0)?, motor.at(t1)?);
        let (p0, p1) = (odom.at(t0)?, odom.at(t1)?);
        let motor_track = AngleTrack::new([(Stamp(t0), m0), (Stamp(t1), m1)]);
        let pose_track = PoseTrack::new([(Stamp(t0), p0.iso3()), (Stamp(t1), p1.iso3())]);
        self.points.clear();
        project_line(line, mount, &motor_track, &pose_track, &mut self.points);
        let mut out = LineResult {
            end_ns: t1,
            ..LineResult::default()
        };
        let level = tilt.map(|t| Leveller::new(&p0, &p1, t));
        let centre = p1.p;
        let pts = &self.points;
        let descent = GROUND_BEAM_DESCENT_RAD.tan();
        for lp in pts.iter() {
            let q = lp.p.xy();
            let d = lp.p - lp.origin;
            if (q - centre).norm_squared() <= KEEP_RANGE_M * KEEP_RANGE_M
                && d.z < -descent * d.xy().norm()
            {
                self.ground.add(q, lp.p.z, lp.stamp.0);
            }
        }
        self.lines += 1;
        if self.lines.is_multiple_of(200) {
            self.ground.forget_before(t1);
        }
        for (k, lp) in pts.iter().enumerate() {
            let q = lp.p.xy();
            if (q - centre).norm_squared() > KEEP_RANGE_M * KEEP_RANGE_M {
                continue;
            }
            let z = lp.p.z;
            // Height above the local ground where the ground is known to rise above the
            // vehicle's plane (a hump ahead, the uphill side of a cross slope), else above the
            // vehicle's plane: the grid only ever removes candidates, it never adds one. Both
            // bands use it, so rising ground is neither an obstacle nor a row.
            let h = z - self
                .ground
                .ground(q, lp.stamp.0)
                .unwrap_or(0.0)
                .clamp(0.0, z.max(0.0));
            if h >= bands.row[0] && z <= bands.row[1] {
                out.row_points
                    .push(level.as_ref().map_or(q, |l| l.apply(lp)));
            }
            // The vehicle pitches and rolls on bumps and humps and the planar frame does not
            // follow, so ground ahead can appear well inside the band; an obstacle also has a
            // face steeper than any drivable ground where the scan line crosses it.
            if h >= bands.obstacle[0]
                && z <= bands.obstacle[1]
                && has_neighbour(pts, k)
                && rises_steeply(pts, k)
            {
                out.obstacle_points.push((q, z));
            }
        }
        for (a, b) in bright_runs(line, RETRO_INTENSITY_MIN) {
            self.bright.clear();
            project_line(
                &sub_line(line, a, b),
                mount,
                &motor_track,
                &pose_track,
                &mut self.bright,
            );
            if let Some(l) = level.as_ref() {
                for lp in self.bright.iter_mut() {
                    let q = l.apply(lp);
                    (lp.p.x, lp.p.y) = (q.x, q.y);
                }
            }
            if let Some(blob) = Blob::from_points(&self.bright, POST_RADIUS_M) {
                // The odometry frame has the ground under the vehicle at z = 0.
                if blob.looks_like_tape(0.0) {
                    out.posts.push(blob.axis);
                }
            }
        }
        detect_line(
            line,
            mount,
            &motor_track,
            &pose_track,
            &mut self.trunk,
            &mut out.trunks,
        );
        let (s, c) = p1.theta.sin_cos();
        out.trunk_axes = out
            .trunks
            .iter()
            .map(|h| {
                let d = level
                    .as_ref()
                    .map_or(Vec2::zeros(), |l| l.tilt.offset(h.body));
                (
                    h.axis + Vec2::new(c * d.x - s * d.y, s * d.x + c * d.y),
                    h.origin,
                )
            })
            .collect();
        Some(out)
    }
}

/// Levels the points of one scan line (module docs): the vehicle's pose at each beam is
/// interpolated between the line's first and last poses, its heading taken as the line's mean
/// (a line spans 25 ms, in which the heading turns by a few hundredths of a degree).
struct Leveller {
    p0: Vec2,
    dp: Vec2,
    t0: u64,
    span: f64,
    sin_cos: (f64, f64),
    tilt: TiltTrig,
}

impl Leveller {
    fn new(p0: &OdomPose, p1: &OdomPose, tilt: (f64, f64)) -> Self {
        Leveller {
            p0: p0.p,
            dp: p1.p - p0.p,
            t0: p0.t,
            span: p1.t.saturating_sub(p0.t).max(1) as f64,
            sin_cos: (0.5 * (p0.theta + p1.theta)).sin_cos(),
            tilt: TiltTrig::new(tilt),
        }
    }

    /// Where `lp` lies horizontally under the tilt.
    fn apply(&self, lp: &LidarPoint) -> Vec2 {
        let u = (lp.stamp.0.saturating_sub(self.t0) as f64 / self.span).clamp(0.0, 1.0);
        let (s, c) = self.sin_cos;
        let q = lp.p.xy() - (self.p0 + self.dp * u);
        let d = self.tilt.offset(orchard_core::Vec3::new(
            c * q.x + s * q.y,
            -s * q.x + c * q.y,
            lp.p.z,
        ));
        lp.p.xy() + Vec2::new(c * d.x - s * d.y, s * d.x + c * d.y)
    }
}

/// Whether the return `k` has a neighbouring beam of its line at a consistent range: an
/// isolated return (a spurious one short of its target: dust, an insect, a mixed pixel) has
/// none, while any real object wider than a few centimetres within reach is hit by adjacent
/// beams (0.25° apart: 3 cm at 7 m).
fn has_neighbour(pts: &[LidarPoint], k: usize) -> bool {
    let p = &pts[k];
    let tol = NEIGHBOUR_RANGE_TOLERANCE_M + NEIGHBOUR_RANGE_FRACTION * p.range;
    [k.wrapping_sub(1), k + 1]
        .into_iter()
        .filter_map(|j| pts.get(j))
        .any(|q| q.beam.abs_diff(p.beam) == 1 && (q.range - p.range).abs() <= tol)
}

/// Whether a return within [`STEEP_SEARCH_BEAMS`] beams and [`STEEP_SEARCH_M`] of `pts[k]` on
/// its scan line differs from it in height by at least [`STEEP_MIN_RISE_M`] and
/// [`OBSTACLE_MIN_STEEPNESS`] times their horizontal distance.
fn rises_steeply(pts: &[LidarPoint], k: usize) -> bool {
    let p = &pts[k];
    let lo = k.saturating_sub(STEEP_SEARCH_BEAMS as usize);
    let hi = (k + STEEP_SEARCH_BEAMS as usize + 1).min(pts.len());
    pts[lo..hi].iter().any(|q| {
        let run = (q.p.xy() - p.p.xy()).norm();
        let rise = (q.p.z - p.p.z).abs();
        q.beam.abs_diff(p.beam) <= STEEP_SEARCH_BEAMS
            && run <= STEEP_SEARCH_M
            && rise >= STEEP_MIN_RISE_M
            && rise >= OBSTACLE_MIN_STEEPNESS * run
    })
}

/// Range and bearing of `q` (odometry frame) from the vehicle at `pose`.
pub fn range_bearing(pose: &OdomPose, q: Vec2) -> (f64, f64) {
    let l = pose.local(q);
    (l.norm(), l.y.atan2(l.x))
}

#[cfg(test)]
mod ground_tests {
    use super::*;

    #[test]
    fn the_ground_grid_keeps_the_lowest_recent_return_around_a_cell() {
        let mut g = GroundGrid::default();
        let s = 1_000_000_000u64;
        g.add(Vec2::new(5.1, 0.2), 0.30, s);
        g.add(Vec2::new(5.2, 0.3), 0.28, s);
        g.add(Vec2::new(5.6, 0.2), 0.25, s); // the neighbouring cell
        assert_eq!(g.ground(Vec2::new(5.3, 0.1), s), Some(0.25));
        assert_eq!(
            g.ground(Vec2::new(9.0, 0.1), s),
            None,
            "nothing known two cells away"
        );
        // Forgotten after the memory; a newer, higher return replaces a stale low one.
        let later = s + (GROUND_MEMORY_S * 1e9) as u64 + 1;
        assert_eq!(g.ground(Vec2::new(5.3, 0.1), later), None);
        g.add(Vec2::new(5.1, 0.2), 0.40, later);
        assert_eq!(g.ground(Vec2::new(5.1, 0.2), later), Some(0.40));
        g.forget_before(later);
        assert_eq!(g.cells.len(), 1);
    }
}
