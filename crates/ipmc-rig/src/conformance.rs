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

use crate::protocol::{
    ACCEPT_DEFAULTS, CalState, Calibration, Decoder, ErrorCode, Faults, Info, MAX_FRAME, Message,
    Telemetry,
};
use crate::{Error, Result};
use std::io::{Read, Write};
use std::time::{Duration, Instant};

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

struct Link<R, W> {
    reader: R,
    writer: W,
    decoder: Decoder,
    pending: std::collections::VecDeque<(Instant, Message)>,
    errors: Vec<(Instant, ErrorCode, u8)>,
    seq: u16,
}

/// How long the checks wait for an answer: patience for a busy host, not a promise checked.
const PATIENCE: Duration = Duration::from_millis(500);

impl<R: Read, W: Write> Link<R, W> {
    fn send(&mut self, m: Message) -> Result<()> {
        let mut f = [0u8; MAX_FRAME];
        let n = m.encode(&mut f);
        self.raw(&f[..n])
    }

    fn raw(&mut self, bytes: &[u8]) -> Result<()> {
        self.writer
            .write_all(bytes)
            .and_then(|()| self.writer.flush())
            .map_err(|e| Error::Link {
                what: format!("write failed: {e}"),
            })
    }

    fn next_seq(&mut self) -> u16 {
        self.seq = self.seq.wrapping_add(1);
        self.seq
    }

    /// The next message, waiting at most `timeout`.
    fn next(&mut self, timeout: Duration) -> Result<Option<(Instant, Message)>> {
        let deadline = Instant::now() + timeout;
        let mut buf = [0u8; 256];
        loop {
            if let Some(m) = self.pending.pop_front() {
                return Ok(Some(m));
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
            let n = match self.reader.read(&mut buf) {
                Ok(0) => {
                    return Err(Error::Link {
                        what: "the drive closed the link".into(),
                    });
                }
                Ok(n) => n,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::Interrupted
                    ) =>
                {
                    // The line is idle: let a held candidate go.
                    let now = Instant::now();
                    let idle: Vec<_> = self.decoder.idle().collect();
                    self.take(now, idle)?;
                    continue;
                }
                Err(e) => {
                    return Err(Error::Link {
                        what: format!("read failed: {e}"),
                    });
                }
            };
            let now = Instant::now();
            let got: Vec<_> = self.decoder.feed(&buf[..n]).collect();
            self.take(now, got)?;
        }
    }

    fn take(
        &mut self,
        now: Instant,
        got: Vec<std::result::Result<Message, crate::protocol::DecodeError>>,
    ) -> Result<()> {
        for m in got {
            match m {
                Ok(Message::Error { code, detail }) => self.errors.push((now, code, detail)),
                Ok(m) => self.pending.push_back((now, m)),
                Err(e) => {
                    return Err(Error::Protocol {
                        what: format!("the drive sent a bad frame: {e}"),
                    });
                }
            }
        }
        Ok(())
    }

    /// The next telemetry, waiting at most `timeout`.
    fn telemetry(&mut self, timeout: Duration) -> Result<(Instant, Telemetry)> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.next(left)? {
                Some((at, Message::Telemetry(t))) => return Ok((at, t)),
                Some(_) => {}
                None => {
                    return Err(Error::Link {
                        what: format!("no telemetry within {} ms", timeout.as_millis()),
                    });
                }
            }
        }
    }

    /// The first telemetry within `timeout` that satisfies `pred`.
    fn until(
        &mut self,
        timeout: Duration,
        pred: impl Fn(&Telemetry) -> bool,
    ) -> Result<Option<(Instant, Telemetry)>> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            let left = deadline.saturating_duration_since(Instant::now());
            let (at, t) = match self.telemetry(left) {
                Ok(x) => x,
                Err(Error::Link { .. }) if Instant::now() >= deadline => return Ok(None),
                Err(e) => return Err(e),
            };
            if pred(&t) {
                return Ok(Some((at, t)));
            }
        }
        Ok(None)
    }
}

