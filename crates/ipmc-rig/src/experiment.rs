//! The experiment on a rig, in real time: the one executor that owns the wall clock.
//!
//! [`ipmc_control::closed_loop::run`] owns *simulated* time: it steps a plant model and asks
//! its [`ipmc_control::closed_loop::Sensor`] for readings. On a rig the plant is the strip and
//! time is the clock, so this executor waits for readings instead — a camera frame
//! ([`Feedback::Camera`]) or a telemetry sample ([`Feedback::Laser`]) — and on each one runs
//! the same [`Controller`] under the same limit, commands the drive through the safety layer,
//! and logs a [`Row`]. The hold is measured on the log by the same
//! [`ipmc_control::metrics::hold_time`] that scores a simulation.
//!
//! A run goes:
//! 1. **learn** (camera feedback): the paper's open-loop sinusoid (0.5 Hz, 1.5 V, 2 s) while
//!    the frames teach the tracker the tip's route;
//! 2. **rest** at 0 V ([`RunConfig::rest_s`]); the first measured tip after it is the zero;
//! 3. **run** for [`RunConfig::duration_s`], closed or open loop ([`Task`]);
//! 4. **stop**: 0 V, confirmed by the drive's telemetry, on the first of: the end, a detected
//!    fault ([`crate::faults`]), a drive fault, a link failure, a stalled camera, a tip lost
//!    for longer than [`RunConfig::lost_s`], or the operator's stop flag.

use crate::camera::LiveCamera;
use crate::drive::{Drive, Reading, SafeDrive};
use crate::faults::{Fault, FaultConfig, FaultKind, FaultMonitor};
use crate::protocol::Faults;
use crate::{Error, Result};
use ipmc_control::Controller;
use ipmc_control::closed_loop::Trace;
use ipmc_control::metrics::{self, Band, HoldTime};
use ipmc_plant::sensors::DriveCircuit;
use ipmc_plant::signals::{Signal, SignalIter};
use ipmc_plant::{InvalidParameter, IpmcModel, PAPER_ALPHA};
use ipmc_vision::route::{RouteLearner, RouteOptions};
use ipmc_vision::source::GrayImage;
use ipmc_vision::tracker::{Status, Tracker, TrackerOptions};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// What closes the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Feedback {
    /// The tracked tip, once per camera frame.
    Camera,
    /// The laser's analog reading, once per telemetry sample (1 kHz).
    Laser,
}

/// What the run does.
pub enum Task<'a> {
    /// Hold the reference (mm) with the controller.
    Closed {
        /// The controller, set up for the feedback's sample period.
        controller: &'a mut dyn Controller,
        /// The reference (mm).
        reference: Signal,
    },
    /// Drive the input (V) open loop and record the response (identification recordings).
    Open {
        /// The input (V).
        input: Signal,
    },
}

/// The run's settings.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// How long the run lasts after learning and rest (s). In (0, 14 400].
    pub duration_s: f64,
    /// What closes the loop.
    pub feedback: Feedback,
    /// The camera's scale (mm per pixel).
    pub mm_per_px: f64,
    /// The learning sinusoid's duration (s); 0 skips learning (laser feedback needs none).
    pub learn_s: f64,
    /// Rest at 0 V before the run (s).
    pub rest_s: f64,
    /// No frame for this long stops the run (s); `None`: four frame periods, at least 50 ms.
    pub stall_s: Option<f64>,
    /// The tip lost for this long stops the run (s). Default 0.25.
    pub lost_s: f64,
    /// No telemetry for this long is a link failure (s). Default 0.08: below the drive's
    /// 100 ms watchdog, above a loaded machine's scheduling hiccups.
    pub link_timeout_s: f64,
    /// Laser feedback: how long before each 1 ms release the executor stops sleeping and
    /// spins (s). Default 0.0005 (measured: wake p99 20 µs, 0.6 % of wakes > 100 µs late, on
    /// this 2-core VM; 200 µs gave p99 0.36 ms, a sleep's own lateness here);
    /// 0.001 spins all the time (one core busy, the least jitter).
    pub spin_s: f64,
    /// The fault detectors' thresholds.
    pub faults: FaultConfig,
    /// The drive circuit the current is compared with.
    pub circuit: DriveCircuit,
    /// The strip model the stuck-strip detector compares with.
    pub strip: IpmcModel,
    /// The band the hold is measured in.
    pub band: Band,
    /// Set to stop the run (Ctrl-C, SIGTERM).
    pub stop: Option<Arc<AtomicBool>>,
    /// The tracker's settings.
    pub tracker: TrackerOptions,
    /// Route learning's settings.
    pub route: RouteOptions,
}

impl RunConfig {
    /// The defaults for a run of `duration_s` with `feedback`.
    pub fn new(duration_s: f64, feedback: Feedback) -> Self {
        Self {
            duration_s,
            feedback,
            mm_per_px: ipmc_vision::synth::Scene::default().mm_per_px(),
            learn_s: if feedback == Feedback::Camera {
                2.0
            } else {
                0.0
            },
            rest_s: 1.0,
            stall_s: None,
            lost_s: 0.25,
            link_timeout_s: 0.08,
            spin_s: 5e-4,
            faults: FaultConfig::default(),
            circuit: DriveCircuit::default(),
            strip: IpmcModel::default(),
            band: Band::PAPER,
            stop: None,
            tracker: TrackerOptions::default(),
            route: RouteOptions::default(),
        }
    }

