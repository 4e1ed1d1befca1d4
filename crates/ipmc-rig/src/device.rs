//! The drive's side of the protocol, as the firmware implements it (docs/rig-protocol.md, "The
//! drive's rules"): the clamp, the command watchdog, the stage's enable with its arming
//! conditions, the read-back and sense checks, the calibration, latched faults, telemetry.
//! [`crate::emulator`] runs it against a model of the board; `firmware/src/main.c` is the same
//! logic in C.
//!
//! It is a pure state machine over microsecond time stamps and ADC counts, so its safety
//! rules are tested here without any clock or board.

use crate::options::options;
use crate::protocol::{
    ACCEPT_DEFAULTS, CalState, CalValues, Calibration, DecodeError, ErrorCode, Faults, Info,
    Message, ResetCause, Telemetry,
};
use ipmc_plant::InvalidParameter;

options! {
    /// The drive's compiled-in settings: [`DeviceLimits::default`] (the firmware's, or
    /// [`DeviceLimits::builder`]), the setters, [`DeviceLimitsBuilder::build`].
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct DeviceLimits;
    /// A [`DeviceLimits`] being set up; [`DeviceLimitsBuilder::build`] checks it.
    pub struct DeviceLimitsBuilder;
    {
        /// The strip rating the board is built for (mV): 3000. The stage's design full scale
        /// is 0.98 of it (hardware/README.md). In [100, 5000], as the firmware's `RATING_MV`.
        copy rating_mv: u16,
        /// Silence after which the stage goes off and `WATCHDOG` latches (ms). 100. At least 1.
        copy watchdog_ms: u16,
        /// |current| above this on two consecutive ticks trips `OVERCURRENT` (mA). 1250. At
        /// least 1.
        copy overcurrent_ma: u16,
        /// Telemetry samples per second. 1000. In [1, 1000] (one sample per tick at most).
        copy telemetry_hz: u16,
        /// The MCU's hardware watchdog (ms): a tick that does not finish resets it. 32. At
        /// least 1.
        copy hw_watchdog_ms: u8,
    }
}

impl Default for DeviceLimits {
    fn default() -> Self {
        Self {
            rating_mv: 3000,
            watchdog_ms: 100,
            overcurrent_ma: 1250,
            telemetry_hz: 1000,
            hw_watchdog_ms: 32,
        }
    }
}

impl DeviceLimits {
    /// The firmware's defaults ([`DeviceLimits::default`]), to change with the setters.
    pub fn builder() -> DeviceLimitsBuilder {
        DeviceLimitsBuilder(Self::default())
    }
}

impl DeviceLimitsBuilder {
    /// The limits, checked.
    ///
    /// # Errors
    /// [`crate::Error::InvalidParameter`] naming the first value out of the range its setter
    /// names.
    pub fn build(self) -> crate::Result<DeviceLimits> {
        let l = self.0;
        let in_range = |name, v: f64, lo: f64, hi: f64, expected| {
            InvalidParameter::check(name, v, expected, |v| v >= lo && v <= hi).map(|_| ())
        };
        in_range(
            "rating_mv",
            l.rating_mv.into(),
            100.0,
            5000.0,
            "a value in [100, 5000]",
        )?;
        in_range(
            "watchdog_ms",
            l.watchdog_ms.into(),
            1.0,
            f64::MAX,
            "at least 1",
        )?;
        in_range(
            "overcurrent_ma",
            l.overcurrent_ma.into(),
            1.0,
            f64::MAX,
            "at least 1",
        )?;
        in_range(
            "telemetry_hz",
            l.telemetry_hz.into(),
            1.0,
            1000.0,
            "a value in [1, 1000]",
        )?;
        in_range(
            "hw_watchdog_ms",
            l.hw_watchdog_ms.into(),
            1.0,
            f64::MAX,
            "at least 1",
        )?;
        Ok(l)
    }
}

