//! Frame sources: the camera's frames in, as 8-bit grayscale images.
//!
//! A [`FrameSource`] hands out frames one at a time into a caller-owned [`GrayImage`], so a
//! tracker can reuse one buffer for the whole recording. Two sources exist:
//!
//! - [`ImageSequence`]: a directory of numbered image files (PNG, JPEG, TIFF, BMP), in natural
//!   order (`frame_2.png` before `frame_10.png`);
//! - [`Y4mSource`]: a YUV4MPEG2 stream (a `.y4m` file or standard input), the format `ffmpeg`
//!   writes for any video: `ffmpeg -i clip.mp4 -pix_fmt gray -f yuv4mpegpipe - | …`.
//!
//! [`open_frames`] picks one from a path. [`Timestamps`] gives each frame its time, from a frame
//! rate or from a `timestamps.csv` with a `t_s` column.
//!
//! **Off the critical path.** Decoding a 1080p PNG takes ~6–8 ms, tracking it ~0.1 ms: by
//! default ([`SourceOptions`], [`open_frames_with`]) an image directory is decoded by one
//! thread per core, and a Y4M stream is read ahead by a thread of its own, each thread at most
//! two frames ahead of the caller. Either holds a few frames at a time (two per thread, plus
//! the caller's), however long the recording.
//!
//! **Pixel convention.** The centre of pixel column `c` is at `x = c` and the centre of row `r`
//! at `y = r` (0-based), with `y` pointing down; pixel `(c, r)` covers `[c − ½, c + ½] ×
//! [r − ½, r + ½]`. Every position in px in this crate uses it.
//!
//! **Grayscale.** Colour frames become luma (Rec. 709 weights, as `image` computes them) and
//! 16-bit samples are scaled to 8 bits, `round(v / 257)`.
//!
//! ```
//! use ipmc_vision::source::{open_frames, GrayImage};
//!
//! let dir = std::env::temp_dir().join(format!("ipmc-vision-doc-source-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! for i in [10, 2] {
//!     GrayImage::from_pixel(4, 3, image::Luma([i as u8])).save(dir.join(format!("f_{i}.png"))).unwrap();
//! }
//!
//! let mut frames = open_frames(&dir)?;
//! assert_eq!((frames.width(), frames.height(), frames.frame_count()), (4, 3, Some(2)));
//! let mut frame = GrayImage::new(0, 0);
//! let mut values = Vec::new();
//! while let Some(index) = frames.read_next_into(&mut frame)? {
//!     values.push((index, frame[(0, 0)][0], frames.frame_name(index)));
//! }
//! // Natural order: f_2 before f_10.
//! assert_eq!(values, [(0, 2, "f_2.png".to_string()), (1, 10, "f_10.png".to_string())]);
//! # std::fs::remove_dir_all(&dir).unwrap();
//! # Ok::<(), ipmc_vision::Error>(())
//! ```

use std::cmp::Ordering;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError};
use std::thread::JoinHandle;

pub use image::GrayImage;
use image::ImageDecoder;

use crate::csv_io::{check_row_count, read_timed_columns};
use crate::error::io_error;
use crate::{Error, Result};
use ipmc_plant::InvalidParameter;

/// File extensions [`ImageSequence`] reads (compared case-insensitively).
pub const IMAGE_EXTENSIONS: [&str; 6] = ["png", "jpg", "jpeg", "tif", "tiff", "bmp"];

/// A sequence of frames of one size, read in order into a caller-owned buffer.
pub trait FrameSource {
    /// Frame width (px).
    fn width(&self) -> u32;

    /// Frame height (px).
    fn height(&self) -> u32;

    /// Number of frames, when known up front (image directories); `None` for streams.
    fn frame_count(&self) -> Option<usize>;

    /// Frame rate (frames per second) the source declares (a Y4M header); `None` when it
    /// declares none (image files).
    fn fps(&self) -> Option<f64>;

    /// The directory or file the frames come from (`-` for standard input).
    fn path(&self) -> &Path;

    /// A short human name for frame `index` (0-based), for messages and overlays: the file name
    /// in an image directory, `clip.y4m#12` in a stream.
    fn frame_name(&self, index: usize) -> String;

    /// Decodes the next frame into `frame`, resizing it only when its size differs, and returns
    /// the frame's 0-based index, or `Ok(None)` after the last frame.
    ///
    /// # Errors
    /// [`Error::Decode`] for a frame that cannot be decoded, [`Error::FrameSize`] for a frame
    /// whose size differs from the first, [`Error::Io`] for a read failure. After an error the
    /// source's position is unspecified.
    fn read_next_into(&mut self, frame: &mut GrayImage) -> Result<Option<usize>>;

    /// Like [`FrameSource::read_next_into`], into a newly allocated image.
    ///
    /// # Errors
    /// As [`FrameSource::read_next_into`].
    fn read_next(&mut self) -> Result<Option<(usize, GrayImage)>> {
        let mut frame = GrayImage::new(self.width(), self.height());
        Ok(self.read_next_into(&mut frame)?.map(|i| (i, frame)))
    }
}

/// Opens the frames at `path` with the default [`SourceOptions`]: a directory →
/// [`ImageSequence`]; `-` (standard input) or a file ending in `.y4m` → [`Y4mSource`].
///
/// # Errors
/// [`Error::Io`] if `path` does not exist or cannot be read; [`Error::Decode`] if it is a file
/// of another kind (or a bad first frame); the errors of [`ImageSequence::open`] and
/// [`Y4mSource::open`].
pub fn open_frames(path: &Path) -> Result<Box<dyn FrameSource>> {
    open_frames_with(path, &SourceOptions::default())
}

/// [`open_frames`] with `options` (how many threads decode ahead).
///
/// # Errors
/// As [`open_frames`]; [`SourceOptions::validate`]'s.
pub fn open_frames_with(path: &Path, options: &SourceOptions) -> Result<Box<dyn FrameSource>> {
    options.validate()?;
    if path == Path::new("-") {
        return Ok(Box::new(Y4mSource::open_with(path, options)?));
    }
    let meta = std::fs::metadata(path).map_err(|e| io_error(path, e))?;
    if meta.is_dir() {
        return Ok(Box::new(ImageSequence::open_with(path, options)?));
    }
    let is_y4m = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("y4m"));
    if is_y4m {
        return Ok(Box::new(Y4mSource::open_with(path, options)?));
    }
    Err(Error::Decode {
        path: path.to_path_buf(),
        message: "not a frame source: expected a directory of images (png, jpg, jpeg, tif, \
                  tiff, bmp), a .y4m file, or - for a YUV4MPEG2 stream on standard input"
            .to_owned(),
    })
}

// ---------------------------------------------------------------------------------------------
// Image directories

