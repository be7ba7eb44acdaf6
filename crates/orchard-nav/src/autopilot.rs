//! The autonomy stack that drives a mapped block in closed loop: the first paper's
//! "Autonomous Navigation" (localization on the taped row-end posts and the tree rows, row
//! following with pure pursuit at a 1.5 m look-ahead) over the route of its "Path Generation
//! and Turning" (row following segments joined by end-of-row turns).
//!
//! Pipeline, per input:
//! 1. `/vehicle/joint_states` (drive-wheel angle, steering angle): Δs = Δφ·r and the mean α of
//!    the period; on a grade scaled by cos(pitch)·(1 + g·tan(pitch)) (levelled onto the
//!    map's horizontal as the mapping levels its odometry, and grade slip: less ground than
//!    the wheel turned uphill, more downhill, pitch positive nose down), then, on the row legs
//!    where no trunk fix of the map's (or of those learned on the drive) came within the last
//!    [`TRUNK_FIX_GAP_M`] driven, corrected by the trunk odometry (`trunk_odometry`: the encoder scale
//!    and along error estimated from the trunks beside the lane) →
//!    [`EkfLocalizer::predict_with_side_slip`] with the along-track noise of that estimate
//!    and the side slip −k·Δs·tan(roll) towards the low side of a cross slope (`inputs`).
//!    The gains g and k are the ones the graph method estimated when it mapped the block (the
//!    map's provenance; `orchard_mapping::attitude` has the models),
//!    the roll and pitch the trunks show (`tilt`). The raw increments dead-reckon a short
//!    odometry track that scan lines are projected in;
//! 2. `/lidar/scan`, each line: projected with the motor angle interpolated between
//!    `/lidar/motor` readings and the pose at each beam's instant, and levelled with the tilt
//!    (`scan`); tape-like bright blobs → range-bearing sightings →
//!    [`EkfLocalizer::update_landmarks`], one group per line; trunks in the low band (the
//!    mapping's per-line detector) → the tilt (`tilt`: pairs of cuts of one trunk), then,
//!    screened against the lane's row lines (`trunk_screen`: off-row cuts of canopy or ground
//!    dropped, a line mostly made of them dropped whole), the trunk odometry and
//!    [`EkfLocalizer::update_trunks`] against the map's trunks and those learned on the drive;
//! 3. the row band points of the last second (`row_window`) → `detect_rows` every few lines
//!    → [`EkfLocalizer::update_row`] inside the lanes;
//! 4. the coverage route with its speed profile (`plan`), followed by pure pursuit on the
//!    EKF pose (`control`);
//! 5. safety (`safety`): stop when localization is lost, when an obstacle the map does not
//!    explain is in the corridor ahead, when both posts of a row end are missing and the pose
//!    along the lane is too uncertain, when a row entry misses the lane, and when inputs stop
//!    or are bad;
//! 6. bookkeeping: events, route progress, per-stage timing (`report`).
//!
//! With `use_map = false` (the perception-only variant) no sighting is associated with a map
//! post or trunk: the rows keep the vehicle in its lane, and a tape-like sighting near a row end places
//! the row-end line ahead (one update along the lane, gated by χ²₁(0.99)) — the map supplies the
//! lane geometry only. The row detector losing both sides is not used as the row end: the
//! rotating scanner's plane leaves the band of one side or the other for part of every half
//! turn, inside the rows too.
//!
//! Known failure cases: no global localization (a start pose far from the truth is not
//! recovered: the gates reject everything and the health goes `Lost`, which stops the vehicle);
//! the corridor check reads a hump ahead as an obstacle (`safety`).

mod config;
mod control;
mod inputs;
mod plan;
mod report;
mod row_window;
mod safety;
mod scan;
mod tilt;
mod trunk_odometry;
mod trunk_screen;

use std::time::Instant;

