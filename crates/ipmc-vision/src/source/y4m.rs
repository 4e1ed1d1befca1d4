//! YUV4MPEG2 streams: a `.y4m` file or standard input.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

use image::GrayImage;

use super::natural::file_name;
use super::producer::Producer;
use super::{FrameSource, SourceOptions};
use crate::error::io_error;
use crate::{Error, Result};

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
    /// As [`Y4mSource::open`].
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
    /// As [`Y4mSource::from_reader`]; [`Error::Io`] when the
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
