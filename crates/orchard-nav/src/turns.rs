//! Headland turns between rows: the first paper's "Path Generation and Turning", Figure 3
//! (right) and Table 1 — (1) simple U-turn, (2) skip-row turn, (3) asymmetric "bulb" turn — all
//! forward only ("turns that include back up maneuvers were not considered").
//!
//! Every turn is a curvature-continuous chain of [`Piece`]s: a straight run-out along the row
//! just left, clothoid–arc–clothoid turns at the curvature limit κ_max = 1/R and the sharpness
//! limit σ = δ̇_max/(L·v) (see [`crate::vehicle`]), and a straight run-in of at least
//! [`TurnConfig::run_in_m`] on the target row's driving line, ending at the row-end line, so
//! the vehicle enters aligned and sees both end-of-row posts (the paper's best-correction case).
//!
//! - U-turn: a 90° clothoid turn, a straight across the headland, a second 90° clothoid turn.
//!   It reaches any lateral distance d ≥ 2·R_eff, where R_eff ([`effective_radius`]) is the
//!   lateral offset of a 90° clothoid turn (R plus about half a clothoid length).
//! - Bulb: turn away from the target row, loop round, turn back (Dubins RLR / LRL with clothoid
//!   transitions, the curvature running 0 → −κ → +κ → −κ → 0). It reaches d < 2·R_eff, at
//!   the price of headland depth. Two variants are solved, the symmetric one (run-out equal to
//!   the run-in) and the paper's *asymmetric* one (no run-out, the two away lobes differ, about
//!   0.9 m shallower with the default vehicle); the shallower one that passes the check is kept.
//!
//! Reading of Table 1. The table's tests compare W with R, but a forward-only U-turn between
//! rows d apart needs d ≥ 2·R_eff, not d > R: with R < W < 2·R_eff the adjacent row is reachable
//! only by a bulb. So each Table 1 category is kept but verified geometrically, in this order
//! ([`select_turn`]): the simple U-turn to the adjacent row if W ≥ 2·R_eff and it fits in S;
//! else the bulb to the adjacent row if it fits in S (Table 1's "at least 3 × R" row); else the
//! skip-row U-turn to the nearest row k with k·W ≥ 2·R_eff, if it fits in S (Table 1's
//! "S < R" row: a U-turn needs less depth than a bulb); else [`TurnError::NoFeasibleTurn`],
//! stating W, S, R, R_eff and what each candidate needed. "Fits" means [`check_path`] passes:
//! curvature and sharpness limits, and the footprint at least the clearance inside the headland
//! boundary and, behind the row-end line, inside the two lanes.
//!
//! Known failure cases, each pinned by a test: a headland too short for any turn
//! (`short_headland_is_refused_with_the_numbers`), an entry line not antiparallel to the exit
//! (`misaligned_entry_is_refused`), a skip-row target closer than 2·R_eff
//! (`rows_closer_than_two_effective_radii_need_a_bulb`).

use std::f64::consts::{FRAC_PI_2, PI};

use orchard_core::{wrap_angle, Iso2, Vec2};

use crate::check::{check_path, Corridor, Headland, PathCheck, Violation};
use crate::path::{Path, PathPoint, Piece};
use crate::vehicle::VehicleParams;

/// Bisection iterations of the turn-shape solve (interval shrinks by 2⁻⁶⁰).
const SOLVE_ITERATIONS: usize = 60;
/// Lateral residual accepted at the end of a turn (m).
const END_TOLERANCE_M: f64 = 1e-6;

/// Planner settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TurnConfig {
    /// Minimum straight run-in on the target line before the row-end line (m); the default is
    /// the paper's 1.5 m pure-pursuit look-ahead, so the controller tracks the straight line
    /// when the vehicle enters.
    pub run_in_m: f64,
    /// Clearance of the footprint to the headland boundary and the tree-row lines (m); the
    /// default equals the simulator's route safety margin.
    pub clearance_m: f64,
    /// Arc-length step of the sampled path that is checked (m).
    pub sample_step_m: f64,
    /// Largest number of rows a skip-row turn may skip to.
    pub max_rows_apart: usize,
    /// Largest angle between the exit heading and the reversed entry heading (rad).
    pub max_misalignment_rad: f64,
}

