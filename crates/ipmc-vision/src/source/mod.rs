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

use std::path::Path;

pub use image::GrayImage;

use crate::error::io_error;
use crate::{Error, Result};

mod decode;
mod images;
mod natural;
mod options;
mod prefetch;
mod producer;
#[cfg(test)]
mod tests;
mod timestamps;
mod y4m;

pub use images::ImageSequence;
pub use options::{
    DEFAULT_MEMORY_BUDGET_BYTES, SourceOptions, SourceOptionsBuilder, default_decode_threads,
    frame_memory_bytes,
};
pub use timestamps::{Timestamps, read_timestamps_csv};
pub use y4m::{Y4mColourspace, Y4mSource};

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
/// As [`open_frames`].
pub fn open_frames_with(path: &Path, options: &SourceOptions) -> Result<Box<dyn FrameSource>> {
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