/// The DAC's mid-scale word (0 V before the offset).
pub const DAC_MID: u16 = 2048;
/// Ticks skipped after a reset before the current's zero is measured: after a reset mid-run
/// the relay takes up to 5 ms to release, and the strip's charge flows through the shunt
/// meanwhile.
pub const ZERO_SKIP_TICKS: u32 = 8;
/// Ticks over which the current's zero is measured (after the skipped ones); `CLEAR_FAULTS`
/// is refused until then.
pub const ZERO_TICKS: u32 = 64;
/// A current zero further than this from mid-scale latches `SENSE` (counts).
pub const ZERO_TOLERANCE_COUNTS: i32 = 100;
/// The DAC monitor's tolerance (mV).
pub const MONITOR_TOLERANCE_MV: i32 = 60;
/// |measured| below which the stage may be enabled (mV).
pub const ARM_ZERO_MV: i32 = 50;
/// Ticks from the enable's start to `STAGE_ON` (the relay has closed).
pub const STAGE_SETTLE_TICKS: u32 = 10;
/// Consecutive ticks of read-back mismatch that latch `DAC`.
pub const READBACK_TICKS: u32 = 3;
/// Consecutive ticks over the trip level that latch `OVERCURRENT`.
pub const OVERCURRENT_TICKS: u32 = 2;
/// Consecutive invalid reads that latch `SENSE`.
pub const SENSE_TICKS: u32 = 2;
/// The DAC's reference and supply (mV): V_dac = this · code / 4096.
pub const DAC_REF_MV: i32 = 3000;

/// One tick's ADC reads (counts, 1 mV per count on a 4.096 V reference); `None` for a read
/// whose null bit was wrong (a dead or disconnected ADC).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AdcReads {
    /// 2048 + 1 count per mA of strip current.
    pub current: Option<u16>,
    /// 2048 + V_strip / 2 (mV).
    pub readback: Option<u16>,
    /// The laser's analog output × 0.8192.
    pub laser: Option<u16>,
    /// V_dac (mV).
    pub dac_monitor: Option<u16>,
}

/// What one tick does to the board.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickOutput {
    /// The telemetry to send.
    pub telemetry: Telemetry,
    /// The DAC word written this tick.
    pub dac_code: u16,
    /// Whether the stage's enable (the ARM pin's toggling) is driven.
    pub arm: bool,
}

/// The drive's state.
#[derive(Debug, Clone)]
pub struct Device {
    limits: DeviceLimits,
    eeprom: Option<CalValues>,
    cal: CalValues,
    cal_state: CalState,
    reset_cause: ResetCause,
    latched: Faults,
    zero_ticks: u32,
    current_sum: u32,
    zero_failed: bool,
    current_zero: u16,
    readback_zero: u16,
    commanded_mv: i16,
    setpoint_mv: i16,
    clamped: bool,
    rx_error: bool,
    rx_errors: u8,
    ack: u16,
    seq: u16,
    last_command_us: u64,
    dac_code: u16,
    word_age: u32,
    enable_ticks: Option<u32>,
    overcurrent_run: u32,
    mismatch_run: u32,
    sense_run: u32,
    last: AdcCounts,
}

/// The last valid counts of each channel.
#[derive(Debug, Clone, Copy, Default)]
struct AdcCounts {
    current: u16,
    readback: u16,
    laser: u16,
    dac_monitor: u16,
}

impl Device {
    /// A drive just powered up: `RESET` latched, the stage off, the calibration from `eeprom`
    /// (`None`: blank, so `UNCALIBRATED` latches too).
    pub fn new(limits: DeviceLimits, eeprom: Option<CalValues>) -> Self {
        Self::boot(limits, eeprom, ResetCause::POWER_ON)
    }

    /// The drive after a reset of `cause`, with what its EEPROM holds.
    pub fn boot(limits: DeviceLimits, eeprom: Option<CalValues>, cause: ResetCause) -> Self {
        let valid = eeprom.filter(|v| v.in_range(limits.rating_mv));
        let (cal, cal_state, latched) = match valid {
            Some(v) => (v, CalState::Calibrated, Faults::RESET),
            None => (
                CalValues::design(limits.rating_mv),
                CalState::Defaults,
                Faults::RESET | Faults::UNCALIBRATED,
            ),
        };
        let mut d = Self {
            limits,
            eeprom,
            cal,
            cal_state,
            reset_cause: cause,
            latched,
            zero_ticks: 0,
            current_sum: 0,
            zero_failed: false,
            current_zero: DAC_MID,
            readback_zero: DAC_MID,
            commanded_mv: 0,
            setpoint_mv: 0,
            clamped: false,
            rx_error: false,
            rx_errors: 0,
            ack: 0,
            seq: 0,
            last_command_us: 0,
            dac_code: 0,
            word_age: 0,
            enable_ticks: None,
            overcurrent_run: 0,
            mismatch_run: 0,
            sense_run: 0,
            last: AdcCounts::default(),
        };
        d.dac_code = d.code_for(0);
        d
    }

    /// The same drive after a reset of `cause` (its EEPROM kept).
    pub fn reset(&mut self, cause: ResetCause) {
        *self = Self::boot(self.limits, self.eeprom, cause);
    }

