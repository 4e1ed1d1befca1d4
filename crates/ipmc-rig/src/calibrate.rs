//! Calibrating a drive against a dummy resistor of known value (`ipmc rig calibrate`,
//! docs/rig-bringup.md): the DAC's full scale and offset from the read-back, the current
//! scale from V/R, stored in the drive's EEPROM and then checked.
//!
//! The read-back is the instrument: its scale is set by the board's 4.096 V reference and
//! 0.1 % resistors, its zero is measured by the drive at each reset. The DAC's words are
//! driven at a few set points; the voltage read back at each gives the stage's line
//! V = offset + full scale · (code − 2048)/2048 by least squares, and the current at each,
//! against V/(R_dummy + R_shunt), the current sense's counts per mA. Each fit's residuals are
//! reported and bounded, the values are checked against the drive's own ranges before they
//! are stored, and after storing, the drive is armed on them and driven again to show the
//! error that remains.
//!
//! ```no_run
//! use ipmc_rig::calibrate::CalibrationPlan;
//! use ipmc_rig::drive::SerialDrive;
//! use std::time::Duration;
//!
//! let mut drive = SerialDrive::open("/dev/ttyACM0", 500_000, Duration::from_secs(1))?;
//! let report = CalibrationPlan::builder(22.0).board_id(7).build()?.run(&mut drive)?;
//! println!("full scale {} mV, worst error after {:.1} mV", report.values.dac_fs_mv,
//!          report.verify_max_error_mv);
//! # Ok::<(), ipmc_rig::Error>(())
//! ```

use crate::drive::{Drive, arm};
use crate::protocol::{CalState, CalValues, Faults};
use crate::{Error, Result};
use std::time::{Duration, Instant};

/// The board's current shunt, in series with the dummy (Ω).
pub const SHUNT_OHM: f64 = 0.1;

/// The settings of a calibration: plain setters, then [`CalibrationPlanBuilder::build`].
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationPlanBuilder {
    dummy_ohm: f64,
    shunt_ohm: f64,
    points_mv: Vec<i16>,
    settle: Duration,
    average: Duration,
    board_id: Option<u32>,
    laser_um: Option<(i32, u32)>,
    store: bool,
}

impl CalibrationPlanBuilder {
    /// A calibration on a dummy resistor of `dummy_ohm` (Ω; a 22 Ω 5 W resistor is
    /// docs/rig-bringup.md's): set points −2, −1, 0, +1, +2 V, 50 ms to settle and 100 ms
    /// averaged at each, the board id kept, the result stored.
    fn new(dummy_ohm: f64) -> Self {
        Self {
            dummy_ohm,
            shunt_ohm: SHUNT_OHM,
            points_mv: vec![-2000, -1000, 0, 1000, 2000],
            settle: Duration::from_millis(50),
            average: Duration::from_millis(100),
            board_id: None,
            laser_um: None,
            store: true,
        }
    }

    /// The laser's range to store: `min_um` at 0 counts, `min_um + span_um` at full scale
    /// (µm; default: the drive's present range). The laser's own data sheet gives it.
    pub fn laser_range_um(mut self, min_um: i32, span_um: u32) -> Self {
        self.laser_um = Some((min_um, span_um));
        self
    }

    /// The shunt in series with the dummy (Ω, default [`SHUNT_OHM`]).
    pub fn shunt_ohm(mut self, ohm: f64) -> Self {
        self.shunt_ohm = ohm;
        self
    }

    /// The set points (mV; at least three distinct, within the drive's hard limit).
    pub fn points_mv(mut self, points: Vec<i16>) -> Self {
        self.points_mv = points;
        self
    }

    /// The board id to store (default: the one the drive has).
    pub fn board_id(mut self, id: u32) -> Self {
        self.board_id = Some(id);
        self
    }

    /// Whether to store the result (default true; false measures and reports only).
    pub fn store(mut self, store: bool) -> Self {
        self.store = store;
        self
    }

    /// Checks the settings.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a dummy outside 1–1000 Ω, a shunt outside 0–1 Ω, fewer
    /// than three distinct set points.
    pub fn build(self) -> Result<CalibrationPlan> {
        ipmc_plant::InvalidParameter::check(
            "dummy_ohm",
            self.dummy_ohm,
            "a resistance in [1, 1000] Ω",
            |r| (1.0..=1000.0).contains(&r),
        )?;
        ipmc_plant::InvalidParameter::check(
            "shunt_ohm",
            self.shunt_ohm,
            "a resistance in [0, 1] Ω",
            |r| (0.0..=1.0).contains(&r),
        )?;
        let mut distinct = self.points_mv.clone();
        distinct.sort_unstable();
        distinct.dedup();
        ipmc_plant::InvalidParameter::check(
            "points_mv",
            distinct.len() as f64,
            "at least 3 distinct set points",
            |n| n >= 3.0,
        )?;
        Ok(CalibrationPlan(self))
    }
}

