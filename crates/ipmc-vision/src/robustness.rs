//! # The robustness matrix: one tracker across the footage users bring
//!
//! Issue 11's envelope made concrete as *cells*: each a rendered [`Scene`] under a drive
//! ([`SequenceOptions`]), tracked by [`pipeline::track_source`] with the default options and
//! scored against the renderer's exact truth ([`run_cell`] → [`CellReport`]).
//!
//! - [`tuning_cells`] span the envelope: the default scene; contrast at 8σ and 4σ; a bright
//!   strip on a dark background clamped on the left; 1920×1080 at 0.03 mm/px with a specular
//!   highlight; the microscope view (a 377 px strip entering from the top edge); a 1.5 px
//!   thin strip; the camera rolled 20° under an illumination gradient and strong vignetting;
//!   blur σ = 2 px; 1000 fps; ~10 px of motion per frame; the hard mode.
//! - [`held_out_cells`] are other seeds *and* other combinations, reported apart: tune on the
//!   first set only, so the second says what footage nobody tuned for gets.
//!
//! Cells are short (2–4 s at 60 fps: learning needs ~1.5 s of the 0.5 Hz sine; the hard
//! mode's 7 s hold its bubble, drops and jump) and are rendered on the fly ([`CellFrames`]),
//! so no cell holds its frames in memory.
//!
//! The issue's targets, which `tests/robustness.rs` asserts on a few cells and
//! `benches/robustness.rs` reports for all: no frame lost unless occluded
//! ([`CellReport::lost_unoccluded`] = 0); no row marked `ok` more than 1 px from the truth
//! ([`CellReport::max_ok_err_px`] ≤ 1); across-strip RMS ≤ 0.1 px where the contrast is
//! ≥ 8σ, ≤ 0.3 px at 4σ.
//!
//! ```
//! use ipmc_vision::robustness::{run_cell, tuning_cells};
//! use ipmc_vision::tracker::SearchMode;
//!
//! let mut cell = tuning_cells().into_iter().find(|c| c.name == "default").unwrap();
//! cell.spec = cell.spec.to_builder().duration_s(2.0).build()?; // a shorter run for the example
//! let report = run_cell(&cell, SearchMode::Small)?;
//! assert_eq!(report.frames, 120);
//! assert!(report.ms_per_frame_median > 0.0);
//! # Ok::<(), ipmc_vision::Error>(())
//! ```

use std::f64::consts::FRAC_PI_2;
use std::path::{Path, PathBuf};

use image::GrayImage;
use ipmc_plant::signals::Signal;

use crate::pipeline::{self, SideColumn, SideData, TrackOptions};
use crate::source::FrameSource;
use crate::synth::{
    ClampBlock, FrameSample, Highlight, Renderer, Scene, SequenceOptions, TruthTip,
    simulate_sequence,
};
use crate::tracker::{SearchMode, Status};
use crate::{Error, Result};

/// One cell of the matrix: a scene, how it is driven and filmed, and which set it belongs to.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct Cell {
    /// Short name (kebab-case, unique across both sets).
    pub name: &'static str,
    /// The scene (the same as `spec.scene()`).
    pub scene: Scene,
    /// Drive, frame rate, duration (its `scene` is [`Cell::scene`]).
    pub spec: SequenceOptions,
    /// Whether the cell is in the held-out set.
    pub held_out: bool,
}

impl Cell {
    fn new(name: &'static str, spec: SequenceOptions, held_out: bool) -> Self {
        Self {
            name,
            scene: spec.scene.clone(),
            spec,
            held_out,
        }
    }
}

/// **Assumption.** The default cells' length (s): 1.5 s of the 0.5 Hz sine to learn from,
/// and as much again tracked after it.
pub const CELL_DURATION_S: f64 = 3.0;

/// **Assumption.** The hard-mode cells' length (s): long enough for the bubble (3 s), the
/// dropped frames (up to frame 410) and the jump (6 s).
pub const HARD_CELL_DURATION_S: f64 = 7.0;

/// The default cell's spec with `scene`, [`CELL_DURATION_S`] long.
fn spec(scene: Scene) -> SequenceOptions {
    SequenceOptions {
        duration_s: CELL_DURATION_S,
        ..SequenceOptions::with_scene(scene)
    }
}

