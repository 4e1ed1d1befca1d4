//! The virtual experiment: the paper's section 4.2 with the real tracker in the loop.
//!
//! The plant runs at 1 kHz; every camera frame (60 fps) the renderer ([`ipmc_vision::synth`])
//! draws the strip as it is, the tracker ([`ipmc_vision::tracker`]) measures its tip, and the
//! measurement reaches the controller [`ExperimentOptions::delay_frames`] frames later (the
//! paper's camera loop). The camera and tracker are a [`Sensor`] ([`CameraSensor`]) of the one
//! closed-loop engine, [`ipmc_control::closed_loop::run`], which runs the controller once per
//! frame and holds its command, limited to ±3 V, until the next. [`LaserFeedback`] instead
//! reads a laser spot 20 mm from the clamp every plant sample, as in the paper's Fig. 17;
//! [`ExperimentOptions::model_camera`] is the true tip at the camera's rate and delay (the model
//! the gains are tuned on).
//!
//! [`CameraSensor::learn`] first learns the route from a short open-loop sinusoid, as the paper
//! does before its experiments.
//!
//! ```no_run
//! use ipmc_control::closed_loop::run;
//! use ipmc_control::pid::Pid;
//! use ipmc_paper::experiment::{CameraSensor, ExperimentOptions};
//! use ipmc_plant::IpmcModel;
//!
//! let strip = IpmcModel::builder().tau_r_s(4.64).build()?;
//! let options = ExperimentOptions::builder(strip).build()?;
//! let mut camera = CameraSensor::learn(&options)?;
//! let mut pid = Pid::paper(0.3, 10.0, 0.0, 1.0 / options.fps())?;
//! let r = options.reference_mm(5.0, 20.0); // 5 mm for 20 s, one value per plant sample
//! let trace = run(&mut options.plant()?, &mut pid, &mut camera, &r, &options.loop_config()?)?;
//! println!("lost {} of {} frames", trace.missed, trace.measurements);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use ipmc_control::closed_loop::{LoopOptions, ModelSensor, Sensor, SensorError, Trace};
use ipmc_plant::geometry::StripGeometry;
use ipmc_plant::sensors::{DriveCircuit, DriveCurrent, LaserSensor};
use ipmc_plant::signals::Signal;
use ipmc_plant::{DiscreteSystem, Filter, InvalidParameter, IpmcModel, Limit};
use ipmc_vision::route::{RouteLearner, RouteOptions};
use ipmc_vision::source::GrayImage;
use ipmc_vision::synth::{Renderer, Scene, SequenceOptions, simulate_sequence};
use ipmc_vision::tracker::{Status, Tracker, TrackerOptions};

pub use crate::{Error, Result};

/// The rig: strip, timing, scene and drive. Made by [`ExperimentOptions::builder`], checked
/// once by [`ExperimentOptionsBuilder::build`].
#[derive(Debug, Clone)]
pub struct ExperimentOptions {
    strip: IpmcModel,
    plant_ts_s: f64,
    fps: f64,
    delay_frames: usize,
    scene: Scene,
    circuit: DriveCircuit,
    laser: LaserSensor,
    limit: Limit,
}

/// Builds [`ExperimentOptions`]; see [`ExperimentOptions::builder`] for the defaults.
#[derive(Debug, Clone)]
#[must_use]
pub struct ExperimentOptionsBuilder {
    options: ExperimentOptions,
}

impl ExperimentOptions {
    /// The defaults around `strip`: a 1 ms plant sample, 60 fps, one frame of delay, the
    /// default scene, drive circuit and laser, and a ±3 V drive limit.
    pub fn builder(strip: IpmcModel) -> ExperimentOptionsBuilder {
        ExperimentOptionsBuilder {
            options: Self {
                strip,
                plant_ts_s: 1e-3,
                fps: 60.0,
                delay_frames: 1,
                scene: Scene::default(),
                circuit: DriveCircuit::default(),
                laser: LaserSensor::default(),
                limit: Limit::default(),
            },
        }
    }

    /// The strip's dynamics (the tip in mm per volt).
    pub fn strip(&self) -> IpmcModel {
        self.strip
    }

    /// Plant sample period (s).
    pub fn plant_ts_s(&self) -> f64 {
        self.plant_ts_s
    }

