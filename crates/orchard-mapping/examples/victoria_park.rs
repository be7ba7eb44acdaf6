//! Victoria Park benchmark (ACFR; Guivant & Nebot 2001): dead reckoning with the dataset's
//! vehicle model versus the graph SLAM back end on the recorded tree detections, each
//! trajectory rigidly aligned to GPS (least squares, Umeyama 1991 without scale) and scored by
//! position error at the GPS fixes kept by `victoria_park::plausible_gps`.
//!
//! Usage: `victoria_park DATA_DIR [--json] [--tum OUT_DIR]`. All parameters are the named consts
//! below and in `orchard_mapping::victoria_park`; nothing is tuned per run. `--tum` also writes
//! `dead_reckoning.tum`, `graph_slam.tum` (the rear-axle centre, heading as a yaw quaternion) and
//! `gps.tum` (the kept fixes, identity orientation) for `evo_ape tum gps.tum graph_slam.tum
//! --align`.

use orchard_io::tum::{write_tum, TumPose};
use orchard_mapping::graph_slam::{self, OdometryNoise, SightingNoise, SlamConfig};
use orchard_mapping::odometry::PlanarPose;
use orchard_mapping::victoria_park::{self as vp, Gps};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Along-track variance rate (m²/m): 0.05 m per metre, 1σ (speed encoder on a car on grass).
const ALONG_VAR_PER_M: f64 = 0.05 * 0.05;
/// Lateral variance rate (m²/m): 0.05 m per metre, 1σ (tyre scrub, no lateral sensing).
const LATERAL_VAR_PER_M: f64 = 0.05 * 0.05;
/// Heading variance per metre (rad²/m): 0.01 rad per √m, from a ≈0.5° steering-encoder error
/// on a 2.83 m wheelbase (≈0.003 rad/m) plus linkage backlash.
const HEADING_VAR_PER_M: f64 = 0.01 * 0.01;
/// Heading variance per radian turned (rad²/rad): 5 % of the turn, 1σ.
const HEADING_VAR_PER_RAD: f64 = 0.05 * 0.05;
/// Trunk-centre range σ (m): surface range plus half an estimated diameter.
const RANGE_SIGMA_M: f64 = 0.25;
/// Bearing σ (rad): 1°, two beams of the 0.5° scanner across a trunk.
const BEARING_SIGMA_RAD: f64 = 0.0175;
/// GPS fixes farther than this (s) from any odometry sample are not scored.
const MAX_GPS_TIME_OFFSET_S: f64 = 0.5;

struct Errors {
    rmse: f64,
    mean: f64,
    max: f64,
    n: usize,
}

/// Pose interpolated at `t` (s); `None` outside the track or far from its samples.
fn position_at(track: &[PlanarPose], t: f64) -> Option<(f64, f64)> {
    let i = track.partition_point(|p| p.stamp.secs() < t);
    let b = track.get(i)?;
    let a = track.get(i.checked_sub(1)?)?;
    let (ta, tb) = (a.stamp.secs(), b.stamp.secs());
    if tb - ta > 2.0 * MAX_GPS_TIME_OFFSET_S && (t - ta).min(tb - t) > MAX_GPS_TIME_OFFSET_S {
        return None;
    }
    let u = if tb > ta { (t - ta) / (tb - ta) } else { 0.0 };
    Some((a.x + u * (b.x - a.x), a.y + u * (b.y - a.y)))
}

/// Rigid 2D alignment of `est` onto `gps` (least squares) and the residual statistics.
fn align_and_score(track: &[PlanarPose], gps: &[Gps]) -> Option<Errors> {
    let pairs: Vec<((f64, f64), (f64, f64))> = gps
        .iter()
        .filter_map(|g| position_at(track, g.time).map(|p| (p, (g.x, g.y))))
        .collect();
    let n = pairs.len();
    if n < 3 {
        return None;
    }
    let nf = n as f64;
    let (mut pe, mut pg) = ((0.0, 0.0), (0.0, 0.0));
    for (e, g) in &pairs {
        pe = (pe.0 + e.0 / nf, pe.1 + e.1 / nf);
        pg = (pg.0 + g.0 / nf, pg.1 + g.1 / nf);
    }
    let (mut dot, mut cross) = (0.0, 0.0);
    for (e, g) in &pairs {
        let (ex, ey, gx, gy) = (e.0 - pe.0, e.1 - pe.1, g.0 - pg.0, g.1 - pg.1);
        dot += ex * gx + ey * gy;
        cross += ex * gy - ey * gx;
    }
    let th = cross.atan2(dot);
    let (s, c) = th.sin_cos();
    let (mut se, mut sum, mut max) = (0.0, 0.0, 0.0f64);
    for (e, g) in &pairs {
        let (ex, ey) = (e.0 - pe.0, e.1 - pe.1);
        let (ax, ay) = (c * ex - s * ey + pg.0, s * ex + c * ey + pg.1);
        let d = ((ax - g.0).powi(2) + (ay - g.1).powi(2)).sqrt();
        se += d * d;
        sum += d;
        max = max.max(d);
    }
    Some(Errors {
        rmse: (se / nf).sqrt(),
        mean: sum / nf,
        max,
        n,
    })
}

