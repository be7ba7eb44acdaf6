//! The back end's driver: sighting validation, keyframes, incremental association with periodic
//! re-optimisation (or, when every sighting is labelled, optimisation in sliding windows that
//! start the final solve near its optimum, [`CHAIN_WINDOW_M`]), final optimisation,
//! re-association with duplicate merging, pruning, final optimisation and landmark marginals
//! (see the module documentation of [`super`]).

use super::association::{
    nearest, Decision, DriftModel, LandmarkState, WorldSighting, CANDIDATE_RADIUS_M, REVISIT_GAP_M,
};
use super::build::{self, landmark_id, Prepared};
use super::keyframes::{self, Track, TrackSample};
use super::noise::to_body;
use super::{
    KeyframeEstimate, Landmark, Sighting, SlamConfig, SlamError, SlamOutput, SlamReport,
    MIN_BODY_RANGE_M,
};
use crate::odometry::PlanarPose;
use nalgebra::{Matrix2, Vector2};
use orchard_core::{Iso2, Stamp};
use orchard_graph::{marginal_covariances, optimize, Graph, Params};
use std::collections::HashMap;
use std::time::Instant;

/// Iteration cap of the periodic re-optimisations (warm-started, so a few suffice).
pub const PERIODIC_MAX_ITERATIONS: usize = 10;
/// Iteration cap of the final optimisations.
pub const FINAL_MAX_ITERATIONS: usize = 100;
/// With every sighting labelled (no association to serve), the drive is optimised in windows
/// while keyframes are added: every this far driven (m), the keyframes of the last window and
/// [`WINDOW_OVERLAP_M`] before it, and the landmarks they see, are optimised as a subgraph with
/// everything older held fixed, and later keyframes start from the result. A single solve
/// from dead reckoning has to turn the whole drive's heading drift at once: on two laps of a
/// block a tenth of a radian swings poses 100 m on by metres, far outside the
/// linearisation's reach, and Levenberg-Marquardt
/// crawls there in damped steps (`flat` seed 1: 12 iterations and 26 factorisations, still
/// 2 units of χ² short of the optimum). Started from the windowed estimate the final solve
/// only evens out the joins between windows: 2 iterations there.
pub const CHAIN_WINDOW_M: f64 = 40.0;
/// Driving (m) before each window that its solve moves too, so that a window's first keyframes
/// are not held by the fixed past alone.
pub const WINDOW_OVERLAP_M: f64 = 20.0;
/// The window solves stop at this relative cost decrease or after [`WINDOW_MAX_ITERATIONS`]:
/// they only start the final solve (on `flat` seed 1 a cap of 3 and 10 give the same map).
pub const WINDOW_RELATIVE_TOLERANCE: f64 = 1e-3;
/// Iteration cap of a window solve.
pub const WINDOW_MAX_ITERATIONS: usize = 3;