    fn check(&self) -> Result<()> {
        InvalidParameter::check(
            "duration_s",
            self.duration_s,
            "a value in (0, 14400]",
            |d| d > 0.0 && d <= 14_400.0,
        )?;
        InvalidParameter::check("mm_per_px", self.mm_per_px, "a finite value > 0", |v| {
            v > 0.0
        })?;
        InvalidParameter::check("learn_s", self.learn_s, "a value in [0, 60]", |v| {
            (0.0..=60.0).contains(&v)
        })?;
        InvalidParameter::check("rest_s", self.rest_s, "a value in [0, 60]", |v| {
            (0.0..=60.0).contains(&v)
        })?;
        InvalidParameter::check("lost_s", self.lost_s, "a finite value > 0", |v| v > 0.0)?;
        InvalidParameter::check(
            "link_timeout_s",
            self.link_timeout_s,
            "a value in (0, 10]",
            |v| v > 0.0 && v <= 10.0,
        )?;
        InvalidParameter::check("spin_s", self.spin_s, "a value in [0, 0.01]", |v| {
            (0.0..=0.01).contains(&v)
        })?;
        if let Some(s) = self.stall_s {
            InvalidParameter::check("stall_s", s, "a value in (0, 10]", |v| v > 0.0 && v <= 10.0)?;
        }
        Ok(())
    }
}

/// One line of the log: per frame (camera feedback) or per telemetry sample (laser).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// Time since the run's start (s): the frame's or the sample's arrival.
    pub t_s: f64,
    /// The camera frame's index, `None` with laser feedback.
    pub frame: Option<usize>,
    /// From the reading's arrival to the command written (ms).
    pub capture_to_command_ms: f64,
    /// The measured tip (camera) or laser spot (mm from its zero); the last one when lost.
    pub tip_mm: f64,
    /// The reference (mm); NaN open loop.
    pub r_mm: f64,
    /// `r − tip` (mm); NaN open loop.
    pub e_mm: f64,
    /// The command sent (V, after the host's clamp).
    pub u_cmd_v: f64,
    /// The voltage the drive reported applied in its latest telemetry (V).
    pub u_applied_v: f64,
    /// The latest current (mA).
    pub current_ma: f64,
    /// The tracker's status (`ok`, `predicted`, `lost`; `laser` with laser feedback).
    pub status: &'static str,
    /// The fault that stopped the run, on the last row.
    pub fault: Option<FaultKind>,
}

/// Latency and jitter figures (ms).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Percentiles {
    /// Median.
    pub p50_ms: f64,
    /// 99th percentile.
    pub p99_ms: f64,
    /// Largest.
    pub max_ms: f64,
    /// Samples.
    pub count: u64,
}

/// A fixed histogram, 10 µs bins up to 1 s, so recording allocates nothing.
struct Histogram {
    bins: Vec<u32>,
    max_ms: f64,
    count: u64,
}

impl Histogram {
    const BIN_MS: f64 = 0.01;

    fn new() -> Self {
        Self {
            bins: vec![0; 100_001],
            max_ms: 0.0,
            count: 0,
        }
    }

    fn record(&mut self, ms: f64) {
        let ms = ms.max(0.0);
        let i = ((ms / Self::BIN_MS) as usize).min(self.bins.len() - 1);
        self.bins[i] += 1;
        self.max_ms = self.max_ms.max(ms);
        self.count += 1;
    }

    fn quantile(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let want = (q * self.count as f64).ceil().max(1.0) as u64;
        let mut seen = 0u64;
        for (i, &n) in self.bins.iter().enumerate() {
            seen += u64::from(n);
            if seen >= want {
                return ((i + 1) as f64 * Self::BIN_MS).min(self.max_ms);
            }
        }
        self.max_ms
    }

    fn summary(&self) -> Percentiles {
        Percentiles {
            p50_ms: self.quantile(0.5),
            p99_ms: self.quantile(0.99),
            max_ms: self.max_ms,
            count: self.count,
        }
    }
}

/// Why the run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum StopReason {
    /// It ran for its duration.
    Completed,
    /// A fault stopped it.
    Fault(Fault),
}

