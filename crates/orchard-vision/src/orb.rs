//! ORB features (Rublee et al. 2011) as ORB-SLAM3 extracts them, with the second paper's
//! Table A1 settings: 1000 features over an 8-level pyramid of scale 1.2, FAST-9 corners found
//! per 30-pixel cell at threshold 20 and again at 7 where a cell has none, the features spread
//! over the cells, an orientation from the intensity centroid of a 15-pixel-radius patch, and a
//! 256-bit rotated BRIEF descriptor on the image smoothed by a 7 × 7 Gaussian (σ = 2).
//!
//! The 256 test pairs are drawn once from an isotropic Gaussian (σ = 31/5 px, clipped to the
//! 27 × 27 patch, BRIEF's "G II" sampling) by a fixed seed, so descriptors are comparable
//! across runs and machines; they are not OpenCV's learned pattern, so descriptors are not
//! interchangeable with OpenCV's.

use std::sync::OnceLock;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::image::{GrayImage, Pyramid};

/// A 256-bit binary descriptor.
pub type Descriptor = [u64; 4];

/// Hamming distance between two descriptors.
#[inline]
pub fn hamming(a: &Descriptor, b: &Descriptor) -> u32 {
    (a[0] ^ b[0]).count_ones()
        + (a[1] ^ b[1]).count_ones()
        + (a[2] ^ b[2]).count_ones()
        + (a[3] ^ b[3]).count_ones()
}

/// Extractor settings (the second paper's Table A1 and ORB-SLAM3's fixed values).
#[derive(Debug, Clone, PartialEq)]
pub struct OrbParams {
    /// Features per image (`ORBextractor.nFeatures`).
    pub features: usize,
    /// Pyramid levels (`ORBextractor.nLevels`).
    pub levels: usize,
    /// Scale between levels (`ORBextractor.scaleFactor`).
    pub scale: f64,
    /// FAST threshold (`ORBextractor.iniThFAST`).
    pub fast_threshold: u8,
    /// Fallback FAST threshold where a cell has no corner (`ORBextractor.minThFAST`).
    pub fast_min_threshold: u8,
    /// Side of the detection cells (pixels).
    pub cell: usize,
}

impl Default for OrbParams {
    fn default() -> Self {
        OrbParams {
            features: 1000,
            levels: 8,
            scale: 1.2,
            fast_threshold: 20,
            fast_min_threshold: 7,
            cell: 30,
        }
    }
}

/// One feature, in level-0 pixel coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Keypoint {
    /// Column (pixels, level 0).
    pub x: f64,
    /// Row (pixels, level 0).
    pub y: f64,
    /// Pyramid level it was found on.
    pub level: usize,
    /// Orientation (rad).
    pub angle: f64,
    /// FAST score.
    pub score: f32,
}

/// Keypoints and their descriptors.
#[derive(Debug, Clone, Default)]
pub struct Features {
    /// Keypoints.
    pub keypoints: Vec<Keypoint>,
    /// Descriptors, one per keypoint.
    pub descriptors: Vec<Descriptor>,
}

/// Half the side of the orientation patch (ORB-SLAM3's `HALF_PATCH_SIZE`).
const HALF_PATCH: i64 = 15;
/// Pixels kept clear of the border (ORB-SLAM3's `EDGE_THRESHOLD`).
const EDGE: usize = 19;
/// FAST-16 circle of radius 3, clockwise from the top.
const CIRCLE: [(i64, i64); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];

/// The 256 BRIEF test pairs ((x1, y1), (x2, y2)).
fn pattern() -> &'static [[(f64, f64); 2]; 256] {
    static PATTERN: OnceLock<[[(f64, f64); 2]; 256]> = OnceLock::new();
    PATTERN.get_or_init(|| {
        let mut rng = Pcg64Mcg::seed_from_u64(0x0B1E_F256);
        let sigma = 31.0 / 5.0;
        let mut draw = || loop {
            // Box–Muller from two uniforms; clip to the 27 × 27 patch.
            let u1: f64 = rng.random::<f64>().max(1e-12);
            let u2: f64 = rng.random();
            let g = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos() * sigma;
            if g.abs() <= 13.0 {
                break g.round();
            }
        };
        let mut out = [[(0.0, 0.0); 2]; 256];
        for pair in out.iter_mut() {
            loop {
                let a = (draw(), draw());
                let b = (draw(), draw());
                if a != b {
                    *pair = [a, b];
                    break;
                }
            }
        }
        out
    })
}

