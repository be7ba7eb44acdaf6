//! The vehicle's attitude from the ground it drives over, fused with the trunk lean of
//! [`crate::attitude`].
//!
//! The trunks give the tilt against gravity, but only as an average over a window of a few
//! seconds: on rough ground the vehicle rocks faster than that, by a couple of degrees, and
//! the returns placed with the smoothed tilt are off by that much. The rocking is the terrain
//! under the four wheels, and the lidar sees that terrain a few metres before the wheels
//! reach it. So the attitude is solved as one least-squares problem over the drive
//! (linearised and iterated, Gauss-Newton; the normal equations are banded in time and solved
//! with the project's sparse Cholesky). The unknowns of each sample k (every
//! [`SAMPLE_STEP_S`]) are the ground heights under its four wheels, at (0 or L, ±T/2) in the
//! body axes (L the wheelbase, T the track). The body's pose is the plane they fit, as a
//! sprung four-wheeled vehicle (and the simulator) sits: z_k the rear axle's mean height,
//! tan p_k = −(front − rear)/L, tan r_k = (left − right)/T from the axles' and sides' means.
//!
//! - **Ground under the wheels.** A ground return p seen at time j in the body frame lies at
//!   height z_j + [R_y(p_j)·R_x(r_j)·p]_z. When a wheel of sample k later stands within
//!   [`CONTACT_RADIUS_M`] of it, that is the wheel's ground height, carried to the return's
//!   offset from the contact along the sample's plane. Each contact's returns share a weight of
//!   1/[`CONTACT_SIGMA_M`]². Only returns a wheel stands on within [`MAX_LAG_S`] are kept,
//!   looked up in an index of where the wheels stand, so the curving tracks of a turn are
//!   covered and a second lap does not compare ground across the drift.
//! - **Trunk lean.** Each pair of cuts of one trunk ([`crate::attitude::CutPair`]) measures
//!   Δ_b = (−tan p / cos r, tan r)·Δz at its time, with [`PAIR_SIGMA_M`] on each component;
//!   the trunks stand vertical, so they fix the tilt against gravity, which the ground alone
//!   cannot (tilting the whole terrain and the vehicle with it changes no return).
//! - **Motion and priors.** The rear axle climbs by about −sin p·Δs over a step Δs along the
//!   ground (loosely: it follows the ground under the rear wheels, not the chord to the
//!   front); roll and pitch change by a little per metre driven (random walk); a weak pull of
//!   the tilt towards the trunk lean and of the twist towards none only matters where nothing
//!   else does.
//!
//! Returns far from the ground (a trunk, a person) are dropped after the first solve by their
//! residual. The horizontal positions come from the odometry; the residual of the ground rows
//! at the solution is the scanner's noise (~1 cm).
//!
//! Known limits: the odometry's slip over the seconds between seeing the ground and standing
//! on it (a few percent on wet slopes, 10-20 cm) misplaces the returns along the slope and
//! biases the tilt; the trunk-cut pairs carry the same slip as a bias, since on a sweep one
//! side's cuts follow each other downwards (docs/BENCHMARKS.md). The vehicle is taken as
//! sitting on the plane of its wheels (no suspension travel); where the ground is hidden
//! (tall grass) only the trunks and the priors remain.

use nalgebra::{Isometry3, Point3, Rotation3};
use orchard_core::{Stamp, Vec2};
use orchard_graph::solver::linear::SparseCholesky;
use orchard_perception::{AngleTrack, ScanLineRef};

use crate::attitude::{AttitudeTrack, CutPair, Tilt, PAIR_RESIDUAL_GATE_M};
use crate::odometry::PlanarPose;
use crate::registration::pose_at;

