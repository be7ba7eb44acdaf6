//! The RGB-D measurement of a map point X by a camera T_cw, shared by the pose refinement
//! (Equation (2)) and bundle adjustment (Equation (3)): the reprojection error u − π(R·X + t)
//! and, where the keypoint has depth, the depth error z − (R·X + t)_z, each whitened by its
//! standard deviation. ORB-SLAM3's RGB-D mode measures depth the same way (as a virtual
//! stereo coordinate); without it, reprojection alone leaves the scale of a window free.
//!
//! Jacobians are for the left perturbation T ← exp(δ)·T, δ = (ω, v): ∂p/∂δ = [−[p]×, I].

use nalgebra::{Matrix3, Matrix3x6, Point3, Vector3};
use orchard_core::Iso3;

use crate::camera::Pinhole;

/// χ² of 3 degrees of freedom at 95 % (pixel and depth).
pub const CHI2_3DOF: f64 = 7.815;
/// χ² of 2 degrees of freedom at 95 % (pixel only).
pub const CHI2_2DOF: f64 = 5.991;

/// A measurement: pixel with 1/σ², and optionally depth (m) with 1/σ².
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Pixel (u, v).
    pub pixel: nalgebra::Vector2<f64>,
    /// 1 / σ² of each pixel coordinate.
    pub info: f64,
    /// Measured depth and its 1 / σ².
    pub depth: Option<(f64, f64)>,
}

impl Measurement {
    /// χ² threshold at 95 % for this measurement's degrees of freedom.
    pub fn chi2_threshold(&self) -> f64 {
        if self.depth.is_some() {
            CHI2_3DOF
        } else {
            CHI2_2DOF
        }
    }
}

/// Whitened residual and Jacobians (rows: u, v, depth; the depth row is zero without one).
#[derive(Debug, Clone, Copy)]
pub struct Linearised {
    /// Whitened residual.
    pub r: Vector3<f64>,
    /// ∂r/∂δ for the pose.
    pub j_pose: Matrix3x6<f64>,
    /// ∂r/∂X for the point.
    pub j_point: Matrix3<f64>,
}

/// Whitened residual of `m` for point `x` seen from `t_cw`; `None` behind the camera.
pub fn residual(
    cam: &Pinhole,
    t_cw: &Iso3,
    x: &Vector3<f64>,
    m: &Measurement,
) -> Option<Vector3<f64>> {
    let p = (t_cw * Point3::from(*x)).coords;
    let uv = cam.project(&p)?;
    let s = m.info.sqrt();
    let dz = m.depth.map_or(0.0, |(z, info)| (p.z - z) * info.sqrt());
    Some(Vector3::new(
        (uv.x - m.pixel.x) * s,
        (uv.y - m.pixel.y) * s,
        dz,
    ))
}

/// [`residual`] with its Jacobians.
pub fn linearise(
    cam: &Pinhole,
    t_cw: &Iso3,
    x: &Vector3<f64>,
    m: &Measurement,
) -> Option<Linearised> {
    let p = (t_cw * Point3::from(*x)).coords;
    let uv = cam.project(&p)?;
    let s = m.info.sqrt();
    let jp = cam.jacobian(&p);
    let mut dp_dpose = Matrix3x6::zeros();
    dp_dpose
        .fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(-orchard_core::se3::hat(&p)));
    dp_dpose
        .fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&Matrix3::identity());
    let rot = *t_cw.rotation.to_rotation_matrix().matrix();
    let mut j_pose = Matrix3x6::zeros();
    let mut j_point = Matrix3::zeros();
    j_pose
        .fixed_view_mut::<2, 6>(0, 0)
        .copy_from(&(jp * dp_dpose * s));
    j_point
        .fixed_view_mut::<2, 3>(0, 0)
        .copy_from(&(jp * rot * s));
    let mut r = Vector3::new((uv.x - m.pixel.x) * s, (uv.y - m.pixel.y) * s, 0.0);
    if let Some((z, info)) = m.depth {
        let sz = info.sqrt();
        r.z = (p.z - z) * sz;
        j_pose
            .fixed_view_mut::<1, 6>(2, 0)
            .copy_from(&(dp_dpose.row(2) * sz));
        j_point
            .fixed_view_mut::<1, 3>(2, 0)
            .copy_from(&(rot.row(2) * sz));
    }
    Some(Linearised { r, j_pose, j_point })
}

/// Huber cost ρ(e²) and the IRLS weight, with δ² the measurement's χ² threshold.
pub fn huber(e2: f64, delta2: f64) -> (f64, f64) {
    if e2 <= delta2 {
        (e2, 1.0)
    } else {
        let e = e2.sqrt();
        let d = delta2.sqrt();
        (2.0 * d * e - delta2, d / e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Vector2, Vector6};

    #[test]
    fn jacobians_match_finite_differences() {
        let cam = crate::camera::test_camera();
        let t = Iso3::new(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.05, 0.1, -0.02));
        let x = Vector3::new(0.5, 0.2, 4.0);
        let m = Measurement {
            pixel: Vector2::new(200.0, 130.0),
            info: 0.7,
            depth: Some((4.1, 25.0)),
        };
        let l = linearise(&cam, &t, &x, &m).unwrap();
        let r0 = residual(&cam, &t, &x, &m).unwrap();
        assert!((l.r - r0).norm() < 1e-12);
        for k in 0..6 {
            let mut d = Vector6::zeros();
            d[k] = 1e-6;
            let r = residual(&cam, &(orchard_core::se3::exp(&d) * t), &x, &m).unwrap();
            assert!(
                ((r - r0) / 1e-6 - l.j_pose.column(k)).norm() < 1e-3,
                "pose column {k}"
            );
        }
        for k in 0..3 {
            let mut y = x;
            y[k] += 1e-6;
            let r = residual(&cam, &t, &y, &m).unwrap();
            assert!(
                ((r - r0) / 1e-6 - l.j_point.column(k)).norm() < 1e-3,
                "point column {k}"
            );
        }
    }
}
