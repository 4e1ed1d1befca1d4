//! The rig's serial protocol, version 2 (`docs/rig-protocol.md` is the specification).
//!
//! A frame is `A5 5A VER TYPE LEN PAYLOAD CRC16`, little-endian, at most [`MAX_FRAME`] bytes.
//! [`Message::encode`] writes one; [`Decoder`] reads a byte stream back into messages,
//! resynchronising after garbage. Before it waits for a payload it checks the header (a known
//! version, and a known type's exact length), so random bytes rarely hold a real frame back;
//! a candidate whose length or CRC is wrong loses its first byte only, so a real frame starting
//! inside it is still found; and [`Decoder::idle`] (the line went quiet, or the stream ended)
//! rescans what is held, which bounds how long a false header can delay a real frame.
//!
//! ```
//! use ipmc_rig::protocol::{Decoder, Message, MAX_FRAME};
//!
//! let mut frame = [0u8; MAX_FRAME];
//! let n = Message::SetVoltage { seq: 1, mv: 1500 }.encode(&mut frame);
//! let mut line = vec![0x00, 0xA5, 0x13]; // garbage first
//! line.extend_from_slice(&frame[..n]);
//! let mut decoder = Decoder::new();
//! let got: Vec<_> = decoder.feed(&line).collect();
//! assert_eq!(got, vec![Ok(Message::SetVoltage { seq: 1, mv: 1500 })]);
//! assert_eq!(decoder.stats().garbage_bytes, 3);
//! ```

/// The two bytes that start every frame.
pub const SYNC: [u8; 2] = [0xA5, 0x5A];
/// The protocol version this crate speaks.
pub const VERSION: u8 = 2;
/// The longest payload (bytes).
pub const MAX_PAYLOAD: usize = 32;
/// The longest frame (bytes): header 5, payload, CRC 2.
pub const MAX_FRAME: usize = 5 + MAX_PAYLOAD + 2;
/// How long the host lets the line be idle with an incomplete candidate before it rescans it
/// (longer than a USB serial bridge's batching, which can split a frame for a few ms).
pub const HOST_IDLE_RESCAN: std::time::Duration = std::time::Duration::from_millis(20);
/// The drive's idle rescan (ms).
pub const DEVICE_IDLE_RESCAN_MS: u64 = 3;

