//! Taguchi-method parameter search: orthogonal arrays, signal-to-noise ratios, main effects
//! and an iterative, range-shrinking refinement.
//!
//! The paper tunes the PID gains Kp, Ki, Kd and the MRAC adaptation gains γ1…γ4 "by the
//! Taguchi method". This module implements that method generically, for any objective:
//!
//! - [`Array`] names the standard orthogonal arrays [`L9`] (3⁴), [`L18`] (2¹×3⁷, of which the
//!   seven 3-level columns are used) and [`L27`] (3¹³), with levels 0, 1, 2;
//! - [`Factor`] is one parameter to tune: a range `low..=high` on a [`Scale`] (linear, or
//!   logarithmic for gains that span decades), giving the three levels low, middle, high;
//! - [`SignalToNoise`] picks the S/N ratio of one run's replicate responses:
//!   [`smaller_the_better`], [`larger_the_better`] or [`nominal_the_best`];
//! - [`main_effects`] gives, for each factor, the mean S/N at each level ([`MainEffect`]), the
//!   best level and the delta (max − min) ranking of the factors;
//! - [`TaguchiSearch`] runs the array, predicts the best level combination, evaluates it (the
//!   confirmation run), shrinks every factor's range around its best level and repeats. It
//!   returns a [`TaguchiResult`] with the best evaluated point and, per iteration, an
//!   [`IterationRecord`] (the levels, every run's [`Evaluation`] and the main-effects table: what
//!   a CLI prints as "the S/N table"), and why it stopped ([`Termination`]).
//!
//! # Conventions
//!
//! - **S/N in decibels, higher is better**, for all three ratios. The nominal-the-best ratio
//!   uses the *sample* variance (divisor n − 1), so it needs at least two replicates.
//! - **Failed runs are the worst.** A run whose responses are not all finite (a diverging closed
//!   loop returning NaN or ∞) has S/N = −∞. In the level averages every S/N is clamped to
//!   ±[`SN_CAP_DB`] (10⁶ dB, far beyond the ≈ ±3 300 dB any finite response can give), so a
//!   failed run drags its levels far below every level without failures and never poisons a
//!   table with NaN, and a perfect run (S/N = +∞, e.g. a zero error) counts as +10⁶ dB.
//! - **The best point is the evaluated one with the highest S/N** (ties: the first evaluated),
//!   over all runs and confirmation runs of all iterations; a failed run is never the best.
//! - **Refinement.** Each factor's next range is its best level ± `shrink` × the current
//!   half-width, measured on the factor's scale (in ln x for [`Scale::Log`]). The window is
//!   kept inside the original `low..=high` by *translating* it (its width is kept), so levels
//!   never leave the range the caller allowed and log-scaled levels stay positive. With
//!   `shrink` ≥ 0.5 the new window covers every point nearer to the best level than to the
//!   others, so an optimum bracketed by the levels is not lost; smaller values converge faster
//!   but can lose it.
//!
//! # Example
//!
//! Minimise the bowl (x − 2)² + (y + 1)² over \[−5, 5\]² with an L9 array. The objective
//! returns one response per parameter vector, a squared error: smaller is better.
//!
//! ```
//! use ipmc_control::taguchi::{Array, Factor, SignalToNoise, TaguchiSearch, Termination};
//!
//! # fn main() -> ipmc_control::Result<()> {
//! let factors = [Factor::linear("x", -5.0, 5.0)?, Factor::linear("y", -5.0, 5.0)?];
//! let search = TaguchiSearch::new()
//!     .with_array(Array::L9)
//!     .with_sn(SignalToNoise::SmallerTheBetter)
//!     .with_iterations(30)
//!     .with_shrink(0.5);
//! let result = search.run(&factors, |p| {
//!     vec![(p[0] - 2.0).powi(2) + (p[1] + 1.0).powi(2)]
//! })?;
//! assert!((result.best[0] - 2.0).abs() < 1e-3);
//! assert!((result.best[1] + 1.0).abs() < 1e-3);
//! assert_eq!(result.termination, Termination::Converged);
//! // The S/N table of the first iteration: factor x's mean S/N at each level, its best level.
//! let first = &result.history[0];
//! println!("x: {:?} -> level {}", first.effects[0].mean_sn, first.effects[0].best_level);
//! # Ok(())
//! # }
//! ```

use std::fmt;

use rayon::prelude::*;

use crate::{Error, Result};
use ipmc_plant::InvalidParameter;

/// Number of levels of every factor: low (0), middle (1), high (2).
pub const LEVELS: usize = 3;

/// The clamp applied to S/N values (in dB) before they are averaged into main effects and the
/// predicted S/N: a failed run (S/N = −∞) counts as `-SN_CAP_DB`, a perfect one (+∞) as
/// `SN_CAP_DB`. Finite responses give S/N within about ±3 300 dB, so this ranks every level
/// with a failed run below every level without one.
pub const SN_CAP_DB: f64 = 1.0e6;

/// Default number of refinement iterations of a [`TaguchiSearch`].
pub const DEFAULT_ITERATIONS: usize = 20;

/// Default shrink factor of a [`TaguchiSearch`]: the new half-width is half the current one.
pub const DEFAULT_SHRINK: f64 = 0.5;

/// Default relative tolerance of a [`TaguchiSearch`]: stop once every factor's range is
/// narrower than this fraction of its original width (on the factor's scale).
pub const DEFAULT_TOLERANCE: f64 = 1.0e-4;

/// The standard L9(3⁴) orthogonal array: 9 runs, 4 three-level columns (levels 0, 1, 2).
pub const L9: [[u8; 4]; 9] = [
    [0, 0, 0, 0],
    [0, 1, 1, 1],
    [0, 2, 2, 2],
    [1, 0, 1, 2],
    [1, 1, 2, 0],
    [1, 2, 0, 1],
    [2, 0, 2, 1],
    [2, 1, 0, 2],
    [2, 2, 1, 0],
];

/// The standard L18(2¹×3⁷) orthogonal array: 18 runs; column 0 has two levels (0, 1), columns
/// 1…7 three levels (0, 1, 2). A [`TaguchiSearch`] uses only the seven 3-level columns
/// (columns 2…8 in the usual 1-based numbering), as every [`Factor`] has three levels.
pub const L18: [[u8; 8]; 18] = [
    [0, 0, 0, 0, 0, 0, 0, 0],
    [0, 0, 1, 1, 1, 1, 1, 1],
    [0, 0, 2, 2, 2, 2, 2, 2],
    [0, 1, 0, 0, 1, 1, 2, 2],
    [0, 1, 1, 1, 2, 2, 0, 0],
    [0, 1, 2, 2, 0, 0, 1, 1],
    [0, 2, 0, 1, 0, 2, 1, 2],
    [0, 2, 1, 2, 1, 0, 2, 0],
    [0, 2, 2, 0, 2, 1, 0, 1],
    [1, 0, 0, 2, 2, 1, 1, 0],
    [1, 0, 1, 0, 0, 2, 2, 1],
    [1, 0, 2, 1, 1, 0, 0, 2],
    [1, 1, 0, 1, 2, 0, 2, 1],
    [1, 1, 1, 2, 0, 1, 0, 2],
    [1, 1, 2, 0, 1, 2, 1, 0],
    [1, 2, 0, 2, 1, 2, 0, 1],
    [1, 2, 1, 0, 2, 0, 1, 2],
    [1, 2, 2, 1, 0, 1, 2, 0],
];