/// What a run measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Why it ended.
    pub stop: StopReason,
    /// How long the run lasted (s, from its start to the stop).
    pub run_s: f64,
    /// The hold, as [`ipmc_control::metrics::hold_time`] measures a simulation (closed loop).
    pub hold: Option<HoldTime>,
    /// The band it was measured in (mm half-width at the final reference).
    pub band_mm: f64,
    /// Camera feedback: from a frame's arrival to its command written. Laser feedback: from
    /// the period's release to its command written.
    pub latency: Percentiles,
    /// Camera feedback: |frame interval − frame period| (the camera's jitter). Laser feedback:
    /// how late each period's wake came after its release (cyclictest's latency).
    pub jitter: Percentiles,
    /// Readings whose command was written after the next reading was due.
    pub deadline_misses: u64,
    /// Laser feedback: wakes more than 100 µs after their release time.
    pub late_wakes: u64,
    /// Laser feedback: periods in which no new telemetry had arrived (the last one was used).
    pub stale_readings: u64,
    /// Controller updates (frames or telemetry samples used).
    pub updates: u64,
    /// Camera frames received in the run.
    pub frames: u64,
    /// Frames the tracker lost.
    pub lost_frames: u64,
    /// Frames skipped (gaps in the source's indices and frames the reader dropped).
    pub dropped_frames: u64,
    /// Telemetry samples received in the run.
    pub telemetry: u64,
    /// Telemetry samples missing (gaps in their sequence numbers).
    pub telemetry_gaps: u64,
    /// The drive's count of bad frames it received.
    pub drive_rx_errors: u8,
    /// From the stop's cause to the drive's telemetry confirming 0 V (ms), `None` if no
    /// confirmation came within 100 ms.
    pub zero_after_ms: Option<f64>,
    /// The largest |voltage| the drive applied (V).
    pub peak_applied_v: f64,
    /// The voltage (V) and current (mA) in the last telemetry before the stop.
    pub final_applied_v: f64,
}

/// Progress for a live display, every ~0.25 s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Phase: `learn`, `rest`, `run`.
    pub phase: &'static str,
    /// Time in the phase (s).
    pub t_s: f64,
    /// The latest row (in the run).
    pub row: Option<Row>,
    /// Frames lost so far.
    pub lost_frames: u64,
    /// The latency's p99 so far (ms).
    pub latency_p99_ms: f64,
}

/// Where rows and progress go.
pub trait Recorder {
    /// One row of the run.
    ///
    /// # Errors
    /// The log cannot be written (the run stops at 0 V).
    fn row(&mut self, row: &Row) -> Result<()>;

    /// A progress report (default: none).
    fn progress(&mut self, _p: &Progress) {}
}

impl Recorder for Vec<Row> {
    fn row(&mut self, row: &Row) -> Result<()> {
        self.push(*row);
        Ok(())
    }
}

/// A heartbeat when nothing was sent for this long (a fifth of the firmware's watchdog).
const KEEP_ALIVE: Duration = Duration::from_millis(20);

/// Waits until `release`: a sleep to `spin` before it, then a spin.
fn wait_until(release: Instant, spin: Duration) {
    let now = Instant::now();
    if release > now + spin {
        std::thread::sleep(release - now - spin);
    }
    while Instant::now() < release {
        std::hint::spin_loop();
    }
}

/// The state shared by the phases.
struct Run<'d, D: Drive> {
    drive: &'d mut SafeDrive<D>,
    config: RunConfig,
    monitor: FaultMonitor,
    last: Option<Reading>,
    last_seq: Option<u16>,
    telemetry: u64,
    telemetry_gaps: u64,
    peak_applied_v: f64,
    t0: Instant,
}

