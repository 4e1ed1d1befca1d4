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

mod codec;
mod decoder;
mod flags;
mod message;
mod payload;
#[cfg(test)]
mod tests;

pub use codec::{is_candidate, payload_len};
pub use decoder::{Decoder, DecoderStats, Feed, Idle};
pub use flags::{Faults, ResetCause};
pub use message::{ACCEPT_DEFAULTS, DecodeError, ErrorCode, Message};
pub use payload::{CalState, CalValues, Calibration, Info, Telemetry};
