//! The messages of either direction, their error codes, and why a frame is not a message.

use super::{CalValues, Calibration, Info, Telemetry, VERSION};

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
    pub(super) fn to_u8(self) -> u8 {
        match self {
            ErrorCode::Version => 1,
            ErrorCode::UnknownType => 2,
            ErrorCode::BadLength => 3,
            ErrorCode::Refused => 4,
            ErrorCode::Other(c) => c,
        }
    }

    pub(super) fn from_u8(c: u8) -> Self {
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
