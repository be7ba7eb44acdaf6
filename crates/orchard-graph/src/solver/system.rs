//! Assembly of the Gauss-Newton normal equations `H δ = b` (`H = Σ wJᵀΩJ`, `b = −Σ wJᵀΩe`)
//! directly into a fixed upper-triangular CSC pattern.
//!
//! The block pattern is derived once from the factor graph (one block per free variable, one
//! off-diagonal block per pair of variables sharing a factor); every factor gets precomputed
//! offsets into the value array, so re-assembly is a single pass over the factors with no
//! searching or allocation. Memory is linear in the number of variables and factors.

use crate::error::{GraphError, Result};
use crate::factors::{linearize, squared_error, Sink};
use crate::graph::{Factor, Graph};
use crate::robust::RobustKernel;
use nalgebra::{SMatrix, SVector};

const FIXED: usize = usize::MAX;

/// Per-factor offsets of its blocks within columns (see [`System::pos`]).
#[derive(Clone, Copy, Debug)]
struct Slots {
    a_diag: usize,
    b_diag: usize,
    off: usize,
}

/// Normal equations of a graph in a fixed sparse pattern.
pub(crate) struct System {
    /// Scalar dimension (sum of free-variable dimensions).
    pub n: usize,
    /// Scalar offset of each variable (`usize::MAX` when fixed).
    pub offset: Vec<usize>,
    /// Position of each variable in the elimination order (`usize::MAX` when fixed).
    pub rank: Vec<usize>,
    /// Tangent dimension of each variable.
    pub dims: Vec<usize>,
    /// CSC column pointers of the upper triangle.
    pub col_ptr: Vec<usize>,
    /// CSC row indices of the upper triangle (sorted per column).
    pub row_idx: Vec<usize>,
    /// Position of each diagonal entry in `h`.
    pub diag_pos: Vec<usize>,
    slots: Vec<Slots>,
    /// Upper-triangular values of `H`.
    pub h: Vec<f64>,
    /// Right-hand side `b`.
    pub b: Vec<f64>,
}

impl System {
    /// Builds the block pattern for `graph`, laid out in a fill-reducing order (AMD on the
    /// variable graph, so whole blocks stay contiguous); fails when no variable is free.
    pub fn new(graph: &Graph) -> Result<Self> {
        let nv = graph.len();
        let dims: Vec<usize> = graph.values().iter().map(|v| v.dim()).collect();
        // Free variables get consecutive block numbers; fixed ones none.
        let mut block = vec![FIXED; nv];
        let mut free: Vec<usize> = Vec::new();
        for (i, b) in block.iter_mut().enumerate() {
            if !graph.fixed()[i] {
                *b = free.len();
                free.push(i);
            }
        }
        if free.is_empty() {
            return Err(GraphError::Empty("every variable is fixed".into()));
        }
        let nb = free.len();
        let mut pairs: Vec<(usize, usize)> = Vec::with_capacity(graph.factors().len());
        for f in graph.factors() {
            if let (a, Some(b)) = f.kind.vars() {
                if block[a] != FIXED && block[b] != FIXED {
                    pairs.push((block[a], block[b]));
                }
            }
        }
        let rank_of_block = block_amd(nb, &pairs)?;
        // rank[i]: position of variable i in the elimination order.
        let mut rank = vec![FIXED; nv];
        let mut var_at = vec![0; nb];
        for (bk, &var) in free.iter().enumerate() {
            rank[var] = rank_of_block[bk];
            var_at[rank_of_block[bk]] = var;
        }
        let mut offset = vec![FIXED; nv];
        let mut n = 0;
        for &var in &var_at {
            offset[var] = n;
            n += dims[var];
        }
        // Neighbours earlier in the order, by rank, per rank.
        let mut nbrs: Vec<Vec<usize>> = vec![Vec::new(); nb];
        for &(a, b) in &pairs {
            let (ra, rb) = (rank_of_block[a], rank_of_block[b]);
            let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
            nbrs[hi].push(lo);
        }
        let mut prefix: Vec<Vec<usize>> = Vec::with_capacity(nb);
        for list in nbrs.iter_mut() {
            list.sort_unstable();
            list.dedup();
            let mut acc = 0;
            let mut p = Vec::with_capacity(list.len() + 1);
            for &r in list.iter() {
                p.push(acc);
                acc += dims[var_at[r]];
            }
            p.push(acc);
            prefix.push(p);
        }
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::new();
        let mut diag_pos = Vec::with_capacity(n);
        col_ptr.push(0);
        for (r, &j) in var_at.iter().enumerate() {
            for c in 0..dims[j] {
                for &lo in &nbrs[r] {
                    let i = var_at[lo];
                    row_idx.extend(offset[i]..offset[i] + dims[i]);
                }
                row_idx.extend(offset[j]..=offset[j] + c);
                diag_pos.push(row_idx.len() - 1);
                col_ptr.push(row_idx.len());
            }
        }
        let diag_base = |v: usize| prefix[rank[v]].last().copied().unwrap_or(0);
        let mut slots = Vec::with_capacity(graph.factors().len());
        for f in graph.factors() {
            let (a, b) = f.kind.vars();
            let a_diag = if offset[a] != FIXED {
                diag_base(a)
            } else {
                FIXED
            };
            let (b_diag, off) = match b {
                Some(b) if offset[b] != FIXED => {
                    let off = if offset[a] != FIXED {
                        let (lo, hi) = if rank[a] < rank[b] {
                            (rank[a], rank[b])
                        } else {
                            (rank[b], rank[a])
                        };
                        match nbrs[hi].binary_search(&lo) {
                            Ok(k) => prefix[hi][k],
                            Err(_) => {
                                return Err(GraphError::Linear("internal pattern error".into()))
                            }
                        }
                    } else {
                        FIXED
                    };
                    (diag_base(b), off)
                }
                _ => (FIXED, FIXED),
            };
            slots.push(Slots {
                a_diag,
                b_diag,
                off,
            });
        }
        let nnz = row_idx.len();
        Ok(Self {
            n,
            offset,
            rank,
            dims,
            col_ptr,
            row_idx,
            diag_pos,
            slots,
            h: vec![0.0; nnz],
            b: vec![0.0; n],
        })
    }

