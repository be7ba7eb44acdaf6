//! Height-filtered 2D occupancy grid (second paper, "Height filtering of the point cloud",
//! Formula (6), and its Table A2: RTAB-Map's `Grid/MinGroundHeight`, `Grid/MaxGroundHeight`).
//!
//! Each return is judged by its height h above the vehicle's ground plane at the beam's instant
//! (z in the vehicle's base frame, as RTAB-Map builds its local grids), with RTAB-Map's meaning of
//! the three heights ([`HeightBands`]):
//! - h < `min_ground_m`: dropped (neither ground nor obstacle);
//! - `min_ground_m` ≤ h ≤ `max_ground_m`: ground, the cell is seen free;
//! - `max_ground_m` < h ≤ `max_obstacle_m` (no ceiling when `None`): obstacle;
//! - h > `max_obstacle_m`: dropped, overhead (a canopy the vehicle passes beneath).
//!
//! The paper's setting is [`HeightBands::paper`] (0.2 m, 0.6 m, no ceiling): what lies between
//! 0.2 m and 0.6 m, weeds and low-hanging twigs, counts as ground. A cell is occupied once
//! [`GridParams::min_obstacle_hits`] obstacle returns fell in it, making at least
//! [`GridParams::min_hit_fraction`] of them and the beams that crossed it; otherwise it is free if any
//! ground return fell in it or a beam to a ground or obstacle return within
//! [`GridParams::raytrace_range_m`] crossed it (`costmap_2d`'s ray tracing, in the plane), unknown
//! if neither. Cell values are those of
//! `nav_msgs/OccupancyGrid`: 100 occupied, 0 free, −1 unknown.
//!
//! Heights are measured from the vehicle's own plane, which a clod under one wheel or a turn
//! tilts by a degree or two against the ground around it: at 6.5 m that lifts flat ground
//! 0.17 m, into the obstacle band. The ground band's top is therefore raised by the return's
//! horizontal distance times tan [`GridParams::tilt_allowance_rad`] (2° by default; 0 is
//! RTAB-Map's fixed band).
//!
//! Known failure cases: ground that rises ahead of the vehicle (a hump, a change of grade)
//! more than that above the vehicle's plane is taken for an obstacle, as in RTAB-Map's local
//! grids (`grid::tests::a_rise_ahead_is_an_obstacle`).

use nalgebra::Isometry3;
use orchard_core::{Vec2, Vec3};

/// Value of an occupied cell (`nav_msgs/OccupancyGrid`).
pub const OCCUPIED: i8 = 100;
/// Value of a free cell.
pub const FREE: i8 = 0;
/// Value of a cell nothing was seen in.
pub const UNKNOWN: i8 = -1;

/// The height bands a return is sorted into, heights above the vehicle's ground plane (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeightBands {
    /// Returns below this are dropped.
    pub min_ground_m: f64,
    /// Returns from `min_ground_m` up to this are ground.
    pub max_ground_m: f64,
    /// Returns above this are overhead and dropped; `None`: no ceiling.
    pub max_obstacle_m: Option<f64>,
}

impl HeightBands {
    /// The second paper's filter (its Table A2 and Table 3, "balanced"): ground from 0.2 m to
    /// 0.6 m, no ceiling.
    pub fn paper() -> Self {
        HeightBands {
            min_ground_m: 0.2,
            max_ground_m: 0.6,
            max_obstacle_m: None,
        }
    }

    /// The unfiltered grid the paper compares against: everything from the ground up that is
    /// not ground (the lowest `ground_m`) is an obstacle, canopy included.
    pub fn unfiltered(ground_m: f64) -> Self {
        HeightBands {
            min_ground_m: f64::NEG_INFINITY,
            max_ground_m: ground_m,
            max_obstacle_m: None,
        }
    }

    /// For a vehicle of height `vehicle_height_m` that can drive over `clearance_m` of grass:
    /// ground below the clearance, obstacles up to the vehicle's height plus `margin_m`,
    /// overhead canopy above it dropped.
    pub fn for_vehicle(clearance_m: f64, vehicle_height_m: f64, margin_m: f64) -> Self {
        HeightBands {
            min_ground_m: f64::NEG_INFINITY,
            max_ground_m: clearance_m,
            max_obstacle_m: Some(vehicle_height_m + margin_m),
        }
    }

