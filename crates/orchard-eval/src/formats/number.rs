//! Decimal text to `f64` exactly as Python's `float()` (numpy's string cast) reads it.
//!
//! Plain decimals are converted on the fly while the row scanner walks the bytes: eight digits
//! at a time (SWAR), then Clinger's exact fast path (one correctly rounded division when the
//! digits fit in 53 bits) or an exact integer division for up to 19 digits; anything else goes
//! through the general parser, which also accepts Python's whitespace and underscore rules.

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
                let ok = i > 0
                    && i + 1 < b.len()
                    && b[i - 1].is_ascii_digit()
                    && b[i + 1].is_ascii_digit();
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
pub(super) const FAST_LIMIT: u64 = 1 << 60;

/// Whether all eight bytes of `w` are ASCII digits.
pub(super) fn is_eight_digits(w: u64) -> bool {
    let a = w.wrapping_add(0x4646_4646_4646_4646);
    let b = w.wrapping_sub(0x3030_3030_3030_3030);
    (a | b) & 0x8080_8080_8080_8080 == 0
}

/// The value of eight ASCII digits packed little-endian in `w` (first digit most significant).
pub(super) fn eight_digits(w: u64) -> u64 {
    const MASK: u64 = 0x0000_00FF_0000_00FF;
    const MUL1: u64 = 100 + (1_000_000 << 32);
    const MUL2: u64 = 1 + (10_000 << 32);
    let v = w.wrapping_sub(0x3030_3030_3030_3030);
    let v = v.wrapping_mul(10).wrapping_add(v >> 8);
    ((v & MASK)
        .wrapping_mul(MUL1)
        .wrapping_add(((v >> 16) & MASK).wrapping_mul(MUL2)))
        >> 32
}

/// Correctly rounded `m / 10^f` for any `m < 2⁶⁴` and `f ≤ 19`, by exact integer division
/// (round half to even on the full quotient and remainder). Used for long mantissas such as
/// nanosecond timestamps, where the one-division fast path would round twice.
pub(super) fn exact_quotient(m: u64, f: usize) -> f64 {
    if m == 0 {
        return 0.0;
    }
    let d = 10u64.pow(f as u32);
    let bits_m = 64 - m.leading_zeros() as i32;
    let bits_d = 64 - d.leading_zeros() as i32;
    let s = (56 - bits_m + bits_d).max(0);
    let num = u128::from(m) << s;
    let (q, r) = (num / u128::from(d), num % u128::from(d));
    let bits_q = 128 - q.leading_zeros() as i32;
    let extra = bits_q - 53;
    let mut mant = (q >> extra) as u64;
    let rem = q & ((1u128 << extra) - 1);
    let half = 1u128 << (extra - 1);
    if rem > half || (rem == half && (r != 0 || mant & 1 == 1)) {
        mant += 1;
    }
    let mut e = extra - s;
    if mant == 1 << 53 {
        mant >>= 1;
        e += 1;
    }
    // mant < 2^53 and the exponent stays in the normal range for these inputs.
    mant as f64 * f64::from_bits(((1023 + e) as u64) << 52)
}

/// Powers of ten that are exact in f64.
pub(super) const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

/// Whether a field is plain ASCII digits, sign, point and exponent (no whitespace/underscores),
/// in which case Rust's parser decides exactly like Python's.
pub(super) fn is_plain(s: &[u8]) -> bool {
    !s.is_empty()
        && s.iter()
            .all(|&c| c.is_ascii_digit() || matches!(c, b'.' | b'-' | b'+' | b'e' | b'E'))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::rows::{numeric_rows, RowSpec};
    use std::path::Path;

    fn table(text: &str) -> crate::error::Result<Vec<Vec<f64>>> {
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
    fn eight_digit_blocks() {
        for s in ["00000000", "12345678", "99999999", "10000001"] {
            let w = u64::from_le_bytes(s.as_bytes().try_into().unwrap());
            assert!(is_eight_digits(w));
            assert_eq!(eight_digits(w), s.parse::<u64>().unwrap());
        }
        for s in ["1234567.", "/2345678", ":2345678", "1234 678", "-1234567"] {
            assert!(
                !is_eight_digits(u64::from_le_bytes(s.as_bytes().try_into().unwrap())),
                "{s}"
            );
        }
        // Pseudo-random decimal strings round-trip bit-exactly against the standard parser.
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut text = String::new();
        let mut want = Vec::new();
        for k in 0..4000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let int = x % 10u64.pow((k % 12) as u32 + 1);
            let frac = (x >> 20) % 10u64.pow((k % 17) as u32 + 1);
            let field = format!(
                "{}{int}.{frac:0width$}",
                if x & 1 == 1 { "-" } else { "" },
                width = k % 17 + 1
            );
            want.push(field.parse::<f64>().unwrap());
            text += &format!("{field} 0\n");
        }
        let rows = table(&text).unwrap();
        for (r, w) in rows.iter().zip(&want) {
            assert_eq!(r[0].to_bits(), w.to_bits(), "{w}");
        }
    }

    #[test]
    fn exact_quotient_is_correctly_rounded() {
        let mut x: u64 = 0x2545_F491_4F6C_DD1D;
        for k in 0..200_000u64 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let m = match k % 4 {
                0 => x,
                1 => x >> (k % 60),
                2 => (x % 1000) * 10u64.pow((k % 17) as u32) + 5,
                _ => 1_700_000_000_000_000_000 + (x % 1_000_000_000),
            };
            let f = (k % 20) as usize;
            let text = if f == 0 {
                format!("{m}")
            } else {
                let digits = format!("{m:0>width$}", width = f + 1);
                format!(
                    "{}.{}",
                    &digits[..digits.len() - f],
                    &digits[digits.len() - f..]
                )
            };
            let want: f64 = text.parse().unwrap();
            assert_eq!(exact_quotient(m, f).to_bits(), want.to_bits(), "{text}");
        }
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
