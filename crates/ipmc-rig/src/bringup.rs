//! The automatable steps of a new board's first power-up (`ipmc rig bringup`,
//! docs/rig-bringup.md), each with its reading and pass/fail: what the drive says about
//! itself, its supply, the reset cause, its calibration and zeros, a disarmed output at 0 V,
//! arming, the read-back at 0 V, ±1.5 V and the limit, the current into the dummy resistor,
//! the watchdog and the stage going off.
//!
//! It runs on a dummy resistor, never on a strip: it drives the hard limit.
//!
//! ```no_run
//! use ipmc_rig::bringup::BringupPlan;
//! use ipmc_rig::drive::SerialDrive;
//! use std::time::Duration;
//!
//! let mut drive = SerialDrive::open("/dev/ttyACM0", 500_000, Duration::from_secs(1))?;
//! for step in BringupPlan::builder().dummy_ohm(22.0).build()?.run(&mut drive)?.steps {
//!     println!("{:<16} {} {}", step.name, if step.passed { "pass" } else { "FAIL" }, step.reading);
//! }
//! # Ok::<(), ipmc_rig::Error>(())
//! ```

use crate::calibrate::SHUNT_OHM;
use crate::drive::{Drive, Reading, arm};
use crate::protocol::{CalState, Calibration, Faults, Info, Telemetry};
use crate::{Error, Result};
use std::time::{Duration, Instant};

/// One step and its reading.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct Step {
    /// The step's short name.
    pub name: &'static str,
    /// Whether the reading is what docs/rig-bringup.md expects.
    pub passed: bool,
    /// What was read, with numbers.
    pub reading: String,
}

/// The steps, in order.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct BringupReport {
    /// Every step.
    pub steps: Vec<Step>,
}

impl BringupReport {
    /// Whether every step passed.
    pub fn passed(&self) -> bool {
        self.steps.iter().all(|s| s.passed)
    }

    /// The names of the steps that failed, in order.
    pub fn failed(&self) -> Vec<&'static str> {
        self.steps
            .iter()
            .filter(|s| !s.passed)
            .map(|s| s.name)
            .collect()
    }
}

/// The settings: plain setters, then [`BringupPlanBuilder::build`].
#[derive(Debug, Clone, PartialEq)]
pub struct BringupPlanBuilder {
    dummy_ohm: Option<f64>,
    readback_tolerance_mv: f64,
}

impl Default for BringupPlanBuilder {
    /// No dummy named (the current step is skipped), a calibrated board's read-back within
    /// 20 mV of the command.
    fn default() -> Self {
        Self {
            dummy_ohm: None,
            readback_tolerance_mv: 20.0,
        }
    }
}

impl BringupPlanBuilder {
    /// The dummy resistor on the output (Ω): the current is checked against V/R.
    pub fn dummy_ohm(mut self, ohm: f64) -> Self {
        self.dummy_ohm = Some(ohm);
        self
    }

    /// How far a calibrated board's read-back may be from the command (mV, default 20).
    pub fn readback_tolerance_mv(mut self, mv: f64) -> Self {
        self.readback_tolerance_mv = mv;
        self
    }

    /// Checks the settings.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a dummy outside 1–1000 Ω or a tolerance outside
    /// (0, 200] mV.
    pub fn build(self) -> Result<BringupPlan> {
        if let Some(r) = self.dummy_ohm {
            ipmc_plant::InvalidParameter::check(
                "dummy_ohm",
                r,
                "a resistance in [1, 1000] Ω",
                |r| (1.0..=1000.0).contains(&r),
            )?;
        }
        ipmc_plant::InvalidParameter::check(
            "readback_tolerance_mv",
            self.readback_tolerance_mv,
            "a value in (0, 200] mV",
            |t| t > 0.0 && t <= 200.0,
        )?;
        Ok(BringupPlan(self))
    }
}

/// A checked bring-up, ready to run: made by [`BringupPlan::builder`].
#[derive(Debug, Clone, PartialEq)]
pub struct BringupPlan(BringupPlanBuilder);

impl BringupPlan {
    /// The settings of a bring-up, from the defaults ([`BringupPlanBuilder::default`]).
    pub fn builder() -> BringupPlanBuilder {
        BringupPlanBuilder::default()
    }
}