/// Runs graph SLAM on a dense odometry track and landmark sightings.
///
/// Sightings outside the odometry time span are skipped and non-finite ones rejected (both
/// counted in the report); errors for an empty or invalid track, a bad configuration, no
/// landmark surviving, or an optimiser failure.
pub fn run(
    odometry: &[PlanarPose],
    sightings: &[Sighting],
    config: &SlamConfig,
) -> Result<SlamOutput, SlamError> {
    let t0 = Instant::now();
    check_config(config)?;
    let track = Track::new(odometry)?;
    let mut report = SlamReport::default();

    // Validate sightings, then keyframes at their stamps.
    let mut valid: Vec<(usize, Stamp)> = Vec::new();
    for (i, s) in sightings.iter().enumerate() {
        let finite = [s.range, s.bearing, s.sensor_x, s.sensor_y]
            .iter()
            .all(|v| v.is_finite());
        if !finite || s.range <= 0.0 {
            report.sightings_non_finite += 1;
        } else if !track.covers(s.stamp) {
            report.sightings_outside_span += 1;
        } else {
            valid.push((i, s.stamp));
        }
    }
    let mut stamps: Vec<Stamp> = valid.iter().map(|v| v.1).collect();
    stamps.sort_unstable();
    stamps.dedup();
    let kfs = keyframes::select(
        &track,
        &stamps,
        config.keyframe_distance,
        config.keyframe_angle,
    );
    let mut prepared: Vec<Prepared> = Vec::with_capacity(valid.len());
    for (i, stamp) in valid {
        let s = &sightings[i];
        let k = kfs.partition_point(|kf| kf.stamp < stamp);
        let on_keyframe = kfs.get(k).is_some_and(|kf| kf.stamp == stamp);
        let offset = Vector2::new(s.sensor_x, s.sensor_y);
        match (
            on_keyframe,
            to_body(
                s.range,
                s.bearing,
                offset,
                &config.sighting_noise,
                MIN_BODY_RANGE_M,
            ),
        ) {
            (true, Some(body)) => prepared.push(Prepared {
                input: i,
                keyframe: k,
                body,
                label: s.landmark,
            }),
            _ => report.sightings_rejected += 1,
        }
    }
    prepared.sort_by_key(|p| p.keyframe);

    let mut state = Incremental::new(&kfs, config);
    // Periodic re-optimisation only serves the association of unlabelled sightings; with every
    // sighting labelled the drive is optimised in windows instead.
    state.periodic = prepared.iter().any(|p| p.label.is_none());
    state.window_m = config.window_m.filter(|_| !state.periodic);
    for k in 0..kfs.len() {
        state.step(k, &prepared, &mut report)?;
    }
    // With every sighting labelled the association is given: no intermediate optimisation, no
    // merging of landmarks the caller says are distinct; the final graph below is the only one.
    let all_labelled = !state.periodic;
    if !all_labelled {
        state.optimize(FINAL_MAX_ITERATIONS, &mut report)?;
    }

    // Re-association against the optimised map, duplicate merging and pruning.
    let Incremental {
        poses,
        mut landmarks,
        seen_at,
        ..
    } = state;
    if !all_labelled {
        report.landmarks_merged =
            merge_duplicates(&mut landmarks, &seen_at, config.association_gate);
    }
    let assoc = reassociate(&poses, &landmarks, &prepared, config);
    let mut counts = vec![0usize; landmarks.len()];
    for (_, j) in &assoc {
        counts[*j] += 1;
    }
    let mut renumber = vec![None; landmarks.len()];
    let mut kept: Vec<usize> = Vec::new();
    for (j, &c) in counts.iter().enumerate() {
        if c >= config.min_sightings {
            renumber[j] = Some(kept.len());
            kept.push(j);
        } else if c > 0 {
            report.landmarks_dropped += 1;
        }
    }
    let assoc: Vec<(Prepared, usize)> = assoc
        .into_iter()
        .filter_map(|(s, j)| renumber[j].map(|n| (s, n)))
        .collect();
    report.sightings_rejected =
        sightings.len() - report.sightings_non_finite - report.sightings_outside_span - assoc.len();
    if kept.is_empty() {
        return Err(SlamError::NoLandmarks {
            sightings: sightings.len(),
            outside_span: report.sightings_outside_span,
            non_finite: report.sightings_non_finite,
            rejected: report.sightings_rejected,
            dropped: report.landmarks_dropped,
        });
    }
    let positions: Vec<Option<Vector2<f64>>> =
        kept.iter().map(|&j| Some(landmarks[j].position)).collect();
    let mut graph = build::build_full(
        &kfs,
        &poses,
        &positions,
        &assoc,
        &config.odometry_noise,
        |label| config.kernel_for(label),
    )?;
    // Line priors on the labelled landmarks that were kept.
    let by_label: HashMap<u64, usize> = kept
        .iter()
        .enumerate()
        .filter_map(|(n, &j)| landmarks[j].label.map(|l| (l, n)))
        .collect();
    for (i, line) in config.line_priors.iter().enumerate() {
        let members: Vec<(usize, Vector2<f64>)> = line
            .labels
            .iter()
            .filter_map(|l| by_label.get(l).map(|&n| (n, landmarks[kept[n]].position)))
            .collect();
        build::add_line(&mut graph, i, &members, line.sigma_m, config.kernel)?;
    }
    for (k, prior) in config.right_angle_priors.iter().enumerate() {
        let line = graph.index_of(build::LINE_ID_BASE + prior.line as u64);
        let end = |l: &u64| by_label.get(l).map(|&n| (n, landmarks[kept[n]].position));
        if let (Some(line), Some(from), Some(to)) = (line, end(&prior.from), end(&prior.to)) {
            build::add_right_angle(&mut graph, k, line, from, to, prior.sigma_rad)?;
        }
    }
    let r = optimize(
        &mut graph,
        &params(FINAL_MAX_ITERATIONS, config.relative_tolerance),
    )?;
    report.optimizations += 1;
    report.iterations += r.iterations;
    report.final_chi2 = r.final_chi2;

    // Marginals of the landmarks the configuration asks for (zero for the others).
    let wanted: Vec<usize> = (0..kept.len())
        .filter(
            |&n| match (&config.marginal_labels, landmarks[kept[n]].label) {
                (None, _) => true,
                (Some(r), Some(l)) => r.contains(&l),
                (Some(_), None) => false,
            },
        )
        .collect();
    let ids: Vec<u64> = wanted.iter().map(|&n| landmark_id(n)).collect();
    let wanted_covs = marginal_covariances(&graph, &ids)?;
    let mut covs = vec![nalgebra::DMatrix::<f64>::zeros(2, 2); kept.len()];
    for (n, c) in wanted.into_iter().zip(wanted_covs) {
        covs[n] = c;
    }
    let mut out_landmarks = Vec::with_capacity(kept.len());
    let mut used = vec![0usize; kept.len()];
    for (_, n) in &assoc {
        used[*n] += 1;
    }
    for (n, &j) in kept.iter().enumerate() {
        let c = covs
            .get(n)
            .map(|m| Matrix2::new(m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)]))
            .unwrap_or_else(Matrix2::zeros);
        out_landmarks.push(Landmark {
            id: n,
            position: build::point_of(&graph, n).unwrap_or(landmarks[j].position),
            covariance: c,
            sightings: used[n],
            label: landmarks[j].label,
        });
    }
    let keyframes_out = kfs
        .iter()
        .enumerate()
        .map(|(k, s)| KeyframeEstimate {
            stamp: s.stamp,
            pose: build::pose_of(&graph, k).unwrap_or(poses[k]),
            odometry: s.iso(),
        })
        .collect();
    let mut associations = vec![None; sightings.len()];
    for (s, n) in &assoc {
        associations[s.input] = Some(*n);
    }
    report.keyframes = kfs.len();
    report.landmarks = kept.len();
    report.sightings_used = assoc.len();
    report.seconds = t0.elapsed().as_secs_f64();
    Ok(SlamOutput {
        keyframes: keyframes_out,
        landmarks: out_landmarks,
        associations,
        report,
    })
}

