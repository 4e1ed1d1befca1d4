//! The drive: the [`Drive`] trait, the serial link that implements it ([`SerialDrive`], for the
//! firmware and for the emulator alike), and the host's safety layer ([`SafeDrive`]).
//!
//! Safety has three layers, each enough on its own to keep the strip under its rating:
//! 1. the controller's own [`ipmc_plant::Limit`];
//! 2. [`SafeDrive`], which clamps every command to the configured limit, refuses a limit above
//!    ±3 V unless the strip's own rating is named ([`StripRating`]), and sends 0 V on a
//!    non-finite command;
//! 3. the drive's clamp to its hard limit and its 100 ms watchdog ([`crate::device`]);
//!
//! and under them the board itself, whose stage cannot exceed the strip's rating and is off
//! unless the drive keeps it on (`hardware/`, `docs/rig-safety.md`).
//!
//! The host converts the drive's readings with the drive's own calibration (its `CALIBRATION`
//! message), never with constants of its own.

use crate::protocol::{
    ACCEPT_DEFAULTS, CalValues, Calibration, Decoder, ErrorCode, Faults, HOST_IDLE_RESCAN, Info,
    MAX_FRAME, Message, Telemetry,
};
use crate::{Error, Result};
use std::io::{Read, Write};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::thread;
use std::time::{Duration, Instant};

/// The highest voltage a command may have without a named strip rating (V).
pub const DEFAULT_MAX_V: f64 = 3.0;

/// A telemetry sample with the host's arrival time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// What the drive sent.
    pub telemetry: Telemetry,
    /// When the host decoded it (monotonic).
    pub arrival: Instant,
}

impl Reading {
    /// The applied voltage (V).
    pub fn applied_v(&self) -> f64 {
        f64::from(self.telemetry.applied_mv) * 1e-3
    }

    /// The voltage on the strip's terminals, read back (V).
    pub fn measured_v(&self) -> f64 {
        f64::from(self.telemetry.measured_mv) * 1e-3
    }

    /// The strip current (mA).
    pub fn current_ma(&self) -> f64 {
        f64::from(self.telemetry.current_ua) * 1e-3
    }
}

/// A drive: commands a voltage, streams back what it applied, the current and the laser.
pub trait Drive {
    /// What the drive said about itself when connected (or last asked).
    fn info(&self) -> Info;

    /// The drive's calibration, as it reported it with its `INFO` (whose board id it
    /// carries).
    fn calibration(&self) -> Calibration;

    /// Commands `u_v` volts (rounded to mV) and returns the command's sequence number.
    ///
    /// # Errors
    /// A link failure.
    fn command(&mut self, u_v: f64) -> Result<u16>;

    /// Keeps the present voltage (feeds the watchdog).
    ///
    /// # Errors
    /// A link failure.
    fn heartbeat(&mut self) -> Result<()>;

    /// Clears the drive's latched faults (arms it); `accept_defaults` arms an uncalibrated
    /// drive on its design values.
    ///
    /// # Errors
    /// A link failure.
    fn clear_faults(&mut self, accept_defaults: bool) -> Result<u16>;

    /// Stores `values` as the drive's calibration (`SET_CALIBRATION`; the drive refuses it
    /// while armed). [`Drive::calibration`] changes when the drive's answer arrives.
    ///
    /// # Errors
    /// A link failure.
    fn set_calibration(&mut self, values: CalValues) -> Result<u16>;

    /// Asks for `INFO` and `CALIBRATION` again ([`Drive::info`] and [`Drive::calibration`]
    /// change when they arrive, while readings are taken).
    ///
    /// # Errors
    /// A link failure.
    fn request_info(&mut self) -> Result<()>;

    /// The type of the last command the drive refused (`ERROR(REFUSED)`), taken once.
    fn take_refusal(&mut self) -> Option<u8> {
        None
    }

