//! Visual odometry on frames the simulator's camera renders from known poses: the tracked
//! camera poses against the true ones, with no bag in between.

use nalgebra::{Isometry3, Vector3};
use orchard_sim::camera::{Intrinsics, RgbdCamera, HEIGHT, WIDTH};
use orchard_sim::lidar::mount_isometry;
use orchard_vision::camera::Pinhole;
use orchard_vision::image::GrayImage;
use orchard_vision::odometry::{RgbdImage, TrackState, VisualOdometry, VoParams};

fn frames_along(world: &orchard_world::World, poses: &[Isometry3<f64>]) -> (RgbdCamera, Vec<RgbdImage>) {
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
    let intr = cam.intrinsics;
    let pinhole = Pinhole { fx: intr.fx, fy: intr.fy, cx: intr.cx, cy: intr.cy, width: intr.width as usize, height: intr.height as usize };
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