fn check_config(c: &SlamConfig) -> Result<(), SlamError> {
    let bad = |m: &str| Err(SlamError::BadConfig(m.into()));
    if !c.odometry_noise.is_valid() {
        return bad("odometry noise rates must be finite and non-negative, floors positive");
    }
    if !c.sighting_noise.is_valid() {
        return bad("sighting noise σ must be finite and positive");
    }
    if !(c.keyframe_distance > 0.0 && c.keyframe_angle > 0.0) {
        return bad("keyframe spacing must be positive");
    }
    if !(c.association_gate > 0.0 && c.new_landmark_gate >= c.association_gate) {
        return bad(
            "gates must be positive and the new-landmark gate at least the association gate",
        );
    }
    if c.reoptimize_every == 0 {
        return bad("reoptimize_every must be at least 1");
    }
    if !(c.relative_tolerance.is_finite() && c.relative_tolerance >= 0.0) {
        return bad("relative_tolerance must be finite and non-negative");
    }
    if c.window_m.is_some_and(|w| !(w.is_finite() && w > 0.0)) {
        return bad("window_m must be finite and positive");
    }
    if c.line_priors
        .iter()
        .any(|l| !(l.sigma_m.is_finite() && l.sigma_m > 0.0))
    {
        return bad("line prior σ must be finite and positive");
    }
    if c.right_angle_priors
        .iter()
        .any(|r| !(r.sigma_rad.is_finite() && r.sigma_rad > 0.0))
    {
        return bad("right-angle prior σ must be finite and positive");
    }
    Ok(())
}

