//! Visual odometry on frames the simulator's camera renders from known poses: the tracked
//! camera poses against the true ones, with no bag in between.

use nalgebra::{Isometry3, Vector3};
use orchard_sim::camera::{Intrinsics, RgbdCamera, HEIGHT, WIDTH};
use orchard_sim::lidar::mount_isometry;
use orchard_vision::camera::Pinhole;
use orchard_vision::image::GrayImage;
use orchard_vision::odometry::{RgbdImage, TrackState, VisualOdometry, VoParams};

fn frames_along(
    world: &orchard_world::World,
    poses: &[Isometry3<f64>],
) -> (RgbdCamera, Vec<RgbdImage>) {
    let mount = mount_isometry(&world.config.vehicle.camera_mount);
    let cam = RgbdCamera::new(mount, Intrinsics::d455(WIDTH, HEIGHT), 15.0, 3);
    let frames = poses
        .iter()
        .enumerate()
        .map(|(k, body)| {
            let f = cam.render(k as u64, body, &world.scene);
            RgbdImage {
                gray: GrayImage::new(WIDTH as usize, HEIGHT as usize, f.gray).unwrap(),
                depth_m: f.depth_mm.iter().map(|&d| d as f32 * 1e-3).collect(),
            }
        })
        .collect();
    (cam, frames)
}

fn pinhole_of(cam: &RgbdCamera) -> Pinhole {
    let i = cam.intrinsics;
    Pinhole {
        fx: i.fx,
        fy: i.fy,
        cx: i.cx,
        cy: i.cy,
        width: i.width as usize,
        height: i.height as usize,
    }
}

#[test]
fn tracking_along_an_alley_follows_the_true_camera() {
    let world = orchard_world::load("plot", None).unwrap();
    let lm = &world.landmarks[0];
    // Down the alley between the two rows, 8 cm a frame with a slow turn.
    let poses: Vec<Isometry3<f64>> = (0..60)
        .map(|k| {
            let s = k as f64 * 0.08;
            let (x, y) = (lm.world[0] - 2.0 + s, lm.world[1] + 1.5 + 0.02 * s * s);
            let z = world.scene.terrain().height(orchard_core::Vec2::new(x, y));
            Isometry3::new(Vector3::new(x, y, z), Vector3::z() * (0.04 * s))
        })
        .collect();
    let (cam, frames) = frames_along(&world, &poses);
    let pinhole = pinhole_of(&cam);
    let start = poses[0] * cam.mount;
    let mut vo = VisualOdometry::new(pinhole, VoParams::default(), start);
    let mut worst: f64 = 0.0;
    let mut step_err = Vec::new();
    let mut prev: Option<(Isometry3<f64>, Isometry3<f64>)> = None;
    for (frame, body) in frames.iter().zip(&poses) {
        let r = vo.track(frame);
        assert_ne!(r.state, TrackState::Lost);
        let truth = body * cam.mount;
        worst = worst.max((r.t_wc.translation.vector - truth.translation.vector).norm());
        if let Some((pe, pt)) = prev {
            let de = pe.inverse() * r.t_wc;
            let dt = pt.inverse() * truth;
            step_err.push((de.translation.vector - dt.translation.vector).norm());
        }
        prev = Some((r.t_wc, truth));
    }
    let mean_step = step_err.iter().sum::<f64>() / step_err.len() as f64;
    eprintln!("worst {worst:.4} m, mean step error {mean_step:.4} m");
    assert!(mean_step < 0.01, "mean frame-to-frame error {mean_step} m");
    assert!(worst < 0.1, "worst position error {worst} m over 4.7 m");
}

fn keyframe_of(frame: &RgbdImage) -> (orchard_vision::orb::Features, Vec<Option<f64>>) {
    let f = orchard_vision::orb::extract(&frame.gray, &orchard_vision::orb::OrbParams::default());
    let depths = f
        .keypoints
        .iter()
        .map(|k| {
            let z = frame.depth_m[k.y.round() as usize * frame.gray.width + k.x.round() as usize]
                as f64;
            (0.4..8.0).contains(&z).then_some(z)
        })
        .collect();
    (f, depths)
}

#[test]
fn loop_check_recovers_the_relative_pose_of_a_revisit_and_refuses_another_place() {
    use orchard_vision::loop_closure::{verify, VerifyParams};
    use orchard_vision::odometry::KeyframeView;
    let world = orchard_world::load("plot", None).unwrap();
    let lm = &world.landmarks[0];
    let at = |dx: f64, dy: f64, yaw_deg: f64| {
        let (x, y) = (lm.world[0] + dx, lm.world[1] + dy);
        let z = world.scene.terrain().height(orchard_core::Vec2::new(x, y));
        Isometry3::new(Vector3::new(x, y, z), Vector3::z() * yaw_deg.to_radians())
    };
    // The same place seen again 0.25 m to the side and turned 8°, and a place across the plot.
    let poses = [
        at(-1.0, 1.5, 0.0),
        at(-0.9, 1.75, 8.0),
        at(8.0, -1.5, 180.0),
    ];
    let (cam, frames) = frames_along(&world, &poses);
    let pinhole = pinhole_of(&cam);
    let kfs: Vec<_> = frames.iter().map(keyframe_of).collect();
    let view = |k: usize| KeyframeView {
        t_wc: Isometry3::identity(),
        features: &kfs[k].0,
        depths: &kfs[k].1,
    };
    let found =
        verify(&pinhole, &view(0), &view(1), &VerifyParams::default()).expect("revisit verified");
    let truth = (poses[0] * cam.mount).inverse() * (poses[1] * cam.mount);
    let err = truth.inverse() * found.t_candidate_current;
    assert!(
        err.translation.vector.norm() < 0.03,
        "{} m",
        err.translation.vector.norm()
    );
    assert!(
        err.rotation.angle().to_degrees() < 0.5,
        "{}°",
        err.rotation.angle().to_degrees()
    );
    assert!(verify(&pinhole, &view(0), &view(2), &VerifyParams::default()).is_none());
}
