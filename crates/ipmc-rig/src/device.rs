//! The drive's side of the protocol, as the firmware implements it: hard limit, watchdog,
//! latched faults, telemetry. [`crate::emulator`] runs it; `firmware/src/main.c` is the same
//! logic in C.
//!
//! It is a pure state machine over microsecond time stamps, so its safety rules are tested
//! here without any clock.

use crate::protocol::{DecodeError, Faults, Info, Message, Telemetry};

/// The drive's compiled-in settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceLimits {
    /// |applied| ≤ this (mV). The firmware's is 3000.
    pub hard_limit_mv: u16,
    /// Silence after which the output goes to 0 V and `WATCHDOG` latches (ms). 100.
    pub watchdog_ms: u16,
    /// |current| above this trips `OVERCURRENT` (µA). 300 000 (300 mA).
    pub overcurrent_ua: i32,
    /// Telemetry samples per second. 1000.
    pub telemetry_hz: u16,
}

impl Default for DeviceLimits {
    fn default() -> Self {
        Self {
            hard_limit_mv: 3000,
            watchdog_ms: 100,
            overcurrent_ua: 300_000,
            telemetry_hz: 1000,
        }
    }
}

/// The drive's state.
#[derive(Debug, Clone)]
pub struct Device {
    limits: DeviceLimits,
    latched: Faults,
    commanded_mv: i16,
    clamped: bool,
    rx_error: bool,
    rx_errors: u8,
    ack: u16,
    seq: u16,
    last_command_us: u64,
}

impl Device {
    /// A drive just powered up: 0 V, `RESET` latched.
    pub fn new(limits: DeviceLimits) -> Self {
        Self {
            limits,
            latched: Faults::RESET,
            commanded_mv: 0,
            clamped: false,
            rx_error: false,
            rx_errors: 0,
            ack: 0,
            seq: 0,
            last_command_us: 0,
        }
    }

    /// The answer to `GET_INFO`.
    pub fn info(&self) -> Info {
        Info {
            fw_major: 1,
            fw_minor: 0,
            hard_limit_mv: self.limits.hard_limit_mv,
            watchdog_ms: self.limits.watchdog_ms,
            telemetry_hz: self.limits.telemetry_hz,
            dac_bits: 12,
            adc_bits: 10,
            laser_full_scale: 1023,
        }
    }

    /// Handles a frame from the host at `now_us`; returns the reply, if any.
    pub fn on_frame(
        &mut self,
        frame: Result<Message, DecodeError>,
        now_us: u64,
    ) -> Option<Message> {
        let msg = match frame {
            Ok(m) => m,
            Err(e) => {
                self.bad_frame();
                return Some(e.reply());
            }
        };
        match msg {
            Message::SetVoltage { seq, mv } => {
                self.ack = seq;
                self.commanded_mv = mv;
                self.clamped = i32::from(mv).unsigned_abs() > u32::from(self.limits.hard_limit_mv);
                self.last_command_us = now_us;
                None
            }
            Message::Heartbeat { seq } => {
                self.ack = seq;
                self.last_command_us = now_us;
                None
            }
            Message::ClearFaults { seq } => {
                self.ack = seq;
                self.latched = Faults::default();
                self.commanded_mv = 0;
                self.last_command_us = now_us;
                None
            }
            Message::GetInfo => Some(Message::Info(self.info())),
            // Drive → host messages sent to a drive are not commands.
            _ => {
                self.bad_frame();
                Some(DecodeError::UnknownType(msg.type_code()).reply())
            }
        }
    }

    /// A candidate frame that failed its CRC or length (the decoder's count grew).
    pub fn bad_frame(&mut self) {
        self.rx_error = true;
        self.rx_errors = self.rx_errors.saturating_add(1);
    }

    /// The voltage on the strip now (mV): the command clamped to the hard limit, 0 under a
    /// latched fault.
    pub fn applied_mv(&self) -> i16 {
        if self.latched != Faults::default() {
            return 0;
        }
        let lim = self.limits.hard_limit_mv.min(i16::MAX as u16) as i16;
        self.commanded_mv.clamp(-lim, lim)
    }

    /// The latched faults.
    pub fn latched(&self) -> Faults {
        self.latched
    }

