//! What the surfaces of a block look like to a camera: a grey albedo per material, textured
//! by multi-octave value noise in coordinates fixed to each surface (the ground's x-y, a
//! trunk's arc length and height, a crown's 3D surface point), so the same patch looks the
//! same from every viewpoint and features can be tracked across frames.
//!
//! A pixel sees a patch about `footprint` metres wide; octaves of wavelength below twice the
//! footprint are left out (a box-filtered texture, like a mipmap), so distant texture fades to
//! its mean instead of aliasing into noise that changes from frame to frame.

use orchard_core::{Vec2, Vec3};

use crate::scene::{mix64, unit_from_hash, Hit, Material, Scene, Shape};

/// A lit surface point as a camera sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Surface {
    /// Albedo in [0, 1].
    pub albedo: f64,
    /// Outward unit normal.
    pub normal: Vec3,
}

/// Texture of one material: mean albedo, contrast and the octave wavelengths (m).
struct Texture {
    mean: f64,
    contrast: f64,
    coarsest_m: f64,
    finest_m: f64,
    /// Amplitude ratio of one octave to the next coarser one.
    persistence: f64,
    /// Gain of the tanh that turns the noise into patches with edges (leaves against gaps,
    /// tufts against soil); 0 keeps it smooth.
    sharpness: f64,
}

fn texture(material: Material) -> Texture {
    let t = |mean, contrast, coarsest_m, finest_m, persistence, sharpness| Texture {
        mean,
        contrast,
        coarsest_m,
        finest_m,
        persistence,
        sharpness,
    };
    match material {
        Material::Ground => t(0.38, 0.7, 1.6, 0.02, 1.0, 3.0),
        Material::Bark => t(0.28, 0.7, 0.4, 0.01, 1.0, 3.0),
        Material::Foliage => t(0.4, 0.9, 0.8, 0.02, 1.1, 4.0),
        Material::Post => t(0.55, 0.15, 0.5, 0.02, 0.7, 0.0),
        Material::Tape => t(0.95, 0.05, 0.5, 0.05, 0.7, 0.0),
        Material::FalseReflector => t(0.85, 0.1, 0.5, 0.05, 0.7, 0.0),
        Material::Clothing => t(0.35, 0.4, 0.3, 0.02, 0.7, 2.0),
        Material::Plastic => t(0.6, 0.2, 0.5, 0.05, 0.7, 0.0),
    }
}

/// Smooth value noise on a unit lattice in 3D, in [0, 1].
fn value_noise(p: Vec3, seed: u64) -> f64 {
    let (fx, fy, fz) = (p.x.floor(), p.y.floor(), p.z.floor());
    let (ix, iy, iz) = (fx as i64, fy as i64, fz as i64);
    let s = |u: f64| u * u * (3.0 - 2.0 * u);
    let (ux, uy, uz) = (s(p.x - fx), s(p.y - fy), s(p.z - fz));
    let corner = |dx: i64, dy: i64, dz: i64| {
        let h = mix64(
            seed ^ mix64((ix + dx) as u64 ^ mix64((iy + dy) as u64 ^ mix64((iz + dz) as u64))),
        );
        unit_from_hash(h)
    };
    let lerp = |a: f64, b: f64, u: f64| a + (b - a) * u;
    let x00 = lerp(corner(0, 0, 0), corner(1, 0, 0), ux);
    let x10 = lerp(corner(0, 1, 0), corner(1, 1, 0), ux);
    let x01 = lerp(corner(0, 0, 1), corner(1, 0, 1), ux);
    let x11 = lerp(corner(0, 1, 1), corner(1, 1, 1), ux);
    lerp(lerp(x00, x10, uy), lerp(x01, x11, uy), uz)
}

