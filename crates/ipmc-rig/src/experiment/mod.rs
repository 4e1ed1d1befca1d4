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
//! 2. **rest** at 0 V ([`RunOptions::rest_s`]); the first measured tip after it is the zero;
//! 3. **run** for [`RunOptions::duration_s`], closed or open loop ([`Task`]);
//! 4. **stop**: 0 V, confirmed by the drive's telemetry, on the first of: the end, a detected
//!    fault ([`crate::faults`]), a drive fault, a link failure, a stalled camera, a tip lost
//!    for longer than [`RunOptions::lost_s`], or the operator's stop flag.

mod camera;
mod laser;
mod law;
mod log;
mod options;
mod prepare;
mod state;
mod summary;

use crate::camera::LiveCamera;
use crate::drive::{Drive, SafeDrive};
use crate::faults::FaultMonitor;
use crate::{Error, Result};
use camera::camera_run;
use ipmc_control::Controller;
use ipmc_plant::signals::Signal;
use laser::laser_run;
use state::Run;
use std::time::{Duration, Instant};

pub use log::{Progress, Recorder, Row};
pub use options::{RunOptions, RunOptionsBuilder};
pub use summary::{Percentiles, StopReason, Summary};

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

/// Runs the experiment: learning (camera feedback), rest, the run and a safe stop. Every way
/// out after the drive is armed goes through the stop (0 V, confirmed).
///
/// # Errors
/// The errors that prevent a run from starting (a camera or telemetry rate out of range, no
/// frames, a failed route learning). Faults *during* the run are not errors: they end it with
/// [`StopReason::Fault`].
pub fn run<D: Drive>(
    drive: &mut SafeDrive<D>,
    camera: Option<&mut LiveCamera>,
    mut task: Task<'_>,
    config: &RunOptions,
    recorder: &mut dyn Recorder,
) -> Result<Summary> {
    let info = drive.inner().info();
    let telemetry_ts_s = 1.0 / f64::from(info.telemetry_hz);
    let fps = camera.as_ref().and_then(|c| c.fps()).unwrap_or(60.0);
    let rate_hz = match config.feedback() {
        Feedback::Camera => fps,
        Feedback::Laser => f64::from(info.telemetry_hz),
    };
    let monitor = FaultMonitor::new(
        config.faults(),
        config.circuit(),
        config.strip(),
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
    let result = match (config.feedback(), camera) {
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