/// The standard L27(3¹³) orthogonal array: 27 runs, 13 three-level columns (levels 0, 1, 2).
///
/// With a, b, c the base-3 digits of the run index, the columns are a, b, a+b, 2a+b, c, a+c,
/// 2a+c, b+c, a+b+c, 2a+b+c, 2b+c, a+2b+c, 2a+2b+c (mod 3): Taguchi's table.
pub const L27: [[u8; 13]; 27] = [
    [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
    [0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1],
    [0, 0, 0, 0, 2, 2, 2, 2, 2, 2, 2, 2, 2],
    [0, 1, 1, 1, 0, 0, 0, 1, 1, 1, 2, 2, 2],
    [0, 1, 1, 1, 1, 1, 1, 2, 2, 2, 0, 0, 0],
    [0, 1, 1, 1, 2, 2, 2, 0, 0, 0, 1, 1, 1],
    [0, 2, 2, 2, 0, 0, 0, 2, 2, 2, 1, 1, 1],
    [0, 2, 2, 2, 1, 1, 1, 0, 0, 0, 2, 2, 2],
    [0, 2, 2, 2, 2, 2, 2, 1, 1, 1, 0, 0, 0],
    [1, 0, 1, 2, 0, 1, 2, 0, 1, 2, 0, 1, 2],
    [1, 0, 1, 2, 1, 2, 0, 1, 2, 0, 1, 2, 0],
    [1, 0, 1, 2, 2, 0, 1, 2, 0, 1, 2, 0, 1],
    [1, 1, 2, 0, 0, 1, 2, 1, 2, 0, 2, 0, 1],
    [1, 1, 2, 0, 1, 2, 0, 2, 0, 1, 0, 1, 2],
    [1, 1, 2, 0, 2, 0, 1, 0, 1, 2, 1, 2, 0],
    [1, 2, 0, 1, 0, 1, 2, 2, 0, 1, 1, 2, 0],
    [1, 2, 0, 1, 1, 2, 0, 0, 1, 2, 2, 0, 1],
    [1, 2, 0, 1, 2, 0, 1, 1, 2, 0, 0, 1, 2],
    [2, 0, 2, 1, 0, 2, 1, 0, 2, 1, 0, 2, 1],
    [2, 0, 2, 1, 1, 0, 2, 1, 0, 2, 1, 0, 2],
    [2, 0, 2, 1, 2, 1, 0, 2, 1, 0, 2, 1, 0],
    [2, 1, 0, 2, 0, 2, 1, 1, 0, 2, 2, 1, 0],
    [2, 1, 0, 2, 1, 0, 2, 2, 1, 0, 0, 2, 1],
    [2, 1, 0, 2, 2, 1, 0, 0, 2, 1, 1, 0, 2],
    [2, 2, 1, 0, 0, 2, 1, 2, 1, 0, 1, 0, 2],
    [2, 2, 1, 0, 1, 0, 2, 0, 2, 1, 2, 1, 0],
    [2, 2, 1, 0, 2, 1, 0, 1, 0, 2, 0, 2, 1],
];

/// An orthogonal array for 3-level factors. Factors are assigned to its 3-level columns in
/// order; an array with more columns than factors uses the first ones.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Array {
    /// [`L9`]: 9 runs, up to 4 factors (enough for the PID's Kp, Ki, Kd and for γ1…γ4).
    #[default]
    L9,
    /// [`L18`]: 18 runs, up to 7 factors (its 2-level column is not used).
    L18,
    /// [`L27`]: 27 runs, up to 13 factors.
    L27,
}

impl Array {
    /// All arrays, smallest first.
    pub const ALL: [Self; 3] = [Self::L9, Self::L18, Self::L27];

    /// The usual name: `"L9"`, `"L18"`, `"L27"`.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Self::L9 => "L9",
            Self::L18 => "L18",
            Self::L27 => "L27",
        }
    }

    /// Number of runs (rows).
    #[must_use]
    pub const fn runs(self) -> usize {
        match self {
            Self::L9 => L9.len(),
            Self::L18 => L18.len(),
            Self::L27 => L27.len(),
        }
    }

    /// Number of 3-level columns: the most factors the array can take (4, 7, 13).
    #[must_use]
    pub const fn columns(self) -> usize {
        match self {
            Self::L9 => 4,
            Self::L18 => 7,
            Self::L27 => 13,
        }
    }

    /// The 3-level columns of run `run` (levels 0, 1, 2), or `None` past the last run. For
    /// [`Array::L18`] the 2-level first column is left out.
    #[must_use]
    pub fn row(self, run: usize) -> Option<&'static [u8]> {
        match self {
            Self::L9 => L9.get(run).map(|r| &r[..]),
            Self::L18 => L18.get(run).map(|r| &r[1..]),
            Self::L27 => L27.get(run).map(|r| &r[..]),
        }
    }
}

impl fmt::Display for Array {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// How a factor's range is spread over its three levels and shrunk by the refinement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Scale {
    /// Levels low, (low + high)/2, high; ranges shrink in x.
    #[default]
    Linear,
    /// Levels low, √(low·high) (the geometric mean), high; ranges shrink in ln x. For gains
    /// spanning decades; needs `low > 0`.
    Log,
}

impl Scale {
    /// x → the coordinate the range is measured in (x, or ln x).
    fn forward(self, x: f64) -> f64 {
        match self {
            Self::Linear => x,
            Self::Log => x.ln(),
        }
    }

    /// The inverse of [`Scale::forward`].
    fn inverse(self, u: f64) -> f64 {
        match self {
            Self::Linear => u,
            Self::Log => u.exp(),
        }
    }

    /// The three levels of `low..=high`.
    fn levels(self, low: f64, high: f64) -> [f64; LEVELS] {
        let middle = match self {
            Self::Linear => 0.5 * low + 0.5 * high,
            Self::Log => low.sqrt() * high.sqrt(),
        };
        [low, middle.clamp(low, high), high]
    }
}

/// One parameter to tune: a name, a range `low < high` and a [`Scale`]. Its levels are low,
/// middle and high ([`Factor::levels`]). Built validated by [`Factor::new`].
#[derive(Debug, Clone, PartialEq)]
pub struct Factor {
    name: String,
    low: f64,
    high: f64,
    scale: Scale,
}

impl Factor {
    /// A factor over `low..=high`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if `low` or `high` is not finite, `high <= low`, the width
    /// `high − low` overflows, or the scale is [`Scale::Log`] and `low <= 0`.
    pub fn new(name: impl Into<String>, low: f64, high: f64, scale: Scale) -> Result<Self> {
        let low = ipmc_plant::InvalidParameter::check("factor.low", low, "finite", |_| true)?;
        let high = ipmc_plant::InvalidParameter::check(
            "factor.high",
            high,
            "finite, greater than low, with a finite high − low",
            |h| h > low && (h - low).is_finite(),
        )?;
        if scale == Scale::Log {
            ipmc_plant::InvalidParameter::check(
                "factor.low",
                low,
                "> 0 for a log-scaled factor",
                |l| l > 0.0,
            )?;
        }
        Ok(Self {
            name: name.into(),
            low,
            high,
            scale,
        })
    }

    /// A [`Scale::Linear`] factor; see [`Factor::new`].
    ///
    /// # Errors
    /// As [`Factor::new`].
    pub fn linear(name: impl Into<String>, low: f64, high: f64) -> Result<Self> {
        Self::new(name, low, high, Scale::Linear)
    }

    /// A [`Scale::Log`] factor; see [`Factor::new`].
    ///
    /// # Errors
    /// As [`Factor::new`].
    pub fn log(name: impl Into<String>, low: f64, high: f64) -> Result<Self> {
        Self::new(name, low, high, Scale::Log)
    }

    /// The name (e.g. `"kp"`).
    #[must_use]
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The lower end of the range.
    #[must_use]
    pub fn low(&self) -> f64 {
        self.low
    }

    /// The upper end of the range.
    #[must_use]
    pub fn high(&self) -> f64 {
        self.high
    }

    /// The scale.
    #[must_use]
    pub fn scale(&self) -> Scale {
        self.scale
    }