/// `spec` driven by a sine of `amplitude_v` at `frequency_hz`.
fn driven(spec: SequenceOptions, frequency_hz: f64, amplitude_v: f64) -> SequenceOptions {
    SequenceOptions {
        drive: Signal::sine(frequency_hz, amplitude_v, 0.0).expect("the cells' drives are valid"),
        ..spec
    }
}

/// The default clamp block's physical size (4.5 × 3.6 mm at 0.09 mm/px) at another scale.
fn clamp_block(mm_per_px: f64) -> Option<ClampBlock> {
    let d = ClampBlock::default();
    let k = crate::synth::DEFAULT_MM_PER_PX / mm_per_px;
    Some(
        ClampBlock::builder()
            .width_px(d.width_px() * k)
            .length_px(d.length_px() * k)
            .build()
            .expect("the default clamp block at a cell's scale is valid"),
    )
}

/// A camera `width_px` × `height_px` at `mm_per_px`, the clamp (and its block) at
/// `clamp_px`, the strip pointing along `rest_angle_rad`; the rest as [`Scene::default`].
fn camera(
    width_px: u32,
    height_px: u32,
    mm_per_px: f64,
    clamp_px: [f64; 2],
    rest_angle_rad: f64,
) -> Scene {
    Scene {
        width_px,
        height_px,
        mm_per_px,
        clamp_px,
        rest_angle_rad,
        clamp: clamp_block(mm_per_px),
        ..Scene::default()
    }
}

/// The cells to tune on: the issue's envelope, one nuisance (or one combination the issue
/// names) per cell, default seed.
///
/// | name | what |
/// |---|---|
/// | `default` | [`Scene::default`]: 640×480, 0.09 mm/px, contrast 145 at σ = 4 |
/// | `contrast-8sigma` | 40 grey levels at σ = 5 |
/// | `contrast-4sigma` | 20 grey levels at σ = 5 |
/// | `bright-left` | a bright strip (200) on a dark background (50), clamped on the left |
/// | `1080p-highlight` | 1920×1080 at 0.03 mm/px (8.3 px thick), a specular stripe brighter than the background; 1 V drive (≤ 10 px/frame) |
/// | `microscope` | [`SequenceOptions::microscope`]: 377 px thick, entering from the top edge |
/// | `microscope-right` | the microscope view, the strip entering from the right edge |
/// | `thin-1.5px` | 320×240 at 0.17 mm/px: 1.47 px thick |
/// | `roll-20-gradient` | the camera rolled 20°, gradient (0.2, 0.1), vignetting 0.4 |
/// | `blur-2px` | blur σ = 2 px |
/// | `1000fps` | 320×240 at 0.1 mm/px, clamped on the left, 1000 fps, 2 s |
/// | `motion-10px` | 1 Hz, 1.7 V: the tip moves up to 9.9 px per frame |
/// | `hard` | [`Scene::hard`]: flicker, bubble, dropped frames, jump; 7 s |
pub fn tuning_cells() -> Vec<Cell> {
    let d = Scene::default();
    vec![
        Cell::new("default", spec(d.clone()), false),
        Cell::new(
            "contrast-8sigma",
            spec(Scene {
                strip_level: 145.0,
                noise_sigma: 5.0,
                ..d.clone()
            }),
            false,
        ),
        Cell::new(
            "contrast-4sigma",
            spec(Scene {
                strip_level: 165.0,
                noise_sigma: 5.0,
                ..d.clone()
            }),
            false,
        ),
        Cell::new(
            "bright-left",
            spec(Scene {
                background_level: 50.0,
                strip_level: 200.0,
                ..camera(640, 480, 0.09, [170.0, 240.0], 0.0)
            }),
            false,
        ),
        Cell::new(
            "1080p-highlight",
            driven(
                spec(Scene {
                    highlight: Some(
                        Highlight::new(235.0, 0.12, 0.2).expect("the cell's highlight is valid"),
                    ),
                    ..camera(1920, 1080, 0.03, [960.0, 150.0], FRAC_PI_2)
                }),
                0.5,
                1.0,
            ),
            false,
        ),
        Cell::new(
            "microscope",
            SequenceOptions {
                duration_s: CELL_DURATION_S,
                ..SequenceOptions::microscope()
            },
            false,
        ),
        Cell::new(
            "microscope-right",
            {
                let scene = Scene {
                    rest_angle_rad: std::f64::consts::PI,
                    seed: 7,
                    ..Scene::microscope()
                }
                .with_rest_tip_px([768.0, 540.0]);
                SequenceOptions {
                    scene,
                    duration_s: CELL_DURATION_S,
                    ..SequenceOptions::microscope()
                }
            },
            false,
        ),
        Cell::new(
            "thin-1.5px",
            spec(camera(320, 240, 0.17, [160.0, 35.0], FRAC_PI_2)),
            false,
        ),
        Cell::new(
            "roll-20-gradient",
            spec(Scene {
                rest_angle_rad: FRAC_PI_2 + 20f64.to_radians(),
                gradient: [0.2, 0.1],
                vignetting: 0.4,
                ..d.clone()
            }),
            false,
        ),
        Cell::new(
            "blur-2px",
            spec(Scene {
                blur_sigma_px: 2.0,
                ..d.clone()
            }),
            false,
        ),
        Cell::new(
            "1000fps",
            SequenceOptions {
                fps: 1000.0,
                duration_s: 2.0,
                ..spec(camera(320, 240, 0.1, [30.0, 120.0], 0.0))
            },
            false,
        ),
        Cell::new("motion-10px", driven(spec(d), 1.0, 1.7), false),
        Cell::new(
            "hard",
            SequenceOptions {
                duration_s: HARD_CELL_DURATION_S,
                ..SequenceOptions::hard()
            },
            false,
        ),
    ]
}

