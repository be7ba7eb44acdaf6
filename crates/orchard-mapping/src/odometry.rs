//! Encoder odometry of the first paper ("Encoder Odometry"):
//!
//! v_x = v·cos θ,  v_y = v·sin θ,  θ̇ = α·v/L
//!
//! with v from the drive-wheel encoder (Δφ·r over each sample period), α the steering-encoder
//! angle and L the wheelbase; integrated with the midpoint heading over each period. It measures
//! motion on the ground plane only: slopes and wheel slip make it drift (the paper's Figure 4).
//!
//! **Understeer** ([`with_understeer`], graph method only). The equation above is the
//! kinematic yaw rate, that of tyres without slip. Tyres corner at slip angles that grow with
//! the side force, so a vehicle turns less than its steering says, and the more the faster it
//! goes: in steady cornering δ = L/R + K·a_y, K the understeer gradient (Gillespie,
//! "Fundamentals of Vehicle Dynamics", 1992, ch. 6), so the yaw rate is v·δ/(L + K·v²). The
//! graph method estimates the gain c = K/L of each drive from what its lidar-corrected headings
//! lost in the turns ([`crate::graph_method`]).

use orchard_core::Stamp;

/// One reading of both encoders.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EncoderSample {
    /// Reading time.
    pub stamp: Stamp,
    /// Cumulative drive-wheel angle (rad).
    pub wheel_angle: f64,
    /// Steering angle α (rad).
    pub steer: f64,
}

/// Vehicle constants the odometry needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometryParams {
    /// Wheelbase L (m).
    pub wheelbase: f64,
    /// Nominal drive-wheel radius r (m).
    pub wheel_radius: f64,
}

/// A planar pose at a time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarPose {
    /// Time.
    pub stamp: Stamp,
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading θ (rad, unwrapped: it accumulates over laps).
    pub theta: f64,
    /// Distance driven since the start, S in the paper's loop closure (m).
    pub distance: f64,
}

/// Why odometry could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OdometryError {
    /// Time went backwards between two samples.
    #[error("encoder time goes backwards at sample {index}: {prev} ns then {next} ns")]
    TimeBackwards {
        /// Index of the later sample.
        index: usize,
        /// Earlier stamp (ns).
        prev: u64,
        /// Later stamp (ns).
        next: u64,
    },
    /// A reading is NaN or infinite.
    #[error("encoder sample {index} is not finite (wheel {wheel}, steer {steer})")]
    NotFinite {
        /// Index of the sample.
        index: usize,
        /// Wheel angle.
        wheel: f64,
        /// Steering angle.
        steer: f64,
    },
    /// Parameters out of range.
    #[error("odometry parameters must be positive: wheelbase {wheelbase} m, wheel radius {wheel_radius} m")]
    BadParams {
        /// Wheelbase.
        wheelbase: f64,
        /// Radius.
        wheel_radius: f64,
    },
}

/// Integrates encoder odometry from `start` (x, y, θ) over `samples`; one pose per sample.
///
/// ```
/// use orchard_core::Stamp;
/// use orchard_mapping::{encoder_odometry, EncoderSample, OdometryParams};
/// let p = OdometryParams { wheelbase: 2.0, wheel_radius: 0.5 };
/// // 2 rad of wheel rotation at r = 0.5 m is 1 m straight ahead.
/// let s = [EncoderSample { stamp: Stamp(0), wheel_angle: 0.0, steer: 0.0 },
///          EncoderSample { stamp: Stamp(1_000_000_000), wheel_angle: 2.0, steer: 0.0 }];
/// let poses = encoder_odometry(&s, p, (0.0, 0.0, 0.0)).unwrap();
/// assert!((poses[1].x - 1.0).abs() < 1e-12 && poses[1].y.abs() < 1e-12);
/// ```
pub fn encoder_odometry(
    samples: &[EncoderSample],
    params: OdometryParams,
    start: (f64, f64, f64),
) -> Result<Vec<PlanarPose>, OdometryError> {
    if !(params.wheelbase > 0.0 && params.wheel_radius > 0.0) {
        return Err(OdometryError::BadParams {
            wheelbase: params.wheelbase,
            wheel_radius: params.wheel_radius,
        });
    }
    let mut out = Vec::with_capacity(samples.len());
    let Some(first) = samples.first() else {
        return Ok(out);
    };
    let (mut x, mut y, mut theta) = start;
    let mut distance = 0.0;
    out.push(PlanarPose {
        stamp: first.stamp,
        x,
        y,
        theta,
        distance,
    });
    for (i, w) in samples.windows(2).enumerate() {
        let (a, b) = (w[0], w[1]);
        if !(b.wheel_angle.is_finite() && b.steer.is_finite()) {
            return Err(OdometryError::NotFinite {
                index: i + 1,
                wheel: b.wheel_angle,
                steer: b.steer,
            });
        }
        if b.stamp < a.stamp {
            return Err(OdometryError::TimeBackwards {
                index: i + 1,
                prev: a.stamp.0,
                next: b.stamp.0,
            });
        }
        // v·Δt = Δφ·r; θ̇·Δt = α·v·Δt/L, with α the mean of the period's two readings.
        let ds = (b.wheel_angle - a.wheel_angle) * params.wheel_radius;
        let dtheta = 0.5 * (a.steer + b.steer) * ds / params.wheelbase;
        let mid = theta + 0.5 * dtheta;
        x += ds * mid.cos();
        y += ds * mid.sin();
        theta += dtheta;
        distance += ds.abs();
        out.push(PlanarPose {
            stamp: b.stamp,
            x,
            y,
            theta,
            distance,
        });
    }
    Ok(out)
}

