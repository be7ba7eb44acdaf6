//! Block mapping from a bag, end to end: encoder odometry → registration and landmark
//! detection → map correction by the chosen [`Method`] → block map file.
//!
//! Methods plug in at one place: [`Method`] names them and [`map_detections`] dispatches; a
//! method receives the odometry and the detections (shared by all methods) and returns merged
//! landmarks in the odometry frame: [`Method::Paper`] (the first paper's linear loop closure) or
//! [`Method::Graph`] (landmark graph SLAM, Grisetti et al. 2010, see [`crate::graph_method`]).
//! Both go through the same consistency rule and `build_map`, so map files, rows and block
//! frame are built the same way.
//!
//! Known failure cases: a bag without the first landmark at the end of the drive has no loop
//! to close; the map is then written from raw odometry with a warning
//! (`paper::tests::no_loop_without_a_final_sighting`); a post seen in only one visit of a
//! multi-lap drive (occluded on every other lap) is dropped as inconsistent, even when it is
//! real (`landmark_map::tests::visits_are_counted_from_driving_distance_not_lap_boundaries`).

use std::path::Path;

use nalgebra::Isometry3;
use orchard_core::Vec2;
use orchard_io::map::{
    ellipse_of, BlockFrame, BlockMap, MapLandmark, MapRow, MapTrunk, Provenance,
};
use orchard_io::ros::LaserScan;
use orchard_io::BagReader;
use orchard_perception::{AngleTrack, ScanLineRef};

use crate::graph_method::{map_graph, HEADLAND_LINE_GATE_M, ROW_BOW_GATE_M};
use crate::graph_slam::SlamError;
use crate::ground_attitude::WheelGeometry;
use crate::landmark_map::{label, merge, structure, Merged, VISIT_GAP_FRACTION};
use crate::odometry::{encoder_odometry, OdometryError, PlanarPose};
use crate::paper::{
    assign_laps, close_loops_consistently, equalise_spans, pass_distance, place_sides,
    straighten_side, PaperError,
};
use crate::registration::{detect, Detections};
use crate::streams::{
    encoder_samples, lidar_mount, motor_stream, odometry_params, StreamError, TopicNames,
    VehicleConstants,
};

/// Scan lines further apart than this are a gap in the recording (ns): 0.5 s, twenty lines of
/// the 40 Hz scanner.
pub const SCAN_GAP_NS: u64 = 500_000_000;

/// Mapping method.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// The first paper: odometry, linear loop-closure correction, and the corner-landmark
    /// constraints when the block has them.
    Paper,
    /// Landmark graph SLAM (Grisetti et al. 2010): keyframes with encoder-noise odometry
    /// factors, robust range-bearing factors, association across laps by Mahalanobis gating,
    /// marginal covariances ([`crate::graph_method`]).
    Graph,
}

impl Method {
    /// Name used on the command line and in the map's provenance.
    pub fn name(self) -> &'static str {
        match self {
            Method::Paper => "paper",
            Method::Graph => "graph",
        }
    }
}

/// Mapping options.
#[derive(Debug, Clone)]
pub struct MapOptions {
    /// Method.
    pub method: Method,
    /// Topic and joint names.
    pub topics: TopicNames,
    /// The block has the four extra corner landmarks (the paper's steep-block method).
    pub corner_landmarks: bool,
    /// The graph method refines the tilt with the ground under the wheels
    /// ([`crate::ground_attitude`]); off, the tilt is the trunk lean's alone.
    pub ground_attitude: bool,
    /// The graph method holds each row's end posts and trunks on one straight line, and each
    /// side's row ends on another (the block-structure prior of
    /// [`crate::graph_method::map_graph`]); off for blocks with curved rows on a slope.
    pub straight_rows: bool,
    /// Vehicle constants given in place of the bag's `vehicle` metadata.
    pub vehicle: VehicleConstants,
}

impl Default for MapOptions {
    fn default() -> Self {
        MapOptions {
            method: Method::Paper,
            topics: TopicNames::default(),
            corner_landmarks: false,
            ground_attitude: true,
            straight_rows: true,
            vehicle: VehicleConstants::default(),
        }
    }
}

/// Why a bag could not be mapped.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    /// Reading the bag's streams failed.
    #[error(transparent)]
    Stream(#[from] StreamError),
    /// Odometry could not be integrated.
    #[error("{path}: encoder odometry: {source}")]
    Odometry {
        /// Bag path.
        path: String,
        /// Cause.
        #[source]
        source: OdometryError,
    },
    /// Too little data to map.
    #[error("{path}: {what}")]
    Insufficient {
        /// Bag path.
        path: String,
        /// What is missing.
        what: String,
    },
}

/// A map and how it was made.
#[derive(Debug, Clone)]
pub struct MapOutput {
    /// The map.
    pub map: BlockMap,
    /// Odometry poses used.
    pub odometry: Vec<PlanarPose>,
    /// Landmark positions from raw odometry, one per pass (the paper's Figure 4).
    pub raw_passes: Vec<Vec2>,
    /// Detection statistics.
    pub scan_lines: usize,
    /// Bright returns projected.
    pub bright_points: usize,
    /// Trunk tracks found ([`crate::trunks`]; used by the graph method).
    pub trunk_tracks: usize,
    /// Laps detected from the odometry heading.
    pub laps: usize,
    /// Gap between the first landmark's first and last odometry positions, if closed (m).
    pub loop_gap_m: Option<f64>,
    /// The vehicle's tilt the graph method used (empty for the paper method).
    pub tilt: crate::attitude::AttitudeTrack,
}