/// Octave sum of value noise at `p` (metres), from `coarsest_m` down to the finer of
/// `finest_m` and twice `footprint_m`; in [-0.5, 0.5] about zero mean.
fn fractal(p: Vec3, seed: u64, tex: &Texture, footprint_m: f64) -> f64 {
    let mut wavelength = tex.coarsest_m;
    let (mut sum, mut weight, mut amp) = (0.0, 0.0, 1.0);
    let mut octave = 0u64;
    while wavelength >= tex.finest_m * 0.999 {
        // An octave fades out as the footprint grows from a quarter to half its wavelength,
        // so texture does not pop in and out as the camera approaches. Octaves left out
        // still count in the weight: their mean is zero.
        let fade = (wavelength / (2.0 * footprint_m.max(1e-9)) - 1.0).clamp(0.0, 1.0);
        if fade > 0.0 {
            sum += fade * amp * (value_noise(p / wavelength, seed ^ mix64(octave)) - 0.5);
        }
        weight += amp;
        amp *= tex.persistence;
        wavelength *= 0.5;
        octave += 1;
    }
    let v = if weight > 0.0 {
        sum / weight * 2.0
    } else {
        0.0
    };
    if tex.sharpness > 0.0 {
        (tex.sharpness * v).tanh() / tex.sharpness.tanh()
    } else {
        v
    }
}

/// The surface a camera ray hit at `point` (world frame), seen over a patch `footprint_m`
/// wide: its albedo and normal.
pub fn surface(scene: &Scene, hit: &Hit, point: Vec3, footprint_m: f64) -> Surface {
    let tex = texture(hit.material);
    let (coords, normal, seed) = match hit.object.map(|k| (k, &scene.objects()[k].shape)) {
        None => {
            let g = scene.terrain().gradient(point.xy());
            let n = Vec3::new(-g.x, -g.y, 1.0).normalize();
            (Vec3::new(point.x, point.y, 0.0), n, 0x6A0D)
        }
        Some((k, Shape::Cylinder { center, radius, .. })) => {
            let r = point.xy() - center;
            let n = Vec3::new(r.x, r.y, 0.0) / r.norm().max(1e-9);
            let arc = r.y.atan2(r.x) * radius;
            // Bark runs in vertical furrows: stretched along the trunk.
            (Vec3::new(arc, point.z * 0.3, 0.0), n, k as u64)
        }
        Some((
            k,
            Shape::Box {
                center, heading, ..
            },
        )) => {
            let (sn, cs) = heading.sin_cos();
            let r = point.xy() - center;
            let local = Vec2::new(cs * r.x + sn * r.y, -sn * r.x + cs * r.y);
            let n = if local.x.abs() > local.y.abs() {
                Vec3::new(cs * local.x.signum(), sn * local.x.signum(), 0.0)
            } else {
                Vec3::new(-sn * local.y.signum(), cs * local.y.signum(), 0.0)
            };
            (Vec3::new(local.x, local.y, point.z), n, k as u64)
        }
        Some((k, Shape::Spheroid { center, a, b, .. })) => {
            let q = point - center;
            let n = Vec3::new(q.x / (a * a), q.y / (a * a), q.z / (b * b)).normalize();
            (point, n, k as u64)
        }
    };
    let v = fractal(coords, mix64(seed ^ 0x7E57), &tex, footprint_m);
    Surface {
        albedo: (tex.mean * (1.0 + tex.contrast * v)).clamp(0.0, 1.0),
        normal,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn value_noise_is_continuous_and_in_range() {
        let mut prev = value_noise(Vec3::new(0.0, 0.3, 0.7), 9);
        for i in 1..2000 {
            let p = Vec3::new(i as f64 * 0.001, 0.3, 0.7);
            let v = value_noise(p, 9);
            assert!((0.0..=1.0).contains(&v));
            assert!((v - prev).abs() < 0.01, "jump at {p:?}");
            prev = v;
        }
    }

    #[test]
    fn wide_footprints_fade_texture_to_the_mean() {
        let tex = texture(Material::Ground);
        let spread = |footprint: f64| {
            let vals: Vec<f64> = (0..400)
                .map(|i| {
                    let p = Vec3::new(i as f64 * 0.37, (i * 7 % 13) as f64 * 0.21, 0.0);
                    fractal(p, 3, &tex, footprint)
                })
                .collect();
            let m = vals.iter().sum::<f64>() / vals.len() as f64;
            (vals.iter().map(|v| (v - m).powi(2)).sum::<f64>() / vals.len() as f64).sqrt()
        };
        let fine = spread(0.005);
        let coarse = spread(0.5);
        assert!(fine > 0.05, "fine texture spread {fine}");
        assert!(coarse < fine * 0.8, "coarse {coarse} vs fine {fine}");
    }
}
