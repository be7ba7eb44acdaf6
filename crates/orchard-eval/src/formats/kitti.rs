//! KITTI odometry pose files: the first three rows of each 4x4 pose, row-major, 12 numbers per
//! line (evo `read_kitti_poses_file`). The matrices are used as they are, without
//! re-orthonormalisation, and there are no timestamps.

use std::path::Path;

use super::{capacity_hint, numeric_rows, numeric_rows_file, RowSpec};
use crate::error::Result;
use crate::pose::{Pose, Trajectory};

const SPEC: RowSpec<'static> = RowSpec {
    delim: ' ',
    n: 12,
    exact: true,
    what: "12 fields of a row-major 3x4 matrix",
};

/// Reads a KITTI pose file.
pub fn read_kitti(path: &Path) -> Result<Trajectory> {
    let mut poses = Vec::with_capacity(capacity_hint(path, 100));
    numeric_rows_file(path, SPEC, |v| {
        let mut m = [0.0; 12];
        m.copy_from_slice(v);
        poses.push(Pose::from_3x4(&m));
    })?;
    Ok(Trajectory {
        stamps: None,
        poses,
    })
}

/// Parses KITTI text; `path` is used in error messages only.
pub fn parse_kitti(path: &Path, text: &str) -> Result<Trajectory> {
    let mut poses = Vec::new();
    numeric_rows(path, text, SPEC, |v| {
        let mut m = [0.0; 12];
        m.copy_from_slice(v);
        poses.push(Pose::from_3x4(&m));
    })?;
    Ok(Trajectory {
        stamps: None,
        poses,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_matrix_rows() {
        let t = parse_kitti(Path::new("k"), "1 0 0 5 0 1 0 6 0 0 1 7\n").unwrap();
        assert!(t.stamps.is_none());
        assert_eq!(t.poses[0].t.as_slice(), &[5.0, 6.0, 7.0]);
        assert!(parse_kitti(Path::new("k"), "1 0 0 5 0 1 0 6 0 0 1\n").is_err());
    }
}
