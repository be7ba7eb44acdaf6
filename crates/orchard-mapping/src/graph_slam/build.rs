//! Factor-graph construction on `orchard_graph`: keyframe poses with SE(2) between-factors from
//! the odometry track ([`super::noise::OdometryNoise`] covariance), a weak prior on the first
//! keyframe, 2D landmark points and robust range-bearing factors from the body origin, and the
//! block-structure priors (landmarks on a line, a segment square to a line)
//! (Grisetti et al. 2010, §III; GTSAM's `BearingRangeFactor2D` residual).

use super::keyframes::TrackSample;
use super::noise::{BodySighting, OdometryNoise};
use super::{FIRST_POSE_PRIOR_SIGMA_THETA, FIRST_POSE_PRIOR_SIGMA_XY};
use nalgebra::{Matrix3, Vector2, Vector3};
use orchard_core::Iso2;
use orchard_graph::{Factor, FactorKind, Graph, GraphError, RobustKernel, Variable};

/// Variable ids of landmarks start here; keyframe `k` has id `k`.
pub const LANDMARK_ID_BASE: u64 = 1 << 40;

/// Variable ids of line priors start here.
pub const LINE_ID_BASE: u64 = 1 << 41;
/// Standard deviation (m) of a landmark's position along its line prior about where it was
/// when the line was added: only there to fix the line's free slide along itself, far weaker
/// than any sighting.
pub const LINE_ALONG_SIGMA_M: f64 = 10.0;

/// Variable ids of the segments of right-angle priors start here.
pub const RIGHT_ANGLE_ID_BASE: u64 = (1 << 41) + (1 << 32);
/// Standard deviation (m) of a right-angle segment's two landmarks across the segment: stiff,
/// since two points define it (over a 4.5 m segment it adds 0.3 mrad to the angle's σ), so
/// the angle prior turns the points, not the segment alone.
pub const SEGMENT_ACROSS_SIGMA_M: f64 = 1e-3;

/// Graph index of landmark `j`'s variable; an error naming it when it was not added.
fn landmark_index(graph: &Graph, j: usize) -> Result<usize, GraphError> {
    graph
        .index_of(landmark_id(j))
        .ok_or_else(|| GraphError::BadVariable {
            context: format!("landmark {j}"),
            msg: "missing".into(),
        })
}

/// Information of a point factor in a line variable's frame: the point's distance from the
/// line has standard deviation `across_sigma`; along it only the line's slide is held
/// ([`LINE_ALONG_SIGMA_M`]).
fn on_line_info(across_sigma: f64) -> nalgebra::Matrix2<f64> {
    nalgebra::Matrix2::new(
        1.0 / (LINE_ALONG_SIGMA_M * LINE_ALONG_SIGMA_M),
        0.0,
        0.0,
        1.0 / (across_sigma * across_sigma),
    )
}

/// Variable id of keyframe `k`.
pub fn keyframe_id(k: usize) -> u64 {
    k as u64
}

/// Variable id of landmark `j`.
pub fn landmark_id(j: usize) -> u64 {
    LANDMARK_ID_BASE + j as u64
}

/// A sighting ready for the graph: its keyframe, body-origin measurement and given label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prepared {
    /// Index in the caller's sighting list.
    pub input: usize,
    /// Observing keyframe.
    pub keyframe: usize,
    /// Body-origin measurement.
    pub body: BodySighting,
    /// Given association label.
    pub label: Option<u64>,
}

/// Relative odometry measurement and its information from keyframe `a` to keyframe `b`.
pub fn odometry_between(
    a: &TrackSample,
    b: &TrackSample,
    noise: &OdometryNoise,
) -> Result<(Iso2, Matrix3<f64>), GraphError> {
    let z = a.iso().inv_mul(&b.iso());
    let cov = noise.covariance(b.distance - a.distance, b.turned - a.turned);
    let info = cov
        .try_inverse()
        .ok_or_else(|| GraphError::NotPositiveDefinite {
            context: "odometry covariance".into(),
        })?;
    Ok((z, info))
}