/// Spacing of the attitude samples (s).
pub const SAMPLE_STEP_S: f64 = 0.2;
/// Returns nearer than this to a wheel's contact point are taken as the ground under it (m).
pub const CONTACT_RADIUS_M: f64 = 0.15;
/// One contact's height error: the returns' noise and the terrain's twist across the four
/// wheels, which one plane cannot follow (m).
pub const CONTACT_SIGMA_M: f64 = 0.015;
/// Error of one component of a trunk-cut pair's horizontal difference (m).
pub const PAIR_SIGMA_M: f64 = 0.02;
/// Longest time between seeing the ground and standing on it (s).
pub const MAX_LAG_S: f64 = 8.0;
/// Farthest ahead of the rear axle a ground return is used (m).
pub const AHEAD_MAX_M: f64 = 6.0;
/// Cell size of the index of where the wheels stand (m).
pub const WHEEL_CELL_M: f64 = 0.2;
/// Ground returns are looked for within this height of the vehicle's plane (m), plus
/// [`GROUND_BAND_PER_M`] per metre of distance (the ground ahead curves away from it).
pub const GROUND_BAND_M: f64 = 0.3;
/// See [`GROUND_BAND_M`].
pub const GROUND_BAND_PER_M: f64 = 0.15;
/// Every n-th beam of a line is looked at.
pub const BEAM_STRIDE: usize = 3;
/// At most this many returns, the nearest, are used per contact.
pub const MAX_RETURNS_PER_CONTACT: usize = 12;
/// Ground returns whose residual exceeds this after the first solve are dropped (m).
pub const GROUND_RESIDUAL_GATE_M: f64 = 0.06;
/// Roll and pitch change by at most about this much per metre driven (rad/m): the ground's
/// roughness rocks the vehicle by ~2° over a metre or two.
pub const TILT_WALK_PER_M: f64 = 0.15;
/// Weak prior of each sample's tilt towards the trunk lean (rad), for samples nothing else
/// holds. The trunks' cut pairs are in the solve as measurements already, so this only decides
/// where there are none: a bare headland, where the trunk lean is an interpolation between the
/// lanes. At 0.1 rad, over the 75 samples of 15 s in `steep`'s start headland, it added up to
/// 0.012 rad and held the headland's roll 3-7° off at the interpolation
/// (docs/BENCHMARKS.md, "The worst `steep` seeds"); at 1 rad the ground carries it.
pub const TILT_PRIOR_RAD: f64 = 1.0;
/// Weak prior of each sample's twist (the four contacts off one plane) towards none (m).
pub const TWIST_PRIOR_M: f64 = 0.05;
/// Smallest mean tilt (tangent) of the trunk lean for which the ground refines it: 2°.
pub const MIN_MEAN_TILT: f64 = 0.035;
/// Gauss-Newton iterations.
pub const ITERATIONS: usize = 3;

/// The wheel geometry the attitude is defined by.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelGeometry {
    /// Rear to front axle L (m).
    pub wheelbase: f64,
    /// Left to right wheel contact T (m).
    pub track: f64,
}

/// One ground return: its time, body-frame position and horizontal position in the odometry
/// frame.
#[derive(Debug, Clone, Copy)]
struct GroundReturn {
    stamp: Stamp,
    body: Point3<f64>,
    world: Vec2,
}

/// Where and when the wheels stand: for each cell of [`WHEEL_CELL_M`] that a contact of a
/// sample comes within [`CONTACT_RADIUS_M`] of, the sample times (ns, sorted).
struct WheelCells {
    cells: std::collections::HashMap<(i64, i64), Vec<u64>>,
}

impl WheelCells {
    fn new(contacts_at: impl IntoIterator<Item = (Stamp, Vec2)>) -> Self {
        let mut cells: std::collections::HashMap<(i64, i64), Vec<u64>> =
            std::collections::HashMap::new();
        for (t, c) in contacts_at {
            let (kx, ky) = cell_of(c, WHEEL_CELL_M);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    cells.entry((kx + dx, ky + dy)).or_default().push(t.0);
                }
            }
        }
        for v in cells.values_mut() {
            v.sort_unstable();
            v.dedup();
        }
        Self { cells }
    }
    /// Whether a wheel stands near `p` within (t, t + lag].
    fn visited_after(&self, p: Vec2, t: u64, lag: u64) -> bool {
        self.cells.get(&cell_of(p, WHEEL_CELL_M)).is_some_and(|v| {
            let i = v.partition_point(|&x| x <= t);
            v.get(i).is_some_and(|&x| x - t <= lag)
        })
    }
}

fn cell_of(p: Vec2, cell: f64) -> (i64, i64) {
    ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64)
}