impl Default for TurnConfig {
    fn default() -> Self {
        TurnConfig {
            run_in_m: 1.5,
            clearance_m: 0.3,
            sample_step_m: 0.05,
            max_rows_apart: 6,
            max_misalignment_rad: 10f64.to_radians(),
        }
    }
}

/// Table 1's turning profiles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TurnKind {
    /// U-turn to the adjacent row.
    SimpleU,
    /// U-turn to a row two or more rows away.
    SkipRow,
    /// Asymmetric bulb turn to the adjacent row.
    Bulb,
}

impl std::fmt::Display for TurnKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            TurnKind::SimpleU => "simple U-turn",
            TurnKind::SkipRow => "skip-row U-turn",
            TurnKind::Bulb => "bulb turn",
        })
    }
}

/// What to plan: from the exit pose of one row to the entry of another.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TurnRequest {
    /// Rear-axle pose where the vehicle leaves its row, heading into the headland.
    pub exit: Iso2,
    /// Pose on the target row's driving line where it crosses the row-end line, heading into
    /// the row.
    pub entry: Iso2,
    /// Row spacing W (m): lane width for the corridors, and the unit of "rows apart".
    pub row_spacing_m: f64,
    /// The headland the turn happens in.
    pub headland: Headland,
    /// The lanes left and entered, where the footprint may be behind the row-end line.
    pub corridors: [Corridor; 2],
}

impl TurnRequest {
    /// Exit and entry both at the row-end line of a headland of depth `headland_m` (S); the
    /// row-end line is put through whichever of the two points is further out, and the lane
    /// corridors are centred on the exit and entry lines.
    pub fn at_row_ends(exit: Iso2, entry: Iso2, row_spacing_m: f64, headland_m: f64) -> Self {
        let outward = exit.rotation * Vec2::x();
        let (pe, pn) = (exit.translation.vector, entry.translation.vector);
        let edge_point = if pe.dot(&outward) >= pn.dot(&outward) {
            pe
        } else {
            pn
        };
        let corridor = |p: &Iso2| Corridor {
            point: p.translation.vector,
            direction: p.rotation * Vec2::x(),
            half_width_m: 0.5 * row_spacing_m,
        };
        let corridors = [corridor(&exit), corridor(&entry)];
        TurnRequest {
            exit,
            entry,
            row_spacing_m,
            headland: Headland {
                edge_point,
                outward,
                depth_m: headland_m,
            },
            corridors,
        }
    }

    /// The canonical case: exit at the origin heading +x (the row-end line is x = 0), target
    /// `rows_apart` rows of spacing W to the left (`left`) or right, headland depth S.
    pub fn between_rows(
        row_spacing_m: f64,
        headland_m: f64,
        rows_apart: usize,
        left: bool,
    ) -> Self {
        let y = rows_apart as f64 * row_spacing_m * if left { 1.0 } else { -1.0 };
        Self::at_row_ends(
            Iso2::identity(),
            Iso2::new(Vec2::new(0.0, y), PI),
            row_spacing_m,
            headland_m,
        )
    }
}

/// A planned, checked turn.
#[derive(Debug, Clone, PartialEq)]
pub struct Turn {
    /// Profile.
    pub kind: TurnKind,
    /// Rows between the exit and target row (1 = adjacent).
    pub rows_apart: usize,
    /// True when the target row lies to the left of the exit heading.
    pub left: bool,
    /// The path, starting at the exit pose and ending at the entry pose.
    pub path: Path,
    /// Straight driven before the first curve (m).
    pub run_out_m: f64,
    /// Straight driven on the target line before the entry (m).
    pub run_in_m: f64,
    /// The headland it was checked against.
    pub headland: Headland,
    /// The check of the sampled path (passed).
    pub check: PathCheck,
}

