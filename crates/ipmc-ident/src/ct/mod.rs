//! A continuous-time transfer function fitted by output error at a recording's **own sample
//! times** (uniform or not), with 95 % intervals on every parameter: what MATLAB's `tfest`
//! does, from a step, a square or a sweep.
//!
//! # The model
//! `G(s) = K · Π (τz,i s + 1) / Π Dₖ(s) · e^(−s·delay_s)`, every factor of unit DC gain so that
//! `K` is the DC gain. The denominator is a cascade of sections `Dₖ`: one first-order
//! `τ s + 1` when `n_poles` is odd, and second-order `s²/ωn² + 2ζ s/ωn + 1` for the rest. A
//! second-order section with `ζ < 1` is a complex pair, with `ζ ≥ 1` two real poles
//! `τ = (ζ ± √(ζ² − 1))/ωn` — so the search passes between real and complex poles smoothly and
//! the fit does not have to guess in advance which poles are complex. Zeros are real,
//! `τz,i` of either sign (a negative one is a right-half-plane zero, `τz = 0` a zero at
//! infinity); `n_zeros < n_poles ≤` [`MAX_POLES`]. Optional nuisance parameters, as in
//! [`crate::greybox`] ([`crate::fit::Nuisance`]): an output offset (on by default) and a linear
//! drift.
//!
//! # The simulation
//! A real state-space realisation (each section's states scaled to the same order, chained
//! input to output), integrated **exactly** from one time stamp to the next with the input held
//! (zero-order hold): `x ← Φ(Δ) x + Γ(Δ) u` with `[Φ Γ; 0 1] = exp([A B; 0 0] Δ)`. The
//! exponentials are cached per interval length (intervals equal to within 2⁻⁴⁰ relative share
//! one), so a 60 fps recording with dropped frames costs a handful of exponentials per
//! simulation, and jittered time stamps (every interval different) still work, at one
//! exponential per sample. A delay shifts the held input: the breakpoints `t_k + delay_s`
//! that fall between two time stamps split the interval and each piece is integrated exactly.
//! The state is at rest and the input 0 before the first time stamp.
//!
//! # The search
//! Coordinates `K`, `ln τ` per real pole, `(ln ωn, ln ζ)` per second-order section, `τz,i`,
//! `delay_s` (projected onto `≥ 0`), offset, drift: every pole stays in the left half-plane
//! whatever the step, and time constants from milliseconds to minutes have steps of the same
//! size.
//!
//! 1. **Start.** The recording is put on a uniform grid (its median interval; the input held,
//!    the output interpolated across dropped frames) and an equation-error (ARX) model of
//!    order `n_poles` is solved **with the rows from the first sample on**, the past taken at
//!    rest. Unlike [`crate::arx::arx`], which drops the first rows and so sees a step from rest
//!    as a constant, this determines an n-th order model from a single step. Its poles map to
//!    `s = ln z / ts` (those with no continuous counterpart, on the negative real axis or
//!    unstable, are replaced by a fast or a slow real pole). With the poles (and the delay)
//!    fixed the output is linear in `K·N(s)`, the offset and the drift: a least-squares solve
//!    gives them. Log-spaced real poles are the other candidate, and a fitted delay is
//!    scanned in quarter samples around each whole-sample ARX delay; the candidate with the
//!    lowest squared error starts the search. The ARX solve is followed by Steiglitz–McBride
//!    iterations (the data filtered through the current `1/F`), whose poles are a further
//!    candidate: with noise, plain ARX misses a lightly damped resonance that they find.
//!    (A Ho–Kalman realisation of the differenced
//!    step response would need uniform sampling and a step; this works for any input.)
//! 2. **Levenberg–Marquardt** on the squared error of the simulation (the paper's eq. 1), with a
//!    forward-difference Jacobian and Marquardt's diagonal scaling.
//! 3. **Identifiability and intervals.** At the optimum the Jacobian in the physical
//!    parameters, its columns scaled to unit norm, must have a condition number at most
//!    [`CONDITION_BOUND`]; otherwise the fit is refused with [`Error::NotIdentifiable`](crate::Error::NotIdentifiable) naming
//!    the parameter combination (the weakest right singular vector) that the data do not
//!    determine. Then `cov = σ² (JᵀJ)⁻¹`, `σ² = RSS/(N − p)`, for white residuals, the
//!    Newey–West sandwich for coloured ones ([`crate::uncertainty::covariance`]); 95 %
//!    intervals `±1.96` standard errors, and by the delta method for poles reported as two
//!    real time constants.
//!
//! ```
//! use ipmc_ident::ct::{CtModel, CtOptions, Section, fit_ct};
//! use ipmc_ident::dataset::Recording;
//!
//! // K (0.05 s + 1) / ((0.5 s + 1)(0.1 s + 1)), a 1 V step at 60 fps, every 50th frame dropped.
//! let truth = CtModel::new(
//!     2.0,
//!     vec![Section::from_real_poles(0.5, 0.1)?],
//!     vec![0.05],
//!     0.0,
//! )?;
//! let t: Vec<f64> = (0..600).filter(|k| k % 50 != 49).map(|k| k as f64 / 60.0).collect();
//! let u = vec![1.0; t.len()];
//! let y = truth.simulate(&t, &u)?;
//! let fit = fit_ct(&Recording::new(t, u, y)?, &CtOptions::builder(2, 1).build()?)?;
//! assert!((fit.gain.value - 2.0).abs() < 1e-6);
//! assert!((fit.zeros_tau_s[0].value - 0.05).abs() < 1e-6);
//! let tf = fit.model.to_continuous_tf()?; // ipmc-plant's ContinuousTf
//! assert!((tf.dc_gain().unwrap() - 2.0).abs() < 1e-6);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod estimate;
mod layout;
mod model;
mod options;
mod propagate;
mod result;
mod start;

pub use crate::fit::{Delay, FitOptions, FitOptionsBuilder, FitQuality, Nuisance};
pub use crate::identifiability::CONDITION_BOUND;
pub use crate::search::Termination;
pub use estimate::fit_ct;
pub use model::{CtModel, MAX_POLES, Section};
pub use options::{CtOptions, CtOptionsBuilder};
pub use result::{CtFit, PoleEstimate};

#[cfg(test)]
mod tests;