/// CRC-16/CCITT-FALSE (polynomial 0x1021, initial 0xFFFF, no reflection, no final XOR).
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in bytes {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// Fault flags of [`Telemetry::faults`]; latched ones switch the stage off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct Faults(pub u16);

impl Faults {
    /// No valid command for the watchdog period (latched).
    pub const WATCHDOG: Faults = Faults(1);
    /// The last command asked for more than the hard limit (not latched).
    pub const CLAMPED: Faults = Faults(2);
    /// The current exceeded the drive's trip level (latched).
    pub const OVERCURRENT: Faults = Faults(4);
    /// A bad frame arrived since the last telemetry (not latched).
    pub const RX_ERROR: Faults = Faults(8);
    /// From a reset until the first `CLEAR_FAULTS` (latched).
    pub const RESET: Faults = Faults(16);
    /// The DAC or the stage does not do what was written: the read-back disagrees (latched).
    pub const DAC: Faults = Faults(32);
    /// A current, read-back or laser sample was invalid, or the boot zeros out of range
    /// (latched).
    pub const SENSE: Faults = Faults(64);
    /// No valid calibration, and the host has not accepted the defaults (latched).
    pub const UNCALIBRATED: Faults = Faults(128);
    /// Status, not a fault: the stage's enable is driven and the stage has settled.
    pub const STAGE_ON: Faults = Faults(256);
    /// The latched flags.
    pub const LATCHED: Faults = Faults(1 | 4 | 16 | 32 | 64 | 128);

    const NAMES: [(Faults, &'static str); 9] = [
        (Faults::WATCHDOG, "watchdog"),
        (Faults::CLAMPED, "clamped"),
        (Faults::OVERCURRENT, "overcurrent"),
        (Faults::RX_ERROR, "rx_error"),
        (Faults::RESET, "reset"),
        (Faults::DAC, "dac"),
        (Faults::SENSE, "sense"),
        (Faults::UNCALIBRATED, "uncalibrated"),
        (Faults::STAGE_ON, "stage_on"),
    ];

    /// Whether every flag of `other` is set.
    pub fn contains(self, other: Faults) -> bool {
        self.0 & other.0 == other.0
    }

    /// Whether any flag of `other` is set.
    pub fn intersects(self, other: Faults) -> bool {
        self.0 & other.0 != 0
    }

    /// The latched flags that are set.
    pub fn latched(self) -> Faults {
        Faults(self.0 & Faults::LATCHED.0)
    }

    /// These flags without those of `other`.
    pub fn without(self, other: Faults) -> Faults {
        Faults(self.0 & !other.0)
    }

    /// The names of the set flags, joined by `|` (empty for none).
    pub fn names(self) -> String {
        let mut out = String::new();
        for (flag, name) in Self::NAMES {
            if self.intersects(flag) {
                if !out.is_empty() {
                    out.push('|');
                }
                out.push_str(name);
            }
        }
        out
    }
}

impl std::ops::BitOr for Faults {
    type Output = Faults;
    fn bitor(self, rhs: Faults) -> Faults {
        Faults(self.0 | rhs.0)
    }
}

/// Why the drive last reset: the MCU's reset flags (`MCUSR`) as it kept them at boot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct ResetCause(pub u8);

impl ResetCause {
    /// Power-on.
    pub const POWER_ON: ResetCause = ResetCause(1);
    /// The reset pin (a button, the programmer, the USB bridge's DTR).
    pub const EXTERNAL: ResetCause = ResetCause(2);
    /// The supply fell below the brown-out level.
    pub const BROWN_OUT: ResetCause = ResetCause(4);
    /// The hardware watchdog: a tick did not finish in time.
    pub const WATCHDOG: ResetCause = ResetCause(8);

    /// The causes' names joined by `|` (`unknown` for none).
    pub fn names(self) -> String {
        let names: Vec<&str> = [
            (Self::POWER_ON, "power-on"),
            (Self::EXTERNAL, "external"),
            (Self::BROWN_OUT, "brown-out"),
            (Self::WATCHDOG, "watchdog"),
        ]
        .iter()
        .filter(|(c, _)| self.0 & c.0 != 0)
        .map(|&(_, n)| n)
        .collect();
        if names.is_empty() {
            "unknown".into()
        } else {
            names.join("|")
        }
    }
}

/// One telemetry sample from the drive (every telemetry period, 1 kHz).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Telemetry {
    /// Telemetry counter (wrapping).
    pub seq: u16,
    /// Device clock, µs since reset (wrapping).
    pub t_us: u32,
    /// `seq` of the last host command accepted.
    pub ack: u16,
    /// The last `SET_VOLTAGE`, before clamping (mV).
    pub commanded_mv: i16,
    /// The voltage the DAC is set to, by the calibration, after clamp, faults and watchdog (mV).
    pub applied_mv: i16,
    /// The voltage on the strip's terminals, read back by the ADC (mV).
    pub measured_mv: i16,
    /// The strip current (µA).
    pub current_ua: i32,
    /// The laser's analog input (raw ADC counts).
    pub laser_adc: u16,
    /// The DAC word last written (12 bits).
    pub dac_code: u16,
    /// Fault flags.
    pub faults: Faults,
    /// Bad frames received since reset (saturating).
    pub rx_errors: u8,
}

/// What the drive says about itself, in answer to `GET_INFO`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Info {
    /// Firmware major version.
    pub fw_major: u8,
    /// Firmware minor version.
    pub fw_minor: u8,
    /// The board's identity, from its calibration (0: never set).
    pub board_id: u32,
    /// Why the drive last reset.
    pub reset_cause: ResetCause,
    /// The calibration's state.
    pub cal_state: CalState,
    /// The strip rating the board's resistors are built for: |V_out| ≤ this by construction
    /// (mV).
    pub rating_mv: u16,
    /// The limit on |applied voltage|: the rating or the stage's calibrated reach (mV).
    pub hard_limit_mv: u16,
    /// Silence after which the drive switches the stage off and latches `WATCHDOG` (ms).
    pub watchdog_ms: u16,
    /// The MCU's hardware watchdog period (ms).
    pub hw_watchdog_ms: u8,
    /// Telemetry samples per second.
    pub telemetry_hz: u16,
    /// DAC resolution (bits).
    pub dac_bits: u8,
    /// ADC resolution (bits).
    pub adc_bits: u8,
    /// `laser_adc` at the top of the laser's range.
    pub laser_full_scale: u16,
    /// The overcurrent trip level (mA).
    pub overcurrent_ma: u16,
    /// The MCU's supply, measured through its bandgap at boot (mV).
    pub avcc_mv: u16,
}

/// The state of a drive's calibration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
#[non_exhaustive]
pub enum CalState {
    /// No valid calibration: the design's defaults, refused until the host accepts them.
    #[default]
    Defaults,
    /// A calibration stored in EEPROM with a good CRC.
    Calibrated,
    /// The defaults, accepted by the host (`CLEAR_FAULTS` with `ACCEPT_DEFAULTS`) until the
    /// next reset.
    DefaultsAccepted,
    /// A state this version does not know.
    Other(u8),
}

impl CalState {
    fn to_u8(self) -> u8 {
        match self {
            CalState::Defaults => 0,
            CalState::Calibrated => 1,
            CalState::DefaultsAccepted => 2,
            CalState::Other(c) => c,
        }
    }

    fn from_u8(c: u8) -> Self {
        match c {
            0 => CalState::Defaults,
            1 => CalState::Calibrated,
            2 => CalState::DefaultsAccepted,
            c => CalState::Other(c),
        }
    }

    /// `defaults`, `calibrated`, `defaults-accepted` or `state N`.
    pub fn name(self) -> String {
        match self {
            CalState::Defaults => "defaults".into(),
            CalState::Calibrated => "calibrated".into(),
            CalState::DefaultsAccepted => "defaults-accepted".into(),
            CalState::Other(c) => format!("state {c}"),
        }
    }
}

/// The values a calibration stores (`SET_CALIBRATION`; the stored part of `CALIBRATION`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CalValues {
    /// The board's identity (any number the lab chooses; 0: unset).
    pub board_id: u32,
    /// V_out = `dac_offset_mv` + `dac_fs_mv` · (code − 2048) / 2048.
    pub dac_fs_mv: u16,
    /// See `dac_fs_mv`.
    pub dac_offset_mv: i16,
    /// current_ua = (counts − current zero) · this / 1000.
    pub current_na_per_count: u32,
    /// The laser's reading at 0 counts (µm).
    pub laser_min_um: i32,
    /// The laser's range: full-scale counts read `laser_min_um` + this (µm).
    pub laser_span_um: u32,
}

