//! The empirical frequency response of a uniformly sampled recording by Welch's method.
//!
//! [`welch_frf`] cuts `u` and `y` into segments of [`WelchOptions::segment_len`] samples
//! (default [`default_segment_len`]: the longest power of two that leaves at least
//! [`DEFAULT_MIN_AVERAGES`] = 8 averages) overlapping by [`WelchOptions::overlap`] (default
//! 50 %), removes each segment's mean ([`Detrend::Constant`], the default, or its straight
//! line), multiplies by a periodic Hann window, and averages the one-sided auto- and
//! cross-spectral densities `Puu`, `Pyy`, `Puy = E[conj(U) Y]` (scipy's `welch`/`csd`
//! conventions: density scaling, segments that do not fit at the end are dropped). Then
//!
//! - `H1 = Puy / Puu`, its magnitude and its unwrapped phase in degrees;
//! - the magnitude-squared coherence `γ² = |Puy|² / (Puu Pyy)`;
//! - the approximate standard deviation of `|H|` (Bendat & Piersol, *Random Data*, eq. 9.90):
//!   `std(|H|) ≈ |H| √(1 − γ²) / (|γ| √(2 n_avg))`. It counts the overlapping segments as
//!   independent; with a Hann window at 50 % overlap their correlation (0.167) makes the
//!   effective count ≈ 5 % smaller.
//!
//! The frequency grid is `k / (segment_len · ts_s)` for `k = 1 ..= segment_len/2`: 0 Hz (where
//! detrending leaves nothing) is left out, and so is any bin where the input has no power
//! (below `1e-14` of the strongest bin: the gaps of a multisine's or a PRBS's spectrum).
//!
//! **Periodic excitation** (a multisine, a PRBS): use segments of two or more whole periods.
//! The periodic Hann window leaks a line only into the two adjacent bins, which then hold no
//! line, so the estimate at each line is unbiased; the bins between lines hold the average of
//! their neighbours, with a coherence near 1 all the same (the leakage repeats in every
//! segment). Segments that are not whole periods bias every bin by leakage.
//!
//! Segments of any length are transformed by the crate's own FFT: radix-2 for powers of two,
//! Bluestein's algorithm otherwise. Every buffer is allocated once per call.
//!
//! ```
//! use ipmc_ident::dataset::Dataset;
//! use ipmc_ident::frf::{WelchOptions, welch_frf};
//! use ipmc_plant::{TransferFunction, signals::Signal};
//!
//! // A first-order lag at 100 Hz driven by a PRBS for 60 s.
//! let plant = TransferFunction::new(vec![0.1], vec![1.0, -0.9], 0.01)?;
//! let u = Signal::prbs(10, 1.0, 0.01, 1)?.sample(0.01, 60.0)?;
//! let y = plant.forced_response(&u)?;
//! let frf = welch_frf(&Dataset::new(u, y, 0.01)?, &WelchOptions::default())?;
//! assert!(frf.n_averages >= 8);
//! let model = plant.freq_response(&frf.frequency_hz)?;
//! for (k, h) in model.iter().enumerate() {
//!     assert!((frf.response[k] - h).norm() < 0.05 * h.norm());
//!     assert!(frf.coherence[k] > 0.99);
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::f64::consts::PI;

use ipmc_plant::Complex64;

use crate::dataset::Dataset;
use crate::fft::{self, Fft};
use crate::{Error, Result};

/// **Assumption.** The default segment length leaves at least this many averages.
pub const DEFAULT_MIN_AVERAGES: usize = 8;

/// **Assumption.** The default overlap of consecutive segments: 50 %, Welch's choice for a
/// Hann window (the variance is then within ~5 % of independent segments').
pub const DEFAULT_OVERLAP: f64 = 0.5;

/// The shortest segment accepted: 16 samples (8 frequencies).
pub const MIN_SEGMENT_LEN: usize = 16;