impl<D: Drive> Run<'_, D> {
    /// The operator's stop (Ctrl-C, SIGTERM) as a fault.
    fn stop_requested(&self) -> Option<Fault> {
        let asked = self.config.stop.as_ref();
        asked.is_some_and(|s| s.load(Ordering::Relaxed)).then(|| {
            self.fault(
                FaultKind::Interrupted,
                "stop requested (Ctrl-C or SIGTERM)".into(),
            )
        })
    }

    fn t(&self, at: Instant) -> f64 {
        at.saturating_duration_since(self.t0).as_secs_f64()
    }

    fn fault(&self, kind: FaultKind, detail: String) -> Fault {
        Fault {
            kind,
            t_s: self.t(Instant::now()),
            detail,
        }
    }

    /// Handles one telemetry reading: counters, the current detectors, the drive's flags.
    fn on_reading(&mut self, r: Reading) -> Option<Fault> {
        self.telemetry += 1;
        if let Some(prev) = self.last_seq {
            self.telemetry_gaps += u64::from(r.telemetry.seq.wrapping_sub(prev).saturating_sub(1));
        }
        self.last_seq = Some(r.telemetry.seq);
        self.peak_applied_v = self.peak_applied_v.max(r.applied_v().abs());
        self.last = Some(r);
        let latched = r.telemetry.faults.latched();
        if latched != Faults::default() {
            let cause = if latched.contains(Faults::RESET) {
                format!("; the drive reset, cause {}", self.reset_cause())
            } else {
                String::new()
            };
            return Some(Fault {
                kind: FaultKind::Drive,
                t_s: self.t(r.arrival),
                detail: format!(
                    "the drive latched {} ({:.1} mA, {:.3} V read back at the time){cause}",
                    latched.names(),
                    r.current_ma(),
                    r.measured_v()
                ),
            });
        }
        self.monitor.on_reading(self.t(r.arrival), &r)
    }

    /// Why the drive reset, from a fresh `INFO` (asked for here, waited for up to 200 ms);
    /// `unknown (no INFO after the reset)` if none came.
    fn reset_cause(&mut self) -> String {
        let before = self.drive.inner().infos_received();
        if self.drive.inner().request_info().is_err() {
            return "unknown (the link failed)".into();
        }
        let asked = Instant::now();
        while asked.elapsed() < Duration::from_millis(200) {
            if self.drive.inner().infos_received() > before {
                let info = self.drive.inner().info();
                return format!(
                    "{} (MCUSR 0x{:02X})",
                    info.reset_cause.names(),
                    info.reset_cause.0
                );
            }
            if self
                .drive
                .inner()
                .next_reading(Duration::from_millis(10))
                .is_err()
            {
                break;
            }
        }
        "unknown (no INFO after the reset)".into()
    }

    /// Reads all pending telemetry; a fault, or a link silent for too long.
    fn drain(&mut self) -> Result<Option<Fault>> {
        while let Some(r) = self.drive.inner().next_reading(Duration::ZERO)? {
            if let Some(f) = self.on_reading(r) {
                return Ok(Some(f));
            }
        }
        Ok(self.link_silent())
    }

    fn link_silent(&self) -> Option<Fault> {
        let since = self
            .last
            .map_or(self.t0, |r| r.arrival)
            .elapsed()
            .as_secs_f64();
        (since > self.config.link_timeout_s).then(|| {
            self.fault(
                FaultKind::Link,
                format!("no telemetry for {:.0} ms", since * 1e3),
            )
        })
    }

    /// After an update: the stuck-strip check on the measured tip, the row, and every 250 ms
    /// the progress line.
    fn after_update(
        &mut self,
        row: &Row,
        lost_frames: u64,
        latency: &Histogram,
        last_progress: &mut Instant,
        recorder: &mut dyn Recorder,
    ) -> Option<Fault> {
        if let Some(f) = self.monitor.on_tip(row.t_s, row.tip_mm) {
            return Some(f);
        }
        if let Err(e) = recorder.row(row) {
            return Some(self.fault(FaultKind::Log, e.to_string()));
        }
        if last_progress.elapsed() > Duration::from_millis(250) {
            *last_progress = Instant::now();
            recorder.progress(&Progress {
                phase: "run",
                t_s: row.t_s,
                row: Some(*row),
                lost_frames,
                latency_p99_ms: latency.quantile(0.99),
            });
        }
        None
    }

    fn applied_v(&self) -> f64 {
        self.last.map_or(0.0, |r| r.applied_v())
    }

    fn current_ma(&self) -> f64 {
        self.last.map_or(0.0, |r| r.current_ma())
    }
}

/// The reference or input at a time, from a signal sampled at 1 ms.
struct Sampler {
    iter: SignalIter,
    n: u64,
    value: f64,
}

impl Sampler {
    const TS_S: f64 = 1e-3;

    fn new(signal: &Signal) -> Result<Self> {
        let mut iter = signal.iter(Self::TS_S)?;
        let value = iter.next().unwrap_or(0.0);
        Ok(Self { iter, n: 0, value })
    }

    /// The value at `t_s` (times must not decrease).
    fn at(&mut self, t_s: f64) -> f64 {
        let k = (t_s / Self::TS_S).round().max(0.0) as u64;
        if k > self.n {
            if let Some(v) = self.iter.nth((k - self.n - 1) as usize) {
                self.value = v;
            }
            self.n = k;
        }
        self.value
    }
}

/// The hold's record: one entry per controller update.
struct HoldRecord {
    r: Vec<f64>,
    e: Vec<f64>,
    saturated: Vec<bool>,
}

impl HoldRecord {
    fn with_capacity(n: usize) -> Self {
        Self {
            r: Vec::with_capacity(n),
            e: Vec::with_capacity(n),
            saturated: Vec::with_capacity(n),
        }
    }

    fn hold(self, ts_s: f64, band: Band) -> HoldTime {
        let trace = Trace::of_errors(ts_s, PAPER_ALPHA, self.r, self.e, self.saturated);
        metrics::hold_time(&trace, band, metrics::DEFAULT_DWELL_S)
    }
}

/// What both loops do with a measurement: the controller on the reference (closed loop) or
/// the input (open loop), the command through the safety layer, and the hold's record.
struct Law<'t, 'c> {
    task: &'t mut Task<'c>,
    signal: Sampler,
    hold: HoldRecord,
    limit_v: f64,
}

impl<'t, 'c> Law<'t, 'c> {
    /// The law of `task` (its controller reset), for about `updates` updates.
    fn new(task: &'t mut Task<'c>, updates: usize, limit_v: f64) -> Result<Self> {
        let (signal, capacity) = match task {
            Task::Closed {
                reference,
                controller,
            } => {
                controller.reset();
                (Sampler::new(reference)?, updates)
            }
            Task::Open { input } => (Sampler::new(input)?, 0),
        };
        Ok(Self {
            task,
            signal,
            hold: HoldRecord::with_capacity(capacity),
            limit_v,
        })
    }