/// FAST-9 score of pixel (x, y) at threshold `t`: the sum of how far the arc pixels exceed
/// the threshold, or `None` when no 9 contiguous circle pixels are all brighter than
/// `p + t` or all darker than `p − t`.
fn fast_score(img: &GrayImage, x: usize, y: usize, t: i32) -> Option<f32> {
    let w = img.width as i64;
    let base = (y as i64 * w + x as i64) as usize;
    let d = &img.data;
    let p = d[base] as i32;
    let at = |i: usize| {
        let (dx, dy) = CIRCLE[i];
        d[(base as i64 + dy * w + dx) as usize] as i32
    };
    // Quick rejection on the four compass points: a 9-arc covers at least two of them.
    let compass = [at(0), at(4), at(8), at(12)];
    let bright = compass.iter().filter(|&&v| v > p + t).count();
    let dark = compass.iter().filter(|&&v| v < p - t).count();
    if bright < 2 && dark < 2 {
        return None;
    }
    let ring: [i32; 16] = std::array::from_fn(at);
    let mut best: Option<f32> = None;
    for sign in [1i32, -1] {
        let mut run = 0;
        let mut found = false;
        for i in 0..32 {
            let v = ring[i % 16];
            if sign * (v - p) > t {
                run += 1;
                if run >= 9 {
                    found = true;
                    break;
                }
            } else {
                run = 0;
            }
        }
        if found {
            let score: i32 = ring.iter().map(|&v| (sign * (v - p) - t).max(0)).sum();
            best = Some(best.map_or(score as f32, |b: f32| b.max(score as f32)));
        }
    }
    best
}

/// Intensity-centroid orientation of the circular patch around (x, y).
fn orientation(img: &GrayImage, x: usize, y: usize) -> f64 {
    let (mut m01, mut m10) = (0i64, 0i64);
    for dy in -HALF_PATCH..=HALF_PATCH {
        let span = ((HALF_PATCH * HALF_PATCH - dy * dy) as f64).sqrt() as i64;
        for dx in -span..=span {
            let v = img.at((x as i64 + dx) as usize, (y as i64 + dy) as usize) as i64;
            m10 += dx * v;
            m01 += dy * v;
        }
    }
    (m01 as f64).atan2(m10 as f64)
}

/// Rotated BRIEF descriptor at (x, y) with orientation `angle` on the smoothed level image.
fn describe(smooth: &GrayImage, x: usize, y: usize, angle: f64) -> Descriptor {
    let (s, c) = angle.sin_cos();
    let w = smooth.width as i64;
    let centre = y as i64 * w + x as i64;
    // Nearest pixel of a rotated offset; offsets lie within ±19 px, so adding 64 before the
    // truncation rounds half up without a call to `round`.
    let offset = |px: f64, py: f64| {
        let rx = (c * px - s * py + 64.5) as i64 - 64;
        let ry = (s * px + c * py + 64.5) as i64 - 64;
        (centre + ry * w + rx) as usize
    };
    let d = &smooth.data;
    let mut out = [0u64; 4];
    for (i, [(x1, y1), (x2, y2)]) in pattern().iter().enumerate() {
        if d[offset(*x1, *y1)] < d[offset(*x2, *y2)] {
            out[i / 64] |= 1 << (i % 64);
        }
    }
    out
}

