//! Fault detection beyond the paper (as its follow-up does): from the drive circuit model
//! ([`ipmc_plant::sensors::DriveCircuit`]) and the strip model, compared with what the drive
//! and the camera report.
//!
//! - **Open circuit**: the model expects a current under the applied voltage and almost none
//!   flows.
//! - **Short**: far more current flows than the model's.
//! - **Stuck strip**: the model's tip moves over a window and the measured tip does not.
//! - **Camera stall** and **tracking lost** are timeouts the executor
//!   ([`crate::experiment`]) keeps; **drive faults** are the drive's own latched flags.
//!
//! Thresholds are ratios to the model's prediction with a floor, so they scale with the strip
//! and the drive rather than with one rig's numbers; each must persist for a confirmation
//! time before it is reported.

use crate::Result;
use crate::drive::Reading;
use crate::options::options;
use ipmc_plant::sensors::{DriveCircuit, DriveCurrent};
use ipmc_plant::{DiscreteSystem, Filter, InvalidParameter, IpmcModel};

/// The kinds of fault that stop a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize),
    serde(rename_all = "snake_case")
)]
pub enum FaultKind {
    /// No current under voltage.
    OpenCircuit,
    /// Current far above the model's.
    Short,
    /// The tip does not move when the model says it should.
    StuckStrip,
    /// No frame for longer than the stall timeout.
    CameraStall,
    /// The tracker lost the tip for longer than allowed.
    TrackingLost,
    /// The drive latched a fault of its own (watchdog, overcurrent).
    Drive,
    /// The serial link failed or the drive stopped sending telemetry.
    Link,
    /// The operator stopped the run (Ctrl-C, SIGTERM).
    Interrupted,
    /// The log could not be written.
    Log,
}

impl FaultKind {
    /// The name written to logs: `open_circuit`, `short`, `stuck_strip`, `camera_stall`,
    /// `tracking_lost`, `drive`, `link`, `interrupted`, `log`.
    pub fn as_str(self) -> &'static str {
        match self {
            FaultKind::OpenCircuit => "open_circuit",
            FaultKind::Short => "short",
            FaultKind::StuckStrip => "stuck_strip",
            FaultKind::CameraStall => "camera_stall",
            FaultKind::TrackingLost => "tracking_lost",
            FaultKind::Drive => "drive",
            FaultKind::Link => "link",
            FaultKind::Interrupted => "interrupted",
            FaultKind::Log => "log",
        }
    }
}

/// A detected fault.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct Fault {
    /// What (serialized as `fault`, by [`FaultKind::as_str`]'s name).
    #[cfg_attr(feature = "serde", serde(rename = "fault"))]
    pub kind: FaultKind,
    /// When it was detected (s from the run's start).
    pub t_s: f64,
    /// The evidence, in words with numbers.
    pub detail: String,
}

options! {
    /// The detectors' thresholds: [`FaultOptions::default`], then
    /// [`FaultOptions::builder`]'s setters and [`FaultOptionsBuilder::build`].
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct FaultOptions;
    /// [`FaultOptions`] being set up; [`FaultOptionsBuilder::build`] checks them.
    pub struct FaultOptionsBuilder;
    {
        /// Open circuit: only when the model expects at least this current (mA), and at least
        /// three steps of [`FaultOptions::current_resolution_ma`]. Default 1.
        copy open_min_ma: f64,
        /// The current sense's step (mA): a healthy strip drawing less reads 0. Default 0 (a
        /// continuous sense, as the emulator's); the reference firmware's is 0.977 mA (a 10-bit
        /// ADC over ±500 mA, docs/rig-wiring.md).
        copy current_resolution_ma: f64,
        /// Open circuit: measured below this fraction of the model's current. Default 0.25.
        copy open_fraction: f64,
        /// Short: measured above this multiple of the model's current… Default 2.
        copy short_factor: f64,
        /// …plus this margin (mA). Default 20.
        copy short_margin_ma: f64,
        /// How long the current must disagree before a fault is reported (s). Default 0.02.
        copy current_confirm_s: f64,
        /// Stuck strip: the window over which tip motion is compared (s). Default 0.05 (three
        /// frames at 60 fps), so a stuck strip is stopped within 100 ms of the command that
        /// should have moved it.
        copy stuck_window_s: f64,
        /// Stuck strip: only when the model's tip moves at least this much over the window
        /// (mm). Default 0.5.
        copy stuck_min_mm: f64,
        /// Stuck strip: measured motion below this fraction of the model's. Default 0.2.
        copy stuck_fraction: f64,
        /// Whether to look for a stuck strip at all (off for footage that is not of this strip,
        /// e.g. a replayed recording). Default on.
        copy stuck_check: bool,
    }
}