    /// Camera frame rate (frames per second).
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// Frames between a frame's capture and its measurement reaching the controller.
    pub fn delay_frames(&self) -> usize {
        self.delay_frames
    }

    /// The camera's view.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The drive circuit (the current the tracker reads).
    pub fn circuit(&self) -> DriveCircuit {
        self.circuit
    }

    /// The laser of [`LaserFeedback`] and of the camera-vs-laser comparison.
    pub fn laser(&self) -> LaserSensor {
        self.laser
    }

    /// The drive limit.
    pub fn limit(&self) -> Limit {
        self.limit
    }

    fn geometry(&self) -> StripGeometry {
        self.scene.geometry()
    }

    /// The strip's simulator at [`ExperimentOptions::plant_ts_s`], at rest.
    ///
    /// # Errors
    /// Plant errors (discretisation).
    pub fn plant(&self) -> Result<Filter> {
        Ok(self.strip.discretize(self.plant_ts_s)?.simulator())
    }

    /// The loop's settings: the plant sample period and the drive limit.
    ///
    /// # Errors
    /// Bad settings.
    pub fn loop_config(&self) -> Result<LoopOptions> {
        Ok(LoopOptions::builder(self.plant_ts_s)
            .limit(self.limit)
            .build()?)
    }

    /// A constant reference of `r_mm` for `duration_s`, one value per plant sample.
    pub fn reference_mm(&self, r_mm: f64, duration_s: f64) -> Vec<f64> {
        vec![r_mm; (duration_s / self.plant_ts_s).round().max(0.0) as usize]
    }

    /// The true tip at the camera's rate and delay: the model the gains are tuned on.
    ///
    /// # Errors
    /// Control errors (the frame rate was checked by [`ExperimentOptionsBuilder::build`]).
    pub fn model_camera(&self) -> Result<ModelSensor> {
        Ok(ModelSensor::builder()
            .rate_hz(self.fps)
            .latency(self.delay_frames)
            .build()?)
    }

    /// What the laser ([`ExperimentOptions::laser`]) read over a run, per plant sample (mm; NaN
    /// where the spot left its range).
    pub fn laser_mm(&self, trace: &Trace) -> Vec<f64> {
        let laser = LaserFeedback::new(self);
        trace
            .y
            .iter()
            .map(|&y| laser.reading_mm(y).unwrap_or(f64::NAN))
            .collect()
    }
}

impl ExperimentOptionsBuilder {
    /// The strip's dynamics (the tip in mm per volt).
    pub fn strip(mut self, strip: IpmcModel) -> Self {
        self.options.strip = strip;
        self
    }

    /// Plant sample period (s), finite and > 0. Default 1 ms.
    pub fn plant_ts_s(mut self, plant_ts_s: f64) -> Self {
        self.options.plant_ts_s = plant_ts_s;
        self
    }

    /// Camera frame rate, finite and > 0, at most one frame per plant sample. Default 60 fps,
    /// the paper's.
    pub fn fps(mut self, fps: f64) -> Self {
        self.options.fps = fps;
        self
    }

    /// Frames between a frame's capture and its measurement reaching the controller.
    /// Default 1 (the issue's "one frame late": processing plus transfer).
    pub fn delay_frames(mut self, delay_frames: usize) -> Self {
        self.options.delay_frames = delay_frames;
        self
    }

    /// The camera's view. Default [`Scene::default`].
    pub fn scene(mut self, scene: Scene) -> Self {
        self.options.scene = scene;
        self
    }

    /// The drive circuit (the current the tracker reads). Default [`DriveCircuit::default`].
    pub fn circuit(mut self, circuit: DriveCircuit) -> Self {
        self.options.circuit = circuit;
        self
    }

    /// The laser of [`LaserFeedback`] and of the camera-vs-laser comparison. Default
    /// [`LaserSensor::default`].
    pub fn laser(mut self, laser: LaserSensor) -> Self {
        self.options.laser = laser;
        self
    }

    /// The drive limit. Default ±3 V.
    pub fn limit(mut self, limit: Limit) -> Self {
        self.options.limit = limit;
        self
    }

