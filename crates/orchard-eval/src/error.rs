//! Typed errors of trajectory evaluation.
//!
//! Every failure that evo 1.38.1 reports as an exception is an [`EvalError`] here, with the file
//! and line where that applies, so callers never see a panic on bad input.

use std::path::PathBuf;

/// Errors raised while loading, associating, aligning or evaluating trajectories.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The file could not be read.
    #[error("{path}: cannot read file")]
    Io {
        /// File that failed.
        path: PathBuf,
        /// Underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A row of a trajectory file is malformed.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// File being parsed.
        path: PathBuf,
        /// 1-based line number in the file.
        line: usize,
        /// What is wrong with the row.
        message: String,
    },
    /// The file holds no poses at all.
    #[error("{path}: no poses in file")]
    Empty {
        /// File being parsed.
        path: PathBuf,
    },
    /// No timestamp of the shorter trajectory matched one of the longer.
    #[error(
        "found no matching timestamps between reference and estimate with max. time diff \
         {max_diff} (s) and time offset {offset} (s)"
    )]
    NoMatches {
        /// Association tolerance in seconds.
        max_diff: f64,
        /// Offset added to the estimate's stamps, seconds.
        offset: f64,
    },
    /// Trajectories without timestamps must have equally many poses.
    #[error("trajectories must have the same number of poses (reference {reference}, estimate {estimate})")]
    LengthMismatch {
        /// Poses in the reference.
        reference: usize,
        /// Poses in the estimate.
        estimate: usize,
    },
    /// Umeyama alignment is not possible.
    #[error("degenerate covariance rank, Umeyama alignment is not possible{detail}")]
    Degenerate {
        /// Extra context, may be empty.
        detail: String,
    },
    /// A rotation matrix failed evo's SO(3) validity check.
    #[error("{what}: matrix is not a valid SO(3) group element")]
    NotSo3 {
        /// Which pose or pair produced the matrix.
        what: String,
    },
    /// Inconsistent or out-of-range options.
    #[error("{0}")]
    InvalidOption(String),
    /// The RPE pair selection produced no pairs.
    #[error(
        "delta = {delta} ({unit}) produced an empty index list - try lower values or a less \
         strict tolerance"
    )]
    NoPairs {
        /// The requested delta.
        delta: f64,
        /// Its unit, spelt as evo does.
        unit: &'static str,
    },
    /// A bag could not be read or a topic is unusable.
    #[error("{path}: {message}")]
    Bag {
        /// The bag file.
        path: PathBuf,
        /// What went wrong (topic, type, decoding).
        message: String,
    },
    /// Writing a plot failed.
    #[error("plot {path}: {message}")]
    Plot {
        /// Output file.
        path: PathBuf,
        /// Backend message.
        message: String,
    },
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, EvalError>;