impl Default for FaultOptions {
    fn default() -> Self {
        Self {
            open_min_ma: 1.0,
            current_resolution_ma: 0.0,
            open_fraction: 0.25,
            short_factor: 2.0,
            short_margin_ma: 20.0,
            current_confirm_s: 0.02,
            stuck_window_s: 0.05,
            stuck_min_mm: 0.5,
            stuck_fraction: 0.2,
            stuck_check: true,
        }
    }
}

impl FaultOptions {
    /// The defaults, to change with the setters.
    pub fn builder() -> FaultOptionsBuilder {
        FaultOptionsBuilder(Self::default())
    }
}

impl FaultOptionsBuilder {
    /// The thresholds, each checked.
    ///
    /// # Errors
    /// [`crate::Error::InvalidParameter`] naming a threshold that is negative or not finite,
    /// or a fraction outside [0, 1].
    pub fn build(self) -> Result<FaultOptions> {
        let o = self.0;
        for (name, v) in [
            ("open_min_ma", o.open_min_ma),
            ("current_resolution_ma", o.current_resolution_ma),
            ("short_factor", o.short_factor),
            ("short_margin_ma", o.short_margin_ma),
            ("current_confirm_s", o.current_confirm_s),
            ("stuck_window_s", o.stuck_window_s),
            ("stuck_min_mm", o.stuck_min_mm),
        ] {
            InvalidParameter::check(name, v, "a finite value ≥ 0", |v| v >= 0.0)?;
        }
        for (name, v) in [
            ("open_fraction", o.open_fraction),
            ("stuck_fraction", o.stuck_fraction),
        ] {
            InvalidParameter::check(name, v, "a value in [0, 1]", |v| (0.0..=1.0).contains(&v))?;
        }
        Ok(o)
    }
}

/// The detectors, fed every telemetry reading and every measured tip.
pub struct FaultMonitor {
    config: FaultOptions,
    current: DriveCurrent,
    strip: Filter,
    ts_s: f64,
    open_s: f64,
    short_s: f64,
    model_tip_mm: f64,
    /// (t_s, model tip, measured tip) over the stuck window, oldest first; fixed capacity.
    window: Vec<(f64, f64, f64)>,
    capacity: usize,
}

impl FaultMonitor {
    /// Detectors for a drive whose telemetry comes every `telemetry_ts_s` and a tip measured
    /// `measure_hz` times a second.
    ///
    /// # Errors
    /// A bad period or rate; plant errors (the circuit, the strip's discretisation).
    pub fn new(
        config: FaultOptions,
        circuit: DriveCircuit,
        strip: &IpmcModel,
        telemetry_ts_s: f64,
        measure_hz: f64,
    ) -> Result<Self> {
        InvalidParameter::check("measure_hz", measure_hz, "a value in (0, 10000]", |f| {
            f > 0.0 && f <= 1e4
        })?;
        let capacity = (config.stuck_window_s * measure_hz).ceil() as usize + 3;
        Ok(Self {
            config,
            current: DriveCurrent::new(circuit, telemetry_ts_s)?,
            strip: strip.discretize(telemetry_ts_s)?.simulator(),
            ts_s: telemetry_ts_s,
            open_s: 0.0,
            short_s: 0.0,
            model_tip_mm: 0.0,
            window: Vec::with_capacity(capacity),
            capacity,
        })
    }

