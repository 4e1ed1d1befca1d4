//! Input design for identification: excitation that puts its power in a chosen band and stays
//! inside the drive limit.
//!
//! - [`multisine`]: a periodic multisine with equal-amplitude lines on the period's FFT grid
//!   (`k / (P ts)`, every line of `[f_lo, f_hi]`), Schroeder's phases
//!   `φ_k = −π k (k − 1) / K` as the start, then crest-factor minimisation by iterative
//!   clipping (Van der Ouderaa, Schoukens & Renneboog 1988: clip the time signal, keep the
//!   phases of its spectrum, restore the amplitude spectrum, repeat; the best iterate is kept),
//!   scaled so that its peak is the limit's. The amplitude spectrum is restored at every
//!   iteration, so it is exactly flat in band and zero outside.
//! - [`prbs_for_band`]: the register length and bit period of a PRBS
//!   ([`ipmc_plant::signals::Signal::prbs`]) for a band: a bit period `Tb` whose spectrum is
//!   within 3 dB up to `f_hi` (`Tb ≤ 0.443 / f_hi`, the half-power point of `sinc²`), and a
//!   period `(2ⁿ − 1) Tb ≥ 1 / f_lo` so that its lines are at most `f_lo` apart.
//!
//! Why here and not in `ipmc_plant::signals`: those are closed-form waveforms of time; these
//! are computed (the multisine needs the crate's own FFT and an optimisation).
//!
//! ```
//! use ipmc_ident::design::{MultisineOptions, multisine};
//! use ipmc_plant::Limit;
//!
//! // 0.1–5 Hz for 60 s at 1 kHz within ±3 V: 295 lines 1/60 Hz apart.
//! let m = multisine((0.1, 5.0), 60.0, 1e-3, &MultisineOptions::default())?;
//! assert_eq!(m.u.len(), 60_000);
//! assert!(m.u.iter().all(|u| u.abs() <= 3.0));
//! assert!(m.crest_factor < m.schroeder_crest_factor);
//! # Ok::<(), ipmc_ident::Error>(())
//! ```

use std::f64::consts::PI;

use ipmc_plant::signals::{PRBS_MAX_BITS, PRBS_MIN_BITS, Signal, sample_count};
use ipmc_plant::{Complex64, Limit};

use crate::fft::{self, Fft};
use crate::{Error, Result};

/// **Assumption.** Iterative-clipping iterations of [`multisine`] (default): 200; the crest
/// factor of a flat multisine levels off by then (≈ 1.4–1.5 from Schroeder's ≈ 1.6–1.7).
pub const DEFAULT_CLIP_ITERATIONS: usize = 200;

/// **Assumption.** Each clipping iteration clips at this fraction of the current peak.
pub const CLIP_FRACTION: f64 = 0.9;

/// The most samples a design writes: 2²⁶ (18.6 h at 1 kHz).
pub const MAX_DESIGN_SAMPLES: usize = 1 << 26;

/// The PRBS bit period is at most this over `f_hi`: the half-power (−3 dB) point of the
/// `sinc²` spectrum of a held random binary signal is at `0.443 / Tb`.
pub const PRBS_HALF_POWER: f64 = 0.443;

/// Settings of [`multisine`], made by [`MultisineOptions::builder`] and checked once by
/// [`MultisineOptionsBuilder::build`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MultisineOptions {
    period_samples: Option<usize>,
    iterations: usize,
    limit: Limit,
}

/// Builder of [`MultisineOptions`]: infallible setters, one [`build`](Self::build).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MultisineOptionsBuilder(MultisineOptions);

impl Default for MultisineOptions {
    fn default() -> Self {
        Self {
            period_samples: None,
            iterations: DEFAULT_CLIP_ITERATIONS,
            limit: Limit::default(),
        }
    }
}

impl MultisineOptions {
    /// The builder, from the defaults.
    pub fn builder() -> MultisineOptionsBuilder {
        MultisineOptionsBuilder::default()
    }
    /// The period in samples; `None`: the whole record.
    pub fn period_samples(&self) -> Option<usize> {
        self.period_samples
    }
    /// Clipping iterations.
    pub fn iterations(&self) -> usize {
        self.iterations
    }
    /// The drive limit.
    pub fn limit(&self) -> Limit {
        self.limit
    }
}