    /// What its EEPROM holds.
    pub fn eeprom(&self) -> Option<CalValues> {
        self.eeprom
    }

    /// |applied| ≤ this (mV): the rating, or the stage's calibrated reach if less.
    pub fn hard_limit_mv(&self) -> u16 {
        let reach = i32::from(self.cal.dac_fs_mv) * 2047 / 2048
            - i32::from(self.cal.dac_offset_mv.unsigned_abs());
        reach.clamp(0, i32::from(self.limits.rating_mv)) as u16
    }

    /// The answer to `GET_INFO`.
    pub fn info(&self) -> Info {
        Info {
            fw_major: 2,
            fw_minor: 0,
            board_id: self.cal.board_id,
            reset_cause: self.reset_cause,
            cal_state: self.cal_state,
            rating_mv: self.limits.rating_mv,
            hard_limit_mv: self.hard_limit_mv(),
            watchdog_ms: self.limits.watchdog_ms,
            hw_watchdog_ms: self.limits.hw_watchdog_ms,
            telemetry_hz: self.limits.telemetry_hz,
            dac_bits: 12,
            adc_bits: 12,
            laser_full_scale: 4095,
            overcurrent_ma: self.limits.overcurrent_ma,
            avcc_mv: 5000,
        }
    }

    /// The calibration in use (`CALIBRATION`).
    pub fn calibration(&self) -> Calibration {
        Calibration {
            state: self.cal_state,
            values: self.cal,
            current_zero_counts: self.current_zero,
            readback_zero_counts: self.readback_zero,
        }
    }

    /// Whether the current's zero is still being measured (`CLEAR_FAULTS` is refused
    /// meanwhile).
    pub fn zeroing(&self) -> bool {
        self.zero_ticks < ZERO_SKIP_TICKS + ZERO_TICKS
    }

    /// The DAC word for `mv`: 2048 + trunc((mv − offset) · 2048 / full scale), in range.
    pub fn code_for(&self, mv: i16) -> u16 {
        let fs = i32::from(self.cal.dac_fs_mv.max(1));
        let steps = (i32::from(mv) - i32::from(self.cal.dac_offset_mv)) * 2048 / fs;
        (2048 + steps).clamp(0, 4095) as u16
    }

    /// The calibration's voltage for a DAC word (mV).
    pub fn mv_of(&self, code: u16) -> i16 {
        let v = i32::from(self.cal.dac_offset_mv)
            + i32::from(self.cal.dac_fs_mv) * (i32::from(code) - 2048) / 2048;
        v.clamp(i32::from(i16::MIN), i32::from(i16::MAX)) as i16
    }

    /// What telemetry reports as applied for a DAC word: the calibration's value, and 0 for
    /// the 0 V word (within half a DAC step of 0 V by the calibration).
    pub fn applied_of(&self, code: u16) -> i16 {
        if code == self.code_for(0) {
            0
        } else {
            self.mv_of(code)
        }
    }

    /// Handles a frame from the host at `now_us`; the replies go into `out`.
    pub fn on_frame(
        &mut self,
        frame: Result<Message, DecodeError>,
        now_us: u64,
        out: &mut impl Extend<Message>,
    ) {
        let msg = match frame {
            Ok(m) => m,
            Err(e) => {
                self.bad_frame();
                out.extend([e.reply()]);
                return;
            }
        };
        let refuse = |out: &mut dyn FnMut(Message), ty: u8| {
            out(Message::Error {
                code: ErrorCode::Refused,
                detail: ty,
            })
        };
        let mut push = |m: Message| out.extend([m]);
        match msg {
            Message::SetVoltage { seq, mv } => {
                self.ack = seq;
                self.commanded_mv = mv;
                let lim = self.hard_limit_mv() as i16;
                self.clamped = i32::from(mv).abs() > i32::from(lim);
                self.last_command_us = now_us;
                if self.latched == Faults::default() {
                    self.setpoint_mv = mv.clamp(-lim, lim);
                }
            }
            Message::Heartbeat { seq } => {
                self.ack = seq;
                self.last_command_us = now_us;
            }
            Message::ClearFaults { seq, flags } => {
                if self.zeroing() {
                    refuse(&mut push, msg.type_code());
                    return;
                }
                self.ack = seq;
                let mut keep = Faults::default();
                if self.cal_state == CalState::Defaults {
                    if flags & ACCEPT_DEFAULTS != 0 {
                        self.cal_state = CalState::DefaultsAccepted;
                    } else {
                        keep = Faults::UNCALIBRATED;
                    }
                }
                self.latched = Faults(self.latched.0 & keep.0);
                self.setpoint_mv = 0;
                self.commanded_mv = 0;
                self.last_command_us = now_us;
            }
            Message::SetCalibration { seq, values } => {
                if self.latched == Faults::default() || !values.in_range(self.limits.rating_mv) {
                    refuse(&mut push, msg.type_code());
                    return;
                }
                self.ack = seq;
                self.eeprom = Some(values);
                self.cal = values;
                self.cal_state = CalState::Calibrated;
                self.latched = self.latched.without(Faults::UNCALIBRATED);
                self.dac_code = self.code_for(0);
                push(Message::Calibration(self.calibration()));
            }
            Message::GetInfo => {
                push(Message::Info(self.info()));
                push(Message::Calibration(self.calibration()));
            }
            // Drive → host messages sent to a drive are not commands.
            _ => {
                self.bad_frame();
                push(DecodeError::UnknownType(msg.type_code()).reply());
            }
        }
    }