    /// The model's current for the last reading (mA).
    pub fn model_current_ma(&self) -> f64 {
        self.current.output()
    }

    /// One telemetry reading at `t_s`: the current detectors.
    pub fn on_reading(&mut self, t_s: f64, r: &Reading) -> Option<Fault> {
        let v = r.applied_v();
        let model = self.current.step(v);
        self.model_tip_mm = self.strip.step(v);
        let measured = r.current_ma();
        let c = &self.config;
        let floor = c.open_min_ma.max(3.0 * c.current_resolution_ma);
        let open = model.abs() >= floor && measured.abs() < c.open_fraction * model.abs();
        let short = measured.abs() > c.short_factor * model.abs() + c.short_margin_ma;
        self.open_s = if open { self.open_s + self.ts_s } else { 0.0 };
        self.short_s = if short { self.short_s + self.ts_s } else { 0.0 };
        if self.open_s >= c.current_confirm_s {
            return Some(Fault {
                kind: FaultKind::OpenCircuit,
                t_s,
                detail: format!(
                    "{measured:.2} mA under {v:.3} V where the drive circuit model expects {model:.2} mA, for {:.0} ms",
                    self.open_s * 1e3
                ),
            });
        }
        if self.short_s >= c.current_confirm_s.min(0.005) {
            return Some(Fault {
                kind: FaultKind::Short,
                t_s,
                detail: format!(
                    "{measured:.1} mA under {v:.3} V where the drive circuit model expects {model:.2} mA"
                ),
            });
        }
        None
    }