impl MultisineOptionsBuilder {
    /// The period in samples, 4 ..= 2²⁴ (lines `1/(P ts)` apart); `None` (the default): the
    /// whole record. A record longer than the period repeats it (its last period may be
    /// partial).
    pub fn period_samples(mut self, period: Option<usize>) -> Self {
        self.0.period_samples = period;
        self
    }
    /// Clipping iterations (default [`DEFAULT_CLIP_ITERATIONS`]; 0: Schroeder's phases).
    pub fn iterations(mut self, n: usize) -> Self {
        self.0.iterations = n;
        self
    }
    /// The drive limit; the signal's peak is the smaller of its two bounds' magnitudes
    /// (default ±3 V, the paper's).
    pub fn limit(mut self, limit: Limit) -> Self {
        self.0.limit = limit;
        self
    }

    /// The options, every setting checked (the period against the record in [`multisine`]).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a limit that is not finite on both sides of 0 V;
    /// [`Error::SegmentLength`] for a period outside 4 ..= 2²⁴ samples.
    pub fn build(self) -> Result<MultisineOptions> {
        let o = self.0;
        peak_of(&o.limit)?;
        if let Some(p) = o.period_samples {
            check_period(p, p)?;
        }
        Ok(o)
    }
}

/// A designed multisine.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Multisine {
    /// The samples, `u[n]` at `n ts_s`; `max |u|` is the limit's peak, never above it.
    pub u: Vec<f64>,
    /// The sample period (s).
    pub ts_s: f64,
    /// The period (samples).
    pub period_samples: usize,
    /// The excited lines (Hz).
    pub frequency_hz: Vec<f64>,
    /// The lines' common amplitude (V).
    pub line_amplitude_v: f64,
    /// Peak over RMS of one period, after minimisation.
    pub crest_factor: f64,
    /// Peak over RMS with Schroeder's phases (the start).
    pub schroeder_crest_factor: f64,
}

/// A band checked against the grid: `0 < f_lo < f_hi ≤ Nyquist`.
fn check_band(band_hz: (f64, f64), ts_s: f64) -> Result<()> {
    let (lo, hi) = band_hz;
    let nyquist = 0.5 / ts_s;
    let reason = if !(lo.is_finite() && hi.is_finite()) {
        Some("expected finite frequencies".to_string())
    } else if lo <= 0.0 || lo >= hi {
        Some("expected 0 < f_lo < f_hi".to_string())
    } else if hi > nyquist {
        Some(format!(
            "f_hi above the Nyquist frequency {} Hz of ts = {} s",
            ipmc_plant::Num(nyquist),
            ipmc_plant::Num(ts_s)
        ))
    } else {
        None
    };
    match reason {
        Some(reason) => Err(Error::InvalidBand {
            f_lo_hz: lo,
            f_hi_hz: hi,
            reason,
        }),
        None => Ok(()),
    }
}

/// [`Error::SegmentLength`] for a multisine period outside 4 ..= 2²⁴ samples (of `n`).
fn check_period(p: usize, n: usize) -> Result<()> {
    if !(4..=fft::MAX_LEN).contains(&p) {
        return Err(Error::SegmentLength {
            segment_len: p,
            samples: n,
            reason: "expected a period of 4 ..= 2^24 samples",
        });
    }
    Ok(())
}

/// The limit's symmetric peak (V), finite and > 0.
fn peak_of(limit: &Limit) -> Result<f64> {
    let peak = (-limit.min_v()).min(limit.max_v());
    ipmc_plant::InvalidParameter::check(
        "limit_v",
        peak,
        "a finite limit on both sides of 0 V",
        |p| p > 0.0,
    )?;
    Ok(peak)
}

