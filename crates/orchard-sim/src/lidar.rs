//! The first paper's custom 3D lidar: a 2D scanner (180° field of view, 0.25° steps, 40 Hz,
//! 30 m range) on a motor turning at 100°/s about the forward axis, with a 0.25° angle encoder
//! read at each scan's synchronisation pulse.
//!
//! Beam i of scan k is fired at tᵢ = t_k + i·Δt (Δt = 1/(40 Hz·1440 steps)) from the pose the
//! vehicle has at tᵢ, with the motor at its angle φ(tᵢ): in the laser frame the beam points along
//! (cos aᵢ, sin aᵢ, 0), aᵢ = −90° + i·0.25°, and the laser frame is the mount frame rotated by
//! φ about x. Returns carry an intensity that is high only on retro-reflective surfaces.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use orchard_core::Vec3;
use orchard_world::scene::{mix64, unit_from_hash, CastScratch, Scene};
use orchard_world::{config::MountConfig, NoiseParams};

/// Scanner field of view (rad).
pub const FOV: f64 = std::f64::consts::PI;
/// Angular step between beams (rad).
pub const ANGLE_STEP: f64 = 0.25 * std::f64::consts::PI / 180.0;
/// Beams per scan line: 180° / 0.25° + 1.
pub const BEAMS: usize = 721;
/// Scan rate (Hz).
pub const SCAN_RATE_HZ: f64 = 40.0;
/// Mirror steps per revolution of the scanner (0.25° over 360°).
pub const STEPS_PER_REV: f64 = 1440.0;
/// Time between two beams (s).
pub const BEAM_DT: f64 = 1.0 / (SCAN_RATE_HZ * STEPS_PER_REV);
/// Minimum range (m).
pub const RANGE_MIN: f64 = 0.1;
/// Maximum range (m).
pub const RANGE_MAX: f64 = 30.0;
/// Motor speed (rad/s): 100°/s.
pub const MOTOR_RATE: f64 = 100.0 * std::f64::consts::PI / 180.0;
/// Motor angle-encoder resolution (rad): 0.25°.
pub const MOTOR_ENCODER_STEP: f64 = 0.25 * std::f64::consts::PI / 180.0;
/// Range quantisation of the scanner (m).
pub const RANGE_QUANTUM: f64 = 0.001;

/// Intensity of a retro-reflective return at zero range (device units).
const RETRO_INTENSITY: f64 = 9000.0;
/// Intensity of a perfectly white diffuse surface at 1 m (device units).
const DIFFUSE_INTENSITY: f64 = 2800.0;

/// Motor angle over time: φ(t) = ω·t + A·sin(2π·t/T), T the revolution period, A the ripple.
#[derive(Debug, Clone, Copy)]
pub struct Motor {
    /// Ripple amplitude (rad).
    pub ripple: f64,
}

impl Motor {
    /// From the noise profile's relative speed ripple.
    pub fn new(noise: &NoiseParams) -> Self {
        let period = std::f64::consts::TAU / MOTOR_RATE;
        Motor {
            ripple: noise.motor_speed_ripple * MOTOR_RATE * period / std::f64::consts::TAU,
        }
    }
    /// True cumulative motor angle at `t` seconds.
    pub fn angle(&self, t: f64) -> f64 {
        let period = std::f64::consts::TAU / MOTOR_RATE;
        MOTOR_RATE * t + self.ripple * (std::f64::consts::TAU * t / period).sin()
    }
    /// What the 0.25° encoder reports at `t`.
    pub fn encoder(&self, t: f64) -> f64 {
        (self.angle(t) / MOTOR_ENCODER_STEP).floor() * MOTOR_ENCODER_STEP
    }
}

/// The rotating lidar mounted on the vehicle.
#[derive(Debug, Clone)]
pub struct RotatingLidar {
    /// base_link → lidar_mount.
    pub mount: Isometry3<f64>,
    /// The motor.
    pub motor: Motor,
    noise: NoiseParams,
    seed: u64,
    dirs: Vec<Vec3>,
}

/// One scan line as recorded.
#[derive(Debug, Clone, Default)]
pub struct ScanLine {
    /// Ranges (m): +∞ for no return within range, NaN for a dropout (REP-117).
    pub ranges: Vec<f32>,
    /// Intensities (device units).
    pub intensities: Vec<f32>,
}

