//! Sequences: the plant simulated at 1 kHz, sampled at the camera's frame times, rendered
//! frame by frame, and the ground-truth CSV.

use std::path::Path;

use image::GrayImage;
use ipmc_plant::DiscreteSystem;
use ipmc_plant::model::IpmcModel;
use ipmc_plant::sensors::{DriveCircuit, DriveCurrent};
use ipmc_plant::signals::{Signal, sample_count};

use super::render::{Renderer, TruthTip};
use super::scene::Scene;
use crate::csv_io::{self, CsvFile};
use crate::{Error, Result};
use ipmc_plant::InvalidParameter;

/// **Assumption.** Camera frame rate (frames per second): the paper's 60 fps camera.
pub const DEFAULT_FPS: f64 = 60.0;

/// **Assumption.** Length of a rendered sequence (s): five periods of the default drive.
pub const DEFAULT_DURATION_S: f64 = 10.0;

/// **Assumption.** Frequency of the default drive (Hz): a slow sine the tracker can learn the
/// tip's route from, well below the strip's 1.4 Hz corner (τ1 = 0.114 s).
pub const DEFAULT_DRIVE_FREQUENCY_HZ: f64 = 0.5;

/// **Assumption.** Amplitude of the default drive (V): half the ±3 V limit; with the default
/// model the tip swings about ±8.5 mm (±94 px).
pub const DEFAULT_DRIVE_AMPLITUDE_V: f64 = 1.5;

/// **Assumption.** Amplitude of [`SequenceOptions::microscope`]'s drive (V): 1 % of the default's
/// 1.5 V. The drive is linear in amplitude and the default plant swings the tip about
/// ±8.5 mm at 1.5 V (0.5 Hz), so this is ±0.085 mm: ±160 px at
/// [`MICROSCOPE_MM_PER_PX`](super::MICROSCOPE_MM_PER_PX), at most 160·π/60 ≈ 8.4 px per frame
/// at 60 fps (the envelope's limit is 10), and the 377 px wide end stays > 400 px from the
/// frame's sides.
pub const MICROSCOPE_DRIVE_AMPLITUDE_V: f64 = 0.015;

/// **Assumption.** Sample period of the plant simulation (s): 1 ms, as
/// [`ipmc_plant::model::DEFAULT_TS_S`].
pub const DEFAULT_PLANT_TS_S: f64 = 1e-3;

/// The header of the ground-truth CSV written by [`write_truth_csv`].
pub const TRUTH_CSV_HEADER: [&str; 6] = [
    "frame",
    "t_s",
    "tip_x_px",
    "tip_y_px",
    "lateral_mm",
    "occluded",
];

/// What to film: the scene, the camera's timing, the drive and the plant.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceOptions {
    /// The scene (its dropped frames and jump apply to the sequence).
    pub(crate) scene: Scene,
    /// Frame rate (frames per second), finite and > 0. Default [`DEFAULT_FPS`].
    pub(crate) fps: f64,
    /// Duration (s), finite and ≥ 0: frames at `k/fps` for `k < round(duration_s·fps)`.
    /// Default [`DEFAULT_DURATION_S`].
    pub(crate) duration_s: f64,
    /// Drive voltage (V). Default a 0.5 Hz, 1.5 V sine.
    pub(crate) drive: Signal,
    /// The strip's dynamics, the tip in mm per volt. Default [`IpmcModel::default`].
    pub(crate) model: IpmcModel,
    /// Sample period of the plant simulation (s). Default [`DEFAULT_PLANT_TS_S`].
    pub(crate) plant_ts_s: f64,
    /// The drive circuit whose current is recorded. Default [`DriveCircuit::default`].
    pub(crate) circuit: DriveCircuit,
}

impl Default for SequenceOptions {
    /// The default scene filmed at 60 fps for 10 s under a 0.5 Hz, 1.5 V sine.
    fn default() -> Self {
        Self::with_scene(Scene::default())
    }
}

impl SequenceOptions {
    /// A builder from the defaults ([`SequenceOptions::default`]).
    pub fn builder() -> SequenceOptionsBuilder {
        SequenceOptionsBuilder {
            inner: Self::default(),
        }
    }

    /// A builder starting from these settings (e.g. [`SequenceOptions::hard`]'s or
    /// [`SequenceOptions::with_scene`]'s), to change some of them.
    pub fn to_builder(&self) -> SequenceOptionsBuilder {
        SequenceOptionsBuilder {
            inner: self.clone(),
        }
    }

    /// The scene (its dropped frames and jump apply to the sequence).
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Frame rate (frames per second), finite and > 0. Default [`DEFAULT_FPS`].
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// Duration (s), finite and ≥ 0: frames at `k/fps` for `k < round(duration_s·fps)`.
    /// Default [`DEFAULT_DURATION_S`].
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// Drive voltage (V). Default a 0.5 Hz, 1.5 V sine.
    pub fn drive(&self) -> &Signal {
        &self.drive
    }

