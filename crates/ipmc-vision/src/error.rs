//! The one error type of `ipmc-vision`.

use std::path::PathBuf;

/// Everything that can go wrong in `ipmc-vision`.
///
/// Variants about files name the file (or directory); a frame source read from standard input
/// names it `-`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An error from the plant layer (an invalid geometry, signal or parameter).
    #[error(transparent)]
    Plant {
        /// The underlying `ipmc-plant` error.
        #[from]
        source: ipmc_plant::Error,
    },
    /// A scalar setting outside its allowed range.
    #[error(transparent)]
    InvalidParameter(#[from] ipmc_plant::InvalidParameter),
    /// A file or directory could not be opened, read or written (or does not exist). Displays
    /// as the path and the operating system's message; the `io::Error` is the `source()`.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The I/O error (the operating system's, or a description of what is wrong).
        #[source]
        source: ipmc_plant::IoError,
    },
    /// A frame directory that holds no image files.
    #[error("{}: no image files (png, jpg, jpeg, tif, tiff, bmp)", dir.display())]
    NoImages {
        /// The directory.
        dir: PathBuf,
    },
    /// The spool — the temporary file that keeps the learning frames on disk while the route is
    /// learnt ([`crate::spool::Spool`]) — could not be created, written or read back: a missing
    /// or read-only directory, a full disk. Names the spool file.
    #[error("{}: learning-frame spool: {message}{}", path.display(), colon_cause(source.as_ref()))]
    Spool {
        /// The spool file (in the directory it was, or was to be, created in).
        path: PathBuf,
        /// What failed (the operating system's message follows it in the display).
        message: String,
        /// The I/O error, if one caused it (none for a frame asked for beyond the spool's end).
        #[source]
        source: Option<ipmc_plant::IoError>,
    },
    /// An image or video file that could not be decoded: unreadable, truncated or not an image.
    #[error("{}: cannot decode: {message}", path.display())]
    Decode {
        /// The file (`-` for standard input).
        path: PathBuf,
        /// What the decoder reported.
        message: String,
    },
    /// Frames too large for the memory budget ([`crate::source::SourceOptions`]): refused before
    /// their buffers are allocated.
    #[error(
        "{}: {width}x{height} px frames need {} MB of frame buffers, over the memory budget of {} MB (raise it with --memory-budget-mb, or use fewer --decode-threads)",
        path.display(),
        needed_bytes.div_ceil(1 << 20),
        budget_bytes / (1 << 20)
    )]
    MemoryBudget {
        /// The frame file or the stream.
        path: PathBuf,
        /// Width of the frames (px).
        width: u32,
        /// Height of the frames (px).
        height: u32,
        /// Bytes the frame buffers would take.
        needed_bytes: u64,
        /// The budget (bytes).
        budget_bytes: u64,
    },
    /// A frame whose size differs from the first frame's.
    #[error(
        "{}: frame is {found_width}x{found_height} px, the first frame was {width}x{height} px",
        path.display()
    )]
    FrameSize {
        /// The frame's file (or the video file).
        path: PathBuf,
        /// Width of the first frame (px).
        width: u32,
        /// Height of the first frame (px).
        height: u32,
        /// Width of this frame (px).
        found_width: u32,
        /// Height of this frame (px).
        found_height: u32,
    },
    /// An image with no pixels, or smaller than the operation needs.
    #[error("{what}: image is {width}x{height} px, too small")]
    ImageTooSmall {
        /// What the image was for.
        what: &'static str,
        /// Width (px).
        width: u32,
        /// Height (px).
        height: u32,
    },
    /// A CSV file (signals, timestamps) with a bad header, cell or row.
    #[error("{}: line {line}: {message}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// 1-based line number (1 is the header).
        line: usize,
        /// What is wrong there.
        message: String,
    },
    /// Side data (signals, timestamps) that does not match the frames.
    #[error("{}: {message}", path.display())]
    FramesMismatch {
        /// The side-data file.
        path: PathBuf,
        /// What does not match (counts, times).
        message: String,
    },
    /// The route could not be learnt from the frames given.
    #[error("cannot learn the route: {reason}")]
    RouteLearning {
        /// Why, in words (e.g. no motion in the learning frames).
        reason: String,
    },
    /// Camera calibration failed.
    #[error("calibration failed: {reason}")]
    Calibration {
        /// Why, in words, naming the image where there is one.
        reason: String,
    },
}

/// `Result` with [`Error`] as the error type.
pub type Result<T> = std::result::Result<T, Error>;

/// `": {cause}"`, or nothing without a cause.
fn colon_cause(cause: Option<&ipmc_plant::IoError>) -> String {
    cause.map_or_else(String::new, |e| format!(": {e}"))
}

/// An [`Error::Io`] for `path` from an `std::io::Error`, kept as its source.
pub(crate) fn io_error(path: impl Into<PathBuf>, err: std::io::Error) -> Error {
    Error::Io {
        path: path.into(),
        source: err.into(),
    }
}

/// Writes `value` as pretty JSON to `path` through a temporary file beside it, renamed on
/// success: a failed write leaves an existing file as it was.
///
/// # Errors
/// [`Error::Io`] naming `path` if it cannot be serialised or written.
pub(crate) fn save_json_atomic(
    path: &std::path::Path,
    value: &impl serde::Serialize,
) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(|e| io_error(path, e.into()))?;
    crate::atomic::write_atomic(path, (text + "\n").as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error as _;

    #[test]
    fn io_and_spool_errors_keep_their_source() {
        let missing = std::env::temp_dir().join("ipmc-vision-no-such-file.json");
        let err = crate::calib::Calibration::load_json(&missing).expect_err("no such file");
        assert!(matches!(err, Error::Io { .. }), "{err:?}");
        let source = err.source().expect("the I/O error is the source");
        let io = source
            .downcast_ref::<ipmc_plant::IoError>()
            .expect("an io::Error");
        assert_eq!(io.kind(), std::io::ErrorKind::NotFound);
        assert_eq!(err.to_string(), format!("{}: {io}", missing.display()));
        let spool = Error::Spool {
            path: PathBuf::from("spool"),
            message: "cannot create".to_owned(),
            source: Some(std::io::Error::other("disk full").into()),
        };
        assert!(spool.source().is_some());
        assert_eq!(
            spool.to_string(),
            "spool: learning-frame spool: cannot create: disk full"
        );
        let cloned = spool.clone();
        assert_eq!(cloned, spool);
    }

    #[test]
    fn json_is_written_whole_or_not_at_all() {
        let dir = std::env::temp_dir().join(format!("ipmc-json-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("a.json");
        save_json_atomic(&path, &[1, 2, 3]).expect("write");
        assert_eq!(
            std::fs::read_to_string(&path).expect("read"),
            "[\n  1,\n  2,\n  3\n]\n"
        );
        // A target that cannot be replaced (a directory) fails and leaves no temporary file.
        let sub = dir.join("sub");
        std::fs::create_dir_all(&sub).expect("sub");
        assert!(save_json_atomic(&sub, &[4]).is_err());
        assert!(sub.is_dir());
        assert_eq!(
            std::fs::read_dir(&dir).expect("ls").count(),
            2,
            "no temporary file left"
        );
        std::fs::remove_dir_all(&dir).expect("clean");
    }
}
