//! The second paper's RGB-D camera, an Intel RealSense D455 (its "Experimental platform" and
//! Appendix A.4): a global-shutter colour camera with its calibrated intrinsics, and the depth
//! image aligned to it, streamed at 15 Hz in the 424 × 240 mode (the colour matrix K of
//! Table A4 scaled from 1280 × 720).
//!
//! Each pixel is one ray through the pixel centre from the pose at the frame's instant, cast
//! against the scene with opaque crowns ([`Scene::cast_opaque`]). The grey level is the
//! surface's albedo ([`orchard_world::appearance`]) under a sun and sky, with sensor noise; the
//! depth is the z of the hit in the optical frame, with the stereo error of an active stereo
//! camera (σ_z = k·z², about 2 % at 4 m for the D455's 95 mm baseline), quantised to 1 mm, and
//! 0 where the depth is outside the camera's range. The optical frame is REP-103's
//! `*_optical_frame`: x right, y down, z forward.

use nalgebra::{Isometry3, Matrix3, Rotation3, UnitQuaternion};
use orchard_core::Vec3;
use orchard_world::appearance::surface;
use orchard_world::scene::{mix64, Scene};

use crate::lidar::gaussian;

/// Image width of the streamed mode (pixels).
pub const WIDTH: u32 = 424;
/// Image height (pixels).
pub const HEIGHT: u32 = 240;
/// Default frame rate (Hz): a D455 streaming mode.
pub const DEFAULT_RATE_HZ: f64 = 15.0;
/// Nearest valid depth (m).
pub const DEPTH_MIN_M: f64 = 0.4;
/// Farthest depth the camera reports (m).
pub const DEPTH_MAX_M: f64 = 10.0;
/// Stereo depth error coefficient k of σ_z = k·z² (1/m).
pub const DEPTH_NOISE_PER_M: f64 = 0.0013;
/// Grey-level noise of the colour sensor (digital numbers, 1σ).
pub const PIXEL_NOISE_DN: f64 = 2.0;

/// Pinhole intrinsics (pixels).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Focal length along x.
    pub fx: f64,
    /// Focal length along y.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
}

impl Intrinsics {
    /// The D455 colour camera of the second paper's Table A4 (1280 × 720: fx 588.422,
    /// fy 587.639, cx 620.400, cy 386.544) scaled to `width` × `height`.
    pub fn d455(width: u32, height: u32) -> Self {
        let sx = width as f64 / 1280.0;
        let sy = height as f64 / 720.0;
        Intrinsics {
            width,
            height,
            fx: 588.422 * sx,
            fy: 587.639 * sy,
            // Pixel centres sit at integer coordinates: scale the corner-based position.
            cx: (620.400 + 0.5) * sx - 0.5,
            cy: (386.544 + 0.5) * sy - 0.5,
        }
    }

    /// The camera matrix K.
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }
}

/// One RGB-D frame: a grey image and the depth aligned to it, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbdFrame {
    /// Grey levels (mono8).
    pub gray: Vec<u8>,
    /// Depth (mm, 0 = no depth) (16UC1).
    pub depth_mm: Vec<u16>,
}

/// The camera on the vehicle.
#[derive(Debug, Clone)]
pub struct RgbdCamera {
    /// base_link → camera_link (REP-103 axes).
    pub body_mount: Isometry3<f64>,
    /// base_link → optical frame.
    pub mount: Isometry3<f64>,
    /// Intrinsics.
    pub intrinsics: Intrinsics,
    /// Frame rate (Hz).
    pub rate_hz: f64,
    seed: u64,
    sun: Vec3,
}

/// Rotation from the optical frame (x right, y down, z forward) to a REP-103 body frame.
pub fn optical_to_body() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0))
}

impl RgbdCamera {
    /// A camera whose body frame sits at `mount` (base_link → camera_link, REP-103 axes);
    /// `seed` keys the per-pixel noise.
    pub fn new(mount: Isometry3<f64>, intrinsics: Intrinsics, rate_hz: f64, seed: u64) -> Self {
        let opt = UnitQuaternion::from_rotation_matrix(&optical_to_body());
        RgbdCamera {
            body_mount: mount,
            mount: mount * Isometry3::from_parts(Default::default(), opt),
            intrinsics,
            rate_hz,
            seed,
            sun: Vec3::new(0.35, 0.25, 0.9).normalize(),
        }
    }