    /// One update at `t_s` on the measured `y_mm`: the reference (NaN open loop) and the
    /// voltage sent, or the fault that stops the run.
    fn step<D: Drive>(
        &mut self,
        run: &mut Run<'_, D>,
        t_s: f64,
        y_mm: f64,
    ) -> std::result::Result<(f64, f64), Fault> {
        let (r_mm, u) = match &mut *self.task {
            Task::Closed { controller, .. } => {
                let r = self.signal.at(t_s);
                (r, controller.update(r, y_mm / PAPER_ALPHA))
            }
            Task::Open { .. } => (f64::NAN, self.signal.at(t_s)),
        };
        let sent = run.drive.command(u).map_err(|e| {
            let kind = if matches!(e, Error::Safety { .. }) {
                FaultKind::Drive
            } else {
                FaultKind::Link
            };
            run.fault(kind, e.to_string())
        })?;
        if r_mm.is_finite() {
            self.hold.r.push(r_mm);
            self.hold.e.push(r_mm - y_mm);
            self.hold.saturated.push(u.abs() >= self.limit_v);
        }
        Ok((r_mm, sent))
    }
}

/// Runs the experiment: learning (camera feedback), rest, the run and a safe stop. Every way
/// out after the drive is armed goes through the stop (0 V, confirmed).
///
/// # Errors
/// Bad settings, and the errors that prevent a run from starting (no frames, a failed route
/// learning). Faults *during* the run are not errors: they end it with
/// [`StopReason::Fault`].
pub fn run<D: Drive>(
    drive: &mut SafeDrive<D>,
    camera: Option<&mut LiveCamera>,
    mut task: Task<'_>,
    config: &RunConfig,
    recorder: &mut dyn Recorder,
) -> Result<Summary> {
    config.check()?;
    let info = drive.inner().info();
    let telemetry_ts_s = 1.0 / f64::from(info.telemetry_hz);
    let fps = camera.as_ref().and_then(|c| c.fps()).unwrap_or(60.0);
    let rate_hz = match config.feedback {
        Feedback::Camera => fps,
        Feedback::Laser => f64::from(info.telemetry_hz),
    };
    let monitor = FaultMonitor::new(
        config.faults,
        config.circuit,
        &config.strip,
        telemetry_ts_s,
        rate_hz,
    )?;
    // Armed here, not at connection: time spent opening a camera must not trip the watchdog.
    drive.arm()?;
    let mut run = Run {
        drive,
        config: config.clone(),
        monitor,
        last: None,
        last_seq: None,
        telemetry: 0,
        telemetry_gaps: 0,
        peak_applied_v: 0.0,
        t0: Instant::now(),
    };
    let result = match (config.feedback, camera) {
        (Feedback::Camera, Some(cam)) => camera_run(&mut run, cam, &mut task, fps, recorder),
        (Feedback::Camera, None) => Err(Error::Camera {
            what: "camera feedback needs a camera (--camera)".into(),
        }),
        (Feedback::Laser, cam) => laser_run(&mut run, cam, &mut task, recorder),
    };
    // Whatever happened, the strip goes to 0 V.
    let cause_at = Instant::now();
    let zero = run.drive.stop(Duration::from_millis(100));
    let (mut summary, fault_at) = result?;
    let zero = zero?;
    summary.zero_after_ms = zero.map(|r| {
        r.arrival
            .saturating_duration_since(fault_at.unwrap_or(cause_at))
            .as_secs_f64()
            * 1e3
    });
    summary.final_applied_v = zero.map_or(run.applied_v(), |r| r.applied_v());
    summary.telemetry = run.telemetry;
    summary.telemetry_gaps = run.telemetry_gaps;
    summary.peak_applied_v = run.peak_applied_v;
    summary.drive_rx_errors = run.last.map_or(0, |r| r.telemetry.rx_errors);
    Ok(summary)
}

/// The summary before the stop's figures, and when the stopping fault was detected.
type Partial = (Summary, Option<Instant>);

fn empty_summary(band_mm: f64) -> Summary {
    Summary {
        stop: StopReason::Completed,
        run_s: 0.0,
        hold: None,
        band_mm,
        latency: Percentiles::default(),
        jitter: Percentiles::default(),
        deadline_misses: 0,
        late_wakes: 0,
        stale_readings: 0,
        updates: 0,
        frames: 0,
        lost_frames: 0,
        dropped_frames: 0,
        telemetry: 0,
        telemetry_gaps: 0,
        drive_rx_errors: 0,
        zero_after_ms: None,
        peak_applied_v: 0.0,
        final_applied_v: 0.0,
    }
}

