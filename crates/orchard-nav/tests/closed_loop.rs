//! The autopilot driving the simulated vehicle in closed loop (`orchard_sim::run_closed_loop`)
//! on a small block: 5 tree rows of 30 m, 5 m apart (4 lanes, joined by skip-row turns), 8 m
//! headlands, nominal noise. The block map
//! is built from the world's true post positions (with a 2 cm mapping σ in the map's
//! covariances, positions exact), not by a simulated mapping drive; the map frame is the world
//! frame.

use orchard_core::{Stamp, Vec2};
use orchard_io::map::{
    ellipse_of, BlockFrame, BlockMap, LandmarkRole, MapLandmark, MapRow, Provenance, Side,
};
use orchard_io::ros::{JointState, LaserScan, TFMessage};
use orchard_nav::autopilot::{Autopilot, AutopilotConfig, PilotCommand, PilotEvent};
use orchard_nav::localization::PoseEstimate;
use orchard_sim::{run_closed_loop, ClosedLoopOptions, Control, EndReason, EstimatedPose};
use orchard_world::world::{LandmarkKind, RowEnd};
use orchard_world::World;

/// 5 rows × 30 m.
const WORLD: &str = r#"
name = "closed-loop-nav"
seed = 7
[block]
rows = 5
row_length_m = 30.0
row_spacing_m = 5.0
headland_m = 8.0
[noise]
profile = "nominal"
"#;

/// Mapping σ written into the map (m).
const MAP_SIGMA_M: f64 = 0.02;

fn world(text: &str) -> World {
    World::build(orchard_world::parse(text, "test").unwrap()).unwrap()
}

/// The block map of the world's row-end posts, in the world frame.
fn truth_map(w: &World) -> BlockMap {
    let mut m = BlockMap::new(
        BlockFrame {
            origin_odom_m: [0.0, 0.0],
            heading_odom_rad: 0.0,
            origin_landmark: None,
        },
        Provenance {
            bag: "truth".into(),
            method: "truth".into(),
            software: "test".into(),
            parameters: Default::default(),
        },
    );
    let cov = [MAP_SIGMA_M * MAP_SIGMA_M, 0.0, MAP_SIGMA_M * MAP_SIGMA_M];
    let mut ends: Vec<(usize, Option<usize>, Option<usize>)> =
        (0..w.config.block.rows).map(|r| (r, None, None)).collect();
    for l in &w.landmarks {
        let LandmarkKind::RowEnd { row, end } = l.kind else {
            continue;
        };
        let side = match end {
            RowEnd::Start => {
                ends[row].1 = Some(l.id);
                Side::Start
            }
            RowEnd::End => {
                ends[row].2 = Some(l.id);
                Side::End
            }
        };
        m.landmarks.push(MapLandmark {
            id: l.id,
            position_m: l.world,
            position_odom_m: l.world,
            covariance_m2: cov,
            sigma: ellipse_of(cov),
            role: LandmarkRole::RowEnd,
            side: Some(side),
            row: Some(row),
            sightings: 10,
            passes: 2,
        });
    }
    let heading = w.config.block.heading_deg.to_radians();
    for (index, s, e) in ends {
        let (s, e) = (s.unwrap(), e.unwrap());
        let length_m = (Vec2::from(w.landmarks[e].world) - Vec2::from(w.landmarks[s].world)).norm();
        m.rows.push(MapRow {
            index,
            start_landmark: s,
            end_landmark: e,
            direction_rad: heading,
            length_m,
            bow_m: 0.0,
        });
    }
    m
}

/// The nav autopilot seen through the simulator's trait.
struct Adapter(Autopilot);

impl orchard_sim::Autopilot for Adapter {
    fn on_static_tf(&mut self, msg: &TFMessage) {
        self.0.on_static_tf(msg)
    }
    fn on_joint_states(&mut self, msg: &JointState) {
        self.0.on_joint_states(msg)
    }
    fn on_motor(&mut self, msg: &JointState) {
        self.0.on_motor(msg)
    }
    fn on_scan(&mut self, msg: &LaserScan) {
        self.0.on_scan(msg)
    }
    fn control(&mut self, stamp: Stamp) -> Control {
        match self.0.control(stamp) {
            PilotCommand::Drive {
                speed_m_s,
                steer_rad,
            } => Control::Drive {
                speed_m_s,
                steer_rad,
            },
            PilotCommand::Stop { reason } => Control::Stop { reason },
            PilotCommand::Done => Control::Done,
        }
    }
    fn estimate(&self) -> Option<EstimatedPose> {
        self.0.estimate().map(|e| EstimatedPose {
            stamp: e.stamp,
            x: e.x,
            y: e.y,
            yaw: e.yaw,
            covariance: e.covariance_row_major(),
        })
    }
}

