//! The ray-casting scene: trunks and posts as vertical cylinders, porous canopies as spheroids,
//! and the terrain, behind a uniform 2D grid traversed by Amanatides–Woo DDA.
//!
//! A laser entering a canopy travels a free path ℓ ~ Exp(μ) (μ = foliage extinction per metre)
//! before it hits a leaf; when ℓ exceeds the chord through the canopy it passes through the gap.
//! The draw is a hash of the ray's key and the canopy's id, so a scene answers the same ray the
//! same way every time, whatever the order of the queries.

use orchard_core::{Vec2, Vec3};

use crate::terrain::{Terrain, BLOCK_M};

/// Grid cell size of the spatial index (m).
pub const GRID_CELL_M: f64 = 2.0;
/// Largest ray-march step when searching the ground intersection (m).
const GROUND_STEP_M: f64 = 2.0;
/// Smallest ray-march step; a crossing is then located by bisection (m).
const GROUND_MIN_STEP_M: f64 = 0.05;
/// Rays whose stretch inside the ground's height band is longer than this look for objects
/// before the ground (m).
const SHALLOW_RAY_BAND_M: f64 = 4.0;
/// False-position refinements of a ground hit.
const GROUND_REFINEMENTS: usize = 3;

/// What a ray hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Material {
    /// Soil or grass.
    Ground,
    /// Tree trunk.
    Bark,
    /// Leaves and twigs.
    Foliage,
    /// Bare post.
    Post,
    /// Retro-reflective tape on an end-of-row post.
    Tape,
    /// A retro-reflective object that is not a landmark (sign, vest).
    FalseReflector,
    /// A person's clothes and skin.
    Clothing,
    /// A plastic fruit bin.
    Plastic,
}

impl Material {
    /// Whether the surface is retro-reflective (returns high intensity at any incidence).
    pub fn is_retro(self) -> bool {
        matches!(self, Material::Tape | Material::FalseReflector)
    }
    /// Diffuse reflectivity in [0, 1] of a non-retro surface at the scanner's wavelength.
    pub fn reflectivity(self) -> f64 {
        match self {
            Material::Ground => 0.25,
            Material::Bark => 0.35,
            Material::Foliage => 0.45,
            Material::Post => 0.5,
            Material::Clothing => 0.4,
            Material::Plastic => 0.6,
            Material::Tape | Material::FalseReflector => 1.0,
        }
    }
}

/// What an object is, for ground truth and debugging.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjectKind {
    /// Trunk of tree `i` (index into `World::trees`).
    Trunk(usize),
    /// Canopy of tree `i`.
    Canopy(usize),
    /// Landmark post `i` (index into `World::landmarks`).
    Post(usize),
    /// False reflector `i` (index into `World::reflectors`).
    Reflector(usize),
    /// Placed obstacle `i` (index into `World::obstacles`).
    Obstacle(usize),
}

/// Geometry of one object, in world coordinates.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// Vertical cylinder from `z0` to `z1`; rays hitting it within `band` see `band_material`.
    Cylinder {
        /// Axis position.
        center: Vec2,
        /// Radius.
        radius: f64,
        /// Bottom height.
        z0: f64,
        /// Top height.
        z1: f64,
        /// Surface material.
        material: Material,
        /// Optional band `[lo, hi]` of another material (tape).
        band: Option<(f64, f64, Material)>,
    },
    /// Box standing on the ground: a rectangle of half-sizes `half` (along, across `heading`)
    /// around `center`, from `z0` to `z1`.
    Box {
        /// Centre of the rectangle.
        center: Vec2,
        /// Half length (along the heading) and half width (m).
        half: [f64; 2],
        /// Direction of the length (rad, world frame).
        heading: f64,
        /// Bottom height.
        z0: f64,
        /// Top height.
        z1: f64,
        /// Surface material.
        material: Material,
    },
    /// Porous spheroid with horizontal semi-axis `a`, vertical semi-axis `b`.
    Spheroid {
        /// Centre.
        center: Vec3,
        /// Horizontal semi-axis.
        a: f64,
        /// Vertical semi-axis.
        b: f64,
        /// Extinction coefficient μ (1/m).
        density: f64,
    },
}