use cpu_time::ThreadTime;
use nalgebra::Isometry3;
use orchard_core::{Stamp, Vec2};
use orchard_io::map::BlockMap;
use orchard_io::ros::{JointState, LaserScan, TFMessage};

pub use config::{AutopilotConfig, EncoderConfig, PerceptionConfig, SafetyConfig};
pub use plan::{Leg, LegKind};
pub use report::{CycleTiming, PilotCommand, PilotEvent, PoseReport, RouteProgress, StageTiming};
pub use trunk_odometry::{ScaleEstimate, TrunkOdometryConfig, TRUNK_FIX_GAP_M};

use crate::coverage::{lanes_from_map, CoverageRoute, Lane};
use crate::localization::{chi2_99, EkfLocalizer, Health, PoseEstimate, Sighting};
use crate::path::PathPoint;
use inputs::{joint_position, MotorTrack, OdomTrack};
use plan::Plan;
use row_window::RowWindow;
use safety::{Blocked, MapGeometry, ObstacleMonitor, PostMonitor};
use scan::{Bands, LineProcessor};
use tilt::OnlineTilt;
use trunk_odometry::TrunkOdometry;

/// Largest plausible wheel speed from one encoder increment (m/s); beyond it the reading is a
/// glitch and the odometry re-bases on it.
const MAX_PLAUSIBLE_SPEED_MPS: f64 = 10.0;
/// σ of the row-end line placed by a post sighting in the perception-only variant (m).
const ROW_END_SIGMA_M: f64 = 0.1;
/// A perception-only post sighting is near a row end when within this of the end line along
/// the lane and of a tree-row line across it (m).
const ROW_END_GATE_M: [f64; 2] = [2.0, 0.7];

/// Smallest factor the grade slip model scales an encoder increment by (a grade of 1.5 at the
/// largest gain the config accepts): beyond it the model is not the ground.
const MIN_GRADE_SCALE: f64 = 0.5;

/// The horizontal distance the map sees per metre the drive wheel counts at `pitch` (rad,
/// positive nose down) with the grade-slip gain `g`: cos(pitch)·(1 + g·tan pitch), the slip
/// factor kept at [`MIN_GRADE_SCALE`] or more.
fn map_distance_scale(g: f64, pitch: f64) -> f64 {
    pitch.cos() * orchard_mapping::attitude::grade_slip_factor(g, pitch).max(MIN_GRADE_SCALE)
}

/// The slip gains the predict uses (`orchard_mapping::attitude`, "Side slip" and "Grade slip").
#[derive(Debug, Clone, Copy)]
struct SlipGains {
    side: f64,
    grade: f64,
}

/// A slip gain: the configured one, else the map's provenance `key` (what the graph method
/// estimated when it mapped the block) when it is in [0, 1], else 0.
fn slip_gain(configured: Option<f64>, map: &BlockMap, key: &str) -> f64 {
    configured
        .or_else(|| map.provenance.parameters.get(key).and_then(|v| v.as_f64()))
        .filter(|k| k.is_finite() && (0.0..=1.0).contains(k))
        .unwrap_or(0.0)
}

/// Why an autopilot could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AutopilotError {
    /// A configuration field is out of range.
    #[error("{0}")]
    Config(String),
    /// The map has no lanes or the localizer refused it.
    #[error("map: {0}")]
    Map(String),
    /// No route could be planned from the start pose.
    #[error("route: {0}")]
    Route(String),
}

/// Per row leg: what has happened.
#[derive(Debug, Clone, Copy, Default)]
struct RowState {
    attempted: bool,
    entered: bool,
    failed: bool,
    completed: bool,
}

/// Inputs seen and refused.
#[derive(Debug, Clone, Default)]
struct InputState {
    mount: Option<Isometry3<f64>>,
    last_encoder_ns: Option<u64>,
    last_scan_ns: Option<u64>,
    first_control_ns: Option<u64>,
    bad_messages: usize,
    last_bad: Option<String>,
}