    /// How many `INFO` messages have arrived (so a caller of [`Drive::request_info`] can tell
    /// a fresh one from the last).
    fn infos_received(&self) -> u64 {
        0
    }

    /// The next telemetry sample, waiting at most `timeout`; `None` when none came.
    ///
    /// # Errors
    /// A link failure or a protocol error reported by the reader.
    fn next_reading(&mut self, timeout: Duration) -> Result<Option<Reading>>;
}

/// What the reader thread hands over.
enum Inbound {
    Reading(Reading),
    Info(Info),
    Calibration(Calibration),
    Refused(u8),
    Failed(Error),
}

/// The drive on a serial link (a USB serial board, a UART, a pseudo-terminal, or any pair of
/// byte streams). A thread reads and decodes; commands are written on the caller's thread.
pub struct SerialDrive {
    writer: Box<dyn Write + Send>,
    inbound: Receiver<Inbound>,
    info: Info,
    infos: u64,
    calibration: Option<Calibration>,
    refused: Option<u8>,
    seq: u16,
    frame: [u8; MAX_FRAME],
    name: String,
    overflow: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

/// How long [`SerialDrive::connect`] waits for the drive's `INFO`.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(3);

impl SerialDrive {
    /// Opens the serial port at `path` (waiting up to `wait` for it to appear, e.g. an
    /// emulator's link) at `baud` and asks for `INFO`; the drive stays disarmed until [`arm`].
    ///
    /// # Errors
    /// [`Error::Link`] if the port cannot be opened or the drive does not answer;
    /// [`Error::Protocol`] on a version mismatch.
    pub fn open(path: &str, baud: u32, wait: Duration) -> Result<Self> {
        let (reader, writer) = open_port(path, baud, wait)?;
        Self::connect(reader, writer, path)
    }

    /// Connects over any pair of byte streams: asks for `INFO` (again every 100 ms, up to
    /// [`CONNECT_TIMEOUT`]). The drive stays disarmed until [`arm`].
    ///
    /// # Errors
    /// As [`SerialDrive::open`].
    pub fn connect(
        reader: impl Read + Send + 'static,
        writer: impl Write + Send + 'static,
        name: &str,
    ) -> Result<Self> {
        let (tx, rx) = mpsc::sync_channel(8192);
        let overflow = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let dropped = overflow.clone();
        let thread_name = name.to_owned();
        thread::Builder::new()
            .name("ipmc-rig-link".into())
            .spawn(move || read_link(reader, tx, dropped, thread_name))
            .map_err(|e| Error::Link {
                what: format!("cannot start the link reader: {e}"),
            })?;
        let mut drive = Self {
            writer: Box::new(writer),
            inbound: rx,
            info: Info::default(),
            infos: 0,
            calibration: None,
            refused: None,
            seq: 0,
            frame: [0; MAX_FRAME],
            name: name.to_owned(),
            overflow,
        };
        let start = Instant::now();
        let mut info = None;
        let (info, calibration) = 'ask: loop {
            drive.send(Message::GetInfo)?;
            let asked = Instant::now();
            while asked.elapsed() < Duration::from_millis(100) {
                match drive.inbound.recv_timeout(Duration::from_millis(10)) {
                    Ok(Inbound::Info(i)) => info = Some(i),
                    Ok(Inbound::Calibration(c)) => {
                        if let Some(i) = info {
                            break 'ask (i, c);
                        }
                    }
                    Ok(Inbound::Failed(e)) => return Err(e),
                    Ok(Inbound::Reading(_) | Inbound::Refused(_))
                    | Err(RecvTimeoutError::Timeout) => {}
                    Err(RecvTimeoutError::Disconnected) => {
                        return Err(Error::Link {
                            what: format!("{name}: the link closed while connecting"),
                        });
                    }
                }
            }
            if start.elapsed() > CONNECT_TIMEOUT {
                return Err(Error::Link {
                    what: format!(
                        "{name}: no INFO and CALIBRATION from the drive within {} s (is it an ipmc drive at the right baud rate?)",
                        CONNECT_TIMEOUT.as_secs()
                    ),
                });
            }
        };
        if info.hard_limit_mv == 0 || info.telemetry_hz == 0 {
            return Err(Error::Protocol {
                what: format!(
                    "{name}: the drive reports a hard limit of {} mV and {} Hz telemetry",
                    info.hard_limit_mv, info.telemetry_hz
                ),
            });
        }
        drive.info = info;
        let mut calibration = calibration;
        calibration.values.board_id = info.board_id;
        drive.calibration = Some(calibration);
        Ok(drive)
    }