impl CalValues {
    /// The design's values for a board built for `rating_mv` (3000 for a 3 V strip): full
    /// scale 0.98 of the rating, no offset, 1 mA per count, a ±10 mm laser.
    pub fn design(rating_mv: u16) -> Self {
        Self {
            board_id: 0,
            dac_fs_mv: (u32::from(rating_mv) * 98 / 100) as u16,
            dac_offset_mv: 0,
            current_na_per_count: 1_000_000,
            laser_min_um: -10_000,
            laser_span_um: 20_000,
        }
    }

    /// Whether a drive built for `rating_mv` accepts these values (the ranges of
    /// docs/rig-protocol.md): full scale within ±10 % of the design's, |offset| ≤ 100 mV,
    /// current scale within ±10 % of 1 mA per count, |laser min| ≤ 100 mm, span 1–200 mm.
    pub fn in_range(&self, rating_mv: u16) -> bool {
        let fs = i64::from(Self::design(rating_mv).dac_fs_mv);
        let dfs = i64::from(self.dac_fs_mv) - fs;
        10 * dfs.abs() <= fs
            && self.dac_offset_mv.unsigned_abs() <= 100
            && (900_000..=1_100_000).contains(&self.current_na_per_count)
            && self.laser_min_um.unsigned_abs() <= 100_000
            && (1_000..=200_000).contains(&self.laser_span_um)
    }

    /// The laser's reading for `counts` of `full_scale` (mm).
    pub fn laser_mm(&self, counts: u16, full_scale: u16) -> f64 {
        (f64::from(self.laser_min_um)
            + f64::from(self.laser_span_um) * f64::from(counts) / f64::from(full_scale.max(1)))
            * 1e-3
    }
}

/// The drive's calibration as it reports it (`CALIBRATION`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Calibration {
    /// Where the values come from.
    pub state: CalState,
    /// The values in use (the design's defaults unless calibrated).
    pub values: CalValues,
    /// The current channel's zero, measured at boot while disarmed (counts).
    pub current_zero_counts: u16,
    /// The read-back channel's zero, measured at boot while disarmed (counts).
    pub readback_zero_counts: u16,
}

/// The `ERROR` message's codes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ErrorCode {
    /// A frame of another protocol version (detail: its version).
    Version,
    /// An unknown message type (detail: the type).
    UnknownType,
    /// A payload length that does not match the type (detail: the type; version 1 only).
    BadLength,
    /// A command refused in the drive's present state, or with values out of range (detail:
    /// the type).
    Refused,
    /// A code this version does not know.
    Other(u8),
}

impl ErrorCode {
    fn to_u8(self) -> u8 {
        match self {
            ErrorCode::Version => 1,
            ErrorCode::UnknownType => 2,
            ErrorCode::BadLength => 3,
            ErrorCode::Refused => 4,
            ErrorCode::Other(c) => c,
        }
    }

    fn from_u8(c: u8) -> Self {
        match c {
            1 => ErrorCode::Version,
            2 => ErrorCode::UnknownType,
            3 => ErrorCode::BadLength,
            4 => ErrorCode::Refused,
            c => ErrorCode::Other(c),
        }
    }
}

/// `CLEAR_FAULTS`' flag: arm on the default calibration until the next reset.
pub const ACCEPT_DEFAULTS: u8 = 1;

/// A message of either direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Message {
    /// Host → drive: drive the strip at `mv` millivolts.
    SetVoltage {
        /// Command counter.
        seq: u16,
        /// Millivolts.
        mv: i16,
    },
    /// Host → drive: keep the present voltage (feeds the watchdog).
    Heartbeat {
        /// Command counter.
        seq: u16,
    },
    /// Host → drive: ask for [`Message::Info`] (and [`Message::Calibration`] after it).
    GetInfo,
    /// Host → drive: clear the latched faults and arm.
    ClearFaults {
        /// Command counter.
        seq: u16,
        /// [`ACCEPT_DEFAULTS`] or 0.
        flags: u8,
    },
    /// Host → drive: store a calibration (only while disarmed).
    SetCalibration {
        /// Command counter.
        seq: u16,
        /// What to store.
        values: CalValues,
    },
    /// Drive → host: a telemetry sample.
    Telemetry(Telemetry),
    /// Drive → host: the drive's identity, limits and state.
    Info(Info),
    /// Drive → host: the calibration in use.
    Calibration(Calibration),
    /// Drive → host: a frame was rejected.
    Error {
        /// Why.
        code: ErrorCode,
        /// The version or type concerned.
        detail: u8,
    },
}

/// Why a frame with a valid CRC was not a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// Another protocol version.
    #[error("{}", version_words(*got))]
    Version {
        /// The frame's version.
        got: u8,
    },
    /// An unknown message type.
    #[error("unknown message type 0x{0:02X}")]
    UnknownType(u8),
    /// A payload length that does not match the type.
    #[error("message type 0x{ty:02X} with a {len}-byte payload")]
    BadLength {
        /// The type.
        ty: u8,
        /// The length received.
        len: u8,
    },
}

