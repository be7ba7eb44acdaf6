//! The vehicle's roll and pitch while it drives, from the trunks, and the levelling of the
//! returns with them (first paper, "Point Cloud Registration": the returns are placed in the
//! vehicle's frame, which on a slope is tilted).
//!
//! The scan line lies in the vehicle's own plane, so a return z above that plane is placed
//! z·sin(roll) across and z·sin(pitch) along from where it is: on `steep`'s 8° cross slope
//! the row band's points (0.3-2.2 m up) move 0.17 m towards the low side, and the row
//! detector puts the lane's centre line there. There is no inclinometer; but trunks stand
//! vertical, and the rotating scan plane cuts each one at several heights within a tenth of a
//! second. The cut pairs of [`orchard_mapping::attitude`] (horizontal difference Δ_b = u·Δz
//! in the vehicle's axes, u = (−tan p, tan φ)) over the last [`WINDOW_S`] give the tilt as
//! their pooled slope ([`orchard_mapping::attitude::slope`]); a point b of the vehicle frame
//! then lies horizontally at the first two rows of R_y(p)·R_x(φ)·b ([`TiltTrig::offset`]).
//!
//! Heights stay above the vehicle's plane (the bands the points are sorted into keep their
//! meaning), only the horizontal positions move. With fewer than
//! [`orchard_mapping::attitude::MIN_PAIRS`] pairs in the window (a bare headland, the turn)
//! there is no tilt and the returns are placed as the plane has them.
//!
//! Known limits: the window averages the rocking on rough ground (±2° over a couple of
//! metres), so a return is levelled with the last two seconds' mean tilt; leaning trunks bias
//! the tilt by their mean lean.

use std::collections::VecDeque;

use orchard_core::{Stamp, Vec2, Vec3};
use orchard_mapping::attitude::{slope, tilt_of_slope, CutPair, CutPairer, MAX_TILT_RAD};
use orchard_mapping::trunks::TrunkHit;

/// Span of the cut pairs pooled into one tilt (s): about two and a half metres at cruise
/// speed, one wavelength of the ground's roughness.
pub const WINDOW_S: f64 = 2.0;

/// The tilt from the trunks cut in the last [`WINDOW_S`] (module docs).
#[derive(Debug, Clone, Default)]
pub struct OnlineTilt {
    pairer: CutPairer,
    pairs: VecDeque<CutPair>,
    fresh: Vec<CutPair>,
    tilt: Option<(f64, f64)>,
}

impl OnlineTilt {
    /// The trunks one scan line cut (as detected, in the vehicle-plane projection) at `stamp`
    /// with the odometry heading `theta`.
    pub fn push_line(&mut self, stamp: Stamp, theta: f64, hits: &[TrunkHit]) {
        self.fresh.clear();
        self.pairer.push(stamp, theta, hits, &mut self.fresh);
        let changed = !self.fresh.is_empty();
        self.pairs.extend(self.fresh.drain(..));
        let window = (WINDOW_S * 1e9) as u64;
        let before = self.pairs.len();
        while self
            .pairs
            .front()
            .is_some_and(|p| stamp.0.saturating_sub(p.stamp.0) > window)
        {
            self.pairs.pop_front();
        }
        if changed || self.pairs.len() != before {
            self.tilt = slope(self.pairs.make_contiguous())
                .map(tilt_of_slope)
                .filter(|(r, p)| r.abs() <= MAX_TILT_RAD && p.abs() <= MAX_TILT_RAD);
        }
    }

    /// (roll, pitch) (rad; ROS convention, pitch positive nose down), or `None` without enough
    /// recent pairs.
    pub fn tilt(&self) -> Option<(f64, f64)> {
        self.tilt
    }
}

/// A tilt (roll φ, pitch p) with its sines and cosines, for levelling many points with it.
#[derive(Debug, Clone, Copy)]
pub struct TiltTrig {
    sr: f64,
    cr: f64,
    sp: f64,
    cp: f64,
}

impl TiltTrig {
    /// For (roll, pitch).
    pub fn new((roll, pitch): (f64, f64)) -> Self {
        let (sr, cr) = roll.sin_cos();
        let (sp, cp) = pitch.sin_cos();
        TiltTrig { sr, cr, sp, cp }
    }