    /// The strip's dynamics, the tip in mm per volt. Default [`IpmcModel::default`].
    pub fn model(&self) -> IpmcModel {
        self.model
    }

    /// Sample period of the plant simulation (s). Default [`DEFAULT_PLANT_TS_S`].
    pub fn plant_ts_s(&self) -> f64 {
        self.plant_ts_s
    }

    /// The drive circuit whose current is recorded. Default [`DriveCircuit::default`].
    pub fn circuit(&self) -> DriveCircuit {
        self.circuit
    }
}

/// Builds a [`SequenceOptions`]: starts from the defaults, one setter per setting, every setting
/// checked once by [`SequenceOptionsBuilder::build`].
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub struct SequenceOptionsBuilder {
    inner: SequenceOptions,
}

impl SequenceOptionsBuilder {
    /// Sets [`SequenceOptions::scene`].
    pub fn scene(mut self, value: Scene) -> Self {
        self.inner.scene = value;
        self
    }

    /// Sets [`SequenceOptions::fps`].
    pub fn fps(mut self, value: f64) -> Self {
        self.inner.fps = value;
        self
    }

    /// Sets [`SequenceOptions::duration_s`].
    pub fn duration_s(mut self, value: f64) -> Self {
        self.inner.duration_s = value;
        self
    }

    /// Sets [`SequenceOptions::drive`].
    pub fn drive(mut self, value: Signal) -> Self {
        self.inner.drive = value;
        self
    }

    /// Sets [`SequenceOptions::model`].
    pub fn model(mut self, value: IpmcModel) -> Self {
        self.inner.model = value;
        self
    }

    /// Sets [`SequenceOptions::plant_ts_s`].
    pub fn plant_ts_s(mut self, value: f64) -> Self {
        self.inner.plant_ts_s = value;
        self
    }

    /// Sets [`SequenceOptions::circuit`].
    pub fn circuit(mut self, value: DriveCircuit) -> Self {
        self.inner.circuit = value;
        self
    }

    /// The settings, checked.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) naming the first setting out of
    /// its range.
    pub fn build(self) -> Result<SequenceOptions> {
        self.inner.check()?;
        Ok(self.inner)
    }
}

impl SequenceOptions {
    /// The defaults with `scene`.
    pub fn with_scene(scene: Scene) -> Self {
        let drive = Signal::sine(DEFAULT_DRIVE_FREQUENCY_HZ, DEFAULT_DRIVE_AMPLITUDE_V, 0.0)
            .expect("the default drive's constants are valid");
        Self {
            scene,
            fps: DEFAULT_FPS,
            duration_s: DEFAULT_DURATION_S,
            drive,
            model: IpmcModel::default(),
            plant_ts_s: DEFAULT_PLANT_TS_S,
            circuit: DriveCircuit::default(),
        }
    }

    /// The defaults with [`Scene::hard`]: flicker, a bubble crossing the tip's route, dropped
    /// frames and a 3 mm jump.
    pub fn hard() -> Self {
        Self::with_scene(Scene::hard())
    }

    /// [`Scene::microscope`] under a 0.5 Hz sine of [`MICROSCOPE_DRIVE_AMPLITUDE_V`]
    /// (±0.085 mm, ±160 px at the tip), 60 fps, 10 s.
    ///
    /// ```
    /// use ipmc_vision::synth::{SequenceOptions, simulate_sequence};
    ///
    /// let spec = SequenceOptions::microscope().to_builder().duration_s(2.0).build()?;
    /// let frames = simulate_sequence(&spec)?;
    /// let px = |mm: f64| mm / spec.scene().mm_per_px();
    /// let swing = frames.iter().map(|f| px(f.tip_lateral_mm).abs()).fold(0.0, f64::max);
    /// let step = frames.windows(2).map(|w| px(w[1].tip_lateral_mm - w[0].tip_lateral_mm).abs()).fold(0.0, f64::max);
    /// assert!(swing > 100.0 && swing < 170.0, "{swing}");
    /// assert!(step < 10.0, "{step}");
    /// # Ok::<(), ipmc_vision::Error>(())
    /// ```
    pub fn microscope() -> Self {
        let drive = Signal::sine(
            DEFAULT_DRIVE_FREQUENCY_HZ,
            MICROSCOPE_DRIVE_AMPLITUDE_V,
            0.0,
        )
        .expect("the microscope drive's constants are valid");
        Self {
            drive,
            ..Self::with_scene(Scene::microscope())
        }
    }

