//! A message to bytes and back: each type's payload length and which headers start a frame.

use super::{
    CalState, CalValues, Calibration, DecodeError, ErrorCode, Faults, Info, MAX_FRAME, MAX_PAYLOAD,
    Message, ResetCause, SYNC, Telemetry, VERSION, crc16,
};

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