    fn send(&mut self, m: Message) -> Result<()> {
        let n = m.encode(&mut self.frame);
        self.writer
            .write_all(&self.frame[..n])
            .and_then(|()| self.writer.flush())
            .map_err(|e| Error::Link {
                what: format!("{}: write failed: {e}", self.name),
            })
    }

    /// Telemetry samples dropped because the caller did not read them in time.
    pub fn overflowed(&self) -> u64 {
        self.overflow.load(std::sync::atomic::Ordering::Relaxed)
    }
}

impl Drive for SerialDrive {
    fn info(&self) -> Info {
        self.info
    }

    fn calibration(&self) -> Calibration {
        self.calibration
            .expect("connect() returns only after CALIBRATION")
    }

    fn request_info(&mut self) -> Result<()> {
        self.send(Message::GetInfo)
    }

    fn set_calibration(&mut self, values: CalValues) -> Result<u16> {
        self.seq = self.seq.wrapping_add(1);
        let seq = self.seq;
        self.send(Message::SetCalibration { seq, values })?;
        Ok(seq)
    }

    fn take_refusal(&mut self) -> Option<u8> {
        self.refused.take()
    }

    fn infos_received(&self) -> u64 {
        self.infos
    }

    fn command(&mut self, u_v: f64) -> Result<u16> {
        self.seq = self.seq.wrapping_add(1);
        let mv = (u_v * 1e3)
            .round()
            .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16;
        let seq = self.seq;
        self.send(Message::SetVoltage { seq, mv })?;
        Ok(seq)
    }

    fn heartbeat(&mut self) -> Result<()> {
        self.seq = self.seq.wrapping_add(1);
        let seq = self.seq;
        self.send(Message::Heartbeat { seq })
    }

    fn clear_faults(&mut self, accept_defaults: bool) -> Result<u16> {
        self.seq = self.seq.wrapping_add(1);
        let seq = self.seq;
        let flags = if accept_defaults { ACCEPT_DEFAULTS } else { 0 };
        self.send(Message::ClearFaults { seq, flags })?;
        Ok(seq)
    }

    fn next_reading(&mut self, timeout: Duration) -> Result<Option<Reading>> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.inbound.recv_timeout(left) {
                Ok(Inbound::Reading(r)) => return Ok(Some(r)),
                Ok(Inbound::Info(i)) => {
                    self.info = i;
                    self.infos += 1;
                    if let Some(c) = &mut self.calibration {
                        c.values.board_id = i.board_id;
                    }
                }
                // CALIBRATION leaves the board id to INFO.
                Ok(Inbound::Calibration(mut c)) => {
                    c.values.board_id = self.info.board_id;
                    self.calibration = Some(c);
                }
                Ok(Inbound::Refused(ty)) => self.refused = Some(ty),
                Ok(Inbound::Failed(e)) => return Err(e),
                Err(RecvTimeoutError::Timeout) => return Ok(None),
                Err(RecvTimeoutError::Disconnected) => {
                    return Err(Error::Link {
                        what: format!("{}: the link closed", self.name),
                    });
                }
            }
        }
    }
}

