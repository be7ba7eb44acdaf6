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

/// Mantissas are accumulated only while below this bound (no u64 overflow, > 2⁵³).
const FAST_LIMIT: u64 = 1 << 60;

/// Powers of ten that are exact in f64.
const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19,
    1e20, 1e21, 1e22,
];

/// Whether a field is plain ASCII digits, sign, point and exponent (no whitespace/underscores),
/// in which case Rust's parser decides exactly like Python's.
fn is_plain(s: &[u8]) -> bool {
    !s.is_empty() && s.iter().all(|&c| c.is_ascii_digit() || matches!(c, b'.' | b'-' | b'+' | b'e' | b'E'))
}

/// Checks evo's shape rules and converts every row to `n`-or-more floats (`exact` demands `n`),
/// handing each row to `on_row`; returns the number of rows.
///
/// `what` describes the expected layout for the error message.
pub(crate) fn numeric_rows(
    path: &Path,
    text: &str,
    delim: char,
    n: usize,
    exact: bool,
    what: &str,
    mut on_row: impl FnMut(&[f64]),
) -> Result<usize> {
    let normalised;
    let mut text = text.strip_prefix('\u{feff}').unwrap_or(text);
    if text.as_bytes().contains(&b'\r') {
        normalised = text.replace("\r\n", "\n").replace('\r', "\n");
        text = &normalised;
    }
    let sep = if delim == ' ' { "single-space" } else { "comma" };
    let d = delim as u8;
    let mut width: Option<usize> = None;
    let mut values = Vec::with_capacity(32);
    let mut rows = 0;
    let bytes = text.as_bytes();
    let mut pos = 0;
    let mut line_no = 0;
    while pos < bytes.len() {
        line_no += 1;
        let end = text[pos..].find('\n').map_or(bytes.len(), |i| pos + i);
        let line = &bytes[pos..end];
        pos = end + 1;
        if line.first() == Some(&b'#') {
            continue;
        }
        // Parse while splitting; shape errors take precedence over number errors, as in evo.
        let mut count = 0;
        let mut bad_field = None;
        values.clear();
        if !line.is_empty() {
            let mut i = 0;
            loop {
                // One pass per field: find its end and accumulate Clinger's fast path.
                let start = i;
                let (mut m, mut frac, mut dot, mut any, mut fast) = (0u64, 0usize, false, false, true);
                let mut neg = false;
                while i < line.len() && line[i] != d {
                    let c = line[i];
                    if c.is_ascii_digit() {
                        if m < FAST_LIMIT {
                            m = m * 10 + u64::from(c - b'0');
                        } else {
                            fast = false;
                        }
                        any = true;
                        frac += usize::from(dot);
                    } else if c == b'.' && !dot {
                        dot = true;
                    } else if i == start && (c == b'-' || c == b'+') {
                        neg = c == b'-';
                    } else {
                        fast = false;
                    }
                    i += 1;
                }
                let field = &line[start..i];
                count += 1;
                if bad_field.is_none() {
                    let v = if fast && any && m <= 1 << 53 && frac < POW10.len() {
                        let v = m as f64 / POW10[frac];
                        Some(if neg { -v } else { v })
                    } else {
                        std::str::from_utf8(field)
                            .ok()
                            .and_then(|f| if is_plain(field) { f.parse().ok() } else { parse_float(f) })
                    };
                    match v {
                        Some(v) => values.push(v),
                        None => bad_field = Some((count, field)),
                    }
                }
                if i >= line.len() {
                    break;
                }
                i += 1; // skip the delimiter; a trailing one yields a final empty field
                if i == line.len() {
                    count += 1;
                    if bad_field.is_none() {
                        bad_field = Some((count, &line[i..]));
                    }
                    break;
                }
            }
        }
        match width {
            None => {
                let bad = if exact { count != n } else { count < n };
                if bad {
                    return Err(parse_err(path, line_no, format!("expected {what} ({sep} separated), found {count} fields")));
                }
                width = Some(count);
            }
            Some(w) if w != count => {
                return Err(parse_err(
                    path,
                    line_no,
                    format!("expected {w} {sep} separated fields like the first row, found {count}"),
                ));
            }
            Some(_) => {}
        }
        if let Some((k, field)) = bad_field {
            let field = String::from_utf8_lossy(field);
            return Err(parse_err(path, line_no, format!("field {k} ({field:?}) is not a number")));
        }
        on_row(&values);
        rows += 1;
    }
    match width {
        Some(_) => Ok(rows),
        None => Err(EvalError::Empty { path: path.to_path_buf() }),
    }
}

pub(crate) fn parse_err(path: &Path, line: usize, message: String) -> EvalError {
    EvalError::Parse { path: PathBuf::from(path), line, message }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(text: &str) -> Result<Vec<Vec<f64>>> {
        let mut rows = Vec::new();
        numeric_rows(Path::new("f"), text, ' ', 2, true, "2 fields", |r| rows.push(r.to_vec()))?;
        Ok(rows)
    }

    #[test]
    fn comments_only_at_column_zero() {
        assert_eq!(table("# c\n1 2\n#x\n3 4").unwrap(), vec![vec![1.0, 2.0], vec![3.0, 4.0]]);
        assert!(matches!(table("1 2\n #x\n"), Err(EvalError::Parse { line: 2, .. })));
    }

    #[test]
    fn bom_and_line_endings() {
        let t = table("\u{feff}1 2\r\n3 4\r5 6").unwrap();
        assert_eq!(t.len(), 3);
        assert_eq!(t[2], vec![5.0, 6.0]);
        assert!(matches!(table("1 2\r\n3\r\n"), Err(EvalError::Parse { line: 2, .. })));
    }

    #[test]
    fn blank_line_fails() {
        assert!(matches!(table("1 2\n\n3 4\n"), Err(EvalError::Parse { line: 2, .. })));
        assert!(matches!(table("# only\n"), Err(EvalError::Empty { .. })));
    }

    #[test]
    fn fast_path_is_exact() {
        for s in [
            "0", "-0.0", "1.5", "123456.789012345", "9007199254740992", "9007199254740993", "0.1", "-17.000000001",
            "5.", ".5", "1e5", "inf", "1700000000.123456789", "+2.5", "1_5", "00000000000000000000000001.5",
        ] {
            let rows = table(&format!("{s} {s}")).unwrap();
            let want = parse_float(s).unwrap();
            assert_eq!(rows[0][0].to_bits(), want.to_bits(), "{s}");
            assert_eq!(rows[0][1].to_bits(), want.to_bits(), "{s}");
        }
        for s in ["-", ".", "1.2.3", "--1", "1-", "0x5"] {
            assert!(table(&format!("{s} 1")).is_err(), "{s}");
            assert!(table(&format!("1 {s}")).is_err(), "{s}");
        }
        assert!(matches!(table("1 2 "), Err(EvalError::Parse { line: 1, .. })));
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
