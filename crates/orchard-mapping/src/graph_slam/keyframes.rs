//! Keyframe selection on a dense odometry track: one keyframe at every distinct sighting time
//! (so every sighting hangs on a pose of its own time) plus one whenever the vehicle has driven
//! [`super::SlamConfig::keyframe_distance`] or turned [`super::SlamConfig::keyframe_angle`] since
//! the last keyframe, so long stretches without sightings still carry odometry factors of
//! bounded length (Grisetti et al. 2010, §III, the pose-graph construction).
//!
//! Poses between odometry samples are linearly interpolated in `(x, y, θ)` (θ is unwrapped), as
//! are the driven distance and the accumulated absolute turn.

use super::SlamError;
use crate::odometry::PlanarPose;
use orchard_core::{se2, Iso2, Stamp};

/// A dense odometry sample with the accumulated absolute turn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackSample {
    /// Time.
    pub stamp: Stamp,
    /// Odometry x (m).
    pub x: f64,
    /// Odometry y (m).
    pub y: f64,
    /// Odometry heading (rad, unwrapped).
    pub theta: f64,
    /// Distance driven since the start (m).
    pub distance: f64,
    /// Σ|Δθ| since the start (rad).
    pub turned: f64,
}

impl TrackSample {
    /// The odometry pose as an SE(2) element.
    pub fn iso(&self) -> Iso2 {
        se2::from_xytheta(self.x, self.y, self.theta)
    }
}

/// A validated odometry track with interpolation.
#[derive(Debug, Clone)]
pub(crate) struct Track {
    samples: Vec<TrackSample>,
}

impl Track {
    /// Validates (non-empty, finite, time non-decreasing) and accumulates the turn.
    pub fn new(poses: &[PlanarPose]) -> Result<Self, SlamError> {
        if poses.is_empty() {
            return Err(SlamError::EmptyOdometry);
        }
        let mut samples = Vec::with_capacity(poses.len());
        let mut turned = 0.0;
        for (i, p) in poses.iter().enumerate() {
            if !(p.x.is_finite()
                && p.y.is_finite()
                && p.theta.is_finite()
                && p.distance.is_finite())
            {
                return Err(SlamError::OdometryNotFinite { index: i });
            }
            if let Some(prev) = samples.last() {
                let prev: &TrackSample = prev;
                if p.stamp < prev.stamp {
                    return Err(SlamError::OdometryTimeBackwards { index: i });
                }
                turned += (p.theta - prev.theta).abs();
            }
            samples.push(TrackSample {
                stamp: p.stamp,
                x: p.x,
                y: p.y,
                theta: p.theta,
                distance: p.distance,
                turned,
            });
        }
        Ok(Self { samples })
    }

    /// All samples.
    pub fn samples(&self) -> &[TrackSample] {
        &self.samples
    }

    /// Whether `t` lies within the track's time span.
    pub fn covers(&self, t: Stamp) -> bool {
        match (self.samples.first(), self.samples.last()) {
            (Some(a), Some(b)) => a.stamp <= t && t <= b.stamp,
            _ => false,
        }
    }

    /// Interpolated sample at `t`; `None` outside the time span.
    pub fn at(&self, t: Stamp) -> Option<TrackSample> {
        if !self.covers(t) {
            return None;
        }
        let i = self.samples.partition_point(|s| s.stamp < t);
        let b = *self.samples.get(i)?;
        if b.stamp == t || i == 0 {
            return Some(b);
        }
        let a = self.samples[i - 1];
        let span = (b.stamp.0 - a.stamp.0) as f64;
        let u = if span > 0.0 {
            (t.0 - a.stamp.0) as f64 / span
        } else {
            1.0
        };
        let lerp = |p: f64, q: f64| p + u * (q - p);
        Some(TrackSample {
            stamp: t,
            x: lerp(a.x, b.x),
            y: lerp(a.y, b.y),
            theta: lerp(a.theta, b.theta),
            distance: lerp(a.distance, b.distance),
            turned: lerp(a.turned, b.turned),
        })
    }
}

/// Keyframes in time order: every stamp of `sighting_stamps` (sorted, unique, inside the track)
/// plus motion-triggered samples of the track.
pub(crate) fn select(
    track: &Track,
    sighting_stamps: &[Stamp],
    step_distance: f64,
    step_angle: f64,
) -> Vec<TrackSample> {
    let mut out: Vec<TrackSample> = Vec::new();
    let push = |s: TrackSample, out: &mut Vec<TrackSample>| {
        if out.last().is_none_or(|l| l.stamp < s.stamp) {
            out.push(s);
        }
    };
    let mut next = sighting_stamps.iter().peekable();
    for s in track.samples() {
        while let Some(&&t) = next.peek() {
            if t > s.stamp {
                break;
            }
            if let Some(k) = track.at(t) {
                push(k, &mut out);
            }
            next.next();
        }
        let due = match out.last() {
            None => true,
            Some(l) => {
                s.distance - l.distance >= step_distance || s.turned - l.turned >= step_angle
            }
        };
        if due {
            push(*s, &mut out);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(n: usize, step: f64) -> Vec<PlanarPose> {
        (0..n)
            .map(|i| PlanarPose {
                stamp: Stamp(i as u64 * 100_000_000),
                x: i as f64 * step,
                y: 0.0,
                theta: 0.0,
                distance: i as f64 * step,
            })
            .collect()
    }

    #[test]
    fn keyframes_at_sightings_and_every_metre() {
        let track = Track::new(&line(101, 0.1)).expect("track");
        let sightings = [Stamp(150_000_000), Stamp(5_000_000_000)];
        let k = select(&track, &sightings, 1.0, 0.1);
        assert!(k.iter().any(|s| s.stamp == Stamp(150_000_000)));
        assert!(
            (k.iter()
                .find(|s| s.stamp == Stamp(150_000_000))
                .map(|s| s.x)
                .unwrap_or(0.0)
                - 0.15)
                .abs()
                < 1e-12
        );
        assert!(k.windows(2).all(|w| w[0].stamp < w[1].stamp));
        assert!(k.len() >= 11 && k.len() <= 13, "{}", k.len());
    }

    #[test]
    fn bad_tracks_are_errors() {
        assert!(matches!(Track::new(&[]), Err(SlamError::EmptyOdometry)));
        let mut l = line(3, 1.0);
        l[2].stamp = Stamp(0);
        assert!(matches!(
            Track::new(&l),
            Err(SlamError::OdometryTimeBackwards { index: 2 })
        ));
        let mut l = line(3, 1.0);
        l[1].x = f64::NAN;
        assert!(matches!(
            Track::new(&l),
            Err(SlamError::OdometryNotFinite { index: 1 })
        ));
    }
}