    /// Checks the bands are ordered: `min_ground_m` ≤ `max_ground_m` < `max_obstacle_m`.
    pub fn validate(&self) -> Result<(), String> {
        if self.max_ground_m.is_nan() || self.min_ground_m.is_nan() {
            return Err("ground heights must be numbers".into());
        }
        if self.min_ground_m > self.max_ground_m {
            return Err(format!(
                "min ground height {} m is above max ground height {} m",
                self.min_ground_m, self.max_ground_m
            ));
        }
        if let Some(top) = self.max_obstacle_m {
            if top.is_nan() || top <= self.max_ground_m {
                return Err(format!(
                    "max obstacle height {top} m must be above max ground height {} m",
                    self.max_ground_m
                ));
            }
        }
        Ok(())
    }

    /// Which band a return at height `h` falls in.
    pub fn classify(&self, h: f64) -> Band {
        if h < self.min_ground_m {
            Band::Dropped
        } else if h <= self.max_ground_m {
            Band::Ground
        } else if self.max_obstacle_m.is_some_and(|top| h > top) {
            Band::Overhead
        } else {
            Band::Obstacle
        }
    }
}

/// The band of one return.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Band {
    /// Below the ground band.
    Dropped,
    /// Ground: the cell is seen free.
    Ground,
    /// An obstacle.
    Obstacle,
    /// Above the ceiling.
    Overhead,
}

/// Grid geometry and the occupancy rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridParams {
    /// Cell size (m); the second paper's costmap uses 0.05 m (Table A3).
    pub resolution_m: f64,
    /// Obstacle returns that make a cell occupied.
    pub min_obstacle_hits: u32,
    /// And the least share of obstacle returns among the cell's obstacle returns and the beams
    /// that crossed it: a stray return (a spurious short range, a bird) in a cell that beams
    /// keep crossing is outvoted.
    pub min_hit_fraction: f64,
    /// Tilt of the vehicle's plane against the ground around it that is allowed for (rad):
    /// a return's height is lowered by its horizontal distance from the sensor times tan of
    /// this before it is judged. 0 judges every return by its height alone, as RTAB-Map does.
    pub tilt_allowance_rad: f64,
    /// Returns farther than this from the sensor are not used (m).
    pub max_range_m: f64,
    /// The cells a beam crossed on its way to a ground or obstacle return this near the sensor
    /// are seen free (m); the second paper's `raytrace_range` is 3 m (Table A3). 0: no ray
    /// tracing.
    pub raytrace_range_m: f64,
}

impl Default for GridParams {
    fn default() -> Self {
        GridParams {
            resolution_m: 0.05,
            min_obstacle_hits: 2,
            min_hit_fraction: 0.1,
            tilt_allowance_rad: 2f64.to_radians(),
            max_range_m: 15.0,
            raytrace_range_m: 3.0,
        }
    }
}

/// Where a grid's cells are: row-major, row 0 at the lowest y, as `nav_msgs/OccupancyGrid`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridGeometry {
    /// Cell size (m).
    pub resolution_m: f64,
    /// World position of the lower-left corner of cell (0, 0) (m).
    pub origin: Vec2,
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
}

impl GridGeometry {
    /// The cell holding world point `p`, if inside.
    pub fn cell_of(&self, p: Vec2) -> Option<(usize, usize)> {
        let cx = ((p.x - self.origin.x) / self.resolution_m).floor();
        let cy = ((p.y - self.origin.y) / self.resolution_m).floor();
        (cx >= 0.0 && cy >= 0.0 && (cx as usize) < self.width && (cy as usize) < self.height)
            .then(|| (cx as usize, cy as usize))
    }

    /// World position of the centre of cell (cx, cy).
    pub fn center(&self, cx: usize, cy: usize) -> Vec2 {
        self.origin + Vec2::new(cx as f64 + 0.5, cy as f64 + 0.5) * self.resolution_m
    }

    /// Index of cell (cx, cy) in the row-major cell list.
    pub fn index(&self, cx: usize, cy: usize) -> usize {
        cy * self.width + cx
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.width * self.height
    }

