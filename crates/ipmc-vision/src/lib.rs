//! # ipmc-vision: camera measurement of the IPMC free end
//!
//! The paper (Tsiakmakis et al., 2023) films the bending strip at 640×480, 60 fps, instead of
//! using a laser: it learns the route the free end sweeps, cuts it into small overlapping
//! regions, uses the drive current to predict where the end goes next, runs edge detection
//! only there and takes the centre of the edge region as the tip. This crate does that, more
//! precisely and faster, and tells you when it could not see the strip.
//!
//! - [`source`]: frames in — image directories ([`source::ImageSequence`]: PNG, JPEG, TIFF,
//!   BMP, natural order, 8/16-bit, colour → gray; decoded ahead on every core) and YUV4MPEG2
//!   video ([`source::Y4mSource`], a file or stdin; read one frame ahead on a thread of its
//!   own), in bounded memory ([`source::SourceOptions`]); [`source::Timestamps`].
//! - [`signals`]: the drive recorded beside the frames ([`signals::Signals`]:
//!   `t_s,voltage_v,current_ma`).
//! - [`detect`]: the detector — feature edges in a [`detect::Window`] only, then the sub-pixel
//!   free end ([`detect::refine_tip`] → [`detect::TipFit`]), or a typed [`detect::Miss`].
//! - [`route`]: [`route::RouteLearner`] learns the swept area, the free end's direction and
//!   path and the strip's appearance, and covers the path with [`route::Region`]s
//!   ([`route::Route`]).
//! - [`tracker`]: [`tracker::Tracker`] — small regions chosen from the current and the motion
//!   ([`tracker::SearchMode::Small`]) or the whole frame ([`tracker::SearchMode::Full`]), with
//!   the paper's failure handling; every frame gets a [`tracker::Status`].
//! - [`pipeline`]: a whole recording, learning included, with per-frame timings
//!   ([`pipeline::track_source`]), in bounded memory: the learning frames wait on disk in a
//!   [`spool::Spool`].
//! - [`calib`]: pixels → mm — [`calib::PixelScale`] from a known length, or a checkerboard
//!   camera calibration ([`calib::calibrate`]: Zhang's method, radial + tangential distortion,
//!   Levenberg–Marquardt) whose board plane maps pixels to mm.
//! - [`synth`]: a renderer of the scene with exact ground truth ([`synth::Renderer`],
//!   [`synth::SequenceOptions`]) for tests, demos and the camera-in-the-loop simulation.
//! - [`overlay`]: annotated frames (route, regions, searched window, edges, tip).
//!
//! **Pixel convention** (everywhere): the centre of pixel column `c` is `x = c`, of row `r` is
//! `y = r` (0-based, y down).
//!
//! ```
//! use std::path::Path;
//! use ipmc_vision::pipeline::{track_source, SideColumn, SideData, TrackOptions};
//! use ipmc_vision::source::FrameSource;
//! use ipmc_vision::synth::{simulate_sequence, Renderer, SequenceOptions};
//! use ipmc_vision::tracker::Status;
//!
//! // Two seconds of the default scene (0.5 Hz sine drive, σ = 4 noise), rendered into memory.
//! let spec = SequenceOptions::builder().duration_s(2.0).build()?;
//! let samples = simulate_sequence(&spec)?;
//! let mut renderer = Renderer::new(spec.scene().clone())?;
//! let mut frames = Vec::new();
//! let mut truth = Vec::new();
//! for s in &samples {
//!     let (img, tip) = renderer.render(s.frame, s.tip_lateral_mm)?;
//!     frames.push(img);
//!     truth.push(tip);
//! }
//!
//! // Any FrameSource works; here a small one over the rendered frames.
//! struct Memory(Vec<image::GrayImage>, usize);
//! impl FrameSource for Memory {
//!     fn width(&self) -> u32 { self.0[0].width() }
//!     fn height(&self) -> u32 { self.0[0].height() }
//!     fn frame_count(&self) -> Option<usize> { Some(self.0.len()) }
//!     fn fps(&self) -> Option<f64> { Some(60.0) }
//!     fn path(&self) -> &Path { Path::new("memory") }
//!     fn frame_name(&self, i: usize) -> String { format!("memory#{i}") }
//!     fn read_next_into(&mut self, f: &mut image::GrayImage) -> ipmc_vision::Result<Option<usize>> {
//!         let Some(img) = self.0.get(self.1) else { return Ok(None) };
//!         f.clone_from(img);
//!         self.1 += 1;
//!         Ok(Some(self.1 - 1))
//!     }
//! }
//!
//! let current: Vec<f64> = samples.iter().map(|s| s.current_ma).collect();
//! let side = SideData {
//!     times: None, // frame i at i / 60 s
//!     current_ma: Some(SideColumn::new(Path::new("signals.csv"), &current)),
//! };
//! let mut worst_px = 0.0f64;
//! let summary = track_source(&mut Memory(frames, 0), 60.0, side, &TrackOptions::default(), |r, _, _| {
//!     assert_eq!(r.measurement.status, Status::Ok);
//!     let t = &truth[r.index];
//!     worst_px = worst_px.max((r.measurement.x_px - t.x_px).hypot(r.measurement.y_px - t.y_px));
//!     Ok(())
//! })?;
//! assert_eq!((summary.frames, summary.lost), (120, 0));
//! assert!(worst_px < 0.5, "{worst_px}");
//! # Ok::<(), ipmc_vision::Error>(())
//! ```

pub use ipmc_plant;

mod csv_io;
mod error;
mod lsq;
mod moments;
mod pixels;

pub mod atomic;
pub mod calib;
pub mod detect;
pub mod evidence;
pub mod overlay;
pub mod pipeline;
pub mod robustness;
pub mod route;
pub mod signals;
pub mod source;
pub mod spool;
pub mod synth;
pub mod tracker;

pub use error::{Error, Result};
