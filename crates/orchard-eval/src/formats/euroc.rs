//! EuRoC MAV ground-truth CSV (`state_groundtruth_estimate0/data.csv`): comma separated, at least
//! 8 columns `timestamp_ns, x, y, z, qw, qx, qy, qz` (evo `read_euroc_csv_trajectory`). Stamps
//! are divided by 1e9 after conversion to floating point, as evo does.

use std::path::Path;

use super::{capacity_hint, numeric_rows, numeric_rows_file, RowSpec};
use crate::error::Result;
use crate::pose::{Pose, Trajectory};

const SPEC: RowSpec<'static> = RowSpec {
    delim: ',',
    n: 8,
    exact: false,
    what: "at least 8 fields `ns,x,y,z,qw,qx,qy,qz`",
};

/// Stamp (s) and pose of one row.
fn row(v: &[f64]) -> (f64, Pose) {
    (
        v[0] / 1e9,
        Pose::from_quat_wxyz([v[1], v[2], v[3]], [v[4], v[5], v[6], v[7]]),
    )
}

/// Reads a EuRoC ground-truth CSV file.
pub fn read_euroc(path: &Path) -> Result<Trajectory> {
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

/// Parses EuRoC CSV text; `path` is used in error messages only.
pub fn parse_euroc(path: &Path, text: &str) -> Result<Trajectory> {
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

    #[test]
    fn reads_ns_stamps() {
        let t = parse_euroc(Path::new("e"), "#h\n1500000000,1,2,3,1,0,0,0,9\n").unwrap();
        assert_eq!(t.stamps.as_deref(), Some(&[1.5][..]));
        assert!(parse_euroc(Path::new("e"), "1,2,3\n").is_err());
    }
}