/// The mean of the readings over `span`, feeding the watchdog meanwhile.
struct Mean {
    n: u32,
    measured_mv: f64,
    current_ma: f64,
    last: Option<Reading>,
}

fn mean_over<D: Drive + ?Sized>(
    drive: &mut D,
    span: Duration,
    after_seq: Option<u16>,
) -> Result<Mean> {
    let start = Instant::now();
    let mut fed = Instant::now();
    let mut m = Mean {
        n: 0,
        measured_mv: 0.0,
        current_ma: 0.0,
        last: None,
    };
    let mut acked = after_seq.is_none();
    let mut skip = 0;
    while start.elapsed() < span + Duration::from_millis(500) {
        if fed.elapsed() >= Duration::from_millis(20) {
            drive.heartbeat()?;
            fed = Instant::now();
        }
        let Some(r) = drive.next_reading(Duration::from_millis(5))? else {
            continue;
        };
        m.last = Some(r);
        if !acked {
            // The read-back lags the word by a tick: the samples start two ticks on.
            acked = after_seq.is_some_and(|s| r.telemetry.ack == s);
            skip = 2;
            continue;
        }
        if skip > 0 {
            skip -= 1;
            continue;
        }
        m.n += 1;
        m.measured_mv += f64::from(r.telemetry.measured_mv);
        m.current_ma += r.current_ma();
        if start.elapsed() >= span && m.n >= 10 {
            break;
        }
    }
    if m.n == 0 {
        return Err(Error::Link {
            what: "no telemetry during a bring-up step".into(),
        });
    }
    m.measured_mv /= f64::from(m.n);
    m.current_ma /= f64::from(m.n);
    Ok(m)
}

impl BringupPlan {
    /// Runs the steps on `drive` (connected, with a dummy resistor on its output). The drive
    /// ends disarmed (its watchdog tripped).
    ///
    /// # Errors
    /// Link and protocol errors; a step that fails is not an error but a failed [`Step`].
    pub fn run<D: Drive + ?Sized>(&self, drive: &mut D) -> Result<BringupReport> {
        let opts = &self.0;
        let mut steps = Steps(Vec::new());
        let info = drive.info();
        let cal = drive.calibration();
        let calibrated = steps.about_the_drive(&info, &cal);
        steps.disarmed(drive, &cal)?;
        match arm(drive, !calibrated) {
            Ok(()) => steps.push("arms", true, "STAGE_ON after CLEAR_FAULTS".into()),
            Err(e) => {
                steps.push("arms", false, e.to_string());
                return Ok(BringupReport { steps: steps.0 });
            }
        }
        let tol = if calibrated {
            opts.readback_tolerance_mv
        } else {
            // The design's values: the stage's tolerances (±1 %) and the drive's own bound.
            100.0
        };
        steps.levels(drive, f64::from(info.hard_limit_mv), tol, opts.dummy_ohm)?;
        steps.watchdog(drive, &info)?;
        Ok(BringupReport { steps: steps.0 })
    }
}

/// The steps so far.
struct Steps(Vec<Step>);

impl Steps {
    fn push(&mut self, name: &'static str, passed: bool, reading: String) {
        self.0.push(Step {
            name,
            passed,
            reading,
        });
    }

    /// `firmware`, `supply`, `reset_cause`, `calibration`: what the drive says about itself.
    /// Returns whether it is calibrated.
    fn about_the_drive(&mut self, info: &Info, cal: &Calibration) -> bool {
        self.push(
            "firmware",
            info.fw_major >= 2 && info.hard_limit_mv <= info.rating_mv && info.rating_mv > 0,
            format!(
                "firmware {}.{}, board {}, rating {} mV, hard limit {} mV, overcurrent {} mA",
                info.fw_major,
                info.fw_minor,
                info.board_id,
                info.rating_mv,
                info.hard_limit_mv,
                info.overcurrent_ma
            ),
        );
        self.push(
            "supply",
            (4750..=5250).contains(&info.avcc_mv),
            format!(
                "AVCC {} mV through the bandgap (expected 4750–5250; USB 5 V)",
                info.avcc_mv
            ),
        );
        self.push(
            "reset_cause",
            info.reset_cause.0 != 0,
            format!("the last reset: {}", info.reset_cause.names()),
        );
        let calibrated = cal.state == CalState::Calibrated;
        self.push(
            "calibration",
            calibrated,
            if calibrated {
                format!(
                    "calibrated: full scale {} mV, offset {} mV, {} nA per count",
                    cal.values.dac_fs_mv, cal.values.dac_offset_mv, cal.values.current_na_per_count
                )
            } else {
                format!(
                    "{}: run `ipmc rig calibrate --dummy-ohm R`; the steps below use the design's values",
                    cal.state.name()
                )
            },
        );
        calibrated
    }