impl Turn {
    /// The path sampled every `step` metres.
    pub fn samples(&self, step: f64) -> Vec<PathPoint> {
        self.path.sample(step)
    }
    /// Deepest point of the footprint beyond the row-end line (m).
    pub fn headland_used_m(&self) -> f64 {
        self.check.max_depth_m
    }
}

/// Why no turn could be planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TurnError {
    /// Vehicle parameters or request values are unusable.
    #[error("invalid turn input: {0}")]
    Invalid(String),
    /// The entry heading is not (close to) the reverse of the exit heading.
    #[error("entry heading is {angle_deg:.1}° off the reversed exit heading (at most {limit_deg:.1}° allowed)")]
    Misaligned {
        /// Misalignment (degrees).
        angle_deg: f64,
        /// Limit (degrees).
        limit_deg: f64,
    },
    /// Entry and exit are on the same line.
    #[error("the entry line is {lateral_m:.2} m beside the exit, less than half a row spacing: not another row")]
    SameRow {
        /// Lateral distance (m).
        lateral_m: f64,
    },
    /// A target further than one row but closer than a U-turn reaches.
    #[error("the target row is {rows_apart} rows ({lateral_m:.2} m) away, closer than a forward U-turn reaches (2·R_eff = {min_lateral_m:.2} m, R = {r_m:.2} m); a bulb turn goes only to the adjacent row")]
    TooClose {
        /// Rows apart.
        rows_apart: usize,
        /// Lateral distance (m).
        lateral_m: f64,
        /// 2·R_eff (m).
        min_lateral_m: f64,
        /// Turning radius R (m).
        r_m: f64,
    },
    /// The turn exists but leaves the free space or breaks a limit.
    #[error("{kind} to the row {rows_apart} away does not fit: W = {w_m:.2} m, S = {s_m:.2} m, R = {r_m:.2} m: {reason}")]
    DoesNotFit {
        /// Profile tried.
        kind: TurnKind,
        /// Rows apart.
        rows_apart: usize,
        /// Row spacing W (m).
        w_m: f64,
        /// Headland S (m).
        s_m: f64,
        /// Turning radius R (m).
        r_m: f64,
        /// Headland the turn needs, deepest footprint point plus clearance (m).
        needed_s_m: f64,
        /// What failed.
        reason: String,
    },
    /// [`select_turn`] found no candidate that fits.
    #[error("no forward-only headland turn fits: W = {w_m:.2} m, S = {s_m:.2} m, R = {r_m:.2} m, 2·R_eff = {two_r_eff_m:.2} m; {}", tried.join("; "))]
    NoFeasibleTurn {
        /// Row spacing W (m).
        w_m: f64,
        /// Headland S (m).
        s_m: f64,
        /// Turning radius R (m).
        r_m: f64,
        /// 2·R_eff (m).
        two_r_eff_m: f64,
        /// Why each candidate failed.
        tried: Vec<String>,
    },
}

/// Pieces of a turn of deflection `theta` (> 0 left) at the limits: clothoid 0 → κ, arc,
/// clothoid κ → 0; a pair of clothoids peaking below κ when `theta` is too small for an arc.
fn clothoid_turn(theta: f64, kappa: f64, sigma: f64) -> Vec<Piece> {
    let sign = theta.signum();
    let th = theta.abs();
    let pieces = if th >= kappa * kappa / sigma {
        vec![
            Piece::clothoid(0.0, kappa, sigma),
            Piece::arc((th - kappa * kappa / sigma) / kappa, kappa),
            Piece::clothoid(kappa, 0.0, sigma),
        ]
    } else {
        let kp = (th * sigma).sqrt();
        vec![
            Piece::clothoid(0.0, kp, sigma),
            Piece::clothoid(kp, 0.0, sigma),
        ]
    };
    pieces
        .into_iter()
        .map(|p| Piece {
            length_m: p.length_m,
            kappa_start: sign * p.kappa_start,
            kappa_end: sign * p.kappa_end,
        })
        .collect()
}