/// Learns the route from the paper's sinusoid; returns the tracker.
fn learn<D: Drive>(
    run: &mut Run<'_, D>,
    cam: &mut LiveCamera,
    recorder: &mut dyn Recorder,
) -> Result<Tracker> {
    let sine = Signal::sine(0.5, 1.5, 0.0)?;
    let mut input = Sampler::new(&sine)?;
    let start = Instant::now();
    let (w, h) = cam.size();
    let n = (run.config.learn_s * cam.fps().unwrap_or(60.0)).ceil() as usize + 2;
    // Bounded: at most 60 s of frames, each checked against vision's memory budget.
    let bytes = n as u64 * u64::from(w) * u64::from(h);
    if bytes > ipmc_vision::source::DEFAULT_MEMORY_BUDGET_BYTES {
        return Err(Error::Camera {
            what: format!(
                "learning would keep {n} frames of {w}×{h} px ({bytes} bytes); shorten learn_s"
            ),
        });
    }
    let mut learner = RouteLearner::new(run.config.route)?;
    let mut frames: Vec<GrayImage> = Vec::with_capacity(n);
    let stall = Duration::from_secs(2);
    while start.elapsed().as_secs_f64() < run.config.learn_s {
        if let Some(f) = run.stop_requested() {
            return Err(Error::Safety {
                what: format!("while learning the route: {}", f.detail),
            });
        }
        if let Some(f) = run.drain()? {
            return Err(Error::Safety {
                what: format!(
                    "while learning the route: {}: {}",
                    f.kind.as_str(),
                    f.detail
                ),
            });
        }
        let Some(frame) = cam.next_frame(stall)? else {
            return Err(Error::Camera {
                what: format!(
                    "no frame for {} s while learning the route",
                    stall.as_secs()
                ),
            });
        };
        let t = start.elapsed().as_secs_f64();
        run.drive.command(input.at(t))?;
        learner.push(&frame.image)?;
        if frames.len() < n {
            frames.push(frame.image.clone());
        }
        cam.recycle(frame);
        recorder.progress(&Progress {
            phase: "learn",
            t_s: t,
            row: None,
            lost_frames: 0,
            latency_p99_ms: 0.0,
        });
    }
    // Learning the route takes longer than the watchdog allows without a command: hold 0 V
    // and keep the drive alive from this thread while another learns.
    run.drive.command(0.0)?;
    let route = std::thread::scope(|s| -> Result<_> {
        let job = s.spawn(move || learner.finish(&mut frames));
        while !job.is_finished() {
            std::thread::sleep(Duration::from_millis(20));
            run.drive.command(0.0)?;
        }
        job.join()
            .map_err(|_| Error::Camera {
                what: "route learning panicked".into(),
            })?
            .map_err(Error::from)
    })?;
    Ok(Tracker::new(route, run.config.tracker)?)
}

/// Waits at 0 V for `rest_s`, tracking (camera) or reading (laser) to settle.
fn rest<D: Drive>(
    run: &mut Run<'_, D>,
    mut cam: Option<&mut LiveCamera>,
    tracker: Option<&mut Tracker>,
    recorder: &mut dyn Recorder,
) -> Result<Option<Fault>> {
    run.drive.command(0.0)?;
    let start = Instant::now();
    let mut tracker = tracker;
    let mut beat = Instant::now();
    while start.elapsed().as_secs_f64() < run.config.rest_s {
        if let Some(f) = run.stop_requested() {
            return Ok(Some(f));
        }
        if let Some(f) = run.drain()? {
            return Ok(Some(f));
        }
        if let Some(cam) = cam.as_deref_mut() {
            if let Some(frame) = cam.next_frame(Duration::from_millis(5))? {
                if let Some(t) = tracker.as_deref_mut() {
                    t.track(
                        &frame.image,
                        start.elapsed().as_secs_f64(),
                        Some(run.current_ma()),
                    );
                }
                cam.recycle(frame);
            }
        } else {
            std::thread::sleep(Duration::from_millis(2));
        }
        if beat.elapsed() > Duration::from_millis(20) {
            run.drive.command(0.0)?;
            beat = Instant::now();
        }
        recorder.progress(&Progress {
            phase: "rest",
            t_s: start.elapsed().as_secs_f64(),
            row: None,
            lost_frames: 0,
            latency_p99_ms: 0.0,
        });
    }
    Ok(None)
}