/// Opens the serial port at `path` at `baud` (8N1, no flow control), waiting up to `wait` for
/// it to appear; returns its reading and writing halves. A read that finds the line idle for
/// [`HOST_IDLE_RESCAN`] fails with [`std::io::ErrorKind::TimedOut`] (the decoder's cue to
/// rescan what it holds).
///
/// # Errors
/// [`Error::Link`] when it cannot be opened.
pub fn open_port(
    path: &str,
    baud: u32,
    wait: Duration,
) -> Result<(impl Read + Send + 'static, impl Write + Send + 'static)> {
    let start = Instant::now();
    let port = loop {
        match serialport::new(path, baud).timeout(HOST_IDLE_RESCAN).open() {
            Ok(p) => break p,
            Err(_) if start.elapsed() < wait => thread::sleep(Duration::from_millis(20)),
            Err(e) => {
                return Err(Error::Link {
                    what: format!("cannot open serial port {path}: {e}"),
                });
            }
        }
    };
    let writer = port.try_clone().map_err(|e| Error::Link {
        what: format!("{path}: {e}"),
    })?;
    Ok((PortReader(port), writer))
}

/// A serial port as a reader.
struct PortReader(Box<dyn serialport::SerialPort>);

impl Read for PortReader {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.0.read(buf)
    }
}

/// The link reader: decodes frames and hands telemetry over; ends on a link or protocol error.
/// A read that times out is the line going idle: what the decoder holds is rescanned.
fn read_link(
    mut reader: impl Read,
    tx: SyncSender<Inbound>,
    overflow: std::sync::Arc<std::sync::atomic::AtomicU64>,
    name: String,
) {
    let mut decoder = Decoder::new();
    let mut buf = [0u8; 512];
    loop {
        let n = match reader.read(&mut buf) {
            Ok(0) => {
                let _ = tx.send(Inbound::Failed(Error::Link {
                    what: format!("{name}: the drive closed the link"),
                }));
                return;
            }
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock
                ) =>
            {
                0
            }
            Err(e) => {
                let _ = tx.send(Inbound::Failed(Error::Link {
                    what: format!("{name}: read failed: {e}"),
                }));
                return;
            }
        };
        let arrival = Instant::now();
        let mut handle = |m: std::result::Result<Message, crate::protocol::DecodeError>| {
            let item = match m {
                Ok(Message::Telemetry(telemetry)) => {
                    Inbound::Reading(Reading { telemetry, arrival })
                }
                Ok(Message::Info(i)) => Inbound::Info(i),
                Ok(Message::Calibration(c)) => Inbound::Calibration(c),
                Ok(Message::Error {
                    code: ErrorCode::Refused,
                    detail,
                }) => Inbound::Refused(detail),
                Ok(Message::Error { code, detail }) => Inbound::Failed(Error::Protocol {
                    what: format!("{name}: the drive rejected a frame: {code:?} ({detail})"),
                }),
                Ok(other) => Inbound::Failed(Error::Protocol {
                    what: format!(
                        "{name}: the drive sent a host message (type 0x{:02X})",
                        other.type_code()
                    ),
                }),
                Err(e) => Inbound::Failed(Error::Protocol {
                    what: format!("{name}: {e}"),
                }),
            };
            let fatal = matches!(item, Inbound::Failed(_));
            match tx.try_send(item) {
                Ok(()) => {}
                Err(TrySendError::Full(_)) => {
                    overflow.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
                Err(TrySendError::Disconnected(_)) => return false,
            }
            !fatal
        };
        let go_on = if n == 0 {
            // Nothing for HOST_IDLE_RESCAN: a held candidate will not complete.
            decoder.idle().all(&mut handle)
        } else {
            decoder.feed(&buf[..n]).all(&mut handle)
        };
        if !go_on {
            return;
        }
    }
}

/// How long [`arm`] waits for the stage to come on.
pub const ARM_TIMEOUT: Duration = Duration::from_secs(5);

