//! Terrain: a tilted plane plus Gaussian hills plus smooth roughness, sampled once onto a
//! heightfield that both the vehicle (wheel contacts) and the lidar (ray marching) use.
//!
//! h(x, y) = tan(slope_along)·x_b + tan(slope_across)·y_b + Σ hᵢ·exp(−|p_b − cᵢ|² / 2σᵢ²)
//!           + Σₖ aₖ·sin(kₖ·p_b + φₖ)
//! with p_b the block-frame position. Between samples the height is bilinear, so ray hits and
//! wheel contacts see the same ground. Outside the sampled area the analytic formula is used.

use rand::Rng;
use rand_pcg::Pcg64Mcg;

use crate::config::TerrainConfig;
use orchard_core::Vec2;

/// Number of sinusoids that make up the roughness.
const ROUGHNESS_WAVES: usize = 6;
/// Heightfield sample spacing (m).
pub const TERRAIN_CELL_M: f64 = 0.25;

#[derive(Debug, Clone)]
struct Wave {
    k: Vec2,
    phase: f64,
    amp: f64,
}

/// The ground surface in the world frame.
#[derive(Debug, Clone)]
pub struct Terrain {
    /// World → block: p_b = Rᵀ(p_w − o).
    origin: Vec2,
    cos_h: f64,
    sin_h: f64,
    grade_along: f64,
    grade_across: f64,
    hills: Vec<(Vec2, f64, f64)>,
    waves: Vec<Wave>,
    // Heightfield over [x0, x0 + nx·cell] × [y0, y0 + ny·cell] in world coordinates.
    x0: f64,
    y0: f64,
    nx: usize,
    ny: usize,
    heights: Vec<f32>,
    /// Bounds on h − plane over the sampled area: (min, max).
    band: (f64, f64),
    /// Upper bound of |∇h| over the sampled area.
    max_slope: f64,
    /// Per block of `BLOCK_CELLS`² cells: (max height, slope bound), row-major.
    blocks: Vec<(f32, f32)>,
    nbx: usize,
    nby: usize,
}

/// Heightfield cells per side of a coarse block.
pub const BLOCK_CELLS: usize = 8;
/// Side of a coarse block (m).
pub const BLOCK_M: f64 = BLOCK_CELLS as f64 * TERRAIN_CELL_M;

/// Summary of one coarse terrain block.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockBound {
    /// Highest ground in the block (m).
    pub max_height: f64,
    /// Upper bound of |∇h| in the block.
    pub max_slope: f64,
}