/// The ground returns in `lines` that a wheel later stands on (within [`MAX_LAG_S`]), placed
/// horizontally with `poses` and the initial `tilt`.
fn ground_returns<'a>(
    lines: impl IntoIterator<Item = ScanLineRef<'a>>,
    mount: &Isometry3<f64>,
    motor: &AngleTrack,
    poses: &[PlanarPose],
    tilt: &AttitudeTrack,
    wheels: &WheelCells,
) -> Vec<GroundReturn> {
    let h = mount.translation.vector.z.max(0.1);
    let lag = (MAX_LAG_S * 1e9) as u64;
    let mut out = Vec::new();
    for line in lines {
        let n = line.ranges.len();
        if n == 0 {
            continue;
        }
        // The scan plane contains the motor's x axis; tilted by φ it meets the ground a
        // distance h·|cot φ| beside it. Lines that meet it beyond the reach are skipped.
        let mid = Stamp(line.stamp.0 + (0.5 * n as f64 * line.time_increment * 1e9) as u64);
        let Some(phi) = motor.at(mid) else { continue };
        let (s, c) = phi.sin_cos();
        if s.abs() < 1e-6 || (h * c / s).abs() > AHEAD_MAX_M {
            continue;
        }
        // Motor angle and pose are interpolated linearly across the line's 25 ms.
        let span = (n - 1) as f64 * line.time_increment;
        let end = Stamp(line.stamp.0 + (span * 1e9).round() as u64);
        let (Some(phi0), Some(phi1), Some(p0), Some(p1)) = (
            motor.at(line.stamp),
            motor.at(end),
            pose_at(poses, line.stamp),
            pose_at(poses, end),
        ) else {
            continue;
        };
        for i in (0..n).step_by(BEAM_STRIDE) {
            let r = line.ranges[i] as f64;
            if !r.is_finite() || r < line.range_min || r > line.range_max.min(AHEAD_MAX_M + 1.0) {
                continue;
            }
            let u = if n > 1 {
                i as f64 / (n - 1) as f64
            } else {
                0.0
            };
            let phi = phi0 + (phi1 - phi0) * u;
            let a = line.angle_min + i as f64 * line.angle_increment;
            let (sa, ca) = a.sin_cos();
            let (sf, cf) = phi.sin_cos();
            let body = mount * Point3::new(r * ca, r * sa * cf, r * sa * sf);
            let reach = body.x.hypot(body.y);
            if body.x < 0.0
                || reach > AHEAD_MAX_M
                || body.z.abs() > GROUND_BAND_M + GROUND_BAND_PER_M * reach
            {
                continue;
            }
            let t = Stamp(line.stamp.0 + (i as f64 * line.time_increment * 1e9).round() as u64);
            let theta = p0.theta + (p1.theta - p0.theta) * u;
            let (roll, pitch) = tilt.at(t);
            let level = Rotation3::from_euler_angles(roll, pitch, theta) * body;
            let world = Vec2::new(
                p0.x + (p1.x - p0.x) * u + level.x,
                p0.y + (p1.y - p0.y) * u + level.y,
            );
            if wheels.visited_after(world, t.0, lag) {
                out.push(GroundReturn {
                    stamp: t,
                    body,
                    world,
                });
            }
        }
    }
    out.sort_by_key(|g| g.stamp);
    out
}

/// Ground returns bucketed by horizontal cell.
struct Grid {
    cell: f64,
    cells: std::collections::HashMap<(i64, i64), Vec<u32>>,
}

impl Grid {
    fn new(points: &[GroundReturn], cell: f64) -> Self {
        let mut cells: std::collections::HashMap<(i64, i64), Vec<u32>> =
            std::collections::HashMap::new();
        for (i, p) in points.iter().enumerate() {
            cells
                .entry(cell_of(p.world, cell))
                .or_default()
                .push(i as u32);
        }
        Self { cell, cells }
    }
    /// Indices of the points within `radius` (≤ the cell size) of `c`.
    fn near<'s>(
        &'s self,
        points: &'s [GroundReturn],
        c: Vec2,
        radius: f64,
    ) -> impl Iterator<Item = usize> + 's {
        let (kx, ky) = cell_of(c, self.cell);
        (-1..=1)
            .flat_map(move |dx| (-1..=1).map(move |dy| (kx + dx, ky + dy)))
            .filter_map(|k| self.cells.get(&k))
            .flatten()
            .map(|&i| i as usize)
            .filter(move |&i| (points[i].world - c).norm() <= radius)
    }
}

/// A linear row: residual value and its sparse Jacobian (unknown index, derivative), with
/// the square-root weight applied to both.
struct Row {
    e: f64,
    j: Vec<(usize, f64)>,
}

/// Normal equations H·δ = −g over a band of half-width `bw`, the upper triangle stored in the
/// compressed-column layout the sparse Cholesky takes (column j holds rows j − bw ..= j).
struct Banded {
    bw: usize,
    col_ptr: Vec<usize>,
    h: Vec<f64>,
    g: Vec<f64>,
}

