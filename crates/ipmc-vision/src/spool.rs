//! The learning frames kept on disk: a [`Spool`] appends frames to a temporary file and reads
//! them back, so that learning the route from seconds of footage costs one frame of memory,
//! not seconds of it.
//!
//! [`crate::route::RouteLearner::finish`] reads the learning frames again (more than once) and
//! [`crate::pipeline::track_source`] then tracks them from frame 0: both read them from the
//! spool ([`Spool`] is a [`LearningFrames`]). A frame is stored as its raw 8-bit luma,
//! `width × height` bytes, frame `i` at byte `i · width · height`.
//!
//! The file is created with a unique name in a directory of your choice
//! ([`std::env::temp_dir`] by default) and removed when the spool is dropped — whether the run
//! succeeded or failed. On Unix its name is removed at once (the open file keeps the data until
//! the spool is dropped), so nothing is left behind even if the process is killed.
//!
//! It needs `width × height` bytes of disk per learning frame: 2 MB per 1080p frame, so 600 MB
//! for 5 s at 60 fps. Between being written and read back the frames usually sit in the
//! operating system's page cache, which the system reclaims as it needs, unlike the process's
//! own memory.
//!
//! ```
//! use ipmc_vision::route::LearningFrames;
//! use ipmc_vision::spool::Spool;
//! use image::{GrayImage, Luma};
//!
//! let mut spool = Spool::new(std::env::temp_dir())?;
//! for v in 0..5u8 {
//!     spool.push(&GrayImage::from_pixel(4, 3, Luma([10 * v])))?;
//! }
//! let mut seen = Vec::new();
//! spool.visit(2, &mut |i, f| seen.push((i, f[(0, 0)][0])))?;
//! assert_eq!(seen, [(0, 0), (2, 20), (4, 40)]);
//! # Ok::<(), ipmc_vision::Error>(())
//! ```

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use image::GrayImage;

use crate::route::LearningFrames;
use crate::{Error, Result};

/// Frames appended to a temporary file and read back by index; see the [module](self).
pub struct Spool {
    path: PathBuf,
    file: File,
    width: u32,
    height: u32,
    /// Frames written.
    len: usize,
    /// Holds a frame read back, from the first [`Spool::replay`] on (not before: while frames
    /// are pushed the caller has one of its own).
    buffer: GrayImage,
}

impl std::fmt::Debug for Spool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Spool")
            .field("path", &self.path)
            .field("width", &self.width)
            .field("height", &self.height)
            .field("len", &self.len)
            .finish_non_exhaustive()
    }
}

/// Attempts at a fresh name before giving up (another process holding all of them is a bug).
const NAME_ATTEMPTS: u32 = 64;