    /// How far the point `b` of the vehicle frame (z above the vehicle's plane) lies
    /// horizontally from where the plane places it, in the vehicle's forward and left axes:
    /// (X, Y) − (b.x, b.y) with (X, Y) the first two rows of R_y(p)·R_x(φ)·b.
    pub fn offset(&self, b: Vec3) -> Vec2 {
        let x = b.x * self.cp + self.sp * (b.y * self.sr + b.z * self.cr);
        let y = b.y * self.cr - b.z * self.sr;
        Vec2::new(x - b.x, y - b.y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Vector3};

    #[test]
    fn the_offset_is_the_rotation_into_the_horizontal() {
        let (roll, pitch) = (8f64.to_radians(), -4f64.to_radians());
        let r = Rotation3::from_euler_angles(roll, pitch, 0.0);
        for b in [
            Vector3::new(2.0, 2.5, 1.2),
            Vector3::new(-1.0, -2.5, 0.4),
            Vector3::new(5.0, 0.0, 0.0),
        ] {
            let w = r * b;
            let d = TiltTrig::new((roll, pitch)).offset(b);
            assert!(
                (b.x + d.x - w.x).abs() < 1e-12 && (b.y + d.y - w.y).abs() < 1e-12,
                "{b:?}"
            );
        }
        // Canopy 1.2 m up on an 8° cross slope: 0.167 m towards the low side.
        assert!(
            (TiltTrig::new((roll, 0.0))
                .offset(Vector3::new(0.0, 0.0, 1.2))
                .y
                + 1.2 * roll.sin())
            .abs()
                < 1e-12
        );
    }

    /// Cuts of trunks beside a vehicle driving along +x at 1.25 m/s, rolled and pitched: each
    /// trunk at (X, Y) is cut at heights sweeping upwards, and placed in the vehicle's plane
    /// at (X − z·tan p, Y + z·tan φ) relative to the vehicle.
    fn drive(roll: f64, pitch: f64, seconds: f64) -> OnlineTilt {
        let mut t = OnlineTilt::default();
        let trunks: Vec<Vec2> = (0..60)
            .flat_map(|k| {
                [
                    Vec2::new(1.2 * k as f64, 2.5),
                    Vec2::new(1.2 * k as f64 + 0.6, -2.5),
                ]
            })
            .collect();
        let lines = (seconds * 40.0) as usize;
        for k in 0..lines {
            let s = k as f64 / 40.0;
            let x = 1.25 * s;
            // The cut height rises through the trunk band over a fifth of a second.
            let z = 0.3 + 0.05 * (k % 8) as f64;
            let hits: Vec<TrunkHit> = trunks
                .iter()
                .filter(|p| (p.x - x - 4.0).abs() < 3.0)
                .map(|p| {
                    let body = Vector3::new(p.x - x - z * pitch.tan(), p.y + z * roll.tan(), z);
                    TrunkHit {
                        axis: Vec2::new(body.x + x, body.y),
                        origin: Vec2::new(x, 0.0),
                        body,
                    }
                })
                .collect();
            t.push_line(Stamp((s * 1e9) as u64), 0.0, &hits);
        }
        t
    }

    #[test]
    fn the_trunks_give_the_tilt() {
        let (roll, pitch) = (8f64.to_radians(), -4f64.to_radians());
        let (r, p) = drive(roll, pitch, 5.0).tilt().expect("a tilt");
        assert!(
            (r - roll).abs() < 1e-3 && (p - pitch).abs() < 1e-3,
            "{} {}",
            r.to_degrees(),
            p.to_degrees()
        );
    }

    #[test]
    fn no_trunks_no_tilt() {
        let mut t = drive(0.1, 0.0, 5.0);
        assert!(t.tilt().is_some());
        // Three seconds of lines with no trunk: the pairs age out of the window.
        for k in 0..120 {
            t.push_line(Stamp(5_000_000_000 + k * 25_000_000), 0.0, &[]);
        }
        assert_eq!(t.tilt(), None);
    }
}
