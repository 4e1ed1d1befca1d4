//! The rig's serial protocol, version 1 (`docs/rig-protocol.md` is the specification).
//!
//! A frame is `A5 5A VER TYPE LEN PAYLOAD CRC16`, little-endian, at most [`MAX_FRAME`] bytes.
//! [`Message::encode`] writes one; [`Decoder`] reads a byte stream back into messages,
//! resynchronising after garbage: a candidate frame whose length or CRC is wrong loses its first
//! byte only, so a real frame starting inside it is still found.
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
pub const VERSION: u8 = 1;
/// The longest payload (bytes).
pub const MAX_PAYLOAD: usize = 32;
/// The longest frame (bytes): header 5, payload, CRC 2.
pub const MAX_FRAME: usize = 5 + MAX_PAYLOAD + 2;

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

/// Fault flags of [`Telemetry::faults`]; latched ones force the output to 0 V.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct Faults(pub u8);

impl Faults {
    /// No valid command for the watchdog period (latched).
    pub const WATCHDOG: Faults = Faults(1);
    /// The last command asked for more than the hard limit (not latched).
    pub const CLAMPED: Faults = Faults(2);
    /// The current exceeded the firmware's trip level (latched).
    pub const OVERCURRENT: Faults = Faults(4);
    /// A bad frame arrived since the last telemetry (not latched).
    pub const RX_ERROR: Faults = Faults(8);
    /// From power-up until the first `CLEAR_FAULTS` (latched).
    pub const RESET: Faults = Faults(16);
    /// The latched flags.
    pub const LATCHED: Faults = Faults(1 | 4 | 16);

    const NAMES: [(Faults, &'static str); 5] = [
        (Faults::WATCHDOG, "watchdog"),
        (Faults::CLAMPED, "clamped"),
        (Faults::OVERCURRENT, "overcurrent"),
        (Faults::RX_ERROR, "rx_error"),
        (Faults::RESET, "reset"),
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
    /// The voltage applied now, after clamp, faults and watchdog (mV).
    pub applied_mv: i16,
    /// The strip current (µA).
    pub current_ua: i32,
    /// The laser's analog output (raw ADC counts).
    pub laser_adc: u16,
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
    /// The compiled-in limit on |applied voltage| (mV).
    pub hard_limit_mv: u16,
    /// Silence after which the drive sets 0 V and latches `WATCHDOG` (ms).
    pub watchdog_ms: u16,
    /// Telemetry samples per second.
    pub telemetry_hz: u16,
    /// DAC resolution (bits).
    pub dac_bits: u8,
    /// ADC resolution (bits).
    pub adc_bits: u8,
    /// `laser_adc` at the laser's full range.
    pub laser_full_scale: u16,
}

/// The `ERROR` message's codes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ErrorCode {
    /// A frame of another protocol version (detail: its version).
    Version,
    /// An unknown message type (detail: the type).
    UnknownType,
    /// A payload length that does not match the type (detail: the type).
    BadLength,
    /// A code this version does not know.
    Other(u8),
}

impl ErrorCode {
    fn to_u8(self) -> u8 {
        match self {
            ErrorCode::Version => 1,
            ErrorCode::UnknownType => 2,
            ErrorCode::BadLength => 3,
            ErrorCode::Other(c) => c,
        }
    }

    fn from_u8(c: u8) -> Self {
        match c {
            1 => ErrorCode::Version,
            2 => ErrorCode::UnknownType,
            3 => ErrorCode::BadLength,
            c => ErrorCode::Other(c),
        }
    }
}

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
    /// Host → drive: ask for [`Message::Info`].
    GetInfo,
    /// Host → drive: clear the latched faults (arms the drive).
    ClearFaults {
        /// Command counter.
        seq: u16,
    },
    /// Drive → host: a telemetry sample.
    Telemetry(Telemetry),
    /// Drive → host: the drive's limits and versions.
    Info(Info),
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
    #[error("protocol version {got} (this program speaks version {VERSION})")]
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

impl Message {
    /// The message's `TYPE` byte.
    pub fn type_code(&self) -> u8 {
        match self {
            Message::SetVoltage { .. } => 0x01,
            Message::Heartbeat { .. } => 0x02,
            Message::GetInfo => 0x03,
            Message::ClearFaults { .. } => 0x04,
            Message::Telemetry(_) => 0x81,
            Message::Info(_) => 0x82,
            Message::Error { .. } => 0x8F,
        }
    }

