//! Inflated costmap over an occupancy grid (second paper, "Navigation path planning" and its
//! Table A3: resolution 0.05 m, `inflation_radius` 0.7 m), with the cost values and the
//! exponential decay of ROS `costmap_2d`'s inflation layer:
//! - an occupied cell is [`LETHAL`] (254);
//! - within the vehicle's inscribed radius of one, [`INSCRIBED`] (253): the vehicle's centre
//!   there means a collision;
//! - out to the inflation radius, 252·exp(−k·(d − r_inscribed)) with k the cost scaling
//!   factor, so a planner keeps clear of obstacles where it can;
//! - unknown cells are [`NO_INFORMATION`] (255) unless within the inscribed radius (as
//!   `costmap_2d` without `inflate_unknown`), and free ones 0.
//!
//! Distances are the exact Euclidean distance to the nearest occupied cell centre (a
//! two-pass distance transform, Felzenszwalb & Huttenlocher 2012), not a chamfer estimate.

use orchard_perception::grid::{GridGeometry, OccupancyGrid, OCCUPIED, UNKNOWN};

/// Cost of an obstacle cell.
pub const LETHAL: u8 = 254;
/// Cost of a cell within the inscribed radius of an obstacle.
pub const INSCRIBED: u8 = 253;
/// Cost of an unknown cell.
pub const NO_INFORMATION: u8 = 255;

/// Inflation parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InflationParams {
    /// Radius of the largest circle inside the vehicle's footprint (m).
    pub inscribed_radius_m: f64,
    /// Cost is spread out to this distance from obstacles (m); 0.7 m in the second paper.
    pub inflation_radius_m: f64,
    /// Decay rate k of the cost beyond the inscribed radius (1/m); `costmap_2d`'s default 10.
    pub cost_scaling_factor: f64,
}

impl InflationParams {
    /// The second paper's costmap (Table A3) for a vehicle of inscribed radius `inscribed_m`.
    pub fn paper(inscribed_m: f64) -> Self {
        InflationParams {
            inscribed_radius_m: inscribed_m,
            inflation_radius_m: 0.7,
            cost_scaling_factor: 10.0,
        }
    }

    /// Checks the radii: 0 ≤ inscribed ≤ inflation, finite, k ≥ 0.
    pub fn validate(&self) -> Result<(), String> {
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if !ok(self.inscribed_radius_m) || !ok(self.inflation_radius_m) {
            return Err(format!(
                "radii must be non-negative metres, got inscribed {} and inflation {}",
                self.inscribed_radius_m, self.inflation_radius_m
            ));
        }
        if self.inscribed_radius_m > self.inflation_radius_m {
            return Err(format!(
                "inscribed radius {} m is larger than the inflation radius {} m",
                self.inscribed_radius_m, self.inflation_radius_m
            ));
        }
        if !ok(self.cost_scaling_factor) {
            return Err(format!(
                "cost scaling factor must be non-negative, got {}",
                self.cost_scaling_factor
            ));
        }
        Ok(())
    }
}

/// Costs over a grid, row-major as the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Costmap {
    /// Where the cells are (the grid's).
    pub geometry: GridGeometry,
    /// Cell costs.
    pub costs: Vec<u8>,
    /// Distance of each cell's centre to the nearest occupied one (m; infinite without any).
    pub distance_m: Vec<f64>,
}

impl Costmap {
    /// Inflates `grid`'s occupied cells.
    pub fn inflate(grid: &OccupancyGrid, p: &InflationParams) -> Result<Self, String> {
        p.validate()?;
        let g = grid.geometry;
        let (w, h) = (g.width, g.height);
        let mut d2 = grid
            .cells
            .iter()
            .map(|&c| if c == OCCUPIED { 0.0 } else { f64::INFINITY })
            .collect::<Vec<f64>>();
        distance_transform_2d(&mut d2, w, h);
        let r = g.resolution_m;
        let distance_m: Vec<f64> = d2.iter().map(|v| v.sqrt() * r).collect();
        let costs = grid
            .cells
            .iter()
            .zip(&distance_m)
            .map(|(&c, &d)| {
                if c == OCCUPIED {
                    LETHAL
                } else if d <= p.inscribed_radius_m {
                    INSCRIBED
                } else if c == UNKNOWN {
                    NO_INFORMATION
                } else if d <= p.inflation_radius_m {
                    let v = 252.0 * (-p.cost_scaling_factor * (d - p.inscribed_radius_m)).exp();
                    v.round().clamp(0.0, 252.0) as u8
                } else {
                    0
                }
            })
            .collect();
        Ok(Costmap {
            geometry: g,
            costs,
            distance_m,
        })
    }

    /// Cost of cell (cx, cy).
    pub fn cost(&self, cx: usize, cy: usize) -> u8 {
        self.costs[self.geometry.index(cx, cy)]
    }
}