impl Terrain {
    /// Builds the terrain from its config; `heading` (rad) and `origin` place the block frame in
    /// the world; `bounds` (world min/max corners) is the area to sample onto the heightfield.
    pub fn new(
        c: &TerrainConfig,
        origin: Vec2,
        heading: f64,
        bounds: (Vec2, Vec2),
        rng: &mut Pcg64Mcg,
    ) -> Self {
        let amp = if c.roughness_m > 0.0 {
            c.roughness_m * (2.0 / ROUGHNESS_WAVES as f64).sqrt()
        } else {
            0.0
        };
        let waves = (0..ROUGHNESS_WAVES)
            .map(|_| {
                let dir: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                let lambda = c.roughness_wavelength_m * rng.random_range(0.6..1.6);
                let kk = std::f64::consts::TAU / lambda;
                Wave {
                    k: Vec2::new(kk * dir.cos(), kk * dir.sin()),
                    phase: rng.random_range(0.0..std::f64::consts::TAU),
                    amp,
                }
            })
            .collect();
        let mut t = Terrain {
            origin,
            cos_h: heading.cos(),
            sin_h: heading.sin(),
            grade_along: c.slope_along_deg.to_radians().tan(),
            grade_across: c.slope_across_deg.to_radians().tan(),
            hills: c
                .hills
                .iter()
                .map(|h| {
                    (
                        Vec2::new(h.center_m[0], h.center_m[1]),
                        h.radius_m,
                        h.height_m,
                    )
                })
                .collect(),
            waves,
            x0: bounds.0.x,
            y0: bounds.0.y,
            nx: 0,
            ny: 0,
            heights: Vec::new(),
            band: (0.0, 0.0),
            max_slope: 0.0,
            blocks: Vec::new(),
            nbx: 0,
            nby: 0,
        };
        let nx = ((bounds.1.x - bounds.0.x) / TERRAIN_CELL_M).ceil() as usize + 1;
        let ny = ((bounds.1.y - bounds.0.y) / TERRAIN_CELL_M).ceil() as usize + 1;
        let mut heights = Vec::with_capacity(nx * ny);
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for j in 0..ny {
            for i in 0..nx {
                let p = Vec2::new(
                    t.x0 + i as f64 * TERRAIN_CELL_M,
                    t.y0 + j as f64 * TERRAIN_CELL_M,
                );
                let h = t.analytic(p);
                let d = h - t.plane(p);
                lo = lo.min(d);
                hi = hi.max(d);
                heights.push(h as f32);
            }
        }
        // f32 storage and bilinear interpolation stay within this margin of the samples.
        t.band = (lo - 0.01, hi + 0.01);
        // Steepest cell edge of the bilinear surface bounds its gradient.
        let mut max_slope = 0.0f64;
        for j in 0..ny {
            for i in 0..nx {
                let h = heights[j * nx + i];
                if i + 1 < nx {
                    max_slope = max_slope
                        .max(((heights[j * nx + i + 1] - h) as f64).abs() / TERRAIN_CELL_M);
                }
                if j + 1 < ny {
                    max_slope = max_slope
                        .max(((heights[(j + 1) * nx + i] - h) as f64).abs() / TERRAIN_CELL_M);
                }
            }
        }
        // Along a diagonal both edge slopes add up; keep a safety factor.
        let slope_bound = |m: f64| 1.5 * std::f64::consts::SQRT_2 * m + 1e-3;
        let nbx = (nx - 1).div_ceil(BLOCK_CELLS);
        let nby = (ny - 1).div_ceil(BLOCK_CELLS);
        let mut blocks = Vec::with_capacity(nbx * nby);
        for bj in 0..nby {
            for bi in 0..nbx {
                let (i0, j0) = (bi * BLOCK_CELLS, bj * BLOCK_CELLS);
                let (i1, j1) = (
                    (i0 + BLOCK_CELLS).min(nx - 1),
                    (j0 + BLOCK_CELLS).min(ny - 1),
                );
                let (mut hmax, mut smax) = (f32::NEG_INFINITY, 0.0f64);
                for j in j0..=j1 {
                    for i in i0..=i1 {
                        let h = heights[j * nx + i];
                        hmax = hmax.max(h);
                        if i < i1 {
                            smax = smax
                                .max(((heights[j * nx + i + 1] - h) as f64).abs() / TERRAIN_CELL_M);
                        }
                        if j < j1 {
                            smax = smax.max(
                                ((heights[(j + 1) * nx + i] - h) as f64).abs() / TERRAIN_CELL_M,
                            );
                        }
                    }
                }
                blocks.push((hmax + 0.005, slope_bound(smax) as f32));
            }
        }
        t.nx = nx;
        t.ny = ny;
        t.heights = heights;
        t.max_slope = slope_bound(max_slope);
        t.blocks = blocks;
        t.nbx = nbx;
        t.nby = nby;
        t
    }

    /// Coarse block index (i, j) of a world position, which may lie outside the sampled area.
    pub fn block_index(&self, p: Vec2) -> (i64, i64) {
        (
            ((p.x - self.x0) / BLOCK_M).floor() as i64,
            ((p.y - self.y0) / BLOCK_M).floor() as i64,
        )
    }

    /// World position of the lower corner of block (0, 0).
    pub fn block_origin(&self) -> Vec2 {
        Vec2::new(self.x0, self.y0)
    }

    /// Bound of block (i, j); `None` outside the sampled area.
    pub fn block(&self, i: i64, j: i64) -> Option<BlockBound> {
        if i < 0 || j < 0 || i as usize >= self.nbx || j as usize >= self.nby {
            return None;
        }
        let (h, s) = self.blocks[j as usize * self.nbx + i as usize];
        Some(BlockBound {
            max_height: h as f64,
            max_slope: s as f64,
        })
    }

