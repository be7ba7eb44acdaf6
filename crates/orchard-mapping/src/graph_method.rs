//! The graph-optimised block-mapping method (`--method graph`): landmark graph SLAM (Grisetti,
//! Kümmerle, Stachniss & Burgard, "A tutorial on graph-based SLAM", IEEE ITS Magazine 2010) on
//! the encoder odometry and the detected post sightings, with the back end of
//! [`crate::graph_slam`].
//!
//! Every sighting of every accepted pass becomes a range-bearing factor (range and bearing are
//! from the vehicle origin, so the sensor offset is zero) on a pose graph of keyframes linked by
//! odometry factors from the encoder noise model; the optimised graph gives each landmark its
//! marginal covariance (the map's 1-sigma ellipse).
//!
//! **Lidar-aided odometry.** Between two headlands only the encoders carry the pose, so the
//! rows' length would inherit the encoder distance scale and the far headland the alley's
//! heading error. The trunks along the alleys ([`crate::trunks`]) are seen for tens of metres
//! each: a first graph with every trunk track and every post pass as a landmark of its own (no
//! association across passes) corrects the odometry from the lidar before loop closures are
//! looked for ([`lidar_aided_odometry`]). Association runs on the aided track; the final graph
//! is built on the encoder odometry with every post and trunk sighting, so no measurement is
//! used twice. On `flat` the trunks cut the mean error from 0.08-0.17 m to 0.014-0.021 m
//! (docs/BENCHMARKS.md).
//!
//! **Association.** Within a pass it is known: a pass is one track of the detector, one post,
//! so all its sightings carry the same landmark label. Across passes it is not, and it is done
//! per *visit* (the passes of one headland, split at gaps of [`VISIT_GAP_M`] in distance
//! driven), in driving order:
//!
//! 1. the visit's pass means are placed with the latest optimised estimate (the odometry
//!    corrected by the last keyframe's correction, raw odometry before any loop closure);
//! 2. if earlier laps left landmarks there (last passed more than [`REVISIT_DISTANCE_M`]
//!    before), the visit is registered to them rigidly by exhaustive two-point RANSAC: the
//!    hypothesis with the highest score wins: the distinct landmarks matched within
//!    [`PASS_GATE_M`] after a least-squares refit on them, each counted as
//!    exp(−d²/2σ²) ([`REGISTRATION_SIGMA_M`]) so a match 0.3 m off counts little, less
//!    the visit points it puts where the earlier laps looked and saw no post and the earlier
//!    landmarks it puts where this visit looked and saw none (negative evidence,
//!    [`CONTRADICTION_RADIUS_M`]); scores within [`SCORE_TIE_TOLERANCE`] of the best
//!    are tied and the smallest displacement among them wins;
//! 3. the passes the registration brings within [`PASS_GATE_M`] of a revisited landmark join
//!    it, and the graph built so far is optimised (the first re-observed posts pull the
//!    estimate in);
//! 4. the visit's other passes, placed again with that estimate, join the nearest landmark
//!    within [`PASS_GATE_M`] or found a new one; later visits are predicted with the estimate
//!    too.
//!
//! Glimpses (a post the scan plane crossed in one scan line only, [`Detections::glimpses`])
//! are placed with the last estimate and join the landmark within [`PASS_GATE_M`]; they
//! confirm none within [`SUSPECT_RADIUS_M`] of a bright object rejected by shape (on `flat`
//! seed 19 a sign passed the shape check on one lap and was glimpsed on the other). On
//! `narrow` a few end-side posts are crossed so on one lap; without the glimpse they were seen
//! on one lap only and dropped by the consistency rule (seeds 9 and 10). One glimpse founds no
//! landmark, but glimpses of two laps that agree within the gate, clear of every landmark and
//! of every rejected bright object, do ([`found_on_glimpses`]): on `steep` seed 7 row 6's end
//! post, beside the end headland's hump, is crossed by one scan line on each lap.
//!
//! The back end's own nearest-neighbour Mahalanobis gating was tried first and is not used: its
//! drift bound for a revisit after a whole lap is at its 3 m cap, so its gate (~9 m) spans
//! neighbouring posts 5 m apart, and on `flat` the first revisited post — the start-corner
//! post, not seen on the first lap — took its neighbour, shifting the whole second lap by one
//! post. Registering a whole visit at once uses the spacing pattern of the headland instead of
//! one post. The final graph is optimised with every sighting labelled.
//!
//! **Side slip.** With a tilt estimate, the odometry is given the slide down the cross slope
//! of [`crate::attitude::with_side_slip`] with the gain k of maximum likelihood: the χ² of the
//! lidar-aided graph (no association needed) at the gains of [`SIDE_SLIP_PROBES`], the vertex
//! of the parabola through them, on drives whose cross slope reaches
//! [`MIN_CROSS_SLOPE_FOR_SLIP`] only. On `steep` it finds 0.205-0.221 (the simulator's is 0.2).
//!
//! **Grade slip.** Likewise the gain g of the slip on grades ([`crate::attitude::with_grade_slip`]),
//! which scales both the steps and the turns on the humps and slopes (shorter uphill, longer
//! downhill): the χ² of the lidar-aided graph at [`GRADE_SLIP_PROBES`], the vertex of the
//! parabola, on drives steeper than [`MIN_GRADE_FOR_SLIP`] only. On `steep` it finds
//! 0.30-0.35 (the simulator's is 0.3) and lowers the mean landmark error over ten seeds from
//! 0.114 to 0.075 m.
//!
//! **Understeer.** The tyres' slip angles make every corner turn less than the steering
//! encoder says, the more so the faster it is taken ([`crate::odometry::with_understeer`]).
//! The graph corrects the headings from the lidar, but the front end (the tilt from the ground
//! under the wheels, which places returns seen seconds before with the odometry's heading through
//! the turn) has run on the encoder's. So the gain c is estimated from the optimised graph
//! ([`understeer_from_headings`]): the heading the graph takes away from the odometry, regressed
//! on Σ v²·Δθ (what understeer takes away) and on the distance driven (what a steering-encoder
//! offset adds), by least squares. The pipeline then runs the front end and the graph once more
//! on the odometry with that understeer (`crate::pipeline`), on blocks whose tilt the ground
//! refines. On `steep` it finds 0.005-0.009 s²/m² (the simulator's understeer is about 0.006
//! in its corners) and a steering-offset drift of 0.27 mrad/m (0.03° over 1.9 m: 0.28).
//!
//! **Distance scale.** A wrong encoder distance scale (wheel radius, mean slip) closes every
//! loop perfectly and stretches the rows, so loop closures cannot see it; the lidar can, since
//! the ranges to a post seen from along a headland measure the distance driven past it. The
//! scale is estimated as one calibration parameter by maximum likelihood: the χ² of the
//! optimised labelled graph at a few scales ([`SCALE_PROBES`]), the vertex of a parabola through
//! them. On `flat` it shortens the rows by 0.2-0.3 % (to within ~0.1 m of the truth over 112 m)
//! and halves the aligned error. Landmark odometry-frame positions are in the scale-corrected
//! odometry frame (the odometry scaled about the start pose).
//!
//! **Block structure prior.** Planted rows are straight and their end posts are set out to a
//! line, so once the posts are paired into rows the graph is solved once more with line priors
//! ([`structure_lines`], [`graph_slam::LinePrior`]): each row's end posts and the trunk
//! landmarks along it on one straight line ([`ROW_LINE_SIGMA_M`]), each side's row-end posts on
//! another ([`HEADLAND_LINE_SIGMA_M`]). A line is a variable of its own, so only straightness
//! is imposed, not a direction, a spacing or right angles. The one right angle that is known
//! is the paper's own: with corner landmarks, each corner post's segment to its row's end post
//! was set out square to the row, and is held so ([`CORNER_RIGHT_ANGLE_SIGMA_RAD`],
//! [`graph_slam::RightAnglePrior`]). The row lines tie the heading of a
//! headland to the 100 m rows through the first trees of each row seen from it; they cannot
//! see a headland that is straight but not square to parallel rows (a row end slid along its
//! row), which is most of what is left on `steep`. A ragged row end, one that stands more
//! than [`HEADLAND_LINE_GATE_M`] off the line through the rest of its side ([`on_one_line`],
//! judged on the graph solved without the lines), is left off that line and reported, so a row
//! a metre longer than its neighbours is mapped where it stands. On a level drive a row that
//! bows ([`row_bow`], [`ROW_BOW_GATE_M`]) is not held straight either; on a slope the slip
//! bends the rows as much, so blocks with curved rows there turn the prior off (`orchard map
//! --no-straight-rows`).
//!
//! **Negative evidence.** On a headland of evenly spaced posts a registration shifted by one or
//! two spacings matches as many posts as the right one: the posts at one end of the visit that
//! the earlier lap did not see are traded for posts at the other end. The earlier lap did look
//! there, though: a shifted registration puts those end posts where the earlier lap's vehicle
//! had them in view ([`VIEW_RANGE_M`], [`VIEW_HALF_ANGLE_RAD`]) and found nothing. Each such
//! point counts against the hypothesis. On `steep` (a lap's drift 10-17 m) the displacement
//! tie-break alone took a two-spacing shift on the first loop closure. The same holds the
//! other way round: a shifted registration puts an earlier landmark in front of this visit's
//! own vehicle poses, where this visit saw nothing, and that counts against it too. On
//! `steep` without the corner landmarks, seed 1, the drive's last visit (the start side's
//! first five posts, 4-5 m of drift) matched them one post over and lost the corner post.
//!
//! Known failure cases: on a headland of evenly spaced posts, drift of about half the spacing
//! with an end post seen on one lap only, and no view of the place it would be shifted to,
//! leaves two registrations matching equally many posts; the smaller displacement is taken,
//! which is wrong when the drift exceeds half the spacing
//! (`graph_method::tests::half_spacing_drift_is_ambiguous`). The angle between an alley and a
//! headland is held only by the landmarks seen on both sides of each corner turn (the outer
//! rows' trunks, the interior rows' first and last trees seen from the headland, the corner
//! post); with too few of them the mapped headlands shear against the rows.
//! A scale that varies along the drive is estimated as its mean and, on grades, as the grade
//! slip's gain. On `steep` (slippery, rough, 8° across the rows) the drive is levelled with the
//! tilt seen on the trunks and refined with the ground under the wheels
//! ([`crate::attitude`], [`crate::ground_attitude`]), and the side and grade slip are modelled;
//! the headlands still come out sheared against the rows by a fraction of a degree on some
//! seeds. The limit is still the tilt: with the simulator's true attitude in its place the
//! same method maps seeds 2, 6, 7 and 10 to 0.02-0.06 m. On seed 7 the trunk lean alone is
//! 2.5° (1σ) off the truth in roll, mostly the rocking on the rough ground that its ±1.5 s
//! window smooths away; with the ground it is 1.1-1.2°, left mostly in slow offsets of the
//! trunks' reference and in the humped headlands' turns. It matters most where the returns are
//! placed, less in the levelling and the slip models (docs/BENCHMARKS.md). A post seen in one visit only
//! (not even glimpsed on the other) is dropped by the pipeline's consistency rule, as for the
//! paper method.