    /// Re-assembles `H` and `b` at the graph's current estimate; returns the cost of the
    /// linearised model at δ = 0, `½·Σ w·s` (equal to the nonlinear cost without kernels).
    pub fn assemble(&mut self, graph: &Graph) -> Result<f64> {
        self.h.iter_mut().for_each(|v| *v = 0.0);
        self.b.iter_mut().for_each(|v| *v = 0.0);
        let mut lin_cost = 0.0;
        for (k, f) in graph.factors().iter().enumerate() {
            let (a, b) = f.kind.vars();
            let mut sink = Assembler {
                col_ptr: &self.col_ptr,
                h: &mut self.h,
                rhs: &mut self.b,
                oa: self.offset[a],
                ob: b.map_or(FIXED, |b| self.offset[b]),
                a_first: b.is_none_or(|b| self.rank[a] < self.rank[b]),
                slots: self.slots[k],
                kernel: f.kernel,
                lin_cost: 0.0,
            };
            if !linearize(&f.kind, graph.values(), &mut sink) {
                return Err(GraphError::BadVariable {
                    context: format!("factor {k}"),
                    msg: "variable types changed".into(),
                });
            }
            lin_cost += sink.lin_cost;
        }
        if !lin_cost.is_finite() || self.h.iter().any(|v| !v.is_finite()) {
            return Err(GraphError::NonFinite {
                context: "linearisation".into(),
            });
        }
        Ok(lin_cost)
    }

    /// `xᵀHx` with the stored (undamped) upper triangle.
    pub fn quadratic_form(&self, x: &[f64]) -> f64 {
        let mut acc = 0.0;
        for c in 0..self.n {
            for p in self.col_ptr[c]..self.col_ptr[c + 1] {
                let r = self.row_idx[p];
                let v = self.h[p] * x[r] * x[c];
                acc += if r == c { v } else { 2.0 * v };
            }
        }
        acc
    }
}