    /// The options, every setting checked.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `plant_ts_s` or `fps` when it is not a finite value
    /// > 0, or `fps` when there is more than one frame per plant sample.
    pub fn build(self) -> Result<ExperimentOptions> {
        let o = self.options;
        for (name, v) in [("plant_ts_s", o.plant_ts_s), ("fps", o.fps)] {
            InvalidParameter::check(name, v, "a finite value > 0", |v| v > 0.0)?;
        }
        if o.fps * o.plant_ts_s > 1.0 {
            return Err(
                InvalidParameter::new("fps", o.fps, "at most one frame per plant sample").into(),
            );
        }
        Ok(o)
    }
}

/// The camera as a sensor: renderer + tracker, with the reference position of the tip and the
/// drive current the tracker chooses its regions from.
pub struct CameraSensor {
    renderer: Renderer,
    tracker: Tracker,
    frame: GrayImage,
    reference_px: Option<[f64; 2]>,
    frame_index: usize,
    mm_per_px: f64,
    fps: f64,
    delay_frames: usize,
    current: DriveCurrent,
    current_ma: f64,
    counts: FrameCounts,
}

/// What the tracker made of the frames since the last [`CameraSensor::rest`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FrameCounts {
    /// Frames filmed.
    pub frames: usize,
    /// Frames marked `lost` (the loop repeated the last reading).
    pub lost: usize,
    /// Frames marked `predicted`.
    pub predicted: usize,
}

impl CameraSensor {
    /// Learns the route from 2 s of a 0.5 Hz, 1.5 V sinusoid on a fresh strip, and returns a
    /// camera ready to track.
    ///
    /// # Errors
    /// Plant and vision errors (route learning).
    pub fn learn(options: &ExperimentOptions) -> Result<Self> {
        let spec = SequenceOptions::with_scene(options.scene.clone())
            .to_builder()
            .fps(options.fps)
            .duration_s(2.0)
            .drive(Signal::sine(0.5, 1.5, 0.0)?)
            .model(options.strip)
            .plant_ts_s(options.plant_ts_s)
            .circuit(options.circuit)
            .build()?;
        let mut renderer = Renderer::new(options.scene.clone())?;
        let mut learner = RouteLearner::new(RouteOptions::default())?;
        let mut frames = Vec::new();
        for s in simulate_sequence(&spec)? {
            let (frame, _) = renderer.render(s.frame, s.tip_lateral_mm)?;
            learner.push(&frame)?;
            frames.push(frame);
        }
        let route = learner.finish(&mut frames)?;
        let frame = GrayImage::new(1, 1);
        let tracker = Tracker::new(route, TrackerOptions::default())?;
        Ok(Self {
            renderer,
            tracker,
            frame,
            reference_px: None,
            frame_index: 0,
            mm_per_px: options.scene.mm_per_px(),
            fps: options.fps,
            delay_frames: options.delay_frames,
            current: DriveCurrent::new(options.circuit, options.plant_ts_s)?,
            current_ma: 0.0,
            counts: FrameCounts::default(),
        })
    }

    /// Films the strip with its tip at `tip_lateral_mm` at `t_s`, the drive current being
    /// `current_ma`, and measures the tip's lateral displacement (mm) from the first frame it
    /// measured, or `None` when the tracker did not see it (the status says how).
    ///
    /// # Errors
    /// A tip beyond the strip's reach (the renderer cannot draw it).
    pub fn film(
        &mut self,
        t_s: f64,
        tip_lateral_mm: f64,
        current_ma: f64,
    ) -> Result<(Option<f64>, Status)> {
        self.renderer
            .render_into(self.frame_index, tip_lateral_mm, &mut self.frame)?;
        self.frame_index += 1;
        let m = self.tracker.track(&self.frame, t_s, Some(current_ma));
        self.counts.frames += 1;
        match m.status {
            Status::Lost => {
                self.counts.lost += 1;
                return Ok((None, m.status));
            }
            Status::Predicted => self.counts.predicted += 1,
            Status::Ok => {}
        }
        let p = [m.x_px, m.y_px];
        let p0 = *self.reference_px.get_or_insert(p);
        let lat = self.tracker.route().lateral();
        let d_mm = ((p[0] - p0[0]) * lat[0] + (p[1] - p0[1]) * lat[1]) * self.mm_per_px;
        Ok((Some(d_mm), m.status))
    }