impl Spool {
    /// Creates an empty spool file in `dir` (which must exist), with a name no other file has
    /// (`ipmc-spool-<pid>-<n>.gray`, created exclusively).
    ///
    /// # Errors
    /// [`Error::Spool`] naming the file when it cannot be created (a missing or read-only
    /// directory).
    pub fn new(dir: impl AsRef<Path>) -> Result<Self> {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let dir = dir.as_ref();
        let mut attempt = 0;
        let (path, file) = loop {
            let n = NEXT.fetch_add(1, Ordering::Relaxed);
            let path = dir.join(format!("ipmc-spool-{}-{n}.gray", std::process::id()));
            match OpenOptions::new()
                .read(true)
                .write(true)
                .create_new(true)
                .open(&path)
            {
                Ok(file) => break (path, file),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    attempt += 1;
                    if attempt == NAME_ATTEMPTS {
                        return Err(spool_error(&path, "cannot create", e));
                    }
                }
                Err(e) => return Err(spool_error(&path, "cannot create", e)),
            }
        };
        // Unix lets an open file lose its name: do it now, so that no exit (a panic, a kill)
        // leaves the frames on disk. Elsewhere Drop removes it.
        #[cfg(unix)]
        let _ = std::fs::remove_file(&path);
        Ok(Self {
            path,
            file,
            width: 0,
            height: 0,
            len: 0,
            buffer: GrayImage::new(0, 0),
        })
    }

    /// The spool file's path (on Unix no longer linked: see the [module](self)).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Frames in the spool.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True before the first frame.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Frame width and height (px), fixed by the first frame (0 × 0 before it).
    pub fn dimensions(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Bytes of one frame.
    fn frame_bytes(&self) -> u64 {
        u64::from(self.width) * u64::from(self.height)
    }

    /// Appends `frame`.
    ///
    /// # Errors
    /// [`Error::ImageTooSmall`] for a first frame without pixels; [`Error::FrameSize`] (path
    /// `frame N`) for a frame whose size differs from the first; [`Error::Spool`] when the
    /// file cannot be written (a full disk): the spool then holds the frames before it.
    pub fn push(&mut self, frame: &GrayImage) -> Result<()> {
        let (w, h) = frame.dimensions();
        if self.len == 0 {
            if w == 0 || h == 0 {
                return Err(Error::ImageTooSmall {
                    what: "spooled frame",
                    width: w,
                    height: h,
                });
            }
            (self.width, self.height) = (w, h);
        } else if (w, h) != (self.width, self.height) {
            return Err(Error::FrameSize {
                path: format!("frame {}", self.len).into(),
                width: self.width,
                height: self.height,
                found_width: w,
                found_height: h,
            });
        }
        let at = self.len as u64 * self.frame_bytes();
        // A write cut short by a full disk leaves a partial frame past `len`; the next push
        // overwrites it.
        self.file
            .seek(SeekFrom::Start(at))
            .and_then(|_| self.file.write_all(frame.as_raw()))
            .map_err(|e| spool_error(&self.path, &format!("cannot write frame {}", self.len), e))?;
        self.len += 1;
        Ok(())
    }

    /// Reads frame `index` back into `frame` (resized only when its size differs).
    ///
    /// # Errors
    /// [`Error::Spool`] for an index past the end or a file that cannot be read.
    pub fn read_into(&mut self, index: usize, frame: &mut GrayImage) -> Result<()> {
        if frame.dimensions() != (self.width, self.height) {
            *frame = GrayImage::new(self.width, self.height);
        }
        read_frame(&mut self.file, &self.path, self.len, index, frame)
    }

    /// Calls `f(index, frame)` for every `step`-th frame (`step` ≥ 1) in order from the first,
    /// through one buffer; stops at the first error `f` returns.
    ///
    /// # Errors
    /// [`Error::Spool`] when the file cannot be read back; what `f` returns.
    pub fn replay(
        &mut self,
        step: usize,
        mut f: impl FnMut(usize, &GrayImage) -> Result<()>,
    ) -> Result<()> {
        if self.buffer.dimensions() != (self.width, self.height) {
            self.buffer = GrayImage::new(self.width, self.height);
        }
        let Self {
            path,
            file,
            len,
            buffer,
            ..
        } = self;
        for index in (0..*len).step_by(step.max(1)) {
            read_frame(file, path, *len, index, buffer)?;
            f(index, buffer)?;
        }
        Ok(())
    }
}

impl LearningFrames for Spool {
    fn visit(&mut self, step: usize, f: &mut dyn FnMut(usize, &GrayImage)) -> Result<()> {
        self.replay(step, |i, frame| {
            f(i, frame);
            Ok(())
        })
    }
}