/// The held-out cells: other seeds and other combinations, not to be looked at while tuning.
///
/// | name | what |
/// |---|---|
/// | `ho-default-seed` | the default scene, another seed |
/// | `ho-bright-roll-6sigma` | a bright strip, the camera rolled −15°, 30 grey levels at σ = 5 |
/// | `ho-720p-gradient` | 1280×720 at 0.05 mm/px, back-lit, gradient (−0.15, 0.1) |
/// | `ho-microscope-left` | the microscope view, the strip entering from the left edge |
/// | `ho-4k` | 3840×2160 at 0.015 mm/px (16.7 px thick); 0.5 V drive (≤ 10 px/frame); 2.5 s |
/// | `ho-30fps` | the default scene at 30 fps (~10 px per frame), 4 s |
/// | `ho-hard-seed` | the hard mode, another seed |
/// | `ho-thin-right-blur` | 400×300 at 0.15 mm/px (1.7 px thick), clamped on the right, blur 1.2 px, σ = 3 |
pub fn held_out_cells() -> Vec<Cell> {
    let d = Scene::default();
    vec![
        Cell::new(
            "ho-default-seed",
            spec(Scene {
                seed: 0x5eed_0001,
                ..d.clone()
            }),
            true,
        ),
        Cell::new(
            "ho-bright-roll-6sigma",
            spec(Scene {
                background_level: 60.0,
                strip_level: 90.0,
                noise_sigma: 5.0,
                rest_angle_rad: FRAC_PI_2 - 15f64.to_radians(),
                seed: 0x5eed_0002,
                ..d.clone()
            }),
            true,
        ),
        Cell::new(
            "ho-720p-gradient",
            spec(Scene {
                gradient: [-0.15, 0.1],
                seed: 0x5eed_0003,
                ..camera(1280, 720, 0.05, [640.0, 100.0], FRAC_PI_2)
            }),
            true,
        ),
        Cell::new(
            "ho-microscope-left",
            {
                let scene = Scene {
                    rest_angle_rad: 0.0,
                    seed: 0x5eed_0004,
                    ..Scene::microscope()
                }
                .with_rest_tip_px([1152.0, 540.0]);
                SequenceOptions {
                    scene,
                    duration_s: CELL_DURATION_S,
                    ..SequenceOptions::microscope()
                }
            },
            true,
        ),
        Cell::new(
            "ho-4k",
            driven(
                SequenceOptions {
                    duration_s: 2.5,
                    ..spec(Scene {
                        seed: 0x5eed_0005,
                        ..camera(3840, 2160, 0.015, [1920.0, 200.0], FRAC_PI_2)
                    })
                },
                0.5,
                0.5,
            ),
            true,
        ),
        Cell::new(
            "ho-30fps",
            SequenceOptions {
                fps: 30.0,
                duration_s: 4.0,
                ..spec(Scene {
                    seed: 0x5eed_0006,
                    ..d
                })
            },
            true,
        ),
        Cell::new(
            "ho-hard-seed",
            SequenceOptions {
                duration_s: HARD_CELL_DURATION_S,
                ..SequenceOptions::with_scene(Scene {
                    seed: 0x5eed_0007,
                    ..Scene::hard()
                })
            },
            true,
        ),
        Cell::new(
            "ho-thin-right-blur",
            spec(Scene {
                blur_sigma_px: 1.2,
                noise_sigma: 3.0,
                seed: 0x5eed_0008,
                ..camera(400, 300, 0.15, [360.0, 150.0], std::f64::consts::PI)
            }),
            true,
        ),
    ]
}

