//! The strip's physical parameters from a recording: the grey-box family of ipmc-plant
//! ([`IpmcModel`](ipmc_plant::IpmcModel): gain K, fast time constant τ1, relaxation fraction β and time τr) fitted by
//! output error at the recording's **own sample times**, uniform or not, with 95 % intervals.
//!
//! The model is `G(s) = K (τr s + 1 − β) / ((τ1 s + 1)(τr s + 1))`, two first-order modes
//! `A/(τ1 s + 1) + B/(τr s + 1)` with `A = K (τr − (1 − β) τ1)/(τr − τ1)` and
//! `B = K (1 − β) − A`. Between two time stamps the input is held (zero-order hold), so each
//! mode is advanced exactly by `x ← e^(−Δt/τ) x + (1 − e^(−Δt/τ)) g u` whatever the gap: a
//! dropped frame is a longer step, not an error. Optional: a bending resonance
//! `ωn²/(s² + 2ζωn s + ωn²)` in series (a complex mode pair, advanced the same exact way), an
//! input delay (the held input's breakpoints shifted, integrated exactly across them), and the
//! nuisance parameters, an offset and a linear drift of the output ([`Delay`], [`Nuisance`]:
//! the shapes [`crate::ct`] shares).
//!
//! The fit:
//! 1. a start from the data: over a grid of (τ1, τr) the model is linear in (A, B, offset,
//!    drift), solved by least squares, so a step, a square or a sweep all give one;
//! 2. Levenberg–Marquardt on the simulated output's squared error (the paper's eq. 1), in
//!    `K, ln τ1, β, ln(τr − τ1)` so that the time constants stay ordered and positive (and
//!    `ln fn`, `logit ζ`, `√delay`), in stages: the strip; then the delay from a scan that
//!    regrids τ1 (a delay and the fast lag trade against each other); then the resonance from
//!    an (fn, ζ) grid that hands its lag `2ζ/ωn` back from the delay;
//! 3. the covariance from the Jacobian in the physical parameters at the optimum: `σ² (JᵀJ)⁻¹`
//!    with `σ² = RSS/(N − p)` for white residuals, the Newey–West sandwich when they are
//!    coloured (pixels, an unmodelled mode; see [`crate::uncertainty`]); 95 % intervals
//!    `±1.96` standard errors.
//!
//! ```
//! use ipmc_ident::dataset::Recording;
//! use ipmc_ident::greybox::{GreyBoxOptions, fit_greybox, simulate};
//! use ipmc_plant::IpmcModel;
//!
//! // A 1 V step filmed at 60 fps for 20 s, every 50th frame dropped.
//! let truth = IpmcModel::builder().gain(0.006).tau1_s(0.114).beta(1.0).tau_r_s(4.8).build()?;
//! let t: Vec<f64> = (0..1200).filter(|k| k % 50 != 49).map(|k| k as f64 / 60.0).collect();
//! let u = vec![1.0; t.len()];
//! let y = simulate(&truth, &t, &u)?;
//! let fit = fit_greybox(&Recording::new(t, u, y)?, &GreyBoxOptions::default())?;
//! assert!((fit.tau_r_s.value - 4.8).abs() < 1e-4);
//! assert!((fit.beta.value - 1.0).abs() < 1e-6);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod coords;
mod em;
mod estimate;
mod options;
mod result;
mod simulate;
mod start;

pub use crate::fit::{Delay, FitOptions, FitOptionsBuilder, FitQuality, Nuisance};
pub use crate::search::Termination;
pub use estimate::fit_greybox;
pub use options::{GreyBoxOptions, GreyBoxOptionsBuilder};
pub use result::GreyBoxFit;
pub use simulate::{simulate, simulate_delayed};

#[cfg(test)]
mod tests;
