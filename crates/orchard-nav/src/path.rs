//! Curvature-continuous planar paths built from pieces whose curvature varies linearly with
//! arc length: straight lines (κ = 0), circular arcs (κ constant) and clothoids (Euler spirals,
//! κ(t) = κ₀ + (κ₁ − κ₀)·t/ℓ). These are the "row following" and "end-of-row turning" segments
//! of the first paper's "Path Generation and Turning" (its Figure 3, left), concatenated into
//! one path.
//!
//! Along a piece the heading is exact, θ(t) = θ₀ + κ₀·t + (κ₁ − κ₀)·t²/(2ℓ); the position
//! p(t) = p₀ + ∫₀ᵗ (cos θ, sin θ) dτ is integrated with 4-point Gauss–Legendre quadrature over
//! sub-intervals of at most [`QUAD_STEP_M`], accurate to far below a micrometre for the
//! curvatures of a vehicle (`path::tests::clothoid_matches_fine_euler_integration`).

use orchard_core::{Iso2, Vec2};

/// Longest sub-interval of the position quadrature (m).
pub const QUAD_STEP_M: f64 = 0.1;

/// One piece of a path: curvature linear in arc length from `kappa_start` to `kappa_end`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Piece {
    /// Arc length ℓ (m, ≥ 0).
    pub length_m: f64,
    /// Curvature at the start (1/m, > 0 turns left).
    pub kappa_start: f64,
    /// Curvature at the end (1/m).
    pub kappa_end: f64,
}

impl Piece {
    /// Straight line of length `l`.
    pub fn straight(l: f64) -> Self {
        Piece {
            length_m: l,
            kappa_start: 0.0,
            kappa_end: 0.0,
        }
    }
    /// Circular arc of length `l` and curvature `kappa`.
    pub fn arc(l: f64, kappa: f64) -> Self {
        Piece {
            length_m: l,
            kappa_start: kappa,
            kappa_end: kappa,
        }
    }
    /// Clothoid from curvature `k0` to `k1` at sharpness `sigma` (> 0): ℓ = |k1 − k0|/σ.
    pub fn clothoid(k0: f64, k1: f64, sigma: f64) -> Self {
        Piece {
            length_m: (k1 - k0).abs() / sigma,
            kappa_start: k0,
            kappa_end: k1,
        }
    }
    /// Curvature at arc length `t` into the piece.
    pub fn curvature_at(&self, t: f64) -> f64 {
        if self.length_m <= 0.0 {
            return self.kappa_end;
        }
        self.kappa_start + (self.kappa_end - self.kappa_start) * t / self.length_m
    }
    /// Heading change from the start to arc length `t`: κ₀·t + (κ₁ − κ₀)·t²/(2ℓ).
    pub fn heading_change(&self, t: f64) -> f64 {
        if self.length_m <= 0.0 {
            return 0.0;
        }
        self.kappa_start * t + (self.kappa_end - self.kappa_start) * t * t / (2.0 * self.length_m)
    }
    /// Heading change over the whole piece, ℓ·(κ₀ + κ₁)/2.
    pub fn deflection(&self) -> f64 {
        0.5 * self.length_m * (self.kappa_start + self.kappa_end)
    }
    /// Sharpness dκ/ds (1/m²).
    pub fn sharpness(&self) -> f64 {
        if self.length_m <= 0.0 {
            0.0
        } else {
            (self.kappa_end - self.kappa_start) / self.length_m
        }
    }
}

/// A state along a path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathPoint {
    /// Arc length from the start of the path (m).
    pub s: f64,
    /// Position (m).
    pub position: Vec2,
    /// Heading (rad), continuous (not wrapped) along the path.
    pub heading: f64,
    /// Curvature (1/m, > 0 turns left).
    pub curvature: f64,
}

