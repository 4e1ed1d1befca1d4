//! The run's settings.

use super::Feedback;
use crate::Result;
use crate::faults::FaultOptions;
use crate::options::options;
use ipmc_control::metrics::Band;
use ipmc_plant::sensors::DriveCircuit;
use ipmc_plant::{InvalidParameter, IpmcModel};
use ipmc_vision::route::RouteOptions;
use ipmc_vision::tracker::TrackerOptions;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
options! {
    /// The run's settings: [`RunOptions::builder`], the setters, [`RunOptionsBuilder::build`].
    #[derive(Debug, Clone)]
    pub struct RunOptions;
    /// [`RunOptions`] being set up; [`RunOptionsBuilder::build`] checks them.
    pub struct RunOptionsBuilder;
    {
        /// How long the run lasts after learning and rest (s). In (0, 14 400].
        copy duration_s: f64,
        /// What closes the loop.
        copy feedback: Feedback,
        /// The camera's scale (mm per pixel).
        copy mm_per_px: f64,
        /// The learning sinusoid's duration (s); 0 skips learning (laser feedback needs none).
        /// Default 2 with camera feedback, 0 with the laser. In [0, 60].
        copy learn_s: f64,
        /// Rest at 0 V before the run (s). Default 1. In [0, 60].
        copy rest_s: f64,
        /// No frame for this long stops the run (s); `None`: four frame periods, at least
        /// 50 ms. In (0, 10].
        copy stall_s: Option<f64>,
        /// The tip lost for this long stops the run (s). Default 0.25.
        copy lost_s: f64,
        /// No telemetry for this long is a link failure (s). Default 0.08: below the drive's
        /// 100 ms watchdog, above a loaded machine's scheduling hiccups. In (0, 10].
        copy link_timeout_s: f64,
        /// Laser feedback: how long before each 1 ms release the executor stops sleeping and
        /// spins (s). Default 0.0005 (measured: wake p99 20 µs, 0.6 % of wakes > 100 µs late,
        /// on this 2-core VM; 200 µs gave p99 0.36 ms, a sleep's own lateness here);
        /// 0.001 spins all the time (one core busy, the least jitter). In [0, 0.01].
        copy spin_s: f64,
        /// The fault detectors' thresholds.
        copy faults: FaultOptions,
        /// The drive circuit the current is compared with.
        copy circuit: DriveCircuit,
        /// The strip model the stuck-strip detector compares with.
        ref strip: IpmcModel,
        /// The band the hold is measured in.
        copy band: Band,
        /// Set to stop the run (Ctrl-C, SIGTERM).
        ref stop: Option<Arc<AtomicBool>>,
        /// The tracker's settings.
        copy tracker: TrackerOptions,
        /// Route learning's settings.
        copy route: RouteOptions,
    }
}

impl RunOptions {
    /// The defaults for a run of `duration_s` with `feedback`.
    pub fn builder(duration_s: f64, feedback: Feedback) -> RunOptionsBuilder {
        RunOptionsBuilder(Self {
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
            faults: FaultOptions::default(),
            circuit: DriveCircuit::default(),
            strip: IpmcModel::default(),
            band: Band::PAPER,
            stop: None,
            tracker: TrackerOptions::default(),
            route: RouteOptions::default(),
        })
    }
}

impl RunOptionsBuilder {
    /// The settings, each checked against the range its setter names.
    ///
    /// # Errors
    /// [`crate::Error::InvalidParameter`] naming the first setting out of its range.
    pub fn build(self) -> Result<RunOptions> {
        let o = self.0;
        InvalidParameter::check("duration_s", o.duration_s, "a value in (0, 14400]", |d| {
            d > 0.0 && d <= 14_400.0
        })?;
        InvalidParameter::check("mm_per_px", o.mm_per_px, "a finite value > 0", |v| v > 0.0)?;
        InvalidParameter::check("learn_s", o.learn_s, "a value in [0, 60]", |v| {
            (0.0..=60.0).contains(&v)
        })?;
        InvalidParameter::check("rest_s", o.rest_s, "a value in [0, 60]", |v| {
            (0.0..=60.0).contains(&v)
        })?;
        InvalidParameter::check("lost_s", o.lost_s, "a finite value > 0", |v| v > 0.0)?;
        InvalidParameter::check(
            "link_timeout_s",
            o.link_timeout_s,
            "a value in (0, 10]",
            |v| v > 0.0 && v <= 10.0,
        )?;
        InvalidParameter::check("spin_s", o.spin_s, "a value in [0, 0.01]", |v| {
            (0.0..=0.01).contains(&v)
        })?;
        if let Some(s) = o.stall_s {
            InvalidParameter::check("stall_s", s, "a value in (0, 10]", |v| v > 0.0 && v <= 10.0)?;
        }
        Ok(o)
    }
}