    /// A candidate frame that failed its header or CRC (the decoder's count grew).
    pub fn bad_frame(&mut self) {
        self.rx_error = true;
        self.rx_errors = self.rx_errors.saturating_add(1);
    }

    /// The latched faults.
    pub fn latched(&self) -> Faults {
        self.latched
    }

    /// Whether the stage is on and settled (`STAGE_ON`).
    pub fn stage_on(&self) -> bool {
        self.enable_ticks.is_some_and(|k| k >= STAGE_SETTLE_TICKS)
    }

    /// One tick at `now_us` with this tick's ADC reads: the checks, the DAC word, the stage's
    /// enable and the telemetry, in the firmware's order.
    pub fn tick(&mut self, now_us: u64, reads: AdcReads) -> TickOutput {
        // 1. The reads; an invalid one keeps the last valid value and counts.
        let counts = self.take_reads(reads);
        // 2. The current's zero after a reset, and the measurements against the zeros.
        self.measure_zero(counts.current);
        let current_ua = ((i64::from(counts.current) - i64::from(self.current_zero))
            * i64::from(self.cal.current_na_per_count)
            / 1000)
            .clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32;
        let measured_mv = 2 * (i32::from(counts.readback) - i32::from(self.readback_zero));
        // 3. The checks, against the word of the previous tick.
        let monitor_off = self.check(now_us, counts.dac_monitor, current_ua, measured_mv);
        // 4. A latched fault: 0 V and the stage off.
        if self.latched != Faults::default() {
            self.setpoint_mv = 0;
            self.enable_ticks = None;
        }
        // 5. The new word; 6. the enable, against the previous one.
        let code = self.next_word();
        self.enable(monitor_off, measured_mv);
        self.dac_code = code;
        // 7. Telemetry.
        let telemetry = self.telemetry(now_us, code, measured_mv, current_ua, counts.laser);
        TickOutput {
            telemetry,
            dac_code: code,
            arm: self.enable_ticks.is_some(),
        }
    }

    /// Step 1 of [`Device::tick`]: the reads, an invalid one keeping the last valid value and
    /// counting towards `SENSE`.
    #[inline]
    fn take_reads(&mut self, reads: AdcReads) -> AdcCounts {
        let valid = reads.current.is_some()
            && reads.readback.is_some()
            && reads.laser.is_some()
            && reads.dac_monitor.is_some();
        self.sense_run = if valid { 0 } else { self.sense_run + 1 };
        if self.sense_run >= SENSE_TICKS {
            self.latched = self.latched | Faults::SENSE;
        }
        let l = &mut self.last;
        l.current = reads.current.unwrap_or(l.current);
        l.readback = reads.readback.unwrap_or(l.readback);
        l.laser = reads.laser.unwrap_or(l.laser);
        l.dac_monitor = reads.dac_monitor.unwrap_or(l.dac_monitor);
        *l
    }

    /// Step 2 of [`Device::tick`]: the current's zero after a reset, once the relay has surely
    /// released (no current flows through the shunt while it is open, whatever the strip's
    /// charge). The read-back's zero is the design's: its chain's error is within ±10 mV at
    /// the strip.
    #[inline]
    fn measure_zero(&mut self, current: u16) {
        if self.zeroing() {
            self.zero_ticks += 1;
            if self.zero_ticks > ZERO_SKIP_TICKS {
                self.current_sum += u32::from(current);
            }
            if !self.zeroing() {
                self.current_zero = (self.current_sum / ZERO_TICKS) as u16;
                self.zero_failed = (i32::from(self.current_zero) - i32::from(DAC_MID)).abs()
                    > ZERO_TOLERANCE_COUNTS;
            }
        }
        if self.zero_failed {
            // The cause persists: no CLEAR_FAULTS clears it until the next reset.
            self.latched = self.latched | Faults::SENSE;
        }
    }