/// The autonomy stack (module docs).
#[derive(Debug)]
pub struct Autopilot {
    cfg: AutopilotConfig,
    lanes: Vec<Lane>,
    geo: MapGeometry,
    loc: EkfLocalizer,
    odom: OdomTrack,
    motor: MotorTrack,
    lines: LineProcessor,
    trunks: TrunkOdometry,
    /// Distance driven since the last trunk update that corrected the pose (m).
    since_trunk_fix_m: f64,
    tilt: OnlineTilt,
    slip: SlipGains,
    window: RowWindow,
    obstacles: ObstacleMonitor,
    posts: PostMonitor,
    plan: Plan,
    track_index: usize,
    rows: Vec<RowState>,
    inputs: InputState,
    speed_mps: f64,
    line_count: u64,
    blocked: Option<(u64, Blocked)>,
    clear_since_ns: Option<u64>,
    latched: Option<String>,
    stopped_reason: Option<String>,
    done: bool,
    events: Vec<PilotEvent>,
    timing: CycleTiming,
}

impl Autopilot {
    /// An autopilot on `map` starting from `start` (block frame, with its 1-σ covariance): the
    /// coverage route of the map's lanes is planned from there.
    pub fn new(
        map: &BlockMap,
        config: AutopilotConfig,
        start: PoseEstimate,
    ) -> Result<Self, AutopilotError> {
        config.validate().map_err(AutopilotError::Config)?;
        let lanes = lanes_from_map(map).map_err(|e| AutopilotError::Map(e.to_string()))?;
        let loc = EkfLocalizer::new(map, config.localization.clone(), start)
            .map_err(|e| AutopilotError::Map(e.to_string()))?;
        let plan = Plan::new(&lanes, &config, &start).map_err(AutopilotError::Route)?;
        let rows = vec![RowState::default(); plan.legs.len()];
        Ok(Autopilot {
            geo: MapGeometry::new(map),
            lanes,
            loc,
            odom: OdomTrack::default(),
            motor: MotorTrack::default(),
            lines: LineProcessor::default(),
            trunks: TrunkOdometry::new(),
            since_trunk_fix_m: f64::INFINITY,
            tilt: OnlineTilt::default(),
            slip: SlipGains {
                side: slip_gain(config.side_slip_gain, map, "side_slip_gain"),
                grade: slip_gain(config.grade_slip_gain, map, "grade_slip_gain"),
            },
            window: RowWindow::default(),
            obstacles: ObstacleMonitor::default(),
            posts: PostMonitor::default(),
            plan,
            track_index: 0,
            rows,
            inputs: InputState::default(),
            speed_mps: 0.0,
            line_count: 0,
            blocked: None,
            clear_since_ns: None,
            latched: None,
            stopped_reason: None,
            done: false,
            events: Vec::new(),
            timing: CycleTiming::default(),
            cfg: config,
        })
    }

    /// The settings.
    pub fn config(&self) -> &AutopilotConfig {
        &self.cfg
    }

    /// The coverage route (without the approach and the run-out).
    pub fn route(&self) -> &CoverageRoute {
        &self.plan.route
    }

    /// The whole driven route sampled (approach, coverage route, run-out), arc length
    /// continuous: what the controller tracks.
    pub fn route_samples(&self) -> &[PathPoint] {
        &self.plan.samples
    }

    /// The legs of the driven route: approach, rows and turns, run-out.
    pub fn legs(&self) -> &[Leg] {
        &self.plan.legs
    }

    /// Events so far, in order.
    pub fn events(&self) -> &[PilotEvent] {
        &self.events
    }

    /// Per-stage timing so far.
    pub fn timing(&self) -> &CycleTiming {
        &self.timing
    }

    /// The encoder scale estimated from the trunks of the current lane, if any.
    pub fn scale_estimate(&self) -> Option<ScaleEstimate> {
        self.trunks.estimate()
    }