/// The longest segment accepted: 2²⁴ samples.
pub const MAX_SEGMENT_LEN: usize = fft::MAX_LEN;

/// Input bins below this fraction of the strongest one carry no information and are dropped.
const NO_POWER: f64 = 1e-14;

/// What is removed from each segment before windowing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum Detrend {
    /// Nothing.
    None,
    /// The segment's mean (scipy's `detrend='constant'`, the default).
    #[default]
    Constant,
    /// The segment's least-squares straight line (scipy's `detrend='linear'`): also a slow
    /// drift.
    Linear,
}

/// Settings of [`welch_frf`]; the defaults are the documented assumptions above. Made by
/// [`WelchOptions::builder`], checked once by [`WelchOptionsBuilder::build`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WelchOptions {
    segment_len: Option<usize>,
    overlap: f64,
    detrend: Detrend,
}

/// Builder of [`WelchOptions`]: infallible setters, one [`build`](Self::build).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WelchOptionsBuilder(WelchOptions);

impl Default for WelchOptions {
    fn default() -> Self {
        Self {
            segment_len: None,
            overlap: DEFAULT_OVERLAP,
            detrend: Detrend::Constant,
        }
    }
}

impl WelchOptions {
    /// The builder, from the defaults.
    pub fn builder() -> WelchOptionsBuilder {
        WelchOptionsBuilder::default()
    }
    /// Samples per segment; `None`: [`default_segment_len`] of the record.
    pub fn segment_len(&self) -> Option<usize> {
        self.segment_len
    }
    /// The fraction of a segment shared with the next.
    pub fn overlap(&self) -> f64 {
        self.overlap
    }
    /// What is removed per segment.
    pub fn detrend(&self) -> Detrend {
        self.detrend
    }
}

impl WelchOptionsBuilder {
    /// Samples per segment (any length in [`MIN_SEGMENT_LEN`] ..= [`MAX_SEGMENT_LEN`], at most
    /// the record's); `None` (the default): [`default_segment_len`] of the record.
    pub fn segment_len(mut self, len: Option<usize>) -> Self {
        self.0.segment_len = len;
        self
    }
    /// The fraction of a segment shared with the next, in `[0, 0.95]` (default
    /// [`DEFAULT_OVERLAP`]); the overlap in samples is `floor(overlap · segment_len)`.
    pub fn overlap(mut self, overlap: f64) -> Self {
        self.0.overlap = overlap;
        self
    }
    /// What to remove per segment (default [`Detrend::Constant`]).
    pub fn detrend(mut self, detrend: Detrend) -> Self {
        self.0.detrend = detrend;
        self
    }

    /// The options, every setting checked (the segment against the record in [`welch_frf`]).
    ///
    /// # Errors
    /// [`Error::SegmentLength`] for a segment shorter than [`MIN_SEGMENT_LEN`] or longer than
    /// [`MAX_SEGMENT_LEN`]; [`Error::InvalidParameter`] for an overlap outside `[0, 0.95]`.
    pub fn build(self) -> Result<WelchOptions> {
        let o = self.0;
        if let Some(len) = o.segment_len {
            let reason = if len < MIN_SEGMENT_LEN {
                Some("expected at least MIN_SEGMENT_LEN = 16 samples")
            } else if len > MAX_SEGMENT_LEN {
                Some("expected at most MAX_SEGMENT_LEN = 2^24 samples")
            } else {
                None
            };
            if let Some(reason) = reason {
                return Err(Error::SegmentLength {
                    segment_len: len,
                    samples: 0,
                    reason,
                });
            }
        }
        ipmc_plant::InvalidParameter::check(
            "overlap",
            o.overlap,
            "a fraction in [0, 0.95]",
            |v| (0.0..=0.95).contains(&v),
        )?;
        Ok(o)
    }
}