impl Shape {
    fn footprint(&self) -> (Vec2, f64) {
        match self {
            Shape::Cylinder { center, radius, .. } => (*center, *radius),
            Shape::Box { center, half, .. } => (*center, half[0].hypot(half[1])),
            Shape::Spheroid { center, a, .. } => (center.xy(), *a),
        }
    }
}

/// One object of the scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    /// What it is.
    pub kind: ObjectKind,
    /// Its geometry.
    pub shape: Shape,
}

/// A ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance along the (unit) ray (m).
    pub range: f64,
    /// Surface material at the hit.
    pub material: Material,
    /// |cos| of the incidence angle between the ray and the surface normal.
    pub cos_incidence: f64,
    /// Index of the object hit (`None` for the ground).
    pub object: Option<usize>,
}

/// Per-caller scratch space that makes repeated casts allocation-free.
#[derive(Debug, Default, Clone)]
pub struct CastScratch {
    stamp: Vec<u32>,
    counter: u32,
}

/// The scene: objects, spatial index and terrain.
#[derive(Debug, Clone)]
pub struct Scene {
    objects: Vec<Object>,
    terrain: Terrain,
    x0: f64,
    y0: f64,
    nx: usize,
    ny: usize,
    cell_start: Vec<u32>,
    cell_items: Vec<u32>,
}

