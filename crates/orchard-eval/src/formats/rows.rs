//! Row scanning of delimiter-separated trajectory files with evo's shape rules: comment lines
//! (`#` in column 0), one delimiter character between fields, equally many fields on every row
//! (as many as the format needs on the first), universal newlines, and errors naming the file
//! and line. Files are streamed in blocks of whole lines.

use std::path::Path;

use super::number::{
    eight_digits, exact_quotient, is_eight_digits, is_plain, parse_float, FAST_LIMIT, POW10,
};
use super::parse_err;
use crate::error::{EvalError, Result};

/// Layout a file must have: delimiter and (exact or minimum) field count, and its description
/// for error messages.
#[derive(Clone, Copy)]
pub(crate) struct RowSpec<'a> {
    pub delim: char,
    pub n: usize,
    pub exact: bool,
    pub what: &'a str,
}

/// Incremental row parser: text is fed in pieces made of whole lines.
struct RowParser<'a> {
    path: &'a Path,
    delim: u8,
    n: usize,
    exact: bool,
    what: &'a str,
    width: Option<usize>,
    line_no: usize,
    rows: usize,
    values: Vec<f64>,
}

impl<'a> RowParser<'a> {
    fn new(path: &'a Path, spec: RowSpec<'a>) -> Self {
        RowParser {
            path,
            delim: spec.delim as u8,
            n: spec.n,
            exact: spec.exact,
            what: spec.what,
            width: None,
            line_no: 0,
            rows: 0,
            values: Vec::with_capacity(32),
        }
    }

    /// Parses whole lines (`\n`-terminated except possibly at the end of the file).
    fn feed(&mut self, text: &str, on_row: &mut impl FnMut(&[f64])) -> Result<()> {
        // `\r` is rare: parse as `\n`-only text and, on meeting one, normalise the rest of the
        // block from the start of that line and parse it again.
        if let Some((start, line_no)) = self.feed_lf(text, on_row)? {
            self.line_no = line_no;
            let rest = text[start..].replace("\r\n", "\n").replace('\r', "\n");
            self.feed_lf(&rest, on_row)?;
        }
        Ok(())
    }

    /// Parses `\n`-terminated lines; stops at the first `\r`, returning the offset of its line
    /// and the line count before it.
    fn feed_lf(
        &mut self,
        text: &str,
        on_row: &mut impl FnMut(&[f64]),
    ) -> Result<Option<(usize, usize)>> {
        let sep = if self.delim == b' ' {
            "single-space"
        } else {
            "comma"
        };
        let d = self.delim;
        let bytes = text.as_bytes();
        let len = bytes.len();
        let mut pos = 0;
        while pos < len {
            self.line_no += 1;
            let line_no = self.line_no;
            if bytes[pos] == b'#' {
                let end = text[pos..].find('\n').map_or(len, |k| pos + k);
                if bytes[pos..end].contains(&b'\r') {
                    return Ok(Some((pos, line_no - 1)));
                }
                pos = end + 1;
                continue;
            }
            // Parse while splitting; shape errors take precedence over number errors, as in evo.
            let mut count = 0;
            let mut bad_field: Option<(usize, usize, usize)> = None;
            let values = &mut self.values;
            values.clear();
            let mut i = pos;
            if bytes[i] == b'\n' {
                i += 1;
            } else {
                loop {
                    // One pass per field: find its end and accumulate Clinger's fast path.
                    let start = i;
                    let (mut m, mut frac, mut dot, mut any, mut fast) =
                        (0u64, 0usize, false, false, true);
                    let mut neg = false;
                    while i < len {
                        if i + 8 <= len {
                            let mut chunk = [0u8; 8];
                            chunk.copy_from_slice(&bytes[i..i + 8]);
                            let w = u64::from_le_bytes(chunk);
                            if is_eight_digits(w) {
                                if m < FAST_LIMIT / 100_000_000 {
                                    m = m * 100_000_000 + eight_digits(w);
                                } else {
                                    fast = false;
                                }
                                any = true;
                                frac += 8 * usize::from(dot);
                                i += 8;
                                continue;
                            }
                        }
                        let c = bytes[i];
                        if c.is_ascii_digit() {
                            if m < FAST_LIMIT {
                                m = m * 10 + u64::from(c - b'0');
                            } else {
                                fast = false;
                            }
                            any = true;
                            frac += usize::from(dot);
                        } else if c == d || c == b'\n' {
                            break;
                        } else if c == b'\r' {
                            return Ok(Some((pos, line_no - 1)));
                        } else if c == b'.' && !dot {
                            dot = true;
                        } else if i == start && (c == b'-' || c == b'+') {
                            neg = c == b'-';
                        } else {
                            fast = false;
                        }
                        i += 1;
                    }
                    count += 1;
                    if bad_field.is_none() {
                        let v = if fast && any && m <= 1 << 53 && frac < POW10.len() {
                            let v = m as f64 / POW10[frac];
                            Some(if neg { -v } else { v })
                        } else if fast && any && frac <= 19 {
                            let v = exact_quotient(m, frac);
                            Some(if neg { -v } else { v })
                        } else {
                            let field = &bytes[start..i];
                            std::str::from_utf8(field).ok().and_then(|f| {
                                if is_plain(field) {
                                    f.parse().ok()
                                } else {
                                    parse_float(f)
                                }
                            })
                        };
                        match v {
                            Some(v) => values.push(v),
                            None => bad_field = Some((count, start, i)),
                        }
                    }
                    if i >= len || bytes[i] == b'\n' {
                        i += 1;
                        break;
                    }
                    i += 1; // skip the delimiter; a trailing one yields a final empty field
                    if i >= len || bytes[i] == b'\n' {
                        count += 1;
                        if bad_field.is_none() {
                            bad_field = Some((count, i, i));
                        }
                        i += 1;
                        break;
                    }
                }
            }
            pos = i;
            match self.width {
                None => {
                    let bad = if self.exact {
                        count != self.n
                    } else {
                        count < self.n
                    };
                    if bad {
                        return Err(parse_err(
                            self.path,
                            line_no,
                            format!(
                                "expected {} ({sep} separated), found {count} fields",
                                self.what
                            ),
                        ));
                    }
                    self.width = Some(count);
                }
                Some(w) if w != count => {
                    return Err(parse_err(
                        self.path,
                        line_no,
                        format!(
                            "expected {w} {sep} separated fields like the first row, found {count}"
                        ),
                    ));
                }
                Some(_) => {}
            }
            if let Some((k, a, b)) = bad_field {
                let field = String::from_utf8_lossy(&bytes[a..b]);
                return Err(parse_err(
                    self.path,
                    line_no,
                    format!("field {k} ({field:?}) is not a number"),
                ));
            }
            on_row(values);
            self.rows += 1;
        }
        Ok(None)
    }

