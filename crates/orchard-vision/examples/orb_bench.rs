//! Times ORB extraction (the second paper's Table A1 settings) on every binary PGM image in a
//! folder, for `scripts/bench-orb`, which runs OpenCV's ORB on the same images beside it.
//!
//! ```text
//! cargo run --release -p orchard-vision --example orb_bench -- FOLDER [REPEATS]
//! ```
//! Prints one JSON object: images, features per image, and milliseconds per image (median
//! over the repeats of the mean over the images), on one thread.

use orchard_vision::image::GrayImage;
use orchard_vision::orb::{extract, OrbParams};

fn read_pgm(path: &std::path::Path) -> Result<GrayImage, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let text_end = bytes
        .iter()
        .enumerate()
        .filter(|(_, &b)| b == b'\n')
        .nth(2)
        .map(|(i, _)| i + 1)
        .ok_or_else(|| format!("{}: not a binary PGM (no header)", path.display()))?;
    let header = String::from_utf8_lossy(&bytes[..text_end]);
    let fields: Vec<&str> = header.split_whitespace().collect();
    if fields.len() != 4 || fields[0] != "P5" || fields[3] != "255" {
        return Err(format!(
            "{}: expected a P5 header with maxval 255, got {header:?}",
            path.display()
        ));
    }
    let w: usize = fields[1]
        .parse()
        .map_err(|_| format!("{}: bad width", path.display()))?;
    let h: usize = fields[2]
        .parse()
        .map_err(|_| format!("{}: bad height", path.display()))?;
    GrayImage::new(w, h, bytes[text_end..].to_vec()).ok_or_else(|| {
        format!(
            "{}: {w} x {h} needs {} bytes of pixels",
            path.display(),
            w * h
        )
    })
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let folder = args.first().ok_or("usage: orb_bench FOLDER [REPEATS]")?;
    let repeats: usize = args
        .get(1)
        .map_or(Ok(5), |s| s.parse())
        .map_err(|_| "REPEATS must be a whole number")?;
    let mut paths: Vec<_> = std::fs::read_dir(folder)
        .map_err(|e| format!("{folder}: {e}"))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "pgm"))
        .collect();
    paths.sort();
    let images = paths
        .iter()
        .map(|p| read_pgm(p))
        .collect::<Result<Vec<_>, _>>()?;
    if images.is_empty() {
        return Err(format!("{folder}: no .pgm images"));
    }
    let params = OrbParams::default();
    let mut features = 0;
    let mut runs = Vec::new();
    for _ in 0..repeats.max(1) {
        let t = std::time::Instant::now();
        features = images
            .iter()
            .map(|img| extract(img, &params).keypoints.len())
            .sum::<usize>();
        runs.push(t.elapsed().as_secs_f64() * 1e3 / images.len() as f64);
    }
    runs.sort_by(f64::total_cmp);
    println!(
        "{{\"images\": {}, \"features_per_image\": {:.1}, \"ms_per_image\": {:.3}}}",
        images.len(),
        features as f64 / images.len() as f64,
        runs[runs.len() / 2]
    );
    Ok(())
}