impl PathPoint {
    /// The point as a rigid transform.
    pub fn pose(&self) -> Iso2 {
        Iso2::new(self.position, self.heading)
    }
    /// Unit tangent.
    pub fn tangent(&self) -> Vec2 {
        Vec2::new(self.heading.cos(), self.heading.sin())
    }
}

/// A path: a start state and a chain of pieces.
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    /// Start position (m).
    pub start: Vec2,
    /// Start heading (rad).
    pub start_heading: f64,
    /// Pieces in driving order; zero-length pieces are allowed and ignored.
    pub pieces: Vec<Piece>,
}

/// Advances `(p, θ)` by `t` along `piece` starting at arc length `t0` into it.
fn advance(piece: &Piece, t0: f64, t: f64, p: Vec2, theta_piece_start: f64) -> Vec2 {
    const GL_X: [f64; 4] = [
        -0.861_136_311_594_052_6,
        -0.339_981_043_584_856_3,
        0.339_981_043_584_856_3,
        0.861_136_311_594_052_6,
    ];
    const GL_W: [f64; 4] = [
        0.347_854_845_137_453_9,
        0.652_145_154_862_546_1,
        0.652_145_154_862_546_1,
        0.347_854_845_137_453_9,
    ];
    let n = ((t - t0) / QUAD_STEP_M).ceil().max(1.0) as usize;
    let h = (t - t0) / n as f64;
    let mut acc = p;
    for i in 0..n {
        let mid = t0 + (i as f64 + 0.5) * h;
        for (x, w) in GL_X.iter().zip(GL_W) {
            let th = theta_piece_start + piece.heading_change(mid + 0.5 * h * x);
            acc += Vec2::new(th.cos(), th.sin()) * (0.5 * h * w);
        }
    }
    acc
}

impl Path {
    /// A path starting at `pose` (position and heading) with no pieces yet.
    pub fn new(start: Vec2, start_heading: f64) -> Self {
        Path {
            start,
            start_heading,
            pieces: Vec::new(),
        }
    }

    /// Appends a piece, skipping zero-length ones.
    pub fn push(&mut self, piece: Piece) {
        if piece.length_m > 0.0 {
            self.pieces.push(piece);
        }
    }

    /// Total arc length (m).
    pub fn length(&self) -> f64 {
        self.pieces.iter().map(|p| p.length_m).sum()
    }

    /// State at the end of the path.
    ///
    /// ```
    /// use orchard_nav::path::{Path, Piece};
    /// use orchard_core::Vec2;
    /// let mut p = Path::new(Vec2::zeros(), 0.0);
    /// p.push(Piece::arc(std::f64::consts::PI * 2.0, 0.5)); // half circle of radius 2
    /// let e = p.end();
    /// assert!((e.position - Vec2::new(0.0, 4.0)).norm() < 1e-9);
    /// assert!((e.heading - std::f64::consts::PI).abs() < 1e-12);
    /// ```
    pub fn end(&self) -> PathPoint {
        let mut p = self.start;
        let mut th = self.start_heading;
        let mut s = 0.0;
        for piece in &self.pieces {
            p = advance(piece, 0.0, piece.length_m, p, th);
            th += piece.deflection();
            s += piece.length_m;
        }
        let curvature = self.pieces.last().map(|p| p.kappa_end).unwrap_or(0.0);
        PathPoint {
            s,
            position: p,
            heading: th,
            curvature,
        }
    }

