//! Rigid poses and trajectories as evo 1.38.1 represents them.
//!
//! A pose is a rotation matrix and a translation (the 4x4 SE(3) matrix without its constant last
//! row). Quaternions become matrices with the formula of `transformations.quaternion_matrix`
//! (Gohlke), which normalises the quaternion on the fly, and inverses are `[Rᵀ, -Rᵀt]` exactly as
//! `evo.core.lie_algebra.se3_inverse` computes them.

use nalgebra::{Matrix3, Vector3};

/// A rigid transformation `x ↦ R x + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation part (3x3, row-major maths, nalgebra storage).
    pub r: Matrix3<f64>,
    /// Translation part.
    pub t: Vector3<f64>,
}

/// Four times the machine epsilon: below this squared norm a quaternion maps to the identity.
const QUAT_EPS: f64 = f64::EPSILON * 4.0;

impl Pose {
    /// The identity transformation.
    pub fn identity() -> Self {
        Pose {
            r: Matrix3::identity(),
            t: Vector3::zeros(),
        }
    }

    /// Builds a pose from a translation and a quaternion in `w, x, y, z` order.
    ///
    /// The quaternion need not be unit length: like `quaternion_matrix` it is scaled by
    /// `sqrt(2 / q·q)` first; a squared norm below `4·eps` gives the identity rotation.
    pub fn from_quat_wxyz(t: [f64; 3], q: [f64; 4]) -> Self {
        let n = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
        let r = if n < QUAT_EPS {
            Matrix3::identity()
        } else {
            let s = (2.0 / n).sqrt();
            let q = [q[0] * s, q[1] * s, q[2] * s, q[3] * s];
            let o = |i: usize, j: usize| q[i] * q[j];
            Matrix3::new(
                1.0 - o(2, 2) - o(3, 3),
                o(1, 2) - o(3, 0),
                o(1, 3) + o(2, 0),
                o(1, 2) + o(3, 0),
                1.0 - o(1, 1) - o(3, 3),
                o(2, 3) - o(1, 0),
                o(1, 3) - o(2, 0),
                o(2, 3) + o(1, 0),
                1.0 - o(1, 1) - o(2, 2),
            )
        };
        Pose {
            r,
            t: Vector3::new(t[0], t[1], t[2]),
        }
    }

    /// Builds a pose from the 12 row-major entries of a 3x4 matrix (KITTI layout), as is.
    pub fn from_3x4(m: &[f64; 12]) -> Self {
        Pose {
            r: Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]),
            t: Vector3::new(m[3], m[7], m[11]),
        }
    }

    /// The inverse `[Rᵀ, -Rᵀ t]`.
    pub fn inverse(&self) -> Self {
        let rt = self.r.transpose();
        Pose {
            r: rt,
            t: -(rt * self.t),
        }
    }

    /// The composition `self · other` (apply `other` first).
    pub fn compose(&self, other: &Pose) -> Self {
        Pose {
            r: self.r * other.r,
            t: self.r * other.t + self.t,
        }
    }

    /// The relative transformation `self⁻¹ · other`.
    pub fn relative(&self, other: &Pose) -> Self {
        self.inverse().compose(other)
    }
}

/// A sequence of poses, with timestamps in seconds when the format has them (not KITTI).
#[derive(Clone, Debug, Default)]
pub struct Trajectory {
    /// Timestamps in seconds, one per pose, or `None` for a plain path.
    pub stamps: Option<Vec<f64>>,
    /// The poses, in file order.
    pub poses: Vec<Pose>,
}

impl Trajectory {
    /// Number of poses.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether there are no poses.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Keeps only the poses (and stamps) at `ids`, in that order; ids may repeat.
    pub fn reduce_to_ids(&mut self, ids: &[usize]) {
        if ids.len() == self.poses.len() && ids.iter().enumerate().all(|(k, &i)| k == i) {
            return;
        }
        self.poses = ids.iter().map(|&i| self.poses[i]).collect();
        if let Some(s) = &self.stamps {
            self.stamps = Some(ids.iter().map(|&i| s[i]).collect());
        }
    }

    /// Left-multiplies every pose by `t` (evo's `transform`).
    pub fn transform(&mut self, t: &Pose) {
        for p in &mut self.poses {
            *p = t.compose(p);
        }
    }

    /// Scales every translation by `s` (evo's `scale`); rotations are untouched.
    pub fn scale(&mut self, s: f64) {
        for p in &mut self.poses {
            p.t *= s;
        }
    }

    /// Positions (translations) of all poses.
    pub fn positions(&self) -> Vec<Vector3<f64>> {
        self.poses.iter().map(|p| p.t).collect()
    }

    /// Distances accumulated along the path, starting with 0 (evo's `accumulated_distances`).
    pub fn accumulated_distances(&self) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.poses.len());
        let mut acc = 0.0;
        out.push(0.0);
        for w in self.poses.windows(2) {
            acc += norm3(&(w[0].t - w[1].t));
            out.push(acc);
        }
        out.truncate(self.poses.len());
        out
    }
}

/// Euclidean norm of a 3-vector, summing squares left to right like numpy.
pub fn norm3(v: &Vector3<f64>) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_is_normalised() {
        let a = Pose::from_quat_wxyz([0.0; 3], [2.0, 0.0, 0.0, 0.0]);
        assert!((a.r - Matrix3::identity()).norm() < 1e-15);
        let b = Pose::from_quat_wxyz([0.0; 3], [0.0, 0.0, 0.0, 2.0]);
        // 180° about z.
        assert!((b.r - Matrix3::new(-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0)).norm() < 1e-15);
        let z = Pose::from_quat_wxyz([0.0; 3], [0.0; 4]);
        assert_eq!(z.r, Matrix3::identity());
    }

    #[test]
    fn inverse_composes_to_identity() {
        let p = Pose::from_quat_wxyz([1.0, 2.0, 3.0], [0.9, 0.1, -0.3, 0.2]);
        let e = p.relative(&p);
        assert!((e.r - Matrix3::identity()).norm() < 1e-15);
        assert!(e.t.norm() < 1e-15);
    }

    #[test]
    fn accumulated_distances_start_at_zero() {
        let t = Trajectory {
            stamps: None,
            poses: vec![
                Pose::from_quat_wxyz([0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
                Pose::from_quat_wxyz([3.0, 4.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
                Pose::from_quat_wxyz([3.0, 4.0, 1.0], [1.0, 0.0, 0.0, 0.0]),
            ],
        };
        assert_eq!(t.accumulated_distances(), vec![0.0, 5.0, 6.0]);
    }
}
