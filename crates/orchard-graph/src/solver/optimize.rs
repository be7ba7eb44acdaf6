//! Gauss-Newton and Levenberg-Marquardt on the sparse normal equations, with GTSAM's stopping
//! rules and damping schedule so that results compare iteration for iteration.
//!
//! Cost convention: `cost = ½·Σ ρ(eᵀΩe)` (GTSAM's `NonlinearFactorGraph::error`); reported
//! `chi2 = 2·cost = Σ eᵀΩe`. Tolerances apply to `cost`, as in GTSAM's
//! `NonlinearOptimizerParams`. Levenberg-Marquardt adds `λ·I` to `H` (GTSAM's default, without
//! diagonal damping), accepts a step when the gain ratio exceeds `min_model_fidelity`, divides or
//! multiplies `λ` by a fixed factor, and gives up when `λ` reaches its upper bound
//! (K. Madsen, H. B. Nielsen, O. Tingleff, "Methods for Non-Linear Least Squares Problems", 2004).

use super::linear::SparseCholesky;
use super::system::{cost, System};
use crate::error::{GraphError, Result};
use crate::graph::Graph;
use std::time::Instant;

/// Optimisation method.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Undamped Gauss-Newton.
    GaussNewton,
    /// Levenberg-Marquardt.
    LevenbergMarquardt,
}

/// Optimiser parameters; defaults equal GTSAM's `LevenbergMarquardtParams`.
#[derive(Debug, Clone)]
pub struct Params {
    /// Method.
    pub method: Method,
    /// Maximum number of (accepted) iterations; 0 evaluates the initial estimate only.
    pub max_iterations: usize,
    /// Stop when `(cost_old − cost_new)/cost_old ≤ relative_tol`.
    pub relative_tol: f64,
    /// Stop when `cost_old − cost_new ≤ absolute_tol`.
    pub absolute_tol: f64,
    /// Stop when `cost ≤ error_tol`.
    pub error_tol: f64,
    /// Initial damping.
    pub lambda_initial: f64,
    /// Damping multiplier.
    pub lambda_factor: f64,
    /// Give up when damping reaches this value.
    pub lambda_upper: f64,
    /// Damping floor.
    pub lambda_lower: f64,
    /// Minimum ratio of actual to predicted cost decrease to accept a step.
    pub min_model_fidelity: f64,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            method: Method::LevenbergMarquardt,
            max_iterations: 100,
            relative_tol: 1e-5,
            absolute_tol: 1e-5,
            error_tol: 0.0,
            lambda_initial: 1e-5,
            lambda_factor: 10.0,
            lambda_upper: 1e5,
            lambda_lower: 0.0,
            min_model_fidelity: 1e-3,
        }
    }
}

/// Why an optimisation stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// Relative cost decrease below tolerance.
    RelativeDecrease,
    /// Absolute cost decrease below tolerance.
    AbsoluteDecrease,
    /// Cost below the error threshold.
    ErrorThreshold,
    /// Iteration limit reached.
    MaxIterations,
    /// Levenberg-Marquardt could not decrease the cost before λ hit its upper bound.
    LambdaUpperBound,
    /// Gauss-Newton step increased the cost (the previous estimate is kept).
    ErrorIncreased,
    /// The normal equations could not be factored (singular / indefinite).
    LinearSolveFailed,
    /// The cost became NaN or infinite (the previous estimate is kept).
    NonFinite,
}

impl StopReason {
    /// Whether this reason counts as convergence.
    pub fn converged(self) -> bool {
        matches!(
            self,
            Self::RelativeDecrease | Self::AbsoluteDecrease | Self::ErrorThreshold
        )
    }

    /// Short snake-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::RelativeDecrease => "relative_decrease",
            Self::AbsoluteDecrease => "absolute_decrease",
            Self::ErrorThreshold => "error_threshold",
            Self::MaxIterations => "max_iterations",
            Self::LambdaUpperBound => "lambda_upper_bound",
            Self::ErrorIncreased => "error_increased",
            Self::LinearSolveFailed => "linear_solve_failed",
            Self::NonFinite => "non_finite",
        }
    }
}

/// Outcome of an optimisation; the graph holds the final estimate.
#[derive(Debug, Clone)]
pub struct Report {
    /// `Σ ρ(eᵀΩe)` at the start.
    pub initial_chi2: f64,
    /// `Σ ρ(eᵀΩe)` at the end.
    pub final_chi2: f64,
    /// Accepted iterations.
    pub iterations: usize,
    /// Linear solves (including rejected LM trials).
    pub linear_solves: usize,
    /// Wall time of the optimisation (setup, ordering and iterations).
    pub seconds: f64,
    /// Why it stopped.
    pub stop_reason: StopReason,
    /// Final λ (Levenberg-Marquardt).
    pub lambda: f64,
    /// Non-zeros of the Cholesky factor.
    pub factor_nnz: usize,
}

impl Report {
    /// Whether the stopping rule was a convergence criterion.
    pub fn converged(&self) -> bool {
        self.stop_reason.converged()
    }
}