/// The odometry re-integrated with every step's length and heading change scaled by the
/// factors `factors(a, b)` gives for the step from pose `a` to pose `b`: the step is taken in
/// the frame of its first pose and laid out again from the new pose. The distance driven is
/// unchanged.
pub fn rescale_steps(
    poses: &[PlanarPose],
    factors: impl Fn(&PlanarPose, &PlanarPose) -> (f64, f64),
) -> Vec<PlanarPose> {
    let Some(first) = poses.first() else {
        return Vec::new();
    };
    let mut out = Vec::with_capacity(poses.len());
    out.push(*first);
    let (mut x, mut y, mut theta) = (first.x, first.y, first.theta);
    for w in poses.windows(2) {
        let (a, b) = (w[0], w[1]);
        let (fl, ft) = factors(&a, &b);
        // The step's chord leaves at half its turn from the first heading; with the turn
        // scaled, so is that half.
        let dth = b.theta - a.theta;
        let (s, c) = a.theta.sin_cos();
        let (dx, dy) = (b.x - a.x, b.y - a.y);
        let (fwd, left) = (c * dx + s * dy, -s * dx + c * dy);
        let (s2, c2) = (theta + 0.5 * (ft - 1.0) * dth).sin_cos();
        x += fl * (c2 * fwd - s2 * left);
        y += fl * (s2 * fwd + c2 * left);
        theta += ft * dth;
        out.push(PlanarPose { x, y, theta, ..b });
    }
    out
}

/// The speed of the step from `a` to `b` (m/s; 0 over no time).
pub fn step_speed(a: &PlanarPose, b: &PlanarPose) -> f64 {
    let dt = b.stamp.0.saturating_sub(a.stamp.0) as f64 * 1e-9;
    if dt > 0.0 {
        (b.distance - a.distance).abs() / dt
    } else {
        0.0
    }
}

/// The odometry with the understeer of the module docs taken in: every step's heading change
/// scaled by 1/(1 + c·v²), v the step's speed and c = K/L (s²/m²) the understeer gradient over
/// the wheelbase. Straight steps and the distance driven are unchanged.
pub fn with_understeer(poses: &[PlanarPose], c: f64) -> Vec<PlanarPose> {
    rescale_steps(poses, |a, b| {
        let v = step_speed(a, b);
        (1.0, 1.0 / (1.0 + c * v * v).max(f64::MIN_POSITIVE))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A circle of radius `r` driven at `v` m/s as odometry, one pose every 10 ms.
    pub(crate) fn circle(r: f64, v: f64, seconds: f64) -> Vec<PlanarPose> {
        let n = (seconds / 0.01).round() as usize;
        (0..=n)
            .map(|i| {
                let t = i as f64 * 0.01;
                let th = v * t / r;
                PlanarPose {
                    stamp: Stamp((t * 1e9).round() as u64),
                    x: r * th.sin(),
                    y: r * (1.0 - th.cos()),
                    theta: th,
                    distance: v * t,
                }
            })
            .collect()
    }

    #[test]
    fn understeer_turns_a_fast_corner_less_than_a_slow_one() {
        let c = 0.01;
        for v in [1.0, 3.0] {
            // A quarter turn of radius 5 m.
            let odo = circle(5.0, v, 0.5 * std::f64::consts::PI * 5.0 / v);
            let us = with_understeer(&odo, c);
            let turned = us.last().unwrap().theta - us[0].theta;
            let expected = odo.last().unwrap().theta / (1.0 + c * v * v);
            assert!(
                (turned - expected).abs() < 1e-9,
                "v {v}: {turned} vs {expected}"
            );
            assert_eq!(us.last().unwrap().distance, odo.last().unwrap().distance);
        }
        // No gain, the same track (re-integrated, so to rounding).
        let odo = circle(5.0, 2.0, 3.0);
        for (a, b) in with_understeer(&odo, 0.0).iter().zip(&odo) {
            assert!((a.x - b.x).abs() < 1e-9 && (a.y - b.y).abs() < 1e-9);
            assert!((a.theta - b.theta).abs() < 1e-12);
        }
    }
}
