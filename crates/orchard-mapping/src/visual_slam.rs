//! The second paper's back end (its §2.2, RTAB-Map behind ORB-SLAM3's odometry): a pose graph
//! over the visual odometry's keyframes, with the odometry's keyframe-to-keyframe motions as
//! factors, loops found by the bag-of-words detector (Equations (4) and (5),
//! [`orchard_vision::bow`]) and checked geometrically ([`orchard_vision::loop_closure`]) as
//! robust (Cauchy) factors, optimised with the project's sparse Levenberg–Marquardt (the
//! paper uses g2o). Every frame is then moved with the keyframe it was tracked from.

use nalgebra::{Isometry3, Matrix6};
use orchard_graph::{Factor, FactorKind, Graph, RobustKernel, Variable};
use orchard_vision::bow::{BowParams, LoopDetector};
use orchard_vision::loop_closure::{verify, VerifyParams};

use crate::visual_odometry::{VisualRun, VisualSample};

/// Settings of the back end.
#[derive(Debug, Clone, PartialEq)]
pub struct SlamParams {
    /// Loop detection.
    pub bow: BowParams,
    /// Geometric check of a loop.
    pub verify: VerifyParams,
    /// Odometry factor σ: translation floor (m) and growth per metre.
    pub odometry_sigma_m: (f64, f64),
    /// Odometry factor σ: rotation floor (rad) and growth per metre.
    pub odometry_sigma_rad: (f64, f64),
    /// Loop factor σ (m, rad).
    pub loop_sigma: (f64, f64),
    /// Cauchy kernel width on loop factors (whitened units).
    pub loop_kernel: f64,
}

impl Default for SlamParams {
    fn default() -> Self {
        SlamParams {
            bow: BowParams::default(),
            verify: VerifyParams::default(),
            odometry_sigma_m: (0.005, 0.02),
            odometry_sigma_rad: (0.002, 0.01),
            loop_sigma: (0.02, 0.01),
            loop_kernel: 3.0,
        }
    }
}

/// One accepted loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopEdge {
    /// Earlier keyframe.
    pub from: usize,
    /// Later keyframe.
    pub to: usize,
    /// Stamp of the earlier keyframe's image.
    pub from_stamp: orchard_core::Stamp,
    /// Stamp of the later keyframe's image.
    pub to_stamp: orchard_core::Stamp,
    /// Inliers of its geometric check.
    pub inliers: usize,
    /// Posterior of its hypothesis.
    pub probability: f64,
}

/// What the back end did.
#[derive(Debug, Clone)]
pub struct SlamRun {
    /// Frames with their optimised poses (base frame).
    pub samples: Vec<VisualSample>,
    /// Accepted loops.
    pub loops: Vec<LoopEdge>,
    /// Hypotheses that failed the geometric check.
    pub rejected: usize,
    /// Words in the vocabulary.
    pub vocabulary: usize,
    /// CPU time of detection, checks and optimisation (s).
    pub cpu_s: f64,
}

fn information(sigma_t: f64, sigma_r: f64) -> Matrix6<f64> {
    let mut m = Matrix6::zeros();
    for k in 0..3 {
        m[(k, k)] = 1.0 / (sigma_r * sigma_r);
        m[(k + 3, k + 3)] = 1.0 / (sigma_t * sigma_t);
    }
    m
}

/// Detects loops over `run`'s keyframes, optimises the pose graph and moves every frame.
pub fn visual_slam(run: &VisualRun, p: &SlamParams) -> Result<SlamRun, orchard_graph::GraphError> {
    let clock = cpu_time::ThreadTime::try_now().ok();
    let vo = &run.odometry;
    let n = vo.keyframe_count();
    let views: Vec<_> = (0..n).filter_map(|k| vo.keyframe(k)).collect();
    // A keyframe's image is the first frame placed from it.
    let mut keyframe_stamp = vec![orchard_core::Stamp(0); n];
    for s in run.samples.iter().rev() {
        if let Some(t) = keyframe_stamp.get_mut(s.reference) {
            *t = s.stamp;
        }
    }
    let mut detector = LoopDetector::new(p.bow.clone());
    let mut loops = Vec::new();
    let mut rejected = 0;
    for (k, view) in views.iter().enumerate() {
        let Some(c) = detector.add_keyframe(&view.features.descriptors) else {
            continue;
        };
        match verify(vo.camera(), &views[c.keyframe], view, &p.verify) {
            Some(v) => loops.push((
                LoopEdge {
                    from: c.keyframe,
                    to: k,
                    from_stamp: keyframe_stamp[c.keyframe],
                    to_stamp: keyframe_stamp[k],
                    inliers: v.inliers,
                    probability: c.probability,
                },
                v.t_candidate_current,
            )),
            None => rejected += 1,
        }
        detector.reset_belief();
    }

    let mut graph = Graph::new();
    for (k, view) in views.iter().enumerate() {
        graph.add_variable(k as u64, Variable::Pose3(view.t_wc))?;
    }
    if n > 0 {
        graph.fix(0)?;
    }
    for k in 1..n {
        let z = views[k - 1].t_wc.inv_mul(&views[k].t_wc);
        let d = z.translation.vector.norm();
        let st = p.odometry_sigma_m.0 + p.odometry_sigma_m.1 * d;
        let sr = p.odometry_sigma_rad.0 + p.odometry_sigma_rad.1 * d;
        graph.add_factor(Factor {
            kind: FactorKind::BetweenSe3 {
                from: k - 1,
                to: k,
                z,
                info: information(st, sr),
            },
            kernel: None,
        })?;
    }
    for (edge, z) in &loops {
        graph.add_factor(Factor {
            kind: FactorKind::BetweenSe3 {
                from: edge.from,
                to: edge.to,
                z: *z,
                info: information(p.loop_sigma.0, p.loop_sigma.1),
            },
            kernel: Some(RobustKernel::Cauchy(p.loop_kernel)),
        })?;
    }
    if !loops.is_empty() {
        orchard_graph::optimize(&mut graph, &orchard_graph::Params::default())?;
    }
    let optimised: Vec<Isometry3<f64>> = graph
        .values()
        .iter()
        .map(|v| match v {
            Variable::Pose3(p) => *p,
            _ => Isometry3::identity(),
        })
        .collect();
    let cam_to_base = run.base_to_camera.inverse();
    let samples = run
        .samples
        .iter()
        .map(|s| {
            let pose = optimised
                .get(s.reference)
                .map_or(s.pose, |kf| kf * s.t_ref_frame * cam_to_base);
            VisualSample { pose, ..*s }
        })
        .collect();
    Ok(SlamRun {
        samples,
        loops: loops.into_iter().map(|(e, _)| e).collect(),
        rejected,
        vocabulary: detector.vocabulary_size(),
        cpu_s: clock.map_or(0.0, |c| c.elapsed().as_secs_f64()),
    })
}
