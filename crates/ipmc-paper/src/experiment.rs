//! The virtual experiment: the paper's section 4.2 with the real tracker in the loop.
//!
//! The plant runs at 1 kHz; every camera frame (60 fps) the renderer ([`ipmc_vision::synth`])
//! draws the strip as it is, the tracker ([`ipmc_vision::tracker`]) measures its tip, and the
//! measurement reaches the controller [`ExperimentConfig::delay_frames`] frames later (the
//! paper's camera loop); the controller runs once per frame and its command, limited to ±3 V,
//! is held until the next. With [`Feedback::Laser`] the controller instead reads a laser spot
//! 20 mm from the clamp every plant sample, as in the paper's Fig. 17.
//!
//! [`CameraSensor::learn`] first learns the route from a short open-loop sinusoid, as the paper
//! does before its experiments.
//!
//! ```no_run
//! use ipmc_control::pid::Pid;
//! use ipmc_paper::experiment::{CameraSensor, ExperimentConfig, Feedback, run};
//! use ipmc_plant::IpmcModel;
//!
//! let strip = IpmcModel::builder().tau_r_s(4.64).build()?;
//! let config = ExperimentConfig::new(strip);
//! let mut camera = CameraSensor::learn(&config)?;
//! let mut pid = Pid::paper(0.3, 10.0, 0.0, 1.0 / config.fps)?;
//! let r = vec![5.0; 20 * 60]; // one value per frame: 5 mm for 20 s
//! let out = run(&config, &mut pid, &r, Feedback::Camera(&mut camera))?;
//! println!("lost {} of {} frames", out.lost_frames, out.frames);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use ipmc_control::Controller;
use ipmc_control::closed_loop::Trace;
use ipmc_plant::geometry::StripGeometry;
use ipmc_plant::sensors::{DriveCircuit, DriveCurrent, LaserSensor};
use ipmc_plant::signals::Signal;
use ipmc_plant::{DiscreteSystem, IpmcModel, Saturation, TransferFunction};
use ipmc_vision::route::{RouteConfig, RouteLearner};
use ipmc_vision::source::GrayImage;
use ipmc_vision::synth::{Renderer, Scene, SequenceSpec, simulate_sequence};
use ipmc_vision::tracker::{Status, Tracker, TrackerConfig};

/// Errors of the virtual experiment: from the layers it wires together.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// From the plant layer.
    #[error(transparent)]
    Plant(#[from] ipmc_plant::Error),
    /// From the control layer.
    #[error(transparent)]
    Control(#[from] ipmc_control::Error),
    /// From the vision layer.
    #[error(transparent)]
    Vision(#[from] ipmc_vision::Error),
    /// A setting of the experiment out of range.
    #[error("{name} = {value} is invalid: expected {expected}")]
    InvalidParameter {
        /// The setting.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What is allowed.
        expected: &'static str,
    },
}

/// `Result` of this module.
pub type Result<T> = std::result::Result<T, Error>;

/// The rig: strip, timing, scene and drive.
#[derive(Debug, Clone)]
pub struct ExperimentConfig {
    /// The strip's dynamics (output in metres per volt, ×1000 for mm).
    pub strip: IpmcModel,
    /// Plant sample period (s). Default 1 ms.
    pub plant_ts_s: f64,
    /// Camera frame rate. Default 60 fps, the paper's.
    pub fps: f64,
    /// Frames between a frame's capture and its measurement reaching the controller.
    /// Default 1 (the issue's "one frame late": processing plus transfer).
    pub delay_frames: usize,
    /// The camera's view.
    pub scene: Scene,
    /// The drive circuit (the current the tracker reads).
    pub circuit: DriveCircuit,
    /// The laser of [`Feedback::Laser`] and of the camera-vs-laser comparison.
    pub laser: LaserSensor,
    /// The drive limit. Default ±3 V.
    pub limit: Saturation,
}

impl ExperimentConfig {
    /// The defaults around `strip`.
    pub fn new(strip: IpmcModel) -> Self {
        Self {
            strip,
            plant_ts_s: 1e-3,
            fps: 60.0,
            delay_frames: 1,
            scene: Scene::default(),
            circuit: DriveCircuit::default(),
            laser: LaserSensor::default(),
            limit: Saturation::default(),
        }
    }

    fn geometry(&self) -> StripGeometry {
        self.scene.geometry
    }

    fn check(&self) -> Result<()> {
        for (name, v) in [("plant_ts_s", self.plant_ts_s), ("fps", self.fps)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::InvalidParameter {
                    name,
                    value: v,
                    expected: "a finite value > 0",
                });
            }
        }
        if self.fps * self.plant_ts_s > 1.0 {
            return Err(Error::InvalidParameter {
                name: "fps",
                value: self.fps,
                expected: "at most one frame per plant sample",
            });
        }
        Ok(())
    }
}

/// The camera as a sensor: renderer + tracker, with the reference position of the tip.
pub struct CameraSensor {
    renderer: Renderer,
    tracker: Tracker,
    frame: GrayImage,
    reference_px: Option<[f64; 2]>,
    frame_index: usize,
    mm_per_px: f64,
}