fn params(max_iterations: usize, relative_tol: f64) -> Params {
    Params {
        max_iterations,
        relative_tol,
        ..Params::default()
    }
}

/// State of the incremental pass.
struct Incremental<'a> {
    kfs: &'a [TrackSample],
    config: &'a SlamConfig,
    graph: Graph,
    poses: Vec<Iso2>,
    landmarks: Vec<LandmarkState>,
    labels: HashMap<u64, usize>,
    seen_at: Vec<Vec<usize>>,
    drift: DriftModel,
    cursor: usize,
    periodic: bool,
    /// Window length when the drive is optimised in windows ([`SlamConfig::window_m`], only
    /// with every sighting labelled; see [`CHAIN_WINDOW_M`]).
    window_m: Option<f64>,
    /// Distance driven at the last window optimisation.
    last_window_m: f64,
}

impl<'a> Incremental<'a> {
    fn new(kfs: &'a [TrackSample], config: &'a SlamConfig) -> Self {
        Self {
            kfs,
            config,
            graph: Graph::new(),
            poses: Vec::with_capacity(kfs.len()),
            landmarks: Vec::new(),
            labels: HashMap::new(),
            seen_at: Vec::new(),
            drift: DriftModel::default(),
            cursor: 0,
            periodic: true,
            window_m: None,
            last_window_m: 0.0,
        }
    }

    /// Adds keyframe `k` and associates its sightings; re-optimises when due.
    fn step(
        &mut self,
        k: usize,
        prepared: &[Prepared],
        report: &mut SlamReport,
    ) -> Result<(), SlamError> {
        let kf = self.kfs[k];
        let init = match (
            k.checked_sub(1).and_then(|p| self.poses.get(p)),
            k.checked_sub(1).map(|p| self.kfs[p]),
        ) {
            (Some(prev), Some(prev_kf)) => prev * prev_kf.iso().inv_mul(&kf.iso()),
            _ => kf.iso(),
        };
        build::add_keyframe(
            &mut self.graph,
            self.kfs,
            k,
            init,
            &self.config.odometry_noise,
        )?;
        self.poses.push(init);
        match k.checked_sub(1).map(|p| self.kfs[p]) {
            Some(prev) => {
                let (vp, vt) = self
                    .config
                    .odometry_noise
                    .drift_rates(kf.distance - prev.distance, kf.turned - prev.turned);
                self.drift.push(vp, vt, kf.distance - prev.distance);
            }
            None => self.drift.push(0.0, 0.0, 0.0),
        }
        let mut used: Vec<usize> = Vec::new();
        while let Some(s) = prepared.get(self.cursor).filter(|s| s.keyframe == k) {
            self.cursor += 1;
            let (point, cov) = build::to_world(&init, &s.body);
            let z = WorldSighting {
                point,
                cov,
                origin: init.translation.vector,
                keyframe: k,
            };
            let existing = match s.label {
                Some(l) => self.labels.get(&l).copied(),
                None => match nearest(
                    &z,
                    &self.landmarks,
                    &used,
                    Some(&self.drift),
                    self.config.association_gate,
                    self.config.new_landmark_gate,
                ) {
                    Decision::Match(j, _) => Some(j),
                    Decision::New => None,
                    Decision::Ambiguous => continue,
                },
            };
            let j = match existing {
                Some(j) => {
                    self.landmarks[j].fuse(&point, &cov);
                    j
                }
                None => {
                    let j = self.landmarks.len();
                    build::add_landmark(&mut self.graph, j, point)?;
                    let info = cov.try_inverse().unwrap_or_else(Matrix2::zeros);
                    self.landmarks.push(LandmarkState {
                        position: point,
                        info,
                        count: 0,
                        first_keyframe: k,
                        last_keyframe: k,
                        label: s.label,
                    });
                    self.seen_at.push(Vec::new());
                    if let Some(l) = s.label {
                        self.labels.insert(l, j);
                    }
                    j
                }
            };
            let l = &mut self.landmarks[j];
            if self.drift.distance(l.last_keyframe, k) > REVISIT_GAP_M {
                l.first_keyframe = k;
            }
            l.count += 1;
            l.last_keyframe = k;
            if let Some(v) = self.seen_at.get_mut(j) {
                v.push(k);
            }
            used.push(j);
            build::add_sighting(&mut self.graph, s, j, self.config.kernel_for(s.label))?;
        }
        if self.periodic && (k + 1).is_multiple_of(self.config.reoptimize_every) {
            self.optimize(PERIODIC_MAX_ITERATIONS, report)?;
        }
        match self.window_m {
            Some(window_m) if kf.distance - self.last_window_m >= window_m => {
                self.last_window_m = kf.distance;
                self.optimize_window(k, window_m, report)?;
            }
            _ => {}
        }
        Ok(())
    }