/// Corners of one level: FAST per cell at the initial threshold, again at the minimum one
/// where a cell has none; 3 × 3 non-maximum suppression; then the best `quota` spread over
/// the cells (each cell's best first, round by round).
fn detect_level(img: &GrayImage, p: &OrbParams, quota: usize) -> Vec<(usize, usize, f32)> {
    let (w, h) = (img.width, img.height);
    if w <= 2 * EDGE || h <= 2 * EDGE || quota == 0 {
        return Vec::new();
    }
    let mut score = vec![0f32; w * h];
    let (x0, x1, y0, y1) = (EDGE, w - EDGE, EDGE, h - EDGE);
    let mut cells: Vec<Vec<(usize, usize)>> = Vec::new();
    let mut cy = y0;
    while cy < y1 {
        let cy1 = (cy + p.cell).min(y1);
        let mut cx = x0;
        while cx < x1 {
            let cx1 = (cx + p.cell).min(x1);
            let mut found = Vec::new();
            for t in [p.fast_threshold, p.fast_min_threshold] {
                for y in cy..cy1 {
                    for x in cx..cx1 {
                        if let Some(sc) = fast_score(img, x, y, t as i32) {
                            score[y * w + x] = sc;
                            found.push((x, y));
                        }
                    }
                }
                if !found.is_empty() {
                    break;
                }
            }
            cells.push(found);
            cx = cx1;
        }
        cy = cy1;
    }
    // Non-maximum suppression and per-cell ordering by score.
    let per_cell: Vec<Vec<(usize, usize, f32)>> = cells
        .into_iter()
        .map(|found| {
            let mut kept: Vec<(usize, usize, f32)> = found
                .into_iter()
                .filter(|&(x, y)| {
                    let s = score[y * w + x];
                    (-1i64..=1).all(|dy| {
                        (-1i64..=1).all(|dx| {
                            (dx == 0 && dy == 0)
                                || score[((y as i64 + dy) as usize) * w + (x as i64 + dx) as usize]
                                    <= s
                        })
                    })
                })
                .map(|(x, y)| (x, y, score[y * w + x]))
                .collect();
            kept.sort_by(|a, b| b.2.total_cmp(&a.2));
            kept
        })
        .collect();
    let mut out = Vec::with_capacity(quota.min(w * h));
    for round in 0.. {
        let mut this: Vec<_> = per_cell
            .iter()
            .filter_map(|c| c.get(round).copied())
            .collect();
        if this.is_empty() {
            break;
        }
        if out.len() + this.len() >= quota {
            this.sort_by(|a, b| b.2.total_cmp(&a.2));
            this.truncate(quota - out.len());
            out.extend(this);
            break;
        }
        out.extend(this);
    }
    out
}

