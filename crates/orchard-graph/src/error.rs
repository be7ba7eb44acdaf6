//! Typed errors of the pose-graph crate: g2o parse errors (with 1-based line numbers), invalid
//! information matrices, non-finite values, unanchored or disconnected graphs and linear-solver
//! failures.

use thiserror::Error;

/// Errors returned by graph construction, g2o I/O and the optimisers.
#[derive(Debug, Error)]
pub enum GraphError {
    /// A g2o line could not be parsed.
    #[error("line {line}: {msg}")]
    Parse {
        /// 1-based line number in the input.
        line: usize,
        /// What was wrong.
        msg: String,
    },
    /// An information matrix is not symmetric positive definite.
    #[error("{context}: information matrix is not positive definite")]
    NotPositiveDefinite {
        /// Where the matrix came from (e.g. `line 12` or `factor 3`).
        context: String,
    },
    /// A value is NaN or infinite.
    #[error("{context}: non-finite value")]
    NonFinite {
        /// Where the value came from.
        context: String,
    },
    /// A factor refers to a variable that does not exist, or has the wrong type.
    #[error("{context}: {msg}")]
    BadVariable {
        /// Where the reference came from.
        context: String,
        /// What was wrong.
        msg: String,
    },
    /// Some variables are not connected (through factors) to any anchored variable.
    #[error("graph is disconnected: {unanchored} variable(s) in {components} component(s) are not connected to an anchored variable (e.g. vertex {example})")]
    Disconnected {
        /// Number of variables without a path to an anchor.
        unanchored: usize,
        /// Number of such components.
        components: usize,
        /// One vertex id among them.
        example: u64,
    },
    /// The graph has no free variables or no factors.
    #[error("empty problem: {0}")]
    Empty(String),
    /// The sparse linear solver failed.
    #[error("linear solver: {0}")]
    Linear(String),
    /// I/O failure.
    #[error("{path}: {source}")]
    Io {
        /// File involved.
        path: String,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, GraphError>;
