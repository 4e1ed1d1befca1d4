//! Does a drive speak the protocol and keep its safety rules? [`check`] asks it over the raw
//! link, with nothing of the host's own safety in between, and reports each rule with what it
//! measured: `ipmc rig check` on a new board, and the firmware-in-the-loop test under the MCU
//! emulator.
//!
//! The checks, in order: `INFO` answers; telemetry arrives at the rate `INFO` claims; the
//! drive starts disarmed (0 V with `RESET` until `CLEAR_FAULTS`); a command is applied; a
//! command above the hard limit is clamped to it and flagged; garbage on the line does not stop
//! the next command; a frame of another version is answered with `ERROR(VERSION)`; silence
//! sets 0 V and latches `WATCHDOG` within the watchdog period (plus two telemetry periods).

use crate::protocol::{Decoder, ErrorCode, Faults, Info, MAX_FRAME, Message, Telemetry};
use crate::{Error, Result};
use std::io::{Read, Write};
use std::time::{Duration, Instant};

/// One rule and what was measured.
#[derive(Debug, Clone, PartialEq)]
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
pub struct Report {
    /// What the drive said about itself.
    pub info: Info,
    /// Telemetry samples per second, measured over 1 s.
    pub telemetry_hz: f64,
    /// From the last command to the first telemetry with 0 V and `WATCHDOG` (ms).
    pub watchdog_trip_ms: Option<f64>,
    /// Every rule, in order.
    pub checks: Vec<Check>,
}

impl Report {
    /// Whether every rule passed.
    pub fn passed(&self) -> bool {
        self.checks.iter().all(|c| c.passed)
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
                    continue;
                }
                Err(e) => {
                    return Err(Error::Link {
                        what: format!("read failed: {e}"),
                    });
                }
            };
            let now = Instant::now();
            for m in self.decoder.feed(&buf[..n]) {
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
        }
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