    /// Whether the grid has no cell.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A finished occupancy grid.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGrid {
    /// Where the cells are.
    pub geometry: GridGeometry,
    /// Cell values, row-major: [`OCCUPIED`], [`FREE`] or [`UNKNOWN`].
    pub cells: Vec<i8>,
}

impl OccupancyGrid {
    /// Value of cell (cx, cy).
    pub fn get(&self, cx: usize, cy: usize) -> i8 {
        self.cells[self.geometry.index(cx, cy)]
    }

    /// Number of cells with value `v`.
    pub fn count(&self, v: i8) -> usize {
        self.cells.iter().filter(|&&c| c == v).count()
    }
}

/// Accumulates returns into per-cell ground and obstacle counts over a region fixed up front.
#[derive(Debug, Clone)]
pub struct GridBuilder {
    bands: HeightBands,
    params: GridParams,
    geometry: GridGeometry,
    ground: Vec<u32>,
    obstacle: Vec<u32>,
    passed: Vec<u32>,
    tilt_slope: f64,
}

impl GridBuilder {
    /// A builder over the rectangle `[min, max]` (world metres).
    pub fn new(
        bands: HeightBands,
        params: GridParams,
        min: Vec2,
        max: Vec2,
    ) -> Result<Self, String> {
        bands.validate()?;
        if !(params.resolution_m > 0.0 && params.resolution_m.is_finite()) {
            return Err(format!(
                "resolution must be a positive number of metres, got {}",
                params.resolution_m
            ));
        }
        if !(0.0..=1.0).contains(&params.min_hit_fraction) {
            return Err(format!(
                "min hit fraction must be within 0-1, got {}",
                params.min_hit_fraction
            ));
        }
        if !(0.0..0.5).contains(&params.tilt_allowance_rad) {
            return Err(format!(
                "tilt allowance must be within 0-0.5 rad, got {}",
                params.tilt_allowance_rad
            ));
        }
        if !(params.max_range_m > 0.0) || !(params.raytrace_range_m >= 0.0) {
            return Err(format!(
                "ranges must be positive metres, got max range {} and ray-tracing range {}",
                params.max_range_m, params.raytrace_range_m
            ));
        }
        let size = max - min;
        if !(size.x > 0.0 && size.y > 0.0 && size.x.is_finite() && size.y.is_finite()) {
            return Err(format!(
                "the grid's extent must be positive, got {:.3} m × {:.3} m",
                size.x, size.y
            ));
        }
        let width = (size.x / params.resolution_m).ceil() as usize;
        let height = (size.y / params.resolution_m).ceil() as usize;
        // 12 bytes of counts per cell: 100 M cells is 1.2 GB.
        const MAX_CELLS: usize = 100_000_000;
        if width.saturating_mul(height) > MAX_CELLS {
            return Err(format!(
                "{width} × {height} cells is more than {MAX_CELLS}: use a coarser resolution"
            ));
        }
        Ok(GridBuilder {
            bands,
            params,
            geometry: GridGeometry {
                resolution_m: params.resolution_m,
                origin: min,
                width,
                height,
            },
            ground: vec![0; width * height],
            obstacle: vec![0; width * height],
            passed: vec![0; width * height],
            tilt_slope: params.tilt_allowance_rad.tan(),
        })
    }

    /// Adds one return at world point `p`, seen from `sensor`, with the vehicle's base pose
    /// `base` (world ← base_link) at the beam's instant. Returns the band it fell in.
    pub fn add(&mut self, p: Vec3, sensor: Vec3, base: &Isometry3<f64>) -> Band {
        let range = (p - sensor).norm();
        if range > self.params.max_range_m {
            return Band::Dropped;
        }
        // Height above the base plane: the offset from the base along its up axis.
        let up = base.rotation * Vec3::z();
        let h = up.dot(&(p - base.translation.vector));
        // Ground seen far off lies above the vehicle's plane by the plane's own small tilt
        // against it (a wheel on a clod, a turn): the ground band's top rises with distance.
        let reach = (p.xy() - sensor.xy()).norm();
        let band = self.bands.classify(h - reach * self.tilt_slope);
        if let Some((cx, cy)) = self.geometry.cell_of(p.xy()) {
            let i = self.geometry.index(cx, cy);
            match band {
                Band::Ground => self.ground[i] += 1,
                Band::Obstacle => self.obstacle[i] += 1,
                Band::Dropped | Band::Overhead => {}
            }
        }
        if matches!(band, Band::Ground | Band::Obstacle) && range <= self.params.raytrace_range_m {
            self.trace(sensor.xy(), p.xy());
        }
        band
    }

