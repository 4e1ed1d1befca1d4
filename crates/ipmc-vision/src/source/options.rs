//! How a frame source reads: decoding threads and the memory budget.

use std::path::Path;

use crate::{Error, Result};
use ipmc_plant::InvalidParameter;
/// How a frame source reads: see [`open_frames_with`](super::open_frames_with).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SourceOptions {
    /// Threads that read and decode frames ahead of the caller, ≥ 1: an image directory's
    /// files are decoded by this many threads at once, a YUV4MPEG2 stream is read by one
    /// thread ahead (for any value ≥ 2). 1 does everything on the calling thread. Default
    /// [`default_decode_threads`].
    pub(crate) decode_threads: usize,
    /// Memory the frame buffers may take (bytes), ≥ 1: a source whose frames would need more
    /// ([`frame_memory_bytes`]: the decoding threads' buffers and the caller's) is refused with
    /// [`Error::MemoryBudget`] before any of them is allocated, and no single image is decoded
    /// into more than this. Default [`DEFAULT_MEMORY_BUDGET_BYTES`].
    pub(crate) memory_budget_bytes: u64,
}

/// The default [`SourceOptions::memory_budget_bytes`]: 1 GiB (a 1080p sequence needs 20 MB
/// with two decoding threads, an 8192² one 512 MB).
pub const DEFAULT_MEMORY_BUDGET_BYTES: u64 = 1 << 30;

/// Frame buffers of `width` × `height` px a source with `decode_threads` threads and its
/// caller hold at once (bytes): two per decoding thread (one ready, one being decoded) and
/// four for the caller (the frame read, the tracker's and the learner's working images).
pub fn frame_memory_bytes(width: u32, height: u32, decode_threads: usize) -> u64 {
    let buffers = 2 * decode_threads.max(1) as u64 + 4;
    u64::from(width)
        .saturating_mul(u64::from(height))
        .saturating_mul(buffers)
}

impl Default for SourceOptions {
    fn default() -> Self {
        Self {
            decode_threads: default_decode_threads(),
            memory_budget_bytes: DEFAULT_MEMORY_BUDGET_BYTES,
        }
    }
}

impl SourceOptions {
    /// A builder from the defaults ([`SourceOptions::default`]).
    pub fn builder() -> SourceOptionsBuilder {
        SourceOptionsBuilder {
            inner: Self::default(),
        }
    }

    /// Threads that read and decode frames ahead of the caller, ≥ 1: an image directory's
    /// files are decoded by this many threads at once, a YUV4MPEG2 stream is read by one
    /// thread ahead (for any value ≥ 2). 1 does everything on the calling thread. Default
    /// [`default_decode_threads`].
    pub fn decode_threads(&self) -> usize {
        self.decode_threads
    }

    /// Memory the frame buffers may take (bytes), ≥ 1: a source whose frames would need more
    /// ([`frame_memory_bytes`]: the decoding threads' buffers and the caller's) is refused with
    /// [`Error::MemoryBudget`] before any of them is allocated, and no single image is decoded
    /// into more than this. Default [`DEFAULT_MEMORY_BUDGET_BYTES`].
    pub fn memory_budget_bytes(&self) -> u64 {
        self.memory_budget_bytes
    }
}

/// Builds a [`SourceOptions`]: starts from the defaults, one setter per setting, every setting
/// checked once by [`SourceOptionsBuilder::build`].
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub struct SourceOptionsBuilder {
    inner: SourceOptions,
}

impl SourceOptionsBuilder {
    /// Sets [`SourceOptions::decode_threads`].
    pub fn decode_threads(mut self, value: usize) -> Self {
        self.inner.decode_threads = value;
        self
    }

    /// Sets [`SourceOptions::memory_budget_bytes`].
    pub fn memory_budget_bytes(mut self, value: u64) -> Self {
        self.inner.memory_budget_bytes = value;
        self
    }

    /// The settings, checked.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) naming the first setting out of
    /// its range.
    pub fn build(self) -> Result<SourceOptions> {
        self.inner.check()?;
        Ok(self.inner)
    }
}

impl SourceOptions {
    /// Checks the settings.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `decode_threads` when it is 0, or
    /// `memory_budget_bytes` when it is 0.
    pub(crate) fn check(&self) -> Result<()> {
        InvalidParameter::check(
            "decode_threads",
            self.decode_threads as f64,
            "at least 1 thread",
            |n| n >= 1.0,
        )?;
        InvalidParameter::check(
            "memory_budget_bytes",
            self.memory_budget_bytes as f64,
            "at least 1 byte",
            |n| n >= 1.0,
        )?;
        Ok(())
    }

    /// `Err(MemoryBudget)` naming `path` when frames of `width` × `height` px would need more
    /// than [`SourceOptions::memory_budget_bytes`] ([`frame_memory_bytes`]).
    ///
    /// # Errors
    /// [`Error::MemoryBudget`].
    pub fn check_budget(&self, path: &Path, width: u32, height: u32) -> Result<()> {
        let needed = frame_memory_bytes(width, height, self.decode_threads);
        if needed > self.memory_budget_bytes {
            return Err(Error::MemoryBudget {
                path: path.to_path_buf(),
                width,
                height,
                needed_bytes: needed,
                budget_bytes: self.memory_budget_bytes,
            });
        }
        Ok(())
    }
}

/// One decoding thread per core ([`std::thread::available_parallelism`]; 1 when unknown).
pub fn default_decode_threads() -> usize {
    std::thread::available_parallelism().map_or(1, usize::from)
}
