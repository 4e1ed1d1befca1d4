//! The live camera: frames from any [`FrameSource`] on a thread of their own, stamped on
//! arrival with the monotonic clock, handed over through a small pool of buffers (nothing is
//! allocated per frame), and a frame the caller is too slow for is dropped and counted rather
//! than queued (a late frame is worth less than the next one).
//!
//! The portable source is a YUV4MPEG2 stream on standard input or a FIFO, which any V4L2
//! webcam gives through ffmpeg without a system library in our build:
//!
//! ```sh
//! ffmpeg -f v4l2 -framerate 60 -video_size 640x480 -i /dev/video0 -pix_fmt gray -f yuv4mpegpipe - \
//!   | ipmc run --camera - --drive serial:/dev/ttyACM0 --reference step:5 --duration 20
//! ```
//!
//! [`Y4mWriter`] writes such a stream (the emulator's camera); [`replay`] plays a recorded
//! clip into one at a chosen rate (`ipmc rig replay`).

use crate::{Error, Result};
use ipmc_vision::source::{FrameSource, GrayImage, SourceOptions, Y4mSource};
use std::io::{Read, Write};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender};
use std::thread;
use std::time::{Duration, Instant};

/// A frame as it arrived.
#[derive(Debug)]
pub struct LiveFrame {
    /// The source's 0-based frame index (frames the host dropped leave gaps).
    pub index: usize,
    /// When the frame's last byte was read (monotonic).
    pub arrival: Instant,
    /// The luma plane.
    pub image: GrayImage,
}

enum Event {
    Frame(LiveFrame),
    End,
    Failed(Error),
}

/// Buffers in flight between the reader and the caller: enough to ride out a burst of frames
/// from a pipe (ffmpeg writes several at once), few enough that a slow caller drops frames
/// instead of falling ever further behind.
const POOL: usize = 8;

/// A camera stream read on its own thread.
pub struct LiveCamera {
    frames: Receiver<Event>,
    free: SyncSender<GrayImage>,
    dropped: Arc<AtomicU64>,
    fps: Option<f64>,
    size: (u32, u32),
}

impl LiveCamera {
    /// Reads the YUV4MPEG2 stream at `path` (`-` for standard input; a FIFO or a file),
    /// waiting for its header.
    ///
    /// # Errors
    /// [`Error::Vision`] for a stream that cannot be opened or has a bad header.
    pub fn open_y4m(path: &Path) -> Result<Self> {
        let options = SourceOptions::builder().decode_threads(1).build()?;
        let source = Y4mSource::open_with(path, &options)?;
        Self::spawn(Box::new(source))
    }

    /// Reads a YUV4MPEG2 stream from `reader` (e.g. a pipe from an in-process emulator).
    ///
    /// # Errors
    /// As [`LiveCamera::open_y4m`].
    pub fn from_reader(reader: impl Read + Send + 'static, name: &str) -> Result<Self> {
        let options = SourceOptions::builder().decode_threads(1).build()?;
        let source = Y4mSource::from_reader_with(reader, name, &options)?;
        Self::spawn(Box::new(source))
    }

