//! Encoder odometry of the first paper ("Encoder Odometry"):
//!
//! v_x = v·cos θ,  v_y = v·sin θ,  θ̇ = α·v/L
//!
//! with v from the drive-wheel encoder (Δφ·r over each sample period), α the steering-encoder
//! angle and L the wheelbase; integrated with the midpoint heading over each period. It measures
//! motion on the ground plane only: slopes and wheel slip make it drift (the paper's Figure 4).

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