/// Approximate-minimum-degree order of the `nb` blocks connected by `pairs`; returns the rank
/// (elimination position) of each block.
fn block_amd(nb: usize, pairs: &[(usize, usize)]) -> Result<Vec<usize>> {
    use faer::dyn_stack::MemBuffer;
    use faer::sparse::linalg::amd;
    let (pattern, nnz) = upper_block_pattern(nb, pairs);
    let mut mem = MemBuffer::try_new(amd::order_scratch::<usize>(nb, nnz))
        .map_err(|_| GraphError::Linear("out of memory for the ordering".into()))?;
    block_amd_in(&pattern, &mut mem)
}

/// The upper-triangular block pattern (with the diagonal) of `nb` blocks connected by
/// `pairs`, each column sorted and deduplicated, and its number of entries.
fn upper_block_pattern(
    nb: usize,
    pairs: &[(usize, usize)],
) -> (faer::sparse::SymbolicSparseColMat<usize>, usize) {
    let mut cols: Vec<Vec<usize>> = vec![Vec::new(); nb];
    for &(a, b) in pairs {
        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
        cols[hi].push(lo);
    }
    let mut col_ptr = Vec::with_capacity(nb + 1);
    let mut row_idx = Vec::with_capacity(pairs.len() + nb);
    col_ptr.push(0);
    for (j, c) in cols.iter_mut().enumerate() {
        c.sort_unstable();
        c.dedup();
        row_idx.extend_from_slice(c);
        row_idx.push(j);
        col_ptr.push(row_idx.len());
    }
    let nnz = row_idx.len();
    (
        faer::sparse::SymbolicSparseColMat::new_checked(nb, nb, col_ptr, None, row_idx),
        nnz,
    )
}

/// [`block_amd`] with its scratch memory given. faer before 0.24 read this memory before
/// writing it and, on some landmark-graph patterns, panicked on what it found there; the
/// ranks returned are checked to be a permutation all the same, and the natural order is
/// used if they are not (any order gives the same solution, only the fill differs).
fn block_amd_in(
    pattern: &faer::sparse::SymbolicSparseColMat<usize>,
    mem: &mut faer::dyn_stack::MemBuffer,
) -> Result<Vec<usize>> {
    use faer::sparse::linalg::amd;
    let nb = pattern.ncols();
    let mut fwd = vec![0usize; nb];
    let mut inv = vec![0usize; nb];
    amd::order(
        &mut fwd,
        &mut inv,
        pattern.as_ref(),
        amd::Control::default(),
        faer::dyn_stack::MemStack::new(mem),
    )
    .map_err(|e| GraphError::Linear(format!("ordering failed: {e:?}")))?;
    let mut seen = vec![false; nb];
    let is_permutation = inv
        .iter()
        .all(|&r| r < nb && !std::mem::replace(&mut seen[r], true));
    Ok(if is_permutation {
        inv
    } else {
        (0..nb).collect()
    })
}

/// Nonlinear cost `½·Σ ρ(eᵀΩe)` (GTSAM's `graph.error`) of the graph at its current estimate.
pub fn cost(graph: &Graph) -> f64 {
    graph
        .factors()
        .iter()
        .map(|f| 0.5 * factor_chi2(f, graph))
        .sum()
}

/// Robustified squared error `ρ(eᵀΩe)` of one factor (`eᵀΩe` without a kernel); NaN on a type
/// mismatch.
pub fn factor_chi2(f: &Factor, graph: &Graph) -> f64 {
    let s = squared_error(&f.kind, graph.values()).unwrap_or(f64::NAN);
    match f.kernel {
        Some(k) => k.rho(s),
        None => s,
    }
}

struct Assembler<'a> {
    col_ptr: &'a [usize],
    h: &'a mut [f64],
    rhs: &'a mut [f64],
    oa: usize,
    ob: usize,
    a_first: bool,
    slots: Slots,
    kernel: Option<RobustKernel>,
    lin_cost: f64,
}