/// How a frame source reads: see [`open_frames_with`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SourceOptions {
    /// Threads that read and decode frames ahead of the caller, ≥ 1: an image directory's
    /// files are decoded by this many threads at once, a YUV4MPEG2 stream is read by one
    /// thread ahead (for any value ≥ 2). 1 does everything on the calling thread. Default
    /// [`default_decode_threads`].
    pub decode_threads: usize,
    /// Memory the frame buffers may take (bytes), ≥ 1: a source whose frames would need more
    /// ([`frame_memory_bytes`]: the decoding threads' buffers and the caller's) is refused with
    /// [`Error::MemoryBudget`] before any of them is allocated, and no single image is decoded
    /// into more than this. Default [`DEFAULT_MEMORY_BUDGET_BYTES`].
    pub memory_budget_bytes: u64,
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
    /// Checks the settings.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `decode_threads` when it is 0, or
    /// `memory_budget_bytes` when it is 0.
    pub fn validate(&self) -> Result<()> {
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

/// Largest decoded image accepted (bytes, all channels and bit depths): `image`'s own default
/// allocation limit, so a corrupt header cannot make us allocate gigabytes.
const MAX_DECODED_BYTES: u64 = 512 << 20;

/// What an image file may decode to: the size of the sequence's frames once known (a file
/// of another size is refused before it is decoded), and a cap on the decoded bytes.
#[derive(Debug, Clone, Copy)]
struct DecodeLimit {
    /// The sequence's frame size (px), once the first frame is decoded.
    size: Option<(u32, u32)>,
    /// Largest decoded image (bytes, all channels and bit depths).
    max_bytes: u64,
    /// The budget the source was opened with, for the messages.
    budget: SourceOptions,
}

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
    /// As [`ImageSequence::open`]; [`SourceOptions::validate`]'s.
    pub fn open_with(dir: impl AsRef<Path>, options: &SourceOptions) -> Result<Self> {
        options.validate()?;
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

/// Reusable buffers of one decoding thread.
#[derive(Debug, Default)]
struct DecodeScratch {
    /// 16-bit samples before they are scaled to 8 bits.
    wide: Vec<u8>,
}

/// Bytes read from an image file at a time: few system calls, a small fraction of a frame.
const FILE_BUFFER_BYTES: usize = 64 << 10;

/// Decodes the image file `path` (frame `index`) to 8-bit luma into `frame`, reusing its
/// buffer for 8- and 16-bit grayscale files.
fn decode_gray_into(
    path: &Path,
    index: usize,
    frame: &mut GrayImage,
    scratch: &mut DecodeScratch,
    limit: DecodeLimit,
) -> Result<()> {
    let bad = |message: String| Error::Decode {
        path: path.to_path_buf(),
        message: format!("frame {index}: {message}"),
    };
    let file = std::fs::File::open(path).map_err(|e| io_error(path, e))?;
    let mut reader = image::ImageReader::new(BufReader::with_capacity(FILE_BUFFER_BYTES, file));
    if let Ok(format) = image::ImageFormat::from_path(path) {
        reader.set_format(format);
    }
    let reader = reader
        .with_guessed_format()
        .map_err(|e| io_error(path, e))?;
    let decoder = reader.into_decoder().map_err(|e| bad(e.to_string()))?;
    let (w, h) = decoder.dimensions();
    if let Some((width, height)) = limit.size
        && (w, h) != (width, height)
    {
        // Refused before decoding: a huge odd frame costs no memory.
        return Err(Error::FrameSize {
            path: path.to_path_buf(),
            width,
            height,
            found_width: w,
            found_height: h,
        });
    }
    if limit.size.is_none() {
        // The first frame: refused from its header, before its pixels are allocated, when a
        // sequence of its size would not fit the budget.
        limit.budget.check_budget(path, w, h)?;
    }
    let total = decoder.total_bytes();
    if total > limit.max_bytes {
        if limit.max_bytes < MAX_DECODED_BYTES {
            return Err(Error::MemoryBudget {
                path: path.to_path_buf(),
                width: w,
                height: h,
                needed_bytes: total,
                budget_bytes: limit.budget.memory_budget_bytes,
            });
        }
        return Err(bad(format!("a {w}x{h} px image is too large to decode")));
    }
    let (pixels, total) = (w as usize * h as usize, total as usize);
    match decoder.color_type() {
        image::ColorType::L8 => {
            let mut buf = std::mem::take(frame).into_raw();
            buf.resize(pixels, 0);
            decoder
                .read_image(&mut buf)
                .map_err(|e| bad(e.to_string()))?;
            *frame = GrayImage::from_raw(w, h, buf)
                .ok_or_else(|| bad("the decoder returned too few pixels".to_owned()))?;
        }
        image::ColorType::L16 => {
            scratch.wide.resize(total, 0);
            decoder
                .read_image(&mut scratch.wide)
                .map_err(|e| bad(e.to_string()))?;
            if frame.dimensions() != (w, h) {
                *frame = GrayImage::new(w, h);
            }
            // `read_image` writes native-endian samples; round(v / 257) as `image` scales.
            for (dst, src) in frame.iter_mut().zip(scratch.wide.chunks_exact(2)) {
                let v = u32::from(u16::from_ne_bytes([src[0], src[1]]));
                *dst = ((v + 128) / 257) as u8;
            }
        }
        _ => {
            let image =
                image::DynamicImage::from_decoder(decoder).map_err(|e| bad(e.to_string()))?;
            *frame = image.into_luma8();
        }
    }
    Ok(())
}

/// The threads decoding an image directory ahead of the reader.
///
/// Thread k decodes frames `start + k`, `start + k + N`, … (a [`Producer`] each), so the
/// reader, taking the threads in turn, gets the frames in order.
struct Prefetch {
    /// The first frame decoded ahead.
    start: usize,
    threads: Vec<Producer>,
}

impl Prefetch {
    /// Starts `threads` threads (fewer when fewer frames remain) decoding `files[start..]`;
    /// `None` when the system would not start them.
    fn start(
        files: &Arc<[PathBuf]>,
        start: usize,
        threads: usize,
        limit: DecodeLimit,
    ) -> Option<Self> {
        let n = threads.min(files.len().saturating_sub(start)).max(1);
        let mut producers = Vec::with_capacity(n);
        for k in 0..n {
            let files = Arc::clone(files);
            let mut indices = (start + k..files.len()).step_by(n);
            let mut scratch = DecodeScratch::default();
            let producer = Producer::spawn(format!("ipmc-decode-{k}"), true, move |frame| {
                let Some(index) = indices.next() else {
                    return Ok(None);
                };
                decode_gray_into(&files[index], index, frame, &mut scratch, limit)
                    .map(|()| Some(index))
            });
            // Dropping `producers` stops the threads already started.
            producers.push(producer.ok()?);
        }
        Some(Self {
            start,
            threads: producers,
        })
    }

    /// Frame `index` (the next in order) into `frame`.
    fn take(&mut self, index: usize, frame: &mut GrayImage, path: &Path) -> Result<()> {
        let k = (index - self.start) % self.threads.len();
        match self.threads[k].take(frame) {
            Some(Ok(Some(i))) if i == index => Ok(()),
            Some(Err(e)) => Err(e),
            // The thread ended early or out of turn: it panicked on this file.
            _ => Err(Error::Decode {
                path: path.to_path_buf(),
                message: format!("frame {index}: the decoder failed (its thread stopped)"),
            }),
        }
    }
}

/// The file name of `path` as text (lossy), for sorting and messages.
fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// Natural order: runs of ASCII digits compare as numbers (of any length), other text
/// character by character; names equal that way fall back to plain lexicographic order, so
/// `f_02` and `f_2` still have a fixed order.
fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut x, mut y) = (a.as_bytes(), b.as_bytes());
    loop {
        match (x.first(), y.first()) {
            (None, None) => return a.cmp(b),
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(p), Some(q)) if p.is_ascii_digit() && q.is_ascii_digit() => {
                let (dx, rx) = split_digits(x);
                let (dy, ry) = split_digits(y);
                // Without leading zeros, a longer run is a larger number; equal lengths compare
                // digit by digit. No parsing, so no overflow.
                let (nx, ny) = (trim_zeros(dx), trim_zeros(dy));
                let by_value = nx.len().cmp(&ny.len()).then_with(|| nx.cmp(ny));
                if by_value != Ordering::Equal {
                    return by_value;
                }
                (x, y) = (rx, ry);
            }
            (Some(p), Some(q)) => {
                if p != q {
                    return p.cmp(q);
                }
                (x, y) = (&x[1..], &y[1..]);
            }
        }
    }
}

/// Splits off the leading run of ASCII digits.
fn split_digits(s: &[u8]) -> (&[u8], &[u8]) {
    let n = s.iter().take_while(|c| c.is_ascii_digit()).count();
    s.split_at(n)
}

/// Drops leading `0`s.
fn trim_zeros(digits: &[u8]) -> &[u8] {
    let n = digits.iter().take_while(|&&c| c == b'0').count();
    &digits[n..]
}

// ---------------------------------------------------------------------------------------------
// YUV4MPEG2

/// Longest stream or frame header line accepted (bytes), so garbage input fails fast.
const Y4M_MAX_LINE: u64 = 4096;

/// Largest frame accepted (px): 2²⁶ (8192 × 8192), beyond any lab camera, so a corrupt header cannot make us
/// allocate gigabytes.
const Y4M_MAX_PIXELS: usize = 1 << 26;

/// The colourspace (`C` tag) of a YUV4MPEG2 stream; only the luma plane is used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Y4mColourspace {
    /// `Cmono`: 8-bit luma only (`ffmpeg -pix_fmt gray`).
    Mono,
    /// `Cmono16`: 16-bit little-endian luma only (`ffmpeg -pix_fmt gray16le`).
    Mono16,
    /// `C420jpeg`: 4:2:0, JPEG chroma siting (the default when `C` is absent).
    C420Jpeg,
    /// `C420paldv`: 4:2:0, PAL-DV siting.
    C420Paldv,
    /// `C420mpeg2`: 4:2:0, MPEG-2 siting.
    C420Mpeg2,
    /// `C420`: 4:2:0.
    C420,
    /// `C422`: 4:2:2.
    C422,
    /// `C444`: 4:4:4.
    C444,
    /// `C444alpha`: 4:4:4 plus an alpha plane.
    C444Alpha,
}

impl Y4mColourspace {
    /// The header tag without the `C`, e.g. `"420jpeg"`.
    pub fn tag(self) -> &'static str {
        match self {
            Self::Mono => "mono",
            Self::Mono16 => "mono16",
            Self::C420Jpeg => "420jpeg",
            Self::C420Paldv => "420paldv",
            Self::C420Mpeg2 => "420mpeg2",
            Self::C420 => "420",
            Self::C422 => "422",
            Self::C444 => "444",
            Self::C444Alpha => "444alpha",
        }
    }

    fn from_tag(tag: &str) -> Option<Self> {
        Some(match tag {
            "mono" => Self::Mono,
            "mono16" => Self::Mono16,
            "420jpeg" => Self::C420Jpeg,
            "420paldv" => Self::C420Paldv,
            "420mpeg2" => Self::C420Mpeg2,
            "420" => Self::C420,
            "422" => Self::C422,
            "444" => Self::C444,
            "444alpha" => Self::C444Alpha,
            _ => return None,
        })
    }

    /// Bytes of the luma plane and of everything after it in one frame of `w × h` px.
    fn plane_bytes(self, w: usize, h: usize) -> (usize, usize) {
        let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
        let luma = w * h;
        match self {
            Self::Mono => (luma, 0),
            Self::Mono16 => (2 * luma, 0),
            Self::C420Jpeg | Self::C420Paldv | Self::C420Mpeg2 | Self::C420 => (luma, 2 * cw * ch),
            Self::C422 => (luma, 2 * cw * h),
            Self::C444 => (luma, 2 * luma),
            Self::C444Alpha => (luma, 3 * luma),
        }
    }
}