/// Effective turning radius R_eff: the lateral (and forward) offset of a 90° turn at the
/// curvature and sharpness limits. A forward U-turn reaches rows d ≥ 2·R_eff apart.
///
/// ```
/// use orchard_nav::{effective_radius, SteeringModel, VehicleParams};
/// let v = VehicleParams::orchard_default(SteeringModel::Paper);
/// let r_eff = effective_radius(&v);
/// assert!(r_eff > v.min_turning_radius() && r_eff < v.min_turning_radius() + 0.5);
/// ```
pub fn effective_radius(vehicle: &VehicleParams) -> f64 {
    let mut p = Path::new(Vec2::zeros(), 0.0);
    for piece in clothoid_turn(FRAC_PI_2, vehicle.max_curvature(), vehicle.max_sharpness()) {
        p.push(piece);
    }
    p.end().position.y
}

/// A one-parameter family of curved parts, all starting at the origin heading 0 and turning by
/// `deflection` in total.
#[derive(Clone, Copy)]
enum Shape {
    /// Parameter: length of the straight between the two 90° turns (m).
    U,
    /// Parameter u: first u ∈ [0, 1] raises the away curvature to u·κ, then u − 1 is the
    /// away-arc deflection (rad).
    Bulb,
}

impl Shape {
    fn range(self, lateral: f64, vehicle: &VehicleParams) -> (f64, f64) {
        match self {
            Shape::U => (0.0, lateral.abs() + 4.0 * vehicle.min_turning_radius()),
            Shape::Bulb => (0.0, 1.0 + FRAC_PI_2),
        }
    }

    fn pieces(self, param: f64, deflection: f64, vehicle: &VehicleParams) -> Vec<Piece> {
        let (k, sigma) = (vehicle.max_curvature(), vehicle.max_sharpness());
        match self {
            Shape::U => {
                let mut v = clothoid_turn(0.5 * deflection, k, sigma);
                v.push(Piece::straight(param));
                v.extend(clothoid_turn(0.5 * deflection, k, sigma));
                v
            }
            Shape::Bulb => bulb_pieces(param, param, deflection, vehicle),
        }
    }
}

/// Curved part of a bulb: away lobe `u1`, loop, away lobe `u2`, turning `deflection` in total.
/// A lobe parameter u ∈ [0, 1] raises the away curvature to u·κ; beyond 1, u − 1 is the
/// deflection of an away arc at κ. The curvature runs 0 → −κ₁ → +κ → −κ₂ → 0.
fn bulb_pieces(u1: f64, u2: f64, deflection: f64, vehicle: &VehicleParams) -> Vec<Piece> {
    let (k, sigma) = (vehicle.max_curvature(), vehicle.max_sharpness());
    let lobe = |u: f64| (k * u.clamp(0.0, 1.0), (u - 1.0).max(0.0) / k);
    let ((k1, a1), (k2, a2)) = (lobe(u1), lobe(u2));
    let mut v = vec![
        Piece::clothoid(0.0, -k1, sigma),
        Piece::arc(a1, -k),
        Piece::clothoid(-k1, k, sigma),
    ];
    let tail = [
        Piece::clothoid(k, -k2, sigma),
        Piece::arc(a2, -k),
        Piece::clothoid(-k2, 0.0, sigma),
    ];
    let turned: f64 = v.iter().chain(tail.iter()).map(Piece::deflection).sum();
    v.push(Piece::arc(((deflection - turned) / k).max(0.0), k));
    v.extend(tail);
    v
}