/// Adds keyframe `k` with initial estimate `init`, and its odometry factor from keyframe
/// `k − 1` (or the first-pose prior for `k = 0`).
pub fn add_keyframe(
    graph: &mut Graph,
    keyframes: &[TrackSample],
    k: usize,
    init: Iso2,
    noise: &OdometryNoise,
) -> Result<(), GraphError> {
    let var = graph.add_variable(keyframe_id(k), Variable::Pose2(init))?;
    let kind = if k == 0 {
        let sd = Vector3::new(
            FIRST_POSE_PRIOR_SIGMA_XY,
            FIRST_POSE_PRIOR_SIGMA_XY,
            FIRST_POSE_PRIOR_SIGMA_THETA,
        );
        let info = Matrix3::from_diagonal(&sd.map(|s| 1.0 / (s * s)));
        FactorKind::PriorSe2 { var, z: init, info }
    } else {
        let (Some(a), Some(b)) = (keyframes.get(k - 1), keyframes.get(k)) else {
            return Err(GraphError::BadVariable {
                context: format!("keyframe {k}"),
                msg: "no such keyframe".into(),
            });
        };
        let from = graph
            .index_of(keyframe_id(k - 1))
            .ok_or_else(|| GraphError::BadVariable {
                context: format!("keyframe {}", k - 1),
                msg: "missing".into(),
            })?;
        let (z, info) = odometry_between(a, b, noise)?;
        FactorKind::BetweenSe2 {
            from,
            to: var,
            z,
            info,
        }
    };
    graph.add_factor(Factor { kind, kernel: None })?;
    Ok(())
}

/// Adds landmark `j` at `position`.
pub fn add_landmark(graph: &mut Graph, j: usize, position: Vector2<f64>) -> Result<(), GraphError> {
    graph.add_variable(landmark_id(j), Variable::Point2(position))?;
    Ok(())
}

/// Adds the range-bearing factor of `s` to landmark `j`.
pub fn add_sighting(
    graph: &mut Graph,
    s: &Prepared,
    j: usize,
    kernel: Option<RobustKernel>,
) -> Result<(), GraphError> {
    let missing = |what: String| GraphError::BadVariable {
        context: what,
        msg: "missing".into(),
    };
    let pose = graph
        .index_of(keyframe_id(s.keyframe))
        .ok_or_else(|| missing(format!("keyframe {}", s.keyframe)))?;
    let point = landmark_index(graph, j)?;
    let kind = FactorKind::RangeBearing2 {
        pose,
        point,
        bearing: s.body.bearing,
        range: s.body.range,
        info: s.body.info,
    };
    graph.add_factor(Factor { kind, kernel })?;
    Ok(())
}

/// Current estimate of keyframe `k`.
pub fn pose_of(graph: &Graph, k: usize) -> Option<Iso2> {
    match graph.values().get(graph.index_of(keyframe_id(k))?)? {
        Variable::Pose2(p) => Some(*p),
        _ => None,
    }
}

/// Current estimate of landmark `j`.
pub fn point_of(graph: &Graph, j: usize) -> Option<Vector2<f64>> {
    match graph.values().get(graph.index_of(landmark_id(j))?)? {
        Variable::Point2(p) => Some(*p),
        _ => None,
    }
}

/// The world point and world covariance of a sighting seen from `pose`.
pub fn to_world(pose: &Iso2, s: &BodySighting) -> (Vector2<f64>, nalgebra::Matrix2<f64>) {
    let r = pose.rotation.to_rotation_matrix().into_inner();
    (
        pose.translation.vector + r * s.point,
        r * s.point_cov * r.transpose(),
    )
}

/// Builds a graph from scratch: keyframes at `poses`, landmarks at `positions` (index = id) and
/// the sightings `assoc` (`(sighting, landmark)` pairs).
pub fn build_full(
    keyframes: &[TrackSample],
    poses: &[Iso2],
    positions: &[Option<Vector2<f64>>],
    assoc: &[(Prepared, usize)],
    noise: &OdometryNoise,
    kernel_for: impl Fn(Option<u64>) -> Option<RobustKernel>,
) -> Result<Graph, GraphError> {
    let mut g = Graph::new();
    for (k, p) in poses.iter().enumerate() {
        add_keyframe(&mut g, keyframes, k, *p, noise)?;
    }
    for (j, p) in positions.iter().enumerate() {
        if let Some(p) = p {
            add_landmark(&mut g, j, *p)?;
        }
    }
    for (s, j) in assoc {
        add_sighting(&mut g, s, *j, kernel_for(s.label))?;
    }
    Ok(g)
}

