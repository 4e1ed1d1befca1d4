//! The reference drive v2's analog side as the emulator models it (`hardware/README.md`): the
//! DAC on its 3.000 V reference, the stage V_out = offset + full scale · (code − 2048)/2048,
//! the relay that connects the strip only while the MCU toggles its enable, the op-amp's
//! current limit, the strip's equivalent circuit, and the four ADC channels as counts.
//!
//! [`BoardModel`] holds the board's *true* values, which differ from the design's within the
//! parts' tolerances; a calibration (`ipmc rig calibrate`) measures them.

use crate::Result;
use crate::device::AdcReads;
use crate::options::options;
use crate::protocol::CalValues;
use ipmc_plant::InvalidParameter;
use ipmc_plant::sensors::DriveCircuit;

options! {
    /// A board as built: its true analog values. [`BoardModel::default`] (or
    /// [`BoardModel::builder`]), the setters, [`BoardModelBuilder::build`].
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct BoardModel;
    /// A [`BoardModel`] being set up; [`BoardModelBuilder::build`] checks it.
    pub struct BoardModelBuilder;
    {
        /// The DAC's reference and supply (mV): V_dac = this · code / 4096, never above it.
        /// In (0, 5000] (the board's 5 V supply).
        copy dac_ref_mv: f64,
        /// The stage's true full scale (mV): V_out = offset + this · (code − 2048) / 2048.
        /// Finite, > 0.
        copy stage_fs_mv: f64,
        /// The stage's true offset (mV). Finite, smaller in size than the full scale.
        copy stage_offset_mv: f64,
        /// Current-sense counts per mA (1.0 by design). Finite, > 0.
        copy current_counts_per_ma: f64,
        /// The current channel's count at 0 A (2048 by design). In [0, 4095].
        copy current_zero_counts: f64,
        /// The read-back channel's count at 0 V (2048 by design). In [0, 4095].
        copy readback_zero_counts: f64,
        /// The op-amp's current limit (mA). Finite, > 0.
        copy current_limit_ma: f64,
        /// The relay closes after the enable has been driven this long (ms). At least 1.
        copy relay_on_ms: u32,
        /// The relay opens this long after the enable stops (ms). At least 1.
        copy relay_off_ms: u32,
        /// What shorts the strip while the relay is open (Ω): its NC contacts. Finite, ≥ 0.
        copy discharge_ohm: f64,
        /// A short's resistance (Ω): the shunt and the wiring. Finite, > 0.
        copy short_ohm: f64,
    }
}

impl Default for BoardModel {
    /// A board within its parts' tolerances: the reference 0.1 % low, the stage's gain 0.3 %
    /// low with a 3.2 mV offset, the current sense 1.2 % high with a 3-count zero.
    fn default() -> Self {
        Self {
            dac_ref_mv: 2997.0,
            stage_fs_mv: 2931.2,
            stage_offset_mv: 3.2,
            current_counts_per_ma: 1.012,
            current_zero_counts: 2051.0,
            readback_zero_counts: 2047.0,
            current_limit_ma: 1600.0,
            relay_on_ms: 3,
            relay_off_ms: 5,
            discharge_ohm: 0.05,
            short_ohm: 0.05,
        }
    }
}

impl BoardModelBuilder {
    /// The board, checked.
    ///
    /// # Errors
    /// [`crate::Error::InvalidParameter`] naming the first value out of the range its setter
    /// names: a non-finite or negative value, a zero where the model divides by it, a count
    /// outside the 12-bit ADC, an offset as large as the full scale.
    pub fn build(self) -> Result<BoardModel> {
        let b = self.0;
        let positive = |v: f64| v > 0.0;
        InvalidParameter::check("dac_ref_mv", b.dac_ref_mv, "a value in (0, 5000]", |v| {
            v > 0.0 && v <= 5000.0
        })?;
        InvalidParameter::check("stage_fs_mv", b.stage_fs_mv, "a finite value > 0", positive)?;
        InvalidParameter::check(
            "stage_offset_mv",
            b.stage_offset_mv,
            "a finite value with |offset| < stage_fs_mv",
            |v| v.abs() < b.stage_fs_mv,
        )?;
        InvalidParameter::check(
            "current_counts_per_ma",
            b.current_counts_per_ma,
            "a finite value > 0",
            positive,
        )?;
        for (name, v) in [
            ("current_zero_counts", b.current_zero_counts),
            ("readback_zero_counts", b.readback_zero_counts),
        ] {
            InvalidParameter::check(name, v, "a value in [0, 4095]", |v| {
                (0.0..=4095.0).contains(&v)
            })?;
        }
        InvalidParameter::check(
            "current_limit_ma",
            b.current_limit_ma,
            "a finite value > 0",
            positive,
        )?;
        for (name, ms) in [
            ("relay_on_ms", b.relay_on_ms),
            ("relay_off_ms", b.relay_off_ms),
        ] {
            if ms == 0 {
                return Err(InvalidParameter::new(name, 0.0, "at least 1").into());
            }
        }
        InvalidParameter::check(
            "discharge_ohm",
            b.discharge_ohm,
            "a finite value ≥ 0",
            |v| v >= 0.0,
        )?;
        InvalidParameter::check("short_ohm", b.short_ohm, "a finite value > 0", positive)?;
        Ok(b)
    }
}