    /// The encoder's along error since the current lane frame was set, estimated from the
    /// trunks, and its 1-σ (m).
    pub fn along_error(&self) -> (f64, f64) {
        self.trunks.along_error()
    }

    /// The localizer's health.
    pub fn health(&self) -> Health {
        self.loc.health()
    }

    /// The current pose estimate, once an encoder reading has arrived.
    pub fn estimate(&self) -> Option<PoseReport> {
        let t = self.inputs.last_encoder_ns?;
        let e = self.loc.estimate();
        let c = e.covariance;
        Some(PoseReport {
            stamp: Stamp(t),
            x: e.x,
            y: e.y,
            yaw: e.theta,
            covariance: [
                [c[(0, 0)], c[(0, 1)], c[(0, 2)]],
                [c[(1, 0)], c[(1, 1)], c[(1, 2)]],
                [c[(2, 0)], c[(2, 1)], c[(2, 2)]],
            ],
        })
    }

    fn bad(&mut self, what: String) {
        self.inputs.bad_messages += 1;
        self.inputs.last_bad = Some(what);
    }

    fn check_health(&mut self) {
        if let Health::Lost { reason } = self.loc.health() {
            self.latch(format!("localization lost: {reason}"));
        }
    }

    fn latch(&mut self, reason: String) {
        if self.latched.is_none() {
            self.latched = Some(reason);
        }
    }

    /// `/tf_static`: takes base_link → lidar_mount; other transforms are ignored.
    pub fn on_static_tf(&mut self, msg: &TFMessage) {
        if let Some(m) = inputs::lidar_mount(msg) {
            self.inputs.mount = Some(m);
        } else if msg
            .transforms
            .iter()
            .any(|t| t.child_frame_id == orchard_core::frames::LIDAR_MOUNT)
        {
            self.bad("the /tf_static base_link → lidar_mount transform is not finite or its quaternion is zero".into());
        }
    }

    /// `/vehicle/joint_states`: one encoder reading → EKF predict.
    pub fn on_joint_states(&mut self, msg: &JointState) {
        let t0 = Instant::now();
        self.joint_states(msg);
        self.timing.localization.add(t0.elapsed());
    }