/// Arms `drive` (`CLEAR_FAULTS`) and waits up to [`ARM_TIMEOUT`] for telemetry that
/// acknowledges it with no latched fault and `STAGE_ON` (the drive enables its stage only once
/// the read-back shows 0 V, so a strip still charged from an earlier run takes a moment).
/// `CLEAR_FAULTS` refused while the drive measures its zeros after a reset is sent again.
/// `accept_defaults` arms a drive without a calibration on its design values.
///
/// # Errors
/// [`Error::Safety`] for an uncalibrated drive without `accept_defaults`; [`Error::Link`] when
/// the drive does not arm (a fault that persists, no telemetry).
pub fn arm<D: Drive + ?Sized>(drive: &mut D, accept_defaults: bool) -> Result<()> {
    let asked = Instant::now();
    let mut seq = drive.clear_faults(accept_defaults)?;
    let mut last = None;
    let mut fed = Instant::now();
    while asked.elapsed() < ARM_TIMEOUT {
        if drive.take_refusal() == Some(0x04) {
            thread::sleep(Duration::from_millis(10));
            seq = drive.clear_faults(accept_defaults)?;
            fed = Instant::now();
        }
        // The drive arms once the read-back shows 0 V; its watchdog runs meanwhile.
        if fed.elapsed() >= Duration::from_millis(20) {
            drive.heartbeat()?;
            fed = Instant::now();
        }
        let Some(r) = drive.next_reading(Duration::from_millis(20))? else {
            continue;
        };
        // Acknowledged: CLEAR_FAULTS, or a heartbeat after it.
        if r.telemetry.ack.wrapping_sub(seq) >= 0x8000 {
            continue;
        }
        let latched = r.telemetry.faults.latched();
        if latched == Faults::UNCALIBRATED {
            return Err(Error::Safety {
                what: "the drive has no valid calibration: run `ipmc rig calibrate --dummy-ohm R` with a dummy resistor (docs/rig-bringup.md), or accept the design's values with --accept-default-calibration".into(),
            });
        }
        if latched == Faults::default() && r.telemetry.faults.contains(Faults::STAGE_ON) {
            return Ok(());
        }
        last = Some(r.telemetry);
    }
    Err(Error::Link {
        what: match last {
            Some(t) if t.faults.latched() != Faults::default() => {
                format!(
                    "the drive did not arm: it still reports {}",
                    t.faults.names()
                )
            }
            Some(t) => format!(
                "the drive's stage did not come on within {} s: the read-back shows {} mV (it enables at |V| < 50 mV: a strip still charged?)",
                ARM_TIMEOUT.as_secs(),
                t.measured_mv
            ),
            None => format!(
                "no telemetry acknowledged CLEAR_FAULTS within {} s",
                ARM_TIMEOUT.as_secs()
            ),
        },
    })
}

/// The strip's own voltage rating, which allows a limit above ±3 V.
///
/// Made by [`StripRating::new`], which checks it: a rating that exists is valid.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct StripRating {
    max_v: f64,
}

impl StripRating {
    /// The rating `max_v`: the highest |voltage| the strip's maker allows (V).
    ///
    /// # Errors
    /// [`Error::Safety`] naming `max_v` when it is not a finite value > 0.
    pub fn new(max_v: f64) -> Result<Self> {
        if !(max_v.is_finite() && max_v > 0.0) {
            return Err(Error::Safety {
                what: format!("strip rating {max_v} V: expected a finite value > 0"),
            });
        }
        Ok(Self { max_v })
    }

    /// The highest |voltage| the strip's maker allows (V).
    pub fn max_v(&self) -> f64 {
        self.max_v
    }
}

/// The host's rule for a drive limit: finite and > 0, at most ±3 V unless the strip's own
/// `rating` is named, and never above it.
///
/// # Errors
/// [`Error::Safety`] naming the limit and the rule.
pub fn check_limit(limit_v: f64, rating: Option<StripRating>) -> Result<()> {
    if !(limit_v.is_finite() && limit_v > 0.0) {
        return Err(Error::Safety {
            what: format!("drive limit {limit_v} V: expected a finite value > 0"),
        });
    }
    let max = rating.map_or(DEFAULT_MAX_V, |r| r.max_v);
    if limit_v > max + 1e-12 {
        return Err(Error::Safety {
            what: match rating {
                None => format!(
                    "drive limit {limit_v} V is above ±{DEFAULT_MAX_V} V; name the strip's own rating to allow it"
                ),
                Some(_) => {
                    format!("drive limit {limit_v} V is above the strip's rating ±{max} V")
                }
            },
        });
    }
    Ok(())
}