/// A YUV4MPEG2 (`.y4m`) stream: a header line, then per frame a `FRAME` line and the planes.
///
/// The luma plane is read straight into a frame buffer; chroma is skipped through one
/// scratch buffer allocated at open, so reading allocates nothing per frame. A clean end of
/// stream at a frame boundary ends the sequence; a frame cut short is an error naming it.
///
/// **Reading ahead.** With [`SourceOptions::decode_threads`] ≥ 2 (the default on a multi-core
/// machine) one thread reads the next frames while the caller works on the current one, at
/// most two ahead, into buffers that it and the caller exchange (three in all, none allocated
/// per frame); after an error every later read returns it again. Dropping the source stops the thread at its next hand-over,
/// waiting for it when reading a file (at most one frame's read), not when reading standard
/// input or another reader, so that a stalled pipe cannot hang the caller. With 1 the caller's
/// thread reads, into the caller's buffer.
pub struct Y4mSource {
    name: PathBuf,
    width: u32,
    height: u32,
    fps: Option<f64>,
    colourspace: Y4mColourspace,
    reading: Reading,
}

/// Where a [`Y4mSource`]'s frames are read.
enum Reading {
    /// On the caller's thread.
    Here(Y4mFrames),
    /// On a thread of its own, one frame ahead.
    Ahead(ReadAhead),
}

/// The frames of a YUV4MPEG2 stream, after its header.
struct Y4mFrames {
    name: PathBuf,
    reader: BufReader<Box<dyn Read + Send>>,
    width: u32,
    height: u32,
    colourspace: Y4mColourspace,
    /// Bytes of the luma plane as stored (twice the pixels for mono16).
    luma_bytes: usize,
    /// Bytes after the luma plane (chroma, alpha).
    rest_bytes: usize,
    /// Holds the skipped planes, and the 16-bit luma of mono16.
    scratch: Vec<u8>,
    /// The current `FRAME` line.
    line: Vec<u8>,
    next: usize,
    finished: bool,
}

impl std::fmt::Debug for Y4mSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Y4mSource")
            .field("name", &self.name)
            .field("width", &self.width)
            .field("height", &self.height)
            .field("fps", &self.fps)
            .field("colourspace", &self.colourspace)
            .field("read_ahead", &matches!(self.reading, Reading::Ahead(_)))
            .finish_non_exhaustive()
    }
}

impl Y4mSource {
    /// Opens a `.y4m` file, or standard input when `path` is `-`, and reads its header; reads
    /// ahead with the default [`SourceOptions`].
    ///
    /// # Errors
    /// [`Error::Io`] if the file cannot be opened; those of [`Y4mSource::from_reader`].
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        Self::open_with(path, &SourceOptions::default())
    }

    /// [`Y4mSource::open`] with `options`.
    ///
    /// # Errors
    /// As [`Y4mSource::open`]; [`SourceOptions::validate`]'s.
    pub fn open_with(path: impl AsRef<Path>, options: &SourceOptions) -> Result<Self> {
        let path = path.as_ref();
        if path == Path::new("-") {
            return Self::from_reader_with(std::io::stdin(), path, options);
        }
        let file = std::fs::File::open(path).map_err(|e| io_error(path, e))?;
        Self::start(file, path.to_path_buf(), options, true)
    }

    /// Reads a YUV4MPEG2 header from `reader`; `name` names the stream in errors (`-` for
    /// standard input). Reads ahead with the default [`SourceOptions`].
    ///
    /// # Errors
    /// [`Error::Decode`] for a missing or bad header (no `YUV4MPEG2` magic, no `W` or `H`, a bad
    /// `F` rate, an unknown `C` colourspace); [`Error::ImageTooSmall`] for a zero width or
    /// height; [`Error::Io`] for a read failure.
    pub fn from_reader(
        reader: impl Read + Send + 'static,
        name: impl Into<PathBuf>,
    ) -> Result<Self> {
        Self::from_reader_with(reader, name, &SourceOptions::default())
    }

    /// [`Y4mSource::from_reader`] with `options`.
    ///
    /// # Errors
    /// As [`Y4mSource::from_reader`]; [`SourceOptions::validate`]'s; [`Error::Io`] when the
    /// reading thread cannot be started.
    pub fn from_reader_with(
        reader: impl Read + Send + 'static,
        name: impl Into<PathBuf>,
        options: &SourceOptions,
    ) -> Result<Self> {
        Self::start(reader, name.into(), options, false)
    }

    /// Reads the header, then starts reading ahead if `options` ask for it (joining the thread
    /// on drop if `wait_on_drop`).
    fn start(
        reader: impl Read + Send + 'static,
        name: PathBuf,
        options: &SourceOptions,
        wait_on_drop: bool,
    ) -> Result<Self> {
        options.validate()?;
        let mut reader = BufReader::new(Box::new(reader) as Box<dyn Read + Send>);
        let bad = |message: String| Error::Decode {
            path: name.clone(),
            message,
        };
        let mut line = Vec::new();
        let n = read_line(&mut reader, &mut line).map_err(|e| io_error(&name, e))?;
        if n == 0 {
            return Err(bad("empty stream: expected a YUV4MPEG2 header".to_owned()));
        }
        let Some(text) = line.strip_suffix(b"\n") else {
            return Err(bad(
                "the YUV4MPEG2 header line is truncated or too long".to_owned()
            ));
        };
        let text = String::from_utf8_lossy(text);
        let mut tokens = text.split(' ').filter(|t| !t.is_empty());
        if tokens.next() != Some("YUV4MPEG2") {
            let start: String = text.chars().take(16).collect();
            return Err(bad(format!("not a YUV4MPEG2 stream (it starts {start:?})")));
        }
        let (mut width, mut height, mut fps) = (None, None, None);
        let mut colourspace = Y4mColourspace::C420Jpeg;
        for token in tokens {
            // Tags are one ASCII letter; split by bytes only there (the lossy text may hold
            // multi-byte U+FFFD).
            let Some(&tag) = token.as_bytes().first().filter(|c| c.is_ascii()) else {
                continue;
            };
            let value = &token[1..];
            let bad_value = |what: &str| bad(format!("bad {what} {token:?}"));
            match tag {
                b'W' => width = Some(parse_dim(value).ok_or_else(|| bad_value("width"))?),
                b'H' => height = Some(parse_dim(value).ok_or_else(|| bad_value("height"))?),
                b'F' => fps = parse_rate(value).ok_or_else(|| bad_value("frame rate"))?,
                b'C' => {
                    colourspace = Y4mColourspace::from_tag(value).ok_or_else(|| {
                        bad(format!(
                            "unsupported colourspace {token:?}: expected Cmono, Cmono16, \
                             C420jpeg, C420paldv, C420mpeg2, C420, C422, C444 or C444alpha"
                        ))
                    })?;
                }
                // Interlacing, aspect ratio and X extensions do not change the luma plane.
                _ => {}
            }
        }
        let width = width.ok_or_else(|| bad("the header has no W (width)".to_owned()))?;
        let height = height.ok_or_else(|| bad("the header has no H (height)".to_owned()))?;
        if width == 0 || height == 0 {
            return Err(Error::ImageTooSmall {
                what: "Y4M frame",
                width,
                height,
            });
        }
        let (w, h) = (width as usize, height as usize);
        if w.checked_mul(h).is_none_or(|px| px > Y4M_MAX_PIXELS) {
            return Err(bad(format!("frame size {width}x{height} px is too large")));
        }
        options.check_budget(&name, width, height)?;
        let (luma_bytes, rest_bytes) = colourspace.plane_bytes(w, h);
        let scratch_len = if colourspace == Y4mColourspace::Mono16 {
            luma_bytes
        } else {
            rest_bytes
        };
        let frames = Y4mFrames {
            name: name.clone(),
            reader,
            width,
            height,
            colourspace,
            luma_bytes,
            rest_bytes,
            scratch: vec![0; scratch_len],
            line,
            next: 0,
            finished: false,
        };
        let reading = if options.decode_threads >= 2 {
            Reading::Ahead(ReadAhead::start(frames, wait_on_drop)?)
        } else {
            Reading::Here(frames)
        };
        Ok(Self {
            name,
            width,
            height,
            fps,
            colourspace,
            reading,
        })
    }

    /// The stream's colourspace.
    pub fn colourspace(&self) -> Y4mColourspace {
        self.colourspace
    }
}

impl Y4mFrames {
    /// A `Decode` error about frame `index`.
    fn frame_error(&self, index: usize, message: &str) -> Error {
        Error::Decode {
            path: self.name.clone(),
            message: format!("frame {index}: {message}"),
        }
    }

    /// Fills `buf` from the stream, calling a short read a truncated `what` of frame `index`.
    fn read_plane(
        reader: &mut BufReader<Box<dyn Read + Send>>,
        buf: &mut [u8],
        name: &Path,
        index: usize,
        what: &str,
    ) -> Result<()> {
        reader.read_exact(buf).map_err(|e| {
            if e.kind() == std::io::ErrorKind::UnexpectedEof {
                Error::Decode {
                    path: name.to_path_buf(),
                    message: format!(
                        "frame {index}: truncated: the stream ends inside its {what} ({} bytes expected)",
                        buf.len()
                    ),
                }
            } else {
                io_error(name, e)
            }
        })
    }
}

impl FrameSource for Y4mSource {
    fn width(&self) -> u32 {
        self.width
    }

