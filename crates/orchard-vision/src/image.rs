//! Grey images, the Gaussian smoothing ORB computes its descriptors on, and the scale pyramid
//! (ORB-SLAM3: 8 levels, scale factor 1.2, each level resized from the one above by bilinear
//! interpolation).

/// An 8-bit grey image, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct GrayImage {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Pixels, `width * height`.
    pub data: Vec<u8>,
}

impl GrayImage {
    /// An image from its pixels; `None` unless `data.len() == width * height`.
    pub fn new(width: usize, height: usize, data: Vec<u8>) -> Option<Self> {
        (data.len() == width * height).then_some(GrayImage {
            width,
            height,
            data,
        })
    }

    /// Pixel at (x, y); the caller keeps it inside.
    #[inline]
    pub fn at(&self, x: usize, y: usize) -> u8 {
        self.data[y * self.width + x]
    }

    /// Pixel at (x, y) as i32, clamped to the image.
    #[inline]
    pub fn at_clamped(&self, x: i64, y: i64) -> i32 {
        let x = x.clamp(0, self.width as i64 - 1) as usize;
        let y = y.clamp(0, self.height as i64 - 1) as usize;
        self.data[y * self.width + x] as i32
    }

    /// Bilinear resize to `width` × `height` (pixel centres mapped onto pixel centres).
    pub fn resize(&self, width: usize, height: usize) -> GrayImage {
        let sx = self.width as f64 / width as f64;
        let sy = self.height as f64 / height as f64;
        let mut data = Vec::with_capacity(width * height);
        for y in 0..height {
            let fy = ((y as f64 + 0.5) * sy - 0.5).clamp(0.0, (self.height - 1) as f64);
            let y0 = fy.floor() as usize;
            let y1 = (y0 + 1).min(self.height - 1);
            let wy = fy - y0 as f64;
            for x in 0..width {
                let fx = ((x as f64 + 0.5) * sx - 0.5).clamp(0.0, (self.width - 1) as f64);
                let x0 = fx.floor() as usize;
                let x1 = (x0 + 1).min(self.width - 1);
                let wx = fx - x0 as f64;
                let top = self.at(x0, y0) as f64 * (1.0 - wx) + self.at(x1, y0) as f64 * wx;
                let bot = self.at(x0, y1) as f64 * (1.0 - wx) + self.at(x1, y1) as f64 * wx;
                data.push((top * (1.0 - wy) + bot * wy).round() as u8);
            }
        }
        GrayImage {
            width,
            height,
            data,
        }
    }

    /// Separable Gaussian blur with a `2·radius + 1` tap kernel of standard deviation `sigma`,
    /// borders clamped (ORB smooths with 7 × 7, σ = 2 before its binary tests). The kernel is
    /// in 16-bit fixed point; the result is within one grey level of the exact one.
    pub fn gaussian_blur(&self, radius: usize, sigma: f64) -> GrayImage {
        const ONE: f64 = 65536.0;
        let r = radius as i64;
        let weights: Vec<f64> = (-r..=r)
            .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
            .collect();
        let total: f64 = weights.iter().sum();
        let kernel: Vec<u32> = weights
            .iter()
            .map(|k| (k / total * ONE).round() as u32)
            .collect();
        let (w, h) = (self.width, self.height);
        let clamp_x = |x: i64| x.clamp(0, w as i64 - 1) as usize;
        // Horizontal pass into 16.16 fixed point, vertical pass back to 8 bits.
        let mut tmp = vec![0u32; w * h];
        for y in 0..h {
            let row = &self.data[y * w..(y + 1) * w];
            let out = &mut tmp[y * w..(y + 1) * w];
            for (x, o) in out.iter_mut().enumerate() {
                let mut acc = 0u32;
                if x >= radius && x + radius < w {
                    for (k, kv) in kernel.iter().enumerate() {
                        acc += kv * row[x + k - radius] as u32;
                    }
                } else {
                    for (k, kv) in kernel.iter().enumerate() {
                        acc += kv * row[clamp_x(x as i64 + k as i64 - r)] as u32;
                    }
                }
                *o = acc;
            }
        }
        let mut data = vec![0u8; w * h];
        let mut acc = vec![0u64; w];
        for (y, out) in data.chunks_exact_mut(w).enumerate() {
            acc.iter_mut().for_each(|a| *a = 0);
            for (k, kv) in kernel.iter().enumerate() {
                let yy = (y as i64 + k as i64 - r).clamp(0, h as i64 - 1) as usize;
                let src = &tmp[yy * w..(yy + 1) * w];
                for (a, &v) in acc.iter_mut().zip(src) {
                    *a += *kv as u64 * v as u64;
                }
            }
            for (o, &a) in out.iter_mut().zip(&acc) {
                *o = ((a + (1u64 << 31)) >> 32).min(255) as u8;
            }
        }
        GrayImage {
            width: w,
            height: h,
            data,
        }
    }
}

/// A scale pyramid: level `l` is the image scaled by `1 / scale^l`.
#[derive(Debug, Clone)]
pub struct Pyramid {
    /// Levels, finest first.
    pub levels: Vec<GrayImage>,
    /// Scale factor between levels.
    pub scale: f64,
}

impl Pyramid {
    /// `n` levels of `image` with factor `scale` (levels that would be smaller than 2 × 2
    /// pixels are left out).
    pub fn new(image: &GrayImage, n: usize, scale: f64) -> Self {
        let mut levels = vec![image.clone()];
        for l in 1..n {
            let f = scale.powi(l as i32);
            let w = (image.width as f64 / f).round() as usize;
            let h = (image.height as f64 / f).round() as usize;
            if w < 2 || h < 2 {
                break;
            }
            let next = levels[l - 1].resize(w, h);
            levels.push(next);
        }
        Pyramid { levels, scale }
    }

    /// Scale of level `l` relative to level 0.
    pub fn level_scale(&self, l: usize) -> f64 {
        self.scale.powi(l as i32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resize_keeps_a_linear_ramp_linear() {
        let data: Vec<u8> = (0..40 * 10).map(|i| ((i % 40) * 5) as u8).collect();
        let img = GrayImage::new(40, 10, data).unwrap();
        let half = img.resize(20, 5);
        // Pixel x of the half image covers x = 2x, 2x + 1 of the full one.
        for x in 0..20 {
            let want = ((2 * x) as f64 + 0.5) * 5.0;
            assert!((half.at(x, 2) as f64 - want).abs() <= 1.0, "x {x}");
        }
    }

    #[test]
    fn blur_preserves_flat_images_and_smooths_a_step() {
        let flat = GrayImage::new(9, 9, vec![77; 81]).unwrap();
        assert_eq!(flat.gaussian_blur(3, 2.0), flat);
        let step: Vec<u8> = (0..81).map(|i| if i % 9 < 4 { 0 } else { 200 }).collect();
        let b = GrayImage::new(9, 9, step).unwrap().gaussian_blur(3, 2.0);
        assert!(b.at(3, 4) > 0 && b.at(3, 4) < 100 && b.at(4, 4) > 100 && b.at(4, 4) < 200);
    }

    #[test]
    fn pyramid_levels_shrink_by_the_scale() {
        let img = GrayImage::new(424, 240, vec![0; 424 * 240]).unwrap();
        let p = Pyramid::new(&img, 8, 1.2);
        assert_eq!(p.levels.len(), 8);
        assert_eq!((p.levels[7].width, p.levels[7].height), (118, 67));
    }
}
