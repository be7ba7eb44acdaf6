//! Noise profiles: the physically plausible error budget of encoders, slip and lidar.
//!
//! Magnitudes follow what the first paper's vehicle class shows (Toro Workman chassis, Hokuyo
//! scanner): wheel-radius calibration within about 1 %, a steering-encoder offset of a few tenths
//! of a degree, slip of a few percent that grows with grade and in turns (its Figure 4 drift),
//! a centimetre of range noise.

use serde::Serialize;

use crate::config::NoiseConfig;
use crate::error::WorldError;

/// Resolved noise parameters (a profile with its overrides applied).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NoiseParams {
    /// Relative error of the nominal wheel radius the odometry uses: r_nominal = r_true·(1+e).
    /// Negative values model a radius calibrated on the ground, which absorbs mean slip.
    pub wheel_radius_scale_error: f64,
    /// Constant offset of the steering encoder (degrees).
    pub steer_offset_deg: f64,
    /// Drive-wheel encoder ticks per wheel revolution.
    pub wheel_ticks_per_rev: u32,
    /// Steering-encoder quantisation step (degrees).
    pub steer_resolution_deg: f64,
    /// Steering-encoder white noise (degrees, 1σ).
    pub steer_noise_deg: f64,
    /// Longitudinal slip on level ground (fraction of wheel speed).
    pub slip_long_base: f64,
    /// Extra longitudinal slip per unit grade climbed along the heading (fraction per tan of
    /// the grade): the wheels spin more uphill and skid downhill, where the slip goes negative.
    pub slip_long_per_grade: f64,
    /// Downhill side-slip speed per unit cross grade (fraction of speed per tan(roll)).
    pub slip_lat_per_grade: f64,
    /// Yaw-rate loss per m/s² of lateral acceleration (understeer in turns).
    pub slip_yaw_per_lat_accel: f64,
    /// Standard deviation of the slowly varying random slip component (fraction).
    pub slip_noise: f64,
    /// Lidar range noise (m, 1σ).
    pub lidar_range_std_m: f64,
    /// Probability that a beam returns nothing (NaN range).
    pub lidar_dropout: f64,
    /// Probability that a beam returns a spurious short range.
    pub lidar_spurious: f64,
    /// Relative ripple of the lidar motor speed.
    pub motor_speed_ripple: f64,
    /// Standard deviation of the human driver's lateral wander about the route (m).
    pub driver_lateral_std_m: f64,
}

/// Names of the built-in profiles.
pub const PROFILES: [&str; 3] = ["none", "nominal", "slippery"];

impl NoiseParams {
    /// A perfect vehicle and sensors (only quantisation remains).
    pub fn none() -> Self {
        NoiseParams {
            wheel_radius_scale_error: 0.0,
            steer_offset_deg: 0.0,
            wheel_ticks_per_rev: 4096,
            steer_resolution_deg: 0.05,
            steer_noise_deg: 0.0,
            slip_long_base: 0.0,
            slip_long_per_grade: 0.0,
            slip_lat_per_grade: 0.0,
            slip_yaw_per_lat_accel: 0.0,
            slip_noise: 0.0,
            lidar_range_std_m: 0.0,
            lidar_dropout: 0.0,
            lidar_spurious: 0.0,
            motor_speed_ripple: 0.0,
            driver_lateral_std_m: 0.0,
        }
    }

    /// A well-kept vehicle on firm, grassy ground, whose wheel radius was calibrated by driving
    /// a measured distance on that ground: the calibrated radius absorbs the mean level-ground
    /// slip, leaving (1 + e)/(1 − s₀) − 1 = +0.15 % distance error.
    pub fn nominal() -> Self {
        NoiseParams {
            wheel_radius_scale_error: -0.0085,
            steer_offset_deg: 0.03,
            wheel_ticks_per_rev: 1024,
            steer_resolution_deg: 0.1,
            steer_noise_deg: 0.05,
            slip_long_base: 0.01,
            slip_long_per_grade: 0.15,
            slip_lat_per_grade: 0.05,
            slip_yaw_per_lat_accel: 0.01,
            slip_noise: 0.004,
            lidar_range_std_m: 0.01,
            lidar_dropout: 0.01,
            lidar_spurious: 0.0005,
            motor_speed_ripple: 0.002,
            driver_lateral_std_m: 0.12,
        }
    }