/// A cell's footage as a [`FrameSource`], rendered frame by frame as it is read (no frame is
/// held but the caller's); dropped frames are skipped, as [`render_sequence`] does.
///
/// [`render_sequence`]: crate::synth::render_sequence
#[derive(Debug, Clone)]
pub struct CellFrames {
    renderer: Renderer,
    /// The delivered frames' instants.
    samples: Vec<FrameSample>,
    next: usize,
    fps: f64,
    path: PathBuf,
}

impl CellFrames {
    /// Simulates `cell`'s sequence and prepares its renderer.
    ///
    /// # Errors
    /// As [`simulate_sequence`] and [`Renderer::new`].
    pub fn new(cell: &Cell) -> Result<Self> {
        let samples = simulate_sequence(&cell.spec)?
            .into_iter()
            .filter(|s| !s.dropped)
            .collect();
        Ok(Self {
            renderer: Renderer::new(cell.spec.scene.clone())?,
            samples,
            next: 0,
            fps: cell.spec.fps,
            path: PathBuf::from(format!("cell:{}", cell.name)),
        })
    }

    /// The delivered frames' instants (time, drive, tip displacement), in order.
    pub fn samples(&self) -> &[FrameSample] {
        &self.samples
    }

    /// The ground truth of every delivered frame, in order (computed, not rendered).
    ///
    /// # Errors
    /// As [`Renderer::truth_tip`].
    pub fn truth(&self) -> Result<Vec<TruthTip>> {
        self.samples
            .iter()
            .map(|s| self.renderer.truth_tip(s.frame, s.tip_lateral_mm))
            .collect()
    }
}

impl FrameSource for CellFrames {
    fn width(&self) -> u32 {
        self.renderer.scene().width_px
    }

    fn height(&self) -> u32 {
        self.renderer.scene().height_px
    }

    fn frame_count(&self) -> Option<usize> {
        Some(self.samples.len())
    }

    fn fps(&self) -> Option<f64> {
        Some(self.fps)
    }

    fn path(&self) -> &Path {
        &self.path
    }

    fn frame_name(&self, index: usize) -> String {
        match self.samples.get(index) {
            Some(s) => format!("{}#{}", self.path.display(), s.frame),
            None => format!("{}#?", self.path.display()),
        }
    }

    fn read_next_into(&mut self, frame: &mut GrayImage) -> Result<Option<usize>> {
        let Some(s) = self.samples.get(self.next) else {
            return Ok(None);
        };
        self.renderer
            .render_into(s.frame, s.tip_lateral_mm, frame)?;
        self.next += 1;
        Ok(Some(self.next - 1))
    }
}