    fn finish(self) -> Result<usize> {
        match self.width {
            Some(_) => Ok(self.rows),
            None => Err(EvalError::Empty {
                path: self.path.to_path_buf(),
            }),
        }
    }
}

/// Checks evo's shape rules on in-memory text and converts every row to `spec.n`-or-more floats
/// (`spec.exact` demands `n`), handing each row to `on_row`; returns the number of rows.
pub(crate) fn numeric_rows(
    path: &Path,
    text: &str,
    spec: RowSpec<'_>,
    mut on_row: impl FnMut(&[f64]),
) -> Result<usize> {
    let mut p = RowParser::new(path, spec);
    p.feed(text.strip_prefix('\u{feff}').unwrap_or(text), &mut on_row)?;
    p.finish()
}

/// Like [`numeric_rows`] but streams the file in blocks of whole lines, so large files are never
/// held in memory at once.
pub(crate) fn numeric_rows_file(
    path: &Path,
    spec: RowSpec<'_>,
    mut on_row: impl FnMut(&[f64]),
) -> Result<usize> {
    use std::io::Read;
    const BLOCK: usize = 1 << 20;
    let io_err = |source| EvalError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut file = std::fs::File::open(path).map_err(io_err)?;
    let mut p = RowParser::new(path, spec);
    let mut buf = vec![0u8; BLOCK];
    let (mut filled, mut eof, mut first) = (0usize, false, true);
    loop {
        while filled < buf.len() && !eof {
            match file.read(&mut buf[filled..]) {
                Ok(0) => eof = true,
                Ok(k) => filled += k,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(io_err(e)),
            }
        }
        let upto = if eof {
            filled
        } else {
            match buf[..filled].iter().rposition(|&b| b == b'\n') {
                Some(i) => i + 1,
                None => {
                    // A line longer than the buffer: grow and keep reading.
                    let n = buf.len();
                    buf.resize(2 * n, 0);
                    continue;
                }
            }
        };
        let mut chunk = &buf[..upto];
        if first {
            chunk = chunk
                .strip_prefix(b"\xEF\xBB\xBF".as_slice())
                .unwrap_or(chunk);
            first = false;
        }
        let text = std::str::from_utf8(chunk).map_err(|e| {
            let lines = chunk[..e.valid_up_to()]
                .iter()
                .filter(|&&b| b == b'\n')
                .count();
            parse_err(
                path,
                p.line_no + lines + 1,
                "file is not valid UTF-8".into(),
            )
        })?;
        p.feed(text, &mut on_row)?;
        buf.copy_within(upto..filled, 0);
        filled -= upto;
        if eof && filled == 0 {
            break;
        }
    }
    p.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(text: &str) -> Result<Vec<Vec<f64>>> {
        let mut rows = Vec::new();
        let spec = RowSpec {
            delim: ' ',
            n: 2,
            exact: true,
            what: "2 fields",
        };
        numeric_rows(Path::new("f"), text, spec, |r| rows.push(r.to_vec()))?;
        Ok(rows)
    }

    #[test]
    fn comments_only_at_column_zero() {
        assert_eq!(
            table("# c\n1 2\n#x\n3 4").unwrap(),
            vec![vec![1.0, 2.0], vec![3.0, 4.0]]
        );
        assert!(matches!(
            table("1 2\n #x\n"),
            Err(EvalError::Parse { line: 2, .. })
        ));
    }

    #[test]
    fn bom_and_line_endings() {
        let t = table("\u{feff}1 2\r\n3 4\r5 6").unwrap();
        assert_eq!(t.len(), 3);
        assert_eq!(t[2], vec![5.0, 6.0]);
        assert!(matches!(
            table("1 2\r\n3\r\n"),
            Err(EvalError::Parse { line: 2, .. })
        ));
    }

    #[test]
    fn carriage_returns_anywhere() {
        assert_eq!(table("1 2\n3 4\r\n5 6\r7 8").unwrap().len(), 4);
        assert_eq!(table("# a\r1 2\n").unwrap(), vec![vec![1.0, 2.0]]);
        assert!(matches!(
            table("1 2\n\r\n3 4"),
            Err(EvalError::Parse { line: 2, .. })
        ));
        assert!(matches!(
            table("1 2\r\n3 4 \r\n"),
            Err(EvalError::Parse { line: 2, .. })
        ));
    }

    #[test]
    fn blank_line_fails() {
        assert!(matches!(
            table("1 2\n\n3 4\n"),
            Err(EvalError::Parse { line: 2, .. })
        ));
        assert!(matches!(table("# only\n"), Err(EvalError::Empty { .. })));
    }

    #[test]
    fn fast_path_is_exact() {
        for s in [
            "0",
            "-0.0",
            "1.5",
            "123456.789012345",
            "9007199254740992",
            "9007199254740993",
            "0.1",
            "-17.000000001",
            "5.",
            ".5",
            "1e5",
            "inf",
            "1700000000.123456789",
            "+2.5",
            "1_5",
            "00000000000000000000000001.5",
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
        assert!(matches!(
            table("1 2 "),
            Err(EvalError::Parse { line: 1, .. })
        ));
    }

    #[test]
    fn streaming_equals_in_memory() {
        let dir = tempfile::tempdir().unwrap();
        let mut text = String::from("\u{feff}# header\r\n");
        for i in 0..60_000 {
            text += &format!("{}.25 {}\r\n", i, i * 3);
        }
        let path = dir.path().join("big.txt");
        std::fs::write(&path, &text).unwrap();
        let spec = RowSpec {
            delim: ' ',
            n: 2,
            exact: true,
            what: "2 fields",
        };
        let (mut a, mut b) = (Vec::new(), Vec::new());
        let na = numeric_rows_file(&path, spec, |r| a.extend_from_slice(r)).unwrap();
        let nb = numeric_rows(&path, &text, spec, |r| b.extend_from_slice(r)).unwrap();
        assert_eq!((na, nb, a.len()), (60_000, 60_000, 120_000));
        assert_eq!(a, b);
        // Errors carry the right line number across blocks.
        text += "1 2 3\r\n";
        std::fs::write(&path, &text).unwrap();
        assert!(matches!(
            numeric_rows_file(&path, spec, |_| {}),
            Err(EvalError::Parse { line: 60_002, .. })
        ));
        std::fs::write(&path, b"1 2\n3 4\n\xff 5\n").unwrap();
        assert!(matches!(
            numeric_rows_file(&path, spec, |_| {}),
            Err(EvalError::Parse { line: 3, .. })
        ));
        std::fs::write(&path, "7 ".repeat(800_000)).unwrap();
        assert!(matches!(
            numeric_rows_file(&path, spec, |_| {}),
            Err(EvalError::Parse { line: 1, .. })
        ));
        let missing = dir.path().join("missing.txt");
        assert!(matches!(
            numeric_rows_file(&missing, spec, |_| {}),
            Err(EvalError::Io { .. })
        ));
    }
}
