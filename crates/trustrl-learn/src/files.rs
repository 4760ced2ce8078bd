//! Files a run writes, written so that a crash never leaves a half-written one.

use crate::LearnError;
use std::path::Path;

/// Wraps an I/O error with the path it concerns.
pub(crate) fn io(path: &Path) -> impl Fn(std::io::Error) -> LearnError + '_ {
    move |e| LearnError::Io(format!("{}: {e}", path.display()))
}

/// Writes `bytes` to `path` atomically: into `path.tmp`, then renamed over `path`, so that a reader
/// (or a run resumed after a kill) sees the old file or the new one, never a torn one.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}