/// The asymmetric bulb: no run-out, the run-in exactly `run_in`, the two away lobes solved
/// for by damped Newton iteration from `(u, u)`. Shallower than the symmetric bulb, whose
/// run-out equals its run-in.
fn solve_asymmetric_bulb(
    entry: &Iso2,
    run_in: f64,
    u: f64,
    vehicle: &VehicleParams,
) -> Option<Solved> {
    let e = entry.translation.vector;
    let th_e = entry.rotation.angle();
    let deflection = PI + wrap_angle(th_e - PI);
    let t_e = Vec2::new(th_e.cos(), th_e.sin());
    let u_max = 1.0 + FRAC_PI_2;
    let residual = |x: &nalgebra::Vector2<f64>| {
        let pieces = bulb_pieces(x[0], x[1], deflection, vehicle);
        let mut path = Path::new(Vec2::zeros(), 0.0);
        pieces.iter().for_each(|p| path.push(*p));
        let end = path.end();
        (
            (end.position + t_e * run_in - e),
            (end.heading - deflection).abs(),
            pieces,
        )
    };
    let mut x = nalgebra::Vector2::new(u, u);
    for _ in 0..40 {
        let (r, _, _) = residual(&x);
        if r.norm() < 1e-9 {
            break;
        }
        let h = 1e-6;
        let mut jac = nalgebra::Matrix2::zeros();
        for j in 0..2 {
            let mut xp = x;
            xp[j] += h;
            jac.set_column(j, &((residual(&xp).0 - r) / h));
        }
        let step = jac.try_inverse()? * r;
        let mut alpha = 1.0;
        loop {
            let xn = (x - step * alpha).map(|v| v.clamp(0.0, u_max));
            if residual(&xn).0.norm() < r.norm() || alpha < 1e-3 {
                x = xn;
                break;
            }
            alpha *= 0.5;
        }
    }
    let (r, heading_err, pieces) = residual(&x);
    (r.norm() < 1e-6 && heading_err < 1e-9).then_some(Solved {
        pieces,
        param: x[0],
        run_out: 0.0,
        run_in,
    })
}

/// Solution of one shape in the canonical (left-turn, exit at origin) frame.
struct Solved {
    pieces: Vec<Piece>,
    param: f64,
    run_out: f64,
    run_in: f64,
}