/// A checked calibration, ready to run: made by [`CalibrationPlan::builder`].
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationPlan(CalibrationPlanBuilder);

impl CalibrationPlan {
    /// The settings of a calibration on a dummy resistor of `dummy_ohm` (Ω), from the
    /// defaults: set points −2, −1, 0, +1, +2 V, 50 ms to settle and 100 ms averaged at each,
    /// the board id kept, the result stored.
    pub fn builder(dummy_ohm: f64) -> CalibrationPlanBuilder {
        CalibrationPlanBuilder::new(dummy_ohm)
    }
}

/// One set point as measured.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct CalPoint {
    /// The command (mV).
    pub commanded_mv: i16,
    /// The DAC word the drive wrote.
    pub dac_code: u16,
    /// The mean read-back (mV).
    pub measured_mv: f64,
    /// The mean current-sense reading, in counts from its zero.
    pub current_counts: f64,
    /// The current the dummy draws at that voltage (mA).
    pub dummy_ma: f64,
}

/// What a calibration found and did.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct CalibrationReport {
    /// The calibration the drive had before.
    pub before: crate::protocol::Calibration,
    /// The values found (stored unless [`CalibrationPlanBuilder::store`] was false).
    pub values: CalValues,
    /// The set points as measured.
    pub points: Vec<CalPoint>,
    /// The largest residual of the stage's line (mV).
    pub dac_residual_mv: f64,
    /// The largest residual of the current's line, relative to the largest current (%).
    pub current_residual_percent: f64,
    /// The dummy's resistance as the old calibration reads it (Ω): a check that the right
    /// resistor is connected.
    pub dummy_reads_ohm: f64,
    /// Whether the values were stored (and the drive then reported them back).
    pub stored: bool,
    /// After storing: each set point's |read-back − command| on the new values (mV).
    pub verify_error_mv: Vec<(i16, f64)>,
    /// The largest of those (mV).
    pub verify_max_error_mv: f64,
}

/// The fit's bound: a line through the set points that misses one by more than this is not a
/// stage working as designed (mV).
pub const MAX_DAC_RESIDUAL_MV: f64 = 10.0;
/// The current's bound (% of the largest current).
pub const MAX_CURRENT_RESIDUAL_PERCENT: f64 = 3.0;

impl CalibrationPlan {
    /// Runs it on `drive`: arms it (on the defaults if it has no calibration), measures the set
    /// points, fits, ends the drive's run (its watchdog trips: disarmed), stores the values,
    /// arms it again on them and measures the set points once more.
    ///
    /// # Errors
    /// [`Error::Link`] and [`Error::Protocol`] from the drive; [`Error::Safety`] when the fits
    /// miss their bounds, no current flows (no dummy), the dummy reads far from its value, or
    /// the values fall outside the drive's ranges — nothing is stored then.
    pub fn run<D: Drive + ?Sized>(&self, drive: &mut D) -> Result<CalibrationReport> {
        let c = &self.0;
        let before = drive.calibration();
        let info = drive.info();
        let lim = i32::from(info.hard_limit_mv);
        if let Some(&p) = c.points_mv.iter().find(|&&p| i32::from(p).abs() > lim) {
            return Err(Error::Safety {
                what: format!("set point {p} mV is beyond the drive's hard limit {lim} mV"),
            });
        }
        arm(drive, true)?;
        let mut points = Vec::with_capacity(c.points_mv.len());
        for &mv in &c.points_mv {
            points.push(self.measure(drive, mv, &before)?);
        }
        disarm(drive)?;

        let stage = StageFit::of(&points);
        let current = c.fit_current(&points, f64::from(before.values.current_na_per_count))?;
        if stage.residual_mv > MAX_DAC_RESIDUAL_MV
            || current.residual_percent > MAX_CURRENT_RESIDUAL_PERCENT
        {
            return Err(Error::Safety {
                what: format!(
                    "the measurements do not lie on lines: the stage misses by {:.1} mV (bound {MAX_DAC_RESIDUAL_MV}), the current by {:.1} % (bound {MAX_CURRENT_RESIDUAL_PERCENT}); the stage or the sense is not working as designed",
                    stage.residual_mv, current.residual_percent
                ),
            });
        }
        let values = CalValues {
            board_id: c.board_id.unwrap_or(info.board_id),
            dac_fs_mv: stage.fs.round().clamp(0.0, f64::from(u16::MAX)) as u16,
            dac_offset_mv: stage
                .offset
                .round()
                .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16,
            current_na_per_count: (1e6 / current.counts_per_ma)
                .round()
                .clamp(0.0, f64::from(u32::MAX)) as u32,
            laser_min_um: c.laser_um.map_or(before.values.laser_min_um, |(m, _)| m),
            laser_span_um: c.laser_um.map_or(before.values.laser_span_um, |(_, s)| s),
        };
        if !values.in_range(info.rating_mv) {
            return Err(Error::Safety {
                what: format!(
                    "the values found are outside the drive's ranges (full scale {} mV, offset {} mV, {} nA per count): the board is not built as designed",
                    values.dac_fs_mv, values.dac_offset_mv, values.current_na_per_count
                ),
            });
        }
        let mut report = CalibrationReport {
            before,
            values,
            points,
            dac_residual_mv: stage.residual_mv,
            current_residual_percent: current.residual_percent,
            dummy_reads_ohm: current.dummy_reads_ohm,
            stored: false,
            verify_error_mv: Vec::new(),
            verify_max_error_mv: f64::NAN,
        };
        if c.store {
            self.store_and_verify(drive, &mut report)?;
        }
        Ok(report)
    }