    fn joint_states(&mut self, msg: &JointState) {
        let Some(t) = inputs::header_stamp(&msg.header) else {
            return self.bad(format!(
                "joint_states stamp out of range: {:?}",
                msg.header.stamp
            ));
        };
        let e = &self.cfg.encoders;
        let (wheel, steer) = match (
            joint_position(msg, &e.wheel_joint),
            joint_position(msg, &e.steer_joint),
        ) {
            (Ok(w), Ok(s)) => (w, s),
            (Err(why), _) | (_, Err(why)) => {
                return self.bad(format!("joint_states at {} ns: {why}", t.0))
            }
        };
        if steer.abs() >= std::f64::consts::FRAC_PI_2 {
            return self.bad(format!(
                "joint_states at {} ns: steering angle {steer:.3} rad is not below π/2",
                t.0
            ));
        }
        let (r, l) = (e.wheel_radius_m, self.cfg.vehicle.wheelbase_m);
        let inc = match self.odom.push(t.0, wheel, steer, r, l) {
            Ok(inc) => inc,
            Err(why) => return self.bad(format!("joint_states: {why}")),
        };
        self.inputs.last_encoder_ns = Some(t.0);
        let Some(inc) = inc else { return };
        if inc.distance_m.abs()
            > MAX_PLAUSIBLE_SPEED_MPS * inc.dt_s
                + std::f64::consts::TAU * r / e.wheel_ticks_per_rev as f64
        {
            let why = format!("joint_states at {} ns: wheel moved {:.3} m in {:.3} s, faster than {MAX_PLAUSIBLE_SPEED_MPS} m/s; increment ignored", t.0, inc.distance_m, inc.dt_s);
            self.odom.undo_last();
            return self.bad(why);
        }
        // Grade slip and levelling: uphill the wheel turns more than the ground passes,
        // downhill less, and the wheel counts along the ground where the map is horizontal:
        // ds = ds_enc·cos(pitch)·(1 + g·tan pitch), with the pitch the trunks show (module
        // docs). The mapping levels its odometry the same way before it estimates g.
        let tilt = self.tilt.tilt();
        let scale = tilt.map_or(1.0, |(_, pitch)| map_distance_scale(self.slip.grade, pitch));
        let inc = inputs::Increment {
            distance_m: inc.distance_m * scale,
            ..inc
        };
        let heading = self.loc.estimate().theta + 0.5 * inc.steer_rad * inc.distance_m / l;
        // The trunk odometry runs along the lanes only: in the headland the posts are in view,
        // and the trunks there are the rows' first trees, seen across the rows from humped
        // ground (on `steep` seed 7 they moved the estimate 0.27 m along the headland).
        let c = if self.on_row_leg() {
            // Where the map's trunks fix the pose along the lane, the trunk chain's per-burst
            // steps only add their errors (`TrunkOdometryConfig::with_map_trunks`); between
            // inner rows not yet learned there are none, and the chain is all that measures
            // the slip.
            let odo = &self.cfg.trunk_odometry;
            let cfg = TrunkOdometryConfig {
                enabled: odo.corrects(self.since_trunk_fix_m),
                ..odo.clone()
            };
            self.trunks.drive(
                inc.distance_m,
                heading,
                inc.steer_rad * inc.distance_m / l,
                inc.steer_rad,
                &cfg,
                self.cfg.localization.distance_var_per_m,
            )
        } else {
            self.trunks.pause();
            trunk_odometry::Correction::uncorrected(
                inc.distance_m,
                self.cfg.localization.distance_var_per_m,
            )
        };
        let ds = c.distance_m;
        self.since_trunk_fix_m += ds.abs();
        // Side slip towards the low side of a cross slope: −k·ds·tan(roll) (module docs).
        let lateral = tilt.map_or(0.0, |(roll, _)| -self.slip.side * ds.abs() * roll.tan());
        if let Err(err) =
            self.loc
                .predict_with_side_slip(ds, inc.steer_rad, c.distance_var_per_m, lateral)
        {
            return self.bad(format!("joint_states at {} ns: {err}", t.0));
        }
        self.speed_mps = ds / inc.dt_s.max(1e-6);
        let est = self.loc.estimate();
        if self.cfg.use_map {
            for (id, d) in
                self.posts
                    .drive(est.position(), est.theta, ds, &self.geo, &self.cfg.safety)
            {
                self.events.push(PilotEvent::PostMissing {
                    stamp: t,
                    landmark: id,
                    expected_over_m: d,
                });
                self.check_row_end_posts(id);
            }
        }
        self.check_health();
    }

    /// When post `id` is missing together with its partner at the same row end of the lane
    /// being entered or left, stops if the position along the lane is too uncertain.
    fn check_row_end_posts(&mut self, id: usize) {
        let Some(lane) = self.current_lane() else {
            return;
        };
        let Some(pair) = self.row_end_pair(lane, id) else {
            return;
        };
        if !pair.iter().all(|&p| self.posts.missing(p)) {
            return;
        }
        let est = self.loc.estimate();
        let dir = self.lanes[lane].direction();
        let along = est.sigma_along_across(dir).longitudinal_m;
        let max = self.cfg.safety.max_sigma_without_posts_m;
        if along > max {
            self.latch(format!(
                "map inconsistent with what is seen: both posts {} and {} of lane {lane}'s row end were expected in view and not seen, and the position 1-sigma along the lane is {along:.2} m (limit {max:.2} m), {:.1} m since the last fix",
                pair[0],
                pair[1],
                self.loc.distance_since_fix_m()
            ));
        }
    }

