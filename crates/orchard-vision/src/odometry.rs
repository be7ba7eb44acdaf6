//! RGB-D visual odometry in the manner of ORB-SLAM3's tracking, as the second paper uses it
//! (odometry only: its loop closure is off, §2.2): ORB features with depth, matched to the
//! local map's points around where a constant-velocity motion model projects them (ratio
//! test, Equation (1)), the pose found by RANSAC and refined on the robust reprojection error
//! (Equation (2)), keyframes inserted when tracking weakens or the camera has moved, new map
//! points from each keyframe's depth, and local bundle adjustment over the last
//! [`VoParams::ba_window`] keyframes (Equation (3), Table A1's window of 10).
//!
//! Poses are `T_wc` (camera → world) in the frame of the first camera unless
//! [`VisualOdometry::new`] is given another start.

use std::collections::{HashMap, HashSet};

use nalgebra::{Point3, Vector2, Vector3};
use orchard_core::Iso3;
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

use crate::bundle::{self, Observation, Problem};
use crate::camera::Pinhole;
use crate::image::GrayImage;
use crate::matching::{nearest_two, passes_ratio_test};
use crate::orb::{extract, Descriptor, Features, OrbParams};
use crate::pnp::{ransac, refine, Correspondence, RansacParams};
use crate::residual::Measurement;

/// Settings of the tracker.
#[derive(Debug, Clone, PartialEq)]
pub struct VoParams {
    /// ORB extraction (Table A1).
    pub orb: OrbParams,
    /// Ratio τ of Equation (1) (the paper: 0.7-0.8).
    pub ratio: f64,
    /// Largest Hamming distance of a match (ORB-SLAM3's `TH_HIGH` is 100, `TH_LOW` 50).
    pub max_hamming: u32,
    /// Radius around a map point's predicted pixel searched for its match (pixels at level
    /// 0, scaled by the feature's level scale).
    pub search_radius_px: f64,
    /// Depths used for new points (m): nearer is the camera's minimum, farther is noisy.
    pub depth_range_m: (f64, f64),
    /// Depth error σ = k·z² the estimator assumes (1/m): the D455's specified 2 % at 4 m.
    pub depth_sigma_per_m: f64,
    /// Local bundle-adjustment window (keyframes; Table A1: 10).
    pub ba_window: usize,
    /// Bundle-adjustment iterations per keyframe.
    pub ba_iterations: usize,
    /// A keyframe is made when the inliers fall below this fraction of the reference
    /// keyframe's tracked points.
    pub keyframe_track_ratio: f64,
    /// ... or when the camera has moved this far since the last keyframe (m) ...
    pub keyframe_distance_m: f64,
    /// ... or turned this much (rad).
    pub keyframe_angle_rad: f64,
    /// Fewest inliers for a tracked frame.
    pub min_inliers: usize,
    /// RANSAC settings.
    pub ransac: RansacParams,
}

impl Default for VoParams {
    fn default() -> Self {
        VoParams {
            orb: OrbParams::default(),
            ratio: 0.8,
            max_hamming: 64,
            search_radius_px: 20.0,
            depth_range_m: (0.4, 8.0),
            depth_sigma_per_m: 0.005,
            ba_window: 10,
            ba_iterations: 10,
            keyframe_track_ratio: 0.75,
            keyframe_distance_m: 0.4,
            keyframe_angle_rad: 10f64.to_radians(),
            min_inliers: 20,
            ransac: RansacParams::default(),
        }
    }
}

/// One RGB-D frame: a grey image and the depth aligned to it (m, 0 or NaN = none).
#[derive(Debug, Clone)]
pub struct RgbdImage {
    /// The grey image.
    pub gray: GrayImage,
    /// Depth per pixel (m), row-major like `gray`.
    pub depth_m: Vec<f32>,
}

/// How a frame was tracked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackState {
    /// The first frame: the map was started from it.
    Initialised,
    /// Tracked against the local map.
    Tracked,
    /// Too few inliers: the pose is the motion model's prediction.
    Lost,
}