/// Extracts ORB features from `image`.
pub fn extract(image: &GrayImage, p: &OrbParams) -> Features {
    let pyramid = Pyramid::new(image, p.levels, p.scale);
    let n = pyramid.levels.len();
    // Features per level in proportion to its area (ORB-SLAM3's geometric split).
    let f = 1.0 / p.scale;
    let first = p.features as f64 * (1.0 - f) / (1.0 - f.powi(n as i32));
    let mut quotas: Vec<usize> = (0..n)
        .map(|l| (first * f.powi(l as i32)).round() as usize)
        .collect();
    let assigned: usize = quotas[..n - 1].iter().sum();
    quotas[n - 1] = p.features.saturating_sub(assigned);
    let mut out = Features::default();
    for (l, img) in pyramid.levels.iter().enumerate() {
        let corners = detect_level(img, p, quotas[l]);
        if corners.is_empty() {
            continue;
        }
        let smooth = img.gaussian_blur(3, 2.0);
        let s = pyramid.level_scale(l);
        for (x, y, score) in corners {
            let angle = orientation(img, x, y);
            out.descriptors.push(describe(&smooth, x, y, angle));
            out.keypoints.push(Keypoint {
                x: x as f64 * s,
                y: y as f64 * s,
                level: l,
                angle,
                score,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A textured test image: smooth noise blobs plus a few bright squares.
    fn texture(w: usize, h: usize, seed: u64) -> GrayImage {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let coarse: Vec<u8> = (0..(w / 8 + 2) * (h / 8 + 2))
            .map(|_| rng.random())
            .collect();
        let small = GrayImage::new(w / 8 + 2, h / 8 + 2, coarse).unwrap();
        small.resize(w, h)
    }

    fn rotate(img: &GrayImage, angle: f64) -> GrayImage {
        let (s, c) = angle.sin_cos();
        let (cx, cy) = (img.width as f64 / 2.0, img.height as f64 / 2.0);
        let mut data = Vec::with_capacity(img.data.len());
        for y in 0..img.height {
            for x in 0..img.width {
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                let sx = c * dx + s * dy + cx;
                let sy = -s * dx + c * dy + cy;
                data.push(img.at_clamped(sx.round() as i64, sy.round() as i64) as u8);
            }
        }
        GrayImage::new(img.width, img.height, data).unwrap()
    }

    #[test]
    fn fast_finds_the_corners_of_a_square_and_nothing_on_flat_ground() {
        let mut data = vec![50u8; 60 * 60];
        for y in 20..40 {
            for x in 20..40 {
                data[y * 60 + x] = 200;
            }
        }
        let img = GrayImage::new(60, 60, data).unwrap();
        let mut corners = Vec::new();
        for y in 3..57 {
            for x in 3..57 {
                if fast_score(&img, x, y, 20).is_some() {
                    corners.push((x, y));
                }
            }
        }
        for (cx, cy) in [(20, 20), (39, 20), (20, 39), (39, 39)] {
            assert!(
                corners
                    .iter()
                    .any(|&(x, y)| x.abs_diff(cx) <= 1 && y.abs_diff(cy) <= 1),
                "corner ({cx}, {cy}) missing from {corners:?}"
            );
        }
        // Nothing along the middle of the edges or inside.
        assert!(!corners
            .iter()
            .any(|&(x, y)| (25..35).contains(&x) && (25..35).contains(&y)));
        assert!(!corners.contains(&(30, 20)));
    }

    #[test]
    fn extraction_meets_the_quota_and_spreads_features() {
        let img = texture(424, 240, 3);
        let f = extract(&img, &OrbParams::default());
        assert_eq!(f.keypoints.len(), f.descriptors.len());
        assert!(
            f.keypoints.len() > 600 && f.keypoints.len() <= 1000,
            "{}",
            f.keypoints.len()
        );
        let levels: std::collections::BTreeSet<usize> =
            f.keypoints.iter().map(|k| k.level).collect();
        assert!(levels.len() >= 6, "levels {levels:?}");
        // Every quarter of the image has features.
        for (qx, qy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let n = f
                .keypoints
                .iter()
                .filter(|k| (k.x >= 212.0) as usize == qx && (k.y >= 120.0) as usize == qy)
                .count();
            assert!(n > 60, "quadrant ({qx}, {qy}) has {n}");
        }
    }

    #[test]
    fn descriptors_survive_rotation_and_tell_points_apart() {
        let img = texture(240, 240, 9);
        let rot = rotate(&img, 0.5);
        let p = OrbParams {
            features: 300,
            levels: 1,
            ..OrbParams::default()
        };
        let a = extract(&img, &p);
        let b = extract(&rot, &p);
        let (s, c) = 0.5f64.sin_cos();
        let (mut good, mut total) = (0, 0);
        for (ka, da) in a.keypoints.iter().zip(&a.descriptors) {
            // Where the point lands in the rotated image.
            let (dx, dy) = (ka.x - 120.0, ka.y - 120.0);
            let (ex, ey) = (c * dx - s * dy + 120.0, s * dx + c * dy + 120.0);
            let Some((j, _)) = b
                .keypoints
                .iter()
                .enumerate()
                .map(|(j, kb)| (j, (kb.x - ex).hypot(kb.y - ey)))
                .filter(|&(_, d)| d < 2.0)
                .min_by(|x, y| x.1.total_cmp(&y.1))
            else {
                continue;
            };
            total += 1;
            let best = b
                .descriptors
                .iter()
                .enumerate()
                .min_by_key(|(_, db)| hamming(da, db))
                .map(|(k, _)| k);
            if best == Some(j) {
                good += 1;
            }
        }
        assert!(total > 40, "only {total} repeated keypoints");
        assert!(
            good * 10 >= total * 6,
            "{good} of {total} matched by descriptor"
        );
    }
}