/// Finds the shape parameter that puts the end of the curved part on the entry line
/// (`entry` in the canonical frame), with the run-in at least `run_in` and the run-out ≥ 0.
fn solve(shape: Shape, entry: &Iso2, run_in: f64, vehicle: &VehicleParams) -> Option<Solved> {
    let e = entry.translation.vector;
    let th_e = entry.rotation.angle();
    let deflection = PI + wrap_angle(th_e - PI);
    let (t_e, n) = (
        Vec2::new(th_e.cos(), th_e.sin()),
        Vec2::new(-th_e.sin(), th_e.cos()),
    );
    let u0 = Vec2::x();
    // For a parameter: the curved part, the run-out and run-in that close the along-line
    // condition, and the residual distance of the end from the entry line.
    let eval = |param: f64| {
        let pieces = shape.pieces(param, deflection, vehicle);
        let mut path = Path::new(Vec2::zeros(), 0.0);
        pieces.iter().for_each(|p| path.push(*p));
        let f = path.end().position - e;
        let mut run_out = -(run_in + f.dot(&t_e)) / u0.dot(&t_e);
        let mut r = run_in;
        if run_out < 0.0 {
            run_out = 0.0;
            r = -f.dot(&t_e);
        }
        ((u0 * run_out + f).dot(&n), pieces, run_out, r)
    };
    let (mut lo, mut hi) = shape.range(e.y, vehicle);
    let (g_lo, g_hi) = (eval(lo).0, eval(hi).0);
    if g_lo.signum() == g_hi.signum() && g_lo.abs() > END_TOLERANCE_M {
        return None;
    }
    for _ in 0..SOLVE_ITERATIONS {
        let mid = 0.5 * (lo + hi);
        if eval(mid).0.signum() == g_lo.signum() {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let param = 0.5 * (lo + hi);
    let (g, pieces, run_out, run_in) = eval(param);
    (g.abs() < 1e-3).then_some(Solved {
        pieces,
        param,
        run_out,
        run_in,
    })
}

/// Plans the turn `req` asks for, with the profile its geometry allows: a U-turn (simple or
/// skip-row) when the target is at least 2·R_eff away, else a bulb to an adjacent row; then
/// checks it ([`check_path`]).
pub fn plan_turn(
    req: &TurnRequest,
    vehicle: &VehicleParams,
    cfg: &TurnConfig,
) -> Result<Turn, TurnError> {
    vehicle.validate().map_err(TurnError::Invalid)?;
    let valid = req.row_spacing_m.is_finite()
        && req.row_spacing_m > 0.0
        && req.headland.depth_m.is_finite()
        && req.headland.depth_m >= 0.0;
    if !valid {
        return Err(TurnError::Invalid(format!(
            "row spacing W = {} m and headland S = {} m must be positive",
            req.row_spacing_m, req.headland.depth_m
        )));
    }
    let local = req.exit.inv_mul(&req.entry);
    let mis = wrap_angle(local.rotation.angle() - PI);
    if mis.abs() > cfg.max_misalignment_rad {
        return Err(TurnError::Misaligned {
            angle_deg: mis.abs().to_degrees(),
            limit_deg: cfg.max_misalignment_rad.to_degrees(),
        });
    }
    let lateral = local.translation.vector.y;
    let rows_apart = (lateral.abs() / req.row_spacing_m).round() as usize;
    if rows_apart == 0 {
        return Err(TurnError::SameRow {
            lateral_m: lateral.abs(),
        });
    }
    let left = lateral > 0.0;
    // Canonical frame: mirror right turns into left turns.
    let canon = if left {
        local
    } else {
        Iso2::new(
            Vec2::new(local.translation.vector.x, -lateral),
            -local.rotation.angle(),
        )
    };
    let (kind, candidates) = match solve(Shape::U, &canon, cfg.run_in_m, vehicle) {
        Some(s) => (
            if rows_apart == 1 {
                TurnKind::SimpleU
            } else {
                TurnKind::SkipRow
            },
            vec![s],
        ),
        None if rows_apart == 1 => match solve(Shape::Bulb, &canon, cfg.run_in_m, vehicle) {
            Some(s) => {
                let asym = solve_asymmetric_bulb(&canon, cfg.run_in_m, s.param, vehicle);
                (
                    TurnKind::Bulb,
                    asym.into_iter().chain(std::iter::once(s)).collect(),
                )
            }
            None => {
                return Err(TurnError::Invalid(format!(
                    "no bulb turn reaches a row {:.2} m away",
                    lateral.abs()
                )))
            }
        },
        None => {
            return Err(TurnError::TooClose {
                rows_apart,
                lateral_m: lateral.abs(),
                min_lateral_m: 2.0 * effective_radius(vehicle),
                r_m: vehicle.min_turning_radius(),
            })
        }
    };
    // Build and check every candidate; keep the passing one that uses the least headland, or
    // report the shallowest.
    let built = candidates.into_iter().map(|solved| {
        let mut path = Path::new(req.exit.translation.vector, req.exit.rotation.angle());
        path.push(Piece::straight(solved.run_out));
        solved.pieces.iter().for_each(|p| path.push(*p));
        path.push(Piece::straight(solved.run_in));
        if !left {
            path = path.mirrored();
        }
        let check = check_path(
            &path.sample(cfg.sample_step_m),
            vehicle,
            &req.headland,
            &req.corridors,
            cfg.clearance_m,
        );
        (path, check, solved)
    });
    let best = built.min_by(|a, b| {
        (!a.1.ok(), a.1.max_depth_m)
            .partial_cmp(&(!b.1.ok(), b.1.max_depth_m))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let Some((path, check, solved)) = best else {
        return Err(TurnError::Invalid("no turn candidate".into()));
    };
    if !check.ok() {
        return Err(TurnError::DoesNotFit {
            kind,
            rows_apart,
            w_m: req.row_spacing_m,
            s_m: req.headland.depth_m,
            r_m: vehicle.min_turning_radius(),
            needed_s_m: check.max_depth_m + cfg.clearance_m,
            reason: describe(&check, cfg),
        });
    }
    Ok(Turn {
        kind,
        rows_apart,
        left,
        path,
        run_out_m: solved.run_out,
        run_in_m: solved.run_in,
        headland: req.headland,
        check,
    })
}

/// One line about the first violation of each kind.
fn describe(check: &PathCheck, cfg: &TurnConfig) -> String {
    let mut parts = Vec::new();
    if let Some(Violation::Headland { limit_m, .. }) = check
        .violations
        .iter()
        .find(|v| matches!(v, Violation::Headland { .. }))
    {
        parts.push(format!(
            "the footprint reaches {:.2} m beyond the row ends, so it needs S ≥ {:.2} m ({:.2} m clearance) but the limit leaves {:.2} m",
            check.max_depth_m,
            check.max_depth_m + cfg.clearance_m,
            cfg.clearance_m,
            limit_m
        ));
    }
    if let Some(Violation::Trees { s, corner }) = check
        .violations
        .iter()
        .find(|v| matches!(v, Violation::Trees { .. }))
    {
        parts.push(format!("at {s:.2} m along the turn a corner of the footprint ({:.2}, {:.2}) is among the trees outside both lanes", corner.x, corner.y));
    }
    if check.violations.iter().any(|v| {
        matches!(
            v,
            Violation::Curvature { .. }
                | Violation::Sharpness { .. }
                | Violation::Discontinuity { .. }
        )
    }) {
        parts.push(format!(
            "curvature limits broken (max |κ| {:.4} 1/m, max |dκ/ds| {:.4} 1/m²)",
            check.max_curvature, check.max_sharpness
        ));
    }
    parts.join("; ")
}

/// Table 1 selection for rows of spacing W and a headland of depth S (module docs): the
/// adjacent simple U-turn, else the adjacent bulb, else the skip-row U-turn to the nearest row
/// k ≤ [`TurnConfig::max_rows_apart`] with k·W ≥ 2·R_eff, each only if it fits; planned in the
/// canonical frame of [`TurnRequest::between_rows`] (a left turn).
///
/// ```
/// use orchard_nav::{select_turn, SteeringModel, TurnConfig, TurnKind, VehicleParams};
/// let v = VehicleParams::orchard_default(SteeringModel::Paper);
/// let t = select_turn(5.0, 8.0, &v, &TurnConfig::default()).unwrap(); // the flat world
/// assert_eq!((t.kind, t.rows_apart), (TurnKind::SkipRow, 2));
/// assert!(t.headland_used_m() <= 8.0 - 0.3);
/// ```
pub fn select_turn(
    row_spacing_m: f64,
    headland_m: f64,
    vehicle: &VehicleParams,
    cfg: &TurnConfig,
) -> Result<Turn, TurnError> {
    let two_r_eff = 2.0 * effective_radius(vehicle);
    let mut tried = Vec::new();
    for k in 1..=cfg.max_rows_apart.max(1) {
        let lateral = k as f64 * row_spacing_m;
        if k > 1 && lateral < two_r_eff {
            tried.push(format!("row {k} away is {lateral:.2} m < 2·R_eff"));
            continue;
        }
        match plan_turn(
            &TurnRequest::between_rows(row_spacing_m, headland_m, k, true),
            vehicle,
            cfg,
        ) {
            Ok(t) => return Ok(t),
            Err(e @ TurnError::Invalid(_)) => return Err(e),
            Err(TurnError::DoesNotFit {
                kind,
                needed_s_m,
                reason,
                ..
            }) => {
                tried.push(format!(
                    "{kind} to row {k} away needs S ≥ {needed_s_m:.2} m ({reason})"
                ));
                if kind != TurnKind::Bulb {
                    // Further rows need a longer straight across the headland, not more depth.
                    break;
                }
            }
            Err(e) => tried.push(format!("row {k} away: {e}")),
        }
    }
    Err(TurnError::NoFeasibleTurn {
        w_m: row_spacing_m,
        s_m: headland_m,
        r_m: vehicle.min_turning_radius(),
        two_r_eff_m: two_r_eff,
        tried,
    })
}

#[cfg(test)]
#[path = "turns_tests.rs"]
mod tests;