    /// The payload length of each type, `None` for an unknown type.
    fn payload_len(ty: u8) -> Option<usize> {
        Some(match ty {
            0x01 => 4,
            0x02 | 0x04 => 2,
            0x03 => 0,
            0x81 => 20,
            0x82 => 12,
            0x8F => 2,
            _ => return None,
        })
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
            Message::Heartbeat { seq } | Message::ClearFaults { seq } => {
                p.bytes(&seq.to_le_bytes())
            }
            Message::GetInfo => {}
            Message::Telemetry(t) => {
                p.bytes(&t.seq.to_le_bytes());
                p.bytes(&t.t_us.to_le_bytes());
                p.bytes(&t.ack.to_le_bytes());
                p.bytes(&t.commanded_mv.to_le_bytes());
                p.bytes(&t.applied_mv.to_le_bytes());
                p.bytes(&t.current_ua.to_le_bytes());
                p.bytes(&t.laser_adc.to_le_bytes());
                p.bytes(&[t.faults.0, t.rx_errors]);
            }
            Message::Info(i) => {
                p.bytes(&[i.fw_major, i.fw_minor]);
                p.bytes(&i.hard_limit_mv.to_le_bytes());
                p.bytes(&i.watchdog_ms.to_le_bytes());
                p.bytes(&i.telemetry_hz.to_le_bytes());
                p.bytes(&[i.dac_bits, i.adc_bits]);
                p.bytes(&i.laser_full_scale.to_le_bytes());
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
        let want = Self::payload_len(ty).ok_or(DecodeError::UnknownType(ty))?;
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
            0x04 => Message::ClearFaults { seq: g.u16() },
            0x81 => Message::Telemetry(Telemetry {
                seq: g.u16(),
                t_us: g.u32(),
                ack: g.u16(),
                commanded_mv: g.i16(),
                applied_mv: g.i16(),
                current_ua: g.i32(),
                laser_adc: g.u16(),
                faults: Faults(g.u8()),
                rx_errors: g.u8(),
            }),
            0x82 => Message::Info(Info {
                fw_major: g.u8(),
                fw_minor: g.u8(),
                hard_limit_mv: g.u16(),
                watchdog_ms: g.u16(),
                telemetry_hz: g.u16(),
                dac_bits: g.u8(),
                adc_bits: g.u8(),
                laser_full_scale: g.u16(),
            }),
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
    /// Candidate frames rejected for their CRC or length.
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

    /// The messages in `bytes` (with what was buffered before), in order; bytes of an
    /// unfinished frame stay buffered for the next call.
    pub fn feed<'a>(&'a mut self, bytes: &'a [u8]) -> Feed<'a> {
        Feed {
            decoder: self,
            bytes,
            pos: 0,
        }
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
            let payload = usize::from(self.buf[4]);
            if payload > MAX_PAYLOAD {
                self.stats.bad_frames += 1;
                self.stats.garbage_bytes += 1;
                self.drop_first();
                continue;
            }
            let total = 7 + payload;
            if self.len < total {
                return None;
            }
            let crc = u16::from_le_bytes([self.buf[5 + payload], self.buf[6 + payload]]);
            if crc != crc16(&self.buf[2..5 + payload]) {
                self.stats.bad_frames += 1;
                self.stats.garbage_bytes += 1;
                self.drop_first();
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
                0xA5, 0x5A, 0x01, 0x01, 0x04, 0x01, 0x00, 0xDC, 0x05, 0x52, 0xF3
            ]
        );
        assert_eq!(
            frame(Message::Heartbeat { seq: 0x1234 }),
            [0xA5, 0x5A, 0x01, 0x02, 0x02, 0x34, 0x12, 0x77, 0xC3]
        );
        assert_eq!(
            frame(Message::GetInfo),
            [0xA5, 0x5A, 0x01, 0x03, 0x00, 0xFF, 0xAE]
        );
    }

    #[test]
    fn version_mismatch_is_reported_and_answered() {
        let mut out = [0u8; MAX_FRAME];
        let n = Message::Heartbeat { seq: 7 }.encode_version(2, &mut out);
        let got: Vec<_> = Decoder::new().feed(&out[..n]).collect();
        assert_eq!(got, vec![Err(DecodeError::Version { got: 2 })]);
        assert_eq!(
            DecodeError::Version { got: 2 }.reply(),
            Message::Error {
                code: ErrorCode::Version,
                detail: 2
            }
        );
    }

    #[test]
    fn wrong_length_and_unknown_type() {
        // A valid CRC over a SET_VOLTAGE with a 2-byte payload.
        let mut f = vec![0xA5, 0x5A, 1, 0x01, 2, 9, 9];
        let crc = crc16(&f[2..]);
        f.extend_from_slice(&crc.to_le_bytes());
        let mut g = vec![0xA5, 0x5A, 1, 0x42, 0];
        let crc = crc16(&g[2..]);
        g.extend_from_slice(&crc.to_le_bytes());
        f.extend(g);
        let got: Vec<_> = Decoder::new().feed(&f).collect();
        assert_eq!(
            got,
            vec![
                Err(DecodeError::BadLength { ty: 1, len: 2 }),
                Err(DecodeError::UnknownType(0x42))
            ]
        );
    }

    #[test]
    fn frame_inside_a_rejected_candidate_is_found() {
        // A5 5A with a length of 20, but only a heartbeat follows: the candidate fails its CRC
        // once enough bytes arrive, and the heartbeat inside it is still decoded.
        let mut line = vec![0xA5, 0x5A, 1, 0x81, 20];
        line.extend(frame(Message::Heartbeat { seq: 5 }));
        line.extend([0u8; 20]);
        line.extend(frame(Message::GetInfo));
        let got: Vec<_> = Decoder::new().feed(&line).collect();
        assert_eq!(
            got,
            vec![Ok(Message::Heartbeat { seq: 5 }), Ok(Message::GetInfo)]
        );
    }

    fn any_message() -> impl Strategy<Value = Message> {
        prop_oneof![
            (any::<u16>(), any::<i16>()).prop_map(|(seq, mv)| Message::SetVoltage { seq, mv }),
            any::<u16>().prop_map(|seq| Message::Heartbeat { seq }),
            Just(Message::GetInfo),
            any::<u16>().prop_map(|seq| Message::ClearFaults { seq }),
            (
                (any::<u16>(), any::<u32>(), any::<u16>(), any::<i16>()),
                (
                    any::<i16>(),
                    any::<i32>(),
                    any::<u16>(),
                    any::<u8>(),
                    any::<u8>()
                )
            )
                .prop_map(|((seq, t_us, ack, c), (a, i, l, f, e))| {
                    Message::Telemetry(Telemetry {
                        seq,
                        t_us,
                        ack,
                        commanded_mv: c,
                        applied_mv: a,
                        current_ua: i,
                        laser_adc: l,
                        faults: Faults(f),
                        rx_errors: e,
                    })
                }),
            (any::<[u8; 4]>(), any::<[u16; 4]>()).prop_map(|(b, w)| Message::Info(Info {
                fw_major: b[0],
                fw_minor: b[1],
                hard_limit_mv: w[0],
                watchdog_ms: w[1],
                telemetry_hz: w[2],
                dac_bits: b[2],
                adc_bits: b[3],
                laser_full_scale: w[3],
            })),
            (1u8..4, any::<u8>()).prop_map(|(c, detail)| Message::Error {
                code: ErrorCode::from_u8(c),
                detail
            }),
        ]
    }

    proptest! {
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
        }

        /// Garbage between frames (that contains no frame of its own) costs no frame after it.
        #[test]
        fn resync_after_garbage(msgs in proptest::collection::vec(any_message(), 1..10),
                                junk in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..40), 10)) {
            let mut line = Vec::new();
            for (m, j) in msgs.iter().zip(&junk) {
                line.extend(j);
                line.extend(frame(*m));
            }
            let got: Vec<_> = Decoder::new().feed(&line).filter_map(|r| r.ok()).collect();
            // Every real frame is found; garbage may (rarely) decode as an extra frame, never
            // hide one.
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
            // A corrupted length holds the frames after it until that many bytes have come
            // (at most a frame's worth); on a live link the next telemetry brings them.
            line.extend([0u8; MAX_FRAME]);
            let got: Vec<_> = Decoder::new().feed(&line).filter_map(|r| r.ok()).collect();
            prop_assert_eq!(got.last(), Some(&b));
            prop_assert!(got.len() <= 2);
            prop_assert!(!got[..got.len() - 1].contains(&a));
        }
    }
}
