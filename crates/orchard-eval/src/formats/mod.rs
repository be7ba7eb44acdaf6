//! Trajectory file formats read exactly like evo 1.38.1's `file_interface`.
//!
//! evo reads files with Python's `csv.reader` on a single-character delimiter after dropping the
//! lines that start with `#` (column 0 only) and a leading UTF-8 byte-order mark. Every row must
//! then have the same number of fields and every field must convert to a float the way Python's
//! `float()` does (surrounding whitespace and digit-separating underscores are accepted). This
//! module reproduces those rules; anything evo rejects is a [`EvalError::Parse`] naming the file
//! and the 1-based line.

mod bag;
mod euroc;
mod kitti;
mod number;
mod rows;
mod tum;

pub use bag::{read_bag_topic, read_bag_topics};
pub use euroc::{parse_euroc, read_euroc};
pub use kitti::{parse_kitti, read_kitti};
pub use tum::{parse_tum, read_tum};

pub(crate) use rows::{numeric_rows, numeric_rows_file, RowSpec};

use std::path::{Path, PathBuf};

use crate::error::EvalError;

/// The supported text formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// `t tx ty tz qx qy qz qw`, space separated.
    Tum,
    /// 12 entries of a row-major 3x4 matrix per line, space separated, no timestamps.
    Kitti,
    /// EuRoC ground-truth CSV (`ns, x, y, z, qw, qx, qy, qz, …`); the estimate is TUM, as in evo.
    Euroc,
}

/// A row-count guess from the file size (`bytes_per_row` a short row), to size vectors once.
pub(crate) fn capacity_hint(path: &Path, bytes_per_row: u64) -> usize {
    std::fs::metadata(path).map_or(0, |m| (m.len() / bytes_per_row).min(1 << 26) as usize)
}

pub(crate) fn parse_err(path: &Path, line: usize, message: String) -> EvalError {
    EvalError::Parse {
        path: PathBuf::from(path),
        line,
        message,
    }
}
