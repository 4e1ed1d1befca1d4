//! Outputs that appear only when complete: an [`AtomicFile`] is written to a temporary file
//! beside its target and renamed over it by [`AtomicFile::commit`]; dropped uncommitted (a
//! failed run), it removes the temporary file and leaves the target as it was.
//!
//! ```
//! use std::io::Write;
//! use ipmc_vision::atomic::AtomicFile;
//!
//! let dir = std::env::temp_dir().join(format!("ipmc-atomic-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let path = dir.join("results.csv");
//! std::fs::write(&path, "old results\n").unwrap();
//! {
//!     let mut f = AtomicFile::create(&path)?;
//!     writeln!(f, "half a file").unwrap();
//!     // Dropped without commit: the old results stay.
//! }
//! assert_eq!(std::fs::read_to_string(&path).unwrap(), "old results\n");
//! let mut f = AtomicFile::create(&path)?;
//! writeln!(f, "new results").unwrap();
//! f.commit()?;
//! assert_eq!(std::fs::read_to_string(&path).unwrap(), "new results\n");
//! std::fs::remove_dir_all(&dir).unwrap();
//! # Ok::<(), ipmc_vision::Error>(())
//! ```

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{Result, io_error};

/// A file written beside its target and renamed over it on [`AtomicFile::commit`]; see the
/// [module](self).
#[derive(Debug)]
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    file: Option<BufWriter<File>>,
}

/// The temporary file beside `path`: `.NAME.PID.tmp` in the same directory (so the rename
/// stays on one file system).
fn temporary_beside(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map_or_else(|| "output".into(), |n| n.to_string_lossy().into_owned());
    let tmp = format!(".{name}.{}.tmp", std::process::id());
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir.join(tmp),
        _ => PathBuf::from(tmp),
    }
}

impl AtomicFile {
    /// Creates the temporary file for `path` (the target itself is not touched yet).
    ///
    /// # Errors
    /// [`Error::Io`](crate::Error::Io) naming `path` if it is a directory or the temporary
    /// file cannot be created (a missing or read-only directory).
    pub fn create(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        if path.is_dir() {
            return Err(io_error(
                path,
                std::io::Error::new(
                    std::io::ErrorKind::IsADirectory,
                    "is a directory, not a file",
                ),
            ));
        }
        let tmp = temporary_beside(&path);
        let file = File::create(&tmp).map_err(|e| io_error(&path, e))?;
        Ok(Self {
            path,
            tmp,
            file: Some(BufWriter::new(file)),
        })
    }

    /// The target path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The temporary file being written (renamed to [`AtomicFile::path`] on commit), e.g. for
    /// an interrupt handler to remove.
    pub fn temporary_path(&self) -> &Path {
        &self.tmp
    }

    /// Flushes the temporary file and renames it over the target.
    ///
    /// # Errors
    /// [`Error::Io`](crate::Error::Io) naming the target if the data cannot be written or
    /// renamed; the target is then as it was and the temporary file removed.
    pub fn commit(mut self) -> Result<()> {
        let Some(writer) = self.file.take() else {
            return Ok(());
        };
        let result = writer
            .into_inner()
            .map_err(|e| e.into_error())
            .and_then(|f| f.sync_all())
            .and_then(|()| std::fs::rename(&self.tmp, &self.path));
        result.map_err(|e| {
            let _ = std::fs::remove_file(&self.tmp);
            io_error(&self.path, e)
        })
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match &mut self.file {
            Some(f) => f.write(buf),
            None => Err(std::io::Error::other("already committed")),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match &mut self.file {
            Some(f) => f.flush(),
            None => Ok(()),
        }
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `bytes` to `path` through an [`AtomicFile`].
///
/// # Errors
/// As [`AtomicFile::create`] and [`AtomicFile::commit`].
pub fn write_atomic(path: impl AsRef<Path>, bytes: &[u8]) -> Result<()> {
    let mut f = AtomicFile::create(path)?;
    let path = f.path().to_path_buf();
    f.write_all(bytes).map_err(|e| io_error(&path, e))?;
    f.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dropped_file_leaves_the_target_and_no_temporary() {
        let dir = std::env::temp_dir().join(format!("ipmc-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("a.csv");
        std::fs::write(&path, "before").expect("write");
        {
            let mut f = AtomicFile::create(&path).expect("create");
            f.write_all(b"partial").expect("write");
        }
        assert_eq!(std::fs::read_to_string(&path).expect("read"), "before");
        write_atomic(&path, b"after").expect("atomic");
        assert_eq!(std::fs::read_to_string(&path).expect("read"), "after");
        let left: Vec<_> = std::fs::read_dir(&dir).expect("ls").collect();
        assert_eq!(left.len(), 1, "only the target remains");
        assert!(AtomicFile::create(&dir).is_err(), "a directory is refused");
        assert!(AtomicFile::create(dir.join("missing/x.csv")).is_err());
        std::fs::remove_dir_all(&dir).expect("clean");
    }
}
