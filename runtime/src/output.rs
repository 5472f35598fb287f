//! Files a run writes, in forms a failure cannot corrupt: whole files that appear under their final
//! name only once complete (written to a temporary name, then renamed), and row logs (CSV) that
//! grow by whole rows, flushed every cycle, so that a killed writer leaves every row it finished and a
//! full disk leaves no half row.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Writing one of a run's files failed.
#[derive(Debug, thiserror::Error)]
#[error("{}: {source}", path.display())]
pub struct OutputError {
    /// The file being written.
    pub path: PathBuf,
    /// The I/O error.
    pub source: std::io::Error,
}

impl OutputError {
    /// The error `source` met writing `path`.
    pub fn new(path: &Path, source: std::io::Error) -> Self {
        Self {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// The temporary name a file is written under before it is renamed to `path`.
pub fn temporary_name(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(format!(".{}.partial", std::process::id()));
    path.with_file_name(name)
}

/// Writes `bytes` to `path` so that `path` holds either its old content or all of `bytes`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    write_atomic_with(path, |f| f.write_all(bytes))
}

/// Like `write_atomic`, with the content written by `fill`.
pub fn write_atomic_with(
    path: &Path,
    fill: impl FnOnce(&mut std::io::BufWriter<File>) -> std::io::Result<()>,
) -> Result<(), OutputError> {
    let tmp = temporary_name(path);
    let result = (|| {
        let mut w = std::io::BufWriter::new(File::create(&tmp)?);
        fill(&mut w)?;
        let f = w.into_inner().map_err(|e| e.into_error())?;
        f.sync_data()?;
        std::fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        OutputError::new(path, e)
    })
}

/// A log of rows (a CSV with its header): rows are gathered for a cycle and written with `commit`,
/// in one write, then flushed. A failed write is cut back to the last whole row.
pub struct RowFile {
    path: PathBuf,
    file: File,
    /// Bytes of whole rows on disk.
    len: u64,
    pending: Vec<u8>,
}

impl RowFile {
    /// Creates (or empties) `path` and writes `header` as its first row.
    pub fn create(path: &Path, header: &str) -> Result<Self, OutputError> {
        let file = File::create(path).map_err(|e| OutputError::new(path, e))?;
        let mut rows = Self {
            path: path.to_path_buf(),
            file,
            len: 0,
            pending: Vec::with_capacity(4096),
        };
        rows.row(format_args!("{header}"));
        rows.commit()?;
        Ok(rows)
    }

    /// Adds one row (without its line end) to this cycle's rows.
    pub fn row(&mut self, row: std::fmt::Arguments<'_>) {
        let _ = self.pending.write_fmt(row);
        self.pending.push(b'\n');
    }

    /// Writes this cycle's rows.
    pub fn commit(&mut self) -> Result<(), OutputError> {
        if self.pending.is_empty() {
            return Ok(());
        }
        match self.file.write_all(&self.pending).and_then(|()| self.file.flush()) {
            Ok(()) => {
                self.len += self.pending.len() as u64;
                self.pending.clear();
                Ok(())
            }
            Err(e) => {
                // Whatever part of the rows reached the file goes: the log ends on a whole row.
                let _ = self.file.set_len(self.len);
                self.pending.clear();
                Err(OutputError::new(&self.path, e))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_committed_whole_and_files_appear_complete() {
        let dir = std::env::temp_dir().join(format!("asn-output-{}", std::process::id()));
        let _ = std::fs::create_dir_all(&dir);
        let csv = dir.join("rows.csv");
        let mut rows = RowFile::create(&csv, "a,b").unwrap_or_else(|e| panic!("{e}"));
        rows.row(format_args!("1,2"));
        assert_eq!(
            std::fs::read_to_string(&csv).unwrap_or_default(),
            "a,b\n",
            "not before commit"
        );
        rows.commit().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(std::fs::read_to_string(&csv).unwrap_or_default(), "a,b\n1,2\n");
        let json = dir.join("x.json");
        write_atomic(&json, b"{}").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(std::fs::read(&json).unwrap_or_default(), b"{}");
        assert!(!temporary_name(&json).exists());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