fn version_words(got: u8) -> String {
    if got == 1 {
        format!(
            "the drive speaks protocol version 1 (the reference drive v1 firmware); this host needs version {VERSION}: build and flash firmware/ (docs/rig-bringup.md)"
        )
    } else {
        format!("protocol version {got} (this program speaks version {VERSION})")
    }
}

impl DecodeError {
    /// The `ERROR` message a drive answers this with.
    pub fn reply(self) -> Message {
        let (code, detail) = match self {
            DecodeError::Version { got } => (ErrorCode::Version, got),
            DecodeError::UnknownType(ty) => (ErrorCode::UnknownType, ty),
            DecodeError::BadLength { ty, .. } => (ErrorCode::BadLength, ty),
        };
        Message::Error { code, detail }
    }
}

/// A little-endian payload writer over a fixed buffer.
struct Put<'a> {
    buf: &'a mut [u8],
    n: usize,
}

impl Put<'_> {
    fn bytes(&mut self, b: &[u8]) {
        self.buf[self.n..self.n + b.len()].copy_from_slice(b);
        self.n += b.len();
    }
}

/// A little-endian payload reader (lengths are checked before reading).
struct Get<'a>(&'a [u8]);

impl Get<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let (head, rest) = self.0.split_at(N);
        self.0 = rest;
        head.try_into().expect("split_at(N) gives N bytes")
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.take())
    }
    fn i16(&mut self) -> i16 {
        i16::from_le_bytes(self.take())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn i32(&mut self) -> i32 {
        i32::from_le_bytes(self.take())
    }
}

fn put_values(p: &mut Put<'_>, v: &CalValues, with_id: bool) {
    if with_id {
        p.bytes(&v.board_id.to_le_bytes());
    }
    p.bytes(&v.dac_fs_mv.to_le_bytes());
    p.bytes(&v.dac_offset_mv.to_le_bytes());
    p.bytes(&v.current_na_per_count.to_le_bytes());
    p.bytes(&v.laser_min_um.to_le_bytes());
    p.bytes(&v.laser_span_um.to_le_bytes());
}

fn get_values(g: &mut Get<'_>, board_id: Option<u32>) -> CalValues {
    let board_id = board_id.unwrap_or_else(|| g.u32());
    CalValues {
        board_id,
        dac_fs_mv: g.u16(),
        dac_offset_mv: g.i16(),
        current_na_per_count: g.u32(),
        laser_min_um: g.i32(),
        laser_span_um: g.u32(),
    }
}

/// The payload length of each type in this version, `None` for an unknown type.
pub fn payload_len(ty: u8) -> Option<usize> {
    Some(match ty {
        0x01 => 4,
        0x02 => 2,
        0x03 => 0,
        0x04 => 3,
        0x05 => 22,
        0x81 | 0x82 => 25,
        0x83 => 21,
        0x8F => 2,
        _ => return None,
    })
}

/// The payload length of each type in version 1 (to recognise, and refuse, a version-1 peer).
fn payload_len_v1(ty: u8) -> Option<usize> {
    Some(match ty {
        0x01 => 4,
        0x02 | 0x04 | 0x8F => 2,
        0x03 => 0,
        0x81 => 20,
        0x82 => 12,
        _ => return None,
    })
}

/// Whether a header `VER TYPE LEN` can start a frame (docs/rig-protocol.md, "Which headers are
/// frame starts"): a receiver waits for a payload only behind such a header.
pub fn is_candidate(ver: u8, ty: u8, len: u8) -> bool {
    let len = usize::from(len);
    len <= MAX_PAYLOAD
        && match ver {
            VERSION => payload_len(ty).is_none_or(|want| want == len),
            1 => payload_len_v1(ty) == Some(len),
            3..=15 => true,
            _ => false,
        }
}

impl Message {
    /// The message's `TYPE` byte.
    pub fn type_code(&self) -> u8 {
        match self {
            Message::SetVoltage { .. } => 0x01,
            Message::Heartbeat { .. } => 0x02,
            Message::GetInfo => 0x03,
            Message::ClearFaults { .. } => 0x04,
            Message::SetCalibration { .. } => 0x05,
            Message::Telemetry(_) => 0x81,
            Message::Info(_) => 0x82,
            Message::Calibration(_) => 0x83,
            Message::Error { .. } => 0x8F,
        }
    }

    /// Writes the frame into `out` and returns its length.
    pub fn encode(&self, out: &mut [u8; MAX_FRAME]) -> usize {
        self.encode_version(VERSION, out)
    }