    /// Stores the report's values, arms the drive on them and measures the set points again:
    /// the report's `stored`, `verify_error_mv` and `verify_max_error_mv`.
    fn store_and_verify<D: Drive + ?Sized>(
        &self,
        drive: &mut D,
        report: &mut CalibrationReport,
    ) -> Result<()> {
        store(drive, report.values)?;
        report.stored = true;
        arm(drive, false)?;
        let after = drive.calibration();
        for &mv in &self.0.points_mv {
            let p = self.measure(drive, mv, &after)?;
            report
                .verify_error_mv
                .push((mv, (p.measured_mv - f64::from(mv)).abs()));
        }
        disarm(drive)?;
        report.verify_max_error_mv = report
            .verify_error_mv
            .iter()
            .map(|&(_, e)| e)
            .fold(0.0, f64::max);
        Ok(())
    }

    /// Drives `mv`, waits for it to settle, averages the readings.
    fn measure<D: Drive + ?Sized>(
        &self,
        drive: &mut D,
        mv: i16,
        cal: &crate::protocol::Calibration,
    ) -> Result<CalPoint> {
        let c = &self.0;
        let seq = drive.command(f64::from(mv) * 1e-3)?;
        let start = Instant::now();
        let (mut n, mut sum_v, mut sum_i, mut code) = (0u32, 0.0, 0.0, None);
        let mut last_sent = Instant::now();
        let mut acked = false;
        while start.elapsed() < c.settle + c.average + Duration::from_secs(1) {
            if last_sent.elapsed() >= Duration::from_millis(20) {
                drive.heartbeat()?;
                last_sent = Instant::now();
            }
            let Some(r) = drive.next_reading(Duration::from_millis(5))? else {
                continue;
            };
            let t = r.telemetry;
            if t.faults.latched() != Faults::default() {
                return Err(Error::Link {
                    what: format!("the drive latched {} while calibrating", t.faults.names()),
                });
            }
            acked |= t.ack == seq;
            if !acked || start.elapsed() < c.settle {
                continue;
            }
            if code.is_some_and(|k| k != t.dac_code) {
                return Err(Error::Protocol {
                    what: "the DAC word changed during a set point".into(),
                });
            }
            code = Some(t.dac_code);
            n += 1;
            sum_v += f64::from(t.measured_mv);
            sum_i += f64::from(t.current_ua);
            if start.elapsed() >= c.settle + c.average {
                break;
            }
        }
        let Some(dac_code) = code.filter(|_| n >= 10) else {
            return Err(Error::Link {
                what: format!("too few readings at the {mv} mV set point ({n})"),
            });
        };
        let measured_mv = sum_v / f64::from(n);
        let current_ua = sum_i / f64::from(n);
        Ok(CalPoint {
            commanded_mv: mv,
            dac_code,
            measured_mv,
            current_counts: current_ua * 1e3 / f64::from(cal.values.current_na_per_count.max(1)),
            dummy_ma: measured_mv / (c.dummy_ohm + c.shunt_ohm),
        })
    }
}

