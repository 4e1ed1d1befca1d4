//! The payloads the drive reports: telemetry, its identity and its calibration.

use super::{Faults, ResetCause};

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
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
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
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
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
    pub(super) fn to_u8(self) -> u8 {
        match self {
            CalState::Defaults => 0,
            CalState::Calibrated => 1,
            CalState::DefaultsAccepted => 2,
            CalState::Other(c) => c,
        }
    }

    pub(super) fn from_u8(c: u8) -> Self {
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
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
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
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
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
