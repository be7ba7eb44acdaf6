//! Importer for the Victoria Park recording (Australian Centre for Field Robotics, Sydney; J.
//! Guivant & E. Nebot, "Optimization of the simultaneous localization and map-building
//! algorithm for real-time implementation", IEEE T-RA 2001): a utility car driven through a
//! park with trees, with speed and steering encoders, a SICK laser whose tree detections
//! (range, bearing, diameter) are given per scan, and a GPS with dropouts and jumps.
//!
//! **Vehicle model** (Guivant & Nebot's model of this car; the data folder's `info.txt` gives
//! only the geometry L, H, a, b): an Ackermann
//! bicycle model about the centre of the rear axle with wheelbase `L`. The speed encoder is on
//! the rear left wheel, at `H` to the left of the axle centre, so on a turn of curvature
//! `tan α / L` it runs slower than the axle centre by the factor `1 − H·tan α / L`:
//!
//! v_c = v_e / (1 − H·tan α / L),  ẋ = v_c·cos φ,  ẏ = v_c·sin φ,  φ̇ = v_c·tan α / L
//!
//! integrated here with the readings held over each sample period and the midpoint heading.
//! The laser sits `a` ahead of the front axle and `b` to the left of the centre line, i.e. at
//! `(L + a, b)` in the body frame (our reading of `a`, whose drawing is not in the data folder;
//! the benchmark notes compare the other reading). Guivant & Nebot's laser-position form of the
//! model (ẋ, ẏ of the laser with `a·sin φ + b·cos φ` terms) is this same rigid offset.
//!
//! **Detections.** The bearing runs 0..π across the laser's fan with π/2 straight ahead, so the
//! bearing from the laser's forward axis is `β − π/2`; the range is to the trunk's surface, so
//! the trunk centre is at `range + diameter/2`.
//!
//! **GPS** is in metres (east, north) in its own frame. Fixes are gated by
//! [`plausible_gps`]: a fix implying a speed above [`MAX_PLAUSIBLE_SPEED_MPS`] from the last
//! kept fix (plus [`GPS_NOISE_ALLOWANCE_M`]) is a jump and is ignored.

use crate::graph_slam::Sighting;
use crate::odometry::PlanarPose;
use orchard_core::Stamp;
use std::path::Path;

/// Wheelbase L (m).
pub const WHEELBASE_M: f64 = 2.83;
/// Lateral offset H of the encoder wheel (rear left) from the centre line (m).
pub const ENCODER_OFFSET_M: f64 = 0.76;
/// Laser ahead of the front axle, a (m).
pub const LASER_AHEAD_OF_FRONT_AXLE_M: f64 = 0.95;
/// Laser left of the centre line, b (m).
pub const LASER_LEFT_M: f64 = 0.5;
/// Fastest plausible vehicle speed (m/s): the encoder's maximum in the recording is ≈6.6 m/s.
pub const MAX_PLAUSIBLE_SPEED_MPS: f64 = 8.0;
/// GPS noise allowance added to the speed gate (m).
pub const GPS_NOISE_ALLOWANCE_M: f64 = 2.0;
/// Steering angles beyond this (rad) are treated as non-physical: the speed correction
/// `1 − H·tan α / L` would vanish.
pub const MAX_STEERING_RAD: f64 = 1.2;

/// Why a file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum VictoriaParkError {
    /// The file could not be opened or read.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// A line could not be parsed.
    #[error("{path}:{line}: {msg}")]
    Parse {
        /// File.
        path: String,
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        msg: String,
    },
}

/// One encoder reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Encoder {
    /// Time (s).
    pub time: f64,
    /// Speed of the rear left wheel (m/s).
    pub speed: f64,
    /// Steering angle (rad).
    pub steering: f64,
}

/// One tree detection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tree {
    /// Laser scan index.
    pub scan: usize,
    /// Time (s).
    pub time: f64,
    /// Range to the trunk surface (m).
    pub range: f64,
    /// Bearing across the fan, 0..π with π/2 ahead (rad).
    pub bearing: f64,
    /// Trunk diameter (m).
    pub diameter: f64,
}

/// One GPS fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gps {
    /// Time (s).
    pub time: f64,
    /// East (m).
    pub x: f64,
    /// North (m).
    pub y: f64,
}

/// The three streams of the recording.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// Encoder readings.
    pub encoders: Vec<Encoder>,
    /// Tree detections.
    pub trees: Vec<Tree>,
    /// GPS fixes.
    pub gps: Vec<Gps>,
}

/// Reads a CSV with a header line into rows of `n` numbers.
fn read_rows(path: &Path, n: usize) -> Result<Vec<(usize, Vec<f64>)>, VictoriaParkError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| VictoriaParkError::Io {
        path: name.clone(),
        source,
    })?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let parse_err = |msg: String| VictoriaParkError::Parse {
            path: name.clone(),
            line: i + 1,
            msg,
        };
        let vals: Vec<f64> = line
            .split(',')
            .map(|f| {
                f.trim()
                    .parse::<f64>()
                    .map_err(|e| parse_err(format!("{f:?}: {e}")))
            })
            .collect::<Result<_, _>>()?;
        if vals.len() != n {
            return Err(parse_err(format!(
                "expected {n} fields, found {}",
                vals.len()
            )));
        }
        rows.push((i + 1, vals));
    }
    Ok(rows)
}