/// Isometry from a mount config (xyz, roll/pitch/yaw in degrees).
pub fn mount_isometry(m: &MountConfig) -> Isometry3<f64> {
    let [r, p, y] = m.rpy_deg.map(f64::to_radians);
    Isometry3::from_parts(
        Translation3::new(m.xyz_m[0], m.xyz_m[1], m.xyz_m[2]),
        UnitQuaternion::from_euler_angles(r, p, y),
    )
}

/// A standard normal draw from a hash (Box–Muller on two uniforms derived from it).
pub(crate) fn gaussian(h: u64) -> f64 {
    let u1 = unit_from_hash(h);
    let u2 = unit_from_hash(mix64(h ^ 0xA5A5));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

impl RotatingLidar {
    /// A lidar on `mount` with the noise profile `noise`; `seed` keys every per-beam draw.
    pub fn new(mount: &MountConfig, noise: &NoiseParams, seed: u64) -> Self {
        let dirs = (0..BEAMS)
            .map(|i| {
                let a = -0.5 * FOV + i as f64 * ANGLE_STEP;
                Vec3::new(a.cos(), a.sin(), 0.0)
            })
            .collect();
        RotatingLidar {
            mount: mount_isometry(mount),
            motor: Motor::new(noise),
            noise: noise.clone(),
            seed,
            dirs,
        }
    }

    /// Scans line `k` starting at `t0` (s); `body_at(t)` gives the world pose of `base_link`.
    pub fn scan(
        &self,
        k: u64,
        t0: f64,
        body_at: &dyn Fn(f64) -> Isometry3<f64>,
        scene: &Scene,
        scratch: &mut CastScratch,
    ) -> ScanLine {
        let mut out = ScanLine {
            ranges: Vec::with_capacity(BEAMS),
            intensities: Vec::with_capacity(BEAMS),
        };
        let scan_key = mix64(self.seed ^ mix64(k.wrapping_add(0x1D4B)));
        let n = &self.noise;
        for (i, d_laser) in self.dirs.iter().enumerate() {
            let t = t0 + i as f64 * BEAM_DT;
            let phi = self.motor.angle(t);
            let world_mount = body_at(t) * self.mount;
            let (sp, cp) = phi.sin_cos();
            // R_x(φ)·(cos a, sin a, 0) = (cos a, sin a·cos φ, sin a·sin φ).
            let d_mount = Vec3::new(d_laser.x, d_laser.y * cp, d_laser.y * sp);
            let dir = world_mount.rotation * d_mount;
            let origin = world_mount.translation.vector;
            let key = mix64(scan_key ^ (i as u64).wrapping_mul(0x9E37_79B9));
            let u_drop = unit_from_hash(mix64(key ^ 1));
            let u_spur = unit_from_hash(mix64(key ^ 2));
            let hit = scene.cast(origin, dir, RANGE_MAX, key, scratch);
            if u_drop < n.lidar_dropout {
                out.ranges.push(f32::NAN);
                out.intensities.push(0.0);
                continue;
            }
            match hit {
                Some(h) => {
                    let mut r = h.range + n.lidar_range_std_m * gaussian(mix64(key ^ 3));
                    let mut intensity = if h.material.is_retro() {
                        RETRO_INTENSITY * (1.0 - 0.4 * h.range / RANGE_MAX)
                    } else {
                        DIFFUSE_INTENSITY * h.material.reflectivity() * h.cos_incidence.max(0.05)
                            / (1.0 + 0.1 * h.range)
                    };
                    intensity *= 1.0 + 0.05 * gaussian(mix64(key ^ 4));
                    if u_spur < n.lidar_spurious {
                        // A spurious return (dust, an insect, a mixed pixel) short of the target.
                        r = RANGE_MIN + (r - RANGE_MIN) * unit_from_hash(mix64(key ^ 5));
                        intensity = DIFFUSE_INTENSITY * 0.2 * unit_from_hash(mix64(key ^ 6));
                    }
                    if r < RANGE_MIN {
                        out.ranges.push(f32::NEG_INFINITY);
                        out.intensities.push(0.0);
                    } else {
                        out.ranges
                            .push(((r / RANGE_QUANTUM).round() * RANGE_QUANTUM) as f32);
                        out.intensities.push(intensity.max(0.0).round() as f32);
                    }
                }
                None => {
                    out.ranges.push(f32::INFINITY);
                    out.intensities.push(0.0);
                }
            }
        }
        out
    }
}
