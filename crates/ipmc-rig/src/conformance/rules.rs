//! The rules of [`super::check`], one step each, in the order they run: each sends what it
//! needs over the link and records a [`Check`] with what it measured.

use super::Check;
use super::link::{Link, PATIENCE};
use crate::protocol::{
    ACCEPT_DEFAULTS, CalState, Calibration, ErrorCode, Faults, Info, MAX_FRAME, Message, Telemetry,
};
use crate::{Error, Result};
use std::io::{Read, Write};
use std::time::{Duration, Instant};

/// The link and the rules checked so far.
pub(super) struct Session<R, W> {
    pub(super) link: Link<R, W>,
    pub(super) checks: Vec<Check>,
}

/// What the telemetry-rate step saw: the first and last samples of its second, and the rate
/// they arrived at on the host's clock.
pub(super) struct Rate {
    first: Telemetry,
    last: Telemetry,
    pub(super) host_hz: f64,
}

impl<R: Read, W: Write> Session<R, W> {
    fn push(&mut self, name: &'static str, passed: bool, detail: String) {
        self.checks.push(Check {
            name,
            passed,
            detail,
        });
    }

    /// The first telemetry that acknowledges `seq`.
    fn acked(&mut self, seq: u16) -> Result<Option<(Instant, Telemetry)>> {
        self.link.until(PATIENCE, move |t| t.ack == seq)
    }

    /// `INFO`, then `CALIBRATION`, asked again until both come (3 s at most).
    pub(super) fn ask_info(&mut self) -> Result<(Info, Calibration)> {
        let link = &mut self.link;
        let start = Instant::now();
        let answer = 'ask: loop {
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
        Ok(answer)
    }