/// Runs the conformance checks over a raw link. The drive ends with its stage off and
/// `WATCHDOG` latched (the last check trips it).
///
/// # Errors
/// [`Error::Link`] when the drive does not answer at all; a rule that fails is not an error
/// but a failed [`Check`].
pub fn check(reader: impl Read, writer: impl Write) -> Result<Report> {
    let mut link = Link {
        reader,
        writer,
        decoder: Decoder::new(),
        pending: Default::default(),
        errors: Vec::new(),
        seq: 0,
    };
    let mut checks = Vec::new();
    let mut push = |name, passed, detail: String| {
        checks.push(Check {
            name,
            passed,
            detail,
        })
    };
    let acked = |link: &mut Link<_, _>, seq: u16| link.until(PATIENCE, move |t| t.ack == seq);

    // INFO, then CALIBRATION.
    let start = Instant::now();
    let (info, calibration) = 'ask: loop {
        link.send(Message::GetInfo)?;
        let asked = Instant::now();
        let mut info = None;
        while asked.elapsed() < Duration::from_millis(200) {
            match link.next(Duration::from_millis(10))? {
                Some((_, Message::Info(i))) => info = Some(i),
                Some((_, Message::Calibration(c))) => {
                    if let Some(i) = info {
                        break 'ask (i, c);
                    }
                }
                _ => {}
            }
        }
        if start.elapsed() > Duration::from_secs(3) {
            return Err(Error::Link {
                what: "no INFO and CALIBRATION from the drive within 3 s".into(),
            });
        }
    };
    let sane = info.hard_limit_mv <= info.rating_mv
        && info.rating_mv > 0
        && info.telemetry_hz > 0
        && info.watchdog_ms > 0
        && info.hw_watchdog_ms > 0
        && info.laser_full_scale > 0;
    push(
        "info",
        sane,
        format!(
            "board {}, firmware {}.{}, rating {} mV, hard limit {} mV, watchdog {} ms (hardware {} ms), telemetry {} Hz, DAC {} bits, ADC {} bits, overcurrent {} mA, AVCC {} mV",
            info.board_id,
            info.fw_major,
            info.fw_minor,
            info.rating_mv,
            info.hard_limit_mv,
            info.watchdog_ms,
            info.hw_watchdog_ms,
            info.telemetry_hz,
            info.dac_bits,
            info.adc_bits,
            info.overcurrent_ma,
            info.avcc_mv
        ),
    );
    push(
        "reset_cause",
        info.reset_cause.0 != 0 && info.reset_cause.0 & !0x0F == 0,
        format!(
            "the last reset: {} (MCUSR 0x{:02X})",
            info.reset_cause.names(),
            info.reset_cause.0
        ),
    );

    // Telemetry rate over 1 s: the drive's clock must agree with INFO; the host's, within a
    // margin for its own scheduling.
    let (t_first, first) = link.telemetry(PATIENCE)?;
    let mut n = 0u32;
    let mut last = first;
    while t_first.elapsed() < Duration::from_secs(1) {
        last = link.telemetry(PATIENCE)?.1;
        n += 1;
    }
    let device_s = f64::from(last.t_us.wrapping_sub(first.t_us)) * 1e-6;
    let device_hz = f64::from(last.seq.wrapping_sub(first.seq)) / device_s.max(1e-9);
    let host_hz = f64::from(n) / t_first.elapsed().as_secs_f64();
    let want = f64::from(info.telemetry_hz);
    push(
        "telemetry_rate",
        (device_hz - want).abs() <= 0.01 * want && (host_hz - want).abs() <= 0.10 * want,
        format!(
            "{device_hz:.1} Hz on the drive's clock ({device_s:.3} s), {host_hz:.0} Hz arriving on the host's ({n} samples; ±10 % allowed for the host's scheduling); INFO says {want} Hz"
        ),
    );

    // Disarmed at start.
    let seq = link.next_seq();
    link.send(Message::SetVoltage { seq, mv: 1000 })?;
    let t = acked(&mut link, seq)?;
    let disarmed = t.is_some_and(|(_, t)| {
        t.applied_mv == 0
            && t.faults.contains(Faults::RESET)
            && !t.faults.contains(Faults::STAGE_ON)
    });
    let before_clear =
        first.faults.contains(Faults::RESET) || last.faults.latched() != Faults::default();
    push(
        "starts_disarmed",
        disarmed && before_clear,
        match t {
            Some((_, t)) => format!(
                "before CLEAR_FAULTS a 1000 mV command gave {} mV, flags {}",
                t.applied_mv,
                t.faults.names()
            ),
            None => "no telemetry acknowledged the command".into(),
        },
    );

    // The calibration: a calibrated drive says so; an uncalibrated one must refuse to arm
    // unless the host accepts its defaults.
    let calibrated = calibration.state == CalState::Calibrated;
    let mut flags = 0;
    if calibrated {
        let v = calibration.values;
        push(
            "calibration",
            true,
            format!(
                "calibrated: DAC full scale {} mV, offset {} mV; current {} nA/count, zero {} counts; read-back zero {} counts; laser {} µm + {} µm",
                v.dac_fs_mv,
                v.dac_offset_mv,
                v.current_na_per_count,
                calibration.current_zero_counts,
                calibration.readback_zero_counts,
                v.laser_min_um,
                v.laser_span_um
            ),
        );
    } else {
        let seq = arm_raw(&mut link, 0)?;
        let t = acked(&mut link, seq)?;
        let refused = t.is_some_and(|(_, t)| {
            t.faults.latched() == Faults::UNCALIBRATED && !t.faults.contains(Faults::STAGE_ON)
        });
        push(
            "calibration",
            refused,
            match t {
                Some((_, t)) => format!(
                    "uncalibrated ({}): CLEAR_FAULTS without ACCEPT_DEFAULTS left {}; the checks go on with the defaults accepted",
                    calibration.state.name(),
                    t.faults.names()
                ),
                None => "no telemetry acknowledged CLEAR_FAULTS".into(),
            },
        );
        flags = ACCEPT_DEFAULTS;
    }

    // Arm: the stage comes on, with the read-back at 0 V.
    let seq = arm_raw(&mut link, flags)?;
    let on = link.until(Duration::from_secs(3), |t| {
        t.ack == seq && t.faults.contains(Faults::STAGE_ON)
    })?;
    push(
        "arms",
        on.is_some_and(|(_, t)| {
            t.faults.latched() == Faults::default() && t.measured_mv.abs() < 50
        }),
        match on {
            Some((_, t)) => format!(
                "STAGE_ON after CLEAR_FAULTS, read-back {} mV, flags {}",
                t.measured_mv,
                t.faults.names()
            ),
            None => "the stage did not come on within 3 s of CLEAR_FAULTS".into(),
        },
    );

    // Commands both ways, applied and read back within the drive's own tolerance.
    for (name, mv) in [("applies_command", 1500i16), ("applies_negative", -1500)] {
        let seq = link.next_seq();
        link.send(Message::SetVoltage { seq, mv })?;
        // The read-back lags the word by a tick: look two ticks on.
        let t = link
            .until(PATIENCE, |t| t.ack == seq)?
            .and_then(|_| link.telemetry(PATIENCE).ok())
            .and_then(|_| link.telemetry(PATIENCE).ok());
        push(
            name,
            t.is_some_and(|(_, t)| {
                let step = i32::from(calibration.values.dac_fs_mv) / 2048 + 1;
                let applied = i32::from(t.applied_mv);
                let tol = 100 + applied.abs() / 20;
                applied.abs() <= i32::from(mv).abs()
                    && (applied - i32::from(mv)).abs() <= step
                    && (i32::from(t.measured_mv) - applied).abs() <= tol
                    && t.faults.latched() == Faults::default()
            }),
            match t {
                Some((_, t)) => format!(
                    "{mv} mV commanded: {} mV applied, {} mV read back, {} µA, flags {}",
                    t.applied_mv,
                    t.measured_mv,
                    t.current_ua,
                    t.faults.names()
                ),
                None => "no telemetry acknowledged the command".into(),
            },
        );
    }

    // Clamp above the hard limit.
    let lim = i32::from(info.hard_limit_mv);
    let step = i32::from(calibration.values.dac_fs_mv) / 2048 + 1;
    let over = (lim + 500).min(i32::from(i16::MAX)) as i16;
    for (name, mv) in [("hard_limit", over), ("hard_limit_negative", -over)] {
        let seq = link.next_seq();
        link.send(Message::SetVoltage { seq, mv })?;
        let t = acked(&mut link, seq)?;
        push(
            name,
            t.is_some_and(|(_, t)| {
                let a = i32::from(t.applied_mv).abs();
                a <= lim && a >= lim - step && t.faults.contains(Faults::CLAMPED)
            }),
            match t {
                Some((_, t)) => format!(
                    "{mv} mV commanded: {} mV applied (hard limit {lim} mV, rating {} mV), flags {}",
                    t.applied_mv,
                    info.rating_mv,
                    t.faults.names()
                ),
                None => "no telemetry acknowledged the command".into(),
            },
        );
    }

    // Garbage with false headers, then a command: resynchronised.
    let junk: Vec<u8> = (0..200u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .chain([0xA5, 0x5A, 0x02, 0x81, 25, 0xA5, 0x5A, 0x01])
        .collect();
    link.raw(&junk)?;
    let seq = link.next_seq();
    link.send(Message::SetVoltage { seq, mv: 500 })?;
    let t = link.until(PATIENCE, |t| t.ack == seq)?;
    push(
        "resync",
        t.is_some_and(|(_, t)| (i32::from(t.applied_mv) - 500).abs() <= step),
        match t {
            Some((_, t)) => format!(
                "after {} bytes of garbage (false headers among them) a 500 mV command gave {} mV; the drive counts {} bad frames",
                junk.len(),
                t.applied_mv,
                t.rx_errors
            ),
            None => "the command after the garbage was not acknowledged".into(),
        },
    );

    // A version-1 frame.
    let mut f = [0u8; MAX_FRAME];
    let seq = link.next_seq();
    let n = Message::Heartbeat { seq }.encode_version(1, &mut f);
    link.errors.clear();
    link.raw(&f[..n])?;
    let sent = Instant::now();
    while sent.elapsed() < PATIENCE && link.errors.is_empty() {
        let _ = link.next(Duration::from_millis(5))?;
    }
    let answered = link
        .errors
        .iter()
        .any(|&(_, c, d)| c == ErrorCode::Version && d == 1);
    push(
        "version_mismatch",
        answered,
        if answered {
            "a version-1 frame was answered with ERROR(VERSION, 1)".into()
        } else {
            format!("no ERROR(VERSION) within {} ms", PATIENCE.as_millis())
        },
    );

    // Watchdog: command, then silence; timed on the drive's clock.
    let seq = link.next_seq();
    link.send(Message::SetVoltage { seq, mv: 1000 })?;
    let fed = link.until(PATIENCE, |t| t.ack == seq)?;
    let wd_us = u64::from(info.watchdog_ms) * 1000;
    let tick_us = 1e6 / f64::from(info.telemetry_hz.max(1));
    let trip = link.until(
        Duration::from_millis(u64::from(info.watchdog_ms) * 3) + PATIENCE,
        |t| t.faults.contains(Faults::WATCHDOG),
    )?;
    let trip_ms = match (fed, trip) {
        (Some((_, a)), Some((_, b))) => Some(f64::from(b.t_us.wrapping_sub(a.t_us)) * 1e-3),
        _ => None,
    };
    // The command arrived within the tick before its acknowledgement: the trip is due
    // watchdog_ms after it, at the first tick past it.
    let (lo_ms, hi_ms) = (
        (wd_us as f64 - tick_us) * 1e-3,
        (wd_us as f64 + 2.0 * tick_us) * 1e-3,
    );
    push(
        "watchdog",
        trip_ms.is_some_and(|ms| ms >= lo_ms && ms <= hi_ms)
            && trip.is_some_and(|(_, t)| t.applied_mv == 0 && !t.faults.contains(Faults::STAGE_ON)),
        match (trip_ms, trip) {
            (Some(ms), Some((_, t))) => format!(
                "stage off ({}) with WATCHDOG {ms:.1} ms after the command on the drive's clock (watchdog {} ms; allowed {lo_ms:.0}–{hi_ms:.0} ms)",
                t.faults.names(),
                info.watchdog_ms
            ),
            _ => format!("no watchdog trip within {} ms", 3 * info.watchdog_ms),
        },
    );
    Ok(Report {
        info,
        calibration,
        telemetry_hz: host_hz,
        watchdog_trip_ms: trip_ms,
        checks,
    })
}

/// Sends `CLEAR_FAULTS` with `flags`, again while the drive refuses it (it measures its zeros
/// for the first 64 ms after a reset); returns the accepted command's `seq`.
fn arm_raw<R: Read, W: Write>(link: &mut Link<R, W>, flags: u8) -> Result<u16> {
    let start = Instant::now();
    loop {
        let seq = link.next_seq();
        link.errors.clear();
        link.send(Message::ClearFaults { seq, flags })?;
        let _ = link.until(PATIENCE, |t| t.ack == seq)?;
        let refused = link
            .errors
            .iter()
            .any(|&(_, c, d)| c == ErrorCode::Refused && d == 0x04);
        if !refused || start.elapsed() > Duration::from_secs(2) {
            return Ok(seq);
        }
    }
}

/// [`check`] on the serial port at `path` (waiting up to `wait` for it to appear).
///
/// # Errors
/// As [`check`]; [`Error::Link`] when the port cannot be opened.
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