fn camera_run<D: Drive>(
    run: &mut Run<'_, D>,
    cam: &mut LiveCamera,
    task: &mut Task<'_>,
    fps: f64,
    recorder: &mut dyn Recorder,
) -> Result<Partial> {
    let period_s = 1.0 / fps;
    let stall_s = run.config.stall_s.unwrap_or((4.0 * period_s).max(0.05));
    // Learning first (its failures are errors: nothing has been held yet).
    let mut tracker = if run.config.learn_s > 0.0 {
        learn(run, cam, recorder)?
    } else {
        return Err(Error::Camera {
            what: "camera feedback needs route learning (learn_s > 0)".into(),
        });
    };
    let mut summary = empty_summary(0.0);
    if let Some(f) = rest(run, Some(cam), Some(&mut tracker), recorder)? {
        summary.stop = StopReason::Fault(f);
        return Ok((summary, Some(Instant::now())));
    }
    let capacity = (run.config.duration_s * fps * 1.1) as usize + 64;
    let mut latency = Histogram::new();
    let mut jitter = Histogram::new();
    let lateral = tracker.route().lateral();
    let mut zero_px: Option<[f64; 2]> = None;
    let mut tip_mm = 0.0;
    let mut lost_since: Option<Instant> = None;
    let mut last_frame_at = Instant::now();
    let mut last_arrival: Option<Instant> = None;
    let mut last_index: Option<usize> = None;
    let mut last_progress = Instant::now();
    let mut law = Law::new(task, capacity, run.drive.effective_limit_v())?;
    // Frames the reader dropped while learning and resting are not the run's.
    let dropped_before = cam.dropped();
    run.t0 = Instant::now();
    let stopping: Option<Fault> = loop {
        if let Some(f) = run.stop_requested() {
            break Some(f);
        }
        if run.t(Instant::now()) >= run.config.duration_s {
            break None;
        }
        if let Some(f) = run.drain()? {
            break Some(f);
        }
        let frame = match cam.next_frame(Duration::from_millis(2)) {
            Ok(Some(f)) => f,
            Ok(None) => {
                if let Err(e) = run.drive.keep_alive(KEEP_ALIVE) {
                    break Some(run.fault(FaultKind::Link, e.to_string()));
                }
                let since = last_frame_at.elapsed().as_secs_f64();
                if since > stall_s {
                    break Some(run.fault(
                        FaultKind::CameraStall,
                        format!(
                            "no frame for {:.0} ms (stall limit {:.0} ms)",
                            since * 1e3,
                            stall_s * 1e3
                        ),
                    ));
                }
                continue;
            }
            Err(e) => break Some(run.fault(FaultKind::CameraStall, e.to_string())),
        };
        last_frame_at = frame.arrival;
        summary.frames += 1;
        if let Some(prev) = last_index {
            summary.dropped_frames += frame.index.saturating_sub(prev + 1) as u64;
        }
        last_index = Some(frame.index);
        if let Some(prev) = last_arrival {
            let dt = frame.arrival.saturating_duration_since(prev).as_secs_f64();
            jitter.record((dt - period_s).abs() * 1e3);
        }
        last_arrival = Some(frame.arrival);
        let t = run.t(frame.arrival);
        let m = tracker.track(&frame.image, t, Some(run.current_ma()));
        let status = m.status.as_str();
        match m.status {
            Status::Lost => {
                summary.lost_frames += 1;
                let since = *lost_since.get_or_insert(frame.arrival);
                if frame.arrival.duration_since(since).as_secs_f64() > run.config.lost_s {
                    cam.recycle(frame);
                    break Some(run.fault(
                        FaultKind::TrackingLost,
                        format!(
                            "the tip lost for more than {:.0} ms",
                            run.config.lost_s * 1e3
                        ),
                    ));
                }
            }
            Status::Ok | Status::Predicted => {
                lost_since = None;
                let p = [m.x_px, m.y_px];
                let p0 = *zero_px.get_or_insert(p);
                tip_mm = ((p[0] - p0[0]) * lateral[0] + (p[1] - p0[1]) * lateral[1])
                    * run.config.mm_per_px;
            }
        }
        let (r_mm, sent) = match law.step(run, t, tip_mm) {
            Ok(x) => x,
            Err(f) => {
                cam.recycle(frame);
                break Some(f);
            }
        };
        let lat_ms = frame.arrival.elapsed().as_secs_f64() * 1e3;
        latency.record(lat_ms);
        if lat_ms > period_s * 1e3 {
            summary.deadline_misses += 1;
        }
        summary.updates += 1;
        let e_mm = r_mm - tip_mm;
        let row = Row {
            t_s: t,
            frame: Some(frame.index),
            capture_to_command_ms: lat_ms,
            tip_mm,
            r_mm,
            e_mm,
            u_cmd_v: sent,
            u_applied_v: run.applied_v(),
            current_ma: run.current_ma(),
            status,
            fault: None,
        };
        cam.recycle(frame);
        if let Some(f) = run.after_update(
            &row,
            summary.lost_frames,
            &latency,
            &mut last_progress,
            recorder,
        ) {
            break Some(f);
        }
    };
    let dropped = cam.dropped() - dropped_before;
    finish(
        run, summary, stopping, law.hold, period_s, latency, jitter, dropped, recorder,
    )
}

#[allow(clippy::too_many_arguments)]
fn finish<D: Drive>(
    run: &mut Run<'_, D>,
    mut summary: Summary,
    stopping: Option<Fault>,
    hold: HoldRecord,
    ts_s: f64,
    latency: Histogram,
    jitter: Histogram,
    reader_dropped: u64,
    recorder: &mut dyn Recorder,
) -> Result<Partial> {
    let fault_at = stopping.as_ref().map(|_| Instant::now());
    summary.run_s = run
        .t(Instant::now())
        .min(run.config.duration_s.max(0.0) + 1.0);
    let r_end = hold.r.last().copied();
    if let Some(r) = r_end {
        summary.band_mm = run.config.band.half_width_mm(r);
        summary.hold = Some(hold.hold(ts_s, run.config.band));
    }
    summary.latency = latency.summary();
    summary.jitter = jitter.summary();
    summary.dropped_frames += reader_dropped;
    if let Some(f) = stopping {
        let row = Row {
            t_s: f.t_s,
            frame: None,
            capture_to_command_ms: f64::NAN,
            tip_mm: f64::NAN,
            r_mm: f64::NAN,
            e_mm: f64::NAN,
            u_cmd_v: 0.0,
            u_applied_v: run.applied_v(),
            current_ma: run.current_ma(),
            status: "stop",
            fault: Some(f.kind),
        };
        let _ = recorder.row(&row);
        summary.stop = StopReason::Fault(f);
    }
    Ok((summary, fault_at))
}

