//! The graph method's odometry models fitted by maximum likelihood (module docs of [`super`],
//! "Side slip", "Grade slip", "Understeer" and "Distance scale"): the encoder distance scale
//! and the side- and grade-slip gains at the vertex of the χ² parabola through probe values,
//! and the understeer gain from the headings the optimised graph takes away.

use super::*;

/// The odometry with its distances scaled by `s` about the first pose (positions are the
/// integral of distance along the heading, so scaling the distance scales the positions).
pub(super) fn scaled(odometry: &[PlanarPose], s: f64) -> Vec<PlanarPose> {
    let Some(o) = odometry.first().copied() else {
        return Vec::new();
    };
    odometry
        .iter()
        .map(|p| PlanarPose {
            x: o.x + s * (p.x - o.x),
            y: o.y + s * (p.y - o.y),
            distance: s * p.distance,
            ..*p
        })
        .collect()
}

/// Maximum-likelihood encoder distance scale: the χ² of the optimised, fully labelled graph at
/// the scales of [`SCALE_PROBES`], the parabola through them, and its vertex,
/// limited to ±[`MAX_SCALE_CORRECTION`]. 1 when the χ² is not convex in the scale or a run
/// fails.
pub(super) fn distance_scale(
    odometry: &[PlanarPose],
    sightings: &[graph_slam::Sighting],
    cfg: &SlamConfig,
) -> f64 {
    let mut pts: Vec<(f64, f64)> = Vec::new();
    for d in SCALE_PROBES {
        // Only the χ² is needed here: no marginals.
        let probe = SlamConfig {
            marginal_labels: Some(0..0),
            ..cfg.clone()
        };
        if let Ok(o) = graph_slam::run(&scaled(odometry, 1.0 + d), sightings, &probe) {
            pts.push((d, o.report.final_chi2));
        }
    }
    parabola_vertex(&pts).map_or(1.0, |d| {
        1.0 + d.clamp(-MAX_SCALE_CORRECTION, MAX_SCALE_CORRECTION)
    })
}

/// Vertex of the parabola through three or more (x, χ²) points, `None` when it is not convex.
pub(super) fn parabola_vertex(pts: &[(f64, f64)]) -> Option<f64> {
    if pts.len() < 3 {
        return None;
    }
    let mut m = nalgebra::Matrix3::<f64>::zeros();
    let mut r = nalgebra::Vector3::<f64>::zeros();
    for &(d, c) in pts {
        let v = nalgebra::Vector3::new(1.0, d, d * d);
        m += v * v.transpose();
        r += v * c;
    }
    let k = m.try_inverse().map(|mi| mi * r)?;
    let x = -k[1] / (2.0 * k[2]);
    (k[2] > 0.0 && x.is_finite()).then_some(x)
}

/// Maximum-likelihood side-slip gain: the χ² of the lidar-aided graph (every pass its own
/// landmark, so no association is needed: within a pass the trunks see the slide) at the gains
/// of [`SIDE_SLIP_PROBES`], the parabola's vertex, limited to [0, [`MAX_SIDE_SLIP_GAIN`]]; 0 when
/// not convex or a run fails.
pub(super) fn side_slip_gain(
    det: &Detections,
    odometry: &[PlanarPose],
    tilt: &AttitudeTrack,
    cfg: &SlamConfig,
) -> f64 {
    ml_gain(
        det,
        &SIDE_SLIP_PROBES,
        MAX_SIDE_SLIP_GAIN,
        |k| with_side_slip(odometry, tilt, k),
        cfg,
    )
}

/// The gain of maximum likelihood of an odometry model `model(gain)`: the χ² of the lidar-aided
/// graph (every pass and trunk track its own landmark, so no association is needed) at each of
/// `probes`, the vertex of the parabola through them, limited to [0, `max`]; 0 when not convex
/// or a run fails.
pub(super) fn ml_gain(
    det: &Detections,
    probes: &[f64],
    max: f64,
    model: impl Fn(f64) -> Vec<PlanarPose>,
    cfg: &SlamConfig,
) -> f64 {
    let sightings = local_sightings(det);
    let probe = SlamConfig {
        marginal_labels: Some(0..0),
        relative_tolerance: LOCAL_GRAPH_RELATIVE_TOLERANCE,
        ..cfg.clone()
    };
    let pts: Vec<(f64, f64)> = probes
        .iter()
        .filter_map(|&g| {
            graph_slam::run(&model(g), &sightings, &probe)
                .ok()
                .map(|o| (g, o.report.final_chi2))
        })
        .collect();
    parabola_vertex(&pts).map_or(0.0, |g| g.clamp(0.0, max))
}

/// Maximum-likelihood grade-slip gain ([`crate::attitude::with_grade_slip`]): the χ² of the
/// lidar-aided graph at the gains of [`GRADE_SLIP_PROBES`], the parabola's vertex, limited to
/// [0, [`MAX_GRADE_SLIP_GAIN`]]; 0 when not convex or a run fails.
pub(super) fn grade_slip_gain(
    det: &Detections,
    odometry: &[PlanarPose],
    tilt: &AttitudeTrack,
    cfg: &SlamConfig,
) -> f64 {
    ml_gain(
        det,
        &GRADE_SLIP_PROBES,
        MAX_GRADE_SLIP_GAIN,
        |g| crate::attitude::with_grade_slip(odometry, tilt, g),
        cfg,
    )
}

/// Every how many odometry poses [`understeer_from_headings`] takes a heading.
pub(super) const UNDERSTEER_POSE_STRIDE: usize = 10;

/// The understeer gain c and the steering-offset drift b (rad/m) that explain the heading the
/// optimised track `corrected` takes away from `odometry` (pose for pose): least squares of
/// θ_corrected − θ_odometry = a + b·s − c·Σ v²·Δθ over the drive, s the distance driven and the
/// sum over the odometry's steps so far (see the module docs). `None` when the drive does not
/// tell them apart (no turns, or too few poses).
pub fn understeer_from_headings(
    odometry: &[PlanarPose],
    corrected: &[PlanarPose],
) -> Option<(f64, f64)> {
    if odometry.len() != corrected.len() {
        return None;
    }
    let mut lost = 0.0;
    let mut m = nalgebra::Matrix3::<f64>::zeros();
    let mut r = nalgebra::Vector3::<f64>::zeros();
    for i in 1..odometry.len() {
        let (a, b) = (&odometry[i - 1], &odometry[i]);
        let v = crate::odometry::step_speed(a, b);
        lost += v * v * (b.theta - a.theta);
        if i % UNDERSTEER_POSE_STRIDE == 0 {
            let x = nalgebra::Vector3::new(1.0, b.distance, lost);
            m += x * x.transpose();
            r += x * (corrected[i].theta - b.theta);
        }
    }
    // A drive without turns leaves the last column (nearly) empty: no estimate.
    let k = m.try_inverse().map(|mi| mi * r)?;
    (k.iter().all(|v| v.is_finite()) && m[(2, 2)] > 1e-6).then_some((-k[2], k[1]))
}