/// The host's safety layer around a [`Drive`]: every command clamped to the configured limit,
/// a non-finite command replaced by 0 V and reported.
pub struct SafeDrive<D: Drive> {
    drive: D,
    limit_v: f64,
    accept_defaults: bool,
    last_seq: u16,
    last_v: f64,
    last_sent: Instant,
}

impl<D: Drive> SafeDrive<D> {
    /// Wraps `drive` with a symmetric limit of `limit_v`. Above [`DEFAULT_MAX_V`] it needs the
    /// strip's `rating`, and never exceeds it.
    ///
    /// # Errors
    /// [`Error::Safety`] for a limit that is not finite and > 0, above 3 V without a rating, or
    /// above the rating; a limit above the drive's hard limit is allowed (the drive clamps) but
    /// reported by [`SafeDrive::effective_limit_v`].
    pub fn new(drive: D, limit_v: f64, rating: Option<StripRating>) -> Result<Self> {
        check_limit(limit_v, rating)?;
        Ok(Self {
            drive,
            limit_v,
            accept_defaults: false,
            last_seq: 0,
            last_v: 0.0,
            last_sent: Instant::now(),
        })
    }

    /// The limit commands are clamped to (V): the configured one or the drive's hard limit,
    /// whichever is lower.
    pub fn effective_limit_v(&self) -> f64 {
        self.limit_v
            .min(f64::from(self.drive.info().hard_limit_mv) * 1e-3)
    }

    /// Commands `u_v` clamped to [`SafeDrive::effective_limit_v`]; returns the voltage sent.
    ///
    /// # Errors
    /// [`Error::Safety`] for a non-finite command (0 V is sent first); link errors.
    pub fn command(&mut self, u_v: f64) -> Result<f64> {
        if !u_v.is_finite() {
            self.zero()?;
            return Err(Error::Safety {
                what: format!("the controller commanded {u_v} V; 0 V sent"),
            });
        }
        let lim = self.effective_limit_v();
        let v = u_v.clamp(-lim, lim);
        self.last_seq = self.drive.command(v)?;
        self.last_v = v;
        self.last_sent = Instant::now();
        Ok(v)
    }

    /// Sends a heartbeat when nothing was sent for `every`: the host is alive and watching
    /// (e.g. waiting for a late frame), so the drive keeps its voltage.
    ///
    /// # Errors
    /// Link errors.
    pub fn keep_alive(&mut self, every: Duration) -> Result<()> {
        if self.last_sent.elapsed() >= every {
            self.drive.heartbeat()?;
            self.last_sent = Instant::now();
        }
        Ok(())
    }

    /// Commands 0 V.
    ///
    /// # Errors
    /// Link errors.
    pub fn zero(&mut self) -> Result<()> {
        self.last_seq = self.drive.command(0.0)?;
        self.last_v = 0.0;
        self.last_sent = Instant::now();
        Ok(())
    }

    /// Whether [`SafeDrive::arm`] may arm an uncalibrated drive on its design values
    /// (default false: an uncalibrated drive is refused).
    pub fn accept_default_calibration(&mut self, accept: bool) -> &mut Self {
        self.accept_defaults = accept;
        self
    }

    /// Arms the drive ([`arm`]); [`crate::experiment::run`] does it first.
    ///
    /// # Errors
    /// As [`arm`].
    pub fn arm(&mut self) -> Result<()> {
        arm(&mut self.drive, self.accept_defaults)
    }

