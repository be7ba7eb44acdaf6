//! Image features and multi-view geometry for the second paper's visual odometry (ORB-SLAM3
//! as RTAB-Map's odometry, its §2.2): ORB extraction ([`orb`]), descriptor matching with
//! Lowe's ratio test (its Equation (1), [`matching`]), pose from 3D-2D matches by RANSAC and
//! robust reprojection-error minimisation (its Equation (2), [`pnp`]), local bundle
//! adjustment over a window of keyframes (its Equation (3), [`bundle`]) and the RGB-D
//! tracking that chains them ([`odometry`]).
#![warn(missing_docs)]

pub mod bow;
pub mod bundle;
pub mod camera;
pub mod image;
pub mod loop_closure;
pub mod matching;
pub mod odometry;
pub mod orb;
pub mod pnp;
pub mod residual;