    /// Counts a pass in every cell the segment `a` → `b` crosses before `b`'s own cell
    /// (Amanatides & Woo's grid traversal).
    fn trace(&mut self, a: Vec2, b: Vec2) {
        let r = self.geometry.resolution_m;
        let to_cell = |p: Vec2| ((p - self.geometry.origin) / r).map(|v| v.floor() as i64);
        let (start, end) = (to_cell(a), to_cell(b));
        let d = b - a;
        let step = d.map(|v| if v > 0.0 { 1i64 } else { -1 });
        let mut cell = start;
        // Distance along the segment (as a fraction) to the next x and y cell boundary.
        let next = |axis: usize, c: i64| {
            let edge = self.geometry.origin[axis] + (c + (step[axis] > 0) as i64) as f64 * r;
            if d[axis] == 0.0 {
                f64::INFINITY
            } else {
                (edge - a[axis]) / d[axis]
            }
        };
        let mut t_max = Vec2::new(next(0, cell.x), next(1, cell.y));
        let t_delta = d.map(|v| if v == 0.0 { f64::INFINITY } else { r / v.abs() });
        let steps = (end - start).map(|v| v.unsigned_abs()).sum();
        for _ in 0..steps {
            let g = &self.geometry;
            if cell.x >= 0
                && cell.y >= 0
                && (cell.x as usize) < g.width
                && (cell.y as usize) < g.height
            {
                self.passed[g.index(cell.x as usize, cell.y as usize)] += 1;
            }
            if t_max.x < t_max.y {
                cell.x += step.x;
                t_max.x += t_delta.x;
            } else {
                cell.y += step.y;
                t_max.y += t_delta.y;
            }
        }
    }