impl Banded {
    fn new(n: usize, bw: usize) -> Self {
        let mut col_ptr = Vec::with_capacity(n + 1);
        col_ptr.push(0);
        for j in 0..n {
            col_ptr.push(col_ptr[j] + j.min(bw) + 1);
        }
        let len = col_ptr[n];
        Self {
            bw,
            col_ptr,
            h: vec![0.0; len],
            g: vec![0.0; n],
        }
    }
    /// Position of (row a, column b), a ≤ b ≤ a + bw.
    fn at(&self, a: usize, b: usize) -> usize {
        self.col_ptr[b] + a - b.saturating_sub(self.bw)
    }
    fn add(&mut self, row: &Row) {
        let (lo, hi) = row
            .j
            .iter()
            .fold((usize::MAX, 0), |(lo, hi), &(a, _)| (lo.min(a), hi.max(a)));
        assert!(hi.saturating_sub(lo) <= self.bw, "row outside the band");
        for &(a, va) in &row.j {
            self.g[a] += va * row.e;
            for &(b, vb) in &row.j {
                if a <= b {
                    let i = self.at(a, b);
                    self.h[i] += va * vb;
                }
            }
        }
    }
    fn solve(self) -> Option<Vec<f64>> {
        let n = self.g.len();
        let rows: Vec<usize> = (0..n).flat_map(|j| j.saturating_sub(self.bw)..=j).collect();
        let mut chol = SparseCholesky::new(n, self.col_ptr, rows, false).ok()?;
        chol.factor(&self.h).ok()?;
        let mut rhs: Vec<f64> = self.g.iter().map(|g| -g).collect();
        chol.solve_in_place(&mut rhs).ok()?;
        Some(rhs)
    }
}

/// Unknowns per sample: the ground heights under the rear-left, rear-right, front-left and
/// front-right wheels.
const PER_SAMPLE: usize = 4;

/// The body pose a sample's four contact heights define, with its derivatives by them.
struct Stance {
    z: f64,
    roll: f64,
    pitch: f64,
    dz: [f64; 4],
    droll: [f64; 4],
    dpitch: [f64; 4],
}

/// The sample's stance: z at the rear axle, pitch from the front and rear axles' mean
/// heights, roll from the left and right sides' (the plane the four contacts fit).
fn stance(x: &[f64], k: usize, w: WheelGeometry) -> Stance {
    let h = &x[PER_SAMPLE * k..PER_SAMPLE * k + 4];
    let (rear, front) = (0.5 * (h[0] + h[1]), 0.5 * (h[2] + h[3]));
    let (left, right) = (0.5 * (h[0] + h[2]), 0.5 * (h[1] + h[3]));
    let a = (front - rear) / w.wheelbase;
    let b = (left - right) / w.track;
    let dp = -1.0 / (1.0 + a * a) * 0.5 / w.wheelbase;
    let dr = 1.0 / (1.0 + b * b) * 0.5 / w.track;
    Stance {
        z: rear,
        roll: b.atan(),
        pitch: -a.atan(),
        dz: [0.5, 0.5, 0.0, 0.0],
        droll: [dr, -dr, dr, -dr],
        dpitch: [-dp, -dp, dp, dp],
    }
}

/// A quantity interpolated between two samples: value and Jacobian entries.
struct Interp {
    v: [f64; 3],
    j: [[(usize, f64); 8]; 3],
}

/// (z, roll, pitch) at sample interval `k` and weight `u`.
fn interpolated(x: &[f64], (k, u): (usize, f64), w: WheelGeometry) -> Interp {
    let (a, b) = (stance(x, k, w), stance(x, k + 1, w));
    let mut out = Interp {
        v: [0.0; 3],
        j: [[(0, 0.0); 8]; 3],
    };
    for (q, (sa, sb)) in [(a.z, b.z), (a.roll, b.roll), (a.pitch, b.pitch)]
        .into_iter()
        .enumerate()
    {
        out.v[q] = (1.0 - u) * sa + u * sb;
    }
    for (side, (st, wt)) in [(&a, 1.0 - u), (&b, u)].into_iter().enumerate() {
        let base = PER_SAMPLE * (k + side);
        for c in 0..4 {
            out.j[0][4 * side + c] = (base + c, wt * st.dz[c]);
            out.j[1][4 * side + c] = (base + c, wt * st.droll[c]);
            out.j[2][4 * side + c] = (base + c, wt * st.dpitch[c]);
        }
    }
    out
}