    /// The three levels over the whole range: low, middle (arithmetic or geometric mean), high.
    #[must_use]
    pub fn levels(&self) -> [f64; LEVELS] {
        self.scale.levels(self.low, self.high)
    }
}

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
fn check_count(responses: &[f64], min: usize, expected: &'static str) -> Result<()> {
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
fn all_finite(responses: &[f64]) -> bool {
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
fn capped(sn: f64) -> f64 {
    if sn.is_nan() {
        -SN_CAP_DB
    } else {
        sn.clamp(-SN_CAP_DB, SN_CAP_DB)
    }
}

/// One factor's row of the main-effects (response) table.
///
/// [`mean_sn`](Self::mean_sn) and [`delta`](Self::delta) are the ranking's scores, in which a
/// failed run counts as −[`SN_CAP_DB`]; what a table shows is
/// [`failed_runs`](Self::failed_runs) and [`finite_mean_sn`](Self::finite_mean_sn), which hold
/// no such sentinel.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct MainEffect {
    /// The mean S/N (dB) over the runs at level 0, 1, 2, each S/N clamped to ±[`SN_CAP_DB`]
    /// (so a level with a failed run scores about −10⁶/(runs per level) dB): the score that
    /// ranks the levels.
    pub mean_sn: [f64; LEVELS],
    /// The runs at each level that failed (S/N NaN or −∞: no usable cost).
    pub failed_runs: [usize; LEVELS],
    /// The runs at each level (the array's runs over 3).
    pub runs: [usize; LEVELS],
    /// The mean S/N (dB) over each level's finite runs; `None` where none is finite (every
    /// run failed, or was perfect: S/N +∞).
    pub finite_mean_sn: [Option<f64>; LEVELS],
    /// The level with the highest mean S/N (ties: the middle level first, then the lower).
    pub best_level: usize,
    /// The spread max − min of `mean_sn`: how much the factor matters.
    pub delta: f64,
    /// The factor's place in the delta ranking: 1 for the largest delta (ties: the earlier
    /// factor ranks first).
    pub rank: usize,
}

/// Checks that `factors` factors fit the 3-level columns of `array`.
fn check_factor_count(array: Array, factors: usize) -> Result<()> {
    if factors == 0 {
        Err(Error::Tuning {
            reason: "no factors to tune".to_owned(),
        })
    } else if factors > array.columns() {
        Err(Error::Tuning {
            reason: format!(
                "{factors} factors do not fit the {} three-level columns of {array}",
                array.columns()
            ),
        })
    } else {
        Ok(())
    }
}

/// The main-effects table of `factors` factors assigned to the first 3-level columns of
/// `array`, from the S/N of each run (`sn[i]` for run `i`, in dB).
///
/// For each factor and level, the mean S/N over the runs at that level (each S/N clamped to
/// ±[`SN_CAP_DB`] first; NaN counts as −[`SN_CAP_DB`], the worst); the best level is the one
/// with the highest mean; the delta (max − min) ranks the factors ([`ranking`]).
///
/// # Errors
/// [`Error::Tuning`] if `factors` is 0 or exceeds [`Array::columns`], or `sn` does not have
/// one value per run.
pub fn main_effects(array: Array, factors: usize, sn: &[f64]) -> Result<Vec<MainEffect>> {
    check_factor_count(array, factors)?;
    if sn.len() != array.runs() {
        return Err(Error::Tuning {
            reason: format!(
                "{array} has {} runs but {} S/N values were given",
                array.runs(),
                sn.len()
            ),
        });
    }
    let mut effects: Vec<MainEffect> = (0..factors)
        .map(|column| {
            let mut sum = [0.0; LEVELS];
            let mut count = [0_usize; LEVELS];
            let mut failed_runs = [0_usize; LEVELS];
            let mut finite_sum = [0.0; LEVELS];
            let mut finite_count = [0_usize; LEVELS];
            for (run, &value) in sn.iter().enumerate() {
                if let Some(&level) = array.row(run).and_then(|row| row.get(column)) {
                    let level = usize::from(level);
                    sum[level] += capped(value);
                    count[level] += 1;
                    if value.is_nan() || value == f64::NEG_INFINITY {
                        failed_runs[level] += 1;
                    } else if value.is_finite() {
                        finite_sum[level] += value;
                        finite_count[level] += 1;
                    }
                }
            }
            let mut mean_sn = [0.0; LEVELS];
            for ((mean, s), c) in mean_sn.iter_mut().zip(sum).zip(count) {
                *mean = if c > 0 { s / c as f64 } else { -SN_CAP_DB };
            }
            let finite_mean_sn: [Option<f64>; LEVELS] = std::array::from_fn(|level| {
                (finite_count[level] > 0).then(|| finite_sum[level] / finite_count[level] as f64)
            });
            let mut best_level = 1;
            for level in [0, 2] {
                if mean_sn[level] > mean_sn[best_level] {
                    best_level = level;
                }
            }
            let max = mean_sn.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let min = mean_sn.iter().copied().fold(f64::INFINITY, f64::min);
            MainEffect {
                mean_sn,
                failed_runs,
                runs: count,
                finite_mean_sn,
                best_level,
                delta: max - min,
                rank: 0,
            }
        })
        .collect();
    let mut order: Vec<usize> = (0..factors).collect();
    order.sort_by(|&a, &b| effects[b].delta.total_cmp(&effects[a].delta));
    for (place, &factor) in order.iter().enumerate() {
        effects[factor].rank = place + 1;
    }
    Ok(effects)
}

/// The factor indices from the most to the least influential (by [`MainEffect::rank`]).
#[must_use]
pub fn ranking(effects: &[MainEffect]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..effects.len()).collect();
    order.sort_by_key(|&i| effects[i].rank);
    order
}

/// The additive-model prediction of the S/N at the best levels:
/// T + Σ (mean S/N at the best level − T), with T the mean (clamped) S/N of all runs.
fn predicted_sn(sn: &[f64], effects: &[MainEffect]) -> f64 {
    let n = sn.len().max(1) as f64;
    let total = sn.iter().map(|&v| capped(v)).sum::<f64>() / n;
    total
        + effects
            .iter()
            .map(|e| e.mean_sn[e.best_level] - total)
            .sum::<f64>()
}

/// Why a [`TaguchiSearch`] stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Termination {
    /// It ran the configured number of iterations.
    MaxIterations,
    /// Every factor's range shrank below the relative tolerance.
    Converged,
}

/// One evaluated parameter vector: a run of the array or a confirmation run.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// The level (0, 1, 2) of each factor.
    pub levels: Vec<usize>,
    /// The parameter vector given to the objective (one value per factor).
    pub parameters: Vec<f64>,
    /// The replicate responses the objective returned.
    pub responses: Vec<f64>,
    /// Their S/N in dB (−∞ if a response is not finite).
    pub sn: f64,
}

impl Evaluation {
    /// The mean of the replicate responses (not finite if a response is not).
    #[must_use]
    pub fn mean_response(&self) -> f64 {
        self.responses.iter().sum::<f64>() / self.responses.len().max(1) as f64
    }

    /// Whether every response is finite (a failed run is not).
    #[must_use]
    pub fn is_finite(&self) -> bool {
        all_finite(&self.responses)
    }
}

/// One iteration of a [`TaguchiSearch`]: everything needed to print its S/N table.
#[derive(Debug, Clone, PartialEq)]
pub struct IterationRecord {
    /// The iteration number, from 1.
    pub iteration: usize,
    /// The three levels (low, middle, high) of each factor in this iteration.
    pub levels: Vec<[f64; LEVELS]>,
    /// One evaluation per run of the array, in run order.
    pub rows: Vec<Evaluation>,
    /// The main-effects table, one entry per factor.
    pub effects: Vec<MainEffect>,
    /// The best level of each factor (from `effects`).
    pub best_levels: Vec<usize>,
    /// The additive-model S/N predicted at `best_levels`, in dB.
    pub predicted_sn: f64,
    /// The evaluation at `best_levels` (the confirmation run).
    pub confirmation: Evaluation,
    /// The run of the array that already had `best_levels`, if any: its evaluation was reused
    /// rather than repeated.
    pub confirmation_row: Option<usize>,
}

impl IterationRecord {
    /// The factor indices from the most to the least influential in this iteration.
    #[must_use]
    pub fn ranking(&self) -> Vec<usize> {
        ranking(&self.effects)
    }
}