/// Peak over RMS.
fn crest(x: &[f64]) -> f64 {
    let peak = x.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    let rms = (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt();
    peak / rms
}

/// A multisine over `band_hz` for `duration_s` at `ts_s` (see the module docs).
///
/// # Errors
/// [`Error::Plant`] for a bad `ts_s` or `duration_s`; [`Error::InvalidBand`] for a band that
/// is not `0 < f_lo < f_hi ≤ Nyquist` or holds no line of the grid (`1/(P ts)` apart: make
/// the period longer); [`Error::TooFewSamples`] for a record (or period) shorter than 4
/// samples or longer than [`MAX_DESIGN_SAMPLES`] / the FFT's 2²⁴; [`Error::SegmentLength`]
/// for a period longer than the record (the options' own settings are checked by
/// [`MultisineOptionsBuilder::build`]).
pub fn multisine(
    band_hz: (f64, f64),
    duration_s: f64,
    ts_s: f64,
    o: &MultisineOptions,
) -> Result<Multisine> {
    let n = sample_count(duration_s, ts_s)?;
    check_band(band_hz, ts_s)?;
    let peak = (-o.limit.min_v()).min(o.limit.max_v());
    if !(4..=MAX_DESIGN_SAMPLES).contains(&n) {
        return Err(Error::TooFewSamples {
            what: "a multisine record (at most MAX_DESIGN_SAMPLES = 2^26)",
            needed: 4,
            got: n,
        });
    }
    let p = o.period_samples.unwrap_or(n);
    if p > n {
        return Err(Error::SegmentLength {
            segment_len: p,
            samples: n,
            reason: "a multisine period longer than the record",
        });
    }
    check_period(p, n)?;
    let df = 1.0 / (p as f64 * ts_s);
    // A band edge on a line (to rounding) includes it.
    let k_lo = (band_hz.0 / df - 1e-9).ceil().max(1.0) as usize;
    let k_hi = ((band_hz.1 / df + 1e-9).floor() as usize).min((p - 1) / 2);
    if k_hi < k_lo {
        return Err(Error::InvalidBand {
            f_lo_hz: band_hz.0,
            f_hi_hz: band_hz.1,
            reason: format!(
                "no line of the period's grid ({} Hz apart) is in the band: lengthen the period",
                ipmc_plant::Num(df)
            ),
        });
    }
    let lines: Vec<usize> = (k_lo..=k_hi).collect();
    let count = lines.len() as f64;
    let mut plan = Fft::new(p);
    let mut spec = vec![Complex64::new(0.0, 0.0); p];
    // Schroeder: φ_k = −π k (k − 1)/K over the lines' indices 1..K.
    for (i, &k) in lines.iter().enumerate() {
        let j = (i + 1) as f64;
        spec[k] = Complex64::from_polar(1.0, -PI * j * (j - 1.0) / count);
    }
    let mut x = vec![0.0; p];
    let mut full = vec![Complex64::new(0.0, 0.0); p];
    synthesize(&mut plan, &spec, &mut full, &mut x);
    let schroeder = crest(&x);
    let (mut best, mut best_cf) = (x.clone(), schroeder);
    let mut work = vec![Complex64::new(0.0, 0.0); p];
    for _ in 0..o.iterations {
        let level = CLIP_FRACTION * x.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        for (w, v) in work.iter_mut().zip(&x) {
            *w = Complex64::new(v.clamp(-level, level), 0.0);
        }
        plan.forward(&mut work);
        // Keep the phases, restore the flat amplitude in band, nothing outside.
        for v in spec.iter_mut() {
            *v = Complex64::new(0.0, 0.0);
        }
        for &k in &lines {
            let a = work[k];
            spec[k] = if a.norm() > 0.0 {
                a / a.norm()
            } else {
                Complex64::new(1.0, 0.0)
            };
        }
        synthesize(&mut plan, &spec, &mut full, &mut x);
        let cf = crest(&x);
        if cf < best_cf {
            best_cf = cf;
            best.copy_from_slice(&x);
        }
    }
    let max = best.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    let scale = peak / max;
    // Each line of unit phasor is a cosine of amplitude 2/P before scaling.
    let line_amplitude_v = 2.0 / p as f64 * scale;
    let u: Vec<f64> = (0..n)
        .map(|i| (best[i % p] * scale).clamp(-peak, peak))
        .collect();
    Ok(Multisine {
        u,
        ts_s,
        period_samples: p,
        frequency_hz: lines.iter().map(|&k| k as f64 * df).collect(),
        line_amplitude_v,
        crest_factor: best_cf,
        schroeder_crest_factor: schroeder,
    })
}

/// The real signal with the one-sided spectrum `spec` (lines below Nyquist; their mirror is
/// added here) into `x`.
/// `full` is the scratch of the period's length.
fn synthesize(plan: &mut Fft, spec: &[Complex64], full: &mut [Complex64], x: &mut [f64]) {
    let p = spec.len();
    full.copy_from_slice(spec);
    for k in 1..p.div_ceil(2) {
        if spec[k].norm_sqr() > 0.0 {
            full[p - k] = spec[k].conj();
        }
    }
    plan.inverse(full);
    for (v, z) in x.iter_mut().zip(full.iter()) {
        *v = z.re;
    }
}

/// A PRBS chosen for a band.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct PrbsDesign {
    /// The register length (period `2ⁿ − 1` bits).
    pub bits: u32,
    /// Samples per bit.
    pub samples_per_bit: usize,
    /// The bit period (s), a whole number of samples.
    pub bit_period_s: f64,
    /// One period of the sequence (s).
    pub period_s: f64,
    /// The half-power frequency `0.443 / Tb` (Hz), at or above `f_hi`.
    pub half_power_hz: f64,
    /// The signal, `±` the limit's peak ([`Signal::prbs`], seed 1).
    #[cfg_attr(feature = "serde", serde(skip))]
    pub signal: Signal,
}