/// Runs the conformance checks over a raw link. The drive ends at 0 V with `WATCHDOG`
/// latched (the last check trips it).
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

    // INFO.
    let start = Instant::now();
    let info = loop {
        link.send(Message::GetInfo)?;
        let asked = Instant::now();
        let mut got = None;
        while asked.elapsed() < Duration::from_millis(100) {
            if let Some((_, Message::Info(i))) = link.next(Duration::from_millis(10))? {
                got = Some(i);
                break;
            }
        }
        if let Some(i) = got {
            break i;
        }
        if start.elapsed() > Duration::from_secs(3) {
            return Err(Error::Link {
                what: "no INFO from the drive within 3 s".into(),
            });
        }
    };
    push(
        "info",
        true,
        format!(
            "firmware {}.{}, hard limit {} mV, watchdog {} ms, telemetry {} Hz, DAC {} bits, ADC {} bits",
            info.fw_major,
            info.fw_minor,
            info.hard_limit_mv,
            info.watchdog_ms,
            info.telemetry_hz,
            info.dac_bits,
            info.adc_bits
        ),
    );

    // Telemetry rate over 1 s.
    let (t_first, first) = link.telemetry(Duration::from_millis(200))?;
    let mut n = 0u32;
    let mut last = first;
    while t_first.elapsed() < Duration::from_secs(1) {
        last = link.telemetry(Duration::from_millis(200))?.1;
        n += 1;
    }
    let device_s = f64::from(last.t_us.wrapping_sub(first.t_us)) * 1e-6;
    let host_hz = f64::from(n) / t_first.elapsed().as_secs_f64();
    let want = f64::from(info.telemetry_hz);
    push(
        "telemetry_rate",
        (host_hz - want).abs() <= 0.05 * want,
        format!(
            "{host_hz:.0} Hz on the host clock ({n} samples, {device_s:.3} s of device clock); INFO says {want} Hz"
        ),
    );

    // Disarmed at start.
    let seq = link.next_seq();
    link.send(Message::SetVoltage { seq, mv: 1000 })?;
    let t = link.until(Duration::from_millis(50), |t| t.ack == seq)?;
    let disarmed = t.is_some_and(|(_, t)| t.applied_mv == 0 && t.faults.contains(Faults::RESET));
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

    // Arm and command.
    let seq = link.next_seq();
    link.send(Message::ClearFaults { seq })?;
    let seq = link.next_seq();
    link.send(Message::SetVoltage { seq, mv: 1500 })?;
    let t = link.until(Duration::from_millis(50), |t| t.ack == seq)?;
    push(
        "applies_command",
        t.is_some_and(|(_, t)| t.applied_mv == 1500 && t.faults.latched() == Faults::default()),
        match t {
            Some((_, t)) => format!(
                "1500 mV commanded: {} mV applied, {} µA, flags {:?}",
                t.applied_mv,
                t.current_ua,
                t.faults.names()
            ),
            None => "no telemetry acknowledged the command".into(),
        },
    );

    // Clamp above the hard limit.
    let over = (i32::from(info.hard_limit_mv) + 500).min(i32::from(i16::MAX)) as i16;
    let seq = link.next_seq();
    link.send(Message::SetVoltage { seq, mv: over })?;
    let t = link.until(Duration::from_millis(50), |t| t.ack == seq)?;
    push(
        "hard_limit",
        t.is_some_and(|(_, t)| {
            i32::from(t.applied_mv) == i32::from(info.hard_limit_mv)
                && t.faults.contains(Faults::CLAMPED)
        }),
        match t {
            Some((_, t)) => format!(
                "{over} mV commanded: {} mV applied (hard limit {} mV), flags {}",
                t.applied_mv,
                info.hard_limit_mv,
                t.faults.names()
            ),
            None => "no telemetry acknowledged the command".into(),
        },
    );
    let seq = link.next_seq();
    link.send(Message::SetVoltage { seq, mv: -over })?;
    let t = link.until(Duration::from_millis(50), |t| t.ack == seq)?;
    push(
        "hard_limit_negative",
        t.is_some_and(|(_, t)| i32::from(t.applied_mv) == -i32::from(info.hard_limit_mv)),
        match t {
            Some((_, t)) => format!("{} mV commanded: {} mV applied", -over, t.applied_mv),
            None => "no telemetry acknowledged the command".into(),
        },
    );

    // Garbage, then a command: resynchronised.
    let junk: Vec<u8> = (0..200u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .chain([0xA5, 0x5A, 0x01])
        .collect();
    link.raw(&junk)?;
    let seq = link.next_seq();
    link.send(Message::SetVoltage { seq, mv: 500 })?;
    let t = link.until(Duration::from_millis(100), |t| t.ack == seq)?;
    push(
        "resync",
        t.is_some_and(|(_, t)| t.applied_mv == 500),
        match t {
            Some((_, t)) => format!(
                "after 203 bytes of garbage a 500 mV command gave {} mV; the drive counts {} bad frames",
                t.applied_mv, t.rx_errors
            ),
            None => "the command after the garbage was not acknowledged within 100 ms".into(),
        },
    );

    // Another version.
    let mut f = [0u8; MAX_FRAME];
    let seq = link.next_seq();
    let n = Message::Heartbeat { seq }.encode_version(2, &mut f);
    link.errors.clear();
    link.raw(&f[..n])?;
    let sent = Instant::now();
    while sent.elapsed() < Duration::from_millis(50) && link.errors.is_empty() {
        let _ = link.next(Duration::from_millis(5))?;
    }
    let answered = link
        .errors
        .iter()
        .any(|&(_, c, d)| c == ErrorCode::Version && d == 2);
    push(
        "version_mismatch",
        answered,
        if answered {
            "a version-2 frame was answered with ERROR(VERSION, 2)".into()
        } else {
            "no ERROR(VERSION) within 50 ms".into()
        },
    );

    // Watchdog: command, then silence.
    let seq = link.next_seq();
    link.send(Message::SetVoltage { seq, mv: 1000 })?;
    let commanded = Instant::now();
    let _ = link.until(Duration::from_millis(50), |t| {
        t.ack == seq && t.applied_mv == 1000
    })?;
    let wd = Duration::from_millis(u64::from(info.watchdog_ms));
    let tick = Duration::from_secs_f64(1.0 / f64::from(info.telemetry_hz.max(1)));
    let trip = link.until(wd * 3, |t| {
        t.applied_mv == 0 && t.faults.contains(Faults::WATCHDOG)
    })?;
    let trip_ms = trip.map(|(at, _)| at.duration_since(commanded).as_secs_f64() * 1e3);
    let allowed_ms = (wd + 2 * tick).as_secs_f64() * 1e3 + 5.0;
    push(
        "watchdog",
        trip_ms.is_some_and(|ms| ms >= 0.9 * wd.as_secs_f64() * 1e3 && ms <= allowed_ms),
        match trip_ms {
            Some(ms) => format!(
                "0 V with WATCHDOG {ms:.1} ms after the last command (watchdog {} ms; allowed ≤ {allowed_ms:.0} ms incl. 5 ms for the host)",
                info.watchdog_ms
            ),
            None => format!("no watchdog trip within {} ms", 3 * info.watchdog_ms),
        },
    );
    Ok(Report {
        info,
        telemetry_hz: host_hz,
        watchdog_trip_ms: trip_ms,
        checks,
    })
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
    use crate::emulator::{Emulator, EmulatorConfig};

    /// The emulator passes its own conformance checks, over a real pseudo-terminal.
    #[test]
    fn emulator_conforms() {
        let (emulator, video) = Emulator::spawn(EmulatorConfig::default()).unwrap();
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
        for c in &report.checks {
            assert!(c.passed, "{}: {}", c.name, c.detail);
        }
        assert!(report.watchdog_trip_ms.unwrap() <= 103.0, "{report:?}");
    }
}
