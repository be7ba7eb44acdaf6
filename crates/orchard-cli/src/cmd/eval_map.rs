//! `orchard eval map`: compare a block map with the true landmarks stored in a simulated bag.
//!
//! Both sides are compared in their block frame, defined identically: origin at the start-corner
//! landmark (of the two outermost row-end posts of the start headland, the one nearer the
//! vehicle's start pose), x axis
//! along the mean direction of the rows (start post → end post). The map file gives its
//! landmarks in that frame; the truth is put into it here from `truth.json` and the first
//! ground-truth pose. Truth is read only here, never by the mapper.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use nalgebra::{Isometry2, Point2, Vector2};
use orchard_eval::map::{evaluate, MapErrors, DEFAULT_GATE_M};
use orchard_io::map::BlockMap;
use orchard_io::ros::Odometry;
use orchard_io::BagReader;

/// Arguments of `orchard eval map`.
#[derive(clap::Args)]
pub struct Args {
    /// Map file written by `orchard map`.
    #[arg(long)]
    map: PathBuf,
    /// Bag with the `truth.json` attachment (a simulated drive).
    #[arg(long)]
    truth: PathBuf,
    /// Association gate (m).
    #[arg(long, default_value_t = DEFAULT_GATE_M)]
    gate: f64,
    /// Ground-truth odometry topic (for the start pose).
    #[arg(long, default_value = "/ground_truth/odom")]
    truth_topic: String,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Write the paper's Figure 4 (odometry drift, raw landmark per pass: the bag is mapped
    /// again for its raw odometry) and Figure 8 (map over truth) as PNG into this folder.
    #[arg(long)]
    plots: Option<PathBuf>,
}

#[derive(serde::Deserialize)]
struct Truth {
    landmarks: Vec<TruthLandmark>,
    #[serde(default)]
    trees: Vec<TruthTree>,
}

#[derive(serde::Deserialize)]
struct TruthTree {
    world: [f64; 2],
}

#[derive(serde::Deserialize)]
struct TruthLandmark {
    id: usize,
    kind: TruthKind,
    world: [f64; 2],
}

#[derive(serde::Deserialize)]
struct TruthKind {
    #[serde(rename = "type")]
    kind: String,
    row: usize,
    end: String,
}

/// The truth's block frame → world transform, as documented in the module header.
fn truth_block_frame(t: &[TruthLandmark], start: Vector2<f64>) -> anyhow::Result<Isometry2<f64>> {
    let pos = |l: &TruthLandmark| Vector2::new(l.world[0], l.world[1]);
    let row_end = |row: usize, end: &str| {
        t.iter()
            .find(|l| l.kind.kind == "row_end" && l.kind.row == row && l.kind.end == end)
    };
    let mut dir = Vector2::zeros();
    for l in t
        .iter()
        .filter(|l| l.kind.kind == "row_end" && l.kind.end == "start")
    {
        if let Some(e) = row_end(l.kind.row, "end") {
            dir += (pos(e) - pos(l)).normalize();
        }
    }
    if dir.norm() < 1e-9 {
        bail!("truth has no complete row (start and end posts)");
    }
    // The start corner: of the two outermost start-side row-end posts (across the rows), the
    // one nearer the start pose.
    let across = Vector2::new(-dir.y, dir.x);
    let starts: Vec<Vector2<f64>> = t
        .iter()
        .filter(|l| l.kind.kind == "row_end" && l.kind.end == "start")
        .map(pos)
        .collect();
    let lo = starts
        .iter()
        .copied()
        .min_by(|a, b| across.dot(a).total_cmp(&across.dot(b)))
        .context("truth has no start-side row-end post")?;
    let hi = starts
        .iter()
        .copied()
        .max_by(|a, b| across.dot(a).total_cmp(&across.dot(b)))
        .context("truth has no start-side row-end post")?;
    let origin = if (hi - start).norm() < (lo - start).norm() {
        hi
    } else {
        lo
    };
    Ok(Isometry2::new(origin, dir.y.atan2(dir.x)))
}

fn print_errors(label: &str, e: &MapErrors) {
    println!("{label:<12} matched {:>3}  missed {:>3}  spurious {:>3}  mean {:.3} m  median {:.3} m  max {:.3} m  rmse {:.3} m", e.matched, e.missed, e.spurious, e.mean_m, e.median_m, e.max_m, e.rmse_m);
}