    /// Upper bound of the ground's slope |∇h| over the sampled area.
    pub fn max_slope(&self) -> f64 {
        self.max_slope
    }

    /// World → block frame.
    pub fn to_block(&self, p: Vec2) -> Vec2 {
        let d = p - self.origin;
        Vec2::new(
            self.cos_h * d.x + self.sin_h * d.y,
            -self.sin_h * d.x + self.cos_h * d.y,
        )
    }

    /// The tilted plane alone, at a world position.
    pub fn plane(&self, p: Vec2) -> f64 {
        let b = self.to_block(p);
        self.grade_along * b.x + self.grade_across * b.y
    }

    /// Gradient of the plane in world coordinates (∂h/∂x, ∂h/∂y).
    pub fn plane_gradient(&self) -> Vec2 {
        // h = ga·(c·dx + s·dy) + gc·(−s·dx + c·dy)
        Vec2::new(
            self.grade_along * self.cos_h - self.grade_across * self.sin_h,
            self.grade_along * self.sin_h + self.grade_across * self.cos_h,
        )
    }

    /// Bounds (min, max) of h − plane over the sampled area.
    pub fn band(&self) -> (f64, f64) {
        self.band
    }

    fn analytic(&self, p: Vec2) -> f64 {
        let b = self.to_block(p);
        let mut h = self.grade_along * b.x + self.grade_across * b.y;
        for (c, s, a) in &self.hills {
            h += a * (-(b - c).norm_squared() / (2.0 * s * s)).exp();
        }
        for w in &self.waves {
            h += w.amp * (w.k.dot(&b) + w.phase).sin();
        }
        h
    }

    /// The heightfield cell under `p`: the four corner heights (h00, h10, h01, h11) and the
    /// position (u, v) ∈ [0, 1)² inside it; `None` outside the sampled area.
    fn cell(&self, p: Vec2) -> Option<([f64; 4], f64, f64)> {
        let fx = (p.x - self.x0) / TERRAIN_CELL_M;
        let fy = (p.y - self.y0) / TERRAIN_CELL_M;
        if fx < 0.0 || fy < 0.0 || fx >= (self.nx - 1) as f64 || fy >= (self.ny - 1) as f64 {
            return None;
        }
        let (i, j) = (fx as usize, fy as usize);
        let idx = j * self.nx + i;
        let h = [
            self.heights[idx],
            self.heights[idx + 1],
            self.heights[idx + self.nx],
            self.heights[idx + self.nx + 1],
        ]
        .map(f64::from);
        Some((h, fx - i as f64, fy - j as f64))
    }

    /// Ground height at a world position (m).
    pub fn height(&self, p: Vec2) -> f64 {
        match self.cell(p) {
            Some(([h00, h10, h01, h11], u, v)) => {
                h00 * (1.0 - u) * (1.0 - v)
                    + h10 * u * (1.0 - v)
                    + h01 * (1.0 - u) * v
                    + h11 * u * v
            }
            None => self.analytic(p),
        }
    }

    /// Gradient (∂h/∂x, ∂h/∂y) of the ground at a world position.
    pub fn gradient(&self, p: Vec2) -> Vec2 {
        match self.cell(p) {
            Some(([h00, h10, h01, h11], u, v)) => Vec2::new(
                ((h10 - h00) * (1.0 - v) + (h11 - h01) * v) / TERRAIN_CELL_M,
                ((h01 - h00) * (1.0 - u) + (h11 - h10) * u) / TERRAIN_CELL_M,
            ),
            None => {
                let e = 0.05;
                let hx = (self.analytic(p + Vec2::new(e, 0.0))
                    - self.analytic(p - Vec2::new(e, 0.0)))
                    / (2.0 * e);
                let hy = (self.analytic(p + Vec2::new(0.0, e))
                    - self.analytic(p - Vec2::new(0.0, e)))
                    / (2.0 * e);
                Vec2::new(hx, hy)
            }
        }
    }