/// The PRBS for `band_hz` at `ts_s` within `limit` (see the module docs).
///
/// # Errors
/// [`Error::InvalidBand`] for a band that is not `0 < f_lo < f_hi ≤ 0.443/ts_s` (a bit is at
/// least a sample) or that needs more than a 32-bit register; [`Error::InvalidParameter`] for
/// a limit that is not finite on both sides of 0 V; [`Error::Plant`] for a bad `ts_s`.
pub fn prbs_for_band(band_hz: (f64, f64), ts_s: f64, limit: &Limit) -> Result<PrbsDesign> {
    if !(ts_s.is_finite() && ts_s > 0.0) {
        return Err(ipmc_plant::Error::InvalidSamplePeriod { ts_s }.into());
    }
    check_band(band_hz, ts_s)?;
    let peak = peak_of(limit)?;
    let (lo, hi) = band_hz;
    let m = (PRBS_HALF_POWER / (hi * ts_s)).floor();
    if m < 1.0 {
        return Err(Error::InvalidBand {
            f_lo_hz: lo,
            f_hi_hz: hi,
            reason: format!(
                "a PRBS bit of one sample is flat to 3 dB only up to {} Hz (0.443/ts)",
                ipmc_plant::Num(PRBS_HALF_POWER / ts_s)
            ),
        });
    }
    let samples_per_bit = m.min(MAX_DESIGN_SAMPLES as f64) as usize;
    let bit_period_s = samples_per_bit as f64 * ts_s;
    let bits_needed = 1.0 / (lo * bit_period_s) + 1.0;
    let bits = (PRBS_MIN_BITS..=PRBS_MAX_BITS)
        .find(|&b| 2f64.powi(b as i32) >= bits_needed)
        .ok_or_else(|| Error::InvalidBand {
            f_lo_hz: lo,
            f_hi_hz: hi,
            reason: "lines f_lo apart need a register longer than 32 bits: raise f_lo".into(),
        })?;
    let signal = Signal::prbs(bits, peak, bit_period_s, 1)?;
    Ok(PrbsDesign {
        bits,
        samples_per_bit,
        bit_period_s,
        period_s: ((1u64 << bits) - 1) as f64 * bit_period_s,
        half_power_hz: PRBS_HALF_POWER / bit_period_s,
        signal,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimised_crest_factor_beats_schroeder_and_stays_in_the_limit() {
        for band in [(0.1, 5.0), (1.0, 20.0)] {
            let m = multisine(band, 6.0, 1e-3, &MultisineOptions::default()).unwrap();
            assert!(m.frequency_hz.len() >= 20);
            assert!(m.crest_factor < m.schroeder_crest_factor, "{m:?}");
            assert!(m.crest_factor < 1.6, "crest {}", m.crest_factor);
            let max = m.u.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
            assert!(max <= 3.0 && max > 3.0 * (1.0 - 1e-12));
        }
    }
}