/// Squared Euclidean distance transform in place (cells, in cell units²): 0 at the sources,
/// ∞ elsewhere on entry. Felzenszwalb & Huttenlocher's lower envelope of parabolas, along the
/// columns and then the rows.
fn distance_transform_2d(f: &mut [f64], w: usize, h: usize) {
    let n = w.max(h);
    let mut buf = vec![0.0; n];
    let mut out = vec![0.0; n];
    let mut v = vec![0usize; n];
    let mut z = vec![0.0; n + 1];
    for x in 0..w {
        for y in 0..h {
            buf[y] = f[y * w + x];
        }
        dt_1d(&buf[..h], &mut out[..h], &mut v, &mut z);
        for y in 0..h {
            f[y * w + x] = out[y];
        }
    }
    for y in 0..h {
        buf[..w].copy_from_slice(&f[y * w..(y + 1) * w]);
        dt_1d(&buf[..w], &mut out[..w], &mut v, &mut z);
        f[y * w..(y + 1) * w].copy_from_slice(&out[..w]);
    }
}

fn dt_1d(f: &[f64], d: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    // Only finite samples are parabolas; with none, everything stays infinite.
    let Some(first) = (0..n).find(|&q| f[q].is_finite()) else {
        d.iter_mut().for_each(|x| *x = f64::INFINITY);
        return;
    };
    let mut k = 0usize;
    v[0] = first;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in first + 1..n {
        if !f[q].is_finite() {
            continue;
        }
        let sep =
            |p: usize| ((f[q] + (q * q) as f64) - (f[p] + (p * p) as f64)) / (2.0 * (q - p) as f64);
        let mut s = sep(v[k]);
        // z[0] = −∞, so this stops at k = 0.
        while s <= z[k] {
            k -= 1;
            s = sep(v[k]);
        }
        k += 1;
        v[k] = q;
        z[k] = s;
        z[k + 1] = f64::INFINITY;
    }
    let mut k = 0usize;
    for (q, out) in d.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        let dq = q as f64 - p as f64;
        *out = dq * dq + f[p];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use orchard_core::Vec2;
    use orchard_perception::grid::FREE;

    fn grid(w: usize, h: usize, occupied: &[(usize, usize)]) -> OccupancyGrid {
        let mut cells = vec![FREE; w * h];
        for &(x, y) in occupied {
            cells[y * w + x] = OCCUPIED;
        }
        OccupancyGrid {
            geometry: GridGeometry {
                resolution_m: 0.05,
                origin: Vec2::zeros(),
                width: w,
                height: h,
            },
            cells,
        }
    }

    #[test]
    fn distances_are_exact_euclidean() {
        let occ = [(3, 4), (17, 11), (9, 0)];
        let g = grid(20, 15, &occ);
        let c = Costmap::inflate(&g, &InflationParams::paper(0.3)).unwrap();
        for y in 0..15 {
            for x in 0..20 {
                let brute = occ
                    .iter()
                    .map(|&(ox, oy)| {
                        let (dx, dy) = (x as f64 - ox as f64, y as f64 - oy as f64);
                        (dx * dx + dy * dy).sqrt()
                    })
                    .fold(f64::INFINITY, f64::min)
                    * 0.05;
                assert!(
                    (c.distance_m[y * 20 + x] - brute).abs() < 1e-12,
                    "({x},{y})"
                );
            }
        }
    }

    #[test]
    fn costs_follow_the_costmap_2d_inflation_profile() {
        let g = grid(41, 41, &[(20, 20)]);
        let p = InflationParams::paper(0.3);
        let c = Costmap::inflate(&g, &p).unwrap();
        assert_eq!(c.cost(20, 20), LETHAL);
        assert_eq!(
            c.cost(25, 20),
            INSCRIBED,
            "0.25 m: inside the inscribed radius"
        );
        // 0.5 m away: 252·exp(−10·0.2) = 34.1.
        assert_eq!(c.cost(30, 20), 34);
        // 0.65 m: 252·exp(−10·0.35) = 7.6.
        assert_eq!(c.cost(20, 33), 8);
        assert_eq!(c.cost(20, 35), 0, "0.75 m: beyond the inflation radius");
    }

    #[test]
    fn unknown_space_stays_unknown_outside_the_inscribed_radius_and_bad_radii_are_refused() {
        let mut g = grid(10, 1, &[(0, 0)]);
        g.cells[1] = UNKNOWN;
        g.cells[9] = UNKNOWN;
        let c = Costmap::inflate(&g, &InflationParams::paper(0.1)).unwrap();
        assert_eq!(c.cost(1, 0), INSCRIBED);
        assert_eq!(
            c.cost(9, 0),
            NO_INFORMATION,
            "0.45 m away, inside the inflation radius"
        );
        assert_eq!(c.cost(8, 0), 13, "0.40 m: 252·exp(−10·0.3) = 12.55");
        let empty = grid(5, 5, &[]);
        let c = Costmap::inflate(&empty, &InflationParams::paper(0.1)).unwrap();
        assert!(c.costs.iter().all(|&v| v == 0));
        assert!(c.distance_m.iter().all(|d| d.is_infinite()));
        let e = Costmap::inflate(&empty, &InflationParams::paper(0.9)).unwrap_err();
        assert!(e.contains("0.9"), "{e}");
    }
}