/// The attitude along the drive from the ground returns in `lines` and the trunk-cut
/// `pairs`, starting from `initial` (the trunk-lean track; module docs). `poses` is the
/// odometry. Returns `initial` unchanged when there are too few samples or the system cannot
/// be solved.
pub fn refine<'a>(
    lines: impl IntoIterator<Item = ScanLineRef<'a>>,
    mount: &Isometry3<f64>,
    motor: &AngleTrack,
    poses: &[PlanarPose],
    pairs: &[CutPair],
    initial: &AttitudeTrack,
    wheels: WheelGeometry,
) -> AttitudeTrack {
    let (Some(first), Some(last)) = (poses.first(), poses.last()) else {
        return initial.clone();
    };
    let step = (SAMPLE_STEP_S * 1e9) as u64;
    let n = ((last.stamp.0 - first.stamp.0) / step) as usize + 1;
    if n < 3 {
        return initial.clone();
    }
    let t_of = |k: usize| Stamp(first.stamp.0 + k as u64 * step);
    let sample_poses: Vec<PlanarPose> = (0..n)
        .map(|k| pose_at(poses, t_of(k)).unwrap_or(*last))
        .collect();
    // Contact points in the body axes: rear left, rear right, front left, front right.
    let half = 0.5 * wheels.track;
    let contacts = [
        (0.0, half),
        (0.0, -half),
        (wheels.wheelbase, half),
        (wheels.wheelbase, -half),
    ];
    // Unknowns, initialised from the trunk lean with z integrated from the pitch.
    let mut x = vec![0.0; PER_SAMPLE * n];
    let mut z = 0.0;
    for k in 0..n {
        let (r, p) = initial.at(t_of(k));
        if k > 0 {
            z -= (sample_poses[k].distance - sample_poses[k - 1].distance) * p.sin();
        }
        for (c, (cx, cy)) in contacts.iter().enumerate() {
            x[PER_SAMPLE * k + c] = z - cx * p.tan() + cy * r.tan();
        }
    }
    // Sample interval and interpolation weight of a time.
    let locate = |t: Stamp| -> (usize, f64) {
        let d = t.0.saturating_sub(first.stamp.0) as f64 / step as f64;
        let k = (d.floor() as usize).min(n - 2);
        (k, (d - k as f64).clamp(0.0, 1.0))
    };

    let contact_at = |k: usize, (cx, cy): (f64, f64)| {
        let p = &sample_poses[k];
        let (s, c) = p.theta.sin_cos();
        Vec2::new(p.x + c * cx - s * cy, p.y + s * cx + c * cy)
    };
    let wheel_cells = WheelCells::new(
        (0..n).flat_map(|k| contacts.iter().map(move |&c| (t_of(k), contact_at(k, c)))),
    );
    let ground = ground_returns(lines, mount, motor, poses, initial, &wheel_cells);
    let grid = Grid::new(&ground, CONTACT_RADIUS_M.max(0.2));
    // Every return under a wheel: (sample, contact, weight share, return).
    let lag = (MAX_LAG_S * 1e9) as u64;
    let mut matches: Vec<(usize, usize, f64, usize)> = Vec::new();
    let mut near: Vec<usize> = Vec::new();
    for k in 0..n {
        let tk = t_of(k);
        for (ci, &contact) in contacts.iter().enumerate() {
            let at = contact_at(k, contact);
            near.clear();
            near.extend(
                grid.near(&ground, at, CONTACT_RADIUS_M)
                    .filter(|&i| ground[i].stamp.0 < tk.0 && tk.0 - ground[i].stamp.0 <= lag),
            );
            if near.len() > MAX_RETURNS_PER_CONTACT {
                near.select_nth_unstable_by(MAX_RETURNS_PER_CONTACT, |&a, &b| {
                    (ground[a].world - at)
                        .norm_squared()
                        .total_cmp(&(ground[b].world - at).norm_squared())
                });
                near.truncate(MAX_RETURNS_PER_CONTACT);
            }
            let share = 1.0 / near.len().max(1) as f64;
            matches.extend(near.iter().map(|&i| (k, ci, share, i)));
        }
    }
    let bw = PER_SAMPLE * ((MAX_LAG_S / SAMPLE_STEP_S).ceil() as usize + 3);
    let mut keep_ground = vec![true; matches.len()];
    let mut keep_pair: Vec<bool> = pairs
        .iter()
        .map(|p| {
            initial.is_empty() || pair_residual(p, initial.at(p.stamp)) <= PAIR_RESIDUAL_GATE_M
        })
        .collect();
    for iter in 0..ITERATIONS {
        let mut normal = Banded::new(PER_SAMPLE * n, bw);
        for (m, &(k, ci, share, i)) in matches.iter().enumerate() {
            if !keep_ground[m] {
                continue;
            }
            let row = ground_row(
                &x,
                &ground[i],
                k,
                contacts[ci],
                ci,
                &sample_poses[k],
                share,
                &locate,
                wheels,
            );
            let raw = row.e / share_weight(share);
            // Drop what is not ground (a trunk, a person in the row) by its residual.
            if iter == 1 && raw.abs() > GROUND_RESIDUAL_GATE_M {
                keep_ground[m] = false;
                continue;
            }
            normal.add(&row);
        }
        for (q, p) in pairs.iter().enumerate() {
            if iter == 1 {
                let t = interpolated(&x, locate(p.stamp), wheels);
                keep_pair[q] = pair_residual(p, (t.v[1], t.v[2])) <= PAIR_RESIDUAL_GATE_M;
            }
            if keep_pair[q] {
                for r in pair_rows(&x, p, &locate, wheels) {
                    normal.add(&r);
                }
            }
        }
        for r in motion_rows(&x, &sample_poses, initial, wheels) {
            normal.add(&r);
        }
        let Some(dx) = normal.solve() else {
            return initial.clone();
        };
        for (xi, d) in x.iter_mut().zip(&dx) {
            *xi += d;
        }
    }
    AttitudeTrack::new((0..n).map(|k| {
        let s = stance(&x, k, wheels);
        Tilt {
            stamp: t_of(k),
            roll: s.roll,
            pitch: s.pitch,
        }
    }))
}