    /// The grid: occupied where enough obstacle returns fell, free where ground was seen.
    pub fn finish(&self) -> OccupancyGrid {
        let cells = self
            .ground
            .iter()
            .zip(&self.obstacle)
            .zip(&self.passed)
            .map(|((&g, &o), &p)| {
                if o >= self.params.min_obstacle_hits
                    && o as f64 >= self.params.min_hit_fraction * (o + p) as f64
                {
                    OCCUPIED
                } else if g > 0 || o > 0 || p > 0 {
                    FREE
                } else {
                    UNKNOWN
                }
            })
            .collect();
        OccupancyGrid {
            geometry: self.geometry,
            cells,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn level() -> Isometry3<f64> {
        Isometry3::identity()
    }

    #[test]
    fn the_paper_s_bands_keep_trunks_and_drop_weeds_and_twigs() {
        let b = HeightBands::paper();
        assert_eq!(b.classify(0.1), Band::Dropped);
        assert_eq!(b.classify(0.3), Band::Ground, "a weed or a low twig");
        assert_eq!(b.classify(0.6), Band::Ground);
        assert_eq!(b.classify(0.61), Band::Obstacle);
        assert_eq!(b.classify(3.0), Band::Obstacle, "no ceiling");
        let v = HeightBands::for_vehicle(0.15, 1.9, 0.2);
        assert_eq!(v.classify(0.1), Band::Ground);
        assert_eq!(v.classify(1.0), Band::Obstacle);
        assert_eq!(v.classify(2.2), Band::Overhead, "canopy above the vehicle");
    }

    #[test]
    fn disordered_bands_and_bad_geometry_are_refused_with_the_numbers() {
        let mut b = HeightBands::paper();
        b.min_ground_m = 0.7;
        assert!(b.validate().unwrap_err().contains("0.7"));
        let c = HeightBands::for_vehicle(0.5, 0.2, 0.1);
        assert!(c.validate().unwrap_err().contains("max obstacle height"));
        let p = GridParams {
            resolution_m: 0.0,
            ..GridParams::default()
        };
        let e = GridBuilder::new(HeightBands::paper(), p, Vec2::zeros(), Vec2::new(1.0, 1.0))
            .unwrap_err();
        assert!(e.contains("resolution"), "{e}");
        let e = GridBuilder::new(
            HeightBands::paper(),
            GridParams::default(),
            Vec2::zeros(),
            Vec2::new(-1.0, 1.0),
        )
        .unwrap_err();
        assert!(e.contains("extent"), "{e}");
    }

    #[test]
    fn cells_are_occupied_free_or_unknown_by_what_fell_in_them() {
        let params = GridParams {
            resolution_m: 0.5,
            min_obstacle_hits: 2,
            min_hit_fraction: 0.1,
            tilt_allowance_rad: 0.0,
            max_range_m: 10.0,
            raytrace_range_m: 0.0,
        };
        let mut g = GridBuilder::new(
            HeightBands::for_vehicle(0.15, 1.5, 0.1),
            params,
            Vec2::zeros(),
            Vec2::new(2.0, 2.0),
        )
        .unwrap();
        let s = Vec3::new(0.0, 0.0, 1.0);
        // A trunk in cell (1, 1): two returns at 0.5 m and 1 m.
        g.add(Vec3::new(0.7, 0.7, 0.5), s, &level());
        g.add(Vec3::new(0.7, 0.7, 1.0), s, &level());
        // Ground in cell (0, 0); one stray obstacle return in cell (3, 0) is not enough.
        g.add(Vec3::new(0.2, 0.2, 0.0), s, &level());
        g.add(Vec3::new(1.7, 0.2, 0.8), s, &level());
        // Canopy over cell (2, 3) is overhead; beyond the range nothing counts.
        assert_eq!(g.add(Vec3::new(1.2, 1.7, 2.5), s, &level()), Band::Overhead);
        assert_eq!(g.add(Vec3::new(30.0, 0.0, 0.5), s, &level()), Band::Dropped);
        let grid = g.finish();
        assert_eq!((grid.geometry.width, grid.geometry.height), (4, 4));
        assert_eq!(grid.get(1, 1), OCCUPIED);
        assert_eq!(grid.get(0, 0), FREE);
        assert_eq!(grid.get(3, 0), FREE, "one obstacle return is not enough");
        assert_eq!(grid.get(2, 3), UNKNOWN);
        assert_eq!(grid.count(UNKNOWN), 13);
        assert_eq!(grid.geometry.cell_of(Vec2::new(0.7, 0.7)), Some((1, 1)));
        assert_eq!(grid.geometry.cell_of(Vec2::new(-0.1, 0.7)), None);
        assert!((grid.geometry.center(1, 1) - Vec2::new(0.75, 0.75)).norm() < 1e-12);
    }

    #[test]
    fn heights_are_measured_from_the_vehicle_s_plane() {
        // The vehicle stands 1 m up a slope, pitched 10° nose up; a point on the slope's
        // plane 3 m ahead of it is ground, not an obstacle 0.5 m up.
        let pitch = 10f64.to_radians();
        let base = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 1.0),
            UnitQuaternion::from_euler_angles(0.0, -pitch, 0.0),
        );
        let ahead = base * nalgebra::Point3::new(3.0, 0.0, 0.05);
        let mut g = GridBuilder::new(
            HeightBands::for_vehicle(0.15, 1.5, 0.1),
            GridParams::default(),
            Vec2::new(-5.0, -5.0),
            Vec2::new(5.0, 5.0),
        )
        .unwrap();
        assert!(ahead.z > 1.5, "0.5 m above the vehicle's base in the world");
        assert_eq!(
            g.add(ahead.coords, base.translation.vector, &base),
            Band::Ground
        );
    }

    #[test]
    fn a_rise_ahead_is_an_obstacle() {
        // Level vehicle; the ground 4 m ahead rises 0.4 m (a hump): above a 0.15 m clearance
        // plus the 2° tilt allowance (0.14 m at 4 m).
        let mut g = GridBuilder::new(
            HeightBands::for_vehicle(0.15, 1.5, 0.1),
            GridParams::default(),
            Vec2::new(-5.0, -5.0),
            Vec2::new(5.0, 5.0),
        )
        .unwrap();
        assert_eq!(
            g.add(Vec3::new(4.0, 0.0, 0.4), Vec3::new(0.0, 0.0, 1.0), &level()),
            Band::Obstacle
        );
    }

