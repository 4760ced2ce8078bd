//! The run's CSV logs: append-only, and checkable against a checkpoint before a resume touches them.

use crate::files::io;
use crate::LearnError;
use serde::{Deserialize, Serialize};
use std::io::{Seek, Write};
use std::path::{Path, PathBuf};

/// How much of a log a checkpoint covers: its length and a hash of those bytes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Covered {
    pub bytes: u64,
    /// FNV-1a (64 bit) of the first `bytes` bytes; `None` in checkpoints that predate it.
    #[serde(default)]
    pub fnv1a: Option<u64>,
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0100_0000_01b3;

fn fnv1a(mut h: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        h = (h ^ b as u64).wrapping_mul(FNV_PRIME);
    }
    h
}

/// An append-only CSV log. It hashes what it writes, so that a checkpoint can record exactly which
/// bytes it covers.
pub struct Log {
    path: PathBuf,
    w: std::io::BufWriter<std::fs::File>,
    written: u64,
    hash: u64,
    err: Option<std::io::Error>,
}

impl Log {
    /// A new log at `path` holding only `header` (an existing file is replaced).
    pub fn create(path: PathBuf, header: &str) -> Result<Self, LearnError> {
        let f = std::fs::File::create(&path).map_err(io(&path))?;
        let mut log = Log { path, w: std::io::BufWriter::new(f), written: 0, hash: FNV_OFFSET, err: None };
        log.line(header);
        Ok(log)
    }

    /// Checks that the first `covered.bytes` bytes of `path` are the ones the checkpoint saw,
    /// writing nothing; returns their hash for [`Log::resume`]. Check every log before resuming any.
    pub fn check(path: &Path, covered: Covered) -> Result<u64, LearnError> {
        let bytes = std::fs::read(path).map_err(io(path))?;
        let n = covered.bytes as usize;
        let mismatch = |why: String| {
            LearnError::RunFolder(format!(
                "{}: {why}; the log does not match the checkpoint, so the run cannot be resumed (nothing was changed)",
                path.display()
            ))
        };
        if bytes.len() < n {
            return Err(mismatch(format!("{} bytes, the checkpoint covers {n}", bytes.len())));
        }
        let hash = fnv1a(FNV_OFFSET, &bytes[..n]);
        if covered.fnv1a.is_some_and(|h| h != hash) {
            return Err(mismatch("its contents changed since the checkpoint".into()));
        }
        Ok(hash)
    }

    /// Reopens a log that [`Log::check`] passed (with the hash it returned), cutting what came after
    /// the checkpoint.
    pub fn resume(path: PathBuf, covered: Covered, hash: u64) -> Result<Self, LearnError> {
        let mut f = std::fs::OpenOptions::new().write(true).open(&path).map_err(io(&path))?;
        f.set_len(covered.bytes).map_err(io(&path))?;
        f.seek(std::io::SeekFrom::End(0)).map_err(io(&path))?;
        Ok(Log { path, w: std::io::BufWriter::new(f), written: covered.bytes, hash, err: None })
    }

    /// Appends a line (an error is kept and reported by the next [`Log::flush`]).
    pub fn line(&mut self, text: &str) {
        for part in [text.as_bytes(), b"\n"] {
            if let Err(e) = self.w.write_all(part) {
                self.err.get_or_insert(e);
            }
            self.hash = fnv1a(self.hash, part);
            self.written += part.len() as u64;
        }
    }

    /// Flushes and returns what the file now holds, for a checkpoint. A write error stays: the log
    /// never again claims bytes it may not hold.
    pub fn flush(&mut self) -> Result<Covered, LearnError> {
        if let Some(e) = &self.err {
            return Err(io(&self.path)(std::io::Error::new(e.kind(), e.to_string())));
        }
        self.w.flush().map_err(io(&self.path))?;
        Ok(Covered { bytes: self.written, fnv1a: Some(self.hash) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resume_refuses_a_changed_or_short_log_and_changes_nothing() {
        let dir = std::env::temp_dir().join(format!("trustrl-logs-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("m.csv");
        let mut log = Log::create(p.clone(), "a,b").unwrap();
        log.line("1,2");
        let covered = log.flush().unwrap();
        log.line("3,4"); // after the checkpoint: cut on resume
        log.flush().unwrap();
        drop(log);
        let hash = Log::check(&p, covered).unwrap();
        let mut log = Log::resume(p.clone(), covered, hash).unwrap();
        log.line("5,6");
        assert_eq!(log.flush().unwrap().bytes, std::fs::read(&p).unwrap().len() as u64);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "a,b\n1,2\n5,6\n");
        drop(log);
        // A different file of the same length, and a shorter one: refused, bytes untouched.
        std::fs::write(&p, "a,b\n9,9\n5,6\n").unwrap();
        assert!(matches!(Log::check(&p, covered), Err(LearnError::RunFolder(_))));
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "a,b\n9,9\n5,6\n");
        std::fs::write(&p, "a,b\n").unwrap();
        let e = Log::check(&p, covered).err().unwrap().to_string();
        assert!(e.contains("m.csv") && e.contains("nothing was changed"), "{e}");
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "a,b\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