/// Whether the trunk lean shows a slope worth refining: a mean tilt of at least
/// [`MIN_MEAN_TILT`]. On level ground the tilt moves the map by millimetres
/// (`registration::tests::tilt_error_is_second_order`) and the refinement would only cost time.
pub fn worth_refining(trunk: &AttitudeTrack) -> bool {
    let s = trunk.samples();
    !s.is_empty()
        && s.iter()
            .map(|t| t.roll.tan().hypot(t.pitch.tan()))
            .sum::<f64>()
            / s.len() as f64
            >= MIN_MEAN_TILT
}

/// Square-root weight of a ground return carrying `share` of its contact's weight.
fn share_weight(share: f64) -> f64 {
    share.sqrt() / CONTACT_SIGMA_M
}

/// The row of ground return `g` under contact `ci` (at `contact` in the body axes) of sample
/// `k`: its height seen from its own time's stance against the contact's height, carried to
/// the return's offset from the contact along the sample's plane.
#[allow(clippy::too_many_arguments)]
fn ground_row(
    x: &[f64],
    g: &GroundReturn,
    k: usize,
    contact: (f64, f64),
    ci: usize,
    pose: &PlanarPose,
    share: f64,
    locate: &dyn Fn(Stamp) -> (usize, f64),
    w: WheelGeometry,
) -> Row {
    let wt = share_weight(share);
    let src = interpolated(x, locate(g.stamp), w);
    let [zj, rj, pj] = src.v;
    let (sr, cr) = rj.sin_cos();
    let (sp, cp) = pj.sin_cos();
    let b = g.body;
    let height = zj - sp * b.x + cp * sr * b.y + cp * cr * b.z;
    let dh_dr = cp * cr * b.y - cp * sr * b.z;
    let dh_dp = -cp * b.x - sp * sr * b.y - sp * cr * b.z;
    // The return's offset from the contact, in the body-k axes.
    let (s, c) = pose.theta.sin_cos();
    let d = g.world - Vec2::new(pose.x, pose.y);
    let (dx, dy) = (
        c * d.x + s * d.y - contact.0,
        -s * d.x + c * d.y - contact.1,
    );
    let st = stance(x, k, w);
    let target = x[PER_SAMPLE * k + ci] - dx * st.pitch.tan() + dy * st.roll.tan();
    let mut jac = Vec::with_capacity(13);
    for q in 0..8 {
        let (i, v) = src.j[0][q];
        jac.push((i, wt * (v + dh_dr * src.j[1][q].1 + dh_dp * src.j[2][q].1)));
    }
    let (sec2p, sec2r) = (1.0 / st.pitch.cos().powi(2), 1.0 / st.roll.cos().powi(2));
    jac.push((PER_SAMPLE * k + ci, -wt));
    for c4 in 0..4 {
        jac.push((
            PER_SAMPLE * k + c4,
            -wt * (-dx * sec2p * st.dpitch[c4] + dy * sec2r * st.droll[c4]),
        ));
    }
    Row {
        e: wt * (height - target),
        j: jac,
    }
}

