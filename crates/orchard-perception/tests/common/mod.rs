//! Synthetic orchard rows seen by a forward-looking scanner, for the row and trunk tests: trunks
//! as small circles whose sensor-facing side returns points, canopies as a porous hedge face,
//! clutter as uniform points. Everything is drawn from a seeded generator.
#![allow(dead_code)]

use orchard_core::{Iso2, Vec2};
use rand::Rng;
use rand_distr::{Exp, StandardNormal};
use rand_pcg::Pcg64Mcg;

/// Trunks of the two rows beside a vehicle driving along +x of the block frame.
#[derive(Debug, Clone)]
pub struct Block {
    /// Trunk centres of the left row (block frame, y > 0), by increasing x.
    pub left: Vec<Vec2>,
    /// Trunk centres of the right row (block frame, y < 0), by increasing x.
    pub right: Vec<Vec2>,
    /// Row spacing W (m): the rows are at y = ±W/2.
    pub row_spacing_m: f64,
    /// Trunk radius (m).
    pub trunk_radius_m: f64,
}

impl Block {
    /// Rows at y = ±W/2 from x = `x0` to `x1`, trees every `spacing` with position jitter σ
    /// and a fraction of missing trees.
    pub fn new(
        rng: &mut Pcg64Mcg,
        w: f64,
        spacing: f64,
        x0: f64,
        x1: f64,
        jitter: f64,
        missing: f64,
    ) -> Block {
        let mut row = |y: f64| {
            let n = ((x1 - x0) / spacing).floor() as usize;
            (0..=n)
                .filter_map(|i| {
                    let p = Vec2::new(
                        x0 + i as f64 * spacing + jitter * n01(rng),
                        y + jitter * n01(rng),
                    );
                    (rng.random::<f64>() >= missing).then_some(p)
                })
                .collect::<Vec<_>>()
        };
        let left = row(w / 2.0);
        let right = row(-w / 2.0);
        Block {
            left,
            right,
            row_spacing_m: w,
            trunk_radius_m: 0.06,
        }
    }
}

/// A standard normal draw.
pub fn n01(rng: &mut Pcg64Mcg) -> f64 {
    rng.sample(StandardNormal)
}

/// A block-frame point in the frame of a vehicle at `pose` (block ← vehicle).
pub fn to_vehicle(pose: &Iso2, p: &Vec2) -> Vec2 {
    (pose.inverse() * nalgebra::Point2::from(*p)).coords
}

/// Returns of the trunks in `trunks` (block frame) seen from a vehicle at `pose` with its
/// scanner at `sensor` (vehicle frame): points on the sensor-facing half of each trunk within
/// ±70° of the line of sight, with range noise σ along the beam, about 40/range points per trunk
/// (at most 30), only in front of the scanner and within 12 m. Output in the vehicle frame.
pub fn trunk_returns(
    rng: &mut Pcg64Mcg,
    trunks: &[Vec2],
    radius: f64,
    pose: &Iso2,
    sensor: Vec2,
    sigma: f64,
) -> Vec<Vec2> {
    let mut out = Vec::new();
    for t in trunks {
        let c = to_vehicle(pose, t);
        let sight = c - sensor;
        let range = sight.norm();
        if sight.x < 0.0 || !(0.3..=12.0).contains(&range) {
            continue;
        }
        let u = -sight / range;
        let n = ((40.0 / range).round() as usize).clamp(2, 30);
        for _ in 0..n {
            let a = rng.random_range(-70f64.to_radians()..70f64.to_radians());
            let dir = Vec2::new(u.x * a.cos() - u.y * a.sin(), u.x * a.sin() + u.y * a.cos());
            out.push(c + dir * radius - u * (sigma * n01(rng)));
        }
    }
    out
}

/// Returns of a porous hedge of canopies of radius `rc` around the trunks of one row (block
/// frame), seen from inside the alley: points at the canopy face nearest the vehicle's side of
/// the row, pushed into the foliage by an exponential free path of mean `depth`, `per_m` points
/// per metre of row, only in front of the scanner and within 12 m. Output in the vehicle frame.
pub fn canopy_returns(
    rng: &mut Pcg64Mcg,
    trunks: &[Vec2],
    rc: f64,
    depth: f64,
    per_m: f64,
    pose: &Iso2,
    sensor: Vec2,
) -> Vec<Vec2> {
    let mut out = Vec::new();
    let Some(y_row) = trunks.first().map(|t| t.y) else {
        return out;
    };
    let inward = -y_row.signum();
    let (x0, x1) = (trunks[0].x - rc, trunks[trunks.len() - 1].x + rc);
    let n = ((x1 - x0) * per_m) as usize;
    let free = Exp::new(1.0 / depth).expect("positive depth");
    for _ in 0..n {
        let x = rng.random_range(x0..x1);
        // Face of the nearest canopy at x: the circle's chord toward the alley.
        let Some(t) = trunks
            .iter()
            .min_by(|a, b| (a.x - x).abs().total_cmp(&(b.x - x).abs()))
        else {
            continue;
        };
        let dx = x - t.x;
        if dx.abs() >= rc {
            continue; // a gap between canopies
        }
        let face = t.y + inward * (rc * rc - dx * dx).sqrt();
        let d: f64 = rng.sample(free);
        let p = Vec2::new(x, face - inward * d.min(rc));
        let q = to_vehicle(pose, &p);
        let sight = q - sensor;
        if sight.x >= 0.0 && sight.norm() <= 12.0 {
            out.push(q);
        }
    }
    out
}

/// `n` clutter points uniform in the vehicle-frame box [0, 10] × [−4, 4].
pub fn clutter(rng: &mut Pcg64Mcg, n: usize) -> Vec<Vec2> {
    (0..n)
        .map(|_| Vec2::new(rng.random_range(0.0..10.0), rng.random_range(-4.0..4.0)))
        .collect()
}
