//! Shared vocabulary of the orchard navigation stack.
//!
//! One `f64` math vocabulary over nalgebra ([`Vec2`], [`Vec3`], [`Iso2`], [`Iso3`]), ROS-style
//! time stamps ([`Stamp`]), the frame names of REP-105 ([`frames`]) and the Lie-group
//! operations on SE(2) and SE(3) ([`se2`], [`se3`]) that the estimators share.
#![warn(missing_docs)]

pub mod frames;
pub mod se2;
pub mod se3;
pub mod time;

pub use time::Stamp;

/// 2-vector of `f64`.
pub type Vec2 = nalgebra::Vector2<f64>;
/// 3-vector of `f64`.
pub type Vec3 = nalgebra::Vector3<f64>;
/// Rigid transform in the plane.
pub type Iso2 = nalgebra::Isometry2<f64>;
/// Rigid transform in space.
pub type Iso3 = nalgebra::Isometry3<f64>;
/// Unit quaternion of `f64`.
pub type Quat = nalgebra::UnitQuaternion<f64>;

/// Wraps an angle to (-π, π].
///
/// ```
/// use orchard_core::wrap_angle;
/// assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
/// assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-15);
/// ```
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    let mut r = a % two_pi;
    if r <= -std::f64::consts::PI {
        r += two_pi;
    } else if r > std::f64::consts::PI {
        r -= two_pi;
    }
    r
}