/// The horizontal residual of a cut pair against the tilt (roll, pitch).
fn pair_residual(p: &CutPair, (roll, pitch): (f64, f64)) -> f64 {
    let u = Vec2::new(-pitch.tan() / roll.cos(), roll.tan());
    (p.d - u * p.dz).norm()
}

/// The two rows of a trunk-cut pair.
fn pair_rows(
    x: &[f64],
    p: &CutPair,
    locate: &dyn Fn(Stamp) -> (usize, f64),
    w: WheelGeometry,
) -> [Row; 2] {
    let wt = 1.0 / PAIR_SIGMA_M;
    let t = interpolated(x, locate(p.stamp), w);
    let [_, r, pt] = t.v;
    let (ux, uy) = (-pt.tan() / r.cos(), r.tan());
    let dux_dp = -1.0 / (pt.cos() * pt.cos() * r.cos());
    let dux_dr = -pt.tan() * r.sin() / (r.cos() * r.cos());
    let duy_dr = 1.0 / (r.cos() * r.cos());
    let jx = (0..8)
        .map(|q| {
            (
                t.j[1][q].0,
                -wt * p.dz * (dux_dr * t.j[1][q].1 + dux_dp * t.j[2][q].1),
            )
        })
        .collect();
    let jy = (0..8)
        .map(|q| (t.j[1][q].0, -wt * p.dz * duy_dr * t.j[1][q].1))
        .collect();
    [
        Row {
            e: wt * (p.d.x - ux * p.dz),
            j: jx,
        },
        Row {
            e: wt * (p.d.y - uy * p.dz),
            j: jy,
        },
    ]
}