    /// Whether the vehicle is on a row leg of the route.
    fn on_row_leg(&self) -> bool {
        let s = self.plan.samples.get(self.track_index).map_or(0.0, |p| p.s);
        self.plan
            .legs
            .get(self.plan.leg_at(s))
            .is_some_and(|l| matches!(l.kind, LegKind::Row { .. }))
    }

    /// The lane of the current row leg, or of the next one.
    fn current_lane(&self) -> Option<usize> {
        let s = self.plan.samples.get(self.track_index).map_or(0.0, |p| p.s);
        let k = self.plan.leg_at(s);
        self.plan.legs[k..]
            .iter()
            .find_map(|l| match l.kind {
                LegKind::Row { lane, .. } => Some(lane),
                _ => None,
            })
            .or_else(|| {
                self.plan.legs.iter().rev().find_map(|l| match l.kind {
                    LegKind::Row { lane, .. } => Some(lane),
                    _ => None,
                })
            })
    }

    /// The two posts at the row end of `lane` that includes post `id`.
    fn row_end_pair(&self, lane: usize, id: usize) -> Option<[usize; 2]> {
        let l = &self.lanes[lane];
        let near = |p: Vec2| (p - l.start).norm() < (p - l.end).norm();
        let pos = self.geo.landmark(id)?;
        let at_start = near(pos);
        let (a, b) = self.lane_posts(lane)?;
        let pair = if at_start { a } else { b };
        pair.contains(&id).then_some(pair)
    }

    /// Posts of `lane`: (start pair, end pair).
    fn lane_posts(&self, lane: usize) -> Option<([usize; 2], [usize; 2])> {
        let ends = self.lanes.get(lane)?;
        let nearest = |p: Vec2| {
            let mut v: Vec<(usize, f64)> = self
                .geo
                .landmarks()
                .map(|(id, q)| (id, (q - p).norm()))
                .collect();
            v.sort_by(|a, b| a.1.total_cmp(&b.1));
            (v.len() >= 2).then(|| [v[0].0, v[1].0])
        };
        Some((nearest(ends.start)?, nearest(ends.end)?))
    }

    /// `/lidar/motor`: the motor angle at a sync pulse.
    pub fn on_motor(&mut self, msg: &JointState) {
        let Some(t) = inputs::header_stamp(&msg.header) else {
            return self.bad(format!("motor stamp out of range: {:?}", msg.header.stamp));
        };
        let a = if msg.name.is_empty() && msg.position.len() == 1 {
            Ok(msg.position[0]).and_then(|v: f64| {
                if v.is_finite() {
                    Ok(v)
                } else {
                    Err(format!("motor position is not finite: {v}"))
                }
            })
        } else {
            joint_position(msg, &self.cfg.encoders.motor_joint)
        };
        match a.and_then(|a| self.motor.push(t.0, a)) {
            Ok(()) => {}
            Err(why) => self.bad(format!("motor at {} ns: {why}", t.0)),
        }
    }