/// The stage's line through the set points: measured = offset + fs · x, x = (code − 2048)/2048.
struct StageFit {
    offset: f64,
    fs: f64,
    /// The largest residual (mV).
    residual_mv: f64,
}

impl StageFit {
    fn of(points: &[CalPoint]) -> Self {
        let xs: Vec<f64> = points
            .iter()
            .map(|p| (f64::from(p.dac_code) - 2048.0) / 2048.0)
            .collect();
        let ys: Vec<f64> = points.iter().map(|p| p.measured_mv).collect();
        let (offset, fs) = line(&xs, &ys);
        let residual_mv = xs
            .iter()
            .zip(&ys)
            .map(|(x, y)| (y - offset - fs * x).abs())
            .fold(0.0, f64::max);
        Self {
            offset,
            fs,
            residual_mv,
        }
    }
}

/// The current sense's line through the set points: counts = k · I (the zero is the drive's
/// own, measured at its reset).
struct CurrentFit {
    counts_per_ma: f64,
    /// The largest residual, relative to the largest current (%).
    residual_percent: f64,
    /// The dummy's resistance as the old calibration reads it (Ω).
    dummy_reads_ohm: f64,
}

impl CalibrationPlanBuilder {
    /// The current's fit, with `old_na` nA per count the drive's calibration before.
    ///
    /// # Errors
    /// [`Error::Safety`] when no current flows or the dummy reads far from its value.
    fn fit_current(&self, points: &[CalPoint], old_na: f64) -> Result<CurrentFit> {
        let (sxy, sxx) = points.iter().fold((0.0, 0.0), |(a, b), p| {
            (
                a + p.dummy_ma * p.current_counts,
                b + p.dummy_ma * p.dummy_ma,
            )
        });
        let peak_ma = points.iter().map(|p| p.dummy_ma.abs()).fold(0.0, f64::max);
        let counts_per_ma = if sxx > 0.0 { sxy / sxx } else { 0.0 };
        let reads_ma: f64 = points
            .iter()
            .map(|p| (p.current_counts * old_na * 1e-6).abs())
            .fold(0.0, f64::max);
        if peak_ma <= 0.0 || reads_ma < 0.2 * peak_ma {
            return Err(Error::Safety {
                what: format!(
                    "no current flows ({reads_ma:.1} mA where a {} Ω dummy draws {peak_ma:.1} mA): is the dummy resistor connected?",
                    self.dummy_ohm
                ),
            });
        }
        let residual_percent = points
            .iter()
            .map(|p| (p.current_counts - counts_per_ma * p.dummy_ma).abs())
            .fold(0.0, f64::max)
            / (counts_per_ma * peak_ma)
            * 100.0;
        let dummy_reads_ohm = {
            let p = points
                .iter()
                .max_by(|a, b| a.dummy_ma.abs().total_cmp(&b.dummy_ma.abs()))
                .expect("three set points");
            p.measured_mv / (p.current_counts * old_na * 1e-6) - self.shunt_ohm
        };
        if (dummy_reads_ohm / self.dummy_ohm - 1.0).abs() > 0.2 {
            return Err(Error::Safety {
                what: format!(
                    "the dummy reads {dummy_reads_ohm:.2} Ω, not the {} Ω given: check the resistor and --dummy-ohm",
                    self.dummy_ohm
                ),
            });
        }
        Ok(CurrentFit {
            counts_per_ma,
            residual_percent,
            dummy_reads_ohm,
        })
    }
}

/// The least-squares line y = a + b x.
fn line(xs: &[f64], ys: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let (sxy, sxx) = xs.iter().zip(ys).fold((0.0, 0.0), |(a, b), (x, y)| {
        (a + (x - mx) * (y - my), b + (x - mx) * (x - mx))
    });
    let b = sxy / sxx;
    (my - b * mx, b)
}

/// Commands 0 V, then stays silent until the drive's watchdog trips: the drive is disarmed.
fn disarm<D: Drive + ?Sized>(drive: &mut D) -> Result<()> {
    drive.command(0.0)?;
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(2) {
        if let Some(r) = drive.next_reading(Duration::from_millis(20))?
            && r.telemetry.faults.latched() != Faults::default()
        {
            return Ok(());
        }
    }
    Err(Error::Link {
        what: "the drive's watchdog did not trip within 2 s of silence".into(),
    })
}