    fn height(&self) -> u32 {
        self.height
    }

    fn frame_count(&self) -> Option<usize> {
        None
    }

    fn fps(&self) -> Option<f64> {
        self.fps
    }

    fn path(&self) -> &Path {
        &self.name
    }

    fn frame_name(&self, index: usize) -> String {
        format!("{}#{index}", file_name(&self.name))
    }

    fn read_next_into(&mut self, frame: &mut GrayImage) -> Result<Option<usize>> {
        match &mut self.reading {
            Reading::Here(frames) => frames.read_next_into(frame),
            Reading::Ahead(ahead) => ahead.read_next_into(frame),
        }
    }
}

impl Y4mFrames {
    /// The next frame into `frame` (resized only when its size differs): its index, or `None`
    /// at the end of the stream.
    fn read_next_into(&mut self, frame: &mut GrayImage) -> Result<Option<usize>> {
        if self.finished {
            return Ok(None);
        }
        let index = self.next;
        let n = read_line(&mut self.reader, &mut self.line).map_err(|e| io_error(&self.name, e))?;
        if n == 0 {
            self.finished = true;
            return Ok(None);
        }
        if !self.line.ends_with(b"\n") {
            // A cut-off `FRAME` line is a truncated stream; anything else is not Y4M.
            let cut_frame_line =
                b"FRAME".starts_with(&self.line) || self.line.starts_with(b"FRAME ");
            if cut_frame_line {
                return Err(
                    self.frame_error(index, "truncated: the stream ends inside its FRAME header")
                );
            }
        }
        let is_frame = self
            .line
            .strip_prefix(b"FRAME")
            .is_some_and(|rest| rest.first().is_some_and(|&c| c == b' ' || c == b'\n'));
        if !is_frame {
            let start: String = String::from_utf8_lossy(&self.line)
                .chars()
                .take(16)
                .collect();
            return Err(
                self.frame_error(index, &format!("expected a FRAME header, found {start:?}"))
            );
        }
        if frame.dimensions() != (self.width, self.height) {
            *frame = GrayImage::new(self.width, self.height);
        }
        if self.colourspace == Y4mColourspace::Mono16 {
            let raw = &mut self.scratch[..self.luma_bytes];
            Self::read_plane(&mut self.reader, raw, &self.name, index, "luma plane")?;
            for (dst, src) in frame.iter_mut().zip(raw.chunks_exact(2)) {
                let v = u32::from(u16::from_le_bytes([src[0], src[1]]));
                // round(v / 257): 65535 ↦ 255; fits in u8 since v ≤ 65535.
                *dst = ((v + 128) / 257) as u8;
            }
        } else {
            let luma: &mut [u8] = frame;
            Self::read_plane(&mut self.reader, luma, &self.name, index, "luma plane")?;
            let rest = &mut self.scratch[..self.rest_bytes];
            Self::read_plane(&mut self.reader, rest, &self.name, index, "chroma planes")?;
        }
        self.next += 1;
        Ok(Some(index))
    }
}

/// The thread reading a YUV4MPEG2 stream ahead (see [`Y4mSource`]).
struct ReadAhead {
    thread: Producer,
    /// The stream's name and the next frame's index (for a thread that stopped unannounced).
    name: PathBuf,
    next: usize,
    /// Set once the thread has said its last: the end (`Ok`) or an error, returned again.
    over: Option<Result<()>>,
}

impl ReadAhead {
    fn start(mut frames: Y4mFrames, join_on_drop: bool) -> Result<Self> {
        let name = frames.name.clone();
        let thread = Producer::spawn("ipmc-y4m-read".to_owned(), join_on_drop, move |frame| {
            frames.read_next_into(frame)
        })
        .map_err(|e| {
            io_error(
                name.clone(),
                std::io::Error::new(e.kind(), format!("cannot start the thread reading it: {e}")),
            )
        })?;
        Ok(Self {
            thread,
            name,
            next: 0,
            over: None,
        })
    }

    fn read_next_into(&mut self, frame: &mut GrayImage) -> Result<Option<usize>> {
        if let Some(over) = &self.over {
            return over.clone().map(|()| None);
        }
        let taken = self.thread.take(frame).unwrap_or_else(|| {
            Err(Error::Decode {
                path: self.name.clone(),
                message: format!("frame {}: the reading thread stopped", self.next),
            })
        });
        match taken {
            Ok(Some(index)) => {
                self.next = index + 1;
                Ok(Some(index))
            }
            Ok(None) => {
                self.over = Some(Ok(()));
                Ok(None)
            }
            Err(e) => {
                self.over = Some(Err(e.clone()));
                Err(e)
            }
        }
    }
}

/// Reads one header line (with its `\n`, at most [`Y4M_MAX_LINE`] bytes) into `line`,
/// returning the bytes read (0 at end of stream).
fn read_line(reader: &mut impl BufRead, line: &mut Vec<u8>) -> std::io::Result<usize> {
    line.clear();
    reader.take(Y4M_MAX_LINE).read_until(b'\n', line)
}

/// A Y4M `W` or `H` value.
fn parse_dim(value: &str) -> Option<u32> {
    value.parse().ok()
}

/// A Y4M `F` value `num:den`: `Some(None)` for the “unknown” `0:0`, `None` if malformed.
fn parse_rate(value: &str) -> Option<Option<f64>> {
    let (num, den) = value.split_once(':')?;
    let (num, den): (u64, u64) = (num.parse().ok()?, den.parse().ok()?);
    match (num, den) {
        (0, 0) => Some(None),
        (0, _) | (_, 0) => None,
        _ => Some(Some(num as f64 / den as f64)),
    }
}

// ---------------------------------------------------------------------------------------------
// Reading ahead

/// Frame buffers a reading thread may own: one it fills while the reader holds the one before
/// and the next waits in the channel. With one, every frame would wait for its buffer to come
/// back (two thread wake-ups, ~0.1 ms on a VM, per frame); more would only hold more memory.
const BUFFERS_PER_THREAD: usize = 2;

/// What a reading thread hands over: a frame and its index, the end, or an error.
type Produced = Result<Option<(usize, GrayImage)>>;

/// A thread filling frame buffers ahead of the reader, in order: it sends each frame on a
/// one-slot channel and gets a buffer back for each one taken, so it owns at most
/// [`BUFFERS_PER_THREAD`] and allocates none after the first.
struct Producer {
    frames: Option<Receiver<Produced>>,
    buffers: Option<SyncSender<GrayImage>>,
    thread: Option<JoinHandle<()>>,
    /// Join the thread on drop (it must not be able to block for long).
    join_on_drop: bool,
}

impl Producer {
    /// Starts a thread calling `fill` for each frame until it returns the end or an error (both
    /// handed over) or the reader is gone.
    fn spawn(
        name: String,
        join_on_drop: bool,
        mut fill: impl FnMut(&mut GrayImage) -> Result<Option<usize>> + Send + 'static,
    ) -> std::io::Result<Self> {
        let (frame_tx, frame_rx) = std::sync::mpsc::sync_channel(1);
        let (buffer_tx, buffer_rx) = std::sync::mpsc::sync_channel(BUFFERS_PER_THREAD);
        let thread = std::thread::Builder::new().name(name).spawn(move || {
            let mut owned = 0;
            loop {
                let mut frame = match buffer_rx.try_recv() {
                    Ok(buffer) => buffer,
                    Err(TryRecvError::Empty) if owned < BUFFERS_PER_THREAD => {
                        owned += 1;
                        GrayImage::new(0, 0)
                    }
                    // Every buffer is out: one comes back as soon as the reader takes a frame.
                    Err(TryRecvError::Empty) => match buffer_rx.recv() {
                        Ok(buffer) => buffer,
                        Err(_) => return,
                    },
                    Err(TryRecvError::Disconnected) => return,
                };
                let produced = fill(&mut frame).map(|read| read.map(|index| (index, frame)));
                let more = matches!(produced, Ok(Some(_)));
                if frame_tx.send(produced).is_err() || !more {
                    return;
                }
            }
        })?;
        Ok(Self {
            frames: Some(frame_rx),
            buffers: Some(buffer_tx),
            thread: Some(thread),
            join_on_drop,
        })
    }

    /// The next thing the thread hands over, with a frame moved into `frame`, whose previous
    /// buffer goes back to the thread; `None` if the thread stopped without a word (it
    /// panicked).
    fn take(&mut self, frame: &mut GrayImage) -> Option<Result<Option<usize>>> {
        let produced = self.frames.as_ref()?.recv().ok()?;
        Some(produced.map(|read| {
            read.map(|(index, image)| {
                let previous = std::mem::replace(frame, image);
                if let Some(buffers) = &self.buffers {
                    // Never full (the thread owns at most that many); fails only if the
                    // thread is gone.
                    let _ = buffers.try_send(previous);
                }
                index
            })
        }))
    }
}