    /// [`Message::encode`] with another version byte (to test version handling).
    pub fn encode_version(&self, version: u8, out: &mut [u8; MAX_FRAME]) -> usize {
        let mut p = Put {
            buf: &mut out[5..5 + MAX_PAYLOAD],
            n: 0,
        };
        match *self {
            Message::SetVoltage { seq, mv } => {
                p.bytes(&seq.to_le_bytes());
                p.bytes(&mv.to_le_bytes());
            }
            Message::Heartbeat { seq } => p.bytes(&seq.to_le_bytes()),
            Message::ClearFaults { seq, flags } => {
                p.bytes(&seq.to_le_bytes());
                p.bytes(&[flags]);
            }
            Message::SetCalibration { seq, values } => {
                p.bytes(&seq.to_le_bytes());
                put_values(&mut p, &values, true);
            }
            Message::GetInfo => {}
            Message::Telemetry(t) => {
                p.bytes(&t.seq.to_le_bytes());
                p.bytes(&t.t_us.to_le_bytes());
                p.bytes(&t.ack.to_le_bytes());
                p.bytes(&t.commanded_mv.to_le_bytes());
                p.bytes(&t.applied_mv.to_le_bytes());
                p.bytes(&t.measured_mv.to_le_bytes());
                p.bytes(&t.current_ua.to_le_bytes());
                p.bytes(&t.laser_adc.to_le_bytes());
                p.bytes(&t.dac_code.to_le_bytes());
                p.bytes(&t.faults.0.to_le_bytes());
                p.bytes(&[t.rx_errors]);
            }
            Message::Info(i) => {
                p.bytes(&[i.fw_major, i.fw_minor]);
                p.bytes(&i.board_id.to_le_bytes());
                p.bytes(&[i.reset_cause.0, i.cal_state.to_u8()]);
                p.bytes(&i.rating_mv.to_le_bytes());
                p.bytes(&i.hard_limit_mv.to_le_bytes());
                p.bytes(&i.watchdog_ms.to_le_bytes());
                p.bytes(&[i.hw_watchdog_ms]);
                p.bytes(&i.telemetry_hz.to_le_bytes());
                p.bytes(&[i.dac_bits, i.adc_bits]);
                p.bytes(&i.laser_full_scale.to_le_bytes());
                p.bytes(&i.overcurrent_ma.to_le_bytes());
                p.bytes(&i.avcc_mv.to_le_bytes());
            }
            Message::Calibration(c) => {
                p.bytes(&[c.state.to_u8()]);
                put_values(&mut p, &c.values, false);
                p.bytes(&c.current_zero_counts.to_le_bytes());
                p.bytes(&c.readback_zero_counts.to_le_bytes());
            }
            Message::Error { code, detail } => p.bytes(&[code.to_u8(), detail]),
        }
        let len = p.n;
        out[..2].copy_from_slice(&SYNC);
        out[2] = version;
        out[3] = self.type_code();
        out[4] = len as u8;
        let crc = crc16(&out[2..5 + len]);
        out[5 + len..7 + len].copy_from_slice(&crc.to_le_bytes());
        7 + len
    }

    /// The message of a frame with a valid CRC.
    ///
    /// # Errors
    /// A version other than [`VERSION`], an unknown type, a wrong payload length.
    pub fn decode(version: u8, ty: u8, payload: &[u8]) -> Result<Message, DecodeError> {
        if version != VERSION {
            return Err(DecodeError::Version { got: version });
        }
        let want = payload_len(ty).ok_or(DecodeError::UnknownType(ty))?;
        if payload.len() != want {
            return Err(DecodeError::BadLength {
                ty,
                len: payload.len() as u8,
            });
        }
        let mut g = Get(payload);
        Ok(match ty {
            0x01 => Message::SetVoltage {
                seq: g.u16(),
                mv: g.i16(),
            },
            0x02 => Message::Heartbeat { seq: g.u16() },
            0x03 => Message::GetInfo,
            0x04 => Message::ClearFaults {
                seq: g.u16(),
                flags: g.u8(),
            },
            0x05 => Message::SetCalibration {
                seq: g.u16(),
                values: get_values(&mut g, None),
            },
            0x81 => Message::Telemetry(Telemetry {
                seq: g.u16(),
                t_us: g.u32(),
                ack: g.u16(),
                commanded_mv: g.i16(),
                applied_mv: g.i16(),
                measured_mv: g.i16(),
                current_ua: g.i32(),
                laser_adc: g.u16(),
                dac_code: g.u16(),
                faults: Faults(g.u16()),
                rx_errors: g.u8(),
            }),
            0x82 => Message::Info(Info {
                fw_major: g.u8(),
                fw_minor: g.u8(),
                board_id: g.u32(),
                reset_cause: ResetCause(g.u8()),
                cal_state: CalState::from_u8(g.u8()),
                rating_mv: g.u16(),
                hard_limit_mv: g.u16(),
                watchdog_ms: g.u16(),
                hw_watchdog_ms: g.u8(),
                telemetry_hz: g.u16(),
                dac_bits: g.u8(),
                adc_bits: g.u8(),
                laser_full_scale: g.u16(),
                overcurrent_ma: g.u16(),
                avcc_mv: g.u16(),
            }),
            0x83 => {
                let state = CalState::from_u8(g.u8());
                let values = get_values(&mut g, Some(0));
                Message::Calibration(Calibration {
                    state,
                    values,
                    current_zero_counts: g.u16(),
                    readback_zero_counts: g.u16(),
                })
            }
            _ => Message::Error {
                code: ErrorCode::from_u8(g.u8()),
                detail: g.u8(),
            },
        })
    }
}

/// What a [`Decoder`] has seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecoderStats {
    /// Frames with a valid CRC (messages and [`DecodeError`]s).
    pub frames: u64,
    /// Bytes skipped while looking for a frame start.
    pub garbage_bytes: u64,
    /// Candidate frames rejected for their header or CRC, or dropped at an idle rescan.
    pub bad_frames: u64,
}

