//! Errors of world loading and validation; each names the key and what was expected.

use std::path::PathBuf;

/// Why a world could not be loaded or built.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// The file could not be read.
    #[error("cannot read world file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The TOML did not parse or did not match the schema (unknown key, wrong type).
    #[error("{origin}: {message}")]
    Parse {
        /// File path or built-in name.
        origin: String,
        /// The parser's message, with line, column and key.
        message: String,
    },
    /// A value is out of range or contradicts another.
    #[error("invalid world: key `{key}` expected {expected}, got {got}")]
    Invalid {
        /// Dotted key, e.g. `block.row_spacing_m`.
        key: String,
        /// What would be accepted.
        expected: String,
        /// What was given.
        got: String,
    },
    /// Neither a built-in name nor an existing file.
    #[error("unknown world {name:?}: not a built-in ({builtins}) and no such file")]
    Unknown {
        /// What was asked for.
        name: String,
        /// The built-in names.
        builtins: String,
    },
}

impl WorldError {
    /// An [`WorldError::Invalid`] from its parts.
    pub fn invalid(
        key: impl Into<String>,
        expected: impl Into<String>,
        got: impl Into<String>,
    ) -> Self {
        WorldError::Invalid {
            key: key.into(),
            expected: expected.into(),
            got: got.into(),
        }
    }
}