impl Drop for Producer {
    fn drop(&mut self) {
        // Without the reader's ends of the channels the thread's next hand-over (or wait for a
        // buffer) fails and it returns, after at most the frame it is filling.
        self.frames = None;
        self.buffers = None;
        if let Some(thread) = self.thread.take()
            && self.join_on_drop
        {
            let _ = thread.join();
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Timestamps

/// The time of each frame (s): finite and strictly increasing.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Timestamps {
    t_s: Vec<f64>,
}

impl Timestamps {
    /// `n_frames` frames at a steady rate: frame `i` at `i / fps_hz` s.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] unless `fps_hz` is finite and positive.
    pub fn from_fps(fps_hz: f64, n_frames: usize) -> Result<Self> {
        InvalidParameter::check("fps_hz", fps_hz, "a finite frame rate > 0 (1/s)", |f| {
            f > 0.0
        })?;
        Ok(Self {
            t_s: (0..n_frames).map(|i| i as f64 / fps_hz).collect(),
        })
    }

    /// Checks and wraps frame times (s).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if a time is not finite or the times do not strictly
    /// increase.
    pub fn new(t_s: Vec<f64>) -> Result<Self> {
        if let Some(&value) = t_s.iter().find(|t| !t.is_finite()) {
            return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "t_s",
                value,
                expected: "finite times (s)",
            }));
        }
        if let Some(w) = t_s.windows(2).find(|w| w[1] <= w[0]) {
            return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "t_s",
                value: w[1],
                expected: "strictly increasing times (s)",
            }));
        }
        Ok(Self { t_s })
    }

    /// Reads the `t_s` column (s) of a CSV (other columns ignored), one row per frame.
    ///
    /// # Errors
    /// [`Error::Io`] if the file cannot be read; [`Error::Csv`] naming the line for a missing
    /// `t_s` column, a cell that is not a finite number or a time that does not exceed the
    /// previous one; [`Error::FramesMismatch`] (“timestamps.csv has N rows for M frames”)
    /// unless there are exactly `n_frames` rows.
    pub fn read_csv(path: impl AsRef<Path>, n_frames: usize) -> Result<Self> {
        let path = path.as_ref();
        let [t_s] = read_timed_columns(path, ["t_s"])?;
        check_row_count(path, t_s.len(), n_frames)?;
        Ok(Self { t_s })
    }

    /// Reads the `t_s` column like [`Timestamps::read_csv`], for a stream whose frame count is
    /// not known yet: the count is checked when the stream ends
    /// ([`crate::pipeline::track_source`] does).
    ///
    /// # Errors
    /// As [`Timestamps::read_csv`], without the row-count check.
    pub fn read_csv_any(path: impl AsRef<Path>) -> Result<Self> {
        let [t_s] = read_timed_columns(path.as_ref(), ["t_s"])?;
        Ok(Self { t_s })
    }

    /// The times (s).
    pub fn t_s(&self) -> &[f64] {
        &self.t_s
    }

    /// The times (s), unwrapped.
    pub fn into_vec(self) -> Vec<f64> {
        self.t_s
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// Whether there are no frames.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }
}