/// The motion rows: the tilt's random walk, the rear axle's climb (loose: the ground under
/// the rear axle is not the chord's slope), a weak pull of the tilt towards the trunk lean
/// and of the twist towards none, which only matter where nothing else does, and the
/// heights' origin.
fn motion_rows(
    x: &[f64],
    poses: &[PlanarPose],
    initial: &AttitudeTrack,
    w: WheelGeometry,
) -> Vec<Row> {
    let mut rows = vec![Row {
        e: x[0],
        j: vec![(0, 1.0)],
    }];
    let entries = |k: usize, d: &[f64; 4], scale: f64| {
        let d = *d;
        (0..4).map(move |c| (PER_SAMPLE * k + c, scale * d[c]))
    };
    let mut prev: Option<Stance> = None;
    for (k, pose) in poses.iter().enumerate() {
        let st = stance(x, k, w);
        let (r0, p0) = initial.at(pose.stamp);
        let wp = 1.0 / TILT_PRIOR_RAD;
        rows.push(Row {
            e: wp * (st.roll - r0),
            j: entries(k, &st.droll, wp).collect(),
        });
        rows.push(Row {
            e: wp * (st.pitch - p0),
            j: entries(k, &st.dpitch, wp).collect(),
        });
        let h = &x[PER_SAMPLE * k..PER_SAMPLE * k + 4];
        let wtw = 1.0 / TWIST_PRIOR_M;
        rows.push(Row {
            e: wtw * (h[0] - h[1] - h[2] + h[3]),
            j: entries(k, &[1.0, -1.0, -1.0, 1.0], wtw).collect(),
        });
        if let Some(pr) = prev.as_ref() {
            let ds = (pose.distance - poses[k - 1].distance).abs();
            let wt = 1.0 / (0.002 + TILT_WALK_PER_M * ds);
            rows.push(Row {
                e: wt * (st.roll - pr.roll),
                j: entries(k, &st.droll, wt)
                    .chain(entries(k - 1, &pr.droll, -wt))
                    .collect(),
            });
            rows.push(Row {
                e: wt * (st.pitch - pr.pitch),
                j: entries(k, &st.dpitch, wt)
                    .chain(entries(k - 1, &pr.dpitch, -wt))
                    .collect(),
            });
            let wz = 1.0 / (0.01 + TILT_WALK_PER_M * ds);
            let pm = 0.5 * (st.pitch + pr.pitch);
            let dcl = 0.5 * ds * pm.cos();
            let j = entries(k, &st.dz, wz)
                .chain(entries(k - 1, &pr.dz, -wz))
                .chain(entries(k, &st.dpitch, wz * dcl))
                .chain(entries(k - 1, &pr.dpitch, wz * dcl))
                .collect();
            rows.push(Row {
                e: wz * (st.z - pr.z + ds * pm.sin()),
                j,
            });
        }
        prev = Some(st);
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    const WHEELS: WheelGeometry = WheelGeometry {
        wheelbase: 1.9,
        track: 1.3,
    };

    #[test]
    fn contacts_on_a_tilted_plane_give_its_roll_and_pitch() {
        // Ground rising 5° to the left and falling 3° ahead, one sample, no twist.
        let (roll, pitch) = (5f64.to_radians(), 3f64.to_radians());
        let h = |x: f64, y: f64| 0.2 - x * pitch.tan() + y * roll.tan();
        let x = [h(0.0, 0.65), h(0.0, -0.65), h(1.9, 0.65), h(1.9, -0.65)];
        let s = stance(&x, 0, WHEELS);
        assert!(
            (s.roll - roll).abs() < 1e-12
                && (s.pitch - pitch).abs() < 1e-12
                && (s.z - 0.2).abs() < 1e-12
        );
        // A twist (one front wheel up) moves the plane by a quarter of it at each contact.
        let t = [x[0], x[1], x[2] + 0.04, x[3]];
        let st = stance(&t, 0, WHEELS);
        assert!(
            (st.roll - (roll.tan() + 0.02 / 1.3).atan()).abs() < 1e-12,
            "{}",
            st.roll.to_degrees()
        );
    }

    #[test]
    fn stance_derivatives_match_finite_differences() {
        let x = [0.1, -0.05, -0.2, -0.3];
        let s = stance(&x, 0, WHEELS);
        for c in 0..4 {
            let mut y = x;
            y[c] += 1e-7;
            let d = stance(&y, 0, WHEELS);
            assert!(((d.roll - s.roll) / 1e-7 - s.droll[c]).abs() < 1e-6);
            assert!(((d.pitch - s.pitch) / 1e-7 - s.dpitch[c]).abs() < 1e-6);
            assert!(((d.z - s.z) / 1e-7 - s.dz[c]).abs() < 1e-6);
        }
    }

    #[test]
    fn a_return_counts_only_where_a_wheel_stands_later() {
        let cells = WheelCells::new([(Stamp(5_000_000_000), Vec2::new(1.0, 1.0))]);
        assert!(cells.visited_after(Vec2::new(1.05, 0.95), 1_000_000_000, 8_000_000_000));
        assert!(
            !cells.visited_after(Vec2::new(1.05, 0.95), 6_000_000_000, 8_000_000_000),
            "seen after the wheel left"
        );
        assert!(
            !cells.visited_after(Vec2::new(1.05, 0.95), 0, 2_000_000_000),
            "too long before"
        );
        assert!(
            !cells.visited_after(Vec2::new(2.0, 1.0), 1_000_000_000, 8_000_000_000),
            "not under a wheel"
        );
    }

    #[test]
    fn banded_normal_equations_solve_a_chain() {
        // x0 = 1, x_{k+1} − x_k = 0.5: the rows of a 4-long chain.
        let mut b = Banded::new(4, 1);
        b.add(&Row {
            e: -1.0,
            j: vec![(0, 1.0)],
        });
        for k in 0..3 {
            b.add(&Row {
                e: -0.5,
                j: vec![(k + 1, 1.0), (k, -1.0)],
            });
        }
        let x = b.solve().unwrap();
        for (k, v) in x.iter().enumerate() {
            assert!((v - (1.0 + 0.5 * k as f64)).abs() < 1e-12, "{x:?}");
        }
    }

    #[test]
    fn only_a_tilted_drive_is_refined() {
        let track = |deg: f64| {
            AttitudeTrack::new((0..10).map(|k| Tilt {
                stamp: Stamp(k),
                roll: deg.to_radians(),
                pitch: 0.0,
            }))
        };
        assert!(!worth_refining(&track(1.0)));
        assert!(worth_refining(&track(8.0)));
        assert!(!worth_refining(&AttitudeTrack::default()));
    }
}