/// Stores `values` and waits for the drive to report them back as its calibration.
fn store<D: Drive + ?Sized>(drive: &mut D, values: CalValues) -> Result<()> {
    drive.set_calibration(values)?;
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(1) {
        if let Some(ty) = drive.take_refusal() {
            return Err(Error::Protocol {
                what: format!("the drive refused SET_CALIBRATION (type 0x{ty:02X})"),
            });
        }
        let _ = drive.next_reading(Duration::from_millis(10))?;
        let now = drive.calibration();
        // CALIBRATION carries no board id: INFO does, asked for once the values are back.
        let same = CalValues {
            board_id: values.board_id,
            ..now.values
        } == values;
        if now.state == CalState::Calibrated && same {
            let infos = drive.infos_received();
            drive.request_info()?;
            while start.elapsed() < Duration::from_secs(1) {
                let _ = drive.next_reading(Duration::from_millis(10))?;
                if drive.infos_received() > infos {
                    return Ok(());
                }
            }
        }
    }
    Err(Error::Link {
        what: "the drive did not report the stored calibration within 1 s".into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::SerialDrive;
    use crate::emulator::{Emulator, EmulatorOptions};
    use ipmc_plant::sensors::DriveCircuit;

    #[test]
    fn settings_are_checked() {
        assert!(CalibrationPlan::builder(0.5).build().is_err());
        assert!(
            CalibrationPlan::builder(22.0)
                .points_mv(vec![0, 0, 1])
                .build()
                .is_err()
        );
        assert!(
            CalibrationPlan::builder(22.0)
                .shunt_ohm(-1.0)
                .build()
                .is_err()
        );
        assert!(CalibrationPlan::builder(22.0).build().is_ok());
    }

    /// An uncalibrated emulated board on a 22 Ω dummy: the calibration finds the board's
    /// true values (which the emulator knows and the calibration does not), stores them, and
    /// the board then puts the commanded voltage on the strip.
    #[test]
    fn finds_the_boards_true_values_on_the_emulator() {
        let board = crate::board::BoardModel::default();
        let config = EmulatorOptions::builder()
            .eeprom(None)
            .camera(false)
            // A resistor: no capacitance to charge within the test.
            .circuit(DriveCircuit {
                series_resistance_ohm: 22.0,
                capacitance_f: 1000.0,
                leakage_resistance_ohm: f64::INFINITY,
            })
            .board(board)
            .build()
            .unwrap();
        let emulator = Emulator::start(config, std::io::sink()).unwrap();
        let mut drive =
            SerialDrive::open(emulator.link_path(), 500_000, Duration::from_secs(1)).unwrap();
        assert_eq!(drive.calibration().state, CalState::Defaults);
        let report = CalibrationPlan::builder(22.0)
            .board_id(11)
            .laser_range_um(-12_000, 24_000)
            .build()
            .unwrap()
            .run(&mut drive)
            .unwrap();
        let v = report.values;
        assert!(
            (f64::from(v.dac_fs_mv) - board.stage_fs_mv()).abs() <= 2.0,
            "{report:?}"
        );
        assert!((f64::from(v.dac_offset_mv) - board.stage_offset_mv()).abs() <= 2.0);
        let want_na = 1e6 / board.current_counts_per_ma();
        assert!((f64::from(v.current_na_per_count) / want_na - 1.0).abs() < 0.01);
        assert!(report.stored && drive.calibration().state == CalState::Calibrated);
        assert_eq!(drive.calibration().values.board_id, 11);
        assert_eq!(
            (
                drive.calibration().values.laser_min_um,
                drive.calibration().values.laser_span_um
            ),
            (-12_000, 24_000)
        );
        // Before: the design's values put the stage's 0.3 % gain error and 3 mV offset on the
        // strip; after, the read-back agrees with the command to a few mV.
        assert!(report.verify_max_error_mv <= 4.0, "{report:?}");
        let before_err = report
            .points
            .iter()
            .map(|p| (p.measured_mv - f64::from(p.commanded_mv)).abs())
            .fold(0.0, f64::max);
        assert!(before_err > 5.0, "{before_err}");
    }

    #[test]
    fn no_dummy_is_refused_and_nothing_stored() {
        let config = EmulatorOptions::builder()
            .eeprom(None)
            .camera(false)
            .faults(vec!["unplug@0".parse().unwrap()])
            .build()
            .unwrap();
        let emulator = Emulator::start(config, std::io::sink()).unwrap();
        let mut drive =
            SerialDrive::open(emulator.link_path(), 500_000, Duration::from_secs(1)).unwrap();
        let err = CalibrationPlan::builder(22.0)
            .build()
            .unwrap()
            .run(&mut drive)
            .unwrap_err();
        assert!(err.to_string().contains("no current flows"), "{err}");
        assert_eq!(drive.calibration().state, CalState::Defaults);
    }
}
