//! Occupancy grids in the ROS `map_server` format (`nav2_map_server`'s `map_saver` output): a
//! binary PGM image and a YAML file beside it,
//!
//! ```yaml
//! image: block.pgm
//! mode: trinary
//! resolution: 0.050000
//! origin: [-12.500000, -20.000000, 0.000000]
//! negate: 0
//! occupied_thresh: 0.65
//! free_thresh: 0.196
//! ```
//!
//! with `map_saver`'s trinary pixels: occupied 0 (black), free 254, unknown 205 (p = 0.19608, just
//! above the 0.196 free threshold, so it reads back as unknown). The image's
//! first row is the grid's top (largest y); `origin` is the world position of the lower-left
//! pixel's corner. Reading accepts any 8-bit PGM and thresholds it as `map_server` does
//! (p = (255 − v)/255 with `negate: 0`; occupied above `occupied_thresh`, free below
//! `free_thresh`, unknown between). Both files are written to temporary names and renamed into
//! place, the image first.

use std::path::{Path, PathBuf};

use crate::atomic::write_atomic;
use crate::IoError;

/// A grid as `nav_msgs/OccupancyGrid` holds it: row-major, row 0 at the lowest y, cells 100
/// (occupied), 0 (free) or −1 (unknown).
#[derive(Debug, Clone, PartialEq)]
pub struct GridFile {
    /// Cell size (m).
    pub resolution_m: f64,
    /// World position (x, y) of the lower-left corner of cell (0, 0) (m).
    pub origin: [f64; 2],
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// Cell values.
    pub cells: Vec<i8>,
}

fn invalid(path: &Path, what: String) -> IoError {
    IoError::Invalid {
        path: path.to_path_buf(),
        what,
    }
}

/// Writes `grid` as `yaml_path` and the PGM image beside it (same stem, `.pgm`). Returns the
/// image's path.
pub fn write_map_server(yaml_path: &Path, grid: &GridFile) -> Result<PathBuf, IoError> {
    if grid.cells.len() != grid.width * grid.height {
        return Err(invalid(
            yaml_path,
            format!(
                "{} cells for a {} × {} grid",
                grid.cells.len(),
                grid.width,
                grid.height
            ),
        ));
    }
    let image = yaml_path.with_extension("pgm");
    let mut pgm = format!("P5\n{} {}\n255\n", grid.width, grid.height).into_bytes();
    pgm.reserve(grid.cells.len());
    for row in (0..grid.height).rev() {
        for &c in &grid.cells[row * grid.width..(row + 1) * grid.width] {
            pgm.push(match c {
                100 => 0,
                0 => 254,
                _ => 205,
            });
        }
    }
    write_atomic(&image, &pgm)?;
    let image_name = image
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let yaml = format!(
        "image: {image_name}\nmode: trinary\nresolution: {:.6}\norigin: [{:.6}, {:.6}, 0.000000]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
        grid.resolution_m, grid.origin[0], grid.origin[1]
    );
    write_atomic(yaml_path, yaml.as_bytes())?;
    Ok(image)
}

/// Reads a `map_server` YAML file and the image it names (relative to the YAML's folder).
pub fn read_map_server(yaml_path: &Path) -> Result<GridFile, IoError> {
    let text = std::fs::read_to_string(yaml_path).map_err(|source| IoError::Io {
        path: yaml_path.to_path_buf(),
        op: "read",
        source,
    })?;
    let mut image = None;
    let mut resolution = None;
    let mut origin = None;
    let mut negate = 0i64;
    let mut occupied = 0.65;
    let mut free = 0.196;
    for (n, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let at = |what: &str| invalid(yaml_path, format!("line {}: {what}", n + 1));
        let (key, value) = line
            .split_once(':')
            .ok_or_else(|| at("expected `key: value`"))?;
        let value = value.trim();
        let number = |v: &str| {
            v.trim()
                .parse::<f64>()
                .map_err(|_| at(&format!("`{}`: expected a number, got {v:?}", key.trim())))
        };
        match key.trim() {
            "image" => image = Some(value.trim_matches(|c| c == '"' || c == '\'').to_string()),
            "resolution" => resolution = Some(number(value)?),
            "origin" => {
                let inner = value
                    .strip_prefix('[')
                    .and_then(|v| v.strip_suffix(']'))
                    .ok_or_else(|| at("`origin`: expected [x, y, yaw]"))?;
                let v: Vec<f64> = inner.split(',').map(number).collect::<Result<_, _>>()?;
                if v.len() != 3 {
                    return Err(at(&format!(
                        "`origin`: expected 3 numbers, got {}",
                        v.len()
                    )));
                }
                if v[2] != 0.0 {
                    return Err(at("`origin`: a rotated map (yaw ≠ 0) is not supported"));
                }
                origin = Some([v[0], v[1]]);
            }
            "negate" => negate = number(value)? as i64,
            "occupied_thresh" => occupied = number(value)?,
            "free_thresh" => free = number(value)?,
            _ => {}
        }
    }
    let missing = |k: &str| invalid(yaml_path, format!("missing key `{k}`"));
    let image = image.ok_or_else(|| missing("image"))?;
    let resolution = resolution.ok_or_else(|| missing("resolution"))?;
    let origin = origin.ok_or_else(|| missing("origin"))?;
    if !(resolution > 0.0 && resolution.is_finite()) {
        return Err(invalid(
            yaml_path,
            format!("`resolution` must be positive, got {resolution}"),
        ));
    }
    let image_path = yaml_path
        .parent()
        .unwrap_or_else(|| Path::new("."))
        .join(&image);
    let bytes = std::fs::read(&image_path).map_err(|source| IoError::Io {
        path: image_path.clone(),
        op: "read",
        source,
    })?;
    let (width, height, pixels) = parse_pgm(&image_path, &bytes)?;
    let mut cells = vec![-1i8; width * height];
    for (r, row) in pixels.chunks(width).enumerate() {
        let y = height - 1 - r;
        for (x, &v) in row.iter().enumerate() {
            let p = if negate != 0 {
                v as f64 / 255.0
            } else {
                (255.0 - v as f64) / 255.0
            };
            cells[y * width + x] = if p > occupied {
                100
            } else if p < free {
                0
            } else {
                -1
            };
        }
    }
    Ok(GridFile {
        resolution_m: resolution,
        origin,
        width,
        height,
        cells,
    })
}