use nalgebra::Vector2;
use orchard_core::Vec2;
use orchard_graph::RobustKernel;
use orchard_io::map::LandmarkRole;

use crate::attitude::{with_side_slip, AttitudeTrack};
use crate::graph_slam::{self, SlamConfig, SlamError, SlamOutput};
use crate::landmark_map::Merged;
use crate::odometry::PlanarPose;
use crate::paper::pass_distance;
use crate::registration::{Detections, Pass, Sighting};

/// Largest distance (m) between a pass's predicted mean and a landmark for the pass to join
/// it, once its visit has been registered: the driver's lateral wander (~0.1 m) and the
/// relative odometry drift along one headland (a few centimetres) with a wide margin, and far
/// below the ~4.5-5 m between neighbouring posts.
pub const PASS_GATE_M: f64 = 0.6;
/// Passes more than this distance of driving apart belong to different visits (m): along a
/// headland the posts are passed every few metres, between two headlands lie the rows.
pub const VISIT_GAP_M: f64 = 30.0;
/// A landmark last passed more than this distance of driving before a visit is one the visit
/// may revisit (a loop closure) (m).
pub const REVISIT_DISTANCE_M: f64 = 60.0;
/// Smallest number of a visit's passes that a registration hypothesis must bring within
/// [`PASS_GATE_M`] of revisited landmarks to be accepted.
pub const MIN_REGISTRATION_INLIERS: usize = 3;
/// Largest rotation of a visit registration (rad): 30°, the heading drift of a lap on a
/// slippery steep block (~17° measured on `steep`).
pub const MAX_REGISTRATION_ROTATION_RAD: f64 = std::f64::consts::FRAC_PI_6;
/// Largest mean displacement of a visit registration (m): the position drift of a lap on a
/// slippery steep block (17 m along the start headland on `steep` seed 1 after one lap of the
/// lidar-aided odometry); on `flat` it is 1.3-2.5 m.
pub const MAX_REGISTRATION_SHIFT_M: f64 = 25.0;
/// A place within this range (m) and [`VIEW_HALF_ANGLE_RAD`] of the heading of a vehicle pose
/// from which earlier posts were sighted counts as *seen* by that visit: a post there would have
/// been detected (posts are sighted out to ~25 m and ±65°; these bounds are well inside).
pub const VIEW_RANGE_M: f64 = 15.0;
/// Half-angle of the view used with [`VIEW_RANGE_M`] (rad): 45°.
pub const VIEW_HALF_ANGLE_RAD: f64 = std::f64::consts::FRAC_PI_4;
/// A registered visit point landing in a seen place farther than this from every earlier
/// landmark contradicts the registration (m): well above the gate, so drift within a visit does
/// not count, and below the 4.5-5 m post spacing.
pub const CONTRADICTION_RADIUS_M: f64 = 1.5;
/// Largest stretch of a visit registration: one pass of a headland against another differs
/// by the change of wheel slip between laps, ~1.5 % measured on `steep`.
pub const MAX_VISIT_STRETCH: f64 = 0.03;
/// σ of a registered point's distance to its landmark in the soft count of matches (m): the
/// relative drift within one visit (a few centimetres to ~0.15 m on a slippery slope).
pub const REGISTRATION_SIGMA_M: f64 = 0.15;
/// Registration scores closer than this to the best are taken as tied (broken by the smaller
/// displacement): a few centimetres of noise on each of a dozen matches moves the soft count by
/// less; the pattern's break (the 4.5 m corner spacing against the 5 m row spacing) leaves a
/// shifted registration with residuals of ~0.25 m on two posts, 1.2 lower.
pub const SCORE_TIE_TOLERANCE: f64 = 0.3;
/// Largest difference between the lengths of the two segments that define a registration
/// hypothesis (m).
pub const PAIR_LENGTH_TOLERANCE_M: f64 = 0.4;
/// Range σ of a post or trunk sighting (m): the scanner's 1 cm range noise, the axis offset
/// of a nominal radius and the pose interpolation within a scan line.
pub const SIGHTING_RANGE_SIGMA_M: f64 = 0.02;
/// Bearing σ of a sighting (rad): about one 0.25° beam step.
pub const SIGHTING_BEARING_SIGMA_RAD: f64 = 0.004;
/// Labels of trunk landmarks start here (posts are labelled from 0).
pub const TRUNK_LABEL_BASE: u64 = 1 << 40;
/// Relative encoder distance-scale offsets at which the final graph's χ² is evaluated to
/// estimate the scale: ±0.5 %, a few times the calibration error of a wheel radius measured by
/// driving a known distance (≈0.15 %) plus the slip variation between ground and grades.
pub const SCALE_PROBES: [f64; 3] = [-0.005, 0.0, 0.005];
/// Side-slip gains ([`crate::attitude::with_side_slip`]) at which the lidar-aided graph's χ²
/// is evaluated to estimate the gain: no slip, and the range of wet grass.
pub const SIDE_SLIP_PROBES: [f64; 3] = [0.0, 0.15, 0.3];
/// The grade slip is estimated only on drives whose mean |tan(pitch)| reaches this (≈1.7°):
/// below, the slip it could explain is under the scale the distance probes already cover
/// ([`SCALE_PROBES`]), and the three probe solves would be spent for nothing.
pub const MIN_GRADE_FOR_SLIP: f64 = 0.03;
/// Mean |tan(pitch)| over the tilt samples (0 without samples).
fn mean_grade(tilt: &AttitudeTrack) -> f64 {
    let s = tilt.samples();
    s.iter().map(|t| t.pitch.tan().abs()).sum::<f64>() / s.len().max(1) as f64
}
/// The side slip is estimated only on drives whose mean |tan(roll)| reaches this (≈1.7°), as
/// the grade slip: on `flat` (0.3° across) a slippery gain of 0.2 would slide the vehicle
/// 1 cm along a 100 m lane, the probes cannot resolve it (they found 0.018 where the
/// simulator's nominal gain is 0.05), and their three solves were a sixth of the mapping time.
pub const MIN_CROSS_SLOPE_FOR_SLIP: f64 = 0.03;
/// Mean |tan(roll)| over the tilt samples (0 without samples).
fn mean_cross_slope(tilt: &AttitudeTrack) -> f64 {
    let s = tilt.samples();
    s.iter().map(|t| t.roll.tan().abs()).sum::<f64>() / s.len().max(1) as f64
}
/// Grade-slip gains at which the lidar-aided graph's χ² is evaluated to estimate the gain: no
/// extra slip on grades, and the range of wet grass (terramechanics puts slip at a few tenths
/// of the grade for tyres on soft ground).
pub const GRADE_SLIP_PROBES: [f64; 3] = [0.0, 0.15, 0.3];
/// Largest understeer gain c = K/L accepted (s²/m²): K of about 10°/g on a 1.9 m wheelbase, a
/// vehicle sliding off its line in every turn.
pub const MAX_UNDERSTEER_GAIN: f64 = 0.1;
/// Largest grade-slip gain accepted.
pub const MAX_GRADE_SLIP_GAIN: f64 = 0.6;
/// Largest side-slip gain accepted.
pub const MAX_SIDE_SLIP_GAIN: f64 = 0.5;
/// Largest relative distance-scale correction (2 %).
pub const MAX_SCALE_CORRECTION: f64 = 0.02;
/// Two post landmarks the optimised graph puts closer than this are one post seen in passes
/// that association left apart (m): posts stand at least the row spacing (≥ 2.5 m) apart.
pub const DUPLICATE_RADIUS_M: f64 = 1.0;
/// Glimpses do not confirm a landmark within this distance of a bright object rejected by
/// shape (m): well under the 2.5-5 m post spacing, above the drift left after association.
pub const SUSPECT_RADIUS_M: f64 = 1.5;
/// The lidar-aided graph (every pass and trunk track a landmark of its own, ~800 on `flat`)
/// and its slip-gain probes stop when an iteration lowers the cost by less than this fraction.
/// At the optimiser's default 10⁻⁵ they crawl on in steps of 10⁻⁵ of the cost for 20-25
/// iterations on some drives (`flat` seed 1: 2547.4 after 23, 2548.5 after 10); the final
/// graph keeps the default.
pub const LOCAL_GRAPH_RELATIVE_TOLERANCE: f64 = 1e-4;
/// Glimpses found a landmark only this far from every landmark (m): beyond the drift left
/// after association, under half the 2.5-5 m post spacing.
pub const GLIMPSE_FOUNDING_CLEARANCE_M: f64 = 1.2;
/// Largest distance (m) of a trunk landmark from the line between a row's end posts for it to
/// be held on that row's line: a tenth of the 5 m row spacing of the built-in blocks, well
/// above the trees' planting scatter (5 cm) and the shear it corrects (a few centimetres
/// across the rows).
pub const ROW_LINE_GATE_M: f64 = 0.5;
/// How far (m) beyond a row's end posts trunks still count as the row's.
pub const ROW_LINE_END_MARGIN_M: f64 = 3.0;
/// Standard deviation (m) of a row member's distance from the row's straight line: the
/// planting scatter of a trunk (5 cm) and its placement from one pass (3 cm).
pub const ROW_LINE_SIGMA_M: f64 = 0.06;
/// Standard deviation (m) of a row-end post's distance from the straight line through its
/// side's row ends: end posts set out to a string line, within about 5 cm.
pub const HEADLAND_LINE_SIGMA_M: f64 = 0.05;
/// A row-end post further than this (m) from the line through the rest of its side is a
/// ragged row end, not held to the line: three times [`HEADLAND_LINE_SIGMA_M`]. Without the
/// line the posts of a side stand within 2.5 cm of one (`flat` and `steep`, 3 and 4 seeds);
/// a surveyed vineyard's row ends are within 7 cm of theirs (docs/BENCHMARKS.md).
pub const HEADLAND_LINE_GATE_M: f64 = 0.15;
/// On a level drive, a row whose members bow more than this (m) at its middle, on a parabola
/// fitted through them ([`row_bow`]), is curved and not held straight: held to a line, a row
/// bowed 0.3 m had its mapped trunks 0.14 m across from the truth on average, 0.04 m without
/// it (docs/BENCHMARKS.md). The straight rows of `flat` and `narrow` (20 drives) are fitted
/// bows of at most 0.13 m. On a slope the slip bends the rows of the solution without the
/// lines as much (up to 0.33 m on `steep`), so a bow cannot be told from it there and is not
/// judged: curved rows on a slope need `--no-straight-rows`.
pub const ROW_BOW_GATE_M: f64 = 0.2;
/// Members a row needs in its middle half for its bow to be judged ([`row_bow`]).
pub const ROW_BOW_MIN_MIDDLE: usize = 10;
/// Trunk landmarks within this (m) of a row's chord, and nearer to it than to any other
/// row's, count for its bow.
pub const ROW_BOW_MEMBER_GATE_M: f64 = 1.5;
/// σ of the right angle between a corner landmark's segment to its row's end post and that row
/// (rad): 0.5°, about 4 cm over the 4.5 m of the segment, as a post set out square with a tape
/// (a 3-4-5 triangle) stands.
pub const CORNER_RIGHT_ANGLE_SIGMA_RAD: f64 = 0.0087;
/// Smallest number of sightings for a landmark to be kept by the back end: a pass is at least a
/// few scan lines, so this only removes fragments.
pub const MIN_SIGHTINGS: usize = 2;