/// A byte-stream decoder with resynchronisation; it allocates nothing.
#[derive(Debug, Clone)]
pub struct Decoder {
    buf: [u8; MAX_FRAME],
    len: usize,
    stats: DecoderStats,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self {
            buf: [0; MAX_FRAME],
            len: 0,
            stats: DecoderStats::default(),
        }
    }

    /// What it has seen so far.
    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    /// Bytes held: the start of a frame not yet complete (0 when none).
    pub fn pending(&self) -> usize {
        self.len
    }

    /// The messages in `bytes` (with what was buffered before), in order; bytes of an
    /// unfinished frame stay buffered for the next call.
    pub fn feed<'a>(&'a mut self, bytes: &'a [u8]) -> Feed<'a> {
        Feed {
            decoder: self,
            bytes,
            pos: 0,
        }
    }

    /// The line has been idle (or the stream has ended) with bytes held: nothing more will
    /// complete them, so rescan them, dropping one byte whenever what is held is an incomplete
    /// candidate. Yields the frames found; the decoder is then empty.
    pub fn idle(&mut self) -> Idle<'_> {
        Idle { decoder: self }
    }

    fn reject_first(&mut self) {
        self.stats.bad_frames += 1;
        self.stats.garbage_bytes += 1;
        self.drop_first();
    }

    fn drop_first(&mut self) {
        self.buf.copy_within(1..self.len, 0);
        self.len -= 1;
    }

    /// The next frame in the buffer, or `None` when more bytes are needed.
    fn parse(&mut self) -> Option<Result<Message, DecodeError>> {
        loop {
            if self.len == 0 {
                return None;
            }
            if self.buf[0] != SYNC[0] || (self.len >= 2 && self.buf[1] != SYNC[1]) {
                self.stats.garbage_bytes += 1;
                self.drop_first();
                continue;
            }
            if self.len < 5 {
                return None;
            }
            if !is_candidate(self.buf[2], self.buf[3], self.buf[4]) {
                self.reject_first();
                continue;
            }
            let payload = usize::from(self.buf[4]);
            let total = 7 + payload;
            if self.len < total {
                return None;
            }
            let crc = u16::from_le_bytes([self.buf[5 + payload], self.buf[6 + payload]]);
            if crc != crc16(&self.buf[2..5 + payload]) {
                self.reject_first();
                continue;
            }
            self.stats.frames += 1;
            let msg = Message::decode(self.buf[2], self.buf[3], &self.buf[5..5 + payload]);
            self.buf.copy_within(total..self.len, 0);
            self.len -= total;
            return Some(msg);
        }
    }
}

/// The iterator of [`Decoder::feed`].
pub struct Feed<'a> {
    decoder: &'a mut Decoder,
    bytes: &'a [u8],
    pos: usize,
}

impl Iterator for Feed<'_> {
    type Item = Result<Message, DecodeError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(m) = self.decoder.parse() {
                return Some(m);
            }
            let &b = self.bytes.get(self.pos)?;
            self.pos += 1;
            // After `parse` returns `None` the buffer holds a strict prefix of a frame.
            let d = &mut *self.decoder;
            d.buf[d.len] = b;
            d.len += 1;
        }
    }
}

/// The iterator of [`Decoder::idle`].
pub struct Idle<'a> {
    decoder: &'a mut Decoder,
}

