//! Sparse Cholesky (LLᵀ) solve of the normal equations `H δ = b` with faer's supernodal /
//! simplicial factorisation and an approximate-minimum-degree (AMD) fill-reducing ordering.
//!
//! The sparsity pattern of `H` is fixed for a given graph, so the ordering and symbolic
//! factorisation are computed once ([`SparseCholesky::new`]) and only the numeric factorisation is
//! repeated each iteration ([`SparseCholesky::factor`]), with preallocated factor values and
//! workspace. See T. Davis, "Direct Methods for Sparse Linear Systems" (SIAM, 2006).

use crate::error::{GraphError, Result};
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::{LltParams, LltRegularization};
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, LltRef, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{Conj, MatMut, Par, Side, Spec};

/// A reusable sparse Cholesky factorisation for one fixed upper-triangular CSC pattern.
pub struct SparseCholesky {
    pattern: SymbolicSparseColMat<usize>,
    symbolic: SymbolicCholesky<usize>,
    l_values: Vec<f64>,
    mem: MemBuffer,
    factored: bool,
}

impl SparseCholesky {
    /// Symbolically factors the upper-triangular pattern `(col_ptr, row_idx)` of an `n × n`
    /// symmetric matrix, with a scalar AMD ordering when `reorder` is set (pass `false` when the
    /// pattern is already laid out in a fill-reducing order). Row indices must be sorted within
    /// each column.
    pub fn new(n: usize, col_ptr: Vec<usize>, row_idx: Vec<usize>, reorder: bool) -> Result<Self> {
        if col_ptr.len() != n + 1 || col_ptr.last().copied() != Some(row_idx.len()) {
            return Err(GraphError::Linear("inconsistent sparsity pattern".into()));
        }
        let pattern = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
        let symbolic = factorize_symbolic_cholesky(
            pattern.as_ref(),
            Side::Upper,
            if reorder {
                SymmetricOrdering::Amd
            } else {
                SymmetricOrdering::Identity
            },
            Default::default(),
        )
        .map_err(|e| GraphError::Linear(format!("symbolic factorisation failed: {e:?}")))?;
        let l_values = vec![0.0; symbolic.len_val()];
        let req = StackReq::any_of(&[
            symbolic
                .factorize_numeric_llt_scratch::<f64>(Par::Seq, Spec::<LltParams, f64>::default()),
            symbolic.solve_in_place_scratch::<f64>(1, Par::Seq),
        ]);
        let mem = MemBuffer::try_new(req)
            .map_err(|_| GraphError::Linear("out of memory for factorisation workspace".into()))?;
        Ok(Self {
            pattern,
            symbolic,
            l_values,
            mem,
            factored: false,
        })
    }

    /// Number of stored entries in the Cholesky factor (a measure of fill-in).
    pub fn factor_nnz(&self) -> usize {
        self.l_values.len()
    }

    /// Numerically factors the matrix with the given upper-triangular values (in pattern order).
    /// Fails when the matrix is not numerically positive definite.
    pub fn factor(&mut self, values: &[f64]) -> Result<()> {
        self.factored = false;
        if values.len() != self.pattern.row_idx().len() {
            return Err(GraphError::Linear(
                "value array does not match the pattern".into(),
            ));
        }
        let a = SparseColMatRef::new(self.pattern.as_ref(), values);
        let stack = MemStack::new(&mut self.mem);
        self.symbolic
            .factorize_numeric_llt(
                &mut self.l_values,
                a,
                Side::Upper,
                LltRegularization::default(),
                Par::Seq,
                stack,
                Spec::default(),
            )
            .map_err(|_| GraphError::Linear("system matrix is not positive definite".into()))?;
        self.factored = true;
        Ok(())
    }

    /// Solves `H x = rhs` in place using the last successful factorisation.
    pub fn solve_in_place(&mut self, rhs: &mut [f64]) -> Result<()> {
        if !self.factored {
            return Err(GraphError::Linear(
                "solve before a successful factorisation".into(),
            ));
        }
        let n = rhs.len();
        if n != self.symbolic.nrows() {
            return Err(GraphError::Linear(
                "right-hand side has the wrong size".into(),
            ));
        }
        let llt = LltRef::new(&self.symbolic, &self.l_values);
        let stack = MemStack::new(&mut self.mem);
        llt.solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(rhs, n, 1),
            Par::Seq,
            stack,
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_small_spd_system() {
        // H = [[4, 1, 0], [1, 3, 1], [0, 1, 2]] stored as upper triangle.
        let col_ptr = vec![0, 1, 3, 5];
        let row_idx = vec![0, 0, 1, 1, 2];
        let vals = vec![4.0, 1.0, 3.0, 1.0, 2.0];
        let mut s = SparseCholesky::new(3, col_ptr, row_idx, true).unwrap();
        s.factor(&vals).unwrap();
        let mut b = vec![1.0, 2.0, 3.0];
        s.solve_in_place(&mut b).unwrap();
        let h = nalgebra::Matrix3::new(4.0, 1.0, 0.0, 1.0, 3.0, 1.0, 0.0, 1.0, 2.0);
        let x = nalgebra::Vector3::from_column_slice(&b);
        assert!((h * x - nalgebra::Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-12);
    }

    #[test]
    fn rejects_indefinite() {
        let mut s = SparseCholesky::new(2, vec![0, 1, 3], vec![0, 0, 1], false).unwrap();
        assert!(s.factor(&[1.0, 2.0, 1.0]).is_err());
    }
}