fn config() -> SlamConfig {
    SlamConfig {
        odometry_noise: OdometryNoise {
            along_var_per_m: ALONG_VAR_PER_M,
            lateral_var_per_m: LATERAL_VAR_PER_M,
            heading_var_per_m: HEADING_VAR_PER_M,
            heading_var_per_rad: HEADING_VAR_PER_RAD,
            ..OdometryNoise::default()
        },
        sighting_noise: SightingNoise {
            range_sigma: RANGE_SIGMA_M,
            bearing_sigma: BEARING_SIGMA_RAD,
        },
        ..SlamConfig::default()
    }
}

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: victoria_park DATA_DIR [--json] [--tum OUT_DIR]";
    let (mut dir, mut json, mut tum) = (None, false, None);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--json" => json = true,
            "--tum" => match it.next() {
                Some(d) => tum = Some(PathBuf::from(d)),
                None => {
                    eprintln!("victoria_park: --tum needs an output folder\n{usage}");
                    return std::process::ExitCode::from(2);
                }
            },
            _ if a.starts_with("--") || dir.is_some() => {
                eprintln!("victoria_park: unexpected argument `{a}`\n{usage}");
                return std::process::ExitCode::from(2);
            }
            _ => dir = Some(PathBuf::from(a)),
        }
    }
    let Some(dir) = dir else {
        eprintln!("{usage}");
        return std::process::ExitCode::from(2);
    };
    match run(&dir, json, tum.as_deref()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("victoria_park: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// A planar track as TUM rows (z = 0, the heading as a rotation about z).
fn tum_rows(track: &[PlanarPose]) -> Vec<TumPose> {
    track
        .iter()
        .map(|p| {
            let (s, c) = (0.5 * p.theta).sin_cos();
            TumPose {
                t: p.stamp.secs(),
                xyz: [p.x, p.y, 0.0],
                q: [0.0, 0.0, s, c],
            }
        })
        .collect()
}

/// Writes the three trajectories into `out` (created if missing).
fn write_trajectories(
    out: &Path,
    dead_reckoning: &[PlanarPose],
    slam: &[PlanarPose],
    gps: &[Gps],
) -> Result<(), Box<dyn std::error::Error>> {
    std::fs::create_dir_all(out).map_err(|e| format!("creating {}: {e}", out.display()))?;
    write_tum(&out.join("dead_reckoning.tum"), &tum_rows(dead_reckoning))?;
    write_tum(&out.join("graph_slam.tum"), &tum_rows(slam))?;
    let fixes: Vec<TumPose> = gps
        .iter()
        .map(|g| TumPose {
            t: g.time,
            xyz: [g.x, g.y, 0.0],
            q: [0.0, 0.0, 0.0, 1.0],
        })
        .collect();
    write_tum(&out.join("gps.tum"), &fixes)?;
    Ok(())
}

fn run(dir: &Path, json: bool, tum: Option<&Path>) -> Result<(), Box<dyn std::error::Error>> {
    let t0 = Instant::now();
    let rec = vp::read_recording(dir)?;
    let (odometry, skipped) = vp::dead_reckoning(&rec.encoders);
    let dr_seconds = t0.elapsed().as_secs_f64();
    let sightings = vp::sightings(&rec.trees);
    let out = graph_slam::run(&odometry, &sightings, &config())?;
    let slam_track = out.corrected_track(&odometry);
    let gps = vp::plausible_gps(&rec.gps);
    let dr =
        align_and_score(&odometry, &gps).ok_or("too few GPS fixes inside the odometry span")?;
    let slam =
        align_and_score(&slam_track, &gps).ok_or("too few GPS fixes inside the odometry span")?;
    if let Some(folder) = tum {
        write_trajectories(folder, &odometry, &slam_track, &gps)?;
    }
    let r = &out.report;
    if json {
        let e = |x: &Errors| serde_json::json!({"rmse_m": x.rmse, "mean_m": x.mean, "max_m": x.max, "gps_fixes": x.n});
        let v = serde_json::json!({
            "encoder_readings": rec.encoders.len(), "encoder_readings_skipped": skipped,
            "tree_detections": rec.trees.len(), "gps_fixes": rec.gps.len(), "gps_fixes_kept": gps.len(),
            "dead_reckoning": e(&dr), "graph_slam": e(&slam),
            "keyframes": r.keyframes, "landmarks": r.landmarks, "sightings_used": r.sightings_used,
            "sightings_rejected": r.sightings_rejected, "sightings_outside_span": r.sightings_outside_span,
            "landmarks_dropped": r.landmarks_dropped, "landmarks_merged": r.landmarks_merged,
            "optimizations": r.optimizations, "iterations": r.iterations, "final_chi2": r.final_chi2,
            "dead_reckoning_seconds": dr_seconds, "slam_seconds": r.seconds,
        });
        println!("{v}");
    } else {
        println!("Victoria Park: {} encoder readings ({skipped} skipped), {} tree detections, {}/{} GPS fixes kept",
            rec.encoders.len(), rec.trees.len(), gps.len(), rec.gps.len());
        println!(
            "{:<16} {:>9} {:>9} {:>9} {:>7}",
            "method", "RMSE m", "mean m", "max m", "fixes"
        );
        for (name, x) in [("dead reckoning", &dr), ("graph SLAM", &slam)] {
            println!(
                "{name:<16} {:>9.2} {:>9.2} {:>9.2} {:>7}",
                x.rmse, x.mean, x.max, x.n
            );
        }
        println!(
            "graph SLAM: {} keyframes, {} landmarks ({} dropped, {} merged), {} sightings used, {} rejected, {} outside the odometry span; {} optimisations, {} iterations, chi2 {:.0}; {:.2} s (dead reckoning {:.3} s)",
            r.keyframes, r.landmarks, r.landmarks_dropped, r.landmarks_merged, r.sightings_used, r.sightings_rejected,
            r.sightings_outside_span, r.optimizations, r.iterations, r.final_chi2, r.seconds, dr_seconds
        );
    }
    Ok(())
}