    /// One telemetry period at `now_us`, given the measured current and laser: runs the
    /// watchdog and the overcurrent trip, and returns the telemetry to send.
    pub fn tick(&mut self, now_us: u64, current_ua: i32, laser_adc: u16) -> Telemetry {
        let armed = !self.latched.intersects(Faults::LATCHED);
        if armed
            && now_us.saturating_sub(self.last_command_us)
                >= u64::from(self.limits.watchdog_ms) * 1000
        {
            self.latched = self.latched | Faults::WATCHDOG;
        }
        if current_ua.unsigned_abs() > self.limits.overcurrent_ua.unsigned_abs() {
            self.latched = self.latched | Faults::OVERCURRENT;
        }
        let mut faults = self.latched;
        if self.clamped {
            faults = faults | Faults::CLAMPED;
        }
        if self.rx_error {
            faults = faults | Faults::RX_ERROR;
        }
        self.rx_error = false;
        let t = Telemetry {
            seq: self.seq,
            t_us: now_us as u32,
            ack: self.ack,
            commanded_mv: self.commanded_mv,
            applied_mv: self.applied_mv(),
            current_ua,
            laser_adc,
            faults,
            rx_errors: self.rx_errors,
        };
        self.seq = self.seq.wrapping_add(1);
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn armed() -> Device {
        let mut d = Device::new(DeviceLimits::default());
        d.on_frame(Ok(Message::ClearFaults { seq: 1 }), 0);
        d
    }

    #[test]
    fn starts_disarmed_and_ignores_commands_until_cleared() {
        let mut d = Device::new(DeviceLimits::default());
        d.on_frame(Ok(Message::SetVoltage { seq: 1, mv: 1000 }), 0);
        assert_eq!(d.tick(1000, 0, 0).applied_mv, 0);
        assert!(d.latched().contains(Faults::RESET));
        d.on_frame(Ok(Message::ClearFaults { seq: 2 }), 2000);
        d.on_frame(Ok(Message::SetVoltage { seq: 3, mv: 1000 }), 2000);
        let t = d.tick(3000, 0, 0);
        assert_eq!(
            (t.applied_mv, t.ack, t.faults),
            (1000, 3, Faults::default())
        );
    }

    #[test]
    fn hard_limit_clamps_both_ways() {
        let mut d = armed();
        d.on_frame(Ok(Message::SetVoltage { seq: 2, mv: 3500 }), 0);
        let t = d.tick(1000, 0, 0);
        assert_eq!((t.applied_mv, t.commanded_mv), (3000, 3500));
        assert!(t.faults.contains(Faults::CLAMPED));
        d.on_frame(
            Ok(Message::SetVoltage {
                seq: 3,
                mv: i16::MIN,
            }),
            1000,
        );
        assert_eq!(d.tick(2000, 0, 0).applied_mv, -3000);
        d.on_frame(Ok(Message::SetVoltage { seq: 4, mv: -2999 }), 2000);
        let t = d.tick(3000, 0, 0);
        assert_eq!(t.applied_mv, -2999);
        assert!(!t.faults.contains(Faults::CLAMPED));
    }

    #[test]
    fn watchdog_trips_at_100_ms_and_latches() {
        let mut d = armed();
        d.on_frame(Ok(Message::SetVoltage { seq: 2, mv: 2000 }), 0);
        assert_eq!(d.tick(99_000, 0, 0).applied_mv, 2000);
        let t = d.tick(100_000, 0, 0);
        assert_eq!(t.applied_mv, 0);
        assert!(t.faults.contains(Faults::WATCHDOG));
        // A late command does not re-arm it.
        d.on_frame(Ok(Message::SetVoltage { seq: 3, mv: 2000 }), 101_000);
        assert_eq!(d.tick(102_000, 0, 0).applied_mv, 0);
        // Heartbeats keep it alive.
        let mut d = armed();
        d.on_frame(Ok(Message::SetVoltage { seq: 2, mv: 2000 }), 0);
        for k in 1..10u64 {
            d.on_frame(Ok(Message::Heartbeat { seq: 2 + k as u16 }), k * 90_000);
            assert_eq!(d.tick(k * 90_000 + 1000, 0, 0).applied_mv, 2000);
        }
    }

    #[test]
    fn overcurrent_trips_and_latches() {
        let mut d = armed();
        d.on_frame(Ok(Message::SetVoltage { seq: 2, mv: 2000 }), 0);
        let t = d.tick(1000, 400_000, 0);
        assert_eq!(t.applied_mv, 0);
        assert!(t.faults.contains(Faults::OVERCURRENT));
        assert_eq!(d.tick(2000, 0, 0).applied_mv, 0);
    }

    #[test]
    fn bad_frames_are_counted_and_answered() {
        let mut d = armed();
        let reply = d.on_frame(Err(DecodeError::Version { got: 2 }), 0);
        assert!(matches!(reply, Some(Message::Error { detail: 2, .. })));
        let t = d.tick(1000, 0, 0);
        assert!(t.faults.contains(Faults::RX_ERROR));
        assert_eq!(t.rx_errors, 1);
        assert!(!d.tick(2000, 0, 0).faults.contains(Faults::RX_ERROR));
    }
}
