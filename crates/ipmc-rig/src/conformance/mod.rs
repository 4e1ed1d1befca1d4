//! Does a drive speak the protocol and keep its safety rules? [`check`] asks it over the raw
//! link, with nothing of the host's own safety in between, and reports each rule with what it
//! measured: `ipmc rig check` on a new board, and the firmware-in-the-loop test under the MCU
//! emulator.
//!
//! The checks, in order: `INFO` and `CALIBRATION` answer; the reset cause is reported;
//! telemetry arrives at the rate `INFO` claims; the drive starts disarmed (0 V, `RESET`, the
//! stage off); an uncalibrated drive refuses to arm unless the host accepts the defaults; the
//! stage comes on only when armed, with the read-back at 0 V; a command is applied and read
//! back; a command above the hard limit is clamped to it and flagged; garbage on the line does
//! not stop the next command; a frame of another version (version 1) is answered with
//! `ERROR(VERSION)`; silence switches the stage off and latches `WATCHDOG` within the watchdog
//! period.
//!
//! Times that the protocol promises are measured on the drive's own clock (`t_us`), so a busy
//! host cannot fail them; how long the host waits for an answer is only its patience.

use crate::Result;
use crate::protocol::{Calibration, Info};
use link::Link;
use rules::Session;
use std::io::{Read, Write};
use std::time::Duration;

/// One rule and what was measured.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct Check {
    /// The rule's short name.
    pub name: &'static str,
    /// Whether the drive kept it.
    pub passed: bool,
    /// What was measured, in words with numbers.
    pub detail: String,
}

/// The result of [`check`].
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct Report {
    /// What the drive said about itself.
    pub info: Info,
    /// The calibration it reported.
    pub calibration: Calibration,
    /// Telemetry samples per second, measured over 1 s of the host's clock.
    pub telemetry_hz: f64,
    /// From the telemetry that acknowledged the last command to the first with the stage off
    /// and `WATCHDOG`, on the drive's clock (ms).
    pub watchdog_trip_ms: Option<f64>,
    /// Every rule, in order.
    pub checks: Vec<Check>,
}

impl Report {
    /// Whether every rule passed.
    pub fn passed(&self) -> bool {
        self.checks.iter().all(|c| c.passed)
    }

    /// The names of the rules that failed, in order.
    pub fn failed(&self) -> Vec<&'static str> {
        self.checks
            .iter()
            .filter(|c| !c.passed)
            .map(|c| c.name)
            .collect()
    }
}

mod link;
mod rules;

/// Runs the conformance checks over a raw link. The drive ends with its stage off and
/// `WATCHDOG` latched (the last check trips it).
///
/// # Errors
/// [`Error::Link`](crate::Error::Link) when the drive does not answer at all; a rule that fails is not an error
/// but a failed [`Check`].
pub fn check(reader: impl Read, writer: impl Write) -> Result<Report> {
    let mut s = Session {
        link: Link::new(reader, writer),
        checks: Vec::new(),
    };
    let (info, calibration) = s.ask_info()?;
    s.info(&info);
    let rate = s.telemetry_rate(&info)?;
    s.starts_disarmed(&rate)?;
    let flags = s.calibration(&calibration)?;
    s.arms(flags)?;
    // One DAC step and a bit (mV): what an applied command may differ from the commanded.
    let step = i32::from(calibration.values.dac_fs_mv) / 2048 + 1;
    s.applies_commands(step)?;
    s.hard_limit(&info, step)?;
    s.resync(step)?;
    s.version_mismatch()?;
    let watchdog_trip_ms = s.watchdog(&info)?;
    Ok(Report {
        info,
        calibration,
        telemetry_hz: rate.host_hz,
        watchdog_trip_ms,
        checks: s.checks,
    })
}

/// [`check`] on the serial port at `path` (waiting up to `wait` for it to appear).
///
/// # Errors
/// As [`check`]; [`Error::Link`](crate::Error::Link) when the port cannot be opened.
pub fn check_serial(path: &str, baud: u32, wait: Duration) -> Result<Report> {
    let (reader, writer) = crate::drive::open_port(path, baud, wait)?;
    check(reader, writer)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::emulator::{Emulator, EmulatorOptions};

    /// The emulator passes its own conformance checks, over a real pseudo-terminal.
    #[test]
    fn emulator_conforms() {
        let (emulator, video) = Emulator::spawn(EmulatorOptions::default()).unwrap();
        // Keep the camera's pipe drained.
        std::thread::spawn(move || {
            let mut v = video;
            let mut sink = [0u8; 1 << 16];
            while matches!(v.read(&mut sink), Ok(n) if n > 0) {}
        });
        let port = serialport::new(emulator.link_path(), 500_000)
            .timeout(Duration::from_millis(20))
            .open()
            .unwrap();
        let writer = port.try_clone().unwrap();
        let report = check(port, writer).unwrap();
        // Every rule, with the margins it states (the host's scheduling is no part of them).
        for c in &report.checks {
            assert!(c.passed, "{}: {}", c.name, c.detail);
        }
    }
}