    /// `zeros`, `disarmed_output`: 0 V on the output and no current, for 200 ms.
    fn disarmed<D: Drive + ?Sized>(&mut self, drive: &mut D, cal: &Calibration) -> Result<()> {
        let idle = mean_over(drive, Duration::from_millis(200), None)?;
        let zero_off = i32::from(cal.current_zero_counts) - 2048;
        let last = idle.last.expect("mean_over read at least one sample");
        self.push(
            "zeros",
            zero_off.abs() <= 100,
            format!(
                "current zero {} counts ({zero_off:+} from mid-scale: {:+.1} mA), read-back zero {} counts",
                cal.current_zero_counts,
                f64::from(zero_off) * f64::from(cal.values.current_na_per_count) * 1e-6,
                cal.readback_zero_counts
            ),
        );
        self.push(
            "disarmed_output",
            idle.measured_mv.abs() < 50.0
                && idle.current_ma.abs() < 5.0
                && !last.telemetry.faults.contains(Faults::STAGE_ON),
            format!(
                "before arming: {:.1} mV read back, {:.2} mA, flags {}",
                idle.measured_mv,
                idle.current_ma,
                last.telemetry.faults.names()
            ),
        );
        Ok(())
    }

    /// `current` (at +1.5 V, into the dummy `dummy_ohm`) and `readback`: 0 V, ±1.5 V and
    /// ±the hard limit `lim` (mV), each read back within `tol` (mV).
    fn levels<D: Drive + ?Sized>(
        &mut self,
        drive: &mut D,
        lim: f64,
        tol: f64,
        dummy_ohm: Option<f64>,
    ) -> Result<()> {
        let mut worst: f64 = 0.0;
        let mut readings = Vec::new();
        let mut ok = true;
        for (k, mv) in [0.0, 1500.0, -1500.0, lim, -lim].into_iter().enumerate() {
            let seq = drive.command(mv * 1e-3)?;
            let m = mean_over(drive, Duration::from_millis(100), Some(seq))?;
            let t = m.last.expect("read").telemetry;
            let err = m.measured_mv - mv;
            worst = worst.max(err.abs());
            ok &= err.abs() <= tol + 2.0 && t.faults.latched() == Faults::default();
            readings.push(format!("{mv:.0} → {:.1}", m.measured_mv));
            if k == 1 {
                // +1.5 V: the current into the dummy.
                self.current(&m, dummy_ohm);
            }
        }
        self.push(
            "readback",
            ok,
            format!(
                "commanded → read back (mV): {}; worst {worst:.1} mV (allowed {tol:.0})",
                readings.join(", ")
            ),
        );
        Ok(())
    }

    /// `current`: the mean `m` at +1.5 V against V/R of the dummy (skipped without one).
    fn current(&mut self, m: &Mean, dummy_ohm: Option<f64>) {
        if let Some(r) = dummy_ohm {
            let want = m.measured_mv / (r + SHUNT_OHM);
            let rel = (m.current_ma / want - 1.0) * 100.0;
            self.push(
                "current",
                rel.abs() <= 5.0,
                format!(
                    "{:.1} mA at {:.1} mV into {r} Ω (V/R: {want:.1} mA, {rel:+.1} %)",
                    m.current_ma, m.measured_mv
                ),
            );
        } else {
            self.push(
                "current",
                true,
                format!(
                    "skipped (no --dummy-ohm): {:.1} mA at {:.1} mV",
                    m.current_ma, m.measured_mv
                ),
            );
        }
    }