/// Reads `odometry_speed_steering.csv`, `tree_detections.csv` and `gps.csv` from `dir`.
pub fn read_recording(dir: &Path) -> Result<Recording, VictoriaParkError> {
    let encoders = read_rows(&dir.join("odometry_speed_steering.csv"), 3)?
        .into_iter()
        .map(|(_, v)| Encoder {
            time: v[0],
            speed: v[1],
            steering: v[2],
        })
        .collect();
    let tree_path = dir.join("tree_detections.csv");
    let trees = read_rows(&tree_path, 5)?
        .into_iter()
        .map(|(line, v)| {
            if v[0] < 0.0 || v[0].fract() != 0.0 {
                return Err(VictoriaParkError::Parse {
                    path: tree_path.display().to_string(),
                    line,
                    msg: format!("scan index {} is not a non-negative integer", v[0]),
                });
            }
            Ok(Tree {
                scan: v[0] as usize,
                time: v[1],
                range: v[2],
                bearing: v[3],
                diameter: v[4],
            })
        })
        .collect::<Result<_, _>>()?;
    let gps = read_rows(&dir.join("gps.csv"), 3)?
        .into_iter()
        .map(|(_, v)| Gps {
            time: v[0],
            x: v[1],
            y: v[2],
        })
        .collect();
    Ok(Recording {
        encoders,
        trees,
        gps,
    })
}

/// Dead reckoning with the dataset's vehicle model (see the module documentation), starting at
/// the origin heading along x; the body frame is the rear-axle centre. Readings with a
/// non-finite value, a non-increasing time or a steering beyond [`MAX_STEERING_RAD`] are
/// skipped (counted in the second return value).
pub fn dead_reckoning(encoders: &[Encoder]) -> (Vec<PlanarPose>, usize) {
    let mut out = Vec::with_capacity(encoders.len());
    let mut skipped = 0;
    let (mut x, mut y, mut th, mut dist) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut prev: Option<Encoder> = None;
    for e in encoders {
        let ok = e.time.is_finite()
            && e.speed.is_finite()
            && e.steering.is_finite()
            && e.steering.abs() <= MAX_STEERING_RAD;
        if !ok || prev.is_some_and(|p| e.time <= p.time) || e.time < 0.0 {
            skipped += 1;
            continue;
        }
        if let Some(p) = prev {
            let dt = e.time - p.time;
            let tan_a = p.steering.tan();
            let vc = p.speed / (1.0 - ENCODER_OFFSET_M * tan_a / WHEELBASE_M);
            let dth = vc * tan_a / WHEELBASE_M * dt;
            let mid = th + 0.5 * dth;
            x += vc * dt * mid.cos();
            y += vc * dt * mid.sin();
            th += dth;
            dist += (vc * dt).abs();
        }
        out.push(PlanarPose {
            stamp: Stamp::from_secs(e.time),
            x,
            y,
            theta: th,
            distance: dist,
        });
        prev = Some(*e);
    }
    (out, skipped)
}

/// Sightings of tree centres from the laser at `(L + a, b)` in the body frame.
pub fn sightings(trees: &[Tree]) -> Vec<Sighting> {
    trees
        .iter()
        .map(|t| Sighting {
            stamp: Stamp::from_secs(t.time),
            range: t.range + 0.5 * t.diameter,
            bearing: t.bearing - std::f64::consts::FRAC_PI_2,
            sensor_x: WHEELBASE_M + LASER_AHEAD_OF_FRONT_AXLE_M,
            sensor_y: LASER_LEFT_M,
            landmark: None,
        })
        .collect()
}

/// GPS fixes kept by the jump rule: finite, time increasing, and within
/// `MAX_PLAUSIBLE_SPEED_MPS·Δt + GPS_NOISE_ALLOWANCE_M` of the last kept fix.
pub fn plausible_gps(gps: &[Gps]) -> Vec<Gps> {
    let mut out: Vec<Gps> = Vec::with_capacity(gps.len());
    for g in gps {
        if !(g.time.is_finite() && g.x.is_finite() && g.y.is_finite()) {
            continue;
        }
        match out.last() {
            Some(l) if g.time <= l.time => continue,
            Some(l) => {
                let d = ((g.x - l.x).powi(2) + (g.y - l.y).powi(2)).sqrt();
                if d <= MAX_PLAUSIBLE_SPEED_MPS * (g.time - l.time) + GPS_NOISE_ALLOWANCE_M {
                    out.push(*g);
                }
            }
            None => out.push(*g),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_and_turning_dead_reckoning() {
        let enc: Vec<Encoder> = (0..11)
            .map(|i| Encoder {
                time: i as f64 * 0.1,
                speed: 2.0,
                steering: 0.0,
            })
            .collect();
        let (p, skipped) = dead_reckoning(&enc);
        assert_eq!(skipped, 0);
        let last = p.last().expect("poses");
        assert!((last.x - 2.0).abs() < 1e-9 && last.y.abs() < 1e-12);
        // A left turn: the left (inner) wheel is slower than the axle centre.
        let enc: Vec<Encoder> = (0..2)
            .map(|i| Encoder {
                time: i as f64,
                speed: 1.0,
                steering: 0.2,
            })
            .collect();
        let (p, _) = dead_reckoning(&enc);
        assert!(p[1].distance > 1.0);
    }

    #[test]
    fn gps_jumps_are_ignored_and_parse_errors_name_the_line() {
        let g = [
            Gps {
                time: 0.0,
                x: 0.0,
                y: 0.0,
            },
            Gps {
                time: 1.0,
                x: 50.0,
                y: 0.0,
            },
            Gps {
                time: 2.0,
                x: 6.0,
                y: 0.0,
            },
        ];
        let kept = plausible_gps(&g);
        assert_eq!(kept.len(), 2);
        let dir = tempfile::tempdir().expect("tempdir");
        std::fs::write(
            dir.path().join("odometry_speed_steering.csv"),
            "t,v,s\n0,1,0\n0.1,x,0\n",
        )
        .expect("write");
        let err = read_recording(dir.path()).expect_err("bad line");
        assert!(
            err.to_string().contains("odometry_speed_steering.csv:3"),
            "{err}"
        );
    }
}
