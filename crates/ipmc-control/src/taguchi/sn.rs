//! Signal-to-noise ratios of one run's replicate responses, and the cap on them in averages.

use std::fmt;

use crate::{Error, Result};

/// The clamp applied to S/N values (in dB) before they are averaged into main effects and the
/// predicted S/N: a failed run (S/N = −∞) counts as `-SN_CAP_DB`, a perfect one (+∞) as
/// `SN_CAP_DB`. Finite responses give S/N within about ±3 300 dB, so this ranks every level
/// with a failed run below every level without one.
pub const SN_CAP_DB: f64 = 1.0e6;

/// The signal-to-noise ratio of one run's replicate responses, in dB; higher is better for all
/// three. See [`smaller_the_better`], [`larger_the_better`] and [`nominal_the_best`] for the
/// formulas and the special cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum SignalToNoise {
    /// −10 log10(mean(y²)): for errors and costs (an MSE, an overshoot).
    #[default]
    SmallerTheBetter,
    /// −10 log10(mean(1/y²)): for quantities to maximise (a bandwidth, a margin).
    LargerTheBetter,
    /// 10 log10(ȳ²/s²) with the sample variance s²: for consistency around a target.
    NominalTheBest,
}

impl SignalToNoise {
    /// The S/N of `responses` (the replicates of one run), in dB.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if there are fewer responses than
    /// [`SignalToNoise::min_replicates`].
    pub fn ratio(self, responses: &[f64]) -> Result<f64> {
        match self {
            Self::SmallerTheBetter => smaller_the_better(responses),
            Self::LargerTheBetter => larger_the_better(responses),
            Self::NominalTheBest => nominal_the_best(responses),
        }
    }

    /// The fewest replicates the ratio is defined for: 1, or 2 for nominal-the-best (the
    /// sample variance divides by n − 1).
    #[must_use]
    pub const fn min_replicates(self) -> usize {
        match self {
            Self::SmallerTheBetter | Self::LargerTheBetter => 1,
            Self::NominalTheBest => 2,
        }
    }

    /// A name for tables: `"smaller-the-better"`, `"larger-the-better"`, `"nominal-the-best"`.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Self::SmallerTheBetter => "smaller-the-better",
            Self::LargerTheBetter => "larger-the-better",
            Self::NominalTheBest => "nominal-the-best",
        }
    }
}

impl fmt::Display for SignalToNoise {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Checks that there are at least `min` responses.
pub(super) fn check_count(responses: &[f64], min: usize, expected: &'static str) -> Result<()> {
    if responses.len() >= min {
        Ok(())
    } else {
        Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "responses.len",
            value: responses.len() as f64,
            expected,
        }))
    }
}

/// Whether every response is finite.
pub(super) fn all_finite(responses: &[f64]) -> bool {
    responses.iter().all(|y| y.is_finite())
}

/// Smaller-the-better S/N, in dB: −10 log10(mean(y²)).
///
/// Computed with the responses scaled by their largest magnitude, so huge or tiny (finite)
/// responses neither overflow nor underflow. All-zero responses give +∞ (perfect); any
/// non-finite response gives −∞ (the worst).
///
/// # Errors
/// [`Error::InvalidParameter`] if `responses` is empty.
pub fn smaller_the_better(responses: &[f64]) -> Result<f64> {
    check_count(responses, 1, "at least 1 response")?;
    if !all_finite(responses) {
        return Ok(f64::NEG_INFINITY);
    }
    let m = responses.iter().fold(0.0_f64, |m, y| m.max(y.abs()));
    if m <= 0.0 {
        return Ok(f64::INFINITY);
    }
    let n = responses.len() as f64;
    let ms = responses.iter().map(|y| (y / m).powi(2)).sum::<f64>() / n;
    // mean(y²) = m² · mean((y/m)²)
    Ok(-20.0 * m.log10() - 10.0 * ms.log10())
}

/// Larger-the-better S/N, in dB: −10 log10(mean(1/y²)).
///
/// Computed with the responses scaled by their smallest magnitude (no overflow). A zero
/// response gives −∞ (1/0² is infinite), as does any non-finite response.
///
/// # Errors
/// [`Error::InvalidParameter`] if `responses` is empty.
pub fn larger_the_better(responses: &[f64]) -> Result<f64> {
    check_count(responses, 1, "at least 1 response")?;
    if !all_finite(responses) {
        return Ok(f64::NEG_INFINITY);
    }
    let m = responses.iter().fold(f64::INFINITY, |m, y| m.min(y.abs()));
    if m <= 0.0 {
        return Ok(f64::NEG_INFINITY);
    }
    let n = responses.len() as f64;
    let ms = responses.iter().map(|y| (m / y).powi(2)).sum::<f64>() / n;
    // mean(1/y²) = mean((m/y)²) / m²
    Ok(20.0 * m.log10() - 10.0 * ms.log10())
}

/// Nominal-the-best S/N, in dB: 10 log10(ȳ²/s²), with ȳ the mean and s² the **sample**
/// variance Σ(y − ȳ)²/(n − 1) (the plain Taguchi form, without the s²/n bias correction).
///
/// Scale-invariant; computed on the responses divided by their largest magnitude. Identical
/// non-zero responses (s² = 0) give +∞; a zero mean (including all-zero responses) gives −∞,
/// as does any non-finite response.
///
/// # Errors
/// [`Error::InvalidParameter`] if there are fewer than 2 responses: one replicate has no
/// sample variance.
pub fn nominal_the_best(responses: &[f64]) -> Result<f64> {
    check_count(
        responses,
        2,
        "at least 2 responses (the sample variance divides by n − 1)",
    )?;
    if !all_finite(responses) {
        return Ok(f64::NEG_INFINITY);
    }
    let m = responses.iter().fold(0.0_f64, |m, y| m.max(y.abs()));
    if m <= 0.0 {
        return Ok(f64::NEG_INFINITY);
    }
    let n = responses.len() as f64;
    let mean = responses.iter().map(|y| y / m).sum::<f64>() / n;
    let var = responses
        .iter()
        .map(|y| (y / m - mean).powi(2))
        .sum::<f64>()
        / (n - 1.0);
    if var <= 0.0 {
        return Ok(f64::INFINITY);
    }
    Ok(10.0 * (mean * mean / var).log10())
}

/// An S/N value as it enters averages: NaN → −[`SN_CAP_DB`], ±∞ → ±[`SN_CAP_DB`].
pub(super) fn capped(sn: f64) -> f64 {
    if sn.is_nan() {
        -SN_CAP_DB
    } else {
        sn.clamp(-SN_CAP_DB, SN_CAP_DB)
    }
}