/// The result for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackResult {
    /// Camera → world.
    pub t_wc: Iso3,
    /// How it was found.
    pub state: TrackState,
    /// Features extracted.
    pub features: usize,
    /// Matches to the local map.
    pub matches: usize,
    /// Inliers of the final pose.
    pub inliers: usize,
    /// Whether the frame became a keyframe.
    pub keyframe: bool,
    /// The keyframe the frame was placed from (itself when it became one).
    pub reference: usize,
    /// The frame's camera in that keyframe's camera frame, as tracked.
    pub t_ref_frame: Iso3,
}

#[derive(Debug, Clone)]
struct MapPoint {
    position: Vector3<f64>,
    descriptor: Descriptor,
    /// Level of the keypoint that created it.
    level: usize,
    /// (keyframe, pixel, level) observations.
    observations: Vec<(usize, Vector2<f64>, usize, Option<f64>)>,
    visible: u32,
    found: u32,
    bad: bool,
}

#[derive(Debug, Clone)]
struct Keyframe {
    t_cw: Iso3,
    points: Vec<usize>,
    features: Features,
    depths: Vec<Option<f64>>,
}

/// What a keyframe saw, for loop closure.
#[derive(Debug, Clone, Copy)]
pub struct KeyframeView<'a> {
    /// Camera → world, as adjusted so far.
    pub t_wc: Iso3,
    /// Its ORB features.
    pub features: &'a Features,
    /// Each feature's depth (m), if measured.
    pub depths: &'a [Option<f64>],
}

/// The tracker's state.
#[derive(Debug, Clone)]
pub struct VisualOdometry {
    cam: Pinhole,
    params: VoParams,
    points: Vec<MapPoint>,
    keyframes: Vec<Keyframe>,
    last_t_cw: Option<Iso3>,
    velocity: Iso3,
    start: Iso3,
    reference_tracked: usize,
    rng: Pcg64Mcg,
}

/// Grid index of a frame's keypoints, for searches around a pixel.
struct KeypointGrid {
    cell: f64,
    cols: usize,
    rows: usize,
    cells: Vec<Vec<usize>>,
}

impl KeypointGrid {
    fn new(f: &Features, cam: &Pinhole) -> Self {
        let cell = 16.0;
        let cols = (cam.width as f64 / cell).ceil() as usize + 1;
        let rows = (cam.height as f64 / cell).ceil() as usize + 1;
        let mut cells = vec![Vec::new(); cols * rows];
        for (i, k) in f.keypoints.iter().enumerate() {
            let c = ((k.x / cell) as usize).min(cols - 1);
            let r = ((k.y / cell) as usize).min(rows - 1);
            cells[r * cols + c].push(i);
        }
        KeypointGrid {
            cell,
            cols,
            rows,
            cells,
        }
    }

    fn near(&self, uv: &Vector2<f64>, radius: f64, f: &Features) -> Vec<usize> {
        let c0 = ((uv.x - radius) / self.cell).floor().max(0.0) as usize;
        let c1 = (((uv.x + radius) / self.cell).floor().max(0.0) as usize).min(self.cols - 1);
        let r0 = ((uv.y - radius) / self.cell).floor().max(0.0) as usize;
        let r1 = (((uv.y + radius) / self.cell).floor().max(0.0) as usize).min(self.rows - 1);
        let mut out = Vec::new();
        for r in r0..=r1 {
            for c in c0..=c1 {
                for &i in &self.cells[r * self.cols + c] {
                    let k = &f.keypoints[i];
                    let (dx, dy) = (k.x - uv.x, k.y - uv.y);
                    if dx * dx + dy * dy <= radius * radius {
                        out.push(i);
                    }
                }
            }
        }
        out
    }
}

impl VisualOdometry {
    /// A tracker for camera `cam`; the first frame's camera pose is `start` (camera → world).
    pub fn new(cam: Pinhole, params: VoParams, start: Iso3) -> Self {
        VisualOdometry {
            cam,
            params,
            points: Vec::new(),
            keyframes: Vec::new(),
            last_t_cw: None,
            velocity: Iso3::identity(),
            start,
            reference_tracked: 0,
            rng: Pcg64Mcg::seed_from_u64(0x0D0_0E7E),
        }
    }