/// The default segment length for `samples` samples: the longest power of two that gives at
/// least [`DEFAULT_MIN_AVERAGES`] segments at 50 % overlap (`2·samples/L − 1 ≥ 8`, i.e.
/// `L ≤ 2·samples/9`), capped at [`MAX_SEGMENT_LEN`]; `None` when that is shorter than
/// [`MIN_SEGMENT_LEN`] (fewer than 72 samples).
pub fn default_segment_len(samples: usize) -> Option<usize> {
    let most = (2 * samples / (DEFAULT_MIN_AVERAGES + 1)).min(MAX_SEGMENT_LEN);
    if most < MIN_SEGMENT_LEN {
        return None;
    }
    // The largest power of two ≤ most.
    Some(1 << (usize::BITS - 1 - most.leading_zeros()))
}

/// The empirical frequency response and what it rests on, one entry per frequency.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Frf {
    /// The sample period of the recording (s).
    pub ts_s: f64,
    /// Samples per segment.
    pub segment_len: usize,
    /// Segments averaged.
    pub n_averages: usize,
    /// The frequencies (Hz), ascending.
    pub frequency_hz: Vec<f64>,
    /// `H1 = Puy/Puu`.
    #[cfg_attr(feature = "serde", serde(skip))]
    pub response: Vec<Complex64>,
    /// `|H1|` (output units per input unit).
    pub magnitude: Vec<f64>,
    /// The phase of `H1` in degrees, unwrapped from the lowest frequency up.
    pub phase_deg: Vec<f64>,
    /// The magnitude-squared coherence `γ²` in `[0, 1]`.
    pub coherence: Vec<f64>,
    /// The approximate standard deviation of `|H1|` (see the module docs).
    pub magnitude_std: Vec<f64>,
    /// The input's one-sided power spectral density (input units² per Hz).
    pub puu: Vec<f64>,
    /// The output's one-sided power spectral density.
    pub pyy: Vec<f64>,
    /// The one-sided cross-spectral density `E[conj(U) Y]`.
    #[cfg_attr(feature = "serde", serde(skip))]
    pub puy: Vec<Complex64>,
}

impl Frf {
    /// The number of frequencies.
    pub fn len(&self) -> usize {
        self.frequency_hz.len()
    }

    /// True when there are no frequencies (never, for a result of [`welch_frf`]).
    pub fn is_empty(&self) -> bool {
        self.frequency_hz.is_empty()
    }
}

/// The magnitude and the unwrapped phase in degrees of a frequency response (for a model's
/// response over an [`Frf`]'s grid, to draw or compare).
pub fn bode(response: &[Complex64]) -> (Vec<f64>, Vec<f64>) {
    let magnitude = response.iter().map(|h| h.norm()).collect();
    let phase = unwrap_deg(response.iter().map(|h| h.arg()));
    (magnitude, phase)
}

/// Phases in radians, unwrapped (jumps above π folded by multiples of 2π), in degrees.
fn unwrap_deg(phases_rad: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut out = Vec::new();
    let mut previous: Option<f64> = None;
    for p in phases_rad {
        let mut q = p;
        if let Some(prev) = previous {
            q -= 2.0 * PI * ((q - prev) / (2.0 * PI)).round();
        }
        previous = Some(q);
        out.push(q.to_degrees());
    }
    out
}

/// The segments' summed auto- and cross-spectra, and the windowed input's energy before and
/// after detrending (none left means no power).
struct Sums {
    suu: Vec<f64>,
    syy: Vec<f64>,
    suy: Vec<Complex64>,
    raw_energy: f64,
    detrended_energy: f64,
}