    /// Step 3 of [`Device::tick`]: the watchdog, the overcurrent, the DAC monitor and the
    /// read-back, against the word of the previous tick. Returns whether the monitor
    /// disagrees with that word.
    #[inline]
    fn check(&mut self, now_us: u64, dac_monitor: u16, current_ua: i32, measured_mv: i32) -> bool {
        let stage_on = self.stage_on();
        let applied_before = if stage_on {
            i32::from(self.applied_of(self.dac_code))
        } else {
            0
        };
        if self.latched == Faults::default()
            && now_us.saturating_sub(self.last_command_us)
                >= u64::from(self.limits.watchdog_ms) * 1000
        {
            self.latched = self.latched | Faults::WATCHDOG;
        }
        if i64::from(current_ua).abs() > i64::from(self.limits.overcurrent_ma) * 1000 {
            self.overcurrent_run += 1;
        } else {
            self.overcurrent_run = 0;
        }
        if self.overcurrent_run >= OVERCURRENT_TICKS {
            self.latched = self.latched | Faults::OVERCURRENT;
        }
        let vdac_mv = DAC_REF_MV * i32::from(self.dac_code) / 4096;
        let monitor_off = (i32::from(dac_monitor) - vdac_mv).abs() > MONITOR_TOLERANCE_MV;
        if self.word_age >= 2 && monitor_off {
            self.latched = self.latched | Faults::DAC;
        }
        let tolerance = 100 + applied_before.abs() / 20;
        if stage_on && (measured_mv - applied_before).abs() > tolerance {
            self.mismatch_run += 1;
        } else {
            self.mismatch_run = 0;
        }
        if self.mismatch_run >= READBACK_TICKS {
            self.latched = self.latched | Faults::DAC;
        }
        monitor_off
    }

    /// Step 5 of [`Device::tick`]: the new word (the setpoint's while the stage is on, else
    /// 0 V's), and how long the word has been unchanged.
    #[inline]
    fn next_word(&mut self) -> u16 {
        let target = if self.stage_on() { self.setpoint_mv } else { 0 };
        let code = self.code_for(target);
        if code == self.dac_code {
            self.word_age = self.word_age.saturating_add(1);
        } else {
            self.word_age = 0;
        }
        code
    }

    /// Step 6 of [`Device::tick`]: the enable, started only at the 0 V word, the monitor and
    /// the read-back at 0 V.
    #[inline]
    fn enable(&mut self, monitor_off: bool, measured_mv: i32) {
        let zero_word = self.code_for(0);
        self.enable_ticks = match self.enable_ticks {
            _ if self.latched != Faults::default() => None,
            Some(k) => Some(k.saturating_add(1)),
            None if self.dac_code == zero_word
                && !monitor_off
                && measured_mv.abs() < ARM_ZERO_MV =>
            {
                Some(0)
            }
            None => None,
        };
    }

