//! TUM RGB-D trajectory files: `timestamp tx ty tz qx qy qz qw` per line (evo
//! `read_tum_trajectory_file`).

use std::path::Path;

use super::{capacity_hint, numeric_rows, numeric_rows_file, RowSpec};
use crate::error::Result;
use crate::pose::{Pose, Trajectory};

const SPEC: RowSpec<'static> = RowSpec {
    delim: ' ',
    n: 8,
    exact: true,
    what: "8 fields `t tx ty tz qx qy qz qw`",
};

/// Stamp (s) and pose of one row.
fn row(v: &[f64]) -> (f64, Pose) {
    (
        v[0],
        Pose::from_quat_wxyz([v[1], v[2], v[3]], [v[7], v[4], v[5], v[6]]),
    )
}

/// Reads a TUM trajectory file.
pub fn read_tum(path: &Path) -> Result<Trajectory> {
    let mut stamps = Vec::with_capacity(capacity_hint(path, 50));
    let mut poses = Vec::with_capacity(capacity_hint(path, 50));
    numeric_rows_file(path, SPEC, |v| {
        let (t, p) = row(v);
        stamps.push(t);
        poses.push(p);
    })?;
    Ok(Trajectory {
        stamps: Some(stamps),
        poses,
    })
}

/// Parses TUM text; `path` is used in error messages only.
pub fn parse_tum(path: &Path, text: &str) -> Result<Trajectory> {
    let mut stamps = Vec::new();
    let mut poses = Vec::new();
    numeric_rows(path, text, SPEC, |v| {
        let (t, p) = row(v);
        stamps.push(t);
        poses.push(p);
    })?;
    Ok(Trajectory {
        stamps: Some(stamps),
        poses,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::EvalError;

    fn p() -> &'static Path {
        Path::new("t.txt")
    }

    #[test]
    fn reads_rows() {
        let t = parse_tum(p(), "# header\n1.5 1 2 3 0 0 0 1\n2.5 4 5 6 0 0 1 0\n").unwrap();
        assert_eq!(t.stamps.as_deref(), Some(&[1.5, 2.5][..]));
        assert_eq!(t.poses[1].t.as_slice(), &[4.0, 5.0, 6.0]);
        assert!((t.poses[1].r[(0, 0)] + 1.0).abs() < 1e-15);
    }

    #[test]
    fn rejects_what_evo_rejects() {
        for (text, line) in [
            ("1 1 2 3 0 0 0 1 \n", 1),
            ("1 1 2 3 0 0 0 1\n2  1 2 3 0 0 0 1\n", 2),
            ("1\t1 2 3 0 0 0 1\n", 1),
            ("1 1 2 3 0 0 0 1\n\n", 2),
            ("1 1 2 3 0 0 0 1\n #c\n", 2),
            ("1 1 2 3 0 0 0 1\n2 1 2 3 0 0 0 1 # c\n", 2),
            ("1,1,2,3,0,0,0,1\n", 1),
            ("1 1 2 3 0 0 0 x\n", 1),
        ] {
            match parse_tum(p(), text) {
                Err(EvalError::Parse { line: l, .. }) => assert_eq!(l, line, "{text:?}"),
                other => panic!("{text:?}: {other:?}"),
            }
        }
        assert!(matches!(
            parse_tum(p(), "# only\n"),
            Err(EvalError::Empty { .. })
        ));
    }
}
