//! Marginal covariances of chosen variables: blocks of `H⁻¹` at the current estimate, obtained
//! by sparse Cholesky solves against unit vectors (one solve per tangent dimension).
//!
//! Covariances are expressed in each variable's tangent space with right perturbations
//! (`x·exp(δ)`, `δ ~ N(0, Σ)`), as GTSAM's `Marginals` returns them. Fixed variables have zero
//! covariance. See Kaess & Dellaert, "Covariance recovery from a square root information matrix
//! for data association" (RAS 2009) for faster recovery schemes.

use super::linear::SparseCholesky;
use super::system::System;
use crate::error::{GraphError, Result};
use crate::graph::Graph;
use nalgebra::DMatrix;

/// Marginal covariance of each variable id in `ids` (robust kernels weigh factors as in the last
/// linearisation).
pub fn marginal_covariances(graph: &Graph, ids: &[u64]) -> Result<Vec<DMatrix<f64>>> {
    graph.check_connected()?;
    let mut sys = System::new(graph)?;
    sys.assemble(graph)?;
    let mut chol = SparseCholesky::new(sys.n, sys.col_ptr.clone(), sys.row_idx.clone(), false)?;
    chol.factor(&sys.h)?;
    let mut out = Vec::with_capacity(ids.len());
    let mut col = vec![0.0; sys.n];
    for &id in ids {
        let i = graph.index_of(id).ok_or_else(|| GraphError::BadVariable {
            context: format!("vertex {id}"),
            msg: "unknown vertex".into(),
        })?;
        let d = sys.dims[i];
        let off = sys.offset[i];
        let mut cov = DMatrix::zeros(d, d);
        if off != usize::MAX {
            for k in 0..d {
                col.iter_mut().for_each(|v| *v = 0.0);
                col[off + k] = 1.0;
                chol.solve_in_place(&mut col)?;
                for r in 0..d {
                    cov[(r, k)] = col[off + r];
                }
            }
        }
        out.push(cov);
    }
    Ok(out)
}