    /// Wet grass on steep headlands: slip several times the nominal one. The radius is
    /// calibrated on level ground as in [`NoiseParams::nominal`] (+0.3 % there); on slopes the
    /// extra slip is not calibrated away.
    pub fn slippery() -> Self {
        NoiseParams {
            wheel_radius_scale_error: -0.012,
            slip_long_base: 0.015,
            slip_long_per_grade: 0.3,
            slip_lat_per_grade: 0.2,
            slip_yaw_per_lat_accel: 0.03,
            slip_noise: 0.01,
            ..Self::nominal()
        }
    }

    /// Resolves `[noise]`: the named profile with every override applied.
    pub fn from_config(c: &NoiseConfig) -> Result<Self, WorldError> {
        let mut p = match c.profile.as_str() {
            "none" => Self::none(),
            "nominal" => Self::nominal(),
            "slippery" => Self::slippery(),
            other => {
                return Err(WorldError::invalid(
                    "noise.profile",
                    format!("one of {PROFILES:?}"),
                    format!("{other:?}"),
                ))
            }
        };
        macro_rules! apply {
            ($($f:ident),*) => { $( if let Some(v) = c.$f { p.$f = v; } )* };
        }
        apply!(
            wheel_radius_scale_error,
            steer_offset_deg,
            wheel_ticks_per_rev,
            steer_resolution_deg,
            steer_noise_deg,
            slip_long_base,
            slip_long_per_grade,
            slip_lat_per_grade,
            slip_yaw_per_lat_accel,
            slip_noise,
            lidar_range_std_m,
            lidar_dropout,
            lidar_spurious,
            motor_speed_ripple,
            driver_lateral_std_m
        );
        p.check()?;
        Ok(p)
    }

    fn check(&self) -> Result<(), WorldError> {
        let probs = [
            ("noise.lidar_dropout", self.lidar_dropout),
            ("noise.lidar_spurious", self.lidar_spurious),
        ];
        for (k, v) in probs {
            if !(0.0..=0.5).contains(&v) {
                return Err(WorldError::invalid(
                    k,
                    "a probability in [0, 0.5]",
                    v.to_string(),
                ));
            }
        }
        let nonneg = [
            ("noise.steer_resolution_deg", self.steer_resolution_deg),
            ("noise.steer_noise_deg", self.steer_noise_deg),
            ("noise.slip_long_base", self.slip_long_base),
            ("noise.slip_long_per_grade", self.slip_long_per_grade),
            ("noise.slip_lat_per_grade", self.slip_lat_per_grade),
            ("noise.slip_yaw_per_lat_accel", self.slip_yaw_per_lat_accel),
            ("noise.slip_noise", self.slip_noise),
            ("noise.lidar_range_std_m", self.lidar_range_std_m),
            ("noise.motor_speed_ripple", self.motor_speed_ripple),
            ("noise.driver_lateral_std_m", self.driver_lateral_std_m),
        ];
        for (k, v) in nonneg {
            if !v.is_finite() || v < 0.0 {
                return Err(WorldError::invalid(
                    k,
                    "a finite number >= 0",
                    v.to_string(),
                ));
            }
        }
        if !self.wheel_radius_scale_error.is_finite() || self.wheel_radius_scale_error.abs() >= 0.2
        {
            return Err(WorldError::invalid(
                "noise.wheel_radius_scale_error",
                "a relative error with |e| < 0.2",
                self.wheel_radius_scale_error.to_string(),
            ));
        }
        if !self.steer_offset_deg.is_finite() || self.steer_offset_deg.abs() > 5.0 {
            return Err(WorldError::invalid(
                "noise.steer_offset_deg",
                "an offset within ±5°",
                self.steer_offset_deg.to_string(),
            ));
        }
        if self.wheel_ticks_per_rev == 0 {
            return Err(WorldError::invalid(
                "noise.wheel_ticks_per_rev",
                "a positive tick count",
                "0",
            ));
        }
        if self.slip_long_base + self.slip_noise * 3.0 >= 0.5 {
            return Err(WorldError::invalid(
                "noise.slip_long_base",
                "slip well below 50 %",
                self.slip_long_base.to_string(),
            ));
        }
        Ok(())
    }
}