impl Assembler<'_> {
    fn weight<const R: usize>(&mut self, e: &SVector<f64, R>, info: &SMatrix<f64, R, R>) -> f64 {
        let s = (e.transpose() * info * e)[(0, 0)];
        let w = self.kernel.map_or(1.0, |k| k.weight(s));
        self.lin_cost += 0.5 * w * s;
        w
    }

    fn add_diag<const D: usize>(
        &mut self,
        off: usize,
        base: usize,
        m: &SMatrix<f64, D, D>,
        g: &SVector<f64, D>,
    ) {
        for c in 0..D {
            let p = self.col_ptr[off + c] + base;
            for r in 0..=c {
                self.h[p + r] += m[(r, c)];
            }
            self.rhs[off + c] -= g[c];
        }
    }
}

impl Sink for Assembler<'_> {
    fn unary<const R: usize, const D: usize>(
        &mut self,
        e: &SVector<f64, R>,
        j: &SMatrix<f64, R, D>,
        info: &SMatrix<f64, R, R>,
    ) {
        if self.oa == FIXED {
            return;
        }
        let w = self.weight(e, info);
        let jto = j.transpose() * (info * w);
        let hm = jto * j;
        let g = jto * e;
        self.add_diag(self.oa, self.slots.a_diag, &hm, &g);
    }

    fn binary<const R: usize, const D1: usize, const D2: usize>(
        &mut self,
        e: &SVector<f64, R>,
        j1: &SMatrix<f64, R, D1>,
        j2: &SMatrix<f64, R, D2>,
        info: &SMatrix<f64, R, R>,
    ) {
        if self.oa == FIXED && self.ob == FIXED {
            return;
        }
        let w = self.weight(e, info);
        let wi = info * w;
        let j1o = j1.transpose() * wi;
        let j2o = j2.transpose() * wi;
        if self.oa != FIXED {
            let (h11, g1) = (j1o * j1, j1o * e);
            self.add_diag(self.oa, self.slots.a_diag, &h11, &g1);
        }
        if self.ob != FIXED {
            let (h22, g2) = (j2o * j2, j2o * e);
            self.add_diag(self.ob, self.slots.b_diag, &h22, &g2);
        }
        if self.oa != FIXED && self.ob != FIXED {
            let h12 = j1o * j2;
            let base = self.slots.off;
            if self.a_first {
                for c in 0..D2 {
                    let p = self.col_ptr[self.ob + c] + base;
                    for r in 0..D1 {
                        self.h[p + r] += h12[(r, c)];
                    }
                }
            } else {
                for c in 0..D1 {
                    let p = self.col_ptr[self.oa + c] + base;
                    for r in 0..D2 {
                        self.h[p + r] += h12[(c, r)];
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The block pattern of a landmark graph (307 blocks) on which faer 0.22's AMD panicked
    /// when its scratch memory held leftovers, as it does after earlier allocations.
    fn landmark_graph_pattern() -> (usize, Vec<(usize, usize)>) {
        let text = include_str!("../../tests/data/amd_pattern_307.txt");
        let mut lines = text.lines();
        let nb = lines.next().unwrap().parse().unwrap();
        let pairs = lines
            .map(|l| {
                let mut it = l.split(' ').map(|v| v.parse::<usize>().unwrap());
                (it.next().unwrap(), it.next().unwrap())
            })
            .collect();
        (nb, pairs)
    }

    #[test]
    fn the_ordering_is_a_permutation_whatever_its_scratch_memory_held() {
        let (nb, pairs) = landmark_graph_pattern();
        let (pattern, nnz) = upper_block_pattern(nb, &pairs);
        let mut orders = Vec::new();
        for leftover in [0u8, 0xCD, 0xFF] {
            let mut mem = faer::dyn_stack::MemBuffer::new(
                faer::sparse::linalg::amd::order_scratch::<usize>(nb, nnz),
            );
            for b in mem.iter_mut() {
                *b = std::mem::MaybeUninit::new(leftover);
            }
            let rank = block_amd_in(&pattern, &mut mem).unwrap();
            let mut sorted = rank.clone();
            sorted.sort_unstable();
            assert_eq!(
                sorted,
                (0..nb).collect::<Vec<_>>(),
                "leftover {leftover:#x}"
            );
            orders.push(rank);
        }
        // The memory's contents do not change the order, and it is not the natural one.
        assert!(orders.windows(2).all(|w| w[0] == w[1]));
        assert_ne!(orders[0], (0..nb).collect::<Vec<_>>());
    }
}