/// How the tracker did on one cell.
///
/// Errors are tip − truth in px; "across" and "along" are their components across and along
/// the strip's *rest* axis (not the bent tip's tangent). RMS figures and `max_ok_err_px` are
/// over the rows marked `ok` whose frame the truth does not mark occluded; NaN when there are
/// none.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct CellReport {
    /// The cell's name.
    pub name: &'static str,
    /// Whether the cell is held out.
    pub held_out: bool,
    /// Frames tracked (delivered frames).
    pub frames: usize,
    /// Frames with status `lost`.
    pub lost: usize,
    /// Frames with status `predicted`.
    pub predicted: usize,
    /// Frames with status `ok`.
    pub ok: usize,
    /// RMS of the x error (px).
    pub x_rms_px: f64,
    /// RMS of the y error (px).
    pub y_rms_px: f64,
    /// RMS of the error across the rest axis (px).
    pub across_rms_px: f64,
    /// RMS of the error along the rest axis (px).
    pub along_rms_px: f64,
    /// Largest error of a row marked `ok` (px).
    pub max_ok_err_px: f64,
    /// Frames lost whose tip the truth does not mark occluded.
    pub lost_unoccluded: usize,
    /// Median processing time per frame (ms; rendering and learning excluded).
    pub ms_per_frame_median: f64,
    /// 95th percentile of the processing time per frame (ms).
    pub ms_per_frame_p95: f64,
}