    /// Whether a world position lies in the sampled area (where [`Terrain::band`] holds).
    pub fn in_sampled_area(&self, p: Vec2) -> bool {
        p.x >= self.x0
            && p.y >= self.y0
            && p.x <= self.x0 + (self.nx - 1) as f64 * TERRAIN_CELL_M
            && p.y <= self.y0 + (self.ny - 1) as f64 * TERRAIN_CELL_M
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn flat_tilted(along: f64, across: f64, heading: f64) -> Terrain {
        let c = TerrainConfig {
            slope_along_deg: along,
            slope_across_deg: across,
            roughness_m: 0.0,
            ..Default::default()
        };
        let mut rng = Pcg64Mcg::seed_from_u64(1);
        Terrain::new(
            &c,
            Vec2::new(3.0, -2.0),
            heading,
            (Vec2::new(-50.0, -50.0), Vec2::new(50.0, 50.0)),
            &mut rng,
        )
    }

    #[test]
    fn plane_slope_along_the_rows_rises_with_block_x() {
        let t = flat_tilted(10.0, 0.0, 0.5);
        let p0 = Vec2::new(3.0, -2.0);
        let p1 = p0 + Vec2::new(0.5f64.cos(), 0.5f64.sin()) * 10.0;
        let dh = t.height(p1) - t.height(p0);
        assert!(
            (dh - 10.0 * 10f64.to_radians().tan()).abs() < 1e-4,
            "dh = {dh}"
        );
    }

    #[test]
    fn plane_gradient_matches_finite_difference() {
        let t = flat_tilted(4.0, -7.0, 1.1);
        let g = t.plane_gradient();
        let p = Vec2::new(5.0, 7.0);
        let e = 1e-3;
        let gx = (t.plane(p + Vec2::new(e, 0.0)) - t.plane(p - Vec2::new(e, 0.0))) / (2.0 * e);
        let gy = (t.plane(p + Vec2::new(0.0, e)) - t.plane(p - Vec2::new(0.0, e))) / (2.0 * e);
        assert!((gx - g.x).abs() < 1e-9 && (gy - g.y).abs() < 1e-9);
    }

    #[test]
    fn gradient_matches_finite_difference_of_height() {
        let c = TerrainConfig {
            slope_along_deg: 3.0,
            roughness_m: 0.03,
            ..Default::default()
        };
        let mut rng = Pcg64Mcg::seed_from_u64(9);
        let t = Terrain::new(
            &c,
            Vec2::zeros(),
            0.3,
            (Vec2::new(0.0, 0.0), Vec2::new(20.0, 20.0)),
            &mut rng,
        );
        let e = 1e-5;
        for k in 0..50 {
            // Points off the 0.25 m grid lines, where the bilinear gradient is continuous.
            let p = Vec2::new(0.6131 + k as f64 * 0.3719, 0.1377 + k as f64 * 0.2917);
            let g = t.gradient(p);
            let gx =
                (t.height(p + Vec2::new(e, 0.0)) - t.height(p - Vec2::new(e, 0.0))) / (2.0 * e);
            let gy =
                (t.height(p + Vec2::new(0.0, e)) - t.height(p - Vec2::new(0.0, e))) / (2.0 * e);
            assert!(
                (g.x - gx).abs() < 1e-6 && (g.y - gy).abs() < 1e-6,
                "at {p:?}: {g:?} vs ({gx}, {gy})"
            );
        }
    }

    #[test]
    fn heightfield_matches_analytic_surface_between_samples() {
        let c = TerrainConfig {
            roughness_m: 0.03,
            roughness_wavelength_m: 3.0,
            ..Default::default()
        };
        let mut rng = Pcg64Mcg::seed_from_u64(7);
        let t = Terrain::new(
            &c,
            Vec2::zeros(),
            0.0,
            (Vec2::new(0.0, 0.0), Vec2::new(20.0, 20.0)),
            &mut rng,
        );
        for k in 0..200 {
            let p = Vec2::new(0.37 + k as f64 * 0.093, 1.3 + k as f64 * 0.071);
            assert!((t.height(p) - t.analytic(p)).abs() < 3e-3);
        }
    }
}