    /// Optimises the keyframes driven within `window_m` + [`WINDOW_OVERLAP_M`] of keyframe `k`
    /// and the landmarks they see, as a subgraph with everything it touches outside held fixed.
    fn optimize_window(
        &mut self,
        k: usize,
        window_m: f64,
        report: &mut SlamReport,
    ) -> Result<(), SlamError> {
        let from_m = self.kfs[k].distance - window_m - WINDOW_OVERLAP_M;
        let from = self.kfs[..=k].partition_point(|kf| kf.distance < from_m);
        let mut free = vec![false; self.graph.len()];
        for kk in from..=k {
            if let Some(i) = self.graph.index_of(build::keyframe_id(kk)) {
                free[i] = true;
            }
        }
        for (j, l) in self.landmarks.iter().enumerate() {
            if l.last_keyframe >= from {
                if let Some(i) = self.graph.index_of(landmark_id(j)) {
                    free[i] = true;
                }
            }
        }
        let (mut window, parent) = self.graph.subgraph(&free)?;
        let r = optimize(
            &mut window,
            &params(WINDOW_MAX_ITERATIONS, WINDOW_RELATIVE_TOLERANCE),
        )?;
        report.optimizations += 1;
        report.iterations += r.iterations;
        self.graph.update_from(&window, &parent)?;
        for (kk, p) in self.poses.iter_mut().enumerate().skip(from) {
            if let Some(e) = build::pose_of(&self.graph, kk) {
                *p = e;
            }
        }
        for (j, l) in self.landmarks.iter_mut().enumerate() {
            if l.last_keyframe >= from {
                if let Some(e) = build::point_of(&self.graph, j) {
                    l.position = e;
                }
            }
        }
        Ok(())
    }

    /// Optimises the graph so far and refreshes the pose and landmark estimates.
    fn optimize(
        &mut self,
        max_iterations: usize,
        report: &mut SlamReport,
    ) -> Result<(), SlamError> {
        let r = optimize(
            &mut self.graph,
            &params(max_iterations, self.config.relative_tolerance),
        )?;
        report.optimizations += 1;
        report.iterations += r.iterations;
        for (k, p) in self.poses.iter_mut().enumerate() {
            if let Some(e) = build::pose_of(&self.graph, k) {
                *p = e;
            }
        }
        for (j, l) in self.landmarks.iter_mut().enumerate() {
            if let Some(e) = build::point_of(&self.graph, j) {
                l.position = e;
            }
        }
        Ok(())
    }
}

