//! How straight and regular are real rows? The graph method's block priors (each row's posts
//! and trunks on a straight line, `ROW_LINE_SIGMA_M`; each side's row ends on another,
//! `HEADLAND_LINE_SIGMA_M`, with ragged ends left off it beyond `HEADLAND_LINE_GATE_M`) measured
//! against RTK surveys of two real vineyards (jondave/vineyard_detection): Riseholme (10 rows,
//! both anchor posts of each row, 4 trellis poles and 12 vines per row) and JoJo (92 rows, the
//! two end poles of each).
//!
//! Usage: `surveyed_rows DATA_DIR` (the `vineyard-survey` folder). Latitude and longitude are
//! projected to local east/north metres about the block's mean (equirectangular, WGS84
//! equatorial radius; under a millimetre of error over a few hundred metres).

use nalgebra::Vector2;
use orchard_mapping::graph_method::{fit_line, on_one_line, HEADLAND_LINE_GATE_M};
use std::collections::BTreeMap;
use std::path::Path;

type Vec2 = Vector2<f64>;

const EARTH_RADIUS_M: f64 = 6_378_137.0;
/// Rows per window for the end-line figures: a block the size of the built-in worlds'.
const WINDOW_ROWS: usize = 8;

/// Lat/lon pairs (degrees) → local east/north metres about their mean.
fn project(latlon: &[(f64, f64)]) -> Vec<Vec2> {
    let n = latlon.len().max(1) as f64;
    let lat0 = latlon.iter().map(|p| p.0).sum::<f64>() / n;
    let lon0 = latlon.iter().map(|p| p.1).sum::<f64>() / n;
    let k = EARTH_RADIUS_M * std::f64::consts::PI / 180.0;
    latlon
        .iter()
        .map(|&(lat, lon)| Vec2::new((lon - lon0) * k * lat0.to_radians().cos(), (lat - lat0) * k))
        .collect()
}

/// Reads a CSV file into rows of fields (header dropped, a byte-order mark ignored).
fn csv(path: &Path) -> Result<Vec<Vec<String>>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(text
        .trim_start_matches('\u{feff}')
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(|f| f.trim().to_string()).collect())
        .collect())
}

fn number(field: Option<&String>, path: &Path, line: usize) -> Result<f64, String> {
    field
        .and_then(|f| f.parse().ok())
        .ok_or_else(|| format!("{}: line {}: expected a number", path.display(), line + 2))
}

/// Distance of `p` from the line through `a` and `b`.
fn off_line(p: Vec2, a: Vec2, b: Vec2) -> f64 {
    let u = (b - a).normalize();
    (u.x * (p - a).y - u.y * (p - a).x).abs()
}

struct Stats {
    sd: f64,
    max: f64,
}