impl CameraSensor {
    /// Learns the route from 2 s of a 0.5 Hz, 1.5 V sinusoid on a fresh strip, and returns a
    /// camera ready to track.
    ///
    /// # Errors
    /// Plant and vision errors (route learning).
    pub fn learn(config: &ExperimentConfig) -> Result<Self> {
        config.check()?;
        let spec = SequenceSpec {
            fps: config.fps,
            duration_s: 2.0,
            drive: Signal::sine(0.5, 1.5, 0.0)?,
            model: config.strip,
            plant_ts_s: config.plant_ts_s,
            circuit: config.circuit,
            ..SequenceSpec::with_scene(config.scene.clone())
        };
        let mut renderer = Renderer::new(config.scene.clone())?;
        let mut learner = RouteLearner::new(RouteConfig::default())?;
        let mut frames = Vec::new();
        for s in simulate_sequence(&spec)? {
            let (frame, _) = renderer.render(s.frame, s.tip_lateral_mm)?;
            learner.push(&frame)?;
            frames.push(frame);
        }
        let route = learner.finish(&mut frames)?;
        let frame = GrayImage::new(1, 1);
        let tracker = Tracker::new(route, TrackerConfig::default())?;
        Ok(Self {
            renderer,
            tracker,
            frame,
            reference_px: None,
            frame_index: 0,
            mm_per_px: config.scene.mm_per_px,
        })
    }

    /// Films the strip with its tip at `tip_lateral_mm` at `t_s` and measures the tip's lateral
    /// displacement (mm) from the first frame it measured, or `None` when the tracker did not
    /// see it (the status says how).
    ///
    /// # Errors
    /// A tip beyond the strip's reach (the renderer cannot draw it).
    pub fn measure(
        &mut self,
        t_s: f64,
        tip_lateral_mm: f64,
        current_ma: f64,
    ) -> Result<(Option<f64>, Status)> {
        self.renderer
            .render_into(self.frame_index, tip_lateral_mm, &mut self.frame)?;
        self.frame_index += 1;
        let m = self.tracker.track(&self.frame, t_s, Some(current_ma));
        if m.status == Status::Lost {
            return Ok((None, m.status));
        }
        let p = [m.x_px, m.y_px];
        let p0 = *self.reference_px.get_or_insert(p);
        let lat = self.tracker.route().lateral();
        let d_mm = ((p[0] - p0[0]) * lat[0] + (p[1] - p0[1]) * lat[1]) * self.mm_per_px;
        Ok((Some(d_mm), m.status))
    }

    /// Starts a new run: a fresh tracker on the learnt route, and the next measured frame is
    /// the new zero.
    ///
    /// # Errors
    /// None in practice (the tracker's settings were valid when it was made).
    pub fn rezero(&mut self) -> Result<()> {
        self.tracker = Tracker::new(self.tracker.route().clone(), *self.tracker.config())?;
        self.reference_px = None;
        Ok(())
    }
}

/// What the controller reads.
pub enum Feedback<'a> {
    /// The camera and tracker, at the frame rate, [`ExperimentConfig::delay_frames`] late.
    Camera(&'a mut CameraSensor),
    /// The laser spot at its axial distance, every plant sample (no delay).
    Laser,
    /// The true tip, at the frame rate and delay of the camera (the model the gains were
    /// tuned on, for comparison).
    TrueTipAtFrameRate,
}

/// A virtual experiment's record.
#[derive(Debug, Clone)]
pub struct ExperimentTrace {
    /// Per plant sample: time, reference (mm), true output (m), error of the true tip
    /// `r − α·y`, applied voltage, saturation — the control crate's [`Trace`], so its hold
    /// time and summaries apply.
    pub trace: Trace,
    /// Per plant sample: what the controller last read (mm).
    pub measured_mm: Vec<f64>,
    /// Per plant sample: the laser's reading (mm), for the camera-vs-laser comparison.
    pub laser_mm: Vec<f64>,
    /// Camera frames taken.
    pub frames: usize,
    /// Frames the tracker marked `lost`.
    pub lost_frames: usize,
    /// Frames the tracker marked `predicted`.
    pub predicted_frames: usize,
}