    /// `/lidar/scan`: one scan line → sightings, row window, obstacle check.
    pub fn on_scan(&mut self, msg: &LaserScan) {
        let stamp = match scan::check_scan(msg) {
            Ok(s) => s,
            Err(why) => return self.bad(why),
        };
        let Some(mount) = self.inputs.mount else {
            return;
        };
        let t0 = Instant::now();
        let c0 = ThreadTime::try_now().ok();
        let line = scan::line_ref(msg, stamp);
        let bands = Bands {
            row: self.cfg.perception.row_band_m,
            obstacle: self.cfg.safety.obstacle_band_m,
        };
        let tilt = if self.cfg.perception.level_returns {
            self.tilt.tilt()
        } else {
            None
        };
        let Some(res) = self
            .lines
            .process(&line, &mount, &self.motor, &self.odom, bands, tilt)
        else {
            return;
        };
        let Some(now) = self.odom.latest() else {
            return;
        };
        self.tilt
            .push_line(Stamp(res.end_ns), now.theta, &res.trunks);
        self.inputs.last_scan_ns = Some(res.end_ns);
        self.line_count += 1;
        let span = (self.cfg.perception.row_window_s * 1e9) as u64;
        self.window.push(res.end_ns, res.row_points, span);
        let detection = if self
            .line_count
            .is_multiple_of(self.cfg.perception.row_every_lines as u64)
        {
            self.window
                .detect(
                    &now,
                    &self.cfg.perception.rows,
                    self.cfg.perception.row_max_points,
                )
                .ok()
        } else {
            None
        };
        let perception = t0.elapsed();
        let t1 = Instant::now();
        let est = self.loc.estimate();
        // The sightings beside the lane off its row lines (canopy, ground) are dropped, and a
        // line mostly made of them is dropped whole (module `trunk_screen`).
        let local: Vec<(Vec2, Vec2)> = res
            .trunk_axes
            .iter()
            .map(|(a, o)| (now.local(*a), now.local(*o)))
            .collect();
        let axes: Vec<Vec2> = local.iter().map(|(a, _)| *a).collect();
        let keep = match self.loc.row_line_offsets(&axes) {
            Some(offsets) => trunk_screen::screen(&offsets),
            None => Some(vec![true; axes.len()]),
        };
        let kept = |k: &[bool]| -> Vec<(Vec2, Vec2)> {
            local
                .iter()
                .zip(k)
                .filter(|(_, &k)| k)
                .map(|(a, _)| *a)
                .collect()
        };
        let screened = keep.as_deref().map(kept).unwrap_or_default();
        self.trunks
            .push_line(screened.iter().copied(), est.heading_sigma_rad());
        if self.cfg.use_map && !screened.is_empty() {
            let axes: Vec<Vec2> = screened.iter().map(|(a, _)| *a).collect();
            match self.loc.update_trunks(&axes) {
                Ok(u) if u.applied => self.since_trunk_fix_m = 0.0,
                Ok(_) => {}
                Err(e) => self.bad(format!("trunks at {} ns: {e}", stamp.0)),
            }
        }
        if self.cfg.use_map {
            let sightings: Vec<Sighting> = res
                .posts
                .iter()
                .map(|q| scan::range_bearing(&now, *q))
                .map(|(r, b)| Sighting {
                    range_m: r,
                    bearing_rad: b,
                })
                .filter(|s| s.range_m > 0.0)
                .collect();
            if !sightings.is_empty() {
                match self.loc.update_landmarks(&sightings) {
                    Ok(u) => u.used.iter().for_each(|a| self.posts.seen(a.landmark)),
                    Err(e) => self.bad(format!("scan at {} ns: {e}", stamp.0)),
                }
            }
        } else {
            for q in &res.posts {
                let l = now.local(*q);
                self.row_end_fix(l, Stamp(res.end_ns));
            }
        }
        if let Some(d) = detection {
            if let Err(e) = self.loc.update_row(&(&d).into()) {
                self.bad(format!("row detection at {} ns: {e}", stamp.0));
            }
        }
        self.check_health();
        let localization = t1.elapsed();
        let t2 = Instant::now();
        let est = self.loc.estimate();
        let iso = orchard_core::Iso2::new(est.position(), est.theta);
        let pts = res
            .obstacle_points
            .iter()
            .map(|(q, z)| ((iso * nalgebra::Point2::from(now.local(*q))).coords, *z));
        let half = 0.5 * self.cfg.vehicle.width_m + self.cfg.safety.corridor_margin_m;
        let s_now = self.plan.samples.get(self.track_index).map_or(0.0, |p| p.s);
        let from = self.track_index;
        let blocked = self.obstacles.push_line(
            pts,
            &self.plan.samples[from..],
            s_now + self.cfg.vehicle.front_overhang_m,
            half,
            &self.geo,
            &self.cfg.safety,
        );
        match blocked {
            Some(b) => {
                self.blocked = Some((res.end_ns, b));
                self.clear_since_ns = None;
            }
            None if self.blocked.is_some() && self.clear_since_ns.is_none() => {
                self.clear_since_ns = Some(res.end_ns)
            }
            None => {}
        }
        let perception = perception + t2.elapsed();
        self.timing.perception.add(perception);
        self.timing.localization.add(localization);
        self.timing.add_scan_line(perception + localization);
        if let Some(d) = c0.and_then(|c| c.try_elapsed().ok()) {
            self.timing.scan_line_cpu.add(d);
        }
    }

