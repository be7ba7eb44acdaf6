//! Renders one RGB-D frame of a built-in world from a pose and writes the grey image and the
//! depth (scaled to 0-255 over 0-10 m) as binary PGM files.
//!
//! ```text
//! cargo run --release -p orchard-sim --example camera_frame -- flat 0 2.5 0 gray.pgm depth.pgm
//! ```
//! The pose (x, y, yaw in degrees) is relative to the first landmark post, in the world frame.

use nalgebra::{Isometry3, Vector3};
use orchard_sim::camera::{Intrinsics, RgbdCamera, DEFAULT_RATE_HZ, HEIGHT, WIDTH};
use orchard_sim::lidar::mount_isometry;

fn write_pgm(path: &str, pixels: &[u8]) -> std::io::Result<()> {
    let mut bytes = format!("P5\n{WIDTH} {HEIGHT}\n255\n").into_bytes();
    bytes.extend_from_slice(pixels);
    std::fs::write(path, bytes)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() != 6 {
        return Err("usage: camera_frame WORLD DX DY YAW_DEG GRAY.pgm DEPTH.pgm".into());
    }
    let world = orchard_world::load(&args[0], None)?;
    let (dx, dy, yaw): (f64, f64, f64) = (args[1].parse()?, args[2].parse()?, args[3].parse()?);
    let lm = world
        .landmarks
        .first()
        .ok_or("the world has no landmarks")?;
    let (x, y) = (lm.world[0] + dx, lm.world[1] + dy);
    let z = world.scene.terrain().height(orchard_core::Vec2::new(x, y));
    let body = Isometry3::new(Vector3::new(x, y, z), Vector3::z() * yaw.to_radians());
    let mount = mount_isometry(&world.config.vehicle.camera_mount);
    let cam = RgbdCamera::new(mount, Intrinsics::d455(WIDTH, HEIGHT), DEFAULT_RATE_HZ, 1);
    let frame = cam.render(0, &body, &world.scene);
    write_pgm(&args[4], &frame.gray)?;
    let depth: Vec<u8> = frame
        .depth_mm
        .iter()
        .map(|&d| (d as f64 / 10_000.0 * 255.0).min(255.0) as u8)
        .collect();
    write_pgm(&args[5], &depth)?;
    Ok(())
}