    /// Samples every `step` metres of arc length, plus the exact end point.
    pub fn sample(&self, step: f64) -> Vec<PathPoint> {
        let step = step.max(1e-4);
        let mut out = Vec::new();
        let (mut p, mut th, mut s0) = (self.start, self.start_heading, 0.0);
        let mut next = 0.0;
        for piece in &self.pieces {
            let l = piece.length_m;
            let (mut q, mut t_prev) = (p, 0.0);
            while next < s0 + l {
                let t = next - s0;
                q = advance(piece, t_prev, t, q, th);
                t_prev = t;
                out.push(PathPoint {
                    s: next,
                    position: q,
                    heading: th + piece.heading_change(t),
                    curvature: piece.curvature_at(t),
                });
                next = (out.len()) as f64 * step;
            }
            p = advance(piece, t_prev, l, q, th);
            th += piece.deflection();
            s0 += l;
        }
        let last_kappa = self.pieces.last().map(|p| p.kappa_end).unwrap_or(0.0);
        if out.last().is_none_or(|last| s0 - last.s > 1e-9) {
            out.push(PathPoint {
                s: s0,
                position: p,
                heading: th,
                curvature: last_kappa,
            });
        }
        out
    }

    /// Mirrors the path about the line through its start along its start heading (left turns
    /// become right turns).
    pub fn mirrored(&self) -> Self {
        let pieces = self
            .pieces
            .iter()
            .map(|p| Piece {
                length_m: p.length_m,
                kappa_start: -p.kappa_start,
                kappa_end: -p.kappa_end,
            })
            .collect();
        Path {
            start: self.start,
            start_heading: self.start_heading,
            pieces,
        }
    }

    /// The same path moved rigidly by `tf` (applied after the path's own start pose).
    pub fn transformed(&self, tf: &Iso2) -> Self {
        Path {
            start: (tf * nalgebra::Point2::from(self.start)).coords,
            start_heading: self.start_heading + tf.rotation.angle(),
            pieces: self.pieces.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clothoid_matches_fine_euler_integration() {
        let mut path = Path::new(Vec2::new(1.0, -2.0), 0.3);
        path.push(Piece::clothoid(0.0, 0.3, 0.4));
        path.push(Piece::arc(2.0, 0.3));
        path.push(Piece::clothoid(0.3, -0.2, 0.4));
        let end = path.end();
        // Midpoint-rule reference with a 10 µm step.
        let (mut p, mut th) = (path.start, path.start_heading);
        let h = 1e-5;
        for piece in &path.pieces {
            let n = (piece.length_m / h).round() as usize;
            let dh = piece.length_m / n as f64;
            for i in 0..n {
                let k = piece.curvature_at((i as f64 + 0.5) * dh);
                let tm = th + 0.5 * k * dh;
                p += Vec2::new(tm.cos(), tm.sin()) * dh;
                th += k * dh;
            }
        }
        assert!(
            (end.position - p).norm() < 1e-7,
            "{} vs {}",
            end.position,
            p
        );
        assert!((end.heading - th).abs() < 1e-7);
    }

    #[test]
    fn samples_are_evenly_spaced_and_end_at_the_end() {
        let mut path = Path::new(Vec2::zeros(), 0.0);
        path.push(Piece::straight(1.02));
        path.push(Piece::clothoid(0.0, 0.25, 0.3));
        path.push(Piece::arc(0.0, 0.25));
        path.push(Piece::arc(1.5, 0.25));
        let s = path.sample(0.05);
        assert_eq!(path.pieces.len(), 3, "zero-length piece dropped");
        for w in s.windows(2) {
            let ds = w[1].s - w[0].s;
            assert!(ds > 0.0 && ds <= 0.05 + 1e-12);
            assert!(((w[1].position - w[0].position).norm() - ds).abs() < 1e-3 * ds + 1e-12);
        }
        let e = path.end();
        let last = s.last().unwrap();
        assert!(
            (last.position - e.position).norm() < 1e-9 && (last.s - path.length()).abs() < 1e-12
        );
    }

    #[test]
    fn mirror_flips_the_turn_side() {
        let mut path = Path::new(Vec2::zeros(), 0.0);
        path.push(Piece::arc(1.0, 0.5));
        let a = path.end();
        let b = path.mirrored().end();
        assert!(
            (a.position.x - b.position.x).abs() < 1e-12
                && (a.position.y + b.position.y).abs() < 1e-12
        );
    }
}