    /// Perception-only variant: a tape-like sighting at `l` (vehicle frame) near a row end of
    /// the current lane places that row-end line (module docs).
    fn row_end_fix(&mut self, l: Vec2, stamp: Stamp) {
        let Some(lane) = self.current_lane() else {
            return;
        };
        let ln = self.lanes[lane];
        let est = self.loc.estimate();
        let (s, c) = est.theta.sin_cos();
        let b = est.position() + Vec2::new(c * l.x - s * l.y, s * l.x + c * l.y);
        let u = ln.direction();
        let n = Vec2::new(-u.y, u.x);
        for e in [ln.start, ln.end] {
            let (along, across) = (u.dot(&(b - e)), n.dot(&(b - e)));
            if along.abs() > ROW_END_GATE_M[0]
                || (across.abs() - 0.5 * ln.width_m).abs() > ROW_END_GATE_M[1]
            {
                continue;
            }
            // h = u·(p + R(θ)·l − e), H = (u_x, u_y, u·R'(θ)·l).
            let dr = Vec2::new(-s * l.x - c * l.y, c * l.x - s * l.y);
            let h = nalgebra::RowVector3::new(u.x, u.y, u.dot(&dr));
            let p = est.covariance;
            let var = ROW_END_SIGMA_M * ROW_END_SIGMA_M;
            let sv = (h * p * h.transpose())[0] + var;
            let nu = -along;
            if nu * nu / sv > chi2_99(1) {
                continue;
            }
            let k = p * h.transpose() / sv;
            let ikh = nalgebra::Matrix3::identity() - k * h;
            let pn = ikh * p * ikh.transpose() + k * k.transpose() * var;
            let dx = k * nu;
            let fixed = PoseEstimate {
                x: est.x + dx[0],
                y: est.y + dx[1],
                theta: est.theta + dx[2],
                covariance: 0.5 * (pn + pn.transpose()),
            };
            if self.loc.health().is_lost() || self.loc.reinitialize(fixed).is_err() {
                return;
            }
            self.events.push(PilotEvent::RowEndFix {
                stamp,
                lane,
                correction_m: u.dot(&Vec2::new(dx[0], dx[1])),
            });
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::map_distance_scale;

    #[test]
    fn the_wheel_distance_is_levelled_and_corrected_for_the_grade_slip() {
        let p = 10f64.to_radians();
        // Level ground: the wheel's count is the map's distance.
        assert_eq!(map_distance_scale(0.3, 0.0), 1.0);
        // Without slip only the levelling: 1.5 % shorter on a 10° grade either way.
        assert!((map_distance_scale(0.0, p) - p.cos()).abs() < 1e-12);
        assert!((map_distance_scale(0.0, -p) - p.cos()).abs() < 1e-12);
        // Downhill (nose down) the ground runs ahead of the wheel, uphill behind it.
        let down = map_distance_scale(0.3, p);
        let up = map_distance_scale(0.3, -p);
        assert!(
            (down - p.cos() * (1.0 + 0.3 * p.tan())).abs() < 1e-12,
            "{down}"
        );
        assert!((up - p.cos() * (1.0 - 0.3 * p.tan())).abs() < 1e-12, "{up}");
        // A grade beyond the model is held at its smallest factor.
        let steep: f64 = 1.2;
        assert!(
            (map_distance_scale(1.0, -steep) - steep.cos() * super::MIN_GRADE_SCALE).abs() < 1e-12
        );
    }
}