/// Adds line prior `i` through the landmarks `members` (`(landmark index, current position)`):
/// a line variable (an SE(2) pose at the members' centroid, x axis along their principal
/// direction) and, per member, a point factor whose across component (the distance from the
/// line) has standard deviation `sigma` and whose along component only holds the line's slide
/// ([`LINE_ALONG_SIGMA_M`]). Nothing is added for fewer than two members or a non-positive
/// `sigma`.
pub fn add_line(
    graph: &mut Graph,
    i: usize,
    members: &[(usize, Vector2<f64>)],
    sigma: f64,
    kernel: Option<RobustKernel>,
) -> Result<(), GraphError> {
    if members.len() < 2 || !(sigma.is_finite() && sigma > 0.0) {
        return Ok(());
    }
    let n = members.len() as f64;
    let c = members.iter().fold(Vector2::zeros(), |a, (_, p)| a + p) / n;
    let mut m = nalgebra::Matrix2::zeros();
    for (_, p) in members {
        let d = p - c;
        m += d * d.transpose();
    }
    let eig = m.symmetric_eigen();
    let k = if eig.eigenvalues[0] >= eig.eigenvalues[1] {
        0
    } else {
        1
    };
    let u: Vector2<f64> = eig.eigenvectors.column(k).into();
    let pose = Iso2::new(c, u.y.atan2(u.x));
    let line = graph.add_variable(LINE_ID_BASE + i as u64, Variable::Pose2(pose))?;
    let info = on_line_info(sigma);
    for (j, p) in members {
        let point = landmark_index(graph, *j)?;
        let z = Vector2::new(u.dot(&(p - c)), 0.0);
        graph.add_factor(Factor {
            kind: FactorKind::PointSe2 {
                pose: line,
                point,
                z,
                info,
            },
            kernel,
        })?;
    }
    Ok(())
}

/// Adds right-angle prior `k`: a segment variable (an SE(2) pose at `from`, x axis towards
/// `to`) holding both landmarks across it with [`SEGMENT_ACROSS_SIGMA_M`] (along it only its
/// slide, [`LINE_ALONG_SIGMA_M`]), and an SE(2) between-factor from line variable `line` (a
/// graph index) to the segment whose rotation is the ±90° nearer the current angle, with
/// `sigma_rad` on the angle and no weight on the relative position. Nothing is added for two
/// coincident landmarks or a non-positive `sigma_rad`.
pub fn add_right_angle(
    graph: &mut Graph,
    k: usize,
    line: usize,
    from: (usize, Vector2<f64>),
    to: (usize, Vector2<f64>),
    sigma_rad: f64,
) -> Result<(), GraphError> {
    let d = to.1 - from.1;
    if d.norm() < 1e-6 || !(sigma_rad.is_finite() && sigma_rad > 0.0) {
        return Ok(());
    }
    let Some(Variable::Pose2(line_pose)) = graph.values().get(line).cloned() else {
        return Err(GraphError::BadVariable {
            context: format!("right-angle prior {k}"),
            msg: "its line is not an SE(2) variable".into(),
        });
    };
    let pose = Iso2::new(from.1, d.y.atan2(d.x));
    let segment = graph.add_variable(RIGHT_ANGLE_ID_BASE + k as u64, Variable::Pose2(pose))?;
    let info = on_line_info(SEGMENT_ACROSS_SIGMA_M);
    for (j, z) in [
        (from.0, Vector2::zeros()),
        (to.0, Vector2::new(d.norm(), 0.0)),
    ] {
        let point = landmark_index(graph, j)?;
        graph.add_factor(Factor {
            kind: FactorKind::PointSe2 {
                pose: segment,
                point,
                z,
                info,
            },
            kernel: None,
        })?;
    }
    let relative = line_pose.inverse() * pose;
    let quarter = std::f64::consts::FRAC_PI_2.copysign(relative.rotation.angle());
    let z = Iso2::new(relative.translation.vector, quarter);
    graph.add_factor(Factor {
        kind: FactorKind::BetweenSe2 {
            from: line,
            to: segment,
            z,
            info: Matrix3::from_diagonal(&Vector3::new(
                RELATIVE_POSITION_INFO,
                RELATIVE_POSITION_INFO,
                1.0 / (sigma_rad * sigma_rad),
            )),
        },
        kernel: None,
    })?;
    Ok(())
}

/// Information on the relative position of a right-angle prior's segment to its line (1/m²):
/// next to nothing, since only the angle is known; positive so the information matrix is.
const RELATIVE_POSITION_INFO: f64 = 1e-9;