/// SplitMix64 finaliser: a well-mixed 64-bit hash.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Uniform draw in (0, 1) from a hash.
pub fn unit_from_hash(h: u64) -> f64 {
    ((h >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
}

impl Scene {
    /// Indexes `objects` on a grid covering `bounds` (world min, max corners).
    pub fn new(objects: Vec<Object>, terrain: Terrain, bounds: (Vec2, Vec2)) -> Self {
        let x0 = bounds.0.x;
        let y0 = bounds.0.y;
        let nx = (((bounds.1.x - x0) / GRID_CELL_M).ceil() as usize).max(1);
        let ny = (((bounds.1.y - y0) / GRID_CELL_M).ceil() as usize).max(1);
        let mut buckets: Vec<Vec<u32>> = vec![Vec::new(); nx * ny];
        for (k, o) in objects.iter().enumerate() {
            let (c, r) = o.shape.footprint();
            let i0 = (((c.x - r - x0) / GRID_CELL_M).floor().max(0.0) as usize).min(nx - 1);
            let i1 = (((c.x + r - x0) / GRID_CELL_M).floor().max(0.0) as usize).min(nx - 1);
            let j0 = (((c.y - r - y0) / GRID_CELL_M).floor().max(0.0) as usize).min(ny - 1);
            let j1 = (((c.y + r - y0) / GRID_CELL_M).floor().max(0.0) as usize).min(ny - 1);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    buckets[j * nx + i].push(k as u32);
                }
            }
        }
        let mut cell_start = Vec::with_capacity(nx * ny + 1);
        let mut cell_items = Vec::new();
        cell_start.push(0);
        for b in &buckets {
            cell_items.extend_from_slice(b);
            cell_start.push(cell_items.len() as u32);
        }
        Scene {
            objects,
            terrain,
            x0,
            y0,
            nx,
            ny,
            cell_start,
            cell_items,
        }
    }

    /// The objects.
    pub fn objects(&self) -> &[Object] {
        &self.objects
    }

    /// The terrain.
    pub fn terrain(&self) -> &Terrain {
        &self.terrain
    }

    /// A fresh scratch buffer for [`Scene::cast`].
    pub fn scratch(&self) -> CastScratch {
        CastScratch {
            stamp: vec![0; self.objects.len()],
            counter: 0,
        }
    }

    /// Casts a ray from `origin` along unit `dir` up to `max_range`; `key` seeds the porous
    /// canopy draws. Returns the nearest hit, if any.
    pub fn cast(
        &self,
        origin: Vec3,
        dir: Vec3,
        max_range: f64,
        key: u64,
        scratch: &mut CastScratch,
    ) -> Option<Hit> {
        self.cast_with(origin, dir, max_range, Foliage::Porous(key), scratch)
    }

    /// Casts a ray that stops at a canopy's outer surface, as a camera sees a crown: the
    /// same point of the crown whatever the ray, so a view of it is the same from every
    /// viewpoint (a laser's porous free path is drawn per ray instead).
    pub fn cast_opaque(
        &self,
        origin: Vec3,
        dir: Vec3,
        max_range: f64,
        scratch: &mut CastScratch,
    ) -> Option<Hit> {
        self.cast_with(origin, dir, max_range, Foliage::Opaque, scratch)
    }

    fn cast_with(
        &self,
        origin: Vec3,
        dir: Vec3,
        max_range: f64,
        foliage: Foliage,
        scratch: &mut CastScratch,
    ) -> Option<Hit> {
        // Steep rays find the ground quickly: search it first to bound the object search.
        // Shallow rays cross the ground band over a long stretch: find objects first instead.
        let band = self.ground_interval(origin, dir, max_range);
        let ground_first = band.is_some_and(|(a, b)| b - a <= SHALLOW_RAY_BAND_M);
        let mut best: Option<Hit> = if ground_first {
            self.cast_ground(origin, dir, max_range)
        } else {
            None
        };
        let mut limit = best.map_or(max_range, |h| h.range);
        if scratch.stamp.len() != self.objects.len() {
            *scratch = self.scratch();
        }
        scratch.counter = scratch.counter.wrapping_add(1);
        if scratch.counter == 0 {
            scratch.stamp.iter_mut().for_each(|s| *s = 0);
            scratch.counter = 1;
        }
        let stamp = scratch.counter;

        // Amanatides–Woo traversal of the grid cells the ray's ground track crosses.
        let (dx, dy) = (dir.x, dir.y);
        let fx = (origin.x - self.x0) / GRID_CELL_M;
        let fy = (origin.y - self.y0) / GRID_CELL_M;
        let mut i = fx.floor() as i64;
        let mut j = fy.floor() as i64;
        let step_i: i64 = if dx > 0.0 { 1 } else { -1 };
        let step_j: i64 = if dy > 0.0 { 1 } else { -1 };
        let t_delta_x = if dx.abs() > 1e-12 {
            GRID_CELL_M / dx.abs()
        } else {
            f64::INFINITY
        };
        let t_delta_y = if dy.abs() > 1e-12 {
            GRID_CELL_M / dy.abs()
        } else {
            f64::INFINITY
        };
        let mut t_max_x = if dx.abs() > 1e-12 {
            let next = if dx > 0.0 { (i + 1) as f64 } else { i as f64 };
            (next - fx) * GRID_CELL_M / dx
        } else {
            f64::INFINITY
        };
        let mut t_max_y = if dy.abs() > 1e-12 {
            let next = if dy > 0.0 { (j + 1) as f64 } else { j as f64 };
            (next - fy) * GRID_CELL_M / dy
        } else {
            f64::INFINITY
        };
        let mut t_enter = 0.0;
        loop {
            if t_enter > limit {
                break;
            }
            if i >= 0 && j >= 0 && (i as usize) < self.nx && (j as usize) < self.ny {
                let cell = j as usize * self.nx + i as usize;
                let (s, e) = (
                    self.cell_start[cell] as usize,
                    self.cell_start[cell + 1] as usize,
                );
                for &k in &self.cell_items[s..e] {
                    let k = k as usize;
                    if scratch.stamp[k] == stamp {
                        continue;
                    }
                    scratch.stamp[k] = stamp;
                    if let Some(h) =
                        intersect(&self.objects[k].shape, origin, dir, limit, foliage, k)
                    {
                        limit = h.range;
                        best = Some(Hit {
                            object: Some(k),
                            ..h
                        });
                    }
                }
            } else {
                // Outside the grid and moving away from it: nothing more to find.
                let leaving = (i < 0 && step_i < 0)
                    || (j < 0 && step_j < 0)
                    || (i >= self.nx as i64 && step_i > 0)
                    || (j >= self.ny as i64 && step_j > 0);
                if leaving {
                    break;
                }
            }
            if t_max_x < t_max_y {
                t_enter = t_max_x;
                t_max_x += t_delta_x;
                i += step_i;
            } else {
                t_enter = t_max_y;
                t_max_y += t_delta_y;
                j += step_j;
            }
            if !t_enter.is_finite() {
                break;
            }
        }
        if !ground_first && band.is_some() {
            if let Some(g) = self.cast_ground(origin, dir, limit) {
                best = Some(g);
            }
        }
        best
    }

    /// Stretch [ta, tb] of the ray (within `max_range`) where it lies inside the terrain's
    /// height band, so where a ground hit is possible; `None` when there is none.
    fn ground_interval(&self, o: Vec3, d: Vec3, max_range: f64) -> Option<(f64, f64)> {
        let t = &self.terrain;
        let g = t.plane_gradient();
        // f(t) = z(t) − plane(p(t)) is linear in t; the ground lies where f ∈ band.
        let f0 = o.z - t.plane(o.xy());
        let s = d.z - (g.x * d.x + g.y * d.y);
        let (lo, hi) = if t.in_sampled_area(o.xy()) {
            t.band()
        } else {
            (-1e3, 1e3)
        };
        let (mut ta, mut tb) = (0.0f64, max_range);
        if s.abs() < 1e-12 {
            if f0 < lo || f0 > hi {
                return None;
            }
        } else {
            let t_lo = (lo - f0) / s;
            let t_hi = (hi - f0) / s;
            let (a, b) = if t_lo < t_hi {
                (t_lo, t_hi)
            } else {
                (t_hi, t_lo)
            };
            ta = ta.max(a);
            tb = tb.min(b);
        }
        (ta <= tb).then_some((ta, tb))
    }

    /// First intersection of the ray with the ground, by marching within the height band.
    fn cast_ground(&self, o: Vec3, d: Vec3, max_range: f64) -> Option<Hit> {
        let t = &self.terrain;
        let (ta, tb) = self.ground_interval(o, d, max_range)?;
        let gap = |tt: f64| o.z + tt * d.z - t.height(Vec2::new(o.x + tt * d.x, o.y + tt * d.y));
        if gap(ta) <= 0.0 {
            // Starts below the surface (sensor inside a bump): no valid return.
            if ta <= 1e-9 {
                return None;
            }
            return self.finish_ground(o, d, ta);
        }
        // Walk the coarse terrain blocks the ray crosses (Amanatides–Woo); skip a block when
        // the ray stays above its highest ground, sphere-trace inside it otherwise.
        let b0 = t.block_origin();
        let start = o + d * ta;
        let (mut i, mut j) = t.block_index(start.xy());
        let step_i: i64 = if d.x > 0.0 { 1 } else { -1 };
        let step_j: i64 = if d.y > 0.0 { 1 } else { -1 };
        let next_boundary = |coord: f64, origin: f64, idx: i64, dir: f64| -> f64 {
            if dir.abs() < 1e-12 {
                return f64::INFINITY;
            }
            let edge = origin + (if dir > 0.0 { idx + 1 } else { idx }) as f64 * BLOCK_M;
            (edge - coord) / dir
        };
        let mut t_max_x = ta + next_boundary(start.x, b0.x, i, d.x);
        let mut t_max_y = ta + next_boundary(start.y, b0.y, j, d.y);
        let t_delta_x = if d.x.abs() > 1e-12 {
            BLOCK_M / d.x.abs()
        } else {
            f64::INFINITY
        };
        let t_delta_y = if d.y.abs() > 1e-12 {
            BLOCK_M / d.y.abs()
        } else {
            f64::INFINITY
        };
        let mut t_in = ta;
        while t_in < tb {
            let t_out = t_max_x.min(t_max_y).min(tb);
            let (hmax, slope) = match t.block(i, j) {
                Some(bb) => (bb.max_height, bb.max_slope),
                None => (f64::INFINITY, t.max_slope()),
            };
            let z_low = (o.z + t_in * d.z).min(o.z + t_out * d.z);
            if z_low <= hmax {
                if let Some(hit) = self.trace_segment(o, d, t_in, t_out, d.z.abs() + slope, &gap) {
                    return self.finish_ground(o, d, hit);
                }
            }
            t_in = t_out;
            if t_max_x < t_max_y {
                t_max_x += t_delta_x;
                i += step_i;
            } else {
                t_max_y += t_delta_y;
                j += step_j;
            }
        }
        None
    }

    /// Sphere tracing of the gap over [t_in, t_out] with the rate bound `rate`, then bisection
    /// of the first sign change.
    fn trace_segment(
        &self,
        _o: Vec3,
        _d: Vec3,
        t_in: f64,
        t_out: f64,
        rate: f64,
        gap: &dyn Fn(f64) -> f64,
    ) -> Option<f64> {
        let mut prev_t = t_in;
        let mut g = gap(t_in);
        let mut g_prev = g;
        if g <= 0.0 {
            return Some(t_in);
        }
        let mut tt = t_in;
        while tt < t_out {
            tt = (tt + (g / rate).clamp(GROUND_MIN_STEP_M, GROUND_STEP_M)).min(t_out);
            g = gap(tt);
            if g <= 0.0 {
                // Regula falsi on the bracket [prev_t, tt]: the surface is smooth at this scale.
                let (mut a, mut ga, mut b, mut gb) = (prev_t, g_prev, tt, g);
                for _ in 0..GROUND_REFINEMENTS {
                    let m = a + (b - a) * ga / (ga - gb);
                    let gm = gap(m);
                    if gm > 0.0 {
                        (a, ga) = (m, gm);
                    } else {
                        (b, gb) = (m, gm);
                    }
                }
                return Some(a + (b - a) * ga / (ga - gb));
            }
            prev_t = tt;
            g_prev = g;
        }
        None
    }

    fn finish_ground(&self, o: Vec3, d: Vec3, tt: f64) -> Option<Hit> {
        let p = Vec2::new(o.x + tt * d.x, o.y + tt * d.y);
        let g = self.terrain.gradient(p);
        let n = Vec3::new(-g.x, -g.y, 1.0).normalize();
        Some(Hit {
            range: tt,
            material: Material::Ground,
            cos_incidence: n.dot(&d).abs(),
            object: None,
        })
    }
}