/// Start: rear axle 5 m before the row-end line of the route's first lane, on its centre line,
/// facing along it.
fn start(w: &World, cfg: &AutopilotConfig) -> [f64; 3] {
    let lanes = orchard_nav::lanes_from_map(&truth_map(w)).unwrap();
    let route = orchard_nav::plan_coverage(&lanes, &cfg.vehicle, &cfg.coverage).unwrap();
    let b = &w.config.block;
    let first = route.order[0] as f64;
    let p = w.to_world(Vec2::new(
        -b.post_offset_m - 5.0,
        (first + 0.5) * b.row_spacing_m,
    ));
    [p.x, p.y, b.heading_deg.to_radians()]
}

fn pilot(w: &World, cfg: AutopilotConfig) -> Autopilot {
    let [x, y, yaw] = start(w, &cfg);
    Autopilot::new(
        &truth_map(w),
        cfg,
        PoseEstimate::new(x + 0.05, y - 0.05, yaw + 0.005, 0.1, 0.01),
    )
    .unwrap()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Lane index whose centre line the truth position is on (within 1 m), inside the rows.
fn lane_of(w: &World, p: Vec2) -> Option<usize> {
    let b = &w.config.block;
    let q = w.to_block(p);
    let i = ((q.y - 0.5 * b.row_spacing_m) / b.row_spacing_m).round();
    let in_lane =
        i >= 0.0 && (i as usize) + 1 < b.rows && (q.y - (i + 0.5) * b.row_spacing_m).abs() < 1.0;
    in_lane.then_some(i as usize)
}

#[test]
fn drives_every_lane_of_a_small_block() {
    let w = world(WORLD);
    let cfg = AutopilotConfig::new(w.config.block.headland_m);
    let opts = ClosedLoopOptions {
        max_sim_s: 400.0,
        ..ClosedLoopOptions::new(&w, start(&w, &cfg))
    };
    let mut ad = Adapter(pilot(&w, cfg));
    let report = run_closed_loop(&w, &opts, &mut ad, &mut |_| {}).unwrap();
    let ap = &ad.0;
    for e in ap.events() {
        println!("{e:?}");
    }
    println!(
        "end {:?}, {:.1} s simulated, {:.1} m, {} collisions, min clearance {:.2} m",
        report.end,
        report.sim_seconds,
        report.distance_m,
        report.collisions,
        report.min_clearance_m
    );
    println!("timing: {}", ap.timing());
    assert_eq!(report.end, EndReason::Done, "{:?}", report.end);
    assert_eq!(report.collisions, 0, "{:?}", report.collision_events);
    // Every lane entered, by the autopilot's account and by the truth.
    let lanes = w.config.block.rows - 1;
    let entered: Vec<usize> = ap
        .events()
        .iter()
        .filter_map(|e| {
            if let PilotEvent::RowEntered { lane, .. } = e {
                Some(*lane)
            } else {
                None
            }
        })
        .collect();
    let mut sorted = entered.clone();
    sorted.sort();
    assert_eq!(
        sorted,
        (0..lanes).collect::<Vec<_>>(),
        "entered {entered:?}"
    );
    let completed = ap
        .events()
        .iter()
        .filter(|e| matches!(e, PilotEvent::RowCompleted { .. }))
        .count();
    assert_eq!(completed, lanes);
    let b = &w.config.block;
    for lane in 0..lanes {
        let mid = report.truth.iter().any(|t| {
            let q = w.to_block(Vec2::new(t.x, t.y));
            lane_of(&w, Vec2::new(t.x, t.y)) == Some(lane)
                && (q.x - 0.5 * b.row_length_m).abs() < 1.0
        });
        assert!(mid, "the truth never passed the middle of lane {lane}");
    }
    // Lateral localization error inside the rows.
    let mut lateral = Vec::new();
    let mut along = Vec::new();
    for e in &report.estimates {
        let k = report.truth.partition_point(|t| t.stamp.0 <= e.stamp.0);
        let Some(t) = report.truth.get(k.saturating_sub(1)) else {
            continue;
        };
        if e.stamp.0.abs_diff(t.stamp.0) > 10_000_000 {
            continue;
        }
        // Truth moved on by at most 10 ms; project it to the estimate's instant.
        let dt = (e.stamp.0 as f64 - t.stamp.0 as f64) * 1e-9;
        let tp = Vec2::new(
            t.x + t.speed * dt * t.yaw.cos(),
            t.y + t.speed * dt * t.yaw.sin(),
        );
        let q = w.to_block(tp);
        if lane_of(&w, tp).is_none() || q.x < 0.0 || q.x > b.row_length_m {
            continue;
        }
        let d = w.to_block(Vec2::new(e.x, e.y)) - q;
        lateral.push(d.y.abs());
        along.push(d.x.abs());
    }
    let (lat, lon) = (median(lateral.clone()), median(along.clone()));
    let lat_max = lateral.iter().cloned().fold(0.0, f64::max);
    println!("in rows: lateral error median {:.3} m (max {:.3}), longitudinal median {:.3} m over {} estimates", lat, lat_max, lon, lateral.len());
    assert!(lat <= 0.05, "lateral median {lat}");
    assert!(lon <= 0.30, "longitudinal median {lon}");
}

/// Runs the default autopilot on `w` with the map of `mapped` (the block as it was mapped).
fn run(w: &World, mapped: &World) -> (orchard_sim::ClosedLoopReport, Autopilot) {
    let cfg = AutopilotConfig::new(w.config.block.headland_m);
    let opts = ClosedLoopOptions {
        max_sim_s: 400.0,
        ..ClosedLoopOptions::new(w, start(mapped, &cfg))
    };
    let [x, y, yaw] = start(mapped, &cfg);
    let ap = Autopilot::new(
        &truth_map(mapped),
        cfg,
        PoseEstimate::new(x, y, yaw, 0.1, 0.01),
    )
    .unwrap();
    let mut ad = Adapter(ap);
    let report = run_closed_loop(w, &opts, &mut ad, &mut |_| {}).unwrap();
    (report, ad.0)
}

#[test]
fn stops_for_a_person_in_the_second_lane() {
    // The route drives lanes 1, 3, 0, 2 (lane 3 toward −x): a person stands in the middle of
    // lane 3.
    let text = format!("{WORLD}\n[[obstacles]]\nkind = \"person\"\nposition_m = [15.0, 17.6]\n");
    let (w, mapped) = (world(&text), world(WORLD));
    let (report, ap) = run(&w, &mapped);
    println!(
        "end {:?}, min clearance {:.2} m, stopped at x = {:.2}",
        report.end,
        report.min_clearance_m,
        report.truth.last().unwrap().x
    );
    let EndReason::Stopped { reason } = &report.end else {
        panic!("{:?}", report.end)
    };
    assert!(
        reason.starts_with("obstacle in the driving corridor"),
        "{reason}"
    );
    assert_eq!(report.collisions, 0);
    let last = report.truth.last().unwrap();
    let gap = (last.x - 15.0) - 0.25 - ap.config().vehicle.front_overhang_m;
    assert!(
        gap > 0.5 && (last.y - 17.5).abs() < 0.5,
        "stopped {gap:.2} m short of the person, at y {:.2}",
        last.y
    );
    assert!(ap
        .events()
        .iter()
        .any(|e| matches!(e, PilotEvent::RowEntered { lane: 3, .. })));
    assert!(!ap
        .events()
        .iter()
        .any(|e| matches!(e, PilotEvent::RowCompleted { lane: 3, .. })));
}

#[test]
fn a_fallen_post_is_reported_and_the_block_still_driven() {
    // The end-side post of tree row 2 (between lanes 1 and 2) is gone since the block was mapped.
    let text = WORLD.replace(
        "[noise]",
        "[landmarks]\nmissing = [{ row = 2, end = \"end\" }]\n[noise]",
    );
    let (w, mapped) = (world(&text), world(WORLD));
    let (report, ap) = run(&w, &mapped);
    let gone = mapped
        .landmarks
        .iter()
        .find(|l| {
            matches!(
                l.kind,
                LandmarkKind::RowEnd {
                    row: 2,
                    end: RowEnd::End
                }
            )
        })
        .unwrap()
        .id;
    let missing: Vec<usize> = ap
        .events()
        .iter()
        .filter_map(|e| {
            if let PilotEvent::PostMissing { landmark, .. } = e {
                Some(*landmark)
            } else {
                None
            }
        })
        .collect();
    println!("end {:?}, missing posts reported {missing:?}", report.end);
    assert_eq!(report.end, EndReason::Done);
    assert_eq!(report.collisions, 0);
    assert!(
        missing.contains(&gone),
        "post {gone} reported missing: {missing:?}"
    );
}
