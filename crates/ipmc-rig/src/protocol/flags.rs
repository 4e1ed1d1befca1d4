//! The drive's fault flags and reset causes.

/// Fault flags of [`Telemetry::faults`](super::Telemetry::faults); latched ones switch the stage off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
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
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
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
