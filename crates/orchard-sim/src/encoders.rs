//! Drive-wheel and steering encoders (the first paper's "Encoder Odometry" inputs): the rear
//! wheel's cumulative angle quantised to the encoder's ticks, and the steering angle with a
//! calibration offset, quantisation and noise.

use orchard_world::NoiseParams;
use rand::Rng;
use rand_distr::StandardNormal;
use rand_pcg::Pcg64Mcg;

/// What the two encoders report at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EncoderReading {
    /// Rear-wheel angle, cumulative (rad), a whole number of ticks.
    pub wheel_angle: f64,
    /// Rear-wheel angular velocity from the tick difference over the last period (rad/s).
    pub wheel_velocity: f64,
    /// Steering angle α as measured (rad).
    pub steer: f64,
    /// Steering rate from the last two readings (rad/s).
    pub steer_rate: f64,
}

/// Both encoders with their state between readings.
#[derive(Debug, Clone)]
pub struct Encoders {
    tick: f64,
    steer_step: f64,
    steer_offset: f64,
    steer_noise: f64,
    last: Option<(f64, EncoderReading)>,
}

impl Encoders {
    /// Encoders with the resolutions and errors of the noise profile.
    pub fn new(noise: &NoiseParams) -> Self {
        Encoders {
            tick: std::f64::consts::TAU / noise.wheel_ticks_per_rev as f64,
            steer_step: noise.steer_resolution_deg.to_radians().max(1e-9),
            steer_offset: noise.steer_offset_deg.to_radians(),
            steer_noise: noise.steer_noise_deg.to_radians(),
            last: None,
        }
    }

    /// Reads both encoders at time `t` (s) given the true wheel angle and steering angle.
    pub fn read(
        &mut self,
        t: f64,
        wheel_angle: f64,
        steer: f64,
        rng: &mut Pcg64Mcg,
    ) -> EncoderReading {
        let wheel = (wheel_angle / self.tick).floor() * self.tick;
        let z: f64 = rng.sample(StandardNormal);
        let s = ((steer + self.steer_offset + self.steer_noise * z) / self.steer_step).round()
            * self.steer_step;
        let (wv, sr) = match self.last {
            Some((t_prev, prev)) if t > t_prev => (
                (wheel - prev.wheel_angle) / (t - t_prev),
                (s - prev.steer) / (t - t_prev),
            ),
            _ => (0.0, 0.0),
        };
        let r = EncoderReading {
            wheel_angle: wheel,
            wheel_velocity: wv,
            steer: s,
            steer_rate: sr,
        };
        self.last = Some((t, r));
        r
    }
}