/// Parses an 8-bit binary PGM (P5): width, height and the pixels, top row first.
fn parse_pgm<'a>(path: &Path, b: &'a [u8]) -> Result<(usize, usize, &'a [u8]), IoError> {
    let bad = |what: &str| invalid(path, format!("not an 8-bit binary PGM: {what}"));
    let mut i = 0;
    let mut token = || -> Option<&'a [u8]> {
        loop {
            while i < b.len() && b[i].is_ascii_whitespace() {
                i += 1;
            }
            if i < b.len() && b[i] == b'#' {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
                continue;
            }
            break;
        }
        let s = i;
        while i < b.len() && !b[i].is_ascii_whitespace() {
            i += 1;
        }
        (i > s).then(|| &b[s..i])
    };
    if token() != Some(b"P5".as_slice()) {
        return Err(bad("the magic number is not P5"));
    }
    let mut num = |what: &str| -> Result<usize, IoError> {
        token()
            .and_then(|t| std::str::from_utf8(t).ok()?.parse::<usize>().ok())
            .ok_or_else(|| bad(&format!("no {what}")))
    };
    let width = num("width")?;
    let height = num("height")?;
    let maxval = num("maximum value")?;
    if maxval != 255 {
        return Err(bad(&format!("maximum value {maxval}, expected 255")));
    }
    // One whitespace byte separates the header from the pixels.
    let start = i + 1;
    let need = width
        .checked_mul(height)
        .ok_or_else(|| bad("size overflows"))?;
    if width == 0 || height == 0 || b.len() < start + need {
        return Err(bad(&format!(
            "{width} × {height} pixels, {} bytes of pixel data",
            b.len().saturating_sub(start)
        )));
    }
    Ok((width, height, &b[start..start + need]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> GridFile {
        GridFile {
            resolution_m: 0.05,
            origin: [-1.5, 2.25],
            width: 4,
            height: 3,
            cells: vec![100, 0, 0, -1, 0, 0, 100, 0, -1, -1, 0, 100],
        }
    }

    #[test]
    fn a_grid_survives_the_round_trip_with_its_top_row_first_in_the_image() {
        let dir = tempfile::tempdir().unwrap();
        let yaml = dir.path().join("block.yaml");
        let image = write_map_server(&yaml, &grid()).unwrap();
        assert_eq!(image, dir.path().join("block.pgm"));
        let bytes = std::fs::read(&image).unwrap();
        let header = b"P5\n4 3\n255\n";
        assert_eq!(&bytes[..header.len()], header);
        // The image's first row is the grid's row 2 (top): unknown, unknown, free, occupied.
        assert_eq!(&bytes[header.len()..header.len() + 4], &[205, 205, 254, 0]);
        let back = read_map_server(&yaml).unwrap();
        assert_eq!(back, grid());
        let text = std::fs::read_to_string(&yaml).unwrap();
        assert!(
            text.contains("origin: [-1.500000, 2.250000, 0.000000]"),
            "{text}"
        );
        assert!(!dir.path().join(".block.yaml.partial").exists());
    }

    #[test]
    fn bad_files_are_refused_naming_the_line_or_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let yaml = dir.path().join("m.yaml");
        write_map_server(&yaml, &grid()).unwrap();
        let put = |text: &str| std::fs::write(&yaml, text).unwrap();
        put("image: m.pgm\nresolution: fine\norigin: [0, 0, 0]\n");
        let e = read_map_server(&yaml).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("resolution"), "{e}");
        put("image: m.pgm\nresolution: 0.05\n");
        let e = read_map_server(&yaml).unwrap_err().to_string();
        assert!(e.contains("missing key `origin`"), "{e}");
        put("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0.5]\n");
        let e = read_map_server(&yaml).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("yaw"), "{e}");
        put("image: gone.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n");
        let e = read_map_server(&yaml).unwrap_err().to_string();
        assert!(e.contains("gone.pgm"), "{e}");
        std::fs::write(dir.path().join("short.pgm"), b"P5\n4 3\n255\n\x00\x00").unwrap();
        put("image: short.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n");
        let e = read_map_server(&yaml).unwrap_err().to_string();
        assert!(e.contains("short.pgm") && e.contains("4 × 3"), "{e}");
        let wrong = GridFile {
            cells: vec![0; 3],
            ..grid()
        };
        assert!(write_map_server(&yaml, &wrong).is_err());
    }
}