/// The outcome of [`TaguchiSearch::run`].
#[derive(Debug, Clone, PartialEq)]
pub struct TaguchiResult {
    /// The evaluated parameter vector with the highest S/N.
    pub best: Vec<f64>,
    /// The mean of its replicate responses.
    pub best_response: f64,
    /// Its S/N in dB.
    pub best_sn: f64,
    /// How many times the objective was called.
    pub evaluations: usize,
    /// How many iterations ran.
    pub iterations: usize,
    /// One record per iteration.
    pub history: Vec<IterationRecord>,
    /// Why the search stopped.
    pub termination: Termination,
}

/// The iterative Taguchi search. Build with [`TaguchiSearch::new`] and the `with_*` settings
/// (each checked when set), then [`run`](TaguchiSearch::run) it.
///
/// Per iteration: evaluate every run of the array (in parallel, results in run order), compute
/// each run's S/N and the main effects, take each factor's best level, evaluate that
/// combination (unless it is a run already), keep the best evaluated point, then shrink every
/// range around its best level (see the [module docs](self)). Stop after the configured
/// iterations or once every range is narrower than `tolerance` × its original width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaguchiSearch {
    array: Array,
    iterations: usize,
    shrink: f64,
    sn: SignalToNoise,
    replicates: usize,
    tolerance: f64,
}

impl Default for TaguchiSearch {
    fn default() -> Self {
        Self::new()
    }
}

impl TaguchiSearch {
    /// The defaults: [`Array::L9`], [`DEFAULT_ITERATIONS`] iterations, shrink
    /// [`DEFAULT_SHRINK`], [`SignalToNoise::SmallerTheBetter`], 1 replicate, tolerance
    /// [`DEFAULT_TOLERANCE`].
    #[must_use]
    pub const fn new() -> Self {
        Self {
            array: Array::L9,
            iterations: DEFAULT_ITERATIONS,
            shrink: DEFAULT_SHRINK,
            sn: SignalToNoise::SmallerTheBetter,
            replicates: 1,
            tolerance: DEFAULT_TOLERANCE,
        }
    }

    /// The orthogonal array.
    #[must_use]
    pub const fn with_array(mut self, array: Array) -> Self {
        self.array = array;
        self
    }

    /// The most iterations to run (at least 1; checked by [`run`](TaguchiSearch::run)).
    #[must_use]
    pub const fn with_iterations(mut self, iterations: usize) -> Self {
        self.iterations = iterations;
        self
    }

    /// The shrink factor f: the next range is the best level ± f × the current half-width
    /// (0 < f < 1; checked by [`run`](TaguchiSearch::run)).
    #[must_use]
    pub const fn with_shrink(mut self, shrink: f64) -> Self {
        self.shrink = shrink;
        self
    }

    /// The S/N ratio that ranks the runs.
    #[must_use]
    pub const fn with_sn(mut self, sn: SignalToNoise) -> Self {
        self.sn = sn;
        self
    }

    /// How many replicate responses the objective returns per parameter vector (e.g. one per
    /// reference signal). [`run`](TaguchiSearch::run) checks every reply against it, and
    /// nominal-the-best needs at least 2 (checked by `run`, as the settings may come in any
    /// order). At least 1.
    #[must_use]
    pub const fn with_replicates(mut self, replicates: usize) -> Self {
        self.replicates = replicates;
        self
    }

    /// The relative tolerance: stop once every factor's range is narrower than this fraction
    /// of its original width (on the factor's scale), in [0, 1); 0 never stops early.
    /// Checked by [`run`](TaguchiSearch::run).
    #[must_use]
    pub const fn with_tolerance(mut self, tolerance: f64) -> Self {
        self.tolerance = tolerance;
        self
    }