    /// Keyframes so far.
    pub fn keyframe_count(&self) -> usize {
        self.keyframes.len()
    }

    /// Keyframe `k`'s pose and features.
    pub fn keyframe(&self, k: usize) -> Option<KeyframeView<'_>> {
        self.keyframes.get(k).map(|kf| KeyframeView {
            t_wc: kf.t_cw.inverse(),
            features: &kf.features,
            depths: &kf.depths,
        })
    }

    /// The camera, for geometric checks against keyframes.
    pub fn camera(&self) -> &Pinhole {
        &self.cam
    }

    /// Map points so far (culled ones included).
    pub fn point_count(&self) -> usize {
        self.points.len()
    }

    /// 1 / σ² of a depth `z`.
    fn depth_info(&self, z: f64) -> f64 {
        let sigma = (self.params.depth_sigma_per_m * z * z).max(1e-3);
        1.0 / (sigma * sigma)
    }

    fn depth_at(&self, frame: &RgbdImage, x: f64, y: f64) -> Option<f64> {
        let (u, v) = (x.round() as usize, y.round() as usize);
        if u >= frame.gray.width || v >= frame.gray.height {
            return None;
        }
        let z = frame.depth_m[v * frame.gray.width + u] as f64;
        let (lo, hi) = self.params.depth_range_m;
        (z.is_finite() && z >= lo && z <= hi).then_some(z)
    }

    /// Tracks one frame.
    pub fn track(&mut self, frame: &RgbdImage) -> TrackResult {
        let features = extract(&frame.gray, &self.params.orb);
        let depths: Vec<Option<f64>> = features
            .keypoints
            .iter()
            .map(|k| self.depth_at(frame, k.x, k.y))
            .collect();
        let Some(last) = self.last_t_cw else {
            let t_cw = self.start.inverse();
            self.insert_keyframe(t_cw, &features, &depths, &HashMap::new());
            self.last_t_cw = Some(t_cw);
            return TrackResult {
                t_wc: self.start,
                state: TrackState::Initialised,
                features: features.keypoints.len(),
                matches: 0,
                inliers: 0,
                keyframe: true,
                reference: 0,
                t_ref_frame: Iso3::identity(),
            };
        };
        let predicted = self.velocity * last;
        let mut matched = self.match_local_map(&features, &predicted, self.params.search_radius_px);
        if matched.len() < 2 * self.params.min_inliers {
            // Fast or unexpected motion: search wider around the last pose instead.
            matched = self.match_local_map(&features, &last, 3.0 * self.params.search_radius_px);
        }
        let corr: Vec<Correspondence> = matched
            .iter()
            .map(|&(fi, pi)| {
                let k = &features.keypoints[fi];
                let sigma = self.params.orb.scale.powi(k.level as i32);
                Correspondence {
                    world: self.points[pi].position,
                    pixel: Vector2::new(k.x, k.y),
                    info: 1.0 / (sigma * sigma),
                    measured: depths[fi].map(|z| self.cam.backproject(k.x, k.y, z)),
                    depth_info: depths[fi].map_or(0.0, |z| self.depth_info(z)),
                }
            })
            .collect();
        let mut estimate = ransac(&self.cam, &corr, &self.params.ransac, &mut self.rng)
            .map(|e| refine(&self.cam, &e.t_cw, &corr));
        if estimate
            .as_ref()
            .is_some_and(|e| e.inlier_count < self.params.min_inliers)
        {
            estimate = None;
        }
        let Some(est) = estimate else {
            // Lost: keep the motion model, and restart the map from this frame.
            let t_cw = predicted;
            self.last_t_cw = Some(t_cw);
            self.insert_keyframe(t_cw, &features, &depths, &HashMap::new());
            return TrackResult {
                t_wc: t_cw.inverse(),
                state: TrackState::Lost,
                features: features.keypoints.len(),
                matches: matched.len(),
                inliers: 0,
                keyframe: true,
                reference: self.keyframes.len() - 1,
                t_ref_frame: Iso3::identity(),
            };
        };
        let mut inlier_map = HashMap::new();
        for (c, &(fi, pi)) in matched.iter().enumerate() {
            self.points[pi].visible += 1;
            if est.inliers[c] {
                self.points[pi].found += 1;
                inlier_map.insert(fi, pi);
            }
        }
        let t_cw = est.t_cw;
        self.velocity = t_cw * last.inverse();
        self.last_t_cw = Some(t_cw);
        let last_kf = self.keyframes.last().map_or(Iso3::identity(), |k| k.t_cw);
        let moved = last_kf * t_cw.inverse();
        let need_keyframe = (est.inlier_count as f64)
            < self.params.keyframe_track_ratio * self.reference_tracked as f64
            || moved.translation.vector.norm() > self.params.keyframe_distance_m
            || moved.rotation.angle() > self.params.keyframe_angle_rad;
        if need_keyframe {
            self.insert_keyframe(t_cw, &features, &depths, &inlier_map);
            self.local_bundle_adjustment();
            if let Some(kf) = self.keyframes.last() {
                self.last_t_cw = Some(kf.t_cw);
            }
        }
        let t_wc = self.last_t_cw.unwrap_or(t_cw).inverse();
        let reference = self.keyframes.len() - 1;
        let t_ref_frame = self.keyframes[reference].t_cw * t_wc;
        TrackResult {
            t_wc,
            state: TrackState::Tracked,
            features: features.keypoints.len(),
            matches: matched.len(),
            inliers: est.inlier_count,
            keyframe: need_keyframe,
            reference,
            t_ref_frame,
        }
    }

    /// Points of the local window's keyframes.
    fn local_points(&self) -> Vec<usize> {
        let start = self.keyframes.len().saturating_sub(self.params.ba_window);
        let mut seen = HashSet::new();
        let mut out = Vec::new();
        for kf in &self.keyframes[start..] {
            for &p in &kf.points {
                if !self.points[p].bad && seen.insert(p) {
                    out.push(p);
                }
            }
        }
        out
    }

    /// Matches of (feature, map point): each local point projected with `t_cw` and matched
    /// to the features around its pixel (ratio test); a feature claimed by several points
    /// keeps the closest descriptor.
    fn match_local_map(&self, f: &Features, t_cw: &Iso3, radius: f64) -> Vec<(usize, usize)> {
        let grid = KeypointGrid::new(f, &self.cam);
        let mut best_for_feature: HashMap<usize, (usize, u32)> = HashMap::new();
        for pi in self.local_points() {
            let mp = &self.points[pi];
            let pc = (t_cw * Point3::from(mp.position)).coords;
            let Some(uv) = self.cam.project(&pc).filter(|uv| self.cam.contains(uv)) else {
                continue;
            };
            let r = radius * self.params.orb.scale.powi(mp.level as i32);
            let candidates = grid.near(&uv, r, f);
            let Some(n) = nearest_two(
                &mp.descriptor,
                candidates
                    .iter()
                    .filter(|&&i| f.keypoints[i].level.abs_diff(mp.level) <= 1)
                    .map(|&i| (i, &f.descriptors[i])),
            ) else {
                continue;
            };
            if !passes_ratio_test(&n, self.params.ratio, self.params.max_hamming) {
                continue;
            }
            match best_for_feature.get(&n.index) {
                Some(&(_, d)) if d <= n.best => {}
                _ => {
                    best_for_feature.insert(n.index, (pi, n.best));
                }
            }
        }
        let mut out: Vec<(usize, usize)> = best_for_feature
            .into_iter()
            .map(|(fi, (pi, _))| (fi, pi))
            .collect();
        out.sort_unstable();
        out
    }

    /// Adds a keyframe at `t_cw`: its inlier features observe their map points, the other
    /// features with depth become new points.
    fn insert_keyframe(
        &mut self,
        t_cw: Iso3,
        f: &Features,
        depths: &[Option<f64>],
        inliers: &HashMap<usize, usize>,
    ) {
        let kf_index = self.keyframes.len();
        let t_wc = t_cw.inverse();
        let mut kf = Keyframe {
            t_cw,
            points: Vec::new(),
            features: f.clone(),
            depths: depths.to_vec(),
        };
        for (i, k) in f.keypoints.iter().enumerate() {
            let uv = Vector2::new(k.x, k.y);
            if let Some(&pi) = inliers.get(&i) {
                self.points[pi]
                    .observations
                    .push((kf_index, uv, k.level, depths[i]));
                kf.points.push(pi);
            } else if let Some(z) = depths[i] {
                let pc = self.cam.backproject(k.x, k.y, z);
                self.points.push(MapPoint {
                    position: (t_wc * Point3::from(pc)).coords,
                    descriptor: f.descriptors[i],
                    level: k.level,
                    observations: vec![(kf_index, uv, k.level, Some(z))],
                    visible: 1,
                    found: 1,
                    bad: false,
                });
                kf.points.push(self.points.len() - 1);
            }
        }
        // The reference for the next keyframe decision: the inliers that placed this one, or
        // the points it started when it begins a map.
        self.reference_tracked = if inliers.is_empty() {
            kf.points.len()
        } else {
            inliers.len()
        };
        self.keyframes.push(kf);
        // Points found in under a quarter of the frames that should have seen them are culled.
        for &p in &self.keyframes[kf_index].points {
            let mp = &mut self.points[p];
            if mp.visible >= 8 && (mp.found as f64) < 0.25 * mp.visible as f64 {
                mp.bad = true;
            }
        }
    }

    /// Equation (3) over the last `ba_window` keyframes; the oldest of them is fixed (the
    /// first keyframe of all while the window is not full).
    fn local_bundle_adjustment(&mut self) {
        let n = self.keyframes.len();
        if n < 2 {
            return;
        }
        let start = n.saturating_sub(self.params.ba_window);
        let mut problem = Problem::default();
        let mut pose_index = HashMap::new();
        for (k, kf) in self.keyframes.iter().enumerate().skip(start) {
            pose_index.insert(k, problem.poses.len());
            problem.poses.push(kf.t_cw);
            problem.fixed.push(k == start);
        }
        let mut point_index = HashMap::new();
        for pi in self.local_points() {
            let mp = &self.points[pi];
            let obs: Vec<_> = mp
                .observations
                .iter()
                .filter(|(k, _, _, _)| pose_index.contains_key(k))
                .collect();
            if obs.len() < 2 {
                continue;
            }
            let li = problem.points.len();
            point_index.insert(pi, li);
            problem.points.push(mp.position);
            for (k, uv, level, depth) in obs {
                let sigma = self.params.orb.scale.powi(*level as i32);
                problem.observations.push(Observation {
                    pose: pose_index[k],
                    point: li,
                    m: Measurement {
                        pixel: *uv,
                        info: 1.0 / (sigma * sigma),
                        depth: depth.map(|z| (z, self.depth_info(z))),
                    },
                });
            }
        }
        if problem.observations.is_empty() {
            return;
        }
        bundle::adjust(&mut problem, &self.cam, self.params.ba_iterations);
        for (&k, &j) in &pose_index {
            self.keyframes[k].t_cw = problem.poses[j];
        }
        for (&pi, &li) in &point_index {
            self.points[pi].position = problem.points[li];
        }
        // A point the adjusted map cannot explain counts as not found, towards its culling.
        let mut map_point = vec![0; problem.points.len()];
        for (&pi, &li) in &point_index {
            map_point[li] = pi;
        }
        for o in &problem.observations {
            if bundle::observation_chi2(&problem, &self.cam, o)
                .is_none_or(|e| e > o.m.chi2_threshold() * 2.0)
            {
                let mp = &mut self.points[map_point[o.point]];
                mp.found = mp.found.saturating_sub(1);
            }
        }
    }
}