    /// The last command's sequence number and voltage.
    pub fn last_command(&self) -> (u16, f64) {
        (self.last_seq, self.last_v)
    }

    /// The drive inside.
    pub fn inner(&mut self) -> &mut D {
        &mut self.drive
    }

    /// Commands 0 V and waits (up to `timeout`) for telemetry that acknowledges it with 0 V
    /// applied; returns that reading, `None` if none came in time.
    ///
    /// # Errors
    /// Link errors.
    pub fn stop(&mut self, timeout: Duration) -> Result<Option<Reading>> {
        self.zero()?;
        let seq = self.last_seq;
        let deadline = Instant::now() + timeout;
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            match self.drive.next_reading(left)? {
                Some(r)
                    if r.telemetry.applied_mv == 0
                        && (r.telemetry.ack == seq
                            || r.telemetry.faults.intersects(Faults::LATCHED)) =>
                {
                    return Ok(Some(r));
                }
                Some(_) => {}
                None => break,
            }
        }
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A drive that records what it is sent.
    #[derive(Default)]
    struct Recording(Vec<f64>);

    impl Drive for Recording {
        fn info(&self) -> Info {
            Info {
                hard_limit_mv: 3000,
                telemetry_hz: 1000,
                ..Info::default()
            }
        }
        fn command(&mut self, u_v: f64) -> Result<u16> {
            self.0.push(u_v);
            Ok(self.0.len() as u16)
        }
        fn heartbeat(&mut self) -> Result<()> {
            Ok(())
        }
        fn calibration(&self) -> Calibration {
            Calibration {
                state: crate::protocol::CalState::Calibrated,
                values: crate::protocol::CalValues::design(3000),
                current_zero_counts: 2048,
                readback_zero_counts: 2048,
            }
        }
        fn clear_faults(&mut self, _: bool) -> Result<u16> {
            Ok(0)
        }
        fn request_info(&mut self) -> Result<()> {
            Ok(())
        }
        fn set_calibration(&mut self, _: crate::protocol::CalValues) -> Result<u16> {
            Ok(0)
        }
        fn next_reading(&mut self, _: Duration) -> Result<Option<Reading>> {
            Ok(None)
        }
    }

    #[test]
    #[allow(clippy::float_cmp)] // clamped values are the limit exactly
    fn the_host_clamps_and_refuses() {
        let mut d = SafeDrive::new(Recording::default(), 2.5, None).unwrap();
        assert_eq!(d.command(4.0).unwrap(), 2.5);
        assert_eq!(d.command(-9.0).unwrap(), -2.5);
        assert_eq!(d.command(1.25).unwrap(), 1.25);
        assert!(matches!(d.command(f64::NAN), Err(Error::Safety { .. })));
        assert!(matches!(
            d.command(f64::INFINITY),
            Err(Error::Safety { .. })
        ));
        // A non-finite command sent 0 V first.
        assert_eq!(d.inner().0, vec![2.5, -2.5, 1.25, 0.0, 0.0]);
        assert!((d.effective_limit_v() - 2.5).abs() < 1e-15);
    }

    #[test]
    fn limits_above_3_v_need_the_strip_rating() {
        assert!(check_limit(3.0, None).is_ok());
        assert!(check_limit(3.0 + 1e-9, None).is_err());
        assert!(check_limit(4.0, Some(StripRating::new(4.5).unwrap())).is_ok());
        assert!(check_limit(5.0, Some(StripRating::new(4.5).unwrap())).is_err());
        assert!(StripRating::new(f64::NAN).is_err());
        assert!(StripRating::new(0.0).is_err());
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(check_limit(bad, None).is_err(), "{bad}");
        }
        // The drive's own hard limit caps what the host may ask for.
        let d = SafeDrive::new(
            Recording::default(),
            4.0,
            Some(StripRating::new(4.0).unwrap()),
        )
        .unwrap();
        assert!((d.effective_limit_v() - 3.0).abs() < 1e-15);
    }
}