    #[test]
    fn a_beam_clears_the_cells_it_crossed_but_not_its_own() {
        let params = GridParams {
            resolution_m: 1.0,
            min_obstacle_hits: 1,
            min_hit_fraction: 0.1,
            tilt_allowance_rad: 0.0,
            max_range_m: 10.0,
            raytrace_range_m: 5.0,
        };
        let mut g = GridBuilder::new(
            HeightBands::for_vehicle(0.15, 1.5, 0.1),
            params,
            Vec2::zeros(),
            Vec2::new(6.0, 4.0),
        )
        .unwrap();
        // From (0.5, 0.5) to an obstacle at (3.5, 2.5): the crossed cells are free.
        g.add(Vec3::new(3.5, 2.5, 0.5), Vec3::new(0.5, 0.5, 1.0), &level());
        // A beam beyond the ray-tracing range clears nothing.
        g.add(Vec3::new(5.5, 3.5, 0.0), Vec3::new(0.5, 3.5, 1.0), &level());
        let grid = g.finish();
        assert_eq!(grid.get(3, 2), OCCUPIED);
        let free: Vec<(usize, usize)> = (0..4)
            .flat_map(|y| (0..6).map(move |x| (x, y)))
            .filter(|&(x, y)| grid.get(x, y) == FREE)
            .collect();
        // The segment crosses (0,0) (1,0) (1,1) (2,1) (2,2) before (3,2); (5,3) is the far
        // beam's ground return.
        assert_eq!(free, vec![(0, 0), (1, 0), (1, 1), (2, 1), (2, 2), (5, 3)]);
    }

    #[test]
    fn a_stray_return_in_a_cell_beams_keep_crossing_is_outvoted() {
        let params = GridParams {
            resolution_m: 1.0,
            min_obstacle_hits: 2,
            min_hit_fraction: 0.1,
            tilt_allowance_rad: 0.0,
            max_range_m: 10.0,
            raytrace_range_m: 5.0,
        };
        let bands = HeightBands::for_vehicle(0.15, 1.5, 0.1);
        let mut g = GridBuilder::new(bands, params, Vec2::zeros(), Vec2::new(6.0, 1.0)).unwrap();
        let s = Vec3::new(0.5, 0.5, 1.0);
        // Two stray returns in cell 2, and 30 beams across it to a post in cell 4.
        for _ in 0..2 {
            g.add(Vec3::new(2.5, 0.5, 0.8), s, &level());
        }
        for _ in 0..30 {
            g.add(Vec3::new(4.5, 0.5, 0.8), s, &level());
        }
        let grid = g.finish();
        assert_eq!(grid.get(2, 0), FREE, "2 hits against 30 passes");
        assert_eq!(grid.get(4, 0), OCCUPIED);
    }

    #[test]
    fn far_ground_lifted_by_the_vehicle_s_tilt_stays_ground() {
        // Flat ground 6.5 m off, 0.17 m above a plane tilted 1.5° (measured on `flat`).
        let far = Vec3::new(6.5, 0.0, 0.17);
        let sensor = Vec3::new(0.0, 0.0, 0.5);
        let bands = HeightBands::unfiltered(0.15);
        let mut with = GridBuilder::new(
            bands,
            GridParams::default(),
            Vec2::new(-1.0, -1.0),
            Vec2::new(8.0, 1.0),
        )
        .unwrap();
        assert_eq!(with.add(far, sensor, &level()), Band::Ground);
        // A trunk's return 0.5 m up at the same distance is still an obstacle.
        assert_eq!(
            with.add(Vec3::new(6.5, 0.0, 0.5), sensor, &level()),
            Band::Obstacle
        );
        let mut without = GridBuilder::new(
            bands,
            GridParams {
                tilt_allowance_rad: 0.0,
                ..GridParams::default()
            },
            Vec2::new(-1.0, -1.0),
            Vec2::new(8.0, 1.0),
        )
        .unwrap();
        assert_eq!(without.add(far, sensor, &level()), Band::Obstacle);
    }
}