/// Result of the graph method.
#[derive(Debug, Clone)]
pub struct GraphMap {
    /// Landmarks in the odometry frame, with the marginal covariance as ellipse.
    pub landmarks: Vec<Merged>,
    /// Trunk landmarks in the odometry frame (no marginal covariance: it is computed for the
    /// posts only).
    pub trunks: Vec<Vec2>,
    /// Visits (headland passes) registered to earlier laps' landmarks (loop closures).
    pub registered_visits: usize,
    /// Visits that had earlier landmarks to revisit but no registration hypothesis was
    /// accepted.
    pub unregistered_visits: usize,
    /// Encoder distance scale estimated from the sightings (1 = as integrated).
    pub distance_scale: f64,
    /// Side-slip gain estimated from the trunks (0 without a tilt estimate).
    pub side_slip_gain: f64,
    /// Grade-slip gain estimated from the trunks (0 without a tilt estimate or on a level
    /// drive).
    pub grade_slip_gain: f64,
    /// Understeer gain c = K/L (s²/m²) the optimised headings show is left in the odometry
    /// the graph was given ([`understeer_from_headings`]; 0 when they show none).
    pub understeer_gain: f64,
    /// Row-end posts left off their side's line as ragged ends ([`HEADLAND_LINE_GATE_M`]),
    /// each with its distance from the line through the rest (m).
    pub ragged_row_ends: Vec<f64>,
    /// Rows not held straight because they bow ([`ROW_BOW_GATE_M`]), each with its bow (m).
    pub curved_rows: Vec<f64>,
    /// Back-end report of the final optimisation.
    pub report: graph_slam::SlamReport,
}

/// The robust kernel on post sightings is this many times wider than on trunk sightings (a
/// post sighting at 9σ keeps half its weight). Post passes are associated as whole passes,
/// checked across visits; a pass that sits far off the others is mostly the drift of the
/// lane it was seen from, the one measurement that can pull that lane over: on `steep` seed
/// 11 a pass of row 1's start post seen from the outer lane, 0.42 m off, was taken for an
/// outlier and the outer lane stayed 0.4 m out (map 0.411 m; 0.315 m with this).
pub const POST_KERNEL_SCALE: f64 = 3.0;

/// The back-end configuration used by the graph method.
pub fn config() -> SlamConfig {
    SlamConfig {
        min_sightings: MIN_SIGHTINGS,
        sighting_noise: graph_slam::SightingNoise {
            range_sigma: SIGHTING_RANGE_SIGMA_M,
            bearing_sigma: SIGHTING_BEARING_SIGMA_RAD,
        },
        marginal_labels: Some(0..TRUNK_LABEL_BASE),
        labelled_kernel: Some((
            0..TRUNK_LABEL_BASE,
            Some(RobustKernel::Cauchy(
                POST_KERNEL_SCALE * graph_slam::ROBUST_KERNEL_WIDTH,
            )),
        )),
        ..SlamConfig::default()
    }
}

fn to_slam(passes: &[Pass], labels: &[u64]) -> Vec<graph_slam::Sighting> {
    passes
        .iter()
        .zip(labels)
        .flat_map(|(p, &l)| {
            p.sightings.iter().map(move |s| graph_slam::Sighting {
                stamp: s.stamp,
                range: s.range,
                bearing: s.bearing,
                sensor_x: 0.0,
                sensor_y: 0.0,
                landmark: Some(l),
            })
        })
        .collect()
}

/// A landmark during association.
struct Candidate {
    position: Vec2,
    last_distance: f64,
}

/// A 2D similarity `p ↦ s·R(θ)·p + t` with s near 1: a visit's registration (rotation and
/// shift of the drift, and the few per cent by which wheel slip stretches one pass of a
/// headland against another).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Similarity {
    theta: f64,
    scale: f64,
    t: Vec2,
}

impl Similarity {
    fn rigid(theta: f64, t: Vec2) -> Self {
        Self {
            theta,
            scale: 1.0,
            t,
        }
    }
    fn apply(&self, p: Vec2) -> Vec2 {
        let (s, c) = self.theta.sin_cos();
        self.scale * Vec2::new(c * p.x - s * p.y, s * p.x + c * p.y) + self.t
    }
}

/// Passes' mean positions placed with the latest estimate (raw odometry before the first).
fn predicted_mean(p: &Pass, estimate: Option<&SlamOutput>) -> Vec2 {
    let poses: Vec<PlanarPose> = p.sightings.iter().map(|s| s.pose).collect();
    let corrected = estimate.map_or_else(|| poses.clone(), |e| e.corrected_track(&poses));
    let sum = p
        .sightings
        .iter()
        .zip(&corrected)
        .fold(Vec2::zeros(), |a, (s, q)| {
            a + Sighting { pose: *q, ..*s }.position(0.0, 0.0, 0.0)
        });
    sum / p.sightings.len().max(1) as f64
}

/// Inliers of `h`: the number of distinct targets that a visit point lands within
/// [`PASS_GATE_M`] of after the transform (two passes of one post count once), and their soft
/// count Σ exp(−d²/2σ²) over those targets (σ = [`REGISTRATION_SIGMA_M`], d the nearest
/// point's distance), with the matched (point, target) pairs.
fn inliers(h: &Similarity, points: &[Vec2], targets: &[Vec2]) -> (usize, f64, Vec<(usize, usize)>) {
    let mut best: Vec<Option<(usize, f64)>> = vec![None; targets.len()];
    for (i, p) in points.iter().enumerate() {
        let q = h.apply(*p);
        if let Some((j, d)) = targets
            .iter()
            .enumerate()
            .map(|(j, t)| (j, (t - q).norm()))
            .filter(|(_, d)| *d <= PASS_GATE_M)
            .min_by(|a, b| a.1.total_cmp(&b.1))
        {
            if best[j].is_none_or(|(_, e)| d < e) {
                best[j] = Some((i, d));
            }
        }
    }
    let pairs: Vec<(usize, usize)> = best
        .iter()
        .enumerate()
        .filter_map(|(j, b)| b.map(|(i, _)| (i, j)))
        .collect();
    let soft = best
        .iter()
        .flatten()
        .map(|(_, d)| (-0.5 * (d / REGISTRATION_SIGMA_M).powi(2)).exp())
        .sum();
    (pairs.len(), soft, pairs)
}

/// The similarity that best maps `points[i]` onto `targets[j]` over `pairs` in the least
/// squares sense (Umeyama 1991, in 2D), its scale limited to 1 ± [`MAX_VISIT_STRETCH`];
/// `None` for fewer than two pairs.
fn refine(points: &[Vec2], targets: &[Vec2], pairs: &[(usize, usize)]) -> Option<Similarity> {
    if pairs.len() < 2 {
        return None;
    }
    let n = pairs.len() as f64;
    let pc = pairs.iter().fold(Vec2::zeros(), |a, &(i, _)| a + points[i]) / n;
    let tc = pairs
        .iter()
        .fold(Vec2::zeros(), |a, &(_, j)| a + targets[j])
        / n;
    let (mut sxx, mut sxy, mut suu) = (0.0, 0.0, 0.0);
    for &(i, j) in pairs {
        let (u, v) = (points[i] - pc, targets[j] - tc);
        sxx += u.x * v.x + u.y * v.y;
        sxy += u.x * v.y - u.y * v.x;
        suu += u.norm_squared();
    }
    if suu <= 0.0 {
        return None;
    }
    let theta = sxy.atan2(sxx);
    let scale = ((sxx * sxx + sxy * sxy).sqrt() / suu)
        .clamp(1.0 - MAX_VISIT_STRETCH, 1.0 + MAX_VISIT_STRETCH);
    let r = Similarity {
        theta,
        scale,
        t: Vec2::zeros(),
    };
    Some(Similarity {
        theta,
        scale,
        t: tc - r.apply(pc),
    })
}

/// A vehicle pose from which posts were sighted, as the place it had in view.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Viewpoint {
    at: Vec2,
    heading: f64,
}

/// The places in view during a registration: the earlier visits' (in the targets' frame) and
/// the registered visit's own (in its points' frame).
#[derive(Debug, Clone, Default, PartialEq)]
struct Views {
    earlier: Vec<Viewpoint>,
    own: Vec<Viewpoint>,
}

impl Viewpoint {
    fn sees(&self, p: Vec2) -> bool {
        let d = p - self.at;
        d.norm() <= VIEW_RANGE_M
            && orchard_core::wrap_angle(d.y.atan2(d.x) - self.heading).abs() <= VIEW_HALF_ANGLE_RAD
    }
}