fn laser_run<D: Drive>(
    run: &mut Run<'_, D>,
    mut cam: Option<&mut LiveCamera>,
    task: &mut Task<'_>,
    recorder: &mut dyn Recorder,
) -> Result<Partial> {
    let info = run.drive.inner().info();
    let period_s = 1.0 / f64::from(info.telemetry_hz);
    let mut summary = empty_summary(0.0);
    if let Some(f) = rest(run, cam.as_deref_mut(), None, recorder)? {
        summary.stop = StopReason::Fault(f);
        return Ok((summary, Some(Instant::now())));
    }
    let capacity = (run.config.duration_s / period_s * 1.1) as usize + 64;
    let mut latency = Histogram::new();
    let mut jitter = Histogram::new();
    // The laser's scale is the drive's own calibration (CALIBRATION), not a constant here.
    let cal = run.drive.inner().calibration().values;
    let full_scale = run.drive.inner().info().laser_full_scale;
    let laser_mm = move |counts: u16| cal.laser_mm(counts, full_scale);
    let zero_mm = run.last.map_or(0.0, |r| laser_mm(r.telemetry.laser_adc));
    let mut law = Law::new(task, capacity, run.drive.effective_limit_v())?;
    let mut last_progress = Instant::now();
    let period = Duration::from_secs_f64(period_s);
    // The host's own 1 kHz clock (sleep, then spin to the release), reading the latest
    // telemetry at each release: the loop's timing does not depend on how the link delivers.
    run.t0 = Instant::now();
    let mut release = run.t0 + period;
    let stopping: Option<Fault> = loop {
        if let Some(f) = run.stop_requested() {
            break Some(f);
        }
        if run.t(release) >= run.config.duration_s {
            break None;
        }
        // Frames are not used; keep the pipe flowing.
        if let Some(c) = cam.as_deref_mut() {
            while let Ok(Some(f)) = c.next_frame(Duration::ZERO) {
                c.recycle(f);
            }
        }
        wait_until(release, Duration::from_secs_f64(run.config.spin_s));
        let woke = Instant::now();
        let late = woke.saturating_duration_since(release);
        jitter.record(late.as_secs_f64() * 1e3);
        if late > Duration::from_micros(100) {
            summary.late_wakes += 1;
        }
        let seen = run.telemetry;
        let fault = match run.drain() {
            Ok(f) => f,
            Err(e) => Some(run.fault(FaultKind::Link, e.to_string())),
        };
        if let Some(f) = fault {
            break Some(f);
        }
        if run.telemetry == seen {
            summary.stale_readings += 1;
        }
        let Some(reading) = run.last else {
            release += period;
            continue;
        };
        let t = run.t(release);
        let spot_mm = laser_mm(reading.telemetry.laser_adc) - zero_mm;
        let (r_mm, sent) = match law.step(run, t, spot_mm) {
            Ok(x) => x,
            Err(f) => break Some(f),
        };
        let done = Instant::now();
        let lat_ms = done.saturating_duration_since(release).as_secs_f64() * 1e3;
        latency.record(lat_ms);
        if done > release + period {
            summary.deadline_misses += 1;
        }
        summary.updates += 1;
        let row = Row {
            t_s: t,
            frame: None,
            capture_to_command_ms: lat_ms,
            tip_mm: spot_mm,
            r_mm,
            e_mm: r_mm - spot_mm,
            u_cmd_v: sent,
            u_applied_v: reading.applied_v(),
            current_ma: reading.current_ma(),
            status: "laser",
            fault: None,
        };
        if let Some(f) = run.after_update(&row, 0, &latency, &mut last_progress, recorder) {
            break Some(f);
        }
        // The next release; after an overrun, the next one still ahead (missed periods are
        // deadline misses, not a burst of catch-up updates).
        release += period;
        let now = Instant::now();
        while release + period < now {
            release += period;
            summary.deadline_misses += 1;
        }
    };
    let dropped = cam.map_or(0, |c| c.dropped());
    finish(
        run, summary, stopping, law.hold, period_s, latency, jitter, dropped, recorder,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_quantiles() {
        let mut h = Histogram::new();
        for k in 1..=100 {
            h.record(k as f64 * 0.1);
        }
        let s = h.summary();
        assert!((s.p50_ms - 5.0).abs() < 0.011, "{s:?}");
        assert!((s.p99_ms - 9.9).abs() < 0.011, "{s:?}");
        assert!((s.max_ms - 10.0).abs() < 1e-12);
        assert_eq!(s.count, 100);
    }

    #[test]
    #[allow(clippy::float_cmp)] // a step's two levels, exactly
    fn sampler_follows_the_signal() {
        let s = Signal::step(5.0, 0.5).unwrap();
        let mut r = Sampler::new(&s).unwrap();
        assert_eq!(r.at(0.0), 0.0);
        assert_eq!(r.at(0.4), 0.0);
        assert_eq!(r.at(0.6), 5.0);
        assert_eq!(r.at(10.0), 5.0);
    }
}