/// GTSAM's `checkConvergence`.
fn check_convergence(p: &Params, old: f64, new: f64) -> Option<StopReason> {
    if new <= p.error_tol {
        return Some(StopReason::ErrorThreshold);
    }
    let abs = old - new;
    if abs / old <= p.relative_tol {
        return Some(StopReason::RelativeDecrease);
    }
    if abs <= p.absolute_tol {
        return Some(StopReason::AbsoluteDecrease);
    }
    None
}

/// Optimises `graph` in place (fixed variables are held constant) and reports.
///
/// The graph must be anchored (fixed variables or priors; see [`Graph::anchor_if_needed`]) and
/// connected ([`Graph::check_connected`] is run first). On an early stop the graph keeps its last
/// accepted estimate and the report says why.
pub fn optimize(graph: &mut Graph, params: &Params) -> Result<Report> {
    let t0 = Instant::now();
    if graph.factors().is_empty() {
        return Err(GraphError::Empty("graph has no factors".into()));
    }
    graph.check_connected()?;
    let mut sys = System::new(graph)?;
    let mut chol = SparseCholesky::new(sys.n, sys.col_ptr.clone(), sys.row_idx.clone(), false)?;
    let initial = cost(graph);
    if !initial.is_finite() {
        return Err(GraphError::NonFinite {
            context: "initial error".into(),
        });
    }
    let mut current = initial;
    let mut lambda = params.lambda_initial;
    let mut iterations = 0;
    let mut solves = 0;
    let mut delta = vec![0.0; sys.n];
    let mut damped = vec![0.0; sys.h.len()];
    let mut backup = graph.values().to_vec();
    let stop = if current <= params.error_tol {
        StopReason::ErrorThreshold
    } else if params.max_iterations == 0 {
        StopReason::MaxIterations
    } else {
        loop {
            let old = current;
            let lin0 = sys.assemble(graph)?;
            backup.clone_from_slice(graph.values());
            let step = match params.method {
                Method::GaussNewton => {
                    solves += 1;
                    if chol.factor(&sys.h).is_err() {
                        break StopReason::LinearSolveFailed;
                    }
                    delta.copy_from_slice(&sys.b);
                    chol.solve_in_place(&mut delta)?;
                    apply(graph, &sys, &delta);
                    let new = cost(graph);
                    if !new.is_finite() {
                        graph.set_values(backup.clone())?;
                        break StopReason::NonFinite;
                    }
                    if new > old {
                        graph.set_values(backup.clone())?;
                        break StopReason::ErrorIncreased;
                    }
                    current = new;
                    iterations += 1;
                    None
                }
                Method::LevenbergMarquardt => {
                    // Inner loop over λ (GTSAM's tryLambda).
                    loop {
                        damped.copy_from_slice(&sys.h);
                        for &p in &sys.diag_pos {
                            damped[p] += lambda;
                        }
                        solves += 1;
                        let mut success = false;
                        let mut stop_searching = false;
                        if chol.factor(&damped).is_ok() {
                            delta.copy_from_slice(&sys.b);
                            chol.solve_in_place(&mut delta)?;
                            let db: f64 = delta.iter().zip(&sys.b).map(|(d, b)| d * b).sum();
                            let lin_change = db - 0.5 * sys.quadratic_form(&delta);
                            if lin_change >= 0.0 {
                                apply(graph, &sys, &delta);
                                let mut new = cost(graph);
                                if !new.is_finite() {
                                    new = f64::INFINITY;
                                }
                                let change = old - new;
                                if lin_change > f64::EPSILON * lin0 {
                                    let fidelity = change / lin_change;
                                    success = fidelity > params.min_model_fidelity;
                                } else {
                                    success = true;
                                }
                                if change.abs() < params.relative_tol * old {
                                    stop_searching = true;
                                }
                                if success {
                                    current = new;
                                } else {
                                    graph.set_values(backup.clone())?;
                                }
                            }
                        }
                        if success {
                            lambda = (lambda / params.lambda_factor).max(params.lambda_lower);
                            iterations += 1;
                            break None;
                        } else if !stop_searching {
                            lambda *= params.lambda_factor;
                            if lambda >= params.lambda_upper {
                                break Some(StopReason::LambdaUpperBound);
                            }
                        } else {
                            break Some(StopReason::RelativeDecrease);
                        }
                    }
                }
            };
            if let Some(reason) = step {
                // No accepted step: cost unchanged. GTSAM treats this as converged (zero
                // decrease); we keep the precise reason.
                break reason;
            }
            if let Some(reason) = check_convergence(params, old, current) {
                break reason;
            }
            if iterations >= params.max_iterations {
                break StopReason::MaxIterations;
            }
        }
    };
    Ok(Report {
        initial_chi2: 2.0 * initial,
        final_chi2: 2.0 * current,
        iterations,
        linear_solves: solves,
        seconds: t0.elapsed().as_secs_f64(),
        stop_reason: stop,
        lambda,
        factor_nnz: chol.factor_nnz(),
    })
}

/// Retracts every free variable by its slice of `delta`.
fn apply(graph: &mut Graph, sys: &System, delta: &[f64]) {
    for (i, v) in graph.values_mut().iter_mut().enumerate() {
        let off = sys.offset[i];
        if off != usize::MAX {
            v.retract(&delta[off..off + sys.dims[i]]);
        }
    }
}
