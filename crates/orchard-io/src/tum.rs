//! TUM RGB-D trajectory files: one pose per line, `timestamp tx ty tz qx qy qz qw`, single
//! spaces, seconds and metres (the format `evo` reads with `evo_ape tum`).

use std::path::Path;

use crate::IoError;

/// One TUM row: time (s), translation, quaternion (x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TumPose {
    /// Time stamp (s).
    pub t: f64,
    /// Translation (m).
    pub xyz: [f64; 3],
    /// Orientation quaternion as (x, y, z, w).
    pub q: [f64; 4],
}

/// Writes `poses` to `path` atomically (temporary name beside it, then rename).
pub fn write_tum(path: &Path, poses: &[TumPose]) -> Result<(), IoError> {
    let mut text = String::with_capacity(poses.len() * 96);
    for p in poses {
        use std::fmt::Write as _;
        let _ = writeln!(
            text,
            "{:.9} {:.9} {:.9} {:.9} {:.12} {:.12} {:.12} {:.12}",
            p.t, p.xyz[0], p.xyz[1], p.xyz[2], p.q[0], p.q[1], p.q[2], p.q[3]
        );
    }
    crate::atomic::write_atomic(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_one_line_per_pose_with_eight_fields() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.tum");
        write_tum(
            &p,
            &[TumPose {
                t: 1.5,
                xyz: [1.0, 2.0, 3.0],
                q: [0.0, 0.0, 0.0, 1.0],
            }; 3],
        )
        .unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert_eq!(text.lines().count(), 3);
        assert!(text.lines().all(|l| l.split(' ').count() == 8));
        assert!(!dir.path().join(".t.tum.partial").exists());
    }
}
