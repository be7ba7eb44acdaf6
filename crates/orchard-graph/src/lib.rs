//! Sparse pose-graph optimisation on SE(2)/SE(3) with 2D/3D landmarks, robust kernels and g2o
//! I/O.
//!
//! Least-squares formulation of G. Grisetti, R. Kümmerle, C. Stachniss, W. Burgard, "A tutorial
//! on graph-based SLAM" (IEEE ITS Magazine, 2010), with GTSAM's residual conventions (Dellaert &
//! Kaess, "Factor Graphs for Robot Perception", 2017) so optima compare with GTSAM's:
//! pose residuals are `e = log(z⁻¹·h(x))`, the cost is `½·Σ ρ(eᵀΩe)` (GTSAM's `graph.error`) and
//! `chi2 = Σ ρ(eᵀΩe)` is twice that.
//!
//! ```
//! use orchard_graph::{g2o, optimize, Params};
//! let text = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0.9 0.1 0.05\n\
//!             EDGE_SE2 0 1 1 0 0 100 0 0 100 0 1000\nFIX 0\n";
//! let mut file = g2o::parse_g2o(text, g2o::InitMode::File).unwrap();
//! let report = optimize(&mut file.graph, &Params::default()).unwrap();
//! assert!(report.final_chi2 < 1e-12);
//! ```
#![warn(missing_docs)]

pub mod chordal;
pub mod error;
pub mod factors;
pub mod g2o;
pub mod graph;
pub mod robust;
pub mod solver;

pub use chordal::chordal_initialise;
pub use error::{GraphError, Result};
pub use graph::{Factor, FactorKind, Graph, Variable};
pub use robust::RobustKernel;
pub use solver::marginals::marginal_covariances;
pub use solver::optimize::{optimize, Method, Params, Report, StopReason};
pub use solver::{cost, factor_chi2};