impl BoardModel {
    /// The defaults ([`BoardModel::default`]), to change with the setters.
    pub fn builder() -> BoardModelBuilder {
        BoardModelBuilder(Self::default())
    }

    /// The calibration that describes this board exactly (what a perfect `rig calibrate`
    /// finds), with the laser's range `laser_min_um` … + `laser_span_um`.
    pub fn true_calibration(&self, laser_min_um: i32, laser_span_um: u32) -> CalValues {
        CalValues {
            board_id: 1,
            dac_fs_mv: self.stage_fs_mv.round() as u16,
            dac_offset_mv: self.stage_offset_mv.round() as i16,
            current_na_per_count: (1e6 / self.current_counts_per_ma).round() as u32,
            laser_min_um,
            laser_span_um,
        }
    }
}

/// A failure of the board's parts, as the emulator injects it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PartFaults {
    /// The DAC ignores every word from now on.
    pub dac_stuck: bool,
    /// The DAC's output is shut down (the board's mid divider holds it).
    pub dac_shutdown: bool,
    /// The ADC does not answer (its output floats high: every read is invalid).
    pub adc_dead: bool,
    /// The strip is disconnected.
    pub unplugged: bool,
    /// The strip's terminals are shorted.
    pub shorted: bool,
}

/// The board's state, stepped once per millisecond.
#[derive(Debug, Clone)]
pub struct Board {
    model: BoardModel,
    circuit: DriveCircuit,
    code: u16,
    enable_ms: u32,
    idle_ms: u32,
    relay: bool,
    v_c: f64,
    v_term: f64,
    i_ma: f64,
    v_dac_mv: f64,
}

impl Board {
    /// A board at power-up: the DAC at code 0, the relay open, the strip discharged.
    pub fn new(model: BoardModel, circuit: DriveCircuit) -> Self {
        Self {
            model,
            circuit,
            code: 0,
            enable_ms: 0,
            idle_ms: u32::MAX / 2,
            relay: false,
            v_c: 0.0,
            v_term: 0.0,
            i_ma: 0.0,
            v_dac_mv: 0.0,
        }
    }

    /// Whether the relay connects the stage to the strip.
    pub fn stage_on(&self) -> bool {
        self.relay
    }

    /// The voltage on the strip's terminals (V).
    pub fn strip_v(&self) -> f64 {
        self.v_term
    }

    /// The current through the shunt (mA).
    pub fn current_ma(&self) -> f64 {
        self.i_ma
    }

    /// The ADC's reads of this moment, with `noise_counts` added to the current channel.
    pub fn reads(&self, faults: PartFaults, laser_counts: u16, noise_counts: f64) -> AdcReads {
        if faults.adc_dead {
            return AdcReads::default();
        }
        let counts = |x: f64| Some(x.round().clamp(0.0, 4095.0) as u16);
        AdcReads {
            current: counts(
                self.model.current_zero_counts
                    + self.i_ma * self.model.current_counts_per_ma
                    + noise_counts,
            ),
            readback: counts(self.model.readback_zero_counts + self.v_term * 1e3 / 2.0),
            laser: Some(laser_counts),
            dac_monitor: counts(self.v_dac_mv),
        }
    }