    /// Checks every setting.
    pub(crate) fn check(&self) -> Result<()> {
        InvalidParameter::check("fps", self.fps, "a finite frame rate > 0", |f| f > 0.0)?;
        InvalidParameter::check(
            "duration_s",
            self.duration_s,
            "a finite duration >= 0 (s)",
            |d| d >= 0.0,
        )?;
        InvalidParameter::check(
            "plant_ts_s",
            self.plant_ts_s,
            "a finite sample period > 0 (s)",
            |t| t > 0.0,
        )?;
        Ok(())
    }

    /// Number of frames, `round(duration_s·fps)`, dropped ones included.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `"fps"` or `"duration_s"`.
    pub fn frame_count(&self) -> Result<usize> {
        InvalidParameter::check("fps", self.fps, "a finite frame rate > 0", |f| f > 0.0)?;
        Ok(sample_count(self.duration_s, 1.0 / self.fps)?)
    }
}

/// One camera frame's instant of a simulated sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct FrameSample {
    /// Frame index (dropped frames keep theirs).
    pub frame: usize,
    /// Frame time `frame/fps` (s).
    pub t_s: f64,
    /// Drive voltage at the plant sample nearest `t_s` (V).
    pub voltage_v: f64,
    /// Drive current at that sample (mA).
    pub current_ma: f64,
    /// Tip lateral displacement (mm), the jump included.
    pub tip_lateral_mm: f64,
    /// Whether the camera drops this frame.
    pub dropped: bool,
}

/// Simulates the plant and the drive circuit every `plant_ts_s` and samples them at every
/// frame time `t_k = k/fps` (plant sample `round(t_k/ts)`), adding the scene's jump.
///
/// The model's output is the tip in mm. The plant is strictly proper, so
/// the displacement at a sample depends on the voltages before it.
///
/// # Errors
/// [`Error::InvalidParameter`] for a bad `fps` or `duration_s`;
/// [`Error::Plant`] for a bad `plant_ts_s`, model or circuit; and, for a frame whose tip lies
/// beyond the strip's reach, [`Error::InvalidParameter`] naming `"tip_lateral_mm"` with the
/// offending value (the first such frame's). The scene is validated too.
pub fn simulate_sequence(spec: &SequenceOptions) -> Result<Vec<FrameSample>> {
    let n_frames = spec.frame_count()?;
    let ts = spec.plant_ts_s;
    let plant = spec.model.discretize(ts)?;
    let mut plant_sim = plant.simulator();
    let mut circuit = DriveCurrent::new(spec.circuit, ts)?;
    let mut drive = spec.drive.iter(ts)?;
    let max_mm = spec.scene.geometry.max_tip_lateral_mm();

    let mut frames = Vec::with_capacity(n_frames);
    // The plant sample simulated last (its values) and the index of the next one.
    let mut next_n = 0usize;
    let mut last = (0.0, 0.0, 0.0);
    for k in 0..n_frames {
        let t_s = k as f64 / spec.fps;
        let n_k = (t_s / ts).round() as usize;
        while next_n <= n_k {
            let u = drive.next().unwrap_or(0.0);
            let y = plant_sim.step(u);
            let i = circuit.step(u);
            last = (u, i, y);
            next_n += 1;
        }
        let (voltage_v, current_ma, y) = last;
        let jump = spec
            .scene
            .jump
            .filter(|j| k >= j.from_frame())
            .map_or(0.0, |j| j.offset_mm());
        let tip_lateral_mm = y + jump;
        if !(tip_lateral_mm.is_finite() && tip_lateral_mm.abs() <= max_mm) {
            return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "tip_lateral_mm",
                value: tip_lateral_mm,
                expected: "a tip displacement within the strip's reach (0.7246 × length_mm): \
                           reduce the drive, the model gain or the jump",
            }));
        }
        frames.push(FrameSample {
            frame: k,
            t_s,
            voltage_v,
            current_ma,
            tip_lateral_mm,
            dropped: spec.scene.is_dropped(k),
        });
    }
    Ok(frames)
}

/// One row of the ground truth: a delivered frame's tip.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct TruthRow {
    /// Frame index.
    pub frame: usize,
    /// Frame time (s).
    pub t_s: f64,
    /// Image x of the tip (px).
    pub tip_x_px: f64,
    /// Image y of the tip (px).
    pub tip_y_px: f64,
    /// Tip lateral displacement (mm).
    pub lateral_mm: f64,
    /// Whether the bubble covers the tip.
    pub occluded: bool,
}

impl TruthRow {
    /// The row of frame `frame` at `t_s` with tip `truth`.
    pub fn new(frame: usize, t_s: f64, truth: &TruthTip) -> Self {
        Self {
            frame,
            t_s,
            tip_x_px: truth.x_px,
            tip_y_px: truth.y_px,
            lateral_mm: truth.lateral_mm,
            occluded: truth.occluded,
        }
    }
}