/// A map compared with a simulated bag's truth.
pub struct Outcome {
    /// Block-frame and aligned errors.
    pub ev: orchard_eval::map::MapEvaluation,
    /// Figures written.
    pub figures: Vec<PathBuf>,
    /// True landmark ids, in the order `ev` indexes them.
    pub truth_ids: Vec<usize>,
    /// True landmark positions in the block frame (m), in the same order.
    pub truth_positions: Vec<Vector2<f64>>,
    /// The mapped trunks against the true trees, when the map has trunks.
    pub trunks: Option<orchard_eval::trunks::TrunkErrors>,
}

/// Compares `map` with the truth stored in the bag at `truth_bag`; writes the paper's Figures 4
/// and 8 into `plots` when given.
pub fn evaluate_against_bag(
    map: &BlockMap,
    truth_bag: &Path,
    gate: f64,
    truth_topic: &str,
    plots: Option<&Path>,
) -> anyhow::Result<Outcome> {
    if !(gate.is_finite() && gate > 0.0) {
        bail!("--gate expects a positive distance in metres, got {gate}");
    }
    let bag = BagReader::open(truth_bag)?;
    let raw = bag.attachment("truth.json")?.with_context(|| {
        format!(
            "{}: no truth.json attachment (not a simulated bag?)",
            truth_bag.display()
        )
    })?;
    let truth: Truth = serde_json::from_slice(&raw)
        .with_context(|| format!("{}: truth.json attachment", truth_bag.display()))?;
    let first = bag.messages::<Odometry>(truth_topic)?;
    let start = first
        .first()
        .map(|(_, m)| Vector2::new(m.pose.pose.position.x, m.pose.pose.position.y))
        .with_context(|| format!("{}: {} is empty", truth_bag.display(), truth_topic))?;
    let frame = truth_block_frame(&truth.landmarks, start)?.inverse();
    let truth_pts: Vec<Vector2<f64>> = truth
        .landmarks
        .iter()
        .map(|l| (frame * Point2::new(l.world[0], l.world[1])).coords)
        .collect();
    let map_pts: Vec<Vector2<f64>> = map
        .landmarks
        .iter()
        .map(|l| Vector2::new(l.position_m[0], l.position_m[1]))
        .collect();
    let ev = evaluate(&map_pts, &truth_pts, gate);
    // Scored only when both sides have trees: a truth without them would count every mapped
    // trunk as unmatched.
    let trunks = (!map.trunks.is_empty() && !truth.trees.is_empty()).then(|| {
        let mapped: Vec<Vector2<f64>> = map
            .trunks
            .iter()
            .map(|t| Vector2::new(t.position_m[0], t.position_m[1]))
            .collect();
        let trees: Vec<Vector2<f64>> = truth
            .trees
            .iter()
            .map(|t| (frame * Point2::new(t.world[0], t.world[1])).coords)
            .collect();
        orchard_eval::trunks::compare_trunks(
            &mapped,
            &trees,
            orchard_eval::trunks::DEFAULT_TRUNK_GATE_M,
        )
    });
    let mut figures = Vec::new();
    if let Some(dir) = plots {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let corners = map
            .provenance
            .parameters
            .get("corner_landmarks")
            .and_then(|v| v.as_bool())
            .unwrap_or(false);
        let opts = orchard_mapping::MapOptions {
            corner_landmarks: corners,
            ..Default::default()
        };
        let out = orchard_mapping::map_bag(truth_bag, &opts)
            .with_context(|| format!("mapping {} again for Figure 4", truth_bag.display()))?;
        let odo: Vec<(f64, f64)> = out.odometry.iter().map(|p| (p.x, p.y)).collect();
        let passes: Vec<(f64, f64)> = out.raw_passes.iter().map(|p| (p.x, p.y)).collect();
        let f4 = dir.join("figure4_odometry_drift.png");
        crate::cmd::map_plots::figure4(&f4, &odo, &passes)?;
        let pt = |v: &Vector2<f64>| (v.x, v.y);
        let rows: Vec<((f64, f64), (f64, f64))> = map
            .rows
            .iter()
            .filter_map(|r| {
                Some((
                    pt(map_pts.get(r.start_landmark)?),
                    pt(map_pts.get(r.end_landmark)?),
                ))
            })
            .collect();
        let f8 = dir.join("figure8_map_over_truth.png");
        let title = format!(
            "Map over truth, block frame: mean {:.2} m, max {:.2} m ({} of {} matched)",
            ev.block.mean_m,
            ev.block.max_m,
            ev.block.matched,
            truth_pts.len()
        );
        crate::cmd::map_plots::figure8(
            &f8,
            &title,
            &map_pts.iter().map(pt).collect::<Vec<_>>(),
            &truth_pts.iter().map(pt).collect::<Vec<_>>(),
            &rows,
        )?;
        figures = vec![f4, f8];
    }
    Ok(Outcome {
        ev,
        figures,
        truth_ids: truth.landmarks.iter().map(|l| l.id).collect(),
        truth_positions: truth_pts,
        trunks,
    })
}