fn stats(v: &[f64]) -> Stats {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    Stats {
        sd: (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt(),
        max: v.iter().fold(0.0f64, |m, x| m.max(x.abs())),
    }
}

/// Total-least-squares residuals of `points` from one straight line.
fn line_residuals(points: &[Vec2]) -> Vec<f64> {
    let (c, normal) = fit_line(points.iter().copied());
    points.iter().map(|p| normal.dot(&(p - c))).collect()
}

/// Prints the figures of one block, given each row's two end points (in order across the
/// block) and the points surveyed along each row between them.
fn report(name: &str, ends: &[(Vec2, Vec2)], inner: &[Vec<Vec2>]) -> Result<(), String> {
    if ends.len() < 3 {
        return Err(format!(
            "{name}: {} rows, at least 3 are needed",
            ends.len()
        ));
    }
    // Orient every row like the first.
    let ends: Vec<(Vec2, Vec2)> = ends
        .iter()
        .map(|&(a, b)| {
            if (b - a).dot(&(ends[0].1 - ends[0].0)) < 0.0 {
                (b, a)
            } else {
                (a, b)
            }
        })
        .collect();
    let lengths: Vec<f64> = ends.iter().map(|(a, b)| (b - a).norm()).collect();
    let mean_dir = ends
        .iter()
        .fold(Vec2::zeros(), |s, (a, b)| s + (b - a).normalize())
        .normalize();
    let dir_dev: Vec<f64> = ends
        .iter()
        .map(|(a, b)| {
            let u = (b - a).normalize();
            (mean_dir.x * u.y - mean_dir.y * u.x).asin().to_degrees()
        })
        .collect();
    let across = Vec2::new(-mean_dir.y, mean_dir.x);
    let spacing: Vec<f64> = ends
        .windows(2)
        .map(|w| across.dot(&(w[1].0 - w[0].0)).abs())
        .collect();
    let mut sorted = spacing.clone();
    sorted.sort_by(f64::total_cmp);
    println!("{name}: {} rows", ends.len());
    println!(
        "  row length {:.1}-{:.1} m; spacing median {:.2} m ({:.2}-{:.2}); row direction within {:.2} deg of the mean (sd {:.2})",
        lengths.iter().copied().fold(f64::INFINITY, f64::min),
        lengths.iter().copied().fold(0.0, f64::max),
        sorted[sorted.len() / 2],
        sorted[0],
        sorted[sorted.len() - 1],
        stats(&dir_dev).max,
        stats(&dir_dev).sd,
    );
    let straight: Vec<f64> = ends
        .iter()
        .zip(inner)
        .flat_map(|(&(a, b), pts)| pts.iter().map(move |&p| off_line(p, a, b)))
        .collect();
    if !straight.is_empty() {
        let s = stats(&straight);
        println!(
            "  {} points along the rows: off the line through their row's end posts by {:.3} m rms, at most {:.3} m",
            straight.len(),
            (straight.iter().map(|x| x * x).sum::<f64>() / straight.len() as f64).sqrt(),
            s.max
        );
        let own: Vec<f64> = inner
            .iter()
            .filter(|pts| pts.len() >= 3)
            .flat_map(|pts| line_residuals(pts))
            .collect();
        let s = stats(&own);
        println!(
            "  the same points about their own row's straight line: {:.3} m sd, at most {:.3} m",
            s.sd, s.max
        );
    }
    for (side, pick) in [("first", 0usize), ("second", 1)] {
        let pts: Vec<Vec2> = ends
            .iter()
            .map(|e| if pick == 0 { e.0 } else { e.1 })
            .collect();
        let whole = stats(&line_residuals(&pts));
        let mut windows = Vec::new();
        let mut ragged = 0;
        let mut windows_seen = 0;
        for w in pts.chunks(WINDOW_ROWS).filter(|w| w.len() == WINDOW_ROWS) {
            windows.extend(line_residuals(w));
            ragged += on_one_line(w, HEADLAND_LINE_GATE_M).1.len();
            windows_seen += 1;
        }
        print!(
            "  {side} ends: off one line by {:.3} m sd, at most {:.3} m",
            whole.sd, whole.max
        );
        if windows_seen > 0 {
            let s = stats(&windows);
            print!(
                "; in {windows_seen} blocks of {WINDOW_ROWS} rows {:.3} m sd, at most {:.3} m, {ragged} of {} ends left off as ragged (> {HEADLAND_LINE_GATE_M} m)",
                s.sd,
                s.max,
                windows_seen * WINDOW_ROWS
            );
        }
        println!();
    }
    Ok(())
}

fn riseholme(dir: &Path) -> Result<(), String> {
    // Anchor posts ROWnnAHCPOST01 / 02, trellis poles ROWnnPOLEmm, vines with their row.
    let mut named: Vec<(String, (f64, f64))> = Vec::new();
    for file in [
        "anchor_post_locations.csv",
        "pole_locations.csv",
        "vine_locations.csv",
    ] {
        let path = dir.join(file);
        for (i, r) in csv(&path)?.iter().enumerate() {
            let lat = number(r.get(1), &path, i)?;
            let lon = number(r.get(2), &path, i)?;
            named.push((r[0].clone(), (lat, lon)));
        }
    }
    let xy = project(&named.iter().map(|n| n.1).collect::<Vec<_>>());
    let mut ends: BTreeMap<u32, [Option<Vec2>; 2]> = BTreeMap::new();
    let mut inner: BTreeMap<u32, Vec<Vec2>> = BTreeMap::new();
    for ((name, _), p) in named.iter().zip(&xy) {
        let row: u32 = name
            .get(3..5)
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| format!("riseholme: `{name}`: expected ROWnn… names"))?;
        if let Some(k) = name.strip_prefix(&format!("ROW{row:02}AHCPOST0")) {
            let k = match k {
                "1" => 0,
                "2" => 1,
                _ => {
                    return Err(format!(
                        "riseholme: `{name}`: expected anchor post 01 or 02"
                    ))
                }
            };
            ends.entry(row).or_default()[k] = Some(*p);
        } else {
            inner.entry(row).or_default().push(*p);
        }
    }
    let rows: Vec<u32> = ends.keys().copied().collect();
    let pairs: Vec<(Vec2, Vec2)> = rows
        .iter()
        .map(|r| match ends[r] {
            [Some(a), Some(b)] => Ok((a, b)),
            _ => Err(format!("riseholme: row {r} lacks an anchor post")),
        })
        .collect::<Result<_, _>>()?;
    let inner: Vec<Vec<Vec2>> = rows
        .iter()
        .map(|r| inner.remove(r).unwrap_or_default())
        .collect();
    report(
        "Riseholme (anchor posts; poles and vines along the rows)",
        &pairs,
        &inner,
    )
}

fn jojo(dir: &Path) -> Result<(), String> {
    let path = dir.join("jojo_rtk_gps_poles.geojson");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let json: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let features = json["features"]
        .as_array()
        .ok_or_else(|| format!("{}: expected a FeatureCollection", path.display()))?;
    // Row number → its poles' (lat, lon); the rows are numbered across the block.
    let mut by_row: BTreeMap<i64, Vec<(f64, f64)>> = BTreeMap::new();
    for (i, f) in features.iter().enumerate() {
        let (Some(row), Some(lon), Some(lat)) = (
            f["properties"]["Row"].as_i64(),
            f["geometry"]["coordinates"][0].as_f64(),
            f["geometry"]["coordinates"][1].as_f64(),
        ) else {
            return Err(format!(
                "{}: feature {i}: expected a property Row and a point",
                path.display()
            ));
        };
        by_row.entry(row).or_default().push((lat, lon));
    }
    let all: Vec<(f64, f64)> = by_row.values().flatten().copied().collect();
    let xy = project(&all);
    let mut k = 0;
    let mut pairs = Vec::new();
    for (row, poles) in by_row {
        if poles.len() != 2 {
            return Err(format!(
                "{}: row {row}: expected its two end poles, found {}",
                path.display(),
                poles.len()
            ));
        }
        pairs.push((xy[k], xy[k + 1]));
        k += 2;
    }
    report(
        "JoJo (the two end poles of each row)",
        &pairs,
        &vec![Vec::new(); pairs.len()],
    )
}

fn main() -> std::process::ExitCode {
    let Some(dir) = std::env::args().nth(1) else {
        eprintln!("usage: surveyed_rows DATA_DIR   (the vineyard-survey folder)");
        return std::process::ExitCode::from(2);
    };
    let dir = Path::new(&dir);
    match riseholme(dir).and_then(|()| jojo(dir)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("surveyed_rows: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