    /// Renders frame `k` from the body pose `body` (world → base_link). Rows are cast in
    /// parallel; the result depends only on the scene, the pose, `k` and the seed.
    pub fn render(&self, k: u64, body: &Isometry3<f64>, scene: &Scene) -> RgbdFrame {
        use rayon::prelude::*;
        let cam = body * self.mount;
        let origin = cam.translation.vector;
        let intr = self.intrinsics;
        let (w, h) = (intr.width as usize, intr.height as usize);
        let frame_key = mix64(self.seed ^ mix64(k.wrapping_add(0xCA3E)));
        let rows: Vec<(Vec<u8>, Vec<u16>)> = (0..h)
            .into_par_iter()
            .map_init(
                || scene.scratch(),
                |scratch, v| {
                    let mut gray = Vec::with_capacity(w);
                    let mut depth = Vec::with_capacity(w);
                    for u in 0..w {
                        let ray = Vec3::new(
                            (u as f64 - intr.cx) / intr.fx,
                            (v as f64 - intr.cy) / intr.fy,
                            1.0,
                        );
                        let norm = ray.norm();
                        let dir = cam.rotation * (ray / norm);
                        let key = mix64(frame_key ^ ((v * w + u) as u64).wrapping_mul(0x9E37_79B9));
                        let max_range = DEPTH_MAX_M * 3.0 * norm;
                        let (level, z) = match scene.cast_opaque(origin, dir, max_range, scratch) {
                            Some(hit) => {
                                let point = origin + dir * hit.range;
                                // The pixel's footprint is r/f across and r/(f·cos) along the slant: their
                                // geometric mean keeps texture on ground seen at a slant.
                                let footprint =
                                    hit.range / (intr.fx * hit.cos_incidence.max(0.05).sqrt());
                                let s = surface(scene, &hit, point, footprint);
                                let lit = 0.45 + 0.55 * s.normal.dot(&self.sun).max(0.0);
                                (s.albedo * lit * 255.0, Some(hit.range / norm))
                            }
                            None => {
                                // Sky: brighter towards the zenith, without texture.
                                (200.0 + 40.0 * dir.z.max(0.0), None)
                            }
                        };
                        let level = level + PIXEL_NOISE_DN * gaussian(mix64(key ^ 1));
                        gray.push(level.round().clamp(0.0, 255.0) as u8);
                        let mm = match z {
                            Some(z) if (DEPTH_MIN_M..=DEPTH_MAX_M).contains(&z) => {
                                let noisy =
                                    z + DEPTH_NOISE_PER_M * z * z * gaussian(mix64(key ^ 2));
                                (noisy * 1000.0).round().clamp(1.0, u16::MAX as f64) as u16
                            }
                            _ => 0,
                        };
                        depth.push(mm);
                    }
                    (gray, depth)
                },
            )
            .collect();
        let mut frame = RgbdFrame {
            gray: Vec::with_capacity(w * h),
            depth_mm: Vec::with_capacity(w * h),
        };
        for (g, d) in rows {
            frame.gray.extend_from_slice(&g);
            frame.depth_mm.extend_from_slice(&d);
        }
        frame
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lidar::mount_isometry;

    #[test]
    fn d455_intrinsics_scale_table_a4() {
        let k = Intrinsics::d455(1280, 720);
        assert!((k.fx - 588.422).abs() < 1e-9 && (k.cy - 386.544).abs() < 1e-9);
        let s = Intrinsics::d455(WIDTH, HEIGHT);
        // 95° horizontal field of view at 424 × 240.
        let hfov = 2.0 * (WIDTH as f64 / 2.0 / s.fx).atan();
        assert!(
            (hfov.to_degrees() - 94.8).abs() < 0.5,
            "{}",
            hfov.to_degrees()
        );
    }

    #[test]
    fn depth_is_the_optical_z_of_what_the_pixel_sees() {
        let world = orchard_world::load("flat", None).unwrap();
        let mount = mount_isometry(&world.config.vehicle.camera_mount);
        let cam = RgbdCamera::new(mount, Intrinsics::d455(WIDTH, HEIGHT), 15.0, 1);
        // In the first alley, looking along the rows.
        let lm = &world.landmarks[0];
        let body = Isometry3::translation(lm.world[0] - 3.0, lm.world[1] + 2.5, 0.0);
        let f = cam.render(0, &body, &world.scene);
        let n = (WIDTH * HEIGHT) as usize;
        assert_eq!((f.gray.len(), f.depth_mm.len()), (n, n));
        let valid = f.depth_mm.iter().filter(|&&d| d > 0).count();
        assert!(valid > n / 3, "{valid} of {n} pixels have depth");
        // Re-cast a few pixels without noise: the depth agrees within its stereo error.
        let cam_pose = body * cam.mount;
        let mut scratch = world.scene.scratch();
        let intr = cam.intrinsics;
        for (u, v) in [(212, 200), (50, 230), (380, 180), (212, 120)] {
            let d = f.depth_mm[v * WIDTH as usize + u];
            if d == 0 {
                continue;
            }
            let ray = Vec3::new(
                (u as f64 - intr.cx) / intr.fx,
                (v as f64 - intr.cy) / intr.fy,
                1.0,
            );
            let dir = cam_pose.rotation * ray.normalize();
            let hit = world
                .scene
                .cast_opaque(cam_pose.translation.vector, dir, 50.0, &mut scratch)
                .unwrap();
            let z = hit.range / ray.norm();
            let err = (d as f64 * 1e-3 - z).abs();
            assert!(
                err < 5.0 * DEPTH_NOISE_PER_M * z * z + 1e-3,
                "({u},{v}): {d} mm vs {z}"
            );
        }
        // The same frame index renders the same bytes.
        assert_eq!(cam.render(0, &body, &world.scene), f);
        // Texture: the image is not flat.
        let mean = f.gray.iter().map(|&g| g as f64).sum::<f64>() / n as f64;
        let sd = (f
            .gray
            .iter()
            .map(|&g| (g as f64 - mean).powi(2))
            .sum::<f64>()
            / n as f64)
            .sqrt();
        assert!(sd > 10.0, "grey sd {sd}");
    }
}