    /// Checks the settings together, once ([`run`](TaguchiSearch::run) does).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `iterations` or `replicates` (0), `shrink` (not in
    /// (0, 1)), `tolerance` (not in [0, 1)), or `replicates` below what the S/N ratio needs.
    pub fn check(&self) -> Result<()> {
        for (name, v) in [
            ("iterations", self.iterations),
            ("replicates", self.replicates),
        ] {
            if v == 0 {
                return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                    name,
                    value: 0.0,
                    expected: "at least 1",
                }));
            }
        }
        InvalidParameter::check("shrink", self.shrink, "in (0, 1)", |f| f > 0.0 && f < 1.0)?;
        InvalidParameter::check("tolerance", self.tolerance, "in [0, 1)", |t| {
            (0.0..1.0).contains(&t)
        })?;
        Ok(())
    }

    /// The orthogonal array.
    #[must_use]
    pub const fn array(&self) -> Array {
        self.array
    }

    /// The most iterations.
    #[must_use]
    pub const fn iterations(&self) -> usize {
        self.iterations
    }

    /// The shrink factor.
    #[must_use]
    pub const fn shrink(&self) -> f64 {
        self.shrink
    }

    /// The S/N ratio.
    #[must_use]
    pub const fn sn(&self) -> SignalToNoise {
        self.sn
    }

    /// The replicate responses expected per evaluation.
    #[must_use]
    pub const fn replicates(&self) -> usize {
        self.replicates
    }

    /// The relative tolerance.
    #[must_use]
    pub const fn tolerance(&self) -> f64 {
        self.tolerance
    }

    /// Scores one evaluation, checking the number of responses.
    fn evaluate(
        &self,
        iteration: usize,
        run: Option<usize>,
        levels: Vec<usize>,
        parameters: Vec<f64>,
        responses: Vec<f64>,
    ) -> Result<Evaluation> {
        if responses.len() != self.replicates {
            let what =
                run.map_or_else(|| "the confirmation run".to_owned(), |r| format!("run {r}"));
            return Err(Error::Tuning {
                reason: format!(
                    "iteration {iteration}, {what}: the objective returned {} responses, \
                     expected {} (the replicates setting)",
                    responses.len(),
                    self.replicates
                ),
            });
        }
        let sn = self.sn.ratio(&responses)?;
        Ok(Evaluation {
            levels,
            parameters,
            responses,
            sn,
        })
    }

    /// Runs the search over `factors` (assigned to the array's first columns, in order).
    /// `objective` returns the replicate responses for one parameter vector (one value per
    /// factor, in the order of `factors`); it is called from several threads at once.
    ///
    /// # Errors
    /// - [`Error::Tuning`] if `factors` is empty or has more entries than the array has
    ///   3-level columns, if the objective returns a number of responses other than the
    ///   replicates setting, or if every evaluation failed (no finite responses at all);
    /// - [`Error::InvalidParameter`] for a setting out of range ([`TaguchiSearch::check`]) or
    ///   if the S/N ratio needs more replicates than configured (nominal-the-best with 1).
    pub fn run<F>(&self, factors: &[Factor], objective: F) -> Result<TaguchiResult>
    where
        F: Fn(&[f64]) -> Vec<f64> + Sync,
    {
        self.check()?;
        let k = factors.len();
        check_factor_count(self.array, k)?;
        if self.replicates < self.sn.min_replicates() {
            return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "replicates",
                value: self.replicates as f64,
                expected: "at least 2 for nominal-the-best",
            }));
        }
        // Level indices of each run for the k factors.
        let design: Vec<Vec<usize>> = (0..self.array.runs())
            .filter_map(|run| self.array.row(run))
            .map(|row| row.iter().take(k).map(|&l| usize::from(l)).collect())
            .collect();

        let mut ranges: Vec<(f64, f64)> = factors.iter().map(|f| (f.low, f.high)).collect();
        let mut best: Option<(Vec<f64>, f64, f64)> = None;
        let mut evaluations = 0;
        let mut history = Vec::new();
        let mut termination = Termination::MaxIterations;

        for iteration in 1..=self.iterations {
            let levels: Vec<[f64; LEVELS]> = factors
                .iter()
                .zip(&ranges)
                .map(|(f, &(lo, hi))| f.scale.levels(lo, hi))
                .collect();
            let at = |run_levels: &[usize]| -> Vec<f64> {
                run_levels
                    .iter()
                    .zip(&levels)
                    .map(|(&l, values)| values[l])
                    .collect()
            };
            let parameters: Vec<Vec<f64>> = design.iter().map(|run| at(run)).collect();
            let responses: Vec<Vec<f64>> = parameters.par_iter().map(|p| objective(p)).collect();
            evaluations += parameters.len();

            let rows = design
                .iter()
                .zip(parameters)
                .zip(responses)
                .enumerate()
                .map(|(run, ((lv, p), y))| self.evaluate(iteration, Some(run), lv.clone(), p, y))
                .collect::<Result<Vec<_>>>()?;
            let sn: Vec<f64> = rows.iter().map(|r| r.sn).collect();
            let effects = main_effects(self.array, k, &sn)?;
            let best_levels: Vec<usize> = effects.iter().map(|e| e.best_level).collect();
            let predicted = predicted_sn(&sn, &effects);

            let confirmation_row = design.iter().position(|run| *run == best_levels);
            let confirmation = match confirmation_row.and_then(|run| rows.get(run)) {
                Some(row) => row.clone(),
                None => {
                    let p = at(&best_levels);
                    let y = objective(&p);
                    evaluations += 1;
                    self.evaluate(iteration, None, best_levels.clone(), p, y)?
                }
            };

            for candidate in rows.iter().chain(std::iter::once(&confirmation)) {
                let better = candidate.is_finite()
                    && best.as_ref().is_none_or(|(_, _, sn)| candidate.sn > *sn);
                if better {
                    best = Some((
                        candidate.parameters.clone(),
                        candidate.mean_response(),
                        candidate.sn,
                    ));
                }
            }

            // Shrink every range around its best level, translated into the original range.
            let mut converged = true;
            for (((f, range), values), &b) in factors
                .iter()
                .zip(ranges.iter_mut())
                .zip(&levels)
                .zip(&best_levels)
            {
                let s = f.scale;
                let (u_min, u_max) = (s.forward(f.low), s.forward(f.high));
                let half = 0.5 * (s.forward(range.1) - s.forward(range.0)) * self.shrink;
                let centre = s.forward(values[b]);
                let (mut a, mut c) = (centre - half, centre + half);
                if a < u_min {
                    c += u_min - a;
                    a = u_min;
                }
                if c > u_max {
                    a -= c - u_max;
                    c = u_max;
                }
                let lo = if a <= u_min {
                    f.low
                } else {
                    s.inverse(a).clamp(f.low, f.high)
                };
                let hi = if c >= u_max {
                    f.high
                } else {
                    s.inverse(c).clamp(lo, f.high)
                };
                *range = (lo, hi);
                converged &= s.forward(hi) - s.forward(lo) < self.tolerance * (u_max - u_min);
            }

            history.push(IterationRecord {
                iteration,
                levels,
                rows,
                effects,
                best_levels,
                predicted_sn: predicted,
                confirmation,
                confirmation_row,
            });
            if converged {
                termination = Termination::Converged;
                break;
            }
        }

        let (best, best_response, best_sn) = best.ok_or_else(|| Error::Tuning {
            reason: format!(
                "all {evaluations} evaluations returned non-finite responses (diverged?)"
            ),
        })?;
        Ok(TaguchiResult {
            best,
            best_response,
            best_sn,
            evaluations,
            iterations: history.len(),
            history,
            termination,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::{assert_abs_diff_eq, assert_relative_eq};
    use std::collections::HashMap;
    use std::sync::atomic::{AtomicUsize, Ordering};

    fn is_pos_inf(x: f64) -> bool {
        x.is_infinite() && x > 0.0
    }

    fn is_neg_inf(x: f64) -> bool {
        x.is_infinite() && x < 0.0
    }

    /// Every pair of columns has every level pair, each equally often.
    fn assert_orthogonal<const C: usize>(table: &[[u8; C]], levels: &[usize; C]) {
        for i in 0..C {
            for j in (i + 1)..C {
                let mut counts: HashMap<(u8, u8), usize> = HashMap::new();
                for row in table {
                    *counts.entry((row[i], row[j])).or_default() += 1;
                }
                assert_eq!(counts.len(), levels[i] * levels[j], "columns {i}, {j}");
                let expected = table.len() / (levels[i] * levels[j]);
                assert!(
                    counts.values().all(|&c| c == expected),
                    "columns {i}, {j}: {counts:?}"
                );
            }
        }
    }

    #[test]
    fn arrays_are_orthogonal() {
        assert_orthogonal(&L9, &[3; 4]);
        let mut l18_levels = [3; 8];
        l18_levels[0] = 2;
        assert_orthogonal(&L18, &l18_levels);
        assert_orthogonal(&L27, &[3; 13]);
    }

    #[test]
    fn array_views_have_the_three_level_columns() {
        for array in Array::ALL {
            let rows: Vec<&[u8]> = (0..array.runs()).filter_map(|r| array.row(r)).collect();
            assert_eq!(rows.len(), array.runs(), "{array}");
            assert!(array.row(array.runs()).is_none());
            for row in &rows {
                assert_eq!(row.len(), array.columns(), "{array}");
                assert!(row.iter().all(|&l| usize::from(l) < LEVELS));
            }
            // Each level appears equally often in every column.
            for col in 0..array.columns() {
                for level in 0..3u8 {
                    let n = rows.iter().filter(|r| r[col] == level).count();
                    assert_eq!(n, array.runs() / 3, "{array} column {col}");
                }
            }
        }
        assert_eq!(Array::L18.row(4), Some(&L18[4][1..]));
        assert_eq!(Array::L27.to_string(), "L27");
        assert_eq!(Array::default(), Array::L9);
    }

    #[test]
    fn l27_is_the_standard_table() {
        // Rows 4 and 10 of Taguchi's table (1-based levels).
        let row4 = [1, 2, 2, 2, 1, 1, 1, 2, 2, 2, 3, 3, 3];
        let row10 = [2, 1, 2, 3, 1, 2, 3, 1, 2, 3, 1, 2, 3];
        assert!(L27[3].iter().zip(row4).all(|(&a, b)| a + 1 == b));
        assert!(L27[9].iter().zip(row10).all(|(&a, b)| a + 1 == b));
        // The first four columns are L9, each row three times.
        for (i, row) in L27.iter().enumerate() {
            assert_eq!(row[..4], L9[i / 3], "run {i}");
        }
    }

    #[test]
    fn factor_levels() {
        let f = Factor::linear("kp", 1.0, 3.0).unwrap();
        assert_eq!(f.name(), "kp");
        assert_eq!(f.scale(), Scale::Linear);
        let l = f.levels();
        assert_relative_eq!(l[0], 1.0);
        assert_relative_eq!(l[1], 2.0);
        assert_relative_eq!(l[2], 3.0);
        let g = Factor::log("gamma1", 1e-3, 1e3).unwrap();
        let l = g.levels();
        assert_relative_eq!(l[0], 1e-3);
        assert_relative_eq!(l[1], 1.0, max_relative = 1e-12);
        assert_relative_eq!(l[2], 1e3);
        assert_relative_eq!(g.low(), 1e-3);
        assert_relative_eq!(g.high(), 1e3);
    }

    #[test]
    fn bad_factors_are_typed_errors() {
        let invalid = |r: Result<Factor>, which: &str| match r {
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter { name, .. })) => {
                assert_eq!(name, which)
            }
            other => panic!("expected InvalidParameter({which}), got {other:?}"),
        };
        invalid(Factor::linear("x", f64::NAN, 1.0), "factor.low");
        invalid(Factor::linear("x", 0.0, f64::INFINITY), "factor.high");
        invalid(Factor::linear("x", 1.0, 1.0), "factor.high");
        invalid(Factor::linear("x", 2.0, 1.0), "factor.high");
        invalid(Factor::linear("x", -f64::MAX, f64::MAX), "factor.high");
        invalid(Factor::log("x", 0.0, 1.0), "factor.low");
        invalid(Factor::log("x", -1.0, 1.0), "factor.low");
        assert!(Factor::linear("x", -1.0, 1.0).is_ok());
    }

    #[test]
    fn sn_formulas_match_hand_values() {
        // mean(y²) = 14/3
        assert_relative_eq!(
            smaller_the_better(&[1.0, 2.0, 3.0]).unwrap(),
            -10.0 * (14.0_f64 / 3.0).log10(),
            max_relative = 1e-12
        );
        assert_abs_diff_eq!(smaller_the_better(&[0.1]).unwrap(), 20.0, epsilon = 1e-12);
        assert_abs_diff_eq!(
            smaller_the_better(&[-10.0]).unwrap(),
            -20.0,
            epsilon = 1e-12
        );
        // mean(1/y²) = (1 + 1/4)/2 = 0.625
        assert_relative_eq!(
            larger_the_better(&[1.0, 2.0]).unwrap(),
            -10.0 * 0.625_f64.log10(),
            max_relative = 1e-12
        );
        assert_abs_diff_eq!(larger_the_better(&[10.0]).unwrap(), 20.0, epsilon = 1e-12);
        // ȳ = 10, s² = (1 + 0 + 1)/2 = 1 (sample variance)
        assert_abs_diff_eq!(
            nominal_the_best(&[9.0, 10.0, 11.0]).unwrap(),
            20.0,
            epsilon = 1e-12
        );
        // ȳ = 1.5, s² = 0.5
        assert_relative_eq!(
            nominal_the_best(&[1.0, 2.0]).unwrap(),
            10.0 * (2.25_f64 / 0.5).log10(),
            max_relative = 1e-12
        );
        // Scale invariance, and no overflow for huge responses.
        assert_abs_diff_eq!(
            nominal_the_best(&[9e300, 10e300, 11e300]).unwrap(),
            20.0,
            epsilon = 1e-9
        );
        assert_abs_diff_eq!(
            smaller_the_better(&[1e200]).unwrap(),
            -4000.0,
            epsilon = 1e-9
        );
        assert_abs_diff_eq!(
            larger_the_better(&[1e-200]).unwrap(),
            -4000.0,
            epsilon = 1e-9
        );
        // The enum dispatches.
        assert_abs_diff_eq!(
            SignalToNoise::NominalTheBest
                .ratio(&[9.0, 10.0, 11.0])
                .unwrap(),
            20.0,
            epsilon = 1e-12
        );
        assert_eq!(SignalToNoise::default(), SignalToNoise::SmallerTheBetter);
        assert_eq!(
            SignalToNoise::LargerTheBetter.to_string(),
            "larger-the-better"
        );
    }

    #[test]
    fn sn_special_cases() {
        assert!(is_pos_inf(smaller_the_better(&[0.0, 0.0]).unwrap()));
        assert!(is_neg_inf(larger_the_better(&[0.0, 1.0]).unwrap()));
        assert!(is_pos_inf(nominal_the_best(&[3.0, 3.0]).unwrap()));
        assert!(is_neg_inf(nominal_the_best(&[0.0, 0.0]).unwrap()));
        assert!(is_neg_inf(nominal_the_best(&[-1.0, 1.0]).unwrap()));
        for sn in [
            SignalToNoise::SmallerTheBetter,
            SignalToNoise::LargerTheBetter,
            SignalToNoise::NominalTheBest,
        ] {
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                assert!(is_neg_inf(sn.ratio(&[1.0, bad]).unwrap()), "{sn}");
            }
            assert!(matches!(
                sn.ratio(&[]),
                Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                    name: "responses.len",
                    ..
                }))
            ));
        }
        // One replicate: nominal-the-best has no sample variance.
        assert!(matches!(
            nominal_the_best(&[1.0]),
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "responses.len",
                ..
            }))
        ));
        assert!(smaller_the_better(&[1.0]).is_ok());
    }

    /// S/N = Σ_j table_j[level_j] for each run of `array`: an additive function of the levels.
    fn additive_sn(array: Array, table: &[[f64; 3]]) -> Vec<f64> {
        (0..array.runs())
            .map(|r| {
                let row = array.row(r).unwrap();
                table.iter().zip(row).map(|(t, &l)| t[usize::from(l)]).sum()
            })
            .collect()
    }

    #[test]
    fn main_effects_recover_a_separable_function() {
        let table = [
            [1.0, 5.0, 2.0],
            [9.0, 0.0, 3.0],
            [0.0, 0.5, 1.0],
            [-2.0, -1.0, -3.0],
            [4.0, 4.5, 0.0],
            [0.0, 0.1, 0.2],
            [7.0, 1.0, 2.0],
            [1.0, 2.0, 3.0],
            [3.0, 2.0, 1.0],
            [0.5, 8.0, 0.0],
            [2.0, 2.5, 1.5],
            [6.0, 0.0, 0.0],
            [0.0, 0.0, 0.3],
        ];
        for array in Array::ALL {
            let k = array.columns();
            let sn = additive_sn(array, &table[..k]);
            let effects = main_effects(array, k, &sn).unwrap();
            let total: f64 = sn.iter().sum::<f64>() / sn.len() as f64;
            for (j, (e, t)) in effects.iter().zip(&table).enumerate() {
                let t_mean = t.iter().sum::<f64>() / 3.0;
                for (mean, tl) in e.mean_sn.iter().zip(t) {
                    // level mean = grand mean + (t[l] − mean of t): orthogonality.
                    assert_abs_diff_eq!(*mean, total + tl - t_mean, epsilon = 1e-12);
                }
                let argmax = (0..3).max_by(|&a, &b| t[a].total_cmp(&t[b])).unwrap();
                assert_eq!(e.best_level, argmax, "{array} factor {j}");
                let spread = t.iter().copied().fold(f64::MIN, f64::max)
                    - t.iter().copied().fold(f64::MAX, f64::min);
                assert_abs_diff_eq!(e.delta, spread, epsilon = 1e-12);
            }
            // The ranking follows the deltas.
            let order = ranking(&effects);
            for w in order.windows(2) {
                assert!(effects[w[0]].delta >= effects[w[1]].delta);
            }
            let mut ranks: Vec<usize> = effects.iter().map(|e| e.rank).collect();
            ranks.sort_unstable();
            assert_eq!(ranks, (1..=k).collect::<Vec<_>>());
            // The additive prediction is exact for an additive S/N.
            let best: f64 = table[..k]
                .iter()
                .map(|t| t.iter().copied().fold(f64::MIN, f64::max))
                .sum();
            assert_abs_diff_eq!(predicted_sn(&sn, &effects), best, epsilon = 1e-9);
        }
        // L9, 4 factors: deltas 4, 9, 1, 2 → ranks 2, 1, 4, 3.
        let effects = main_effects(Array::L9, 4, &additive_sn(Array::L9, &table[..4])).unwrap();
        let ranks: Vec<usize> = effects.iter().map(|e| e.rank).collect();
        assert_eq!(ranks, [2, 1, 4, 3]);
        assert_eq!(ranking(&effects), [1, 0, 3, 2]);
    }

    #[test]
    fn main_effects_ties_prefer_the_middle_level() {
        let effects = main_effects(Array::L9, 2, &[0.0; 9]).unwrap();
        assert!(effects.iter().all(|e| e.best_level == 1));
        assert_abs_diff_eq!(effects[0].delta, 0.0);
    }

    #[test]
    fn main_effects_rank_failed_runs_worst() {
        // Factor 0 alone would be best at level 2 (60 dB); but run 0 (levels 0, 0) and run 8
        // (levels 2, 2) failed, so its levels 0 and 2 each hold a failure: level 1 wins.
        let mut sn = additive_sn(Array::L9, &[[50.0, 0.0, 60.0], [0.0; 3]]);
        sn[0] = f64::NAN;
        sn[8] = f64::NEG_INFINITY;
        let effects = main_effects(Array::L9, 2, &sn).unwrap();
        assert_eq!(effects[0].best_level, 1);
        assert!(
            effects
                .iter()
                .all(|e| e.mean_sn.iter().all(|v| v.is_finite()))
        );
        assert!(effects.iter().all(|e| e.delta.is_finite()));
        assert!(effects[0].mean_sn[0] < -SN_CAP_DB / 4.0);
        // What a table shows: the failures counted, the means over the finite runs.
        assert_eq!(effects[0].runs, [3, 3, 3]);
        assert_eq!(effects[0].failed_runs, [1, 0, 1]);
        assert_eq!(effects[1].failed_runs, [1, 0, 1]);
        // Factor 0's level 0 kept runs 1 and 2 (50 dB each, factor 1 adds 0).
        assert_abs_diff_eq!(effects[0].finite_mean_sn[0].unwrap(), 50.0, epsilon = 1e-9);
        assert_abs_diff_eq!(effects[0].finite_mean_sn[1].unwrap(), 0.0, epsilon = 1e-9);
        assert_abs_diff_eq!(effects[0].finite_mean_sn[2].unwrap(), 60.0, epsilon = 1e-9);
        // +∞ (a perfect run) is capped, not NaN.
        let mut sn = vec![0.0; 9];
        sn[4] = f64::INFINITY;
        let effects = main_effects(Array::L9, 4, &sn).unwrap();
        assert_eq!(effects[0].best_level, 1);
        assert!(effects.iter().all(|e| e.delta.is_finite()));
    }

    #[test]
    fn main_effects_check_sizes() {
        assert!(matches!(
            main_effects(Array::L9, 5, &[0.0; 9]),
            Err(Error::Tuning { .. })
        ));
        assert!(matches!(
            main_effects(Array::L9, 0, &[0.0; 9]),
            Err(Error::Tuning { .. })
        ));
        assert!(matches!(
            main_effects(Array::L9, 2, &[0.0; 8]),
            Err(Error::Tuning { .. })
        ));
        assert!(main_effects(Array::L18, 7, &[0.0; 18]).is_ok());
    }

    fn bowl(p: &[f64]) -> Vec<f64> {
        vec![(p[0] - 2.0).powi(2) + (p[1] + 1.0).powi(2)]
    }

    fn bowl_factors() -> [Factor; 2] {
        [
            Factor::linear("x", -5.0, 5.0).unwrap(),
            Factor::linear("y", -5.0, 5.0).unwrap(),
        ]
    }

    #[test]
    fn refinement_converges_on_a_bowl() {
        for array in Array::ALL {
            let result = TaguchiSearch::new()
                .with_array(array)
                .with_iterations(40)
                .run(&bowl_factors(), bowl)
                .unwrap();
            assert_abs_diff_eq!(result.best[0], 2.0, epsilon = 1e-3);
            assert_abs_diff_eq!(result.best[1], -1.0, epsilon = 1e-3);
            assert!(
                result.best_response < 1e-6,
                "{array}: {}",
                result.best_response
            );
            assert_eq!(result.termination, Termination::Converged, "{array}");
            assert_eq!(result.iterations, result.history.len());
            // 0.5ⁿ < 1e-4 first at n = 14.
            assert_eq!(result.iterations, 14, "{array}");
            let expected: usize = result
                .history
                .iter()
                .map(|h| array.runs() + usize::from(h.confirmation_row.is_none()))
                .sum();
            assert_eq!(result.evaluations, expected);
            // The levels stay inside the original range, and each iteration's best level is
            // consistent with its effects.
            for h in &result.history {
                assert_eq!(h.rows.len(), array.runs());
                assert_eq!(h.levels.len(), 2);
                for l in &h.levels {
                    assert!(l[0] >= -5.0 && l[2] <= 5.0 && l[0] <= l[1] && l[1] <= l[2]);
                }
                assert_eq!(h.confirmation.levels, h.best_levels);
                assert_eq!(h.ranking().len(), 2);
            }
            // The best S/N is the best of everything evaluated.
            let top = result
                .history
                .iter()
                .flat_map(|h| h.rows.iter().chain(std::iter::once(&h.confirmation)))
                .map(|e| e.sn)
                .fold(f64::NEG_INFINITY, f64::max);
            assert!(result.best_sn >= top);
        }
    }

    #[test]
    fn first_iteration_is_the_textbook_experiment() {
        let result = TaguchiSearch::new()
            .with_iterations(1)
            .run(&bowl_factors(), bowl)
            .unwrap();
        assert_eq!(result.termination, Termination::MaxIterations);
        let h = &result.history[0];
        assert_eq!(h.levels, vec![[-5.0, 0.0, 5.0], [-5.0, 0.0, 5.0]]);
        for (run, e) in h.rows.iter().enumerate() {
            let row = L9[run];
            let p = [
                h.levels[0][usize::from(row[0])],
                h.levels[1][usize::from(row[1])],
            ];
            assert_eq!(e.parameters, p);
            assert_eq!(e.responses, bowl(&p));
            assert_abs_diff_eq!(e.sn, -10.0 * (bowl(&p)[0].powi(2)).log10(), epsilon = 1e-9);
        }
        // x: level 0 (x = 0) is nearest 2; y: level 1 (y = 0) is nearest −1.
        assert_eq!(h.best_levels, [1, 1]);
        // (0, 0) is run 4 of the first two L9 columns (levels 1, 1): reused, not repeated.
        assert_eq!(h.confirmation_row, Some(4));
        assert_eq!(result.evaluations, 9);
        assert_eq!(result.best, [0.0, 0.0]);
        assert_abs_diff_eq!(result.best_response, 5.0);
    }

    #[test]
    fn refinement_converges_with_log_factors() {
        let target = [0.02_f64, 50.0, 3.0];
        let factors = [
            Factor::log("kp", 1e-3, 1e3).unwrap(),
            Factor::log("ki", 1e-3, 1e3).unwrap(),
            Factor::log("kd", 1e-3, 1e3).unwrap(),
        ];
        let objective = |p: &[f64]| {
            vec![
                p.iter()
                    .zip(target)
                    .map(|(x, t)| (x / t).ln().powi(2))
                    .sum::<f64>(),
            ]
        };
        let result = TaguchiSearch::new()
            .with_iterations(40)
            .with_tolerance(1e-6)
            .run(&factors, objective)
            .unwrap();
        assert_eq!(result.termination, Termination::Converged);
        for (x, t) in result.best.iter().zip(target) {
            assert_relative_eq!(*x, t, max_relative = 1e-4);
        }
        for h in &result.history {
            for l in &h.levels {
                assert!(l[0] >= 1e-3 && l[2] <= 1e3 && l[0] > 0.0);
            }
        }
    }

    #[test]
    fn ranges_are_clamped_to_the_original_range() {
        // The optimum (x = 10) lies outside 0..=1: the search ends at the boundary.
        let factors = [Factor::linear("x", 0.0, 1.0).unwrap()];
        let result = TaguchiSearch::new()
            .run(&factors, |p| vec![(p[0] - 10.0).abs()])
            .unwrap();
        assert_abs_diff_eq!(result.best[0], 1.0);
        for h in &result.history {
            assert!(h.levels[0][0] >= 0.0 && h.levels[0][2] <= 1.0);
            assert_eq!(h.best_levels, [2]);
        }
        // The width still shrinks by the factor each iteration (the window is translated).
        let w = |h: &IterationRecord| h.levels[0][2] - h.levels[0][0];
        assert_abs_diff_eq!(w(&result.history[1]), 0.5, epsilon = 1e-15);
        assert_abs_diff_eq!(w(&result.history[2]), 0.25, epsilon = 1e-15);
    }

    #[test]
    fn larger_the_better_and_replicates() {
        // Maximise a bump, two replicates per point (e.g. two reference signals).
        let factors = bowl_factors();
        let result = TaguchiSearch::new()
            .with_sn(SignalToNoise::LargerTheBetter)
            .with_replicates(2)
            .run(&factors, |p| {
                let b = 1.0 / (1.0 + bowl(p)[0]);
                vec![b, 2.0 * b]
            })
            .unwrap();
        assert_abs_diff_eq!(result.best[0], 2.0, epsilon = 1e-3);
        assert_abs_diff_eq!(result.best[1], -1.0, epsilon = 1e-3);
        assert_abs_diff_eq!(result.best_response, 1.5, epsilon = 1e-5);
        assert!(
            result
                .history
                .iter()
                .all(|h| h.rows.iter().all(|r| r.responses.len() == 2))
        );
    }

    #[test]
    fn nominal_the_best_search() {
        // Replicates y·(1 ± 0.1) plus a noise term that vanishes at x = 1: S/N is best there.
        let factors = [Factor::linear("x", -3.0, 3.0).unwrap()];
        let result = TaguchiSearch::new()
            .with_sn(SignalToNoise::NominalTheBest)
            .with_replicates(3)
            .run(&factors, |p| {
                let spread = 0.1 + (p[0] - 1.0).powi(2);
                vec![10.0 - spread, 10.0, 10.0 + spread]
            })
            .unwrap();
        assert_abs_diff_eq!(result.best[0], 1.0, epsilon = 1e-3);
    }

    #[test]
    fn the_search_is_deterministic_and_ordered() {
        let factors = [
            Factor::linear("a", -1.0, 4.0).unwrap(),
            Factor::log("b", 1e-2, 1e2).unwrap(),
            Factor::linear("c", 0.0, 1.0).unwrap(),
        ];
        let objective = |p: &[f64]| {
            // Uneven work per call, to scramble the completion order across threads.
            let spin = (p[0].abs() * 1e4) as usize % 2000;
            let mut acc = 0.0_f64;
            for i in 0..spin {
                acc += (i as f64).sqrt();
            }
            std::hint::black_box(acc);
            vec![(p[0] - 1.3).powi(2) + (p[1].ln() - 0.7).powi(2) + (p[2] - 0.25).powi(2)]
        };
        let search = TaguchiSearch::new().with_array(Array::L27);
        let a = search.run(&factors, objective).unwrap();
        let b = search.run(&factors, objective).unwrap();
        assert_eq!(a, b);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let c = pool.install(|| search.run(&factors, objective)).unwrap();
        assert_eq!(a, c);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a.best), bits(&c.best));
        // Every run's responses belong to its own parameters, in run order.
        for h in &a.history {
            for (run, e) in h.rows.iter().enumerate() {
                let levels: Vec<usize> = Array::L27.row(run).unwrap()[..3]
                    .iter()
                    .map(|&l| usize::from(l))
                    .collect();
                assert_eq!(e.levels, levels);
                assert_eq!(e.responses, objective(&e.parameters));
            }
        }
    }

    #[test]
    fn the_objective_is_called_once_per_evaluation() {
        let calls = AtomicUsize::new(0);
        let result = TaguchiSearch::new()
            .with_iterations(5)
            .run(&bowl_factors(), |p| {
                calls.fetch_add(1, Ordering::Relaxed);
                bowl(p)
            })
            .unwrap();
        assert_eq!(calls.load(Ordering::Relaxed), result.evaluations);
        assert_eq!(result.iterations, 5);
        assert_eq!(result.termination, Termination::MaxIterations);
    }

    #[test]
    fn nan_responses_are_ranked_worst() {
        // The loop "diverges" (NaN, or +∞) for x > 2.5; the optimum x = 2.4 is near the edge.
        let factors = [
            Factor::linear("x", -5.0, 5.0).unwrap(),
            Factor::linear("y", -5.0, 5.0).unwrap(),
        ];
        let objective = |p: &[f64]| {
            if p[0] > 2.5 {
                vec![if p[1] > 0.0 { f64::NAN } else { f64::INFINITY }]
            } else {
                vec![(p[0] - 2.4).powi(2) + (p[1] + 1.0).powi(2)]
            }
        };
        let result = TaguchiSearch::new()
            .with_iterations(40)
            .run(&factors, objective)
            .unwrap();
        assert!(result.best_response.is_finite());
        assert!(result.best[0] <= 2.5);
        assert_abs_diff_eq!(result.best[1], -1.0, epsilon = 1e-3);
        let h0 = &result.history[0];
        // x = 5 runs failed: their S/N is −∞, level 2 of x is never chosen in iteration 1.
        for e in &h0.rows {
            if e.parameters[0] > 2.5 {
                assert!(is_neg_inf(e.sn));
                assert!(!e.is_finite());
            }
        }
        assert_ne!(h0.best_levels[0], 2);
        for h in &result.history {
            assert!(h.effects.iter().all(|e| e.delta.is_finite()));
            assert!(
                h.effects
                    .iter()
                    .all(|e| e.mean_sn.iter().all(|v| v.is_finite()))
            );
        }
    }

    #[test]
    fn all_failed_is_an_error() {
        let r = TaguchiSearch::new()
            .with_iterations(2)
            .run(&bowl_factors(), |_| vec![f64::NAN]);
        match r {
            Err(Error::Tuning { reason }) => assert!(reason.contains("18 evaluations"), "{reason}"),
            other => panic!("expected Tuning, got {other:?}"),
        }
    }

    #[test]
    fn bad_settings_are_typed_errors() {
        let s = TaguchiSearch::new();
        // Checked once, by `check` and so by `run`.
        let x = [Factor::linear("x", 0.0, 1.0).unwrap()];
        let name_of = |s: TaguchiSearch| {
            assert!(s.run(&x, |p| vec![p[0]]).is_err());
            match s.check() {
                Err(Error::InvalidParameter(ipmc_plant::InvalidParameter { name, .. })) => name,
                other => panic!("expected InvalidParameter, got {other:?}"),
            }
        };
        assert_eq!(name_of(s.with_iterations(0)), "iterations");
        assert_eq!(name_of(s.with_replicates(0)), "replicates");
        for bad in [0.0, 1.0, -0.5, 1.5, f64::NAN, f64::INFINITY] {
            assert_eq!(name_of(s.with_shrink(bad)), "shrink");
        }
        for bad in [1.0, -1e-9, f64::NAN] {
            assert_eq!(name_of(s.with_tolerance(bad)), "tolerance");
        }
        // Good settings are kept.
        let s = s
            .with_iterations(7)
            .with_shrink(0.7)
            .with_replicates(3)
            .with_tolerance(0.0)
            .with_sn(SignalToNoise::NominalTheBest)
            .with_array(Array::L18);
        assert_eq!(s.iterations(), 7);
        assert_abs_diff_eq!(s.shrink(), 0.7);
        assert_eq!(s.replicates(), 3);
        assert_abs_diff_eq!(s.tolerance(), 0.0);
        assert_eq!(s.sn(), SignalToNoise::NominalTheBest);
        assert_eq!(s.array(), Array::L18);
        assert_eq!(TaguchiSearch::default(), TaguchiSearch::new());
    }

    #[test]
    fn bad_runs_are_typed_errors() {
        let x = Factor::linear("x", 0.0, 1.0).unwrap();
        let five = vec![x.clone(); 5];
        match TaguchiSearch::new().run(&five, |_| vec![1.0]) {
            Err(Error::Tuning { reason }) => {
                assert!(reason.contains('5') && reason.contains('4') && reason.contains("L9"));
            }
            other => panic!("expected Tuning, got {other:?}"),
        }
        assert!(
            TaguchiSearch::new()
                .with_array(Array::L18)
                .run(&five, |_| vec![1.0])
                .is_ok()
        );
        let fourteen = vec![x.clone(); 14];
        assert!(matches!(
            TaguchiSearch::new()
                .with_array(Array::L27)
                .run(&fourteen, |_| vec![1.0]),
            Err(Error::Tuning { .. })
        ));
        assert!(matches!(
            TaguchiSearch::new().run(&[], |_| vec![1.0]),
            Err(Error::Tuning { .. })
        ));
        // Nominal-the-best with one replicate.
        assert!(matches!(
            TaguchiSearch::new()
                .with_sn(SignalToNoise::NominalTheBest)
                .run(std::slice::from_ref(&x), |_| vec![1.0]),
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "replicates",
                ..
            }))
        ));
        // The objective returns the wrong number of responses.
        for reply in [vec![], vec![1.0, 2.0]] {
            match TaguchiSearch::new().run(std::slice::from_ref(&x), |_| reply.clone()) {
                Err(Error::Tuning { reason }) => assert!(reason.contains("responses"), "{reason}"),
                other => panic!("expected Tuning, got {other:?}"),
            }
        }
    }
}