/// Tracks `cell` with [`pipeline::track_source`] (default [`TrackOptions`], `search` as
/// given, the drive current and the frame times as side data) and scores it against the
/// renderer's truth.
///
/// Frames are rendered as the pipeline reads them; the pipeline times only its processing,
/// so rendering never counts in the timings.
///
/// # Errors
/// As [`CellFrames::new`] and [`pipeline::track_source`] (e.g. [`Error::RouteLearning`] when
/// the route cannot be learnt from the cell's first seconds).
pub fn run_cell(cell: &Cell, search: SearchMode) -> Result<CellReport> {
    let mut frames = CellFrames::new(cell)?;
    let truth = frames.truth()?;
    let times: Vec<f64> = frames.samples().iter().map(|s| s.t_s).collect();
    let current: Vec<f64> = frames.samples().iter().map(|s| s.current_ma).collect();
    let side_path = PathBuf::from(format!("cell:{}/signals", cell.name));
    let side = SideData {
        times: Some(SideColumn::new(&side_path, &times)),
        current_ma: Some(SideColumn::new(&side_path, &current)),
    };
    let mut options = TrackOptions::default();
    options.tracker.search = search;
    let (axis, normal) = cell.spec.scene.axes();
    let mut sums = [0.0f64; 4]; // x², y², across², along²
    let (mut n_scored, mut ok, mut lost_unoccluded) = (0usize, 0usize, 0usize);
    let mut max_ok_err_px = 0.0f64;
    let summary = pipeline::track_source(
        &mut frames,
        cell.spec.fps,
        side,
        &options,
        |record, _, _| {
            let t = truth
                .get(record.index)
                .ok_or_else(|| Error::FramesMismatch {
                    path: side_path.clone(),
                    message: format!("no truth for frame {}", record.index),
                })?;
            let m = &record.measurement;
            match m.status {
                Status::Ok => {
                    ok += 1;
                    if !t.occluded {
                        let (dx, dy) = (m.x_px - t.x_px, m.y_px - t.y_px);
                        let across = dx * normal[0] + dy * normal[1];
                        let along = dx * axis[0] + dy * axis[1];
                        for (s, e) in sums.iter_mut().zip([dx, dy, across, along]) {
                            *s += e * e;
                        }
                        n_scored += 1;
                        // NaN-safe: a NaN position marked ok counts as infinitely wrong.
                        let err = dx.hypot(dy);
                        max_ok_err_px = if err.is_nan() {
                            f64::INFINITY
                        } else {
                            max_ok_err_px.max(err)
                        };
                    }
                }
                Status::Lost if !t.occluded => lost_unoccluded += 1,
                Status::Lost | Status::Predicted => {}
            }
            Ok(())
        },
    )?;
    let rms = |s: f64| {
        if n_scored == 0 {
            f64::NAN
        } else {
            (s / n_scored as f64).sqrt()
        }
    };
    Ok(CellReport {
        name: cell.name,
        held_out: cell.held_out,
        frames: summary.frames,
        lost: summary.lost,
        predicted: summary.predicted,
        ok,
        x_rms_px: rms(sums[0]),
        y_rms_px: rms(sums[1]),
        across_rms_px: rms(sums[2]),
        along_rms_px: rms(sums[3]),
        max_ok_err_px: if n_scored == 0 {
            f64::NAN
        } else {
            max_ok_err_px
        },
        lost_unoccluded,
        ms_per_frame_median: summary.process_ms_quantile(0.5),
        ms_per_frame_p95: summary.process_ms_quantile(0.95),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every cell: valid, named once, in its set, its tip in the frame with room to spare and
    /// moving at most ~10 px per frame (the envelope's limit) — checked on the simulated
    /// plant, no rendering.
    #[test]
    fn cells_stay_inside_the_envelope() {
        let tuning = tuning_cells();
        let held = held_out_cells();
        assert!(tuning.iter().all(|c| !c.held_out));
        assert!(held.iter().all(|c| c.held_out));
        let mut names: Vec<&str> = tuning.iter().chain(&held).map(|c| c.name).collect();
        let n = names.len();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), n, "names are unique");
        for cell in tuning.iter().chain(&held) {
            assert_eq!(cell.scene, cell.spec.scene, "{}", cell.name);
            let frames = CellFrames::new(cell).unwrap();
            let truth = frames.truth().unwrap();
            let s = &cell.scene;
            let thickness_px = s.geometry.thickness_mm() / s.mm_per_px;
            assert!(
                (1.4..=400.0).contains(&thickness_px),
                "{}: {thickness_px} px",
                cell.name
            );
            let (w, h) = (f64::from(s.width_px), f64::from(s.height_px));
            // The end face's half-width plus a margin stays inside.
            let room = 0.5 * thickness_px + 10.0;
            let mut step_px = 0.0f64;
            for (k, t) in truth.iter().enumerate() {
                assert!(
                    t.x_px > room && t.x_px < w - room && t.y_px > room && t.y_px < h - room,
                    "{}: frame {k} tip at ({}, {})",
                    cell.name,
                    t.x_px,
                    t.y_px
                );
                if k > 0 && frames.samples()[k].frame == frames.samples()[k - 1].frame + 1 {
                    let p = &truth[k - 1];
                    // The hard mode's jump is a deliberate discontinuity.
                    if s.jump
                        .is_none_or(|j| frames.samples()[k].frame != j.from_frame())
                    {
                        step_px = step_px.max((t.x_px - p.x_px).hypot(t.y_px - p.y_px));
                    }
                }
            }
            assert!(step_px <= 10.5, "{}: {step_px} px per frame", cell.name);
            if cell.name.starts_with("motion") || cell.name == "ho-30fps" {
                assert!(step_px >= 9.0, "{}: {step_px} px per frame", cell.name);
            }
            let duration = cell.spec.duration_s;
            assert!(
                (2.0..=HARD_CELL_DURATION_S).contains(&duration),
                "{}",
                cell.name
            );
        }
        let thin = tuning.iter().find(|c| c.name == "thin-1.5px").unwrap();
        let t = thin.scene.geometry.thickness_mm() / thin.scene.mm_per_px;
        assert!((t - 1.47).abs() < 0.01, "{t}");
    }

    #[test]
    fn cell_frames_render_the_delivered_frames_on_the_fly() {
        let cell = Cell::new(
            "tiny",
            SequenceOptions {
                duration_s: 0.1,
                ..SequenceOptions::with_scene(Scene {
                    dropped_frames: vec![2, 3],
                    ..Scene::default()
                })
            },
            false,
        );
        let mut source = CellFrames::new(&cell).unwrap();
        assert_eq!(source.frame_count(), Some(4));
        assert_eq!((source.width(), source.height()), (640, 480));
        assert_eq!(source.frame_name(2), "cell:tiny#4");
        let mut frame = GrayImage::new(1, 1);
        let mut seen = Vec::new();
        while let Some(i) = source.read_next_into(&mut frame).unwrap() {
            seen.push(i);
        }
        assert_eq!(seen, [0, 1, 2, 3]);
        let frames: Vec<usize> = source.samples().iter().map(|s| s.frame).collect();
        assert_eq!(frames, [0, 1, 4, 5]);
        // The last frame read is frame 5 as the renderer draws it.
        let mut renderer = Renderer::new(cell.scene.clone()).unwrap();
        let (direct, _) = renderer
            .render(5, source.samples()[3].tip_lateral_mm)
            .unwrap();
        assert_eq!(direct.as_raw(), frame.as_raw());
    }
}