/// Runs `controller` against the strip with `feedback`, from rest, over the reference `r`
/// given **one value per controller update** (per frame for the camera and the true tip at
/// frame rate, per plant sample for the laser), in mm.
///
/// # Errors
/// [`Error::InvalidParameter`] for an empty or non-finite reference or bad settings; plant
/// and vision errors (a tip driven beyond the strip's reach cannot be rendered).
pub fn run(
    config: &ExperimentConfig,
    controller: &mut dyn Controller,
    r: &[f64],
    mut feedback: Feedback<'_>,
) -> Result<ExperimentTrace> {
    config.check()?;
    if r.is_empty() || r.iter().any(|v| !v.is_finite()) {
        return Err(Error::InvalidParameter {
            name: "reference",
            value: r.iter().copied().find(|v| !v.is_finite()).unwrap_or(0.0),
            expected: "a non-empty list of finite values (mm)",
        });
    }
    let ts = config.plant_ts_s;
    let plant: TransferFunction = config.strip.discretize(ts)?;
    let mut sim = plant.simulator();
    let mut current = DriveCurrent::new(config.circuit, ts)?;
    let geometry = config.geometry();
    let per_sample = matches!(feedback, Feedback::Laser);
    let frame_s = 1.0 / config.fps;
    let n = if per_sample {
        r.len()
    } else {
        (r.len() as f64 * frame_s / ts).round() as usize
    };
    let mut trace = Trace {
        ts_s: ts,
        alpha: ipmc_plant::PAPER_ALPHA,
        t_s: Vec::with_capacity(n),
        r: Vec::with_capacity(n),
        y: Vec::with_capacity(n),
        e: Vec::with_capacity(n),
        u: Vec::with_capacity(n),
        saturated: Vec::with_capacity(n),
        parameters: Vec::new(),
        parameter_count: 0,
    };
    let mut measured_mm = Vec::with_capacity(n);
    let mut laser_mm = Vec::with_capacity(n);
    // Measurements in flight: the last `delay_frames + 1` frames' readings.
    let mut in_flight = vec![0.0; config.delay_frames + 1];
    let mut head = 0;
    let (mut frames, mut lost, mut predicted) = (0usize, 0usize, 0usize);
    let mut next_frame_s = 0.0;
    let mut update = 0usize;
    let mut seen = 0.0; // what the controller last read (mm)
    let mut u = 0.0;
    let mut saturated = false;
    let mut i_ma = 0.0;
    for k in 0..n {
        let t = k as f64 * ts;
        let y = sim.output();
        let tip_mm = ipmc_plant::PAPER_ALPHA * y;
        let laser = config.laser.read_mm(&geometry, tip_mm).unwrap_or(f64::NAN);
        let mut r_now = r[update.min(r.len() - 1)];
        let run_controller = if per_sample {
            seen = laser;
            r_now = r[k];
            true
        } else if t + 0.5 * ts >= next_frame_s {
            next_frame_s += frame_s;
            frames += 1;
            let reading = match &mut feedback {
                Feedback::Camera(cam) => {
                    let (m, status) = cam.measure(t, tip_mm, i_ma)?;
                    match status {
                        Status::Lost => lost += 1,
                        Status::Predicted => predicted += 1,
                        Status::Ok => {}
                    }
                    // A lost frame leaves the controller with its last reading.
                    m.unwrap_or(in_flight[(head + config.delay_frames) % in_flight.len()])
                }
                _ => tip_mm,
            };
            in_flight[head] = reading;
            head = (head + 1) % in_flight.len();
            // After the write, `head` holds the reading taken `delay_frames` frames ago.
            seen = in_flight[head];
            r_now = r[update.min(r.len() - 1)];
            update += 1;
            true
        } else {
            false
        };
        if run_controller {
            let command = controller.update(r_now, seen / ipmc_plant::PAPER_ALPHA);
            saturated = config.limit.is_saturated(command);
            u = config.limit.apply(command);
        }
        i_ma = current.step(u);
        sim.step(u);
        trace.t_s.push(t);
        trace.r.push(r_now);
        trace.y.push(y);
        trace.e.push(r_now - tip_mm);
        trace.u.push(u);
        trace.saturated.push(saturated);
        measured_mm.push(seen);
        laser_mm.push(laser);
    }
    Ok(ExperimentTrace {
        trace,
        measured_mm,
        laser_mm,
        frames,
        lost_frames: lost,
        predicted_frames: predicted,
    })
}

/// An open-loop run filmed by the camera and read by the laser at once (the paper's Fig. 15
/// and its identification from camera data, Fig. 4): per camera frame, the time (s), the
/// drive (V), the true tip (mm), the camera's measurement (mm, NaN when lost) and the laser's
/// reading (mm).
///
/// # Errors
/// Plant and vision errors.
pub fn film_open_loop(
    config: &ExperimentConfig,
    camera: &mut CameraSensor,
    drive: &Signal,
    duration_s: f64,
) -> Result<Vec<[f64; 5]>> {
    config.check()?;
    let spec = SequenceSpec {
        fps: config.fps,
        duration_s,
        drive: drive.clone(),
        model: config.strip,
        plant_ts_s: config.plant_ts_s,
        circuit: config.circuit,
        ..SequenceSpec::with_scene(Scene {
            dropped_frames: Vec::new(),
            jump: None,
            ..config.scene.clone()
        })
    };
    let geometry = config.geometry();
    camera.rezero()?;
    let mut rows = Vec::new();
    for s in simulate_sequence(&spec)? {
        let (m, _) = camera.measure(s.t_s, s.tip_lateral_mm, s.current_ma)?;
        let laser = config
            .laser
            .read_mm(&geometry, s.tip_lateral_mm)
            .unwrap_or(f64::NAN);
        rows.push([
            s.t_s,
            s.voltage_v,
            s.tip_lateral_mm,
            m.unwrap_or(f64::NAN),
            laser,
        ]);
    }
    Ok(rows)
}
