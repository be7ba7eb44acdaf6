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
//! a metre longer than its neighbours is mapped where it stands. On a level drive a block
//! where one row bows ([`row_bow`], [`ROW_BOW_GATE_M`]) has no row held straight: planted rows
//! bow alike, and a lane's heading drift adds to the bow of the rows seen from it on one side
//! and takes it from those on the other (0.3 m rows measured 0.12-0.41 m), so a gate per row
//! held some curved rows straight, and with them bent their neighbours; on a slope the slip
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

mod slip;
mod structure;
mod visits;

pub use slip::understeer_from_headings;
use slip::*;
pub(crate) use structure::members_by_row;
use structure::*;
pub use structure::{fit_line, is_curved_block, on_one_line, row_bow};
use visits::*;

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
/// fitted through them ([`row_bow`]), makes the block curved, and no row is held straight
/// (module docs, "Block structure prior"): held to a line, a row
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
    /// The bows of the rows seen in their middle when one bows past [`ROW_BOW_GATE_M`] and no
    /// row is held straight (m); empty for a block of straight rows.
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
        // Row 2 bows 0.4 m at its middle (its trunks on a parabola through its posts): the
        // block is curved, and no row is held straight, the straight ones neither.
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
        assert_eq!(found.lines.len(), 2, "the two sides' lines only");
        assert!(found
            .lines
            .iter()
            .all(|l| l.sigma_m == HEADLAND_LINE_SIGMA_M));
        let bows = &found.curved_rows;
        assert_eq!(bows.len(), 4, "{bows:?}");
        assert!((bows[2] - 0.4).abs() < 0.02, "{bows:?}");
        assert!([0, 1, 3].iter().all(|&r| bows[r].abs() < 0.02), "{bows:?}");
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
