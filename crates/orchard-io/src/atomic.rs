//! Atomic file writes: the bytes go to a temporary name beside the target (`.NAME.partial`),
//! are synced, and the file is renamed into place, so an interrupted run never leaves a
//! half-written file under the real name.

use std::io::Write as _;
use std::path::Path;

use crate::IoError;

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "file".into());
    let tmp = path.with_file_name(format!(".{name}.partial"));
    let io = |op: &'static str| {
        move |source: std::io::Error| IoError::Io {
            path: path.to_path_buf(),
            op,
            source,
        }
    };
    let mut f = std::fs::File::create(&tmp).map_err(io("create"))?;
    f.write_all(bytes).map_err(io("write"))?;
    f.sync_all().map_err(io("sync"))?;
    std::fs::rename(&tmp, path).map_err(io("rename"))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_file_appears_whole_and_no_temporary_is_left() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        write_atomic(&p, b"hello").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"hello");
        assert!(!dir.path().join(".a.txt.partial").exists());
        let e = write_atomic(&dir.path().join("missing").join("b.txt"), b"x").unwrap_err();
        assert!(
            e.to_string().contains("b.txt") && e.to_string().contains("create"),
            "{e}"
        );
    }
}