/// Simulates `spec` ([`simulate_sequence`]), renders every delivered frame into one reused
/// image and hands it to `on_frame(frame_index, t_s, image, truth)`; returns the ground truth
/// of the delivered frames.
///
/// Dropped frames are skipped: the callback sees the original indices and times, so the gaps
/// show. An error from the callback stops the sequence and is returned.
///
/// # Errors
/// As [`simulate_sequence`] and [`Renderer::new`]; whatever `on_frame` returns.
pub fn render_sequence<F>(spec: &SequenceOptions, mut on_frame: F) -> Result<Vec<TruthRow>>
where
    F: FnMut(usize, f64, &GrayImage, &TruthTip) -> Result<()>,
{
    let frames = simulate_sequence(spec)?;
    let mut renderer = Renderer::new(spec.scene.clone())?;
    let mut image = GrayImage::new(spec.scene.width_px, spec.scene.height_px);
    let mut rows = Vec::with_capacity(frames.len());
    for f in frames.iter().filter(|f| !f.dropped) {
        let truth = renderer.render_into(f.frame, f.tip_lateral_mm, &mut image)?;
        on_frame(f.frame, f.t_s, &image, &truth)?;
        rows.push(TruthRow::new(f.frame, f.t_s, &truth));
    }
    Ok(rows)
}

/// Writes the ground truth as CSV with the header [`TRUTH_CSV_HEADER`]
/// (`frame,t_s,tip_x_px,tip_y_px,lateral_mm,occluded`), `occluded` as 0/1, numbers in
/// shortest round-trip form.
///
/// # Errors
/// [`Error::Io`] naming `path` if it cannot be created or written.
pub fn write_truth_csv(path: impl AsRef<Path>, rows: &[TruthRow]) -> Result<()> {
    let mut file = CsvFile::create(path.as_ref())?;
    file.write_record(TRUTH_CSV_HEADER)?;
    for r in rows {
        file.write_record([
            r.frame.to_string(),
            r.t_s.to_string(),
            r.tip_x_px.to_string(),
            r.tip_y_px.to_string(),
            r.lateral_mm.to_string(),
            u8::from(r.occluded).to_string(),
        ])?;
    }
    file.commit()
}

/// Reads a ground-truth CSV written by [`write_truth_csv`].
///
/// # Errors
/// [`Error::Io`] if the file cannot be read; [`Error::Csv`] naming the line for a header other
/// than [`TRUTH_CSV_HEADER`], a row of the wrong length or a cell that does not parse.
pub fn read_truth_csv(path: impl AsRef<Path>) -> Result<Vec<TruthRow>> {
    let path = path.as_ref();
    let mut reader = csv_io::open(
        path,
        csv::ReaderBuilder::new().has_headers(false).flexible(true),
    )?;
    let csv_error = |line: usize, message: String| csv_io::error(path, line, message);
    let mut rows = Vec::new();
    let mut saw_header = false;
    for (i, record) in reader.records().enumerate() {
        let line = i + 1;
        let record =
            record.map_err(|e| csv_io::io_or(e, path, |e| csv_error(line, e.to_string())))?;
        if line == 1 {
            if record.iter().map(str::trim).ne(TRUTH_CSV_HEADER) {
                return Err(csv_error(
                    line,
                    format!("expected the header {}", TRUTH_CSV_HEADER.join(",")),
                ));
            }
            saw_header = true;
            continue;
        }
        if record.len() != TRUTH_CSV_HEADER.len() {
            return Err(csv_error(
                line,
                format!("expected 6 cells, found {}", record.len()),
            ));
        }
        let cell = |k: usize| record[k].trim();
        let number = |k: usize| -> Result<f64> {
            csv_io::cell(path, line, cell(k), || {
                format!("{}: not a number: {:?}", TRUTH_CSV_HEADER[k], cell(k))
            })
        };
        let frame = csv_io::cell(path, line, cell(0), || {
            format!("frame: not a frame index: {:?}", cell(0))
        })?;
        let occluded = match cell(5) {
            "0" => false,
            "1" => true,
            other => {
                return Err(csv_error(
                    line,
                    format!("occluded: expected 0 or 1, found {other:?}"),
                ));
            }
        };
        rows.push(TruthRow {
            frame,
            t_s: number(1)?,
            tip_x_px: number(2)?,
            tip_y_px: number(3)?,
            lateral_mm: number(4)?,
            occluded,
        });
    }
    if !saw_header {
        return Err(csv_error(1, "empty file: expected the header".to_string()));
    }
    Ok(rows)
}