/// The matched pairs of the block-frame evaluation, one object each: the map's and the truth's
/// ids and positions (block frame, m), the error, and its parts along the rows (block x) and
/// across them (block y), with the map landmark's role, side and row.
fn per_landmark(
    map: &BlockMap,
    ev: &orchard_eval::map::MapEvaluation,
    truth_ids: &[usize],
    truth_pts: &[Vector2<f64>],
) -> serde_json::Value {
    ev.block
        .pairs
        .iter()
        .map(|&(i, j, d)| {
            let l = &map.landmarks[i];
            let t = truth_pts[j];
            serde_json::json!({
                "map_id": l.id,
                "truth_id": truth_ids[j],
                "error_m": d,
                "error_along_m": l.position_m[0] - t.x,
                "error_across_m": l.position_m[1] - t.y,
                "map_m": l.position_m,
                "truth_m": [t.x, t.y],
                "role": l.role,
                "side": l.side,
                "row": l.row,
            })
        })
        .collect()
}

/// Runs `orchard eval map`.
pub fn run(a: Args) -> anyhow::Result<()> {
    let map = BlockMap::read(&a.map)?;
    let Outcome {
        ev,
        figures,
        truth_ids,
        truth_positions,
        trunks,
    } = evaluate_against_bag(&map, &a.truth, a.gate, &a.truth_topic, a.plots.as_deref())?;
    if a.json {
        let mut v = serde_json::to_value(&ev)?;
        v["map"] = serde_json::json!(a.map);
        v["method"] = serde_json::json!(map.provenance.method);
        v["figures"] = serde_json::json!(figures);
        if let Some(t) = &trunks {
            v["trunks"] = serde_json::to_value(t)?;
        }
        v["per_landmark"] = per_landmark(&map, &ev, &truth_ids, &truth_positions);
        println!("{v}");
    } else {
        println!(
            "map          {} (method {})",
            a.map.display(),
            map.provenance.method
        );
        println!(
            "truth        {} ({} landmarks)",
            a.truth.display(),
            truth_ids.len()
        );
        print_errors("block frame", &ev.block);
        print_errors("aligned", &ev.aligned);
        if let Some(t) = &trunks {
            println!("trunks       {} mapped, {} matched, {} unmatched  mean {:.3} m  p95 {:.3} m  along mean {:.3} m  along p95 {:.3} m  across mean {:.3} m", t.mapped, t.matched, t.unmatched, t.mean_m, t.p95_m, t.along_mean_m, t.along_p95_m, t.across_mean_m);
        }
        for f in &figures {
            println!("figure       {}", f.display());
        }
        println!(
            "alignment    rotation {:.3}°, translation ({:.3}, {:.3}) m",
            ev.alignment[0].to_degrees(),
            ev.alignment[1],
            ev.alignment[2]
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_landmark_splits_each_error_along_and_across_the_rows() {
        let map = BlockMap::straight_rows(&[0.0, 5.0], 0.0, 100.0, 0.05);
        let map_pts: Vec<Vector2<f64>> = map
            .landmarks
            .iter()
            .map(|l| Vector2::new(l.position_m[0], l.position_m[1]))
            .collect();
        // The truth 0.3 m further along the rows and 0.1 m less across, listed in another order.
        let mut truth: Vec<Vector2<f64>> = map_pts
            .iter()
            .map(|p| p + Vector2::new(0.3, -0.1))
            .collect();
        truth.reverse();
        let ids: Vec<usize> = (100..100 + truth.len()).collect();
        let ev = evaluate(&map_pts, &truth, DEFAULT_GATE_M);
        let v = per_landmark(&map, &ev, &ids, &truth);
        let rows = v.as_array().unwrap();
        assert_eq!(rows.len(), 4);
        for r in rows {
            let id = r["map_id"].as_u64().unwrap() as usize;
            assert_eq!(r["truth_id"].as_u64().unwrap() as usize, 103 - id);
            assert!(
                (r["error_along_m"].as_f64().unwrap() + 0.3).abs() < 1e-9,
                "{r}"
            );
            assert!(
                (r["error_across_m"].as_f64().unwrap() - 0.1).abs() < 1e-9,
                "{r}"
            );
            assert!((r["error_m"].as_f64().unwrap() - 0.1f64.hypot(0.3)).abs() < 1e-9);
            assert_eq!(r["row"].as_u64().unwrap() as usize, id / 2);
            assert_eq!(r["role"], "row_end");
            assert_eq!(
                r["side"],
                if id.is_multiple_of(2) { "start" } else { "end" }
            );
        }
    }
}
