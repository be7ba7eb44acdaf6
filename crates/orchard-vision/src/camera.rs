//! The pinhole camera π(·) of the second paper's Equations (2) and (3): projection of a point
//! in the optical frame (x right, y down, z forward) to pixels, and back-projection of a pixel
//! with its depth.

use nalgebra::{Matrix2x3, Vector2, Vector3};

/// Pinhole intrinsics (pixels).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    /// Focal length along x.
    pub fx: f64,
    /// Focal length along y.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
}

impl Pinhole {
    /// π(p): pixel of a point in front of the camera (`None` behind it).
    pub fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        (p.z > 1e-6)
            .then(|| Vector2::new(self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// Jacobian ∂π/∂p at `p` (p.z > 0).
    pub fn jacobian(&self, p: &Vector3<f64>) -> Matrix2x3<f64> {
        let iz = 1.0 / p.z;
        let iz2 = iz * iz;
        Matrix2x3::new(
            self.fx * iz,
            0.0,
            -self.fx * p.x * iz2,
            0.0,
            self.fy * iz,
            -self.fy * p.y * iz2,
        )
    }

    /// The point at pixel (u, v) with depth `z` (along the optical axis).
    pub fn backproject(&self, u: f64, v: f64, z: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z)
    }

    /// Whether pixel (u, v) is inside the image.
    pub fn contains(&self, uv: &Vector2<f64>) -> bool {
        uv.x >= 0.0
            && uv.y >= 0.0
            && uv.x <= (self.width - 1) as f64
            && uv.y <= (self.height - 1) as f64
    }
}

/// A 424 × 240 camera with a D455-like focal length, for the tests of this crate.
#[cfg(test)]
pub(crate) fn test_camera() -> Pinhole {
    Pinhole {
        fx: 195.0,
        fy: 196.0,
        cx: 205.0,
        cy: 128.0,
        width: 424,
        height: 240,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backprojection_inverts_projection_and_the_jacobian_is_the_derivative() {
        let cam = test_camera();
        let p = Vector3::new(0.4, -0.3, 2.5);
        let uv = cam.project(&p).unwrap();
        assert!((cam.backproject(uv.x, uv.y, p.z) - p).norm() < 1e-12);
        let j = cam.jacobian(&p);
        for k in 0..3 {
            let mut q = p;
            q[k] += 1e-6;
            let d = (cam.project(&q).unwrap() - uv) / 1e-6;
            assert!((d - j.column(k)).norm() < 1e-4);
        }
        assert!(cam.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
    }
}
