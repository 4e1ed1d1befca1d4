//! # ipmc-plant: discrete LTI systems and models of IPMC actuators
//!
//! The base crate of the `ipmc` toolkit: the shared vocabulary the identification, control and
//! vision crates build on.
//!
//! - [`TransferFunction`]: a discrete SISO `num(z)/den(z)` with sample period `ts_s` — poles,
//!   zeros, DC gain, frequency response, step/impulse/forced responses, series/parallel/feedback
//!   composition, pole-zero cancellation, conversion to [`StateSpace`].
//! - [`DiscreteSystem`]: one sample at a time, `step(u) -> y`, no allocation, implemented by
//!   [`Filter`] (transposed direct form II, any order), [`FixedFilter`] (order fixed at compile
//!   time, for hot loops), [`StateSpaceSimulator`] and the drive-current model.
//! - [`ContinuousTf`] and [`Discretization`]: zero-order hold, Tustin (optionally prewarped),
//!   matched pole-zero.
//! - [`model`]: the paper's eq. (2) ([`model::paper_model`], in mm:
//!   [`model::paper_model_mm`]) and the grey-box [`IpmcModel`] (gain, fast lag,
//!   back-relaxation, optional resonance); [`Limit`] (±3 V) and [`PAPER_ALPHA`]. The tip is in
//!   mm throughout the toolkit (see [`model`]'s units).
//! - [`signals`]: step, square, sine, sweeps, PRBS, sums and concatenations, sampled at `ts_s`.
//! - [`geometry`]: the constant-curvature centreline of a clamped strip.
//! - [`sensors`]: a laser displacement sensor, the drive current, noise and quantisation.
//!
//! ```
//! use ipmc_plant::{DiscreteSystem, IpmcModel, Limit, model};
//!
//! // The paper's eq. (2) at the assumed 1 ms sample period (the tip in mm, α folded in),
//! // driven by a clamped 1 V step.
//! let plant = model::paper_model_mm(model::DEFAULT_TS_S)?;
//! let sat = Limit::default();
//! let mut sim = plant.simulator();
//! let mut y = 0.0;
//! for _ in 0..2000 {
//!     y = sim.step(sat.apply(1.0));
//! }
//! // Two seconds in, the tip is near its 6 mm/V static deflection.
//! assert!((y - 6.0).abs() < 0.2);
//!
//! // A fully relaxing strip needs an ever-growing voltage to hold a position.
//! let strip = IpmcModel::default().discretize(1e-3)?;
//! let y = strip.step_response(20_000);
//! assert!(y[19_999] < 0.2 * y[500]);
//! # Ok::<(), ipmc_plant::Error>(())
//! ```
//!
//! # Conventions
//! - Polynomials in descending powers (`z` or `s`), as numpy, scipy and python-control.
//! - Sample `n` is at time `n·ts_s`; the plant is strictly proper: `y[n]` depends on `u[0..n-1]`.
//! - Units are in names (`ts_s`, `frequency_hz`, `length_mm`, `volts`); angles in radians.
//! - Every assumption where the paper is silent is a named constant documented as such
//!   (e.g. [`model::DEFAULT_TS_S`]) and listed in the workspace's `ASSUMPTIONS.md`.

mod c2d;
mod error;
pub mod geometry;
mod limit;
pub mod model;
mod num;
pub mod poly;
pub mod rng;
pub mod sensors;
pub mod signals;
mod sim;
mod ss;
pub mod text;
mod tf;

pub use c2d::{ContinuousTf, Discretization};
pub use error::{Error, InvalidParameter, IoError, Result};
pub use limit::{Limit, PAPER_LIMIT_V};
pub use model::{IpmcModel, PAPER_ALPHA};
pub use num::Num;
pub use poly::Complex64;
pub use sim::{DiscreteSystem, Filter, FixedFilter};
pub use ss::{StateSpace, StateSpaceSimulator};
pub use tf::{FeedbackSign, TransferFunction};