    /// A measured tip (mm from its zero) at `t_s`: the stuck-strip detector.
    pub fn on_tip(&mut self, t_s: f64, tip_mm: f64) -> Option<Fault> {
        if !self.config.stuck_check {
            return None;
        }
        if self.window.len() == self.capacity {
            self.window.remove(0);
        }
        self.window.push((t_s, self.model_tip_mm, tip_mm));
        let &(t1, m1, y1) = self.window.last()?;
        // The newest sample at least ~a window back (frame times jitter: a window of exactly
        // three frame periods must not shrink to two because one frame came late).
        let span = 0.9 * self.config.stuck_window_s;
        let &(t0, m0, y0) = self.window.iter().rev().find(|w| t1 - w.0 >= span)?;
        let (dm, dy) = (m1 - m0, y1 - y0);
        if dm.abs() >= self.config.stuck_min_mm && dy.abs() < self.config.stuck_fraction * dm.abs()
        {
            return Some(Fault {
                kind: FaultKind::StuckStrip,
                t_s,
                detail: format!(
                    "the tip moved {dy:+.3} mm in {:.0} ms where the strip model moved {dm:+.3} mm",
                    (t1 - t0) * 1e3
                ),
            });
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::Telemetry;
    use std::time::Instant;

    fn reading(mv: i16, ua: i32) -> Reading {
        Reading {
            telemetry: Telemetry {
                applied_mv: mv,
                current_ua: ua,
                ..Telemetry::default()
            },
            arrival: Instant::now(),
        }
    }

    fn monitor() -> FaultMonitor {
        FaultMonitor::new(
            FaultOptions::default(),
            DriveCircuit::default(),
            &IpmcModel::default(),
            1e-3,
            60.0,
        )
        .unwrap()
    }

    #[test]
    fn healthy_strip_raises_nothing() {
        let mut m = monitor();
        let mut truth = DriveCurrent::new(DriveCircuit::default(), 1e-3).unwrap();
        for k in 0..3000 {
            let v = if k < 1500 { 2.0 } else { -1.0 };
            let i = truth.step(v);
            let f = m.on_reading(
                k as f64 * 1e-3,
                &reading((v * 1e3) as i16, (i * 1e3) as i32),
            );
            assert_eq!(f, None, "at {k}");
        }
    }

    #[test]
    fn a_coarse_current_sense_is_not_an_open_circuit() {
        // The firmware's ADC reads the current in 0.977 mA steps: a healthy strip drawing
        // 0.5–1.5 mA at a low hold voltage reads 0 or 1 step.
        let config = FaultOptions::builder()
            .current_resolution_ma(0.977)
            .build()
            .unwrap();
        let mut m = FaultMonitor::new(
            config,
            DriveCircuit::default(),
            &IpmcModel::default(),
            1e-3,
            60.0,
        )
        .unwrap();
        let mut truth = DriveCurrent::new(DriveCircuit::default(), 1e-3).unwrap();
        let step_ua = 976.6;
        for k in 0..5000 {
            let v = if k < 200 { 2.0 } else { 0.3 };
            let i_ua = (truth.step(v) * 1e3 / step_ua).floor() * step_ua;
            let f = m.on_reading(k as f64 * 1e-3, &reading((v * 1e3) as i16, i_ua as i32));
            assert_eq!(f, None, "at {k}");
        }
    }

    #[test]
    fn open_circuit_is_confirmed_in_20_ms() {
        let mut m = monitor();
        let mut k = 0;
        let fault = loop {
            if let Some(f) = m.on_reading(k as f64 * 1e-3, &reading(2000, 0)) {
                break f;
            }
            k += 1;
            assert!(k < 100);
        };
        assert_eq!(fault.kind, FaultKind::OpenCircuit);
        assert!((19..=21).contains(&k), "{k}");
    }

    #[test]
    fn short_is_reported_within_5_ms() {
        let mut m = monitor();
        let mut k = 0;
        let fault = loop {
            if let Some(f) = m.on_reading(k as f64 * 1e-3, &reading(2000, 2_000_000)) {
                break f;
            }
            k += 1;
            assert!(k < 100);
        };
        assert_eq!(fault.kind, FaultKind::Short);
        assert!(k <= 5, "{k}");
    }

    #[test]
    fn stuck_strip_is_seen_through_jittered_frames() {
        // Frames 16.7 ms apart ± 1 ms: detected within four frames of the command either way.
        for late in [-1e-3, 1e-3] {
            let mut m = monitor();
            let mut next = 0.0;
            let mut frames = 0u32;
            let mut k = 0usize;
            let found = loop {
                let t = k as f64 * 1e-3;
                m.on_reading(t, &reading(2000, 0));
                if t >= next {
                    if m.on_tip(t, 0.0).is_some() {
                        break t;
                    }
                    frames += 1;
                    next += 1.0 / 60.0 + if frames % 2 == 1 { late } else { 0.0 };
                }
                k += 1;
                assert!(k < 1000, "not detected");
            };
            assert!(found <= 0.075, "{late}: {found}");
        }
    }

    #[test]
    fn stuck_strip_is_seen_when_the_model_moves() {
        let mut m = monitor();
        let mut found = None;
        for k in 0..1000 {
            let t = k as f64 * 1e-3;
            m.on_reading(t, &reading(2000, 0));
            if k % 16 == 0
                && let Some(f) = m.on_tip(t, 0.0)
            {
                found = Some((t, f));
                break;
            }
        }
        let (t, f) = found.expect("detected");
        assert_eq!(f.kind, FaultKind::StuckStrip);
        assert!(t <= 0.08, "{t}");
        // A strip that follows the model is not stuck.
        let mut m = monitor();
        for k in 0..1000 {
            let t = k as f64 * 1e-3;
            m.on_reading(t, &reading(2000, 0));
            if k % 16 == 0 {
                let tip = m.model_tip_mm * 0.7;
                assert_eq!(m.on_tip(t, tip), None);
            }
        }
    }
}