    /// Step 7 of [`Device::tick`]: this tick's telemetry, with the word `code` just written.
    #[inline]
    fn telemetry(
        &mut self,
        now_us: u64,
        code: u16,
        measured_mv: i32,
        current_ua: i32,
        laser: u16,
    ) -> Telemetry {
        let mut faults = self.latched;
        if self.clamped {
            faults = faults | Faults::CLAMPED;
        }
        if self.rx_error {
            faults = faults | Faults::RX_ERROR;
        }
        if self.stage_on() {
            faults = faults | Faults::STAGE_ON;
        }
        self.rx_error = false;
        let telemetry = Telemetry {
            seq: self.seq,
            t_us: now_us as u32,
            ack: self.ack,
            commanded_mv: self.commanded_mv,
            applied_mv: if self.stage_on() {
                self.applied_of(code)
            } else {
                0
            },
            measured_mv: measured_mv.clamp(i32::from(i16::MIN), i32::from(i16::MAX)) as i16,
            current_ua,
            laser_adc: laser,
            dac_code: code,
            faults,
            rx_errors: self.rx_errors,
        };
        self.seq = self.seq.wrapping_add(1);
        telemetry
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An ideal board around the device: the DAC at 3.000 V, the stage exactly as calibrated,
    /// the relay closing 5 ticks after the enable starts, the strip drawing `ohm`.
    struct Board {
        d: Device,
        t_us: u64,
        code: u16,
        enabled_for: u32,
        stuck: bool,
        dead: bool,
        ohm: f64,
        out: Vec<Message>,
    }

    impl Board {
        fn new(eeprom: Option<CalValues>) -> Self {
            let d = Device::new(DeviceLimits::default(), eeprom);
            let code = d.dac_code;
            Self {
                d,
                t_us: 0,
                code,
                enabled_for: 0,
                stuck: false,
                dead: false,
                ohm: 20.0,
                out: Vec::new(),
            }
        }

        fn send(&mut self, m: Message) {
            let now = self.t_us;
            self.d.on_frame(Ok(m), now, &mut self.out);
        }

        fn tick(&mut self) -> TickOutput {
            self.t_us += 1000;
            let relay = self.enabled_for >= 5;
            let v_out = if relay {
                f64::from(self.d.mv_of(self.code))
            } else {
                0.0
            };
            let reads = if self.dead {
                AdcReads::default()
            } else {
                AdcReads {
                    current: Some((2048.0 + v_out / self.ohm).round() as u16),
                    readback: Some((2048.0 + v_out / 2.0).round() as u16),
                    laser: Some(2048),
                    dac_monitor: Some((3000.0 * f64::from(self.code) / 4096.0) as u16),
                }
            };
            let o = self.d.tick(self.t_us, reads);
            if !self.stuck {
                self.code = o.dac_code;
            }
            self.enabled_for = if o.arm { self.enabled_for + 1 } else { 0 };
            o
        }

        fn ticks(&mut self, n: usize) -> TickOutput {
            let mut last = self.tick();
            for _ in 1..n {
                last = self.tick();
            }
            last
        }

        /// Past the zeros, armed, the stage on.
        fn armed(eeprom: Option<CalValues>) -> Self {
            let mut b = Self::new(eeprom);
            b.ticks((ZERO_SKIP_TICKS + ZERO_TICKS) as usize);
            b.send(Message::ClearFaults { seq: 1, flags: 0 });
            let t = b.ticks(12).telemetry;
            assert!(t.faults.contains(Faults::STAGE_ON), "{}", t.faults.names());
            b
        }
    }

    fn calibrated() -> Option<CalValues> {
        Some(CalValues {
            board_id: 42,
            ..CalValues::design(3000)
        })
    }

    #[test]
    fn the_limits_builder_refuses_bad_values_by_name() {
        assert_eq!(
            DeviceLimits::builder().build().unwrap(),
            DeviceLimits::default()
        );
        let l = DeviceLimits::builder().rating_mv(2500).build().unwrap();
        assert_eq!((l.rating_mv(), l.watchdog_ms()), (2500, 100));
        let name = |b: DeviceLimitsBuilder| match b.build() {
            Err(crate::Error::InvalidParameter(e)) => e.name,
            other => panic!("{other:?}"),
        };
        assert_eq!(name(DeviceLimits::builder().rating_mv(99)), "rating_mv");
        assert_eq!(name(DeviceLimits::builder().rating_mv(5001)), "rating_mv");
        assert_eq!(name(DeviceLimits::builder().watchdog_ms(0)), "watchdog_ms");
        assert_eq!(
            name(DeviceLimits::builder().overcurrent_ma(0)),
            "overcurrent_ma"
        );
        assert_eq!(
            name(DeviceLimits::builder().telemetry_hz(0)),
            "telemetry_hz"
        );
        assert_eq!(
            name(DeviceLimits::builder().telemetry_hz(1001)),
            "telemetry_hz"
        );
        assert_eq!(
            name(DeviceLimits::builder().hw_watchdog_ms(0)),
            "hw_watchdog_ms"
        );
    }

    #[test]
    fn starts_disarmed_measures_its_zeros_then_arms() {
        let mut b = Board::new(calibrated());
        b.send(Message::SetVoltage { seq: 1, mv: 1000 });
        let t = b.tick().telemetry;
        assert_eq!(t.applied_mv, 0);
        assert!(t.faults.contains(Faults::RESET));
        assert!(!t.faults.contains(Faults::STAGE_ON));
        // CLEAR_FAULTS is refused while the zeros are measured.
        b.send(Message::ClearFaults { seq: 2, flags: 0 });
        assert!(matches!(
            b.out.pop(),
            Some(Message::Error {
                code: ErrorCode::Refused,
                detail: 0x04
            })
        ));
        b.ticks((ZERO_SKIP_TICKS + ZERO_TICKS) as usize);
        assert!(!b.d.zeroing());
        assert_eq!(b.d.calibration().current_zero_counts, 2048);
        b.send(Message::ClearFaults { seq: 3, flags: 0 });
        b.send(Message::SetVoltage { seq: 4, mv: 1000 });
        // The enable starts at once, STAGE_ON and the setpoint only after the settle time.
        let o = b.tick();
        assert!(o.arm);
        assert_eq!(o.telemetry.applied_mv, 0);
        let t = b.ticks(STAGE_SETTLE_TICKS as usize + 1).telemetry;
        assert!(t.faults.contains(Faults::STAGE_ON));
        assert_eq!((t.ack, t.faults.latched()), (4, Faults::default()));
        assert!((i32::from(t.applied_mv) - 1000).abs() <= 2, "{t:?}");
        let t = b.tick().telemetry;
        assert!((i32::from(t.measured_mv) - i32::from(t.applied_mv)).abs() <= 2);
        assert_eq!(b.d.info().reset_cause, ResetCause::POWER_ON);
    }

    #[test]
    fn an_uncalibrated_drive_arms_only_on_the_hosts_word() {
        let mut b = Board::new(None);
        b.ticks((ZERO_SKIP_TICKS + ZERO_TICKS) as usize);
        b.send(Message::ClearFaults { seq: 1, flags: 0 });
        let o = b.ticks(3);
        assert!(!o.arm);
        assert_eq!(o.telemetry.faults.latched(), Faults::UNCALIBRATED);
        b.send(Message::ClearFaults {
            seq: 2,
            flags: ACCEPT_DEFAULTS,
        });
        let t = b.ticks(12).telemetry;
        assert!(t.faults.contains(Faults::STAGE_ON), "{}", t.faults.names());
        assert_eq!(b.d.info().cal_state, CalState::DefaultsAccepted);
        // A calibration is refused while armed ...
        b.send(Message::SetCalibration {
            seq: 3,
            values: CalValues::design(3000),
        });
        assert!(matches!(
            b.out.pop(),
            Some(Message::Error {
                code: ErrorCode::Refused,
                detail: 0x05
            })
        ));
        // ... stored while disarmed, and survives a reset.
        b.ticks(120); // the watchdog trips
        assert!(b.d.latched().contains(Faults::WATCHDOG));
        let mut values = CalValues::design(3000);
        values.dac_fs_mv = 2950;
        values.board_id = 7;
        b.send(Message::SetCalibration { seq: 4, values });
        assert!(
            matches!(b.out.pop(), Some(Message::Calibration(c)) if c.state == CalState::Calibrated)
        );
        b.d.reset(ResetCause::EXTERNAL);
        let info = b.d.info();
        assert_eq!(
            (info.cal_state, info.board_id, info.reset_cause),
            (CalState::Calibrated, 7, ResetCause::EXTERNAL)
        );
        // Out of range: refused.
        values.dac_fs_mv = 4000;
        b.send(Message::SetCalibration { seq: 5, values });
        assert!(matches!(
            b.out.pop(),
            Some(Message::Error {
                code: ErrorCode::Refused,
                ..
            })
        ));
    }

    #[test]
    fn hard_limit_clamps_both_ways() {
        let mut b = Board::armed(calibrated());
        let lim = b.d.hard_limit_mv();
        assert_eq!(lim, 2938); // 2940 · 2047/2048: the stage's reach, below the 3000 mV rating
        b.send(Message::SetVoltage { seq: 2, mv: 3500 });
        let t = b.ticks(2).telemetry;
        assert!(
            t.applied_mv <= lim as i16 && t.applied_mv >= lim as i16 - 2,
            "{t:?}"
        );
        assert!(t.faults.contains(Faults::CLAMPED));
        b.send(Message::SetVoltage {
            seq: 3,
            mv: i16::MIN,
        });
        let t = b.ticks(2).telemetry;
        assert!(t.applied_mv >= -(lim as i16) && t.applied_mv <= -(lim as i16) + 2);
        b.send(Message::SetVoltage { seq: 4, mv: -1500 });
        let t = b.ticks(2).telemetry;
        assert!(!t.faults.contains(Faults::CLAMPED));
        assert!(t.applied_mv.abs() <= 1500);
        assert_eq!(t.faults.latched(), Faults::default());
    }

    #[test]
    fn watchdog_trips_at_100_ms_and_switches_the_stage_off() {
        let mut b = Board::armed(calibrated());
        let fed = b.t_us;
        b.send(Message::SetVoltage { seq: 2, mv: 2000 });
        let mut tripped_at = None;
        for _ in 0..150 {
            let o = b.tick();
            if o.telemetry.faults.contains(Faults::WATCHDOG) {
                assert!(!o.arm && o.telemetry.applied_mv == 0);
                tripped_at = Some(b.t_us - fed);
                break;
            }
        }
        assert_eq!(tripped_at, Some(100_000));
        // A late command does not re-arm it.
        b.send(Message::SetVoltage { seq: 3, mv: 2000 });
        assert_eq!(b.ticks(3).telemetry.applied_mv, 0);
    }

    #[test]
    fn overcurrent_needs_two_ticks_and_latches() {
        let mut b = Board::armed(calibrated());
        b.ohm = 20.0;
        b.send(Message::SetVoltage { seq: 2, mv: 2900 });
        let t = b.ticks(20).telemetry;
        assert_eq!(
            t.faults.latched(),
            Faults::default(),
            "{}",
            t.faults.names()
        );
        // A short: 2.9 V over 1 Ω is 2.9 A (the op-amp would limit it at 1.6 A).
        b.ohm = 1.0;
        let first = b.tick().telemetry;
        assert!(!first.faults.contains(Faults::OVERCURRENT));
        let o = b.tick();
        assert!(o.telemetry.faults.contains(Faults::OVERCURRENT));
        assert!(!o.arm);
    }

    #[test]
    fn a_dac_that_stops_taking_words_is_caught() {
        let mut b = Board::armed(calibrated());
        b.stuck = true;
        b.send(Message::SetVoltage { seq: 2, mv: 1500 });
        let mut caught = None;
        for k in 1..=20 {
            let o = b.tick();
            if o.telemetry.faults.contains(Faults::DAC) {
                assert!(!o.arm);
                caught = Some(k);
                break;
            }
        }
        // The monitor disagrees from the third tick after the word changed.
        assert!(caught.is_some_and(|k| k <= 10), "{caught:?}");
    }

    #[test]
    fn invalid_reads_latch_sense() {
        let mut b = Board::armed(calibrated());
        b.dead = true;
        assert!(!b.tick().telemetry.faults.contains(Faults::SENSE));
        let o = b.tick();
        assert!(o.telemetry.faults.contains(Faults::SENSE) && !o.arm);
    }

    #[test]
    fn the_current_zero_skips_the_relays_release_and_a_bad_one_latches_sense() {
        let reads = |cur: u16| AdcReads {
            current: Some(cur),
            readback: Some(2100),
            laser: Some(0),
            dac_monitor: Some(1500),
        };
        let mut d = Device::new(DeviceLimits::default(), calibrated());
        let mut t = 0;
        for k in 0..(ZERO_SKIP_TICKS + ZERO_TICKS) {
            t += 1000;
            // The strip's charge through the shunt while the relay releases.
            d.tick(t, reads(if k < ZERO_SKIP_TICKS { 2600 } else { 2050 }));
        }
        assert!(!d.zeroing());
        assert_eq!(d.calibration().current_zero_counts, 2050);
        assert_eq!(d.calibration().readback_zero_counts, DAC_MID);
        assert!(!d.latched().contains(Faults::SENSE));
        // A sense 150 counts off: SENSE, and it stays.
        let mut d = Device::new(DeviceLimits::default(), calibrated());
        for _ in 0..(ZERO_SKIP_TICKS + ZERO_TICKS) {
            t += 1000;
            d.tick(t, reads(2198));
        }
        assert!(d.latched().contains(Faults::SENSE));
        let mut out = Vec::new();
        d.on_frame(Ok(Message::ClearFaults { seq: 1, flags: 0 }), t, &mut out);
        t += 1000;
        assert!(
            d.tick(t, reads(2198))
                .telemetry
                .faults
                .contains(Faults::SENSE)
        );
    }

    #[test]
    fn bad_frames_are_counted_and_answered() {
        let mut b = Board::armed(calibrated());
        let now = b.t_us;
        b.d.on_frame(Err(DecodeError::Version { got: 1 }), now, &mut b.out);
        assert!(matches!(
            b.out.pop(),
            Some(Message::Error { detail: 1, .. })
        ));
        let t = b.tick().telemetry;
        assert!(t.faults.contains(Faults::RX_ERROR));
        assert_eq!(t.rx_errors, 1);
        assert!(!b.tick().telemetry.faults.contains(Faults::RX_ERROR));
    }

    #[test]
    fn get_info_is_answered_with_info_then_calibration() {
        let mut b = Board::new(calibrated());
        b.send(Message::GetInfo);
        assert!(
            matches!(b.out[..], [Message::Info(i), Message::Calibration(c)]
            if i.board_id == 42 && i.rating_mv == 3000 && c.state == CalState::Calibrated)
        );
    }
}
