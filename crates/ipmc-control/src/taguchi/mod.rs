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
//! let search = TaguchiSearch::builder()
//!     .array(Array::L9)
//!     .sn(SignalToNoise::SmallerTheBetter)
//!     .iterations(30)
//!     .shrink(0.5)
//!     .build()?; // every setting checked here, once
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

mod arrays;
mod effects;
mod factor;
mod result;
mod search;
mod sn;

pub use arrays::{Array, L9, L18, L27, LEVELS};
pub use effects::{MainEffect, main_effects, ranking};
pub use factor::{Factor, Scale};
pub use result::{Evaluation, IterationRecord, TaguchiResult, Termination};
pub use search::{
    DEFAULT_ITERATIONS, DEFAULT_SHRINK, DEFAULT_TOLERANCE, TaguchiSearch, TaguchiSearchBuilder,
};
pub use sn::{SN_CAP_DB, SignalToNoise, larger_the_better, nominal_the_best, smaller_the_better};

#[cfg(test)]
mod tests;