/// How a ray meets a porous canopy.
#[derive(Debug, Clone, Copy)]
enum Foliage {
    /// A laser: free path drawn from the ray's key.
    Porous(u64),
    /// A camera: the crown's outer surface.
    Opaque,
}

/// Nearest intersection of a ray with one shape closer than `limit`.
fn intersect(
    shape: &Shape,
    o: Vec3,
    d: Vec3,
    limit: f64,
    foliage: Foliage,
    id: usize,
) -> Option<Hit> {
    match *shape {
        Shape::Cylinder {
            center,
            radius,
            z0,
            z1,
            material,
            band,
        } => {
            let px = o.x - center.x;
            let py = o.y - center.y;
            let a = d.x * d.x + d.y * d.y;
            if a < 1e-12 {
                return None;
            }
            let b = px * d.x + py * d.y;
            let c = px * px + py * py - radius * radius;
            if c <= 0.0 {
                return None; // origin inside the cylinder
            }
            let disc = b * b - a * c;
            if disc < 0.0 {
                return None;
            }
            let t = (-b - disc.sqrt()) / a;
            if t <= 0.0 || t >= limit {
                return None;
            }
            let z = o.z + t * d.z;
            if z < z0 || z > z1 {
                return None;
            }
            let nx = (px + t * d.x) / radius;
            let ny = (py + t * d.y) / radius;
            let cos = (nx * d.x + ny * d.y).abs();
            let mat = match band {
                Some((lo, hi, m)) if z >= lo && z <= hi => m,
                _ => material,
            };
            Some(Hit {
                range: t,
                material: mat,
                cos_incidence: cos,
                object: None,
            })
        }
        Shape::Box {
            center,
            half,
            heading,
            z0,
            z1,
            material,
        } => {
            // Slabs in the box frame: x along the heading, y across, z up.
            let (sn, cs) = heading.sin_cos();
            let (px, py) = (o.x - center.x, o.y - center.y);
            let local_o = [cs * px + sn * py, -sn * px + cs * py, o.z];
            let local_d = [cs * d.x + sn * d.y, -sn * d.x + cs * d.y, d.z];
            let lo = [-half[0], -half[1], z0];
            let hi = [half[0], half[1], z1];
            let (mut t_in, mut t_out, mut axis) = (f64::NEG_INFINITY, f64::INFINITY, 0);
            for k in 0..3 {
                if local_d[k].abs() < 1e-12 {
                    if local_o[k] < lo[k] || local_o[k] > hi[k] {
                        return None;
                    }
                    continue;
                }
                let a = (lo[k] - local_o[k]) / local_d[k];
                let b = (hi[k] - local_o[k]) / local_d[k];
                let (a, b) = if a < b { (a, b) } else { (b, a) };
                if a > t_in {
                    t_in = a;
                    axis = k;
                }
                t_out = t_out.min(b);
            }
            if t_in > t_out || t_in <= 0.0 || t_in >= limit {
                return None; // missed, origin inside, or beyond the limit
            }
            let cos = local_d[axis].abs();
            Some(Hit {
                range: t_in,
                material,
                cos_incidence: cos,
                object: None,
            })
        }
        Shape::Spheroid {
            center,
            a,
            b,
            density,
        } => {
            let k = a / b;
            let q = Vec3::new(o.x - center.x, o.y - center.y, (o.z - center.z) * k);
            let dd = Vec3::new(d.x, d.y, d.z * k);
            let aa = dd.norm_squared();
            let bb = q.dot(&dd);
            let cc = q.norm_squared() - a * a;
            let disc = bb * bb - aa * cc;
            if disc <= 0.0 {
                return None;
            }
            let sq = disc.sqrt();
            let t1 = (-bb - sq) / aa;
            let t2 = (-bb + sq) / aa;
            if t2 <= 0.0 {
                return None;
            }
            let t_in = t1.max(0.0);
            if t_in >= limit || density <= 0.0 {
                return None;
            }
            let key = match foliage {
                Foliage::Porous(key) => key,
                Foliage::Opaque => {
                    if t1 <= 0.0 {
                        return None; // inside the crown: the camera sees past it
                    }
                    let n = (q + dd * t1)
                        .component_mul(&Vec3::new(1.0, 1.0, k))
                        .normalize();
                    return Some(Hit {
                        range: t1,
                        material: Material::Foliage,
                        cos_incidence: n.dot(&d).abs(),
                        object: None,
                    });
                }
            };
            let h = mix64(key ^ mix64(id as u64 + 0x5EED));
            let free_path = -unit_from_hash(h).ln() / density;
            let t = t_in + free_path;
            if t >= t2 || t >= limit {
                return None;
            }
            // Leaves face every way: incidence drawn from the same hash.
            let cos = 0.2 + 0.8 * unit_from_hash(mix64(h));
            Some(Hit {
                range: t,
                material: Material::Foliage,
                cos_incidence: cos,
                object: None,
            })
        }
    }
}
