//! # ipmc-ident: black-box identification of IPMC actuators
//!
//! The paper identifies the IPMC as a black box: sweep + step excitation, coefficients found by
//! minimising the mean squared error of the simulated output (its eq. 1), a fourth-order
//! transfer function, then a second-order reduction for control. This crate does that, from a
//! user's own recording:
//!
//! - [`dataset::Dataset`]: `u`, `y`, `ts_s` from slices or CSV (`t_s,u,y`, names configurable),
//!   validated (lengths, finite values, uniform sampling naming the first bad row), offset
//!   removal, estimation/validation split.
//! - [`oe::output_error`]: ARX start ([`arx::arx`]; for a step from rest, which ARX cannot
//!   use, the continuous-time fit discretised instead) → Steiglitz–McBride iterations →
//!   Levenberg–Marquardt on eq. (1) with analytic gradients and enforced stability, returning an
//!   [`oe::OeFit`] with its [`oe::TerminationReason`]. All least squares run in a difference
//!   basis that stays well conditioned for poles within 2.5e-4 of `z = 1`.
//! - [`ModelOrders`] / [`PolyModel`]: the `B(q⁻¹)/F(q⁻¹)` structure, to and from
//!   [`ipmc_plant::TransferFunction`].
//! - [`reduce`]: square-root balanced truncation and residualization in discrete time with
//!   Hankel singular values, pole-zero cancellation; [`modal::modal_reduction`] keeps the modes
//!   below the band of interest and the DC gain — the paper's reduction.
//! - [`greybox::fit_greybox`]: the strip's physical parameters (K, τ1, β, τr, an offset and a
//!   drift) from a [`dataset::Recording`] at its own, possibly uneven, sample times (a camera
//!   step with dropped frames), with 95 % intervals whose coverage is tested.
//! - [`ct::fit_ct`]: a continuous-time transfer function (n poles, m zeros, an optional input
//!   delay, offset and drift) at a [`dataset::Recording`]'s own time stamps, from a step from
//!   rest too, every parameter with a 95 % interval; refused with
//!   [`Error::NotIdentifiable`] when the data do not determine it.
//! - [`frf::welch_frf`]: the empirical frequency response (Welch: Hann, 50 % overlap, H1,
//!   coherence, the standard deviation of |H|); [`frf_fit::fit_frf`] a transfer function fitted
//!   to it (Levy, Sanathanan–Koerner, Gauss–Newton; coherence-weighted).
//! - [`design`]: excitation for a band within the drive limit — a crest-factor-minimised
//!   multisine, the PRBS register and bit period.
//! - [`metrics`]: eq. (1) MSE, NRMSE fit % of the simulation, VAF, residual whiteness and
//!   input–residual correlation tests; [`select::select_order`] for the order.
//!
//! ```
//! use ipmc_ident::{ModelOrders, dataset::Dataset, metrics, modal, oe};
//! use ipmc_plant::{IpmcModel, signals::Signal};
//!
//! // A virtual strip with a bending resonance, driven by a sweep then a step at 1 kHz.
//! let truth = IpmcModel::builder().gain(9.0).beta(1.0 / 3.0).tau_r_s(4.0)
//!     .resonance(8.0, 0.15).build()?.discretize(1e-3)?;
//! let u = Signal::concat(vec![
//!     (Signal::linear_sweep(0.05, 20.0, 5.0, 0.5)?, 5.0),
//!     (Signal::constant(0.5)?, 5.0),
//! ])?.sample(1e-3, 10.0)?;
//! let y = truth.forced_response(&u)?;
//! let data = Dataset::new(u, y, 1e-3)?;
//!
//! let fit = oe::output_error(&data, &ModelOrders::new(4)?, &oe::OeOptions::default())?;
//! assert!(fit.fit_percent > 99.9);
//! let second = modal::modal_reduction(&fit.tf, 2)?; // drops the resonance, keeps the DC gain
//! assert_eq!(second.model.order(), 2);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Conventions
//! Fit % is `100·(1 − ‖y − ŷ‖/‖y − ȳ‖)` with `ŷ` the model's *simulation* from zero initial
//! state (not a one-step prediction, which flatters slow plants). Polynomials follow
//! ipmc-plant: descending powers of `z`; `B/F` in `q⁻¹` as in MATLAB's `oe` and SIPPY.

pub mod arx;
mod censored;
pub mod ct;
pub mod dataset;
pub mod design;
mod error;
mod fft;
pub mod fit;
pub mod frf;
pub mod frf_fit;
pub mod greybox;
pub mod identifiability;
pub mod metrics;
pub mod modal;
pub mod model;
pub mod oe;
pub mod reduce;
mod search;
pub mod select;
pub mod uncertainty;
mod zoh;

pub use error::{Error, Result};
pub use fit::{Delay, FitOptions, FitQuality, Nuisance};
pub use ipmc_plant;
pub use model::{ModelOrders, PolyModel};
pub use oe::{OeFit, OeOptions, TerminationReason, output_error};
pub use reduce::{Reduction, ReductionMethod};
pub use uncertainty::Estimate;