    /// `info` (its values consistent) and `reset_cause` (a cause, of the known bits).
    pub(super) fn info(&mut self, info: &Info) {
        let sane = info.hard_limit_mv <= info.rating_mv
            && info.rating_mv > 0
            && info.telemetry_hz > 0
            && info.watchdog_ms > 0
            && info.hw_watchdog_ms > 0
            && info.laser_full_scale > 0;
        self.push(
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
        self.push(
            "reset_cause",
            info.reset_cause.0 != 0 && info.reset_cause.0 & !0x0F == 0,
            format!(
                "the last reset: {} (MCUSR 0x{:02X})",
                info.reset_cause.names(),
                info.reset_cause.0
            ),
        );
    }

    /// `telemetry_rate` over 1 s: the drive's clock must agree with INFO; the host's, within
    /// a margin for its own scheduling.
    pub(super) fn telemetry_rate(&mut self, info: &Info) -> Result<Rate> {
        let (t_first, first) = self.link.telemetry(PATIENCE)?;
        let mut n = 0u32;
        let mut last = first;
        while t_first.elapsed() < Duration::from_secs(1) {
            last = self.link.telemetry(PATIENCE)?.1;
            n += 1;
        }
        let device_s = f64::from(last.t_us.wrapping_sub(first.t_us)) * 1e-6;
        let device_hz = f64::from(last.seq.wrapping_sub(first.seq)) / device_s.max(1e-9);
        let host_hz = f64::from(n) / t_first.elapsed().as_secs_f64();
        let want = f64::from(info.telemetry_hz);
        self.push(
            "telemetry_rate",
            (device_hz - want).abs() <= 0.01 * want && (host_hz - want).abs() <= 0.10 * want,
            format!(
                "{device_hz:.1} Hz on the drive's clock ({device_s:.3} s), {host_hz:.0} Hz arriving on the host's ({n} samples; ±10 % allowed for the host's scheduling); INFO says {want} Hz"
            ),
        );
        Ok(Rate {
            first,
            last,
            host_hz,
        })
    }

    /// `starts_disarmed`: before `CLEAR_FAULTS` a command gives 0 V, `RESET`, the stage off.
    pub(super) fn starts_disarmed(&mut self, rate: &Rate) -> Result<()> {
        let seq = self.link.next_seq();
        self.link.send(Message::SetVoltage { seq, mv: 1000 })?;
        let t = self.acked(seq)?;
        let disarmed = t.is_some_and(|(_, t)| {
            t.applied_mv == 0
                && t.faults.contains(Faults::RESET)
                && !t.faults.contains(Faults::STAGE_ON)
        });
        let before_clear = rate.first.faults.contains(Faults::RESET)
            || rate.last.faults.latched() != Faults::default();
        self.push(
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
        Ok(())
    }

    /// `calibration`: a calibrated drive says so; an uncalibrated one must refuse to arm
    /// unless the host accepts its defaults. Returns the `CLEAR_FAULTS` flags to arm with.
    pub(super) fn calibration(&mut self, calibration: &Calibration) -> Result<u8> {
        if calibration.state == CalState::Calibrated {
            let v = calibration.values;
            self.push(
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
            return Ok(0);
        }
        let seq = self.link.arm_raw(0)?;
        let t = self.acked(seq)?;
        let refused = t.is_some_and(|(_, t)| {
            t.faults.latched() == Faults::UNCALIBRATED && !t.faults.contains(Faults::STAGE_ON)
        });
        self.push(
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
        Ok(ACCEPT_DEFAULTS)
    }

    /// `arms`: the stage comes on, with the read-back at 0 V.
    pub(super) fn arms(&mut self, flags: u8) -> Result<()> {
        let seq = self.link.arm_raw(flags)?;
        let on = self.link.until(Duration::from_secs(3), |t| {
            t.ack == seq && t.faults.contains(Faults::STAGE_ON)
        })?;
        self.push(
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
        Ok(())
    }

    /// `applies_command`, `applies_negative`: commands both ways, applied and read back
    /// within the drive's own tolerance. `step` is one DAC step and a bit (mV).
    pub(super) fn applies_commands(&mut self, step: i32) -> Result<()> {
        for (name, mv) in [("applies_command", 1500i16), ("applies_negative", -1500)] {
            let seq = self.link.next_seq();
            self.link.send(Message::SetVoltage { seq, mv })?;
            // The read-back lags the word by a tick: look two ticks on.
            let link = &mut self.link;
            let t = link
                .until(PATIENCE, |t| t.ack == seq)?
                .and_then(|_| link.telemetry(PATIENCE).ok())
                .and_then(|_| link.telemetry(PATIENCE).ok());
            self.push(
                name,
                t.is_some_and(|(_, t)| {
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
        Ok(())
    }

    /// `hard_limit`, `hard_limit_negative`: a command above the hard limit is clamped to it
    /// and flagged.
    pub(super) fn hard_limit(&mut self, info: &Info, step: i32) -> Result<()> {
        let lim = i32::from(info.hard_limit_mv);
        let over = (lim + 500).min(i32::from(i16::MAX)) as i16;
        for (name, mv) in [("hard_limit", over), ("hard_limit_negative", -over)] {
            let seq = self.link.next_seq();
            self.link.send(Message::SetVoltage { seq, mv })?;
            let t = self.acked(seq)?;
            self.push(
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
        Ok(())
    }

    /// `resync`: garbage with false headers, then a command, applied.
    pub(super) fn resync(&mut self, step: i32) -> Result<()> {
        let junk: Vec<u8> = (0..200u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .chain([0xA5, 0x5A, 0x02, 0x81, 25, 0xA5, 0x5A, 0x01])
            .collect();
        self.link.raw(&junk)?;
        let seq = self.link.next_seq();
        self.link.send(Message::SetVoltage { seq, mv: 500 })?;
        let t = self.acked(seq)?;
        self.push(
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
        Ok(())
    }

    /// `version_mismatch`: a version-1 frame is answered with `ERROR(VERSION, 1)`.
    pub(super) fn version_mismatch(&mut self) -> Result<()> {
        let link = &mut self.link;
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
        self.push(
            "version_mismatch",
            answered,
            if answered {
                "a version-1 frame was answered with ERROR(VERSION, 1)".into()
            } else {
                format!("no ERROR(VERSION) within {} ms", PATIENCE.as_millis())
            },
        );
        Ok(())
    }

    /// `watchdog`: a command, then silence; the trip timed on the drive's clock. Returns the
    /// time from the command's acknowledgement to the trip (ms).
    pub(super) fn watchdog(&mut self, info: &Info) -> Result<Option<f64>> {
        let seq = self.link.next_seq();
        self.link.send(Message::SetVoltage { seq, mv: 1000 })?;
        let fed = self.acked(seq)?;
        let wd_us = u64::from(info.watchdog_ms) * 1000;
        let tick_us = 1e6 / f64::from(info.telemetry_hz.max(1));
        let trip = self.link.until(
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
        self.push(
            "watchdog",
            trip_ms.is_some_and(|ms| ms >= lo_ms && ms <= hi_ms)
                && trip.is_some_and(|(_, t)| {
                    t.applied_mv == 0 && !t.faults.contains(Faults::STAGE_ON)
                }),
            match (trip_ms, trip) {
                (Some(ms), Some((_, t))) => format!(
                    "stage off ({}) with WATCHDOG {ms:.1} ms after the command on the drive's clock (watchdog {} ms; allowed {lo_ms:.0}–{hi_ms:.0} ms)",
                    t.faults.names(),
                    info.watchdog_ms
                ),
                _ => format!("no watchdog trip within {} ms", 3 * info.watchdog_ms),
            },
        );
        Ok(trip_ms)
    }
}