    /// `watchdog`, `stage_off`: silence, timed on the drive's clock; then the output at 0 V.
    fn watchdog<D: Drive + ?Sized>(&mut self, drive: &mut D, info: &Info) -> Result<()> {
        let seq = drive.command(1.0)?;
        let start = Instant::now();
        let fed = loop {
            match drive.next_reading(Duration::from_millis(20))? {
                Some(r) if r.telemetry.ack == seq => break r.telemetry,
                _ if start.elapsed() > Duration::from_secs(1) => {
                    return Err(Error::Link {
                        what: "no telemetry acknowledged the watchdog step's command".into(),
                    });
                }
                _ => {}
            }
        };
        let (trip, off_at) = watch_the_trip(drive)?;
        let ms = |a: u32, b: u32| f64::from(b.wrapping_sub(a)) * 1e-3;
        let Some(t) = trip else {
            self.push(
                "watchdog",
                false,
                "no WATCHDOG within 1 s of silence".into(),
            );
            return Ok(());
        };
        let trip_ms = ms(fed.t_us, t.t_us);
        let wd = f64::from(info.watchdog_ms);
        self.push(
            "watchdog",
            trip_ms >= wd - 1.0 && trip_ms <= wd + 3.0 && !t.faults.contains(Faults::STAGE_ON),
            format!(
                "stage off with WATCHDOG {trip_ms:.0} ms after the last command, by the drive's clock (watchdog {} ms)",
                info.watchdog_ms
            ),
        );
        self.push(
            "stage_off",
            off_at.is_some_and(|o| ms(t.t_us, o.t_us) <= 20.0),
            match off_at {
                Some(o) => format!(
                    "the output read {} mV {:.0} ms after the trip (the relay's release)",
                    o.measured_mv,
                    ms(t.t_us, o.t_us)
                ),
                None => "the output did not fall below 50 mV within 1 s of the trip".into(),
            },
        );
        Ok(())
    }
}

/// Up to 1 s of silence: the first telemetry with `WATCHDOG`, and the first from then on with
/// the output below 50 mV.
fn watch_the_trip<D: Drive + ?Sized>(
    drive: &mut D,
) -> Result<(Option<Telemetry>, Option<Telemetry>)> {
    let mut trip = None;
    let mut off_at = None;
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(1) && off_at.is_none() {
        let Some(r) = drive.next_reading(Duration::from_millis(20))? else {
            continue;
        };
        let t = r.telemetry;
        if trip.is_none() && t.faults.contains(Faults::WATCHDOG) {
            trip = Some(t);
        }
        if trip.is_some() && t.measured_mv.abs() < 50 {
            off_at = Some(t);
        }
    }
    Ok((trip, off_at))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::SerialDrive;
    use crate::emulator::{Emulator, EmulatorOptions};
    use ipmc_plant::sensors::DriveCircuit;

    fn dummy(ohm: f64) -> DriveCircuit {
        DriveCircuit {
            series_resistance_ohm: ohm,
            capacitance_f: 1000.0,
            leakage_resistance_ohm: f64::INFINITY,
        }
    }

    #[test]
    fn a_calibrated_emulated_board_passes_every_step() {
        let config = EmulatorOptions::builder()
            .camera(false)
            .circuit(dummy(22.0))
            .build()
            .unwrap();
        let emulator = Emulator::start(config, std::io::sink()).unwrap();
        let mut drive =
            SerialDrive::open(emulator.link_path(), 500_000, Duration::from_secs(1)).unwrap();
        let report = BringupPlan::builder()
            .dummy_ohm(22.0)
            .build()
            .unwrap()
            .run(&mut drive)
            .unwrap();
        for s in &report.steps {
            assert!(s.passed, "{}: {}", s.name, s.reading);
        }
        assert_eq!(report.steps.len(), 11);
    }

    #[test]
    fn a_wrong_dummy_and_a_missing_calibration_fail_their_steps() {
        let config = EmulatorOptions::builder()
            .camera(false)
            .circuit(dummy(22.0))
            .eeprom(None)
            .build()
            .unwrap();
        let emulator = Emulator::start(config, std::io::sink()).unwrap();
        let mut drive =
            SerialDrive::open(emulator.link_path(), 500_000, Duration::from_secs(1)).unwrap();
        let report = BringupPlan::builder()
            .dummy_ohm(47.0)
            .build()
            .unwrap()
            .run(&mut drive)
            .unwrap();
        assert_eq!(report.failed(), ["calibration", "current"], "{report:?}");
    }
}