/// The two kinds of negative evidence against `h`: visit points that `h` puts in a place an
/// earlier visit had in view (`views.earlier`) but farther than [`CONTRADICTION_RADIUS_M`] from
/// every target (posts the earlier visit would have seen), plus targets that `h` puts in view of
/// this visit's own vehicle poses (`views.own`, moved by `h`) but farther than
/// [`CONTRADICTION_RADIUS_M`] from every visit point (posts this visit would have seen).
fn contradictions(h: &Similarity, points: &[Vec2], targets: &[Vec2], views: &Views) -> usize {
    let placed: Vec<Vec2> = points.iter().map(|p| h.apply(*p)).collect();
    let unseen_by_earlier = placed
        .iter()
        .filter(|q| {
            targets
                .iter()
                .all(|t| (t - *q).norm() > CONTRADICTION_RADIUS_M)
                && views.earlier.iter().any(|v| v.sees(**q))
        })
        .count();
    let own: Vec<Viewpoint> = views
        .own
        .iter()
        .map(|v| Viewpoint {
            at: h.apply(v.at),
            heading: v.heading + h.theta,
        })
        .collect();
    let unseen_by_this = targets
        .iter()
        .filter(|t| {
            placed
                .iter()
                .all(|q| (*t - q).norm() > CONTRADICTION_RADIUS_M)
                && own.iter().any(|v| v.sees(**t))
        })
        .count();
    unseen_by_earlier + unseen_by_this
}

/// Mean displacement of the visit points under `h` (m).
fn displacement(h: &Similarity, points: &[Vec2]) -> f64 {
    points.iter().map(|p| (h.apply(*p) - p).norm()).sum::<f64>() / points.len().max(1) as f64
}

/// Registers a visit's points to the revisitable landmarks: every pair of visit points and
/// every pair of targets of about the same length define a rigid hypothesis (two-point
/// RANSAC, exhaustive at these sizes); the one with the highest score — the soft count of
/// distinct targets matched ([`inliers`]) less the [`contradictions`] with the earlier visits'
/// `views` — wins, ties (within [`SCORE_TIE_TOLERANCE`]) to the smallest displacement (drift grows with distance, so the smaller correction is the likelier
/// one on a row of evenly spaced posts). Accepted only with at least
/// [`MIN_REGISTRATION_INLIERS`] targets matched.
fn register(points: &[Vec2], targets: &[Vec2], views: &Views) -> Option<Similarity> {
    // (score, displacement, hypothesis)
    let mut hypotheses: Vec<(f64, f64, Similarity)> = Vec::new();
    for (i, a) in points.iter().enumerate() {
        for b in &points[i + 1..] {
            let u = b - a;
            if u.norm() < PASS_GATE_M {
                continue;
            }
            for (k, p) in targets.iter().enumerate() {
                for (l, q) in targets.iter().enumerate() {
                    let v = q - p;
                    if k == l || (v.norm() - u.norm()).abs() > PAIR_LENGTH_TOLERANCE_M {
                        continue;
                    }
                    let theta = orchard_core::wrap_angle(v.y.atan2(v.x) - u.y.atan2(u.x));
                    if theta.abs() > MAX_REGISTRATION_ROTATION_RAD {
                        continue;
                    }
                    let r = Similarity::rigid(theta, Vec2::zeros());
                    let h = Similarity::rigid(theta, (p + q) / 2.0 - r.apply((a + b) / 2.0));
                    let shift = displacement(&h, points);
                    if shift > MAX_REGISTRATION_SHIFT_M {
                        continue;
                    }
                    let (n, _, pairs) = inliers(&h, points, targets);
                    if n < MIN_REGISTRATION_INLIERS {
                        continue;
                    }
                    // Scored after a least-squares refit on its matches (a similarity, for the
                    // stretch), so the two points that defined it weigh no more than the others.
                    let h = refine(points, targets, &pairs).unwrap_or(h);
                    let (n, soft, _) = inliers(&h, points, targets);
                    if n < MIN_REGISTRATION_INLIERS {
                        continue;
                    }
                    hypotheses.push((
                        soft - contradictions(&h, points, targets, views) as f64,
                        displacement(&h, points),
                        h,
                    ));
                }
            }
        }
    }
    let top = hypotheses
        .iter()
        .map(|h| h.0)
        .fold(f64::NEG_INFINITY, f64::max);
    hypotheses
        .into_iter()
        .filter(|h| h.0 >= top - SCORE_TIE_TOLERANCE)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|h| h.2)
}