    /// Starts reading `source` on a thread.
    ///
    /// # Errors
    /// [`Error::Camera`] when the thread cannot be started.
    pub fn spawn(mut source: Box<dyn FrameSource + Send>) -> Result<Self> {
        let (w, h) = (source.width(), source.height());
        let fps = source.fps();
        let (tx, frames) = mpsc::sync_channel(POOL);
        let (free, pool) = mpsc::sync_channel::<GrayImage>(POOL);
        for _ in 0..POOL {
            free.send(GrayImage::new(w, h)).expect("the pool has room");
        }
        let dropped = Arc::new(AtomicU64::new(0));
        let counter = dropped.clone();
        thread::Builder::new()
            .name("ipmc-rig-camera".into())
            .spawn(move || {
                let mut scratch = GrayImage::new(w, h);
                loop {
                    // A free buffer if the caller has returned one; else the frame is read
                    // into the scratch buffer and dropped.
                    let mut buf = pool.try_recv().ok();
                    let target = buf.as_mut().unwrap_or(&mut scratch);
                    match source.read_next_into(target) {
                        Ok(Some(index)) => {
                            let arrival = Instant::now();
                            match buf {
                                Some(image) => {
                                    let f = LiveFrame {
                                        index,
                                        arrival,
                                        image,
                                    };
                                    if tx.send(Event::Frame(f)).is_err() {
                                        return;
                                    }
                                }
                                None => {
                                    counter.fetch_add(1, Ordering::Relaxed);
                                }
                            }
                        }
                        Ok(None) => {
                            let _ = tx.send(Event::End);
                            return;
                        }
                        Err(e) => {
                            let _ = tx.send(Event::Failed(e.into()));
                            return;
                        }
                    }
                }
            })
            .map_err(|e| Error::Camera {
                what: format!("cannot start the camera reader: {e}"),
            })?;
        Ok(Self {
            frames,
            free: free.clone(),
            dropped,
            fps,
            size: (w, h),
        })
    }

    /// The frame rate the stream declares.
    pub fn fps(&self) -> Option<f64> {
        self.fps
    }

    /// Frame width and height (px).
    pub fn size(&self) -> (u32, u32) {
        self.size
    }

    /// Frames dropped because no buffer was free (the caller was more than seven frames behind).
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// The next frame, waiting at most `timeout`: `Ok(None)` on timeout.
    ///
    /// # Errors
    /// [`Error::Camera`] at the end of the stream; the stream's read or decode error.
    pub fn next_frame(&mut self, timeout: Duration) -> Result<Option<LiveFrame>> {
        match self.frames.recv_timeout(timeout) {
            Ok(Event::Frame(f)) => Ok(Some(f)),
            Ok(Event::End) | Err(RecvTimeoutError::Disconnected) => Err(Error::Camera {
                what: "the stream ended".into(),
            }),
            Ok(Event::Failed(e)) => Err(e),
            Err(RecvTimeoutError::Timeout) => Ok(None),
        }
    }

    /// Returns a frame's buffer to the pool once the caller is done with it.
    pub fn recycle(&mut self, frame: LiveFrame) {
        let _ = self.free.try_send(frame.image);
    }
}

/// Writes a monochrome YUV4MPEG2 stream (`Cmono`, which `ffmpeg -pix_fmt gray` also writes).
pub struct Y4mWriter<W: Write> {
    out: W,
    size: (u32, u32),
}

impl<W: Write> Y4mWriter<W> {
    /// Writes the stream header for `width × height` at `fps` (rounded to a rational with
    /// denominator 1000).
    ///
    /// # Errors
    /// [`Error::Io`] when the header cannot be written.
    pub fn new(mut out: W, width: u32, height: u32, fps: f64) -> Result<Self> {
        let num = (fps * 1000.0).round() as u64;
        writeln!(
            out,
            "YUV4MPEG2 W{width} H{height} F{num}:1000 Ip A1:1 Cmono"
        )
        .and_then(|()| out.flush())
        .map_err(|source| Error::Io {
            what: "the video stream".into(),
            source,
        })?;
        Ok(Self {
            out,
            size: (width, height),
        })
    }

    /// Writes one frame.
    ///
    /// # Errors
    /// [`Error::Camera`] for a frame of another size; [`Error::Io`] when the stream cannot be
    /// written (a reader that went away).
    pub fn write(&mut self, frame: &GrayImage) -> Result<()> {
        if frame.dimensions() != self.size {
            return Err(Error::Camera {
                what: format!(
                    "frame of {:?} px in a {:?} px stream",
                    frame.dimensions(),
                    self.size
                ),
            });
        }
        self.out
            .write_all(b"FRAME\n")
            .and_then(|()| self.out.write_all(frame.as_raw()))
            .and_then(|()| self.out.flush())
            .map_err(|source| Error::Io {
                what: "the video stream".into(),
                source,
            })
    }
}