/// The vehicle's tilt along the drive: the trunk lean ([`crate::attitude`]), refined with
/// the ground under the wheels ([`crate::ground_attitude`]) when the wheel geometry is known
/// and the block is not level; and whether it was so refined.
fn vehicle_tilt(
    lines: &[ScanLineRef<'_>],
    mount: &Isometry3<f64>,
    motor: &AngleTrack,
    odometry: &[PlanarPose],
    wheels: Option<WheelGeometry>,
) -> (crate::attitude::AttitudeTrack, bool) {
    let pairs = crate::attitude::cut_pairs(lines.iter().copied(), mount, motor, odometry);
    let trunk = crate::attitude::tilt_from_pairs(&pairs).with_headings(odometry);
    match wheels {
        Some(w) if crate::ground_attitude::worth_refining(&trunk) => {
            let levelled = crate::attitude::level_odometry(odometry, &trunk);
            let refined = crate::ground_attitude::refine(
                lines.iter().copied(),
                mount,
                motor,
                &levelled,
                &pairs,
                &trunk,
                w,
            );
            (refined, true)
        }
        _ => (trunk, false),
    }
}

/// Understeer gains (s²/m²) below this are not worth a second pass of the front end: 0.1 % of a
/// turn at 1 m/s.
pub const MIN_UNDERSTEER_FOR_SECOND_PASS: f64 = 0.001;

/// Maps the bag at `path`.
pub fn map_bag(path: &Path, opts: &MapOptions) -> Result<MapOutput, MapError> {
    let bag = BagReader::open(path).map_err(StreamError::from)?;
    map_reader(&bag, opts)
}

/// Maps an open bag.
pub fn map_reader(bag: &BagReader, opts: &MapOptions) -> Result<MapOutput, MapError> {
    let label_path = bag.path().display().to_string();
    let t = &opts.topics;
    // One pass over the bag for the three streams read below.
    bag.preload(&[&t.joints, &t.motor, &t.scan])
        .map_err(StreamError::from)?;
    let samples = encoder_samples(bag, &t.joints, &t.wheel_joint, &t.steer_joint)?;
    if samples.len() < 2 {
        return Err(MapError::Insufficient {
            path: label_path,
            what: format!(
                "{} encoder messages on {}: at least 2 are needed",
                samples.len(),
                t.joints
            ),
        });
    }
    let params = odometry_params(bag, &opts.vehicle)?;
    let odometry = encoder_odometry(&samples, params, (0.0, 0.0, 0.0)).map_err(|source| {
        MapError::Odometry {
            path: label_path.clone(),
            source,
        }
    })?;
    let (readings, mount_frame) = motor_stream(bag, &t.motor, &t.motor_joint)?;
    let motor = AngleTrack::new(readings);
    let mount = lidar_mount(bag, &t.tf_static, &t.base_frame, mount_frame.as_deref())?;
    let scans = bag
        .messages::<LaserScan>(&t.scan)
        .map_err(StreamError::from)?;
    let mut warnings = Vec::new();
    let mut prev = 0u64;
    let mut backwards = 0usize;
    let mut gaps: Vec<(u64, u64)> = Vec::new();
    let mut first_scan: Option<u64> = None;
    let lines: Vec<ScanLineRef<'_>> = scans
        .iter()
        .filter_map(|(log, s)| {
            let stamp = s.header.stamp.to_stamp().unwrap_or(*log);
            if stamp.0 < prev {
                backwards += 1;
                return None;
            }
            first_scan.get_or_insert(stamp.0);
            if prev > 0 && stamp.0 - prev > SCAN_GAP_NS {
                gaps.push((prev, stamp.0));
            }
            prev = stamp.0;

            Some(crate::streams::scan_line(s, stamp))
        })
        .collect();
    // The graph method levels the odometry and the returns with the tilt seen on the trunks;
    // the paper's method is planar.
    let graph = opts.method == Method::Graph;
    let wheels = if opts.ground_attitude {
        crate::streams::wheel_track(bag, opts.vehicle.track_m)?.map(|track| WheelGeometry {
            wheelbase: params.wheelbase,
            track,
        })
    } else {
        None
    };
    // The front end on encoder odometry `encoder`: the tilt, the levelled odometry and the
    // detections. Trunks feed the graph method only.
    let front_end = |encoder: &[PlanarPose]| {
        let (tilt, refined) = if graph {
            vehicle_tilt(&lines, &mount, &motor, encoder, wheels)
        } else {
            (crate::attitude::AttitudeTrack::default(), false)
        };
        let odometry = if tilt.is_empty() {
            encoder.to_vec()
        } else {
            crate::attitude::level_odometry(encoder, &tilt)
        };
        let det = detect(
            lines.iter().copied(),
            &mount,
            &motor,
            &odometry,
            &tilt,
            graph,
        );
        (tilt, refined, odometry, det)
    };
    let encoder = odometry;
    let (mut tilt, refined, mut odometry, mut det) = front_end(&encoder);
    if backwards > 0 {
        warnings.push(format!(
            "{backwards} scan lines on {} went back in time and were skipped",
            t.scan
        ));
    }
    if let Some(&(a, b)) = gaps.iter().max_by_key(|(a, b)| b - a) {
        let t0 = first_scan.unwrap_or(a);
        warnings.push(format!(
            "{} gaps in the scans on {} (longest {:.1} s, from {:.1} s into the bag): landmarks passed then are not seen",
            gaps.len(),
            t.scan,
            (b - a) as f64 * 1e-9,
            a.saturating_sub(t0) as f64 * 1e-9
        ));
    }
    let turned = odometry.last().map_or(0.0, |p| p.theta) - odometry[0].theta;
    let laps = ((turned.abs() / std::f64::consts::TAU).round() as usize).max(1);
    let mut method_warnings = Vec::new();
    let mut result = map_detections(&det, &odometry, &tilt, opts, laps, &mut method_warnings);
    // Where the ground refines the tilt, the front end placed its returns with the encoder's
    // headings through the turns: with the understeer the graph found, run it and the graph
    // once more (crate::graph_method, "Understeer").
    let understeer = result
        .calibration
        .iter()
        .find(|(k, _)| *k == "understeer_gain")
        .map_or(0.0, |&(_, c)| c);
    let mut applied = 0.0;
    if refined && understeer >= MIN_UNDERSTEER_FOR_SECOND_PASS {
        applied = understeer;
        (tilt, _, odometry, det) = front_end(&crate::odometry::with_understeer(&encoder, applied));
        method_warnings.clear();
        result = map_detections(&det, &odometry, &tilt, opts, laps, &mut method_warnings);
    }
    let MethodResult {
        landmarks: mut merged,
        loop_gap_m,
        mut calibration,
        trunks,
    } = result;
    for (k, c) in calibration.iter_mut() {
        if *k == "understeer_gain" {
            *c = applied;
        }
    }
    if !det.rejected_shape.is_empty() {
        warnings.push(format!(
            "{} bright objects rejected by shape (not a taped post): at {}",
            det.rejected_shape.len(),
            fmt_points(&det.rejected_shape)
        ));
    }
    warnings.append(&mut method_warnings);
    drop_single_visits(&mut merged, &odometry, laps, &mut warnings);
    if merged.is_empty() {
        warnings.push("no landmarks: the map is empty".into());
    }
    let mut map = build_map(
        &mut merged,
        &trunks,
        opts,
        &bag.path().display().to_string(),
        &mut warnings,
    );
    for (key, value) in calibration {
        map.provenance.parameters.insert(key.into(), value.into());
    }
    let raw_passes = det.passes.iter().map(|p| p.mean()).collect();
    Ok(MapOutput {
        map,
        odometry,
        raw_passes,
        scan_lines: det.lines,
        bright_points: det.bright_points,
        trunk_tracks: det.trunks.len(),
        laps,
        loop_gap_m,
        tilt,
    })
}

fn fmt_points(p: &[Vec2]) -> String {
    p.iter()
        .take(5)
        .map(|q| format!("({:.1}, {:.1})", q.x, q.y))
        .collect::<Vec<_>>()
        .join(", ")
}

/// What a mapping method makes of the detections.
#[derive(Debug, Clone, Default)]
pub struct MethodResult {
    /// Landmarks, odometry frame.
    pub landmarks: Vec<Merged>,
    /// The first loop's gap when a loop was closed (m; the paper method only).
    pub loop_gap_m: Option<f64>,
    /// The calibration the method estimated, for the map's provenance (the graph method's
    /// distance scale, slip gains and understeer).
    pub calibration: Vec<(&'static str, f64)>,
    /// Trunk landmarks, odometry frame (the graph method only).
    pub trunks: Vec<Vec2>,
}

impl MethodResult {
    /// Landmarks with nothing else.
    fn landmarks(landmarks: Vec<Merged>) -> Self {
        Self {
            landmarks,
            ..Self::default()
        }
    }
}

/// Applies the method's correction to the detections.
/// `tilt` is the vehicle's estimated tilt (empty for the planar paper method).
pub fn map_detections(
    det: &Detections,
    odometry: &[PlanarPose],
    tilt: &crate::attitude::AttitudeTrack,
    opts: &MapOptions,
    laps: usize,
    warnings: &mut Vec<String>,
) -> MethodResult {
    let mut passes = det.passes.clone();
    match opts.method {
        Method::Graph => match map_graph(
            det,
            odometry,
            tilt,
            opts.corner_landmarks,
            opts.straight_rows,
        ) {
            Ok(g) => {
                if let Some(worst) = g.ragged_row_ends.iter().copied().reduce(f64::max) {
                    warnings.push(format!("graph: {} row-end posts stand more than {HEADLAND_LINE_GATE_M} m off the line of their side's other row ends (ragged row ends, up to {worst:.2} m) and are not held to it", g.ragged_row_ends.len()));
                }
                if let Some(worst) = g.curved_rows.iter().copied().map(f64::abs).reduce(f64::max) {
                    warnings.push(format!("graph: curved rows: of the {} rows seen in their middle, one or more bow more than {ROW_BOW_GATE_M} m (up to {worst:.2} m), so no row is held straight", g.curved_rows.len()));
                }
                if g.unregistered_visits > 0 {
                    warnings.push(format!("graph: {} headland visits could not be registered to the landmarks of earlier laps (no loop closure there); their posts may be mapped twice and dropped as seen once", g.unregistered_visits));
                }
                let calibration = vec![
                    ("distance_scale", g.distance_scale),
                    ("side_slip_gain", g.side_slip_gain),
                    ("grade_slip_gain", g.grade_slip_gain),
                    ("understeer_gain", g.understeer_gain),
                ];
                MethodResult {
                    landmarks: g.landmarks,
                    loop_gap_m: None,
                    calibration,
                    trunks: g.trunks,
                }
            }
            Err(SlamError::NoLandmarks { .. }) => MethodResult::default(),
            Err(e) => {
                warnings.push(format!(
                    "graph SLAM failed ({e}); map built from uncorrected odometry"
                ));
                MethodResult::landmarks(merge(&passes, |s| s.position(0.0, 0.0, 0.0)))
            }
        },
        Method::Paper => {
            match close_loops_consistently(&passes, odometry, laps, visit_gap_m(odometry, laps)) {
                Ok(lc) => {
                    if lc.closures.len() < laps {
                        warnings.push(format!("loop closure: {} of {laps} laps closed on the first landmark; the correction is held constant after the last", lc.closures.len()));
                    }
                    let mut m = merge(&passes, |s| lc.corrected(s));
                    if opts.corner_landmarks {
                        // A bright object seen on one visit is no corner landmark: drop such
                        // before the corners are taken (at the side's ends, it would be taken).
                        drop_single_visits(&mut m, odometry, laps, warnings);
                        apply_corner_constraints(&mut m, warnings);
                    }
                    MethodResult {
                        loop_gap_m: lc.closures.first().map(|c| c.gap_m),
                        ..MethodResult::landmarks(m)
                    }
                }
                Err(e) => {
                    // No loop: laps counted in distance from the first landmark.
                    let lap_len = odometry.last().map_or(0.0, |p| p.distance) / laps.max(1) as f64;
                    let s0 = passes.first().map_or(0.0, pass_distance);
                    let bounds: Vec<f64> = (1..laps).map(|k| s0 + k as f64 * lap_len).collect();
                    assign_laps(&mut passes, &bounds);
                    if opts.corner_landmarks && e != PaperError::NoLandmarks {
                        // Loop closure alone cannot bridge the drift (the paper's steep block): map
                        // from the first lap's odometry only, one side at a time between the corner
                        // landmarks.
                        warnings.push(format!(
                            "{e}; corner-landmark constraints applied to the first lap's odometry"
                        ));
                        let first_lap: Vec<_> =
                            passes.iter().filter(|p| p.lap == 0).cloned().collect();
                        let mut m = merge(&first_lap, |s| s.position(0.0, 0.0, 0.0));
                        apply_corner_constraints(&mut m, warnings);
                        // Only one lap was used: consistency across laps cannot be checked.
                        for l in &mut m {
                            l.pass_distances = (0..laps).map(|k| k as f64 * lap_len).collect();
                        }
                        MethodResult::landmarks(m)
                    } else {
                        if e != PaperError::NoLandmarks {
                            warnings.push(format!("{e}; map built from uncorrected odometry"));
                        }
                        MethodResult::landmarks(merge(&passes, |s| s.position(0.0, 0.0, 0.0)))
                    }
                }
            }
        }
    }
}

/// Driving between two sightings of a post beyond which they are separate visits (m):
/// [`VISIT_GAP_FRACTION`] of one lap's distance.
fn visit_gap_m(odometry: &[PlanarPose], laps: usize) -> f64 {
    VISIT_GAP_FRACTION * odometry.last().map_or(0.0, |p| p.distance) / laps.max(1) as f64
}

/// The consistency rule across laps: on a drive of two laps or more, a landmark seen in only
/// one visit (visits [`VISIT_GAP_FRACTION`] of a lap apart) is dropped, with a warning.
fn drop_single_visits(
    merged: &mut Vec<Merged>,
    odometry: &[PlanarPose],
    laps: usize,
    warnings: &mut Vec<String>,
) {
    if laps < 2 {
        return;
    }
    let before = merged.len();
    let min_gap = visit_gap_m(odometry, laps);
    merged.retain(|m| m.visits(min_gap) >= 2);
    if merged.len() < before {
        warnings.push(format!(
            "{} landmarks seen in only one visit were dropped as inconsistent",
            before - merged.len()
        ));
    }
}

/// The paper's four-corner method on loop-closed landmarks: each side straightened between its
/// extra landmarks, then the end side placed parallel to the start side, and both given the
/// same span between the outer rows.
fn apply_corner_constraints(m: &mut [Merged], warnings: &mut Vec<String>) {
    let pts: Vec<Vec2> = m.iter().map(|l| l.position).collect();
    let Some(s) = structure(&pts, Vec2::zeros(), true) else {
        warnings.push("corner landmarks: the landmarks do not form two headland sides; constraints not applied".into());
        return;
    };
    if s.start.len() < 4 || s.end.len() < 4 {
        warnings.push(
            "corner landmarks: a side has fewer than 4 landmarks; constraints not applied".into(),
        );
        return;
    }
    // Each side is straightened between its own two corner landmarks; a side that lacks one
    // (seen on one lap only and dropped) keeps its loop-closed shape.
    let side = |ids: &[usize], name: &str, warnings: &mut Vec<String>| -> Vec<Vec2> {
        let p: Vec<Vec2> = ids.iter().map(|&i| pts[i]).collect();
        let both = ids
            .first()
            .zip(ids.last())
            .is_some_and(|(f, l)| s.corners.contains(f) && s.corners.contains(l));
        if both {
            straighten_side(&p)
        } else {
            warnings.push(format!("corner landmarks: the {name} side lacks a corner landmark; that side is not straightened"));
            p
        }
    };
    let start = side(&s.start, "start", warnings);
    let end = side(&s.end, "end", warnings);
    let end = place_sides(&start, &end);
    let (start, end) = match outer_row_ends(&s) {
        Some((a, b)) if a.0 != a.1 => {
            let direction = start[a.1] - start[a.0];
            equalise_spans(&start, &end, direction, a, b)
        }
        _ => {
            warnings.push("corner landmarks: the outer rows are not both paired; the sides' spans are not made equal".into());
            (start, end)
        }
    };
    for (ids, new) in [(&s.start, start), (&s.end, end)] {
        for (&i, p) in ids.iter().zip(new) {
            m[i].position = p;
        }
    }
}

/// Positions, within each side's list, of the row ends of the first and last mapped rows:
/// `((start side's first, its last), (end side's first, its last))`.
fn outer_row_ends(s: &crate::landmark_map::Structure) -> Option<((usize, usize), (usize, usize))> {
    let at = |side: &[usize], i: usize| side.iter().position(|&j| j == i);
    let &(first_s, first_e) = s.rows.first()?;
    let &(last_s, last_e) = s.rows.last()?;
    Some((
        (at(&s.start, first_s)?, at(&s.start, last_s)?),
        (at(&s.end, first_e)?, at(&s.end, last_e)?),
    ))
}

/// Builds the map file content: structure, block frame, rows, landmarks and trunks in the block
/// frame.
fn build_map(
    merged: &mut [Merged],
    trunks: &[Vec2],
    opts: &MapOptions,
    bag: &str,
    warnings: &mut Vec<String>,
) -> BlockMap {
    let pts: Vec<Vec2> = merged.iter().map(|l| l.position).collect();
    let st = structure(&pts, Vec2::zeros(), opts.corner_landmarks);
    let (origin, heading, origin_id) = match &st {
        Some(s) => {
            label(merged, s, opts.corner_landmarks);
            let dir = s.rows.iter().fold(Vec2::zeros(), |a, &(p, q)| {
                a + (pts[q] - pts[p]).normalize()
            });
            let dir = if dir.norm() > 1e-9 { dir } else { s.along };
            (pts[s.origin], dir.y.atan2(dir.x), Some(s.origin))
        }
        None => {
            if !merged.is_empty() {
                warnings.push("landmarks do not form two headland sides: no rows; block frame = odometry frame".into());
            }
            (Vec2::zeros(), 0.0, None)
        }
    };
    let to_block = nalgebra::Isometry2::new(origin, heading).inverse();
    let rot = nalgebra::Rotation2::new(-heading);
    let mut parameters = serde_json::Map::new();
    parameters.insert("corner_landmarks".into(), opts.corner_landmarks.into());
    parameters.insert(
        "retro_intensity_min".into(),
        (orchard_perception::landmarks::RETRO_INTENSITY_MIN as f64).into(),
    );
    match opts.method {
        Method::Paper => {
            parameters.insert(
                "merge_gate_m".into(),
                crate::landmark_map::MERGE_GATE_M.into(),
            );
        }
        Method::Graph => {
            let c = crate::graph_method::config();
            parameters.insert("association_gate_chi2".into(), c.association_gate.into());
            parameters.insert("new_landmark_gate_chi2".into(), c.new_landmark_gate.into());
            parameters.insert("reoptimize_every".into(), c.reoptimize_every.into());
            parameters.insert("min_sightings".into(), c.min_sightings.into());
            parameters.insert("straight_rows".into(), opts.straight_rows.into());
            if opts.straight_rows {
                parameters.insert(
                    "row_line_sigma_m".into(),
                    crate::graph_method::ROW_LINE_SIGMA_M.into(),
                );
                parameters.insert(
                    "headland_line_sigma_m".into(),
                    crate::graph_method::HEADLAND_LINE_SIGMA_M.into(),
                );
                parameters.insert("headland_line_gate_m".into(), HEADLAND_LINE_GATE_M.into());
                parameters.insert("row_bow_gate_m".into(), ROW_BOW_GATE_M.into());
            }
        }
    }
    let provenance = Provenance {
        bag: bag.into(),
        method: opts.method.name().into(),
        software: format!("orchard {}", env!("CARGO_PKG_VERSION")),
        parameters,
    };
    let mut map = BlockMap::new(
        BlockFrame {
            origin_odom_m: [origin.x, origin.y],
            heading_odom_rad: heading,
            origin_landmark: origin_id,
        },
        provenance,
    );
    for (id, l) in merged.iter().enumerate() {
        let p = to_block * nalgebra::Point2::from(l.position);
        let c = nalgebra::Matrix2::new(
            l.covariance[0],
            l.covariance[1],
            l.covariance[1],
            l.covariance[2],
        );
        let cb = rot.matrix() * c * rot.matrix().transpose();
        let cov = [cb[(0, 0)], cb[(0, 1)], cb[(1, 1)]];
        map.landmarks.push(MapLandmark {
            id,
            position_m: [p.x, p.y],
            position_odom_m: [l.position.x, l.position.y],
            covariance_m2: cov,
            sigma: ellipse_of(cov),
            role: l.role,
            side: l.side,
            row: l.row,
            sightings: l.sightings,
            passes: l.passes,
        });
    }
    if let Some(s) = &st {
        for (index, &(p, q)) in s.rows.iter().enumerate() {
            let (a, b) = (map.landmarks[p].position_m, map.landmarks[q].position_m);
            let d = Vec2::new(b[0] - a[0], b[1] - a[1]);
            map.rows.push(MapRow {
                index,
                start_landmark: p,
                end_landmark: q,
                direction_rad: d.y.atan2(d.x),
                length_m: d.norm(),
                bow_m: 0.0,
            });
        }
    }
    let in_block: Vec<Vec2> = trunks_off_posts(merge_trunks(trunks), &pts)
        .into_iter()
        .map(|t| (to_block * nalgebra::Point2::from(t)).coords)
        .collect();
    let rows = row_curves(&map, &in_block);
    for r in &rows {
        if let Some(row) = map.rows.iter_mut().find(|m| m.index == r.index) {
            row.bow_m = r.bow;
        }
    }
    for p in in_block {
        map.trunks.push(MapTrunk {
            position_m: [p.x, p.y],
            row: row_of_trunk(&rows, p),
        });
    }
    map.warnings = std::mem::take(warnings);
    map
}

/// Trunk landmarks nearer than this to each other are one tree (m): a quarter of the usual
/// 1.2 m tree spacing. The graph keeps a tree seen on two passes that were not associated (the
/// two laps, or the two sides of a row) as two landmarks a few centimetres apart; the map holds
/// it once, at their mean.
pub const TRUNK_MERGE_RADIUS_M: f64 = 0.3;

/// The trunks with those within [`TRUNK_MERGE_RADIUS_M`] of a kept one's running mean merged
/// into it.
fn merge_trunks(trunks: &[Vec2]) -> Vec<Vec2> {
    let mut groups: Vec<(Vec2, usize)> = Vec::new();
    for t in trunks {
        match groups
            .iter_mut()
            .find(|(sum, n)| (sum / *n as f64 - t).norm() < TRUNK_MERGE_RADIUS_M)
        {
            Some((sum, n)) => {
                *sum += t;
                *n += 1;
            }
            None => groups.push((*t, 1)),
        }
    }
    groups.into_iter().map(|(sum, n)| sum / n as f64).collect()
}

/// A trunk nearer than this to a mapped end-of-row post is that post (m). The trunk detector
/// takes any upright cylinder, and a row-end post is one; a map holding it as a trunk too would
/// let the localizer use one sighting twice. Posts stand a metre or so before a row's first tree
/// (the `post_offset_m` of the world files), so a real tree is never this close.
pub const TRUNK_POST_CLEARANCE_M: f64 = 0.3;

/// The trunks farther than [`TRUNK_POST_CLEARANCE_M`] from every post in `posts` (same frame).
fn trunks_off_posts(trunks: Vec<Vec2>, posts: &[Vec2]) -> Vec<Vec2> {
    trunks
        .into_iter()
        .filter(|t| {
            posts
                .iter()
                .all(|p| (p - t).norm() >= TRUNK_POST_CLEARANCE_M)
        })
        .collect()
}

/// A row of the map as the trunks are given rows by: its index, its end posts and its bow.
#[derive(Debug, Clone, Copy, PartialEq)]
struct RowCurve {
    index: usize,
    start: Vec2,
    end: Vec2,
    /// How far it bows at its middle (m, to the left of start → end), on the parabola of
    /// [`crate::graph_method::row_bow`].
    bow: f64,
}

/// The rows of `map` (those with both end posts), each with its bow as the `trunks` show it.
/// As in the graph method's solve ([`crate::graph_method::ROW_BOW_GATE_M`]), a block is curved
/// once one row seen in its middle bows past the gate; then every row seen there keeps the
/// bow it shows, and the others are 0. A row whose middle the drive did not see (the inner
/// rows of a drive round the block) takes the bow of the nearest rows seen, interpolated by
/// row index between the nearest on either side: the rows of a block are planted parallel
/// (the first paper's assumption too), so a neighbour's bow is the best guess, and 0 would
/// steer the navigation along a straight line through a curved lane.
fn row_curves(map: &BlockMap, trunks: &[Vec2]) -> Vec<RowCurve> {
    let mut rows: Vec<RowCurve> = map
        .rows
        .iter()
        .filter_map(|r| {
            let a = map.landmark(r.start_landmark)?.position_m;
            let b = map.landmark(r.end_landmark)?.position_m;
            Some(RowCurve {
                index: r.index,
                start: Vec2::new(a[0], a[1]),
                end: Vec2::new(b[0], b[1]),
                bow: 0.0,
            })
        })
        .collect();
    let points: Vec<Vec2> = rows.iter().flat_map(|r| [r.start, r.end]).collect();
    let pairs: Vec<(usize, usize)> = (0..rows.len()).map(|i| (2 * i, 2 * i + 1)).collect();
    let members = crate::graph_method::members_by_row(&points, &pairs, trunks);
    // (index, bow) of the rows judged: seen in their middle.
    let mut judged: Vec<(usize, f64)> = Vec::new();
    for (r, m) in rows.iter_mut().zip(&members) {
        if let Some(bow) = crate::graph_method::row_bow(r.start, r.end, m) {
            judged.push((r.index, bow));
        }
    }
    // As in the solve: once one row bows past the gate, every row keeps the bow it shows.
    let curved_block = crate::graph_method::is_curved_block(judged.iter().map(|&(_, b)| b));
    for (i, b) in judged.iter_mut() {
        if !curved_block {
            *b = 0.0;
        }
        if let Some(r) = rows.iter_mut().find(|r| r.index == *i) {
            r.bow = *b;
        }
    }
    if curved_block {
        let curved = &judged;
        for r in rows.iter_mut() {
            if judged.iter().any(|&(i, _)| i == r.index) {
                continue;
            }
            let below = curved
                .iter()
                .filter(|&&(i, _)| i < r.index)
                .max_by_key(|&&(i, _)| i);
            let above = curved
                .iter()
                .filter(|&&(i, _)| i > r.index)
                .min_by_key(|&&(i, _)| i);
            r.bow = match (below, above) {
                (Some(&(i0, b0)), Some(&(i1, b1))) => {
                    b0 + (b1 - b0) * (r.index - i0) as f64 / (i1 - i0) as f64
                }
                (Some(&(_, b)), None) | (None, Some(&(_, b))) => b,
                (None, None) => 0.0,
            };
        }
    }
    rows
}

/// The row a trunk at `p` (block frame) stands in: the row whose line between its end posts
/// (extended by [`crate::graph_method::ROW_LINE_END_MARGIN_M`]), bowed by its bow, passes
/// within [`crate::graph_method::ROW_LINE_GATE_M`] of it, the nearest if several do.
fn row_of_trunk(rows: &[RowCurve], p: Vec2) -> Option<usize> {
    rows.iter()
        .filter_map(|r| {
            let len = (r.end - r.start).norm();
            if len < 1e-9 {
                return None;
            }
            let u = (r.end - r.start) / len;
            let d = p - r.start;
            let along = u.dot(&d);
            let t = 2.0 * along / len - 1.0;
            let across = (u.x * d.y - u.y * d.x - r.bow * (1.0 - t * t)).abs();
            let margin = crate::graph_method::ROW_LINE_END_MARGIN_M;
            (across <= crate::graph_method::ROW_LINE_GATE_M
                && along >= -margin
                && along <= len + margin)
                .then_some((r.index, across))
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use orchard_io::map::LandmarkRole;

    /// A landmark at `p` seen on the visits at the distances `seen` (m).
    fn landmark(p: Vec2, seen: &[f64]) -> Merged {
        Merged {
            position: p,
            covariance: [0.01, 0.0, 0.01],
            sightings: 4 * seen.len(),
            pass_distances: seen.to_vec(),
            passes: seen.len(),
            role: LandmarkRole::Unknown,
            side: None,
            row: None,
        }
    }

    #[test]
    fn a_bright_object_seen_on_one_lap_is_not_taken_for_a_corner() {
        // Four 100 m rows 5 m apart, the extra corner landmarks 4.5 m beyond the outer rows;
        // the start side bent by heading drift (x = 0.002·y²), both sides seen on both laps
        // of an 800 m drive, and a reflector 4.5 m beyond the start side's far corner seen on
        // the first lap only.
        let ys = [-4.5, 0.0, 5.0, 10.0, 15.0, 19.5];
        let mut m: Vec<Merged> = ys
            .iter()
            .map(|&y| landmark(Vec2::new(0.002 * y * y, y), &[20.0, 420.0]))
            .chain(
                ys.iter()
                    .map(|&y| landmark(Vec2::new(100.0, y), &[150.0, 550.0])),
            )
            .collect();
        let reflector = landmark(Vec2::new(0.002 * 24.0 * 24.0, 24.0), &[25.0]);
        let odometry = [PlanarPose {
            stamp: orchard_core::Stamp(0),
            x: 0.0,
            y: 0.0,
            theta: 0.0,
            distance: 800.0,
        }];
        let parallel = |m: &[Merged]| {
            let (first, last) = (m[1].position - m[0].position, m[5].position - m[4].position);
            (first.perp(&last) / (first.norm() * last.norm())).abs() < 1e-9
        };
        // Taken with the reflector, the side is straightened to the wrong corner.
        let mut with_reflector = m.clone();
        with_reflector.push(reflector.clone());
        apply_corner_constraints(&mut with_reflector, &mut Vec::new());
        assert!(!parallel(&with_reflector));
        // The paper branch drops it first: the side's corner segments come out parallel.
        m.push(reflector);
        let mut warnings = Vec::new();
        drop_single_visits(&mut m, &odometry, 2, &mut warnings);
        apply_corner_constraints(&mut m, &mut warnings);
        assert_eq!(m.len(), 12, "{warnings:?}");
        assert!(parallel(&m), "{warnings:?}");
        assert_eq!(
            warnings,
            ["1 landmarks seen in only one visit were dropped as inconsistent"]
        );
    }

    #[test]
    fn a_tree_mapped_twice_is_one_trunk_and_its_neighbours_stay_apart() {
        let trunks = [
            Vec2::new(0.0, 0.0),
            Vec2::new(1.2, 0.0),
            Vec2::new(0.04, 0.02),
            Vec2::new(2.4, 0.1),
            Vec2::new(1.25, -0.02),
        ];
        let merged = merge_trunks(&trunks);
        assert_eq!(merged.len(), 3, "{merged:?}");
        assert!((merged[0] - Vec2::new(0.02, 0.01)).norm() < 1e-12);
        assert!((merged[1] - Vec2::new(1.225, -0.01)).norm() < 1e-12);
    }

    #[test]
    fn a_trunk_on_a_post_is_dropped_and_the_first_tree_kept() {
        let posts = [Vec2::new(-1.0, 0.0), Vec2::new(101.0, 0.0)];
        let trunks = vec![
            Vec2::new(-0.97, 0.04),
            Vec2::new(0.0, 0.02),
            Vec2::new(1.2, 0.0),
            Vec2::new(100.6, -0.1),
            Vec2::new(101.1, 0.0),
        ];
        let kept = trunks_off_posts(trunks, &posts);
        assert_eq!(
            kept,
            vec![
                Vec2::new(0.0, 0.02),
                Vec2::new(1.2, 0.0),
                Vec2::new(100.6, -0.1)
            ]
        );
    }

    #[test]
    fn a_trunk_is_given_the_row_whose_line_it_stands_on() {
        let map = BlockMap::straight_rows(&[0.0, 5.0], 0.0, 100.0, 0.0);
        let rows = row_curves(&map, &[]);
        assert!(rows.iter().all(|r| r.bow == 0.0));
        assert_eq!(row_of_trunk(&rows, Vec2::new(50.0, 0.3)), Some(0));
        assert_eq!(row_of_trunk(&rows, Vec2::new(1.0, 4.8)), Some(1));
        assert_eq!(
            row_of_trunk(&rows, Vec2::new(50.0, 2.5)),
            None,
            "between the rows"
        );
        assert_eq!(
            row_of_trunk(&rows, Vec2::new(-5.0, 0.0)),
            None,
            "beyond the row end"
        );
    }

    #[test]
    fn the_trunks_of_a_curved_row_are_given_its_row() {
        // Row 0 bows 0.8 m towards row 1 at its middle; its trunks are found where they stand.
        let map = BlockMap::straight_rows(&[0.0, 5.0], 0.0, 100.0, 0.0);
        let bowed = |x: f64| {
            let t = 2.0 * x / 100.0 - 1.0;
            Vec2::new(x, 0.8 * (1.0 - t * t))
        };
        let mut trunks: Vec<Vec2> = (1..83).map(|k| bowed(1.2 * k as f64)).collect();
        trunks.extend((1..83).map(|k| Vec2::new(1.2 * k as f64, 5.0)));
        let rows = row_curves(&map, &trunks);
        assert!(
            (rows[0].bow - 0.8).abs() < 1e-6 && rows[1].bow == 0.0,
            "{rows:?}"
        );
        assert_eq!(row_of_trunk(&rows, bowed(50.0)), Some(0));
        assert_eq!(
            row_of_trunk(&rows, Vec2::new(50.0, 0.0)),
            None,
            "on the chord"
        );
        let straight = row_curves(&map, &[]);
        assert_eq!(
            row_of_trunk(&straight, bowed(50.0)),
            None,
            "0.8 m off the chord"
        );
    }

    #[test]
    fn rows_not_seen_in_their_middle_take_the_bow_of_the_nearest_curved_rows() {
        // Six rows. Rows 0 and 5 bow 0.8 and 0.6 m and their trunks were seen; rows 1-4, inner
        // rows the drive round the block did not see, get 0.8 to 0.6 m by row index. A row
        // seen bowing under the gate in a curved block keeps its bow and is a source too.
        let map = BlockMap::straight_rows(&[0.0, 5.0, 10.0, 15.0, 20.0, 25.0], 0.0, 100.0, 0.0);
        let bowed = |y0: f64, bow: f64, x: f64| {
            let t = 2.0 * x / 100.0 - 1.0;
            Vec2::new(x, y0 + bow * (1.0 - t * t))
        };
        let row = |y0: f64, bow: f64| (1..83).map(move |k| bowed(y0, bow, 1.2 * k as f64));
        let trunks: Vec<Vec2> = row(0.0, 0.8).chain(row(25.0, 0.6)).collect();
        let bows: Vec<f64> = row_curves(&map, &trunks).iter().map(|r| r.bow).collect();
        for (i, want) in [0.8, 0.76, 0.72, 0.68, 0.64, 0.6].iter().enumerate() {
            assert!((bows[i] - want).abs() < 1e-6, "{bows:?}");
        }
        let trunks: Vec<Vec2> = row(0.0, 0.8).chain(row(15.0, 0.1)).collect();
        let bows: Vec<f64> = row_curves(&map, &trunks).iter().map(|r| r.bow).collect();
        for (i, want) in [0.8, 0.8 - 0.7 / 3.0, 0.8 - 1.4 / 3.0, 0.1, 0.1, 0.1]
            .iter()
            .enumerate()
        {
            assert!((bows[i] - want).abs() < 1e-6, "{i}: {bows:?}");
        }
        // Without a curved row every row stays straight.
        let trunks: Vec<Vec2> = row(0.0, 0.1).collect();
        assert!(row_curves(&map, &trunks).iter().all(|r| r.bow == 0.0));
    }
}
