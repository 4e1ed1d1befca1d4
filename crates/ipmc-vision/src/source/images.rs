//! Image directories: the frames of a directory of image files.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use image::GrayImage;

use super::decode::{DecodeLimit, DecodeScratch, MAX_DECODED_BYTES, decode_gray_into};
use super::natural::{file_name, natural_cmp};
use super::prefetch::Prefetch;
use super::{FrameSource, IMAGE_EXTENSIONS, SourceOptions};
use crate::error::io_error;
use crate::{Error, Result};
/// The frames of a directory of image files, in natural order of their file names.
///
/// Files with the extensions of [`IMAGE_EXTENSIONS`] (any case) are frames; other files and
/// subdirectories are ignored. Names are sorted with digit runs compared as numbers
/// (`frame_2` before `frame_10`), ties broken lexicographically. The format is sniffed from the
/// file's content (falling back to its extension).
///
/// **Decoding ahead.** With [`SourceOptions::decode_threads`] = N ≥ 2 (the default: one per
/// core), N threads decode the frames after the one being read, thread k the frames
/// ≡ k (mod N), each at most two frames ahead (one ready, one in decoding: 2N frame buffers
/// in all, none allocated per frame), so that tracking does not wait for the decoder and
/// decoding runs on every core. Frames, and errors, still arrive in order; the threads stop
/// when the sequence is dropped (each after the file it is decoding). With N = 1 each frame
/// is decoded on the calling thread when it is read.
///
/// 8- and 16-bit grayscale files are decoded into reused buffers (no allocation per frame
/// besides the decoder's own state); colour files are converted to luma through one image
/// allocated by `image`.
pub struct ImageSequence {
    dir: PathBuf,
    files: Arc<[PathBuf]>,
    width: u32,
    height: u32,
    /// Index of the next frame to read.
    next: usize,
    /// The first frame, decoded at open to learn the size and handed out by the first read.
    first: Option<GrayImage>,
    decode_threads: usize,
    /// What each file may decode to.
    limit: DecodeLimit,
    /// Buffers for decoding on the calling thread.
    scratch: DecodeScratch,
    /// The threads decoding ahead, from the first read on (N ≥ 2).
    prefetch: Option<Prefetch>,
}

impl std::fmt::Debug for ImageSequence {
    // Not derived: it would print every pixel of the cached first frame.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ImageSequence")
            .field("dir", &self.dir)
            .field("frames", &self.files.len())
            .field("width", &self.width)
            .field("height", &self.height)
            .field("next", &self.next)
            .field("decode_threads", &self.decode_threads)
            .finish_non_exhaustive()
    }
}

impl ImageSequence {
    /// Lists the image files of `dir` and decodes the first to learn the frame size; decodes
    /// ahead with the default [`SourceOptions`].
    ///
    /// # Errors
    /// [`Error::Io`] if `dir` is missing, not a directory or unreadable; [`Error::NoImages`] if
    /// it holds no image files; [`Error::Decode`] or [`Error::ImageTooSmall`] for a bad first
    /// frame.
    pub fn open(dir: impl AsRef<Path>) -> Result<Self> {
        Self::open_with(dir, &SourceOptions::default())
    }

    /// [`ImageSequence::open`] with `options`.
    ///
    /// # Errors
    /// As [`ImageSequence::open`].
    pub fn open_with(dir: impl AsRef<Path>, options: &SourceOptions) -> Result<Self> {
        let dir = dir.as_ref();
        let entries = std::fs::read_dir(dir).map_err(|e| io_error(dir, e))?;
        let mut files = Vec::new();
        for entry in entries {
            let path = entry.map_err(|e| io_error(dir, e))?.path();
            let is_image = path.extension().is_some_and(|ext| {
                IMAGE_EXTENSIONS
                    .iter()
                    .any(|known| ext.eq_ignore_ascii_case(known))
            });
            if is_image && path.is_file() {
                files.push(path);
            }
        }
        if files.is_empty() {
            return Err(Error::NoImages {
                dir: dir.to_path_buf(),
            });
        }
        files.sort_by(|a, b| natural_cmp(&file_name(a), &file_name(b)));
        let mut scratch = DecodeScratch::default();
        let mut first = GrayImage::new(0, 0);
        let first_limit = DecodeLimit {
            size: None,
            max_bytes: MAX_DECODED_BYTES.min(options.memory_budget_bytes),
            budget: *options,
        };
        decode_gray_into(&files[0], 0, &mut first, &mut scratch, first_limit)?;
        let (width, height) = first.dimensions();
        if width == 0 || height == 0 {
            return Err(Error::ImageTooSmall {
                what: "frame",
                width,
                height,
            });
        }
        options.check_budget(dir, width, height)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            files: files.into(),
            width,
            height,
            next: 0,
            first: Some(first),
            decode_threads: options.decode_threads,
            limit: DecodeLimit {
                size: Some((width, height)),
                ..first_limit
            },
            scratch,
            prefetch: None,
        })
    }

    /// The frame files, in reading order.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// Threads decoding frames (1: the calling thread only).
    pub fn decode_threads(&self) -> usize {
        self.decode_threads
    }

    /// Decodes frame `index` (never the cached first) into `frame`, from the decoding threads
    /// when there are any.
    fn decode_next(&mut self, index: usize, frame: &mut GrayImage) -> Result<()> {
        if self.decode_threads >= 2 && self.prefetch.is_none() {
            self.prefetch = Prefetch::start(&self.files, index, self.decode_threads, self.limit);
        }
        match &mut self.prefetch {
            Some(prefetch) if self.decode_threads >= 2 => {
                prefetch.take(index, frame, &self.files[index])
            }
            // One thread, or no thread could be started: decode here.
            _ => decode_gray_into(
                &self.files[index],
                index,
                frame,
                &mut self.scratch,
                self.limit,
            ),
        }
    }
}

impl FrameSource for ImageSequence {
    fn width(&self) -> u32 {
        self.width
    }

    fn height(&self) -> u32 {
        self.height
    }

    fn frame_count(&self) -> Option<usize> {
        Some(self.files.len())
    }

    fn fps(&self) -> Option<f64> {
        None
    }

    fn path(&self) -> &Path {
        &self.dir
    }

    fn frame_name(&self, index: usize) -> String {
        self.files.get(index).map_or_else(
            || format!("{}#{index}", self.dir.display()),
            |f| file_name(f),
        )
    }

    fn read_next_into(&mut self, frame: &mut GrayImage) -> Result<Option<usize>> {
        let index = self.next;
        if index >= self.files.len() {
            return Ok(None);
        }
        let decoded = match self.first.take() {
            Some(first) if index == 0 => {
                // Moved, not copied; start the decoding threads on the frames after it.
                *frame = first;
                if self.decode_threads >= 2 && self.files.len() > 1 && self.prefetch.is_none() {
                    self.prefetch =
                        Prefetch::start(&self.files, 1, self.decode_threads, self.limit);
                }
                Ok(())
            }
            _ => self.decode_next(index, frame),
        };
        let checked = decoded.and_then(|()| {
            let (found_width, found_height) = frame.dimensions();
            if (found_width, found_height) == (self.width, self.height) {
                Ok(())
            } else {
                Err(Error::FrameSize {
                    path: self.files[index].clone(),
                    width: self.width,
                    height: self.height,
                    found_width,
                    found_height,
                })
            }
        });
        if let Err(e) = checked {
            // The threads have gone past the failed frame: stop them, so that a retry reads
            // this frame again (and fails again), as without them.
            self.prefetch = None;
            return Err(e);
        }
        self.next += 1;
        Ok(Some(index))
    }
}