/// The odometry with its distances scaled by `s` about the first pose (positions are the
/// integral of distance along the heading, so scaling the distance scales the positions).
fn scaled(odometry: &[PlanarPose], s: f64) -> Vec<PlanarPose> {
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
fn distance_scale(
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
fn parabola_vertex(pts: &[(f64, f64)]) -> Option<f64> {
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
fn side_slip_gain(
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
fn ml_gain(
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
fn grade_slip_gain(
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
const UNDERSTEER_POSE_STRIDE: usize = 10;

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

/// Spacing of the viewpoints kept from earlier visits (m driven).
const VIEWPOINT_SPACING_M: f64 = 1.0;

/// The vehicle poses (placed with the latest estimate) of the sightings of the passes
/// `passes`, about one per [`VIEWPOINT_SPACING_M`] driven.
fn viewpoints(
    det: &Detections,
    passes: impl Iterator<Item = usize>,
    estimate: Option<&SlamOutput>,
) -> Vec<Viewpoint> {
    let mut poses: Vec<PlanarPose> = passes
        .flat_map(|i| det.passes[i].sightings.iter().map(|s| s.pose))
        .collect();
    poses.sort_by(|a, b| a.distance.total_cmp(&b.distance));
    poses.dedup_by(|b, a| (b.distance - a.distance).abs() < VIEWPOINT_SPACING_M);
    let placed = estimate.map_or_else(|| poses.clone(), |e| e.corrected_track(&poses));
    placed
        .iter()
        .map(|q| Viewpoint {
            at: Vec2::new(q.x, q.y),
            heading: q.theta,
        })
        .collect()
}

/// The landmark among `among` nearest to `q` within [`PASS_GATE_M`].
fn nearest_within(cands: &[Candidate], among: &[usize], q: Vec2) -> Option<usize> {
    among
        .iter()
        .map(|&j| (j, (cands[j].position - q).norm()))
        .filter(|(_, e)| *e <= PASS_GATE_M)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(j, _)| j)
}

/// Lidar-aided odometry: the encoder track corrected by a graph of the local landmarks only —
/// every trunk track and every post pass as a landmark of its own, no association across
/// passes. Within a pass the lidar measures the motion, so the along-alley distance and heading
/// drift shrink before loop closures are looked for. `None` when there is nothing to aid with.
pub fn lidar_aided_odometry(
    det: &Detections,
    odometry: &[PlanarPose],
    cfg: &SlamConfig,
) -> Option<Vec<PlanarPose>> {
    let local = SlamConfig {
        marginal_labels: Some(0..0),
        relative_tolerance: LOCAL_GRAPH_RELATIVE_TOLERANCE,
        ..cfg.clone()
    };
    graph_slam::run(odometry, &local_sightings(det), &local)
        .ok()
        .map(|o| o.corrected_track(odometry))
}

/// Every trunk track and every post pass as a landmark of its own.
fn local_sightings(det: &Detections) -> Vec<graph_slam::Sighting> {
    let labels: Vec<u64> = (0..det.passes.len() as u64).collect();
    let trunk_labels: Vec<u64> = (0..det.trunks.len() as u64)
        .map(|k| TRUNK_LABEL_BASE + k)
        .collect();
    let mut sightings = to_slam(&det.passes, &labels);
    sightings.extend(to_slam(&det.trunks, &trunk_labels));
    sightings
}

/// The detections with every sighting's vehicle pose taken from `track` at its time.
fn reposed(det: &Detections, track: &[PlanarPose]) -> Detections {
    let repose = |p: &Pass| Pass {
        sightings: p
            .sightings
            .iter()
            .map(|s| Sighting {
                pose: crate::registration::pose_at(track, s.stamp).unwrap_or(s.pose),
                ..*s
            })
            .collect(),
        lap: p.lap,
    };
    Detections {
        passes: det.passes.iter().map(repose).collect(),
        trunks: det.trunks.iter().map(repose).collect(),
        glimpses: det.glimpses.iter().map(repose).collect(),
        rejected_passes: det.rejected_passes.iter().map(repose).collect(),
        ..det.clone()
    }
}

/// Maps the detections with graph SLAM over `odometry`: lidar-aided odometry
/// ([`lidar_aided_odometry`]), association across laps on it, then the final graph on the
/// encoder odometry with every sighting labelled; with `straight_rows`, solved once more with
/// the block's straight rows and row-end lines as priors ([`structure_lines`]). `corners` says
/// the outermost post of each side is a corner landmark.
pub fn map_graph(
    det: &Detections,
    odometry: &[PlanarPose],
    tilt: &AttitudeTrack,
    corners: bool,
    straight_rows: bool,
) -> Result<GraphMap, SlamError> {
    let cfg = config();
    let side_slip_gain = if tilt.is_empty() || mean_cross_slope(tilt) < MIN_CROSS_SLOPE_FOR_SLIP {
        0.0
    } else {
        side_slip_gain(det, odometry, tilt, &cfg)
    };
    let slid;
    let odometry = if side_slip_gain != 0.0 {
        slid = with_side_slip(odometry, tilt, side_slip_gain);
        slid.as_slice()
    } else {
        odometry
    };
    let grade_slip_gain = if mean_grade(tilt) < MIN_GRADE_FOR_SLIP {
        0.0
    } else {
        grade_slip_gain(det, odometry, tilt, &cfg)
    };
    let graded;
    let odometry = if grade_slip_gain != 0.0 {
        graded = crate::attitude::with_grade_slip(odometry, tilt, grade_slip_gain);
        graded.as_slice()
    } else {
        odometry
    };
    let aided = lidar_aided_odometry(det, odometry, &cfg);
    let aided_det = aided.as_ref().map(|a| reposed(det, a));
    let (det_a, odo_a) = match (&aided_det, &aided) {
        (Some(d), Some(a)) => (d, a.as_slice()),
        _ => (det, odometry),
    };
    let (labels, glimpse_labels, registered_visits, unregistered_visits) =
        associate(det_a, odo_a, &cfg);
    // The passes and the glimpses that joined a landmark, labelled.
    let mut passes: Vec<Pass> = det.passes.clone();
    let mut labels = labels;
    for (g, l) in det.glimpses.iter().zip(&glimpse_labels) {
        if let Some(l) = *l {
            passes.push(g.clone());
            labels.push(l);
        }
    }
    let trunk_labels: Vec<u64> = (0..det.trunks.len() as u64)
        .map(|k| TRUNK_LABEL_BASE + k)
        .collect();
    let all_sightings = |labels: &[u64]| {
        let mut s = to_slam(&passes, labels);
        s.extend(to_slam(&det.trunks, &trunk_labels));
        s
    };
    let scale = distance_scale(odometry, &all_sightings(&labels), &cfg);
    let odometry = scaled(odometry, scale);
    let mut out = graph_slam::run(&odometry, &all_sightings(&labels), &cfg)?;
    // Two landmarks for one post: merge and optimise again.
    if merge_duplicates(&out, &mut labels) {
        out = graph_slam::run(&odometry, &all_sightings(&labels), &cfg)?;
    }
    let (mut ragged_row_ends, mut curved_rows) = (Vec::new(), Vec::new());
    if straight_rows {
        // On a slope the slip bends the unconstrained rows themselves (`steep`'s by up to
        // 0.33 m), so a bow is judged on level drives only.
        let level = tilt.is_empty()
            || (mean_cross_slope(tilt) < MIN_CROSS_SLOPE_FOR_SLIP
                && mean_grade(tilt) < MIN_GRADE_FOR_SLIP);
        let found = structure_lines(&out, corners, level);
        ragged_row_ends = found.ragged_row_ends;
        curved_rows = found.curved_rows;
        if !found.lines.is_empty() {
            let lined = SlamConfig {
                line_priors: found.lines,
                right_angle_priors: found.right_angles,
                ..cfg.clone()
            };
            out = graph_slam::run(&odometry, &all_sightings(&labels), &lined)?;
        }
    }
    let trunks = out
        .landmarks
        .iter()
        .filter(|l| l.label.is_some_and(|lab| lab >= TRUNK_LABEL_BASE))
        .map(|l| Vec2::new(l.position.x, l.position.y))
        .collect();
    let understeer_gain = understeer_from_headings(&odometry, &out.corrected_track(&odometry))
        .map_or(0.0, |(c, _)| c.clamp(0.0, MAX_UNDERSTEER_GAIN));
    Ok(GraphMap {
        landmarks: to_merged(&out, &passes, &labels),
        trunks,
        registered_visits,
        unregistered_visits,
        distance_scale: scale,
        side_slip_gain,
        grade_slip_gain,
        understeer_gain,
        ragged_row_ends,
        curved_rows,
        report: out.report,
    })
}

/// The block structure of the optimised graph `out` as line priors: the structure of its posts
/// ([`crate::landmark_map::structure`], `corners` as for the map) pairs them into rows; each
/// row's line holds its two end posts and every trunk landmark within [`ROW_LINE_GATE_M`] of
/// the segment between them (extended by [`ROW_LINE_END_MARGIN_M`]) with
/// [`ROW_LINE_SIGMA_M`], and each side's row-end posts (not the corner posts) lie on one line
/// with [`HEADLAND_LINE_SIGMA_M`] when there are at least three of them, the ragged ends
/// ([`on_one_line`]) left out, and, with `judge_bows`, rows that bow ([`row_bow`]) not held
/// straight. With `corners`, each corner landmark's segment to the nearest row-end post stands
/// square to that post's row ([`CORNER_RIGHT_ANGLE_SIGMA_RAD`]), as the paper sets them out.
fn structure_lines(out: &SlamOutput, corners: bool, judge_bows: bool) -> StructureLines {
    let posts: Vec<&graph_slam::Landmark> = out
        .landmarks
        .iter()
        .filter(|l| l.label.is_some_and(|lab| lab < TRUNK_LABEL_BASE))
        .collect();
    let points: Vec<Vec2> = posts
        .iter()
        .map(|l| Vec2::new(l.position.x, l.position.y))
        .collect();
    let Some(st) = crate::landmark_map::structure(&points, Vec2::zeros(), corners) else {
        return StructureLines::default();
    };
    let trunks: Vec<(u64, Vec2)> = out
        .landmarks
        .iter()
        .filter_map(|l| {
            l.label
                .filter(|&lab| lab >= TRUNK_LABEL_BASE)
                .map(|lab| (lab, Vec2::new(l.position.x, l.position.y)))
        })
        .collect();
    let bow_members = if judge_bows {
        let positions: Vec<Vec2> = trunks.iter().map(|t| t.1).collect();
        members_by_row(&points, &st.rows, &positions)
    } else {
        Vec::new()
    };
    let mut curved_rows = Vec::new();
    // Each row's line (rows with a zero length, an unlabelled end post or a bow have none),
    // and the index it gets among the priors.
    let mut row_prior = |r: usize, &(a, b): &(usize, usize)| -> Option<graph_slam::LinePrior> {
        let (pa, pb) = (points[a], points[b]);
        let len = (pb - pa).norm();
        if len < 1e-6 {
            return None;
        }
        if let Some(bow) = bow_members
            .get(r)
            .and_then(|m| row_bow(pa, pb, m))
            .filter(|b| b.abs() > ROW_BOW_GATE_M)
        {
            curved_rows.push(bow);
            return None;
        }
        let u = (pb - pa) / len;
        let mut labels = vec![posts[a].label?, posts[b].label?];
        for (lab, p) in &trunks {
            let d = p - pa;
            let s = u.dot(&d);
            if (u.x * d.y - u.y * d.x).abs() <= ROW_LINE_GATE_M
                && s >= -ROW_LINE_END_MARGIN_M
                && s <= len + ROW_LINE_END_MARGIN_M
            {
                labels.push(*lab);
            }
        }
        Some(graph_slam::LinePrior {
            labels,
            sigma_m: ROW_LINE_SIGMA_M,
        })
    };
    let mut lines: Vec<graph_slam::LinePrior> = Vec::new();
    let row_line: Vec<Option<usize>> = st
        .rows
        .iter()
        .enumerate()
        .map(|(i, r)| {
            row_prior(i, r).map(|l| {
                lines.push(l);
                lines.len() - 1
            })
        })
        .collect();
    let mut ragged = Vec::new();
    for side in [|r: &(usize, usize)| r.0, |r: &(usize, usize)| r.1] {
        let ends: Vec<usize> = st
            .rows
            .iter()
            .map(side)
            .filter(|&i| posts[i].label.is_some())
            .collect();
        let side_points: Vec<Vec2> = ends.iter().map(|&i| points[i]).collect();
        let (kept, off) = on_one_line(&side_points, HEADLAND_LINE_GATE_M);
        ragged.extend(off.iter().map(|&(_, d)| d));
        let labels: Vec<u64> = kept.iter().filter_map(|&k| posts[ends[k]].label).collect();
        if labels.len() >= 3 {
            lines.push(graph_slam::LinePrior {
                labels,
                sigma_m: HEADLAND_LINE_SIGMA_M,
            });
        }
    }
    let right_angles = st
        .corners
        .iter()
        .filter_map(|&c| {
            let (row, end) = st
                .rows
                .iter()
                .enumerate()
                .flat_map(|(r, &(a, b))| [(r, a), (r, b)])
                .min_by(|x, y| {
                    (points[x.1] - points[c])
                        .norm()
                        .total_cmp(&(points[y.1] - points[c]).norm())
                })?;
            Some(graph_slam::RightAnglePrior {
                line: row_line[row]?,
                from: posts[end].label?,
                to: posts[c].label?,
                sigma_rad: CORNER_RIGHT_ANGLE_SIGMA_RAD,
            })
        })
        .collect();
    StructureLines {
        lines,
        right_angles,
        ragged_row_ends: ragged,
        curved_rows,
    }
}

/// Each row's end posts and the trunks nearest its chord (within [`ROW_BOW_MEMBER_GATE_M`],
/// and no further than [`ROW_LINE_END_MARGIN_M`] beyond its ends), for [`row_bow`]; `rows` as
/// pairs of indices into `points`.
pub(crate) fn members_by_row(
    points: &[Vec2],
    rows: &[(usize, usize)],
    trunks: &[Vec2],
) -> Vec<Vec<Vec2>> {
    let chord_distance = |(a, b): (usize, usize), p: Vec2| -> Option<f64> {
        let (pa, pb) = (points[a], points[b]);
        let len = (pb - pa).norm();
        let u = (pb - pa).try_normalize(1e-9)?;
        let d = p - pa;
        let s = u.dot(&d);
        (s >= -ROW_LINE_END_MARGIN_M && s <= len + ROW_LINE_END_MARGIN_M)
            .then(|| (u.x * d.y - u.y * d.x).abs())
    };
    let mut members: Vec<Vec<Vec2>> = rows
        .iter()
        .map(|&(a, b)| vec![points[a], points[b]])
        .collect();
    for p in trunks {
        let nearest = rows
            .iter()
            .enumerate()
            .filter_map(|(r, &row)| chord_distance(row, *p).map(|d| (r, d)))
            .min_by(|x, y| x.1.total_cmp(&y.1));
        if let Some((r, _)) = nearest.filter(|&(_, d)| d <= ROW_BOW_MEMBER_GATE_M) {
            members[r].push(*p);
        }
    }
    members
}

/// The block-structure priors of [`structure_lines`] and what was left out of them.
#[derive(Debug, Default)]
struct StructureLines {
    lines: Vec<graph_slam::LinePrior>,
    right_angles: Vec<graph_slam::RightAnglePrior>,
    /// Distances of the ragged row ends from their side's line (m).
    ragged_row_ends: Vec<f64>,
    /// Bows of the rows not held straight (m).
    curved_rows: Vec<f64>,
}

/// How far the row from `pa` to `pb` bows across at its middle (m, positive to the left of
/// `pa` → `pb`), from its `members` (its end posts and trunks): least squares of their
/// distance from the chord on 1, t and 1 − t² (t from −1 at `pa` to 1 at `pb`), the members
/// further than three [`ROW_LINE_SIGMA_M`] from the fit left out and the fit made again, twice
/// (ground clutter taken for a trunk). `None` unless at least [`ROW_BOW_MIN_MIDDLE`] members
/// are kept in the middle half of the row (|t| ≤ 0.5): a row seen only near its ends, as the
/// inner rows are from the headlands, does not show its bow.
pub fn row_bow(pa: Vec2, pb: Vec2, members: &[Vec2]) -> Option<f64> {
    let len = (pb - pa).norm();
    let u = (pb - pa).try_normalize(1e-9)?;
    let samples: Vec<(f64, f64)> = members
        .iter()
        .map(|p| {
            let d = p - pa;
            (2.0 * u.dot(&d) / len - 1.0, u.x * d.y - u.y * d.x)
        })
        .collect();
    let mut kept: Vec<bool> = vec![true; samples.len()];
    let mut coef = nalgebra::Vector3::zeros();
    for _ in 0..3 {
        let mut ata = nalgebra::Matrix3::zeros();
        let mut atb = nalgebra::Vector3::zeros();
        let mut n = 0;
        for (&(t, y), _) in samples.iter().zip(&kept).filter(|(_, k)| **k) {
            let a = nalgebra::Vector3::new(1.0, t, 1.0 - t * t);
            ata += a * a.transpose();
            atb += a * y;
            n += 1;
        }
        if n < 5 {
            return None;
        }
        coef = ata.try_inverse()? * atb;
        for (k, &(t, y)) in kept.iter_mut().zip(&samples) {
            let fit = coef[0] + coef[1] * t + coef[2] * (1.0 - t * t);
            *k = (y - fit).abs() <= 3.0 * ROW_LINE_SIGMA_M;
        }
    }
    let middle = samples
        .iter()
        .zip(&kept)
        .filter(|(&(t, _), &k)| k && t.abs() <= 0.5)
        .count();
    (middle >= ROW_BOW_MIN_MIDDLE).then_some(coef[2])
}

/// Which of `points` lie on one straight line within `gate` (m): the total-least-squares line
/// is fitted to all of them, the point furthest from it is left out while it is further than
/// `gate`, and the line refitted, down to two points. Returns the indices kept and, for each
/// left out, its index and distance from the final line.
pub fn on_one_line(points: &[Vec2], gate: f64) -> (Vec<usize>, Vec<(usize, f64)>) {
    let mut kept: Vec<usize> = (0..points.len()).collect();
    let mut left_out = Vec::new();
    let line = |kept: &[usize]| {
        let (c, normal) = fit_line(kept.iter().map(|&i| points[i]));
        move |p: Vec2| normal.dot(&(p - c)).abs()
    };
    while kept.len() > 2 {
        let dist = line(&kept);
        let (worst, d) = kept
            .iter()
            .enumerate()
            .map(|(k, &i)| (k, dist(points[i])))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .expect("more than two points kept");
        if d <= gate {
            break;
        }
        left_out.push(kept.remove(worst));
    }
    let dist = line(&kept);
    let left_out = left_out.into_iter().map(|i| (i, dist(points[i]))).collect();
    (kept, left_out)
}

/// The total-least-squares line through `points`: a point on it (their mean) and its unit
/// normal (NaN for no points).
pub fn fit_line(points: impl Iterator<Item = Vec2> + Clone) -> (Vec2, Vec2) {
    let (sum, n) = points
        .clone()
        .fold((Vec2::zeros(), 0usize), |(s, n), p| (s + p, n + 1));
    let c = sum / n as f64;
    let mut m = nalgebra::Matrix2::zeros();
    for p in points {
        m += (p - c) * (p - c).transpose();
    }
    let eig = m.symmetric_eigen();
    let k = usize::from(eig.eigenvalues[1] < eig.eigenvalues[0]);
    (c, eig.eigenvectors.column(k).into())
}

/// Relabels the passes of post landmarks that the optimised graph `out` puts within
/// [`DUPLICATE_RADIUS_M`] of each other with one label (the lower); whether any was merged.
fn merge_duplicates(out: &SlamOutput, labels: &mut [u64]) -> bool {
    let posts: Vec<(u64, Vec2)> = out
        .landmarks
        .iter()
        .filter_map(|l| {
            l.label
                .filter(|&lab| lab < TRUNK_LABEL_BASE)
                .map(|lab| (lab, Vec2::new(l.position.x, l.position.y)))
        })
        .collect();
    let mut into: std::collections::HashMap<u64, u64> = std::collections::HashMap::new();
    for (i, (a, pa)) in posts.iter().enumerate() {
        for (b, pb) in &posts[i + 1..] {
            if (pa - pb).norm() < DUPLICATE_RADIUS_M {
                let (keep, drop) = (*a.min(b), *a.max(b));
                let keep = *into.get(&keep).unwrap_or(&keep);
                into.entry(drop).or_insert(keep);
            }
        }
    }
    for l in labels.iter_mut() {
        if let Some(&k) = into.get(l) {
            *l = k;
        }
    }
    !into.is_empty()
}

/// Cross-lap association of the passes by visit registration (module documentation):
/// labels per pass, the label of each glimpse that confirms a landmark, and the numbers of
/// registered and unregistered visits.
fn associate(
    det: &Detections,
    odometry: &[PlanarPose],
    cfg: &SlamConfig,
) -> (Vec<u64>, Vec<Option<u64>>, usize, usize) {
    let n = det.passes.len();
    let mut labels: Vec<u64> = vec![0; n];
    let mut cands: Vec<Candidate> = Vec::new();
    let mut estimate: Option<SlamOutput> = None;
    let (mut registered_visits, mut unregistered_visits) = (0, 0);
    // Visits: passes in order of distance driven, split at gaps.
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| pass_distance(&det.passes[a]).total_cmp(&pass_distance(&det.passes[b])));
    let mut visits: Vec<Vec<usize>> = Vec::new();
    let mut prev = f64::NEG_INFINITY;
    for &i in &order {
        let d = pass_distance(&det.passes[i]);
        match visits.last_mut() {
            Some(v) if d - prev <= VISIT_GAP_M => v.push(i),
            _ => visits.push(vec![i]),
        }
        prev = d;
    }
    let mut done: Vec<usize> = Vec::with_capacity(n);
    for visit in &visits {
        let start = visit
            .first()
            .map_or(0.0, |&i| pass_distance(&det.passes[i]));
        let points: Vec<Vec2> = visit
            .iter()
            .map(|&i| predicted_mean(&det.passes[i], estimate.as_ref()))
            .collect();
        // Landmarks of earlier laps that this visit could be seeing again.
        let old: Vec<usize> = (0..cands.len())
            .filter(|&j| {
                start - cands[j].last_distance > REVISIT_DISTANCE_M
                    && points
                        .iter()
                        .any(|p| (cands[j].position - p).norm() <= MAX_REGISTRATION_SHIFT_M)
            })
            .collect();
        let targets: Vec<Vec2> = old.iter().map(|&j| cands[j].position).collect();
        let h = if targets.len() >= MIN_REGISTRATION_INLIERS
            && points.len() >= MIN_REGISTRATION_INLIERS
        {
            let earlier = done
                .iter()
                .copied()
                .filter(|&i| old.contains(&(labels[i] as usize)));
            let views = Views {
                earlier: viewpoints(det, earlier, estimate.as_ref()),
                own: viewpoints(det, visit.iter().copied(), estimate.as_ref()),
            };
            register(&points, &targets, &views)
        } else {
            None
        };
        match (h, targets.is_empty()) {
            (Some(_), _) => registered_visits += 1,
            (None, false) => unregistered_visits += 1,
            _ => {}
        }
        // First round: with a registration, the passes it brings onto a revisited landmark;
        // the others wait for the optimisation those loop closures allow.
        let mut pending: Vec<usize> = Vec::new();
        let mut revisited = false;
        match h {
            Some(h) => {
                for (&i, p) in visit.iter().zip(&points) {
                    let q = h.apply(*p);
                    match nearest_within(&cands, &old, q) {
                        Some(j) => {
                            cands[j].last_distance =
                                cands[j].last_distance.max(pass_distance(&det.passes[i]));
                            labels[i] = j as u64;
                            done.push(i);
                            revisited = true;
                        }
                        None => pending.push(i),
                    }
                }
            }
            None => pending.extend(visit.iter().copied()),
        }
        if revisited {
            // Optimise what has been associated so far, so the remaining passes and the next
            // visits are predicted with the correction these loop closures bring.
            let end = visit
                .iter()
                .map(|&i| det.passes[i].last().stamp)
                .max()
                .unwrap_or_default();
            let k = odometry.partition_point(|q| q.stamp <= end);
            let track = &odometry[..(k + 1).min(odometry.len())];
            let passes: Vec<Pass> = done.iter().map(|&i| det.passes[i].clone()).collect();
            let lab: Vec<u64> = done.iter().map(|&i| labels[i]).collect();
            if let Ok(e) = graph_slam::run(track, &to_slam(&passes, &lab), cfg) {
                for l in &e.landmarks {
                    if let Some(c) = l.label.and_then(|j| cands.get_mut(j as usize)) {
                        c.position = Vec2::new(l.position.x, l.position.y);
                    }
                }
                estimate = Some(e);
            }
        }
        // Second round: the remaining passes, placed with the latest estimate, join the nearest
        // landmark within the gate or found a new one.
        for i in pending {
            let q = predicted_mean(&det.passes[i], estimate.as_ref());
            let d = pass_distance(&det.passes[i]);
            let all: Vec<usize> = (0..cands.len()).collect();
            match nearest_within(&cands, &all, q) {
                Some(j) => {
                    cands[j].last_distance = cands[j].last_distance.max(d);
                    labels[i] = j as u64;
                }
                None => {
                    labels[i] = cands.len() as u64;
                    cands.push(Candidate {
                        position: q,
                        last_distance: d,
                    });
                }
            }
            done.push(i);
        }
    }
    // Glimpses, placed with the last estimate, confirm the landmark within the gate, and
    // confirm nothing where a bright object was rejected by shape (a sign's edge can pass for
    // tape on one line).
    let suspects: Vec<Vec2> = det
        .rejected_passes
        .iter()
        .map(|r| predicted_mean(r, estimate.as_ref()))
        .collect();
    let clear_of_suspects = |p: Vec2| suspects.iter().all(|q| (q - p).norm() > SUSPECT_RADIUS_M);
    let glimpsed: Vec<Vec2> = det
        .glimpses
        .iter()
        .map(|g| predicted_mean(g, estimate.as_ref()))
        .collect();
    let all: Vec<usize> = (0..cands.len()).collect();
    let mut glimpse_labels: Vec<Option<u64>> = glimpsed
        .iter()
        .map(|&q| {
            nearest_within(&cands, &all, q)
                .filter(|&j| clear_of_suspects(cands[j].position))
                .map(|j| j as u64)
        })
        .collect();
    found_on_glimpses(
        det,
        &glimpsed,
        &mut glimpse_labels,
        &mut cands,
        clear_of_suspects,
    );
    (
        labels,
        glimpse_labels,
        registered_visits,
        unregistered_visits,
    )
}

/// Founds a landmark where glimpses of two laps agree (module documentation): one scan line
/// is no evidence of a post, but the same place crossed so on laps [`REVISIT_DISTANCE_M`]
/// apart is. The glimpses must agree within [`PASS_GATE_M`], stand clear of every landmark by
/// [`GLIMPSE_FOUNDING_CLEARANCE_M`] (a glimpse placed outside the gate of its post's landmark
/// founds no twin) and of every bright object rejected by shape. Founded landmarks are
/// appended to `cands` and label their glimpses in `labels`.
fn found_on_glimpses(
    det: &Detections,
    glimpsed: &[Vec2],
    labels: &mut [Option<u64>],
    cands: &mut Vec<Candidate>,
    clear_of_suspects: impl Fn(Vec2) -> bool,
) {
    let free: Vec<usize> = (0..glimpsed.len())
        .filter(|&i| {
            labels[i].is_none()
                && clear_of_suspects(glimpsed[i])
                && cands
                    .iter()
                    .all(|c| (c.position - glimpsed[i]).norm() > GLIMPSE_FOUNDING_CLEARANCE_M)
        })
        .collect();
    for (k, &a) in free.iter().enumerate() {
        if labels[a].is_some() {
            continue;
        }
        let da = pass_distance(&det.glimpses[a]);
        let others: Vec<usize> = free[k + 1..]
            .iter()
            .copied()
            .filter(|&b| {
                labels[b].is_none()
                    && (pass_distance(&det.glimpses[b]) - da).abs() > REVISIT_DISTANCE_M
                    && (glimpsed[b] - glimpsed[a]).norm() <= PASS_GATE_M
            })
            .collect();
        if others.is_empty() {
            continue;
        }
        let members: Vec<usize> = std::iter::once(a).chain(others).collect();
        let position = members.iter().map(|&i| glimpsed[i]).sum::<Vec2>() / members.len() as f64;
        let label = cands.len() as u64;
        cands.push(Candidate {
            position,
            last_distance: members
                .iter()
                .map(|&i| pass_distance(&det.glimpses[i]))
                .fold(f64::NEG_INFINITY, f64::max),
        });
        for i in members {
            labels[i] = Some(label);
        }
    }
}

fn to_merged(out: &SlamOutput, passes: &[Pass], labels: &[u64]) -> Vec<Merged> {
    out.landmarks
        .iter()
        .filter(|l| l.label.is_some_and(|lab| lab < TRUNK_LABEL_BASE))
        .map(|l| {
            let pass_distances: Vec<f64> = passes
                .iter()
                .zip(labels)
                .filter(|(_, &lab)| Some(lab) == l.label)
                .map(|(p, _)| pass_distance(p))
                .collect();
            let c = l.covariance;
            let p: Vector2<f64> = l.position;
            Merged {
                position: Vec2::new(p.x, p.y),
                covariance: [c[(0, 0)], 0.5 * (c[(0, 1)] + c[(1, 0)]), c[(1, 1)]],
                sightings: l.sightings,
                passes: pass_distances.len(),
                pass_distances,
                role: LandmarkRole::Unknown,
                side: None,
                row: None,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_s_bow_is_fitted_through_its_members_and_clutter_is_left_out() {
        // A 100 m row turned 30°, trunks every 1.2 m bowing 0.3 m to the left at the middle,
        // with ±3 cm of scatter and two clutter clusters 0.8 m off.
        let u = Vec2::new(30f64.to_radians().cos(), 30f64.to_radians().sin());
        let left = Vec2::new(-u.y, u.x);
        let (pa, pb) = (Vec2::new(5.0, 2.0), Vec2::new(5.0, 2.0) + u * 100.0);
        let row = |bow: f64| -> Vec<Vec2> {
            let mut m = vec![pa, pb];
            for k in 1..83 {
                let s = 1.2 * k as f64;
                let t = s / 50.0 - 1.0;
                let scatter = 0.03 * ((k * 7) % 5) as f64 / 2.0 - 0.03;
                m.push(pa + u * s + left * (bow * (1.0 - t * t) + scatter));
            }
            m.push(pa + u * 30.0 + left * 0.8);
            m.push(pa + u * 70.0 - left * 0.8);
            m
        };
        let bow = row_bow(pa, pb, &row(0.3)).unwrap();
        assert!((bow - 0.3).abs() < 0.01, "{bow}");
        let straight = row_bow(pa, pb, &row(0.0)).unwrap();
        assert!(straight.abs() < 0.01, "{straight}");
        let right = row_bow(pb, pa, &row(0.3)).unwrap();
        assert!(
            (right + 0.3).abs() < 0.01,
            "seen from the other end it bows right: {right}"
        );
        assert_eq!(row_bow(pa, pb, &row(0.3)[..4]), None);
        // Seen only within 20 m of its ends, as an inner row from the headlands: not judged.
        let ends_only: Vec<Vec2> = row(0.3)
            .into_iter()
            .filter(|p| {
                let s = u.dot(&(p - pa));
                !(20.0..=80.0).contains(&s)
            })
            .collect();
        assert_eq!(row_bow(pa, pb, &ends_only), None);
    }

    #[test]
    fn ragged_row_ends_are_left_off_their_side_s_line() {
        // Eight row ends 5 m apart on a line turned 3°, within ±2 cm of it, except row 2's,
        // 0.6 m out, and row 5's, 0.2 m in.
        let dir = Vec2::new(3f64.to_radians().sin(), 3f64.to_radians().cos());
        let normal = Vec2::new(dir.y, -dir.x);
        let scatter = [0.01, -0.02, 0.6, 0.0, 0.02, -0.2, -0.01, 0.015];
        let side: Vec<Vec2> = scatter
            .iter()
            .enumerate()
            .map(|(r, &e)| Vec2::new(3.0, -1.0) + dir * (5.0 * r as f64) + normal * e)
            .collect();
        let (kept, off) = on_one_line(&side, HEADLAND_LINE_GATE_M);
        assert_eq!(kept, vec![0, 1, 3, 4, 6, 7]);
        let off_rows: Vec<usize> = off.iter().map(|&(i, _)| i).collect();
        assert_eq!(off_rows, vec![2, 5]);
        assert!(
            (off[0].1 - 0.6).abs() < 0.03 && (off[1].1 - 0.2).abs() < 0.03,
            "{off:?}"
        );
        // A straight side keeps every post; two points are always a line.
        let straight: Vec<Vec2> = side
            .iter()
            .enumerate()
            .map(|(r, p)| p - normal * scatter[r] * f64::from(u8::from(scatter[r].abs() > 0.1)))
            .collect();
        assert_eq!(on_one_line(&straight, HEADLAND_LINE_GATE_M).0.len(), 8);
        assert_eq!(on_one_line(&side[1..3], HEADLAND_LINE_GATE_M).0, vec![0, 1]);
    }

    /// Odometry of two laps around a 40 m × 20 m loop with corners of radius 4 m, at 1.5 m/s
    /// on the straights and 1 m/s in the corners, one pose every 20 ms.
    fn rounded_loop() -> Vec<PlanarPose> {
        let (mut x, mut y, mut th, mut s, mut t) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0u64);
        let mut out = vec![PlanarPose {
            stamp: orchard_core::Stamp(0),
            x,
            y,
            theta: th,
            distance: 0.0,
        }];
        let mut drive = |len: f64, radius: Option<f64>, v: f64, out: &mut Vec<PlanarPose>| {
            let ds = v * 0.02;
            for _ in 0..(len / ds).round() as usize {
                let dth = radius.map_or(0.0, |r| -ds / r);
                x += ds * (th + 0.5 * dth).cos();
                y += ds * (th + 0.5 * dth).sin();
                th += dth;
                s += ds;
                t += 20_000_000;
                out.push(PlanarPose {
                    stamp: orchard_core::Stamp(t),
                    x,
                    y,
                    theta: th,
                    distance: s,
                });
            }
        };
        for _ in 0..2 {
            for len in [40.0, 20.0, 40.0, 20.0] {
                drive(len, None, 1.5, &mut out);
                drive(0.5 * std::f64::consts::PI * 4.0, Some(4.0), 1.0, &mut out);
            }
        }
        out
    }

    #[test]
    fn understeer_and_steering_offset_are_told_apart_from_the_headings() {
        let odometry = rounded_loop();
        // The true track turns less in the corners (c = 0.008) and drifts 0.3 mrad/m.
        let (c, b) = (0.008, 3e-4);
        let corrected: Vec<PlanarPose> = crate::odometry::with_understeer(&odometry, c)
            .into_iter()
            .map(|p| PlanarPose {
                theta: p.theta + b * p.distance,
                ..p
            })
            .collect();
        let (c_est, b_est) = understeer_from_headings(&odometry, &corrected).unwrap();
        assert!((c_est - c).abs() < 0.05 * c, "c {c_est} (true {c})");
        assert!((b_est - b).abs() < 0.05 * b, "b {b_est} (true {b})");
        // The odometry itself shows neither.
        let (c0, b0) = understeer_from_headings(&odometry, &odometry).unwrap();
        assert!(c0.abs() < 1e-9 && b0.abs() < 1e-12);
        // A straight drive cannot tell understeer apart: no estimate.
        let straight: Vec<PlanarPose> = odometry
            .iter()
            .map(|p| PlanarPose { theta: 0.0, ..*p })
            .collect();
        assert!(understeer_from_headings(&straight, &straight).is_none());
    }

    /// A headland: posts every 5 m along x.
    fn side(n: usize, x0: f64) -> Vec<Vec2> {
        (0..n)
            .map(|i| Vec2::new(x0 + 5.0 * i as f64, -4.0))
            .collect()
    }

    fn moved(pts: &[Vec2], h: &Similarity) -> Vec<Vec2> {
        pts.iter().map(|p| h.apply(*p)).collect()
    }

    /// Every seen point is brought within 5 cm of its true position by `h`.
    fn assert_registered_onto(h: &Similarity, seen: &[Vec2], truth: &[Vec2]) {
        for (p, t) in seen.iter().zip(truth) {
            assert!(
                (h.apply(*p) - t).norm() < 0.05,
                "{:?} vs {t:?}",
                h.apply(*p)
            );
        }
    }

    #[test]
    fn a_drifted_headland_is_registered_to_its_first_visit() {
        // Second visit: the same posts plus the end post the first visit missed, seen with
        // 1.5 m and 2.5° of drift.
        let first = side(7, 3.0);
        let truth_second = side(8, -2.0);
        let drift = Similarity::rigid(0.044, Vec2::new(-1.5, -0.6));
        let seen = moved(&truth_second, &drift);
        let h = register(&seen, &first, &Views::default()).expect("registered");
        assert_registered_onto(&h, &seen[1..], &truth_second[1..]);
    }

    #[test]
    fn half_spacing_drift_is_ambiguous() {
        // Known failure: with the end post seen on one visit only, shifting by the drift or by
        // the drift minus one spacing matches equally many posts; past half the spacing the
        // smaller (wrong) displacement wins: here the second visit is placed 2.7 m ahead, and it
        // is pulled 2.3 m further instead of 2.7 m back.
        let first = side(7, 3.0);
        let truth_second = side(8, -2.0);
        let drift = Similarity::rigid(0.0, Vec2::new(2.7, 0.0));
        let seen = moved(&truth_second, &drift);
        let h = register(&seen, &first, &Views::default()).expect("registered");
        let shift = h.apply(seen[1]) - seen[1];
        assert!((shift.x - (5.0 - 2.7)).abs() < 0.05, "{shift:?}");
    }

    #[test]
    fn negative_evidence_breaks_the_half_spacing_tie() {
        // As above with 7 m of drift: shifting back 7 m (right) or 2 m (wrong) both match the
        // 7 posts of the first visit. The first visit drove along the headland from x = 0 to
        // 35 looking ahead: the wrong shift puts the last post at x = 38, in its view, where it
        // saw nothing; the right one puts the first post at x = -2, behind where it started.
        let first = side(7, 3.0);
        let truth_second = side(8, -2.0);
        let seen = moved(&truth_second, &Similarity::rigid(0.0, Vec2::new(7.0, 0.0)));
        let views: Vec<Viewpoint> = (0..=35)
            .map(|x| Viewpoint {
                at: Vec2::new(x as f64, -8.0),
                heading: 0.0,
            })
            .collect();
        let blind = register(&seen, &first, &Views::default()).expect("registered");
        assert!(
            (blind.apply(seen[0]) - seen[0] - Vec2::new(-2.0, 0.0)).norm() < 0.05,
            "without views the smaller shift wins"
        );
        let h = register(
            &seen,
            &first,
            &Views {
                earlier: views,
                own: Vec::new(),
            },
        )
        .expect("registered");
        assert_registered_onto(&h, &seen, &truth_second);
    }

    #[test]
    fn an_earlier_post_this_visit_should_have_seen_breaks_the_tie() {
        // The earlier lap mapped 8 posts (x = -2 to 33). This visit, the drive's last, sees the
        // first 5 of them (to x = 18) from the poses x = -12 to 3 and stops, 5.3 m of drift
        // ahead of the truth. Shifting back 5.3 m (right) or 0.3 m (wrong, one post over) both
        // match 5 posts. The wrong shift puts the earlier lap's first post at x = -2 in front
        // of this visit's first poses, which saw nothing there; the right one leaves the posts
        // the visit did not see beyond the 15 m view of its last pose.
        let first = side(8, -2.0);
        let truth_second = side(5, -2.0);
        let drift = Similarity::rigid(0.0, Vec2::new(5.3, 0.0));
        let seen = moved(&truth_second, &drift);
        let own: Vec<Viewpoint> = (-12..=3)
            .map(|x| Viewpoint {
                at: drift.apply(Vec2::new(x as f64, -8.0)),
                heading: 0.0,
            })
            .collect();
        let blind = register(&seen, &first, &Views::default()).expect("registered");
        assert!(
            (blind.apply(seen[0]) - seen[0] - Vec2::new(-0.3, 0.0)).norm() < 0.05,
            "without its own views the smaller shift wins"
        );
        let views = Views {
            earlier: Vec::new(),
            own,
        };
        let h = register(&seen, &first, &views).expect("registered");
        assert_registered_onto(&h, &seen, &truth_second);
    }

    #[test]
    fn too_few_common_posts_are_not_registered() {
        let first = side(2, 3.0);
        assert!(register(&side(2, 3.3), &first, &Views::default()).is_none());
        assert!(
            register(&side(5, 60.0), &side(5, 3.0), &Views::default()).is_none(),
            "beyond the largest shift"
        );
    }
    /// An optimised graph's landmarks: posts labelled from 0, trunks from [`TRUNK_LABEL_BASE`].
    fn output(posts: &[Vec2], trunks: &[Vec2]) -> SlamOutput {
        let landmark = |(id, (p, label)): (usize, (&Vec2, u64))| graph_slam::Landmark {
            id,
            position: *p,
            covariance: nalgebra::Matrix2::identity() * 1e-4,
            sightings: 10,
            label: Some(label),
        };
        let labelled = posts
            .iter()
            .zip(0..)
            .chain(trunks.iter().zip(TRUNK_LABEL_BASE..));
        SlamOutput {
            keyframes: Vec::new(),
            landmarks: labelled.enumerate().map(landmark).collect(),
            associations: Vec::new(),
            report: Default::default(),
        }
    }

    #[test]
    fn structure_lines_hold_each_rows_posts_and_trunks_and_each_sides_row_ends() {
        // Four rows 5 m apart along x from 0 to 50 m, a trunk every 2 m (a metre in from each
        // post), one trunk 1 m off its row and one 4 m beyond an end post.
        let ys = [0.0, 5.0, 10.0, 15.0];
        let posts: Vec<Vec2> = ys
            .iter()
            .map(|&y| Vec2::new(0.0, y))
            .chain(ys.iter().map(|&y| Vec2::new(50.0, y)))
            .collect();
        let mut trunks: Vec<Vec2> = ys
            .iter()
            .flat_map(|&y| (0..25).map(move |k| Vec2::new(1.0 + 2.0 * k as f64, y + 0.03)))
            .collect();
        trunks.push(Vec2::new(20.0, 6.0));
        trunks.push(Vec2::new(54.0, 10.0));
        let found = structure_lines(&output(&posts, &trunks), false, true);
        let lines = found.lines;
        assert!(
            found.right_angles.is_empty(),
            "no corner landmarks, no right angles"
        );
        assert!(found.ragged_row_ends.is_empty() && found.curved_rows.is_empty());
        assert_eq!(lines.len(), 4 + 2, "a line per row and per side");
        for (r, line) in lines[..4].iter().enumerate() {
            assert_eq!(line.sigma_m, ROW_LINE_SIGMA_M);
            let mut expect: Vec<u64> = vec![r as u64, 4 + r as u64];
            expect.extend((0..25).map(|k| TRUNK_LABEL_BASE + 25 * r as u64 + k));
            let mut got = line.labels.clone();
            got.sort_unstable();
            assert_eq!(got, expect, "row {r}");
        }
        let sides: Vec<Vec<u64>> = lines[4..]
            .iter()
            .map(|l| {
                let mut v = l.labels.clone();
                v.sort_unstable();
                v
            })
            .collect();
        assert_eq!(sides, vec![vec![0, 1, 2, 3], vec![4, 5, 6, 7]]);
        assert!(lines[4..]
            .iter()
            .all(|l| l.sigma_m == HEADLAND_LINE_SIGMA_M));
        // Row 1 ends 2 m further out: its row keeps its line, its end post is off the end
        // side's.
        let mut ragged_posts = posts.clone();
        ragged_posts[5].x += 2.0;
        let found = structure_lines(&output(&ragged_posts, &trunks), false, true);
        let (lines, ragged) = (found.lines, found.ragged_row_ends);
        assert_eq!(lines.len(), 4 + 2);
        assert!(lines[1].labels.contains(&5), "{:?}", lines[1].labels);
        let mut end_side = lines[5].labels.clone();
        end_side.sort_unstable();
        assert_eq!(end_side, vec![4, 6, 7]);
        assert_eq!(ragged.len(), 1);
        assert!((ragged[0] - 2.0).abs() < 1e-9, "{ragged:?}");
        // Row 2 bows 0.4 m at its middle (its trunks on a parabola through its posts): it is
        // not held straight; the others are.
        let bowed: Vec<Vec2> = trunks
            .iter()
            .map(|p| {
                if (p.y - 10.03).abs() < 1e-9 {
                    let t = p.x / 25.0 - 1.0;
                    Vec2::new(p.x, p.y + 0.4 * (1.0 - t * t))
                } else {
                    *p
                }
            })
            .collect();
        let found = structure_lines(&output(&posts, &bowed), false, true);
        assert_eq!(found.lines.len(), 3 + 2);
        assert!(
            found.lines[..3].iter().all(|l| !l.labels.contains(&2)),
            "row lines"
        );
        assert_eq!(found.curved_rows.len(), 1);
        assert!(
            (found.curved_rows[0] - 0.4).abs() < 0.02,
            "{:?}",
            found.curved_rows
        );
        // On a slope the bow is not judged: every row is held straight.
        let found = structure_lines(&output(&posts, &bowed), false, false);
        assert_eq!(found.lines.len(), 4 + 2);
        assert!(found.curved_rows.is_empty());
        // No two sides, no structure: no lines.
        assert!(structure_lines(&output(&posts[..1], &trunks), false, true)
            .lines
            .is_empty());
    }

    /// A glimpse of the post at `p`: one sighting 3 m to the vehicle's left, `s` metres into
    /// the drive.
    fn glimpse(p: Vec2, s: f64) -> Pass {
        let stamp = orchard_core::Stamp((s * 1e9) as u64);
        Pass {
            sightings: vec![Sighting {
                stamp,
                pose: PlanarPose {
                    stamp,
                    x: p.x,
                    y: p.y - 3.0,
                    theta: 0.0,
                    distance: s,
                },
                range: 3.0,
                bearing: std::f64::consts::FRAC_PI_2,
            }],
            lap: 0,
        }
    }

    #[test]
    fn glimpses_of_two_laps_at_one_place_found_a_landmark() {
        let post = Vec2::new(5.0, -4.0);
        let det = Detections {
            glimpses: vec![
                glimpse(post, 10.0),
                glimpse(Vec2::new(20.0, -4.0), 12.0),
                glimpse(post + Vec2::new(0.2, 0.1), 250.0),
                // Beside a landmark already found: its post glimpsed outside the gate.
                glimpse(Vec2::new(40.8, -4.0), 30.0),
                glimpse(Vec2::new(40.9, -4.0), 270.0),
                // Where a sign was rejected by shape.
                glimpse(Vec2::new(60.0, -4.0), 40.0),
                glimpse(Vec2::new(60.1, -4.0), 280.0),
                // Twice on one lap.
                glimpse(Vec2::new(80.0, -4.0), 50.0),
                glimpse(Vec2::new(80.0, -4.0), 52.0),
            ],
            ..Detections::default()
        };
        let glimpsed: Vec<Vec2> = det
            .glimpses
            .iter()
            .map(|g| predicted_mean(g, None))
            .collect();
        let mut cands = vec![Candidate {
            position: Vec2::new(40.0, -4.0),
            last_distance: 260.0,
        }];
        let mut labels = vec![None; glimpsed.len()];
        let sign = Vec2::new(60.5, -4.0);
        found_on_glimpses(&det, &glimpsed, &mut labels, &mut cands, |p| {
            (p - sign).norm() > SUSPECT_RADIUS_M
        });
        assert_eq!(cands.len(), 2, "one landmark founded");
        assert!((cands[1].position - Vec2::new(5.1, -3.95)).norm() < 1e-9);
        assert_eq!(cands[1].last_distance, 250.0);
        assert_eq!(
            labels,
            [Some(1), None, Some(1), None, None, None, None, None, None]
        );
    }
}