/// Sums the spectra of `n_averages` segments of `window.len()` samples, `step` apart.
fn averaged_spectra(
    data: &Dataset,
    detrend: Detrend,
    window: &[f64],
    step: usize,
    n_averages: usize,
) -> Sums {
    let len = window.len();
    let bins = len / 2 + 1;
    let mut fft = Fft::new(len);
    let mut z = vec![Complex64::new(0.0, 0.0); len];
    let (mut suu, mut syy) = (vec![0.0; bins], vec![0.0; bins]);
    let mut suy = vec![Complex64::new(0.0, 0.0); bins];
    let (mut raw_energy, mut detrended_energy) = (0.0, 0.0);
    let (u, y) = (data.u(), data.y());
    for s in 0..n_averages {
        let start = s * step;
        let (us, ys) = (&u[start..start + len], &y[start..start + len]);
        let (du, dy) = (trend(us, detrend), trend(ys, detrend));
        let c = (len as f64 - 1.0) / 2.0;
        for k in 0..len {
            let x = k as f64 - c;
            let uk = us[k] - du.0 - du.1 * x;
            let yk = ys[k] - dy.0 - dy.1 * x;
            raw_energy += (us[k] * window[k]).powi(2);
            detrended_energy += (uk * window[k]).powi(2);
            z[k] = Complex64::new(uk * window[k], yk * window[k]);
        }
        fft.forward(&mut z);
        // Two real transforms from one complex one: U_k = (Z_k + conj Z_{L−k})/2,
        // Y_k = (Z_k − conj Z_{L−k})/(2i).
        for k in 0..bins {
            let (a, b) = (z[k], z[(len - k) % len].conj());
            let uk = (a + b) * 0.5;
            let yk = (a - b) * Complex64::new(0.0, -0.5);
            suu[k] += uk.norm_sqr();
            syy[k] += yk.norm_sqr();
            suy[k] += uk.conj() * yk;
        }
    }
    Sums {
        suu,
        syy,
        suy,
        raw_energy,
        detrended_energy,
    }
}

/// The empirical frequency response of `data` (see the module docs).
///
/// # Errors
/// - [`Error::TooFewSamples`] for a record too short for the default segment (72 samples);
/// - [`Error::SegmentLength`] for a segment longer than the record (the options' own
///   settings are checked by [`WelchOptionsBuilder::build`]);
/// - [`Error::NoInputPower`] when the input (after detrending) is zero in every segment;
/// - [`Error::Numerical`] should a spectrum not be finite (data near `f64::MAX`).
///
/// Non-finite samples cannot reach here: [`Dataset`] refuses them.
pub fn welch_frf(data: &Dataset, o: &WelchOptions) -> Result<Frf> {
    let n = data.len();
    let len = match o.segment_len {
        Some(len) => len,
        None => default_segment_len(n).ok_or(Error::TooFewSamples {
            what: "a Welch frequency response with the default segment",
            needed: MIN_SEGMENT_LEN * (DEFAULT_MIN_AVERAGES + 1) / 2,
            got: n,
        })?,
    };
    if len > n {
        return Err(Error::SegmentLength {
            segment_len: len,
            samples: n,
            reason: "longer than the record",
        });
    }
    let noverlap = ((o.overlap * len as f64).floor() as usize).min(len - 1);
    let step = len - noverlap;
    let n_averages = (n - noverlap) / step;

    // Periodic Hann (scipy's get_window('hann', L)).
    let window: Vec<f64> = (0..len)
        .map(|k| 0.5 - 0.5 * (2.0 * PI * k as f64 / len as f64).cos())
        .collect();
    let bins = len / 2 + 1;
    let Sums {
        suu,
        syy,
        suy,
        raw_energy,
        detrended_energy,
    } = averaged_spectra(data, o.detrend, &window, step, n_averages);
    let fs = 1.0 / data.ts_s();
    let w2: f64 = window.iter().map(|w| w * w).sum();
    let scale = 1.0 / (fs * w2 * n_averages as f64);
    let peak = suu.iter().skip(1).fold(0.0_f64, |m, &v| m.max(v));
    // Rounding leaves ~1e-32 of a constant input's energy after the mean is removed.
    if peak <= 0.0 || detrended_energy <= 1e-20 * raw_energy {
        return Err(Error::NoInputPower {
            what: "the input (after detrending each segment)",
        });
    }
    let mut out = Frf {
        ts_s: data.ts_s(),
        segment_len: len,
        n_averages,
        frequency_hz: Vec::with_capacity(bins),
        response: Vec::with_capacity(bins),
        magnitude: Vec::with_capacity(bins),
        phase_deg: Vec::new(),
        coherence: Vec::with_capacity(bins),
        magnitude_std: Vec::with_capacity(bins),
        puu: Vec::with_capacity(bins),
        pyy: Vec::with_capacity(bins),
        puy: Vec::with_capacity(bins),
    };
    for k in 1..bins {
        if suu[k] <= NO_POWER * peak {
            continue;
        }
        // One-sided: every bin but the Nyquist one (L even) counts twice.
        let side = if len % 2 == 0 && k == len / 2 {
            1.0
        } else {
            2.0
        };
        let (puu, pyy, puy) = (
            suu[k] * scale * side,
            syy[k] * scale * side,
            suy[k] * scale * side,
        );
        let h = puy / puu;
        let coherence = if pyy > 0.0 {
            (puy.norm_sqr() / (puu * pyy)).min(1.0)
        } else {
            0.0
        };
        let magnitude = h.norm();
        let std = if coherence > 0.0 {
            magnitude * (1.0 - coherence).sqrt()
                / (coherence.sqrt() * (2.0 * n_averages as f64).sqrt())
        } else {
            f64::INFINITY
        };
        out.frequency_hz.push(k as f64 * fs / len as f64);
        out.response.push(h);
        out.magnitude.push(magnitude);
        out.coherence.push(coherence);
        out.magnitude_std.push(std);
        out.puu.push(puu);
        out.pyy.push(pyy);
        out.puy.push(puy);
    }
    out.phase_deg = unwrap_deg(out.response.iter().map(|h| h.arg()));
    let finite = out
        .response
        .iter()
        .all(|h| h.re.is_finite() && h.im.is_finite())
        && out.pyy.iter().all(|v| v.is_finite());
    if !finite {
        return Err(Error::Numerical {
            what: "the Welch spectra",
        });
    }
    Ok(out)
}