/// Reads the `t_s` column (s) of a timestamps CSV with exactly `n_frames` rows; see
/// [`Timestamps::read_csv`].
///
/// # Errors
/// As [`Timestamps::read_csv`].
pub fn read_timestamps_csv(path: impl AsRef<Path>, n_frames: usize) -> Result<Vec<f64>> {
    Timestamps::read_csv(path, n_frames).map(Timestamps::into_vec)
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{ImageBuffer, Luma, Rgb, RgbImage};
    use std::io::Cursor;
    use std::sync::atomic::{AtomicUsize, Ordering as AtomicOrdering};

    /// A fresh temporary directory, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(tag: &str) -> Self {
            static NEXT: AtomicUsize = AtomicUsize::new(0);
            let n = NEXT.fetch_add(1, AtomicOrdering::Relaxed);
            let dir = std::env::temp_dir().join(format!(
                "ipmc-vision-test-source-{tag}-{}-{n}",
                std::process::id()
            ));
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap();
            Self(dir)
        }

        fn join(&self, name: &str) -> PathBuf {
            self.0.join(name)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    /// A 5×3 gradient, different per `seed`.
    fn gradient(seed: u8) -> GrayImage {
        GrayImage::from_fn(5, 3, |x, y| {
            Luma([seed.wrapping_add((10 * x + 50 * y) as u8)])
        })
    }

    fn read_all(source: &mut dyn FrameSource) -> Vec<GrayImage> {
        let mut frame = GrayImage::new(0, 0);
        let mut out = Vec::new();
        while let Some(i) = source.read_next_into(&mut frame).unwrap() {
            assert_eq!(i, out.len());
            out.push(frame.clone());
        }
        out
    }

    #[test]
    fn natural_order() {
        let mut names = vec![
            "frame_10.png",
            "frame_2.png",
            "frame_1.png",
            "frame_02.png",
            "frame_002.png",
            "Frame_3.png",
            "frame_99999999999999999999999.png",
            "frame_100.png",
            "a.png",
            "frame_2a.png",
            "frame_2.jpg",
        ];
        names.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            names,
            [
                "Frame_3.png",
                "a.png",
                "frame_1.png",
                // Equal numbers, so the text after them decides; only then the leading zeros.
                "frame_2.jpg",
                "frame_002.png",
                "frame_02.png",
                "frame_2.png",
                "frame_2a.png",
                "frame_10.png",
                "frame_100.png",
                "frame_99999999999999999999999.png",
            ]
        );
    }

    #[test]
    fn directory_in_natural_order_ignoring_other_files() {
        let dir = TempDir::new("order");
        for (i, name) in ["f_10.png", "f_2.PNG", "f_1.png"].iter().enumerate() {
            gradient(i as u8)
                .save_with_format(dir.join(name), image::ImageFormat::Png)
                .unwrap();
        }
        std::fs::write(dir.join("notes.txt"), "not a frame").unwrap();
        std::fs::write(dir.join("f_0.csv"), "t_s\n").unwrap();
        std::fs::create_dir(dir.join("sub.png")).unwrap();

        let mut seq = ImageSequence::open(&dir.0).unwrap();
        let names: Vec<_> = seq.files().iter().map(|f| file_name(f)).collect();
        assert_eq!(names, ["f_1.png", "f_2.PNG", "f_10.png"]);
        assert_eq!((seq.width(), seq.height()), (5, 3));
        assert_eq!(seq.frame_count(), Some(3));
        assert_eq!(seq.fps(), None);
        assert_eq!(seq.path(), dir.0);
        assert_eq!(seq.frame_name(1), "f_2.PNG");
        let frames = read_all(&mut seq);
        assert_eq!(frames, [gradient(2), gradient(1), gradient(0)]);
        // The end is sticky.
        assert_eq!(seq.read_next_into(&mut GrayImage::new(1, 1)).unwrap(), None);
    }

    #[test]
    fn gray_rgb_and_16_bit_png() {
        let dir = TempDir::new("png");
        gradient(7).save(dir.join("a_0.png")).unwrap();
        let rgb = RgbImage::from_fn(5, 3, |x, _| match x {
            0 => Rgb([255, 0, 0]),
            1 => Rgb([0, 255, 0]),
            2 => Rgb([0, 0, 255]),
            _ => Rgb([77, 77, 77]),
        });
        rgb.save(dir.join("a_1.png")).unwrap();
        let deep: ImageBuffer<Luma<u16>, Vec<u16>> = ImageBuffer::from_fn(5, 3, |x, _| {
            Luma([[0, 25_700, 65_535, 1000, 128][x as usize]])
        });
        deep.save(dir.join("a_2.png")).unwrap();

        let mut seq = open_frames(&dir.0).unwrap();
        let frames = read_all(seq.as_mut());
        assert_eq!(frames[0], gradient(7));
        let row: Vec<u8> = (0..5).map(|x| frames[1][(x, 1)][0]).collect();
        // Rec. 709 luma: 0.2126 R + 0.7152 G + 0.0722 B, truncated.
        assert_eq!(row, [54, 182, 18, 77, 77]);
        let row: Vec<u8> = (0..5).map(|x| frames[2][(x, 2)][0]).collect();
        // round(v / 257)
        assert_eq!(row, [0, 100, 255, 4, 0]);
    }

    #[test]
    fn jpeg_bmp_and_tiff_decode() {
        let dir = TempDir::new("formats");
        let flat = GrayImage::from_pixel(16, 8, Luma([120]));
        flat.save(dir.join("b_1.jpg")).unwrap();
        RgbImage::from_pixel(16, 8, Rgb([120, 120, 120]))
            .save(dir.join("b_2.jpeg"))
            .unwrap();
        let bmp = GrayImage::from_fn(16, 8, |x, y| Luma([(x * 8 + y) as u8]));
        RgbImage::from_fn(16, 8, |x, y| {
            let v = (x * 8 + y) as u8;
            Rgb([v, v, v])
        })
        .save(dir.join("b_3.bmp"))
        .unwrap();
        bmp.save(dir.join("b_4.tif")).unwrap();
        bmp.save(dir.join("b_5.TIFF")).unwrap();

        let mut seq = ImageSequence::open(&dir.0).unwrap();
        assert_eq!(seq.files().len(), 5);
        let frames = read_all(&mut seq);
        for jpeg in &frames[..2] {
            assert!(jpeg.pixels().all(|p| p[0].abs_diff(120) <= 1), "{jpeg:?}");
        }
        assert_eq!(frames[2], bmp);
        assert_eq!(frames[3], bmp);
        assert_eq!(frames[4], bmp);
    }

    #[test]
    fn missing_or_not_a_directory_is_io() {
        let dir = TempDir::new("missing");
        let missing = dir.join("nope");
        assert!(matches!(
            ImageSequence::open(&missing),
            Err(Error::Io { path, .. }) if path == missing
        ));
        assert!(matches!(open_frames(&missing), Err(Error::Io { path, .. }) if path == missing));
        let file = dir.join("file.png");
        gradient(0).save(&file).unwrap();
        assert!(matches!(ImageSequence::open(&file), Err(Error::Io { path, .. }) if path == file));
    }

    #[test]
    fn directory_without_images() {
        let dir = TempDir::new("empty");
        assert!(matches!(
            ImageSequence::open(&dir.0),
            Err(Error::NoImages { dir: d }) if d == dir.0
        ));
        std::fs::write(dir.join("readme.md"), "# frames go here").unwrap();
        assert!(matches!(open_frames(&dir.0), Err(Error::NoImages { .. })));
    }

    #[test]
    fn truncated_png_names_the_file() {
        let dir = TempDir::new("truncated");
        gradient(0).save(dir.join("c_1.png")).unwrap();
        gradient(1).save(dir.join("c_2.png")).unwrap();
        let bytes = std::fs::read(dir.join("c_2.png")).unwrap();
        std::fs::write(dir.join("c_2.png"), &bytes[..bytes.len() / 2]).unwrap();

        let mut seq = ImageSequence::open(&dir.0).unwrap();
        let mut frame = GrayImage::new(0, 0);
        assert_eq!(seq.read_next_into(&mut frame).unwrap(), Some(0));
        match seq.read_next_into(&mut frame) {
            Err(Error::Decode { path, message }) => {
                assert_eq!(path, dir.join("c_2.png"));
                assert!(message.contains("frame 1"), "{message}");
            }
            other => panic!("{other:?}"),
        }

        // A bad first frame fails at open; so does a text file named like an image.
        std::fs::write(dir.join("c_0.png"), "not a png").unwrap();
        assert!(matches!(
            ImageSequence::open(&dir.0),
            Err(Error::Decode { path, .. }) if path == dir.join("c_0.png")
        ));
    }

    #[test]
    fn different_frame_size_names_the_file() {
        let dir = TempDir::new("size");
        gradient(0).save(dir.join("d_1.png")).unwrap();
        GrayImage::new(6, 3).save(dir.join("d_2.png")).unwrap();
        let mut seq = ImageSequence::open(&dir.0).unwrap();
        let mut frame = GrayImage::new(0, 0);
        seq.read_next_into(&mut frame).unwrap();
        assert_eq!(
            seq.read_next_into(&mut frame),
            Err(Error::FrameSize {
                path: dir.join("d_2.png"),
                width: 5,
                height: 3,
                found_width: 6,
                found_height: 3,
            })
        );
    }

    /// `n` frames of 24×16 in `dir` (`p_0.png` …), in the formats a lab's camera writes, in
    /// turn: 8-bit gray PNG, 16-bit gray PNG, RGB PNG, BMP, TIFF, JPEG.
    fn mixed_frames(dir: &TempDir, n: usize) -> Vec<PathBuf> {
        (0..n)
            .map(|i| {
                let seed = (i * 37) as u32;
                let gray = GrayImage::from_fn(24, 16, |x, y| Luma([(x * 9 + y * 5 + seed) as u8]));
                let ext = ["png", "png", "png", "bmp", "tif", "jpg"][i % 6];
                let path = dir.join(&format!("p_{i}.{ext}"));
                match i % 6 {
                    1 => ImageBuffer::<Luma<u16>, Vec<u16>>::from_fn(24, 16, |x, y| {
                        Luma([(x * 2711 + y * 1013 + seed * 97) as u16])
                    })
                    .save(&path)
                    .unwrap(),
                    2 | 3 => RgbImage::from_fn(24, 16, |x, y| {
                        Rgb([(x * 9 + seed) as u8, (y * 13) as u8, (x + y + seed) as u8])
                    })
                    .save(&path)
                    .unwrap(),
                    _ => gray.save(&path).unwrap(),
                }
                path
            })
            .collect()
    }

    fn open_threads(dir: &TempDir, threads: usize) -> ImageSequence {
        ImageSequence::open_with(
            &dir.0,
            &SourceOptions {
                decode_threads: threads,
                ..SourceOptions::default()
            },
        )
        .unwrap()
    }

    #[test]
    fn decoding_ahead_gives_the_same_frames_in_order() {
        let dir = TempDir::new("prefetch");
        let files = mixed_frames(&dir, 23);
        // What `image` itself makes of each file: the reused-buffer paths must agree.
        let expected: Vec<GrayImage> = files
            .iter()
            .map(|f| image::open(f).unwrap().into_luma8())
            .collect();
        for threads in [1, 2, 3, 8, 64] {
            let mut seq = open_threads(&dir, threads);
            assert_eq!(seq.decode_threads(), threads);
            assert!(read_all(&mut seq) == expected, "{threads} threads");
            assert_eq!(seq.read_next_into(&mut GrayImage::new(0, 0)).unwrap(), None);
        }
        assert!(matches!(
            ImageSequence::open_with(
                &dir.0,
                &SourceOptions {
                    decode_threads: 0,
                    ..SourceOptions::default()
                }
            ),
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "decode_threads",
                ..
            }))
        ));
        assert!(SourceOptions::default().decode_threads >= 1);
    }

    #[test]
    fn sixteen_bit_gray_scales_as_image_does() {
        let dir = TempDir::new("deep");
        // Every 16-bit value once.
        let deep: ImageBuffer<Luma<u16>, Vec<u16>> =
            ImageBuffer::from_fn(256, 256, |x, y| Luma([(y * 256 + x) as u16]));
        deep.save(dir.join("deep.png")).unwrap();
        let mut frame = GrayImage::new(0, 0);
        let mut scratch = DecodeScratch::default();
        decode_gray_into(
            &dir.join("deep.png"),
            0,
            &mut frame,
            &mut scratch,
            DecodeLimit {
                size: None,
                max_bytes: MAX_DECODED_BYTES,
                budget: SourceOptions::default(),
            },
        )
        .unwrap();
        let via_image = image::DynamicImage::ImageLuma16(deep).into_luma8();
        assert!(frame == via_image);
    }

    #[test]
    fn one_thread_reuses_the_callers_buffer() {
        let dir = TempDir::new("reuse");
        for i in 0..4 {
            gradient(i).save(dir.join(&format!("r_{i}.png"))).unwrap();
        }
        let mut seq = open_threads(&dir, 1);
        let mut frame = GrayImage::new(0, 0);
        seq.read_next_into(&mut frame).unwrap();
        let buffer = frame.as_ptr();
        for i in 1..4 {
            assert_eq!(seq.read_next_into(&mut frame).unwrap(), Some(i));
            assert_eq!(frame, gradient(i as u8));
            assert_eq!(
                frame.as_ptr(),
                buffer,
                "frame {i} was decoded into a new buffer"
            );
        }
    }

    #[test]
    fn a_bad_file_mid_sequence_is_reported_in_order() {
        let dir = TempDir::new("corrupt");
        let files = mixed_frames(&dir, 14);
        // Frame 7 truncated (a 16-bit PNG cut in half), frame 10 of another size.
        let bytes = std::fs::read(&files[7]).unwrap();
        std::fs::write(&files[7], &bytes[..bytes.len() / 2]).unwrap();
        for threads in [1, 2, 3, 5] {
            let mut seq = open_threads(&dir, threads);
            let mut frame = GrayImage::new(0, 0);
            for i in 0..7 {
                assert_eq!(
                    seq.read_next_into(&mut frame).unwrap(),
                    Some(i),
                    "{threads}"
                );
            }
            // The error names the file and the frame, and a retry fails the same way.
            for _ in 0..2 {
                match seq.read_next_into(&mut frame) {
                    Err(Error::Decode { path, message }) => {
                        assert_eq!(path, files[7], "{threads} threads");
                        assert!(message.contains("frame 7"), "{message}");
                    }
                    other => panic!("{threads} threads: {other:?}"),
                }
            }
        }
        std::fs::write(&files[7], &bytes).unwrap();
        GrayImage::new(5, 5).save(&files[10]).unwrap();
        for threads in [1, 2, 4] {
            let mut seq = open_threads(&dir, threads);
            let mut frame = GrayImage::new(0, 0);
            for i in 0..10 {
                assert_eq!(
                    seq.read_next_into(&mut frame).unwrap(),
                    Some(i),
                    "{threads}"
                );
            }
            assert!(matches!(
                seq.read_next_into(&mut frame),
                Err(Error::FrameSize { path, found_width: 5, .. }) if path == files[10]
            ));
        }
    }

    #[test]
    fn dropping_mid_stream_stops_the_threads() {
        let dir = TempDir::new("drop");
        mixed_frames(&dir, 40);
        let (done_tx, done_rx) = std::sync::mpsc::channel();
        let dir_path = dir.0.clone();
        std::thread::spawn(move || {
            let options = SourceOptions {
                decode_threads: 4,
                ..SourceOptions::default()
            };
            // Dropped before reading, after the first frame (the threads fill their slots
            // and wait), and in the middle.
            for reads in [0, 1, 2, 9] {
                let mut seq = ImageSequence::open_with(&dir_path, &options).unwrap();
                let mut frame = GrayImage::new(0, 0);
                for _ in 0..reads {
                    seq.read_next_into(&mut frame).unwrap();
                }
                std::thread::sleep(std::time::Duration::from_millis(20));
                drop(seq);
            }
            done_tx.send(()).unwrap();
        });
        done_rx
            .recv_timeout(std::time::Duration::from_secs(30))
            .expect("dropping an ImageSequence mid-stream hangs");
    }

    #[test]
    fn read_next_allocates_a_frame() {
        let dir = TempDir::new("next");
        gradient(3).save(dir.join("e.bmp")).unwrap();
        let mut seq = ImageSequence::open(&dir.0).unwrap();
        assert_eq!(seq.read_next().unwrap(), Some((0, gradient(3))));
        assert_eq!(seq.read_next().unwrap(), None);
    }

    /// A Y4M stream of `frames` frames, each with luma `luma(i)` and `chroma` bytes of 0x80.
    fn y4m(header: &str, frames: &[Vec<u8>], chroma: usize) -> Vec<u8> {
        let mut out = format!("{header}\n").into_bytes();
        for (i, luma) in frames.iter().enumerate() {
            out.extend_from_slice(if i % 2 == 0 {
                b"FRAME\n"
            } else {
                b"FRAME Ixyz\n"
            });
            out.extend_from_slice(luma);
            out.extend(std::iter::repeat_n(0x80, chroma));
        }
        out
    }

    /// A Y4M source read on the calling thread (the buffer tests below rely on it).
    fn y4m_source(bytes: Vec<u8>) -> Result<Y4mSource> {
        y4m_source_with(bytes, 1)
    }

    fn y4m_source_with(bytes: Vec<u8>, decode_threads: usize) -> Result<Y4mSource> {
        Y4mSource::from_reader_with(
            Cursor::new(bytes),
            "clip.y4m",
            &SourceOptions {
                decode_threads,
                ..SourceOptions::default()
            },
        )
    }

    fn planes(n: usize, len: usize) -> Vec<Vec<u8>> {
        (0..n)
            .map(|i| (0..len).map(|j| (i * 40 + j) as u8).collect())
            .collect()
    }

    #[test]
    fn y4m_mono_like_ffmpeg_gray() {
        let luma = planes(3, 4 * 3);
        let bytes = y4m(
            "YUV4MPEG2 W4 H3 F30000:1001 Ip A1:1 Cmono XYSCSS=mono",
            &luma,
            0,
        );
        let mut src = y4m_source(bytes).unwrap();
        assert_eq!((src.width(), src.height()), (4, 3));
        assert_eq!(src.colourspace(), Y4mColourspace::Mono);
        assert!((src.fps().unwrap() - 29.97).abs() < 1e-3);
        assert_eq!(src.frame_count(), None);
        assert_eq!(src.path(), Path::new("clip.y4m"));
        assert_eq!(src.frame_name(2), "clip.y4m#2");
        let frames = read_all(&mut src);
        assert_eq!(frames.len(), 3);
        for (f, l) in frames.iter().zip(&luma) {
            assert_eq!(f.as_raw(), l);
        }
        assert_eq!(src.read_next_into(&mut GrayImage::new(4, 3)).unwrap(), None);
    }

    #[test]
    fn y4m_420jpeg_skips_chroma_and_reuses_the_frame() {
        // Odd sizes: chroma planes are ceil(w/2) × ceil(h/2) = 3 × 2.
        let luma = planes(2, 5 * 3);
        let bytes = y4m("YUV4MPEG2 W5 H3 F60:1 C420jpeg", &luma, 2 * 3 * 2);
        let mut src = y4m_source(bytes).unwrap();
        assert_eq!(src.fps(), Some(60.0));
        let mut frame = GrayImage::new(5, 3);
        let buffer = frame.as_ptr();
        for l in &luma {
            src.read_next_into(&mut frame).unwrap().unwrap();
            assert_eq!(frame.as_raw(), l);
            assert_eq!(frame.as_ptr(), buffer, "the frame's buffer is reused");
        }
        assert_eq!(src.read_next_into(&mut frame).unwrap(), None);

        // No C tag means 420jpeg; no F means no rate; 0:0 is "unknown".
        let bytes = y4m("YUV4MPEG2 W5 H3", &luma, 12);
        let mut src = y4m_source(bytes).unwrap();
        assert_eq!(
            (src.colourspace(), src.fps()),
            (Y4mColourspace::C420Jpeg, None)
        );
        assert_eq!(read_all(&mut src).len(), 2);
        let src = y4m_source(y4m("YUV4MPEG2 W5 H3 F0:0", &luma, 12)).unwrap();
        assert_eq!(src.fps(), None);
    }

    #[test]
    fn y4m_other_colourspaces() {
        let luma = planes(2, 4 * 2);
        for (c, rest) in [
            ("422", 2 * 2 * 2),
            ("444", 16),
            ("444alpha", 24),
            ("420mpeg2", 4),
        ] {
            let bytes = y4m(&format!("YUV4MPEG2 W4 H2 C{c}"), &luma, rest);
            let mut src = y4m_source(bytes).unwrap();
            assert_eq!(src.colourspace().tag(), c);
            let frames = read_all(&mut src);
            assert_eq!(frames.len(), 2, "{c}");
            assert_eq!(frames[1].as_raw(), &luma[1], "{c}");
        }
    }

    #[test]
    fn y4m_mono16_scales_to_8_bits() {
        let values: [u16; 4] = [0, 25_700, 65_535, 1000];
        let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let bytes = y4m("YUV4MPEG2 W2 H2 F25:1 Cmono16", &[raw.clone(), raw], 0);
        let mut src = y4m_source(bytes).unwrap();
        let frames = read_all(&mut src);
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[1].as_raw(), &[0, 100, 255, 4]);
    }

    fn decode_message(result: Result<impl std::fmt::Debug>) -> String {
        match result {
            Err(Error::Decode { path, message }) => {
                assert_eq!(path, Path::new("clip.y4m"));
                message
            }
            other => panic!("expected Decode, got {other:?}"),
        }
    }

    #[test]
    fn truncated_y4m_names_the_frame() {
        let luma = planes(3, 4 * 2);
        let full = y4m("YUV4MPEG2 W4 H2 C420", &luma, 4);
        let header = "YUV4MPEG2 W4 H2 C420\n".len();
        let frame_len = "FRAME\n".len() + 8 + 4;
        // Cut inside frame 2's luma, inside its chroma, and inside its FRAME line.
        for (cut, what) in [(6 + 3, "luma"), (6 + 8 + 1, "chroma"), (3, "truncated")] {
            let end = header + 2 * frame_len + "FRAME Ixyz\n".len() - 6 + cut;
            let mut src = y4m_source(full[..end].to_vec()).unwrap();
            let mut frame = GrayImage::new(0, 0);
            assert_eq!(src.read_next_into(&mut frame).unwrap(), Some(0));
            assert_eq!(src.read_next_into(&mut frame).unwrap(), Some(1));
            let message = decode_message(src.read_next_into(&mut frame));
            assert!(
                message.contains("frame 2") && message.contains(what),
                "{message}"
            );
        }
        // Garbage where a frame should start.
        let mut bytes = y4m("YUV4MPEG2 W4 H2 Cmono", &luma[..1], 0);
        bytes.extend_from_slice(b"JUNK\n");
        let mut src = y4m_source(bytes).unwrap();
        let mut frame = GrayImage::new(0, 0);
        src.read_next_into(&mut frame).unwrap();
        let message = decode_message(src.read_next_into(&mut frame));
        assert!(
            message.contains("frame 1") && message.contains("FRAME"),
            "{message}"
        );
    }

    /// Every read of `src` until the end or the first error: (index, luma) or the error.
    fn y4m_reads(src: &mut Y4mSource) -> Vec<Result<(usize, Vec<u8>)>> {
        let mut frame = GrayImage::new(0, 0);
        let mut out = Vec::new();
        loop {
            match src.read_next_into(&mut frame) {
                Ok(Some(i)) => out.push(Ok((i, frame.as_raw().clone()))),
                Ok(None) => return out,
                Err(e) => {
                    out.push(Err(e));
                    return out;
                }
            }
        }
    }

    #[test]
    fn y4m_reading_ahead_reads_the_same() {
        let luma = planes(4, 5 * 3);
        let mut streams = vec![
            y4m("YUV4MPEG2 W5 H3 Cmono", &luma, 0),
            y4m("YUV4MPEG2 W5 H3 C420jpeg", &luma, 12),
            y4m("YUV4MPEG2 W5 H3", &[], 12),
        ];
        let full = y4m("YUV4MPEG2 W5 H3 C420", &luma, 12);
        // Cut inside frame 2's FRAME line, luma and chroma; garbage for frame 3.
        let frame_2 = "YUV4MPEG2 W5 H3 C420\n".len() + 2 * ("FRAME\n".len() + 15 + 12) + 5;
        for cut in [frame_2 + 2, frame_2 + 5 + 10, frame_2 + 5 + 15 + 6] {
            streams.push(full[..cut].to_vec());
        }
        let mut junk = y4m("YUV4MPEG2 W5 H3 Cmono", &luma[..3], 0);
        junk.extend_from_slice(b"JUNK\n");
        streams.push(junk);
        for bytes in streams {
            let here = y4m_reads(&mut y4m_source(bytes.clone()).unwrap());
            let mut src = y4m_source_with(bytes, 2).unwrap();
            assert!(format!("{src:?}").contains("read_ahead: true"));
            let ahead = y4m_reads(&mut src);
            assert_eq!(ahead, here);
            // The end, or the error, again.
            let again = src.read_next_into(&mut GrayImage::new(0, 0));
            match here.last() {
                Some(Err(e)) => assert_eq!(again.as_ref(), Err(e)),
                _ => assert_eq!(again, Ok(None)),
            }
        }
    }

    #[test]
    fn y4m_reading_ahead_exchanges_three_buffers() {
        let luma = planes(8, 4 * 2);
        let mut src = y4m_source_with(y4m("YUV4MPEG2 W4 H2 Cmono", &luma, 0), 3).unwrap();
        let mut frame = GrayImage::new(4, 2);
        let mut buffers = vec![frame.as_ptr()];
        for l in &luma {
            src.read_next_into(&mut frame).unwrap().unwrap();
            assert_eq!(frame.as_raw(), l);
            if !buffers.contains(&frame.as_ptr()) {
                buffers.push(frame.as_ptr());
            }
        }
        // At most the caller's and the thread's two, in turn: none allocated per frame.
        assert!(buffers.len() <= 1 + BUFFERS_PER_THREAD, "{buffers:?}");
    }

    /// Serves `bytes`, then blocks forever: a pipe whose writer stalled.
    struct StalledPipe(Cursor<Vec<u8>>, std::sync::mpsc::Receiver<()>);

    impl Read for StalledPipe {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            match self.0.read(buf)? {
                0 => {
                    // Never sent: wait until the test ends.
                    let _ = self.1.recv();
                    Ok(0)
                }
                n => Ok(n),
            }
        }
    }

    #[test]
    fn y4m_dropping_mid_stream_does_not_hang() {
        let dir = TempDir::new("y4m-drop");
        let luma = planes(6, 4 * 2);
        let clip = dir.join("clip.y4m");
        std::fs::write(&clip, y4m("YUV4MPEG2 W4 H2 Cmono", &luma, 0)).unwrap();
        let bytes = y4m("YUV4MPEG2 W4 H2 Cmono", &luma[..2], 0);
        let (done_tx, done_rx) = std::sync::mpsc::channel();
        let (_never_tx, never_rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let options = SourceOptions {
                decode_threads: 2,
                ..SourceOptions::default()
            };
            for reads in [0, 1, 3] {
                let mut src = Y4mSource::open_with(&clip, &options).unwrap();
                let mut frame = GrayImage::new(0, 0);
                for _ in 0..reads {
                    src.read_next_into(&mut frame).unwrap();
                }
                drop(src);
            }
            // The thread reading a stalled pipe is left to end with it.
            let pipe = StalledPipe(Cursor::new(bytes), never_rx);
            let mut src = Y4mSource::from_reader_with(pipe, "-", &options).unwrap();
            let mut frame = GrayImage::new(0, 0);
            src.read_next_into(&mut frame).unwrap();
            src.read_next_into(&mut frame).unwrap();
            drop(src);
            done_tx.send(()).unwrap();
        });
        done_rx
            .recv_timeout(std::time::Duration::from_secs(30))
            .expect("dropping a Y4mSource mid-stream hangs");
    }

    #[test]
    fn bad_y4m_headers() {
        for (header, expect) in [
            ("", "empty"),
            ("YUV4MPEG2 W4 H2", "truncated"),
            ("P5\n4 2\n255\n", "not a YUV4MPEG2"),
            ("YUV4MPEG2 H2\n", "no W"),
            ("YUV4MPEG2 W4\n", "no H"),
            ("YUV4MPEG2 W4x H2\n", "width"),
            ("YUV4MPEG2 H2 \u{e9}x\n", "no W"),
            ("YUV4MPEG2 W4 H2 F30\n", "frame rate"),
            ("YUV4MPEG2 W4 H2 F30:0\n", "frame rate"),
            ("YUV4MPEG2 W4 H2 C420p10\n", "colourspace"),
            ("YUV4MPEG2 W100000 H100000\n", "too large"),
        ] {
            let message = decode_message(y4m_source(header.as_bytes().to_vec()));
            assert!(message.contains(expect), "{header:?}: {message}");
        }
        assert!(matches!(
            y4m_source(b"YUV4MPEG2 W0 H2\n".to_vec()),
            Err(Error::ImageTooSmall {
                width: 0,
                height: 2,
                ..
            })
        ));
        // A header line with no newline for kilobytes is garbage, not a long header.
        let mut long = b"YUV4MPEG2 W4 H2 ".to_vec();
        long.extend(std::iter::repeat_n(b'X', 10_000));
        assert!(decode_message(y4m_source(long)).contains("too long"));
    }

    #[test]
    fn frames_beyond_the_memory_budget_are_refused_before_they_are_allocated() {
        let dir = TempDir::new("budget");
        for i in 0..2 {
            GrayImage::new(100, 50)
                .save(dir.0.join(format!("f_{i}.png")))
                .unwrap();
        }
        let options = |threads, budget| SourceOptions {
            decode_threads: threads,
            memory_budget_bytes: budget,
        };
        // 100 × 50 px × (2 · 2 + 4) buffers = 40 000 bytes.
        assert_eq!(frame_memory_bytes(100, 50, 2), 40_000);
        assert!(ImageSequence::open_with(&dir.0, &options(2, 40_000)).is_ok());
        assert!(matches!(
            ImageSequence::open_with(&dir.0, &options(2, 39_999)),
            Err(Error::MemoryBudget {
                width: 100,
                height: 50,
                needed_bytes: 40_000,
                budget_bytes: 39_999,
                ..
            })
        ));
        // Below one decoded image: refused while decoding the first.
        assert!(matches!(
            ImageSequence::open_with(&dir.0, &options(1, 1000)),
            Err(Error::MemoryBudget { .. })
        ));
        assert!(matches!(
            ImageSequence::open_with(&dir.0, &options(1, 0)),
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "memory_budget_bytes",
                ..
            }))
        ));
        // A stream: refused at its header.
        let header = b"YUV4MPEG2 W100 H50 Cmono\n".to_vec();
        assert!(matches!(
            Y4mSource::from_reader_with(std::io::Cursor::new(header), "-", &options(1, 10_000)),
            Err(Error::MemoryBudget { .. })
        ));
    }

    #[test]
    fn open_frames_dispatches_on_the_path() {
        let dir = TempDir::new("open");
        let clip = dir.join("clip.Y4M");
        std::fs::write(&clip, y4m("YUV4MPEG2 W4 H2 Cmono", &planes(2, 8), 0)).unwrap();
        let mut src = open_frames(&clip).unwrap();
        assert_eq!(src.path(), clip);
        assert_eq!(read_all(src.as_mut()).len(), 2);
        assert!(matches!(
            Y4mSource::open(dir.join("none.y4m")),
            Err(Error::Io { .. })
        ));

        let other = dir.join("clip.mp4");
        std::fs::write(&other, "mp4").unwrap();
        match open_frames(&other) {
            Err(Error::Decode { path, message }) => {
                assert_eq!(path, other);
                assert!(message.contains(".y4m"), "{message}");
            }
            Err(e) => panic!("{e:?}"),
            Ok(_) => panic!("a .mp4 file opened as frames"),
        }
    }

    #[test]
    fn timestamps_from_fps() {
        let t = Timestamps::from_fps(60.0, 4).unwrap();
        assert_eq!(t.len(), 4);
        approx::assert_abs_diff_eq!(t.t_s()[3], 0.05, epsilon = 1e-15);
        assert!(Timestamps::from_fps(25.0, 0).unwrap().is_empty());
        for fps in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                Timestamps::from_fps(fps, 3),
                Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                    name: "fps_hz",
                    ..
                }))
            ));
        }
        assert!(Timestamps::new(vec![0.0, 0.0]).is_err());
        assert!(Timestamps::new(vec![0.0, f64::NAN]).is_err());
        assert_eq!(
            Timestamps::new(vec![0.0, 0.5]).unwrap().into_vec(),
            [0.0, 0.5]
        );
    }

    #[test]
    fn timestamps_csv() {
        let dir = TempDir::new("timestamps");
        let path = dir.join("timestamps.csv");
        std::fs::write(&path, "frame,t_s\n0,0.0\n1,0.0166\n2,0.0334\n").unwrap();
        assert_eq!(
            read_timestamps_csv(&path, 3).unwrap(),
            [0.0, 0.0166, 0.0334]
        );
        assert_eq!(
            Timestamps::read_csv(&path, 4),
            Err(Error::FramesMismatch {
                path: path.clone(),
                message: "timestamps.csv has 3 rows for 4 frames".to_owned(),
            })
        );

        let csv_line = |text: &str| {
            std::fs::write(&path, text).unwrap();
            match read_timestamps_csv(&path, 3) {
                Err(Error::Csv { line, message, .. }) => (line, message),
                other => panic!("{other:?}"),
            }
        };
        let (line, message) = csv_line("time\n0\n1\n2\n");
        assert!(line == 1 && message.contains("t_s"), "{message}");
        let (line, message) = csv_line("t_s\n0\n1\n1\n");
        assert!(line == 4 && message.contains("previous"), "{message}");
        let (line, message) = csv_line("t_s\n0\nabc\n2\n");
        assert!(line == 3 && message.contains("t_s"), "{message}");
        let (line, _) = csv_line("t_s\n0\n1\ninf\n");
        assert_eq!(line, 4);
        assert!(matches!(
            read_timestamps_csv(dir.join("none.csv"), 3),
            Err(Error::Io { .. })
        ));
    }
}