    /// One millisecond: the word written and whether the enable is driven, then the relay,
    /// the stage and the strip.
    pub fn step(&mut self, code: Option<u16>, enable: bool, faults: PartFaults) {
        let m = self.model;
        if let Some(c) = code
            && !faults.dac_stuck
        {
            self.code = c.min(4095);
        }
        // The relay and the op-amp's enable follow the charge pump.
        if enable {
            self.enable_ms = self.enable_ms.saturating_add(1);
            self.idle_ms = 0;
        } else {
            self.enable_ms = 0;
            self.idle_ms = self.idle_ms.saturating_add(1);
        }
        if self.enable_ms >= m.relay_on_ms {
            self.relay = true;
        }
        if self.idle_ms >= m.relay_off_ms {
            self.relay = false;
        }
        self.v_dac_mv = if faults.dac_shutdown {
            // 100 kΩ/100 kΩ to the reference and ground, 500 kΩ to ground inside the DAC.
            m.dac_ref_mv / 2.0 * 500.0 / 550.0
        } else {
            (m.dac_ref_mv * f64::from(self.code) / 4096.0).min(m.dac_ref_mv)
        };
        let mid_mv = m.dac_ref_mv / 2.0;
        let v_out = (m.stage_offset_mv + m.stage_fs_mv * (self.v_dac_mv - mid_mv) / mid_mv) * 1e-3;
        let rs = self.circuit.series_resistance_ohm;
        let (c, rp) = (
            self.circuit.capacitance_f,
            self.circuit.leakage_resistance_ohm,
        );
        let lim_a = m.current_limit_ma * 1e-3;
        // Conductances on the strip's terminals: the strip (0 when unplugged) and a short
        // across them (in parallel with the strip, not in place of its resistance).
        let g_s = if faults.unplugged { 0.0 } else { 1.0 / rs };
        let g_sh = if faults.shorted {
            1.0 / m.short_ohm
        } else {
            0.0
        };
        const N: u32 = 20;
        let dt = 1e-3 / f64::from(N);
        let mut i_shunt = 0.0;
        for _ in 0..N {
            let (v_term, through_shunt) = if self.relay {
                // The stage holds v_out unless that takes more than its current limit.
                let want = v_out * g_sh + (v_out - self.v_c) * g_s;
                if g_s + g_sh == 0.0 {
                    (v_out, 0.0)
                } else if want.abs() > lim_a {
                    let i = want.signum() * lim_a;
                    ((i + g_s * self.v_c) / (g_s + g_sh), i)
                } else {
                    (v_out, want)
                }
            } else {
                // K1's NC contacts short the terminals: the strip discharges through them,
                // not through the shunt.
                (self.v_c * m.discharge_ohm / (rs + m.discharge_ohm), 0.0)
            };
            let i_strip = (v_term - self.v_c) * g_s;
            // Explicit Euler: the strip's time constant (3 Ω · 20 mF = 60 ms at the least)
            // is many sub-steps long.
            self.v_c += dt * (i_strip - self.v_c / rp) / c;
            self.v_term = v_term;
            i_shunt = through_shunt;
        }
        self.i_ma = i_shunt * 1e3;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_builder_refuses_bad_values_by_name() {
        assert_eq!(
            BoardModel::builder().build().unwrap(),
            BoardModel::default()
        );
        let b = BoardModel::builder()
            .relay_on_ms(4)
            .short_ohm(0.1)
            .build()
            .unwrap();
        assert_eq!((b.relay_on_ms(), b.short_ohm()), (4, 0.1));
        let name = |b: BoardModelBuilder| match b.build() {
            Err(crate::Error::InvalidParameter(e)) => e.name,
            other => panic!("{other:?}"),
        };
        assert_eq!(
            name(BoardModel::builder().dac_ref_mv(f64::NAN)),
            "dac_ref_mv"
        );
        assert_eq!(name(BoardModel::builder().stage_fs_mv(-1.0)), "stage_fs_mv");
        assert_eq!(
            name(
                BoardModel::builder()
                    .stage_fs_mv(100.0)
                    .stage_offset_mv(-100.0)
            ),
            "stage_offset_mv"
        );
        assert_eq!(
            name(BoardModel::builder().current_counts_per_ma(0.0)),
            "current_counts_per_ma"
        );
        assert_eq!(
            name(BoardModel::builder().readback_zero_counts(4096.0)),
            "readback_zero_counts"
        );
        assert_eq!(
            name(BoardModel::builder().current_limit_ma(f64::INFINITY)),
            "current_limit_ma"
        );
        assert_eq!(name(BoardModel::builder().relay_off_ms(0)), "relay_off_ms");
        assert_eq!(
            name(BoardModel::builder().discharge_ohm(-0.1)),
            "discharge_ohm"
        );
        assert_eq!(name(BoardModel::builder().short_ohm(0.0)), "short_ohm");
    }

    #[test]
    fn the_stage_is_off_until_enabled_and_off_again_after_the_release_time() {
        let mut b = Board::new(BoardModel::default(), DriveCircuit::default());
        let f = PartFaults::default();
        b.step(Some(4095), false, f);
        assert!(!b.stage_on());
        assert!(b.strip_v().abs() < 1e-12);
        for _ in 0..2 {
            b.step(Some(4095), true, f);
            assert!(!b.stage_on());
        }
        b.step(Some(4095), true, f);
        assert!(b.stage_on());
        // Full scale is within the rating whatever the word.
        assert!(b.strip_v() > 2.5 && b.strip_v() < 3.0, "{}", b.strip_v());
        for _ in 0..4 {
            b.step(Some(4095), false, f);
            assert!(b.stage_on());
        }
        b.step(Some(4095), false, f);
        assert!(!b.stage_on());
    }

    #[test]
    fn a_short_sits_at_the_current_limit() {
        let mut b = Board::new(BoardModel::default(), DriveCircuit::default());
        let f = PartFaults {
            shorted: true,
            ..Default::default()
        };
        for _ in 0..10 {
            b.step(Some(4095), true, f);
        }
        assert!((b.current_ma() - 1600.0).abs() < 1.0, "{}", b.current_ma());
    }

    #[test]
    fn a_3_ohm_strip_peaks_near_1_a() {
        let circuit = DriveCircuit {
            series_resistance_ohm: 3.1,
            ..DriveCircuit::default()
        };
        let mut b = Board::new(BoardModel::default(), circuit);
        let f = PartFaults::default();
        let mut peak: f64 = 0.0;
        for k in 0..200 {
            b.step(Some(if k < 6 { 2048 } else { 4095 }), true, f);
            peak = peak.max(b.current_ma());
        }
        assert!(peak > 900.0 && peak < 1000.0, "{peak}");
    }
}
