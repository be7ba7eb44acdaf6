//! Trajectory file formats read exactly like evo 1.38.1's `file_interface`.
//!
//! evo reads files with Python's `csv.reader` on a single-character delimiter after dropping the
//! lines that start with `#` (column 0 only) and a leading UTF-8 byte-order mark. Every row must
//! then have the same number of fields and every field must convert to a float the way Python's
//! `float()` does (surrounding whitespace and digit-separating underscores are accepted). This
//! module reproduces those rules; anything evo rejects is a [`EvalError::Parse`] naming the file
//! and the 1-based line.

mod euroc;
mod kitti;
mod tum;

pub use euroc::{parse_euroc, read_euroc};
pub use kitti::{parse_kitti, read_kitti};
pub use tum::{parse_tum, read_tum};

use std::path::{Path, PathBuf};

use crate::error::{EvalError, Result};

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

/// Reads a whole file as UTF-8 text.
pub(crate) fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|source| EvalError::Io { path: path.to_path_buf(), source })?;
    String::from_utf8(bytes).map_err(|e| EvalError::Parse {
        path: path.to_path_buf(),
        line: line_of_byte(&e.as_bytes()[..e.utf8_error().valid_up_to()]),
        message: "file is not valid UTF-8".into(),
    })
}

fn line_of_byte(prefix: &[u8]) -> usize {
    prefix.iter().filter(|&&b| b == b'\n').count() + 1
}

/// One data row: its 1-based line number and its fields (not yet converted).
pub(crate) struct Row<'a> {
    pub line: usize,
    pub fields: Vec<&'a str>,
}

/// Splits `text` into data rows like `csv.reader(delimiter=delim)` over the non-comment lines.
///
/// Line ends are `\n`, `\r\n` or `\r` (Python's universal newlines). A blank line is a row with
/// no fields, which later fails the equal-length check, as in evo.
pub(crate) fn split_rows(text: &str, delim: char) -> Vec<Row<'_>> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut rows = Vec::new();
    let mut line_no = 0;
    let mut rest = text;
    while !rest.is_empty() {
        line_no += 1;
        let (line, next) = match rest.find(['\n', '\r']) {
            Some(i) => {
                let skip = if rest[i..].starts_with("\r\n") { 2 } else { 1 };
                (&rest[..i], &rest[i + skip..])
            }
            None => (rest, ""),
        };
        rest = next;
        if line.starts_with('#') {
            continue;
        }
        let fields = if line.is_empty() { Vec::new() } else { line.split(delim).collect() };
        rows.push(Row { line: line_no, fields });
    }
    rows
}

/// Converts one field like Python's `float()` (as numpy's string-to-float cast does).
pub(crate) fn parse_float(field: &str) -> Option<f64> {
    let s = field.trim();
    if s.is_empty() {
        return None;
    }
    if s.contains('_') {
        let b = s.as_bytes();
        for (i, &c) in b.iter().enumerate() {
            if c == b'_' {
                let ok = i > 0 && i + 1 < b.len() && b[i - 1].is_ascii_digit() && b[i + 1].is_ascii_digit();
                if !ok {
                    return None;
                }
            }
        }
        return s.replace('_', "").parse().ok();
    }
    s.parse().ok()
}

/// Checks evo's shape rules and converts every row to `n`-or-more floats (`exact` demands `n`).
///
/// `what` describes the expected layout for the error message.
pub(crate) fn numeric_rows(
    path: &Path,
    text: &str,
    delim: char,
    n: usize,
    exact: bool,
    what: &str,
) -> Result<Vec<(usize, Vec<f64>)>> {
    let rows = split_rows(text, delim);
    let Some(first) = rows.first() else {
        return Err(EvalError::Empty { path: path.to_path_buf() });
    };
    let width = first.fields.len();
    let sep = if delim == ' ' { "single-space" } else { "comma" };
    let bad_width = if exact { width != n } else { width < n };
    if bad_width {
        return Err(parse_err(path, first.line, format!("expected {what} ({sep} separated), found {width} fields")));
    }
    let mut out = Vec::with_capacity(rows.len());
    for row in &rows {
        if row.fields.len() != width {
            return Err(parse_err(
                path,
                row.line,
                format!("expected {width} {sep} separated fields like the first row, found {}", row.fields.len()),
            ));
        }
        let mut vals = Vec::with_capacity(width);
        for (k, f) in row.fields.iter().enumerate() {
            match parse_float(f) {
                Some(v) => vals.push(v),
                None => {
                    return Err(parse_err(path, row.line, format!("field {} ({f:?}) is not a number", k + 1)));
                }
            }
        }
        out.push((row.line, vals));
    }
    Ok(out)
}

pub(crate) fn parse_err(path: &Path, line: usize, message: String) -> EvalError {
    EvalError::Parse { path: PathBuf::from(path), line, message }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comments_only_at_column_zero() {
        let rows = split_rows("# c\n1 2\n #x\n", ' ');
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].line, 2);
        assert_eq!(rows[1].fields, vec!["", "#x"]);
    }

    #[test]
    fn bom_and_line_endings() {
        let rows = split_rows("\u{feff}1 2\r\n3 4\r5 6", ' ');
        assert_eq!(rows.len(), 3);
        assert_eq!(rows[2].fields, vec!["5", "6"]);
    }

    #[test]
    fn blank_line_is_an_empty_row() {
        let rows = split_rows("1 2\n\n3 4\n", ' ');
        assert_eq!(rows.len(), 3);
        assert!(rows[1].fields.is_empty());
    }

    #[test]
    fn python_float_rules() {
        assert_eq!(parse_float("1_000.5"), Some(1000.5));
        assert_eq!(parse_float(" 2.5\t"), Some(2.5));
        assert_eq!(parse_float("1__0"), None);
        assert_eq!(parse_float("_1"), None);
        assert_eq!(parse_float(""), None);
        assert_eq!(parse_float("0x10"), None);
        assert!(parse_float("inf").unwrap().is_infinite());
        assert_eq!(parse_float(".5"), Some(0.5));
    }
}