    /// The strip is at rest and undriven: the drive-current model and the frame counts start
    /// afresh (the tracker and its zero are kept). Call it before each closed-loop run.
    pub fn rest(&mut self) {
        self.current.reset();
        self.current_ma = 0.0;
        self.counts = FrameCounts::default();
    }

    /// Starts a new run as [`CameraSensor::rest`] does, with a fresh tracker on the learnt
    /// route, and the next measured frame the new zero.
    pub fn rezero(&mut self) {
        self.rest();
        self.tracker = self.tracker.restarted();
        self.reference_px = None;
    }

    /// The frame counts since the last [`CameraSensor::rest`].
    pub fn counts(&self) -> FrameCounts {
        self.counts
    }
}

impl Sensor for CameraSensor {
    fn rate_hz(&self) -> Option<f64> {
        Some(self.fps)
    }

    fn latency(&self) -> usize {
        self.delay_frames
    }

    fn measure(&mut self, t_s: f64, y: f64) -> std::result::Result<Option<f64>, SensorError> {
        let (mm, _) = self.film(t_s, y, self.current_ma)?;
        Ok(mm)
    }

    fn drive(&mut self, u_v: f64) {
        self.current_ma = self.current.step(u_v);
    }
}

/// The laser spot as the loop's sensor, every plant sample without delay (the paper's Fig. 17):
/// it reads the strip at the laser's axial distance, so the loop holds the spot, not the tip.
#[derive(Debug, Clone, Copy)]
pub struct LaserFeedback {
    laser: LaserSensor,
    geometry: StripGeometry,
}

impl LaserFeedback {
    /// The laser and strip of `options`.
    pub fn new(options: &ExperimentOptions) -> Self {
        Self {
            laser: options.laser,
            geometry: options.geometry(),
        }
    }

    /// What the laser reads (mm) with the tip at `tip_mm`; `None` where the spot left its
    /// range.
    pub fn reading_mm(&self, tip_mm: f64) -> Option<f64> {
        self.laser.read_mm(&self.geometry, tip_mm).ok()
    }
}

impl Sensor for LaserFeedback {
    fn measure(&mut self, _t_s: f64, y: f64) -> std::result::Result<Option<f64>, SensorError> {
        // A spot beyond the laser's range is a missed reading, not a failure.
        Ok(self.reading_mm(y))
    }
}

/// One camera frame of [`film_open_loop`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilmedFrame {
    /// Capture time (s).
    pub t_s: f64,
    /// The drive (V).
    pub voltage_v: f64,
    /// The true tip's lateral displacement (mm).
    pub tip_mm: f64,
    /// The camera's measurement of it (mm), `None` when the tracker lost it.
    pub camera_mm: Option<f64>,
    /// The laser's reading (mm; NaN where the spot left its range).
    pub laser_mm: f64,
}

/// An open-loop run filmed by the camera and read by the laser at once (the paper's Fig. 15
/// and its identification from camera data, Fig. 4), one row per camera frame.
///
/// # Errors
/// Plant and vision errors.
pub fn film_open_loop(
    options: &ExperimentOptions,
    camera: &mut CameraSensor,
    drive: &Signal,
    duration_s: f64,
) -> Result<Vec<FilmedFrame>> {
    let spec = SequenceOptions::with_scene(
        options
            .scene
            .clone()
            .to_builder()
            .dropped_frames(Vec::new())
            .jump(None)
            .build()?,
    )
    .to_builder()
    .fps(options.fps)
    .duration_s(duration_s)
    .drive(drive.clone())
    .model(options.strip)
    .plant_ts_s(options.plant_ts_s)
    .circuit(options.circuit)
    .build()?;
    let laser = LaserFeedback::new(options);
    camera.rezero();
    let mut rows = Vec::new();
    for s in simulate_sequence(&spec)? {
        let (m, _) = camera.film(s.t_s, s.tip_lateral_mm, s.current_ma)?;
        let laser_mm = laser.reading_mm(s.tip_lateral_mm).unwrap_or(f64::NAN);
        rows.push(FilmedFrame {
            t_s: s.t_s,
            voltage_v: s.voltage_v,
            tip_mm: s.tip_lateral_mm,
            camera_mm: m,
            laser_mm,
        });
    }
    Ok(rows)
}