impl Iterator for Idle<'_> {
    type Item = Result<Message, DecodeError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(m) = self.decoder.parse() {
                return Some(m);
            }
            if self.decoder.len == 0 {
                return None;
            }
            self.decoder.reject_first();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn frame(m: Message) -> Vec<u8> {
        let mut out = [0u8; MAX_FRAME];
        let n = m.encode(&mut out);
        out[..n].to_vec()
    }

    #[test]
    fn crc_check_value() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
    }

    /// The vectors of docs/rig-protocol.md (computed there by an independent Python CRC).
    #[test]
    fn vectors() {
        assert_eq!(
            frame(Message::SetVoltage { seq: 1, mv: 1500 }),
            [
                0xA5, 0x5A, 0x02, 0x01, 0x04, 0x01, 0x00, 0xDC, 0x05, 0xD0, 0x2B
            ]
        );
        assert_eq!(
            frame(Message::Heartbeat { seq: 0x1234 }),
            [0xA5, 0x5A, 0x02, 0x02, 0x02, 0x34, 0x12, 0xA5, 0x2D]
        );
        assert_eq!(
            frame(Message::GetInfo),
            [0xA5, 0x5A, 0x02, 0x03, 0x00, 0xAF, 0xF7]
        );
        assert_eq!(
            frame(Message::ClearFaults { seq: 7, flags: 1 }),
            [0xA5, 0x5A, 0x02, 0x04, 0x03, 0x07, 0x00, 0x01, 0x3B, 0x02]
        );
        let mut out = [0u8; MAX_FRAME];
        let n = Message::Heartbeat { seq: 0x1234 }.encode_version(1, &mut out);
        assert_eq!(
            out[..n],
            [0xA5, 0x5A, 0x01, 0x02, 0x02, 0x34, 0x12, 0x77, 0xC3]
        );
    }

    #[test]
    fn every_payload_has_its_tables_length() {
        for m in [
            Message::SetVoltage { seq: 1, mv: 2 },
            Message::Heartbeat { seq: 1 },
            Message::GetInfo,
            Message::ClearFaults { seq: 1, flags: 0 },
            Message::SetCalibration {
                seq: 1,
                values: CalValues::design(3000),
            },
            Message::Telemetry(Telemetry::default()),
            Message::Info(Info::default()),
            Message::Calibration(Calibration {
                state: CalState::Calibrated,
                values: CalValues::design(3000),
                current_zero_counts: 2048,
                readback_zero_counts: 2047,
            }),
            Message::Error {
                code: ErrorCode::Refused,
                detail: 4,
            },
        ] {
            let f = frame(m);
            assert_eq!(Some(f.len() - 7), payload_len(m.type_code()), "{m:?}");
        }
    }

    #[test]
    fn a_version_1_drive_is_refused_by_name() {
        // A version-1 TELEMETRY (20 bytes) as the v1 firmware sends it.
        let mut f = vec![0xA5, 0x5A, 1, 0x81, 20];
        f.extend([0u8; 20]);
        let crc = crc16(&f[2..]);
        f.extend_from_slice(&crc.to_le_bytes());
        let got: Vec<_> = Decoder::new().feed(&f).collect();
        assert_eq!(got, vec![Err(DecodeError::Version { got: 1 })]);
        let words = DecodeError::Version { got: 1 }.to_string();
        assert!(
            words.contains("version 1") && words.contains("flash firmware/"),
            "{words}"
        );
        assert_eq!(
            DecodeError::Version { got: 3 }.reply(),
            Message::Error {
                code: ErrorCode::Version,
                detail: 3
            }
        );
    }

    #[test]
    fn unknown_type_is_answered() {
        let mut g = vec![0xA5, 0x5A, VERSION, 0x42, 0];
        let crc = crc16(&g[2..]);
        g.extend_from_slice(&crc.to_le_bytes());
        let got: Vec<_> = Decoder::new().feed(&g).collect();
        assert_eq!(got, vec![Err(DecodeError::UnknownType(0x42))]);
    }

    /// The case proptest found against version 1: a false header announcing 8 bytes before a
    /// heartbeat held the heartbeat until 8 more bytes came (at the end of a stream, forever).
    /// Version 0 is no version, so the header is refused at once.
    #[test]
    fn a_false_header_does_not_wait() {
        let mut line = vec![0xA5, 0x5A, 0x00, 0x00, 0x08];
        line.extend(frame(Message::Heartbeat { seq: 9 }));
        let mut d = Decoder::new();
        let got: Vec<_> = d.feed(&line).collect();
        assert_eq!(got, vec![Ok(Message::Heartbeat { seq: 9 })]);
        assert_eq!(d.pending(), 0);
        // A known type with a wrong length is no frame start either.
        let mut line = vec![0xA5, 0x5A, VERSION, 0x01, 0x08];
        line.extend(frame(Message::GetInfo));
        let got: Vec<_> = Decoder::new().feed(&line).collect();
        assert_eq!(got, vec![Ok(Message::GetInfo)]);
    }

    /// A header that is plausible (telemetry, its length) holds a real frame until the line
    /// is idle; the rescan then finds it.
    #[test]
    fn idle_releases_a_frame_held_by_a_plausible_header() {
        let mut line = vec![0xA5, 0x5A, VERSION, 0x81, 25];
        line.extend(frame(Message::Heartbeat { seq: 5 }));
        let mut d = Decoder::new();
        assert_eq!(d.feed(&line).count(), 0);
        assert_eq!(d.pending(), line.len());
        let got: Vec<_> = d.idle().collect();
        assert_eq!(got, vec![Ok(Message::Heartbeat { seq: 5 })]);
        assert_eq!(d.pending(), 0);
        // And the decoder carries on normally afterwards.
        let got: Vec<_> = d.feed(&frame(Message::GetInfo)).collect();
        assert_eq!(got, vec![Ok(Message::GetInfo)]);
    }

    #[test]
    fn frame_inside_a_rejected_candidate_is_found() {
        // A5 5A with telemetry's header, but only a heartbeat follows: the candidate fails its
        // CRC once enough bytes arrive, and the heartbeat inside it is still decoded.
        let mut line = vec![0xA5, 0x5A, VERSION, 0x81, 25];
        line.extend(frame(Message::Heartbeat { seq: 5 }));
        line.extend([0u8; 25]);
        line.extend(frame(Message::GetInfo));
        let got: Vec<_> = Decoder::new().feed(&line).collect();
        assert_eq!(
            got,
            vec![Ok(Message::Heartbeat { seq: 5 }), Ok(Message::GetInfo)]
        );
    }

    #[test]
    fn calibration_ranges() {
        let d = CalValues::design(3000);
        assert_eq!(d.dac_fs_mv, 2940);
        assert!(d.in_range(3000));
        assert!(
            !CalValues {
                dac_fs_mv: 3300,
                ..d
            }
            .in_range(3000)
        );
        assert!(
            !CalValues {
                dac_offset_mv: -101,
                ..d
            }
            .in_range(3000)
        );
        assert!((d.laser_mm(4095, 4095) - 10.0).abs() < 1e-12);
        assert!((d.laser_mm(0, 4095) + 10.0).abs() < 1e-12);
    }

    fn any_values() -> impl Strategy<Value = CalValues> {
        (
            any::<u32>(),
            any::<u16>(),
            any::<i16>(),
            any::<u32>(),
            any::<i32>(),
            any::<u32>(),
        )
            .prop_map(|(board_id, fs, off, cs, lmin, lspan)| CalValues {
                board_id,
                dac_fs_mv: fs,
                dac_offset_mv: off,
                current_na_per_count: cs,
                laser_min_um: lmin,
                laser_span_um: lspan,
            })
    }

    fn any_message() -> impl Strategy<Value = Message> {
        prop_oneof![
            (any::<u16>(), any::<i16>()).prop_map(|(seq, mv)| Message::SetVoltage { seq, mv }),
            any::<u16>().prop_map(|seq| Message::Heartbeat { seq }),
            Just(Message::GetInfo),
            (any::<u16>(), any::<u8>())
                .prop_map(|(seq, flags)| Message::ClearFaults { seq, flags }),
            (any::<u16>(), any_values())
                .prop_map(|(seq, values)| Message::SetCalibration { seq, values }),
            (
                (any::<u16>(), any::<u32>(), any::<u16>(), any::<i16>()),
                (any::<i16>(), any::<i16>(), any::<i32>(), any::<u16>()),
                (any::<u16>(), any::<u16>(), any::<u8>())
            )
                .prop_map(|((seq, t_us, ack, c), (a, m, i, l), (code, f, e))| {
                    Message::Telemetry(Telemetry {
                        seq,
                        t_us,
                        ack,
                        commanded_mv: c,
                        applied_mv: a,
                        measured_mv: m,
                        current_ua: i,
                        laser_adc: l,
                        dac_code: code,
                        faults: Faults(f),
                        rx_errors: e,
                    })
                }),
            (any::<[u8; 8]>(), any::<[u16; 8]>(), any::<u32>()).prop_map(|(b, w, id)| {
                Message::Info(Info {
                    fw_major: b[0],
                    fw_minor: b[1],
                    board_id: id,
                    reset_cause: ResetCause(b[2]),
                    cal_state: CalState::from_u8(b[3]),
                    rating_mv: w[0],
                    hard_limit_mv: w[1],
                    watchdog_ms: w[2],
                    hw_watchdog_ms: b[4],
                    telemetry_hz: w[3],
                    dac_bits: b[5],
                    adc_bits: b[6],
                    laser_full_scale: w[4],
                    overcurrent_ma: w[5],
                    avcc_mv: w[6],
                })
            }),
            (any::<u8>(), any_values(), any::<u16>(), any::<u16>()).prop_map(|(s, v, z1, z2)| {
                Message::Calibration(Calibration {
                    state: CalState::from_u8(s),
                    values: CalValues { board_id: 0, ..v },
                    current_zero_counts: z1,
                    readback_zero_counts: z2,
                })
            }),
            (1u8..5, any::<u8>()).prop_map(|(c, detail)| Message::Error {
                code: ErrorCode::from_u8(c),
                detail
            }),
        ]
    }

    proptest! {
        // Many cases: these properties guard the link; `PROPTEST_CASES` raises them further
        // (run once with 200 000 before a protocol change lands).
        #![proptest_config(ProptestConfig {
            cases: std::env::var("PROPTEST_CASES")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(1024),
            ..ProptestConfig::default()
        })]

        #[test]
        fn round_trip_in_any_chunking(msgs in proptest::collection::vec(any_message(), 1..20),
                                      chunk in 1usize..50) {
            let line: Vec<u8> = msgs.iter().flat_map(|&m| frame(m)).collect();
            let mut d = Decoder::new();
            let mut got = Vec::new();
            for piece in line.chunks(chunk) {
                got.extend(d.feed(piece));
            }
            prop_assert_eq!(got, msgs.iter().map(|&m| Ok(m)).collect::<Vec<_>>());
            prop_assert_eq!(d.stats().garbage_bytes, 0);
            prop_assert_eq!(d.pending(), 0);
        }

        /// Garbage between frames costs no frame after it, by the end of the stream (the idle
        /// rescan); garbage may (rarely) decode as an extra frame, never hide one.
        #[test]
        fn resync_after_garbage(msgs in proptest::collection::vec(any_message(), 1..10),
                                junk in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..40), 10),
                                sync_at in proptest::collection::vec(0usize..40, 10)) {
            let mut line = Vec::new();
            for ((m, j), &at) in msgs.iter().zip(&junk).zip(&sync_at) {
                // Put a sync pair into the junk, so that false headers are common.
                let mut j = j.clone();
                if at + 1 < j.len() {
                    j[at] = SYNC[0];
                    j[at + 1] = SYNC[1];
                }
                line.extend(j);
                line.extend(frame(*m));
            }
            let mut d = Decoder::new();
            let mut got: Vec<_> = d.feed(&line).filter_map(|r| r.ok()).collect();
            got.extend(d.idle().filter_map(|r| r.ok()));
            prop_assert_eq!(d.pending(), 0);
            let mut it = got.iter();
            for m in &msgs {
                prop_assert!(it.any(|g| g == m), "lost {:?}", m);
            }
        }

        /// A corrupted byte in a frame loses that frame at most, never the next one.
        #[test]
        fn corrupted_frame_loses_only_itself(a in any_message(), b in any_message(),
                                             pos in 0usize..39, flip in 1u8..=255) {
            let mut fa = frame(a);
            let pos = pos % fa.len();
            fa[pos] ^= flip;
            let mut line = fa;
            line.extend(frame(b));
            let mut d = Decoder::new();
            let mut got: Vec<_> = d.feed(&line).filter_map(|r| r.ok()).collect();
            got.extend(d.idle().filter_map(|r| r.ok()));
            prop_assert_eq!(got.last(), Some(&b));
            prop_assert!(got.len() <= 2);
            prop_assert!(!got[..got.len() - 1].contains(&a));
        }
    }
}