/// The segment's trend `(mean, slope per sample about the centre)` to subtract.
fn trend(x: &[f64], detrend: Detrend) -> (f64, f64) {
    let n = x.len() as f64;
    match detrend {
        Detrend::None => (0.0, 0.0),
        Detrend::Constant => (x.iter().sum::<f64>() / n, 0.0),
        Detrend::Linear => {
            let mean = x.iter().sum::<f64>() / n;
            let c = (n - 1.0) / 2.0;
            let (mut sxy, mut sxx) = (0.0, 0.0);
            for (k, v) in x.iter().enumerate() {
                let t = k as f64 - c;
                sxy += t * (v - mean);
                sxx += t * t;
            }
            (mean, sxy / sxx)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_segment_leaves_eight_averages() {
        assert_eq!(default_segment_len(71), None);
        assert_eq!(default_segment_len(72), Some(16));
        assert_eq!(default_segment_len(60_000), Some(8192));
        for n in [72, 100, 1000, 60_000, 1 << 20] {
            let l = default_segment_len(n).unwrap();
            assert!(l.is_power_of_two());
            assert!((n - l / 2) / (l / 2) >= DEFAULT_MIN_AVERAGES, "n = {n}");
            // The next power of two would leave fewer.
            assert!((2 * l > n) || (n - l) / l < DEFAULT_MIN_AVERAGES, "n = {n}");
        }
    }

    #[test]
    fn unwraps_phase() {
        let p = unwrap_deg([3.0, -3.0, -2.5, 2.9].into_iter());
        assert!((p[1] - (2.0 * PI - 3.0).to_degrees()).abs() < 1e-9);
        assert!(p.windows(2).all(|w| (w[1] - w[0]).abs() < 180.0));
    }
}