/// Frames a replay may hold in memory (bytes): vision's default budget.
pub const REPLAY_BUDGET_BYTES: u64 = ipmc_vision::source::DEFAULT_MEMORY_BUDGET_BYTES;

/// Plays the frames of `source` into `out` as a Y4M stream at `fps`, `loops` times, each frame
/// released on time (sleep, then spin the last 200 µs): a recording replayed into the live
/// pipeline at the camera's rate, or faster to load it. Returns the frames written and how
/// many were written more than one period late.
///
/// # Errors
/// [`Error::InvalidParameter`] for a rate outside (0, 10 000] or no loops; [`Error::Camera`]
/// for a clip beyond [`REPLAY_BUDGET_BYTES`] or without frames; the source's and the
/// stream's errors.
pub fn replay(
    source: &mut dyn FrameSource,
    fps: f64,
    loops: usize,
    out: impl Write,
) -> Result<(u64, u64)> {
    ipmc_plant::InvalidParameter::check("fps", fps, "a value in (0, 10000]", |f| {
        f > 0.0 && f <= 1e4
    })?;
    if loops == 0 {
        return Err(ipmc_plant::InvalidParameter::new("loops", 0.0, "at least 1").into());
    }
    let (w, h) = (source.width(), source.height());
    let frame_bytes = u64::from(w) * u64::from(h);
    let mut frames = Vec::new();
    let mut frame = GrayImage::new(w, h);
    while source.read_next_into(&mut frame)?.is_some() {
        if (frames.len() as u64 + 1) * frame_bytes > REPLAY_BUDGET_BYTES {
            return Err(Error::Camera {
                what: format!(
                    "the clip is longer than {} frames of {w}×{h} px (the memory budget)",
                    frames.len()
                ),
            });
        }
        frames.push(frame.clone());
    }
    if frames.is_empty() {
        return Err(Error::Camera {
            what: "the clip has no frames".into(),
        });
    }
    let mut writer = Y4mWriter::new(out, w, h, fps)?;
    let period = Duration::from_secs_f64(1.0 / fps);
    let start = Instant::now();
    let (mut n, mut late) = (0u64, 0u64);
    for _ in 0..loops {
        for f in &frames {
            let due = start + period.mul_f64(n as f64);
            let now = Instant::now();
            if due > now + Duration::from_micros(200) {
                thread::sleep(due - now - Duration::from_micros(200));
            }
            while Instant::now() < due {
                std::hint::spin_loop();
            }
            writer.write(f)?;
            if Instant::now() > due + period {
                late += 1;
            }
            n += 1;
        }
    }
    Ok((n, late))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writer_and_live_reader_round_trip() {
        let (reader, writer) = std::io::pipe().unwrap();
        let t = thread::spawn(move || {
            let mut w = Y4mWriter::new(writer, 8, 4, 60.0).unwrap();
            for k in 0..5u8 {
                w.write(&GrayImage::from_raw(8, 4, vec![k * 10; 32]).unwrap())
                    .unwrap();
            }
        });
        let mut cam = LiveCamera::from_reader(reader, "pipe").unwrap();
        assert_eq!(cam.size(), (8, 4));
        assert!((cam.fps().unwrap() - 60.0).abs() < 1e-9);
        let mut seen = Vec::new();
        loop {
            match cam.next_frame(Duration::from_secs(5)) {
                Ok(Some(f)) => {
                    seen.push((f.index, f.image.as_raw()[0]));
                    cam.recycle(f);
                }
                Ok(None) => panic!("timeout"),
                Err(Error::Camera { .. }) => break,
                Err(e) => panic!("{e}"),
            }
        }
        t.join().unwrap();
        // Frames the reader had no free buffer for are dropped and counted, never reordered.
        assert_eq!(seen.len() as u64 + cam.dropped(), 5);
        assert_eq!(seen[0], (0, 0));
        assert!(seen.windows(2).all(|w| w[0].0 < w[1].0));
        assert!(seen.iter().all(|&(i, v)| v as usize == 10 * i));
    }
}