/// Re-associates every unlabelled sighting against the optimised map (after merging duplicate
/// landmarks); returns `(sighting, landmark)` pairs.
fn reassociate(
    poses: &[Iso2],
    landmarks: &[LandmarkState],
    prepared: &[Prepared],
    config: &SlamConfig,
) -> Vec<(Prepared, usize)> {
    // The first live landmark of each label (merging keeps one).
    let mut by_label: HashMap<u64, usize> = HashMap::new();
    for (j, m) in landmarks.iter().enumerate() {
        if let (Some(l), true) = (m.label, m.count > 0) {
            by_label.entry(l).or_insert(j);
        }
    }
    let world = |s: &Prepared| {
        let (point, cov) = build::to_world(&poses[s.keyframe], &s.body);
        WorldSighting {
            point,
            cov,
            origin: poses[s.keyframe].translation.vector,
            keyframe: s.keyframe,
        }
    };
    let mut out = Vec::with_capacity(prepared.len());
    let mut start = 0;
    while start < prepared.len() {
        let k = prepared[start].keyframe;
        let end = start
            + prepared[start..]
                .iter()
                .take_while(|s| s.keyframe == k)
                .count();
        let mut used: Vec<usize> = Vec::new();
        for s in &prepared[start..end] {
            let j = match s.label {
                Some(l) => by_label.get(&l).copied(),
                None => match nearest(
                    &world(s),
                    landmarks,
                    &used,
                    None,
                    config.association_gate,
                    config.new_landmark_gate,
                ) {
                    Decision::Match(j, _) => Some(j),
                    _ => None,
                },
            };
            if let Some(j) = j {
                used.push(j);
                out.push((*s, j));
            }
        }
        start = end;
    }
    out
}

/// Two landmarks never seen from the same keyframe and closer than this (m) are one: posts and
/// trunks are at least a trunk diameter plus a gap apart.
pub const MIN_LANDMARK_SEPARATION_M: f64 = 0.5;

/// Whether two sorted keyframe lists share an element.
fn co_observed(a: &[usize], b: &[usize]) -> bool {
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Equal => return true,
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
        }
    }
    false
}

/// Merges landmark pairs never seen from the same keyframe that are compatible (χ² gate on the
/// difference, or closer than [`MIN_LANDMARK_SEPARATION_M`]) into the better observed one; a
/// merged landmark gets `count = 0` and is moved far away so it matches nothing.
fn merge_duplicates(landmarks: &mut [LandmarkState], seen_at: &[Vec<usize>], gate: f64) -> usize {
    let mut seen: Vec<Vec<usize>> = seen_at.to_vec();
    let mut merged = 0;
    let n = landmarks.len();
    for a in 0..n {
        if landmarks[a].count == 0 || landmarks[a].label.is_some() {
            continue;
        }
        for b in (a + 1)..n {
            if landmarks[b].count == 0 || landmarks[b].label.is_some() {
                continue;
            }
            let nu = landmarks[a].position - landmarks[b].position;
            if nu.norm() > CANDIDATE_RADIUS_M || co_observed(&seen[a], &seen[b]) {
                continue;
            }
            let s = landmarks[a].covariance() + landmarks[b].covariance();
            let d2 = s
                .try_inverse()
                .map(|si| (nu.transpose() * si * nu)[(0, 0)])
                .unwrap_or(f64::INFINITY);
            if d2 <= gate || nu.norm() < MIN_LANDMARK_SEPARATION_M {
                let (keep, drop) = if landmarks[a].count >= landmarks[b].count {
                    (a, b)
                } else {
                    (b, a)
                };
                let (p, c) = (landmarks[drop].position, landmarks[drop].covariance());
                landmarks[keep].fuse(&p, &c);
                landmarks[keep].count += landmarks[drop].count;
                landmarks[drop].count = 0;
                let moved = std::mem::take(&mut seen[drop]);
                seen[keep].extend(moved);
                seen[keep].sort_unstable();
                landmarks[drop].position = Vector2::new(f64::MAX / 4.0, f64::MAX / 4.0);
                merged += 1;
                if drop == a {
                    break;
                }
            }
        }
    }
    merged
}
