//! Sparse nonlinear least-squares solvers: normal-equation assembly, sparse Cholesky with AMD
//! ordering, Gauss-Newton / Levenberg-Marquardt, and marginal covariances.

pub mod linear;
pub mod marginals;
pub mod optimize;
pub(crate) mod system;

pub use system::{cost, factor_chi2};