impl Drop for Spool {
    fn drop(&mut self) {
        // On Unix the name is gone already; the data goes with the file handle.
        #[cfg(not(unix))]
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Reads frame `index` of a spool of `len` frames into `frame`, whose size is the spool's.
fn read_frame(
    file: &mut File,
    path: &Path,
    len: usize,
    index: usize,
    frame: &mut GrayImage,
) -> Result<()> {
    if index >= len {
        return Err(Error::Spool {
            path: path.to_path_buf(),
            message: format!("no frame {index}: the spool holds {len}"),
            source: None,
        });
    }
    let bytes: &mut [u8] = frame;
    let at = index as u64 * bytes.len() as u64;
    file.seek(SeekFrom::Start(at))
        .and_then(|_| file.read_exact(bytes))
        .map_err(|e| spool_error(path, &format!("cannot read frame {index} back"), e))
}

fn spool_error(path: &Path, what: &str, err: std::io::Error) -> Error {
    Error::Spool {
        path: path.to_path_buf(),
        message: what.to_owned(),
        source: Some(err.into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    /// A fresh directory, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(tag: &str) -> Self {
            static NEXT: AtomicU64 = AtomicU64::new(0);
            let n = NEXT.fetch_add(1, Ordering::Relaxed);
            let dir = std::env::temp_dir().join(format!(
                "ipmc-vision-test-spool-{tag}-{}-{n}",
                std::process::id()
            ));
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap();
            Self(dir)
        }

        fn entries(&self) -> usize {
            std::fs::read_dir(&self.0).unwrap().count()
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    /// A frame with every byte value, different per `seed`.
    fn frame(seed: u32) -> GrayImage {
        GrayImage::from_fn(37, 29, |x, y| Luma([(x * 7 + y * 131 + seed * 53) as u8]))
    }

    #[test]
    fn round_trips_frames_exactly() {
        let dir = TempDir::new("roundtrip");
        let mut spool = Spool::new(&dir.0).unwrap();
        assert!(spool.is_empty());
        let frames: Vec<GrayImage> = (0..23).map(frame).collect();
        for f in &frames {
            spool.push(f).unwrap();
        }
        assert_eq!((spool.len(), spool.dimensions()), (23, (37, 29)));
        assert!(spool.path().starts_with(&dir.0));

        // Random access, into a frame of another size.
        let mut out = GrayImage::new(1, 1);
        for i in [22, 0, 7, 7] {
            spool.read_into(i, &mut out).unwrap();
            assert_eq!(out, frames[i]);
        }
        // Visits (every frame, then every 5th), twice, as the route learner does.
        for step in [1, 5, 1] {
            let mut seen = Vec::new();
            spool
                .visit(step, &mut |i, f| {
                    assert_eq!(f, &frames[i]);
                    seen.push(i);
                })
                .unwrap();
            assert_eq!(seen, (0..23).step_by(step).collect::<Vec<_>>());
        }
        // A replay stops at the callback's error.
        let mut n = 0;
        let err = spool.replay(1, |i, _| {
            n += 1;
            if i == 3 {
                Err(Error::RouteLearning {
                    reason: "stop".into(),
                })
            } else {
                Ok(())
            }
        });
        assert!(matches!(err, Err(Error::RouteLearning { .. })));
        assert_eq!(n, 4);
        // Pushing after reading appends.
        spool.push(&frame(99)).unwrap();
        spool.read_into(23, &mut out).unwrap();
        assert_eq!(out, frame(99));
        spool.read_into(22, &mut out).unwrap();
        assert_eq!(out, frames[22]);
    }

    #[test]
    fn removes_its_file() {
        let dir = TempDir::new("cleanup");
        let mut spool = Spool::new(&dir.0).unwrap();
        let mut other = Spool::new(&dir.0).unwrap();
        assert_ne!(spool.path(), other.path());
        spool.push(&frame(0)).unwrap();
        other.push(&frame(1)).unwrap();
        #[cfg(not(unix))]
        assert_eq!(dir.entries(), 2);
        // Dropped early (mid-learning, or on an error), and after a full use.
        drop(spool);
        other.visit(1, &mut |_, _| {}).unwrap();
        drop(other);
        assert_eq!(dir.entries(), 0);
        // A spool that failed on a bad frame is gone too.
        let mut bad = Spool::new(&dir.0).unwrap();
        bad.push(&frame(0)).unwrap();
        assert!(matches!(
            bad.push(&GrayImage::new(3, 3)),
            Err(Error::FrameSize {
                width: 37,
                found_width: 3,
                ..
            })
        ));
        drop(bad);
        assert_eq!(dir.entries(), 0);
    }

    #[test]
    fn errors_name_the_spool() {
        let dir = TempDir::new("errors");
        let missing = dir.0.join("no-such-dir");
        match Spool::new(&missing) {
            Err(Error::Spool { path, message, .. }) => {
                assert!(path.starts_with(&missing), "{path:?}");
                assert!(message.contains("cannot create"), "{message}");
            }
            other => panic!("{other:?}"),
        }
        let mut spool = Spool::new(&dir.0).unwrap();
        assert!(matches!(
            spool.push(&GrayImage::new(0, 4)),
            Err(Error::ImageTooSmall { .. })
        ));
        spool.push(&frame(0)).unwrap();
        match spool.read_into(1, &mut GrayImage::new(0, 0)) {
            Err(Error::Spool { path, message, .. }) => {
                assert_eq!(path, spool.path());
                assert!(message.contains("no frame 1"), "{message}");
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(spool.len(), 1);
    }

    /// A full disk: Linux's `/dev/full` fails every write with ENOSPC.
    #[cfg(target_os = "linux")]
    #[test]
    fn a_full_disk_is_a_spool_error() {
        let Ok(file) = OpenOptions::new().read(true).write(true).open("/dev/full") else {
            return;
        };
        let mut spool = Spool {
            path: PathBuf::from("/dev/full"),
            file,
            width: 0,
            height: 0,
            len: 0,
            buffer: GrayImage::new(0, 0),
        };
        match spool.push(&frame(0)) {
            Err(Error::Spool { path, message, .. }) => {
                assert_eq!(path, Path::new("/dev/full"));
                assert!(message.contains("cannot write frame 0"), "{message}");
            }
            other => panic!("{other:?}"),
        }
        assert!(spool.is_empty());
    }
}
