//! What the output-error fits at a recording's own time stamps ([`crate::ct::fit_ct`],
//! [`crate::greybox::fit_greybox`]) share: how the input delay is asked for ([`Delay`]), the
//! delay, offset and drift they estimate besides the model ([`Nuisance`]), how well the
//! fit went ([`FitQuality`]), and the settings of both ([`FitOptions`]).

mod options;

pub use options::{FitOptions, FitOptionsBuilder};

use nalgebra::DMatrix;

use crate::dataset::Recording;
use crate::identifiability::{self, CONDITION_BOUND};
use crate::metrics;
use crate::search::Termination;
use crate::uncertainty::{self, CovarianceUsed, Estimate};
use crate::{Error, Result};

/// The input delay (dead time) of a fit: none, a known one, or fitted.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub enum Delay {
    /// No delay.
    #[default]
    None,
    /// A known delay, not fitted.
    Fixed {
        /// The delay (s), ≥ 0.
        delay_s: f64,
    },
    /// Fitted, ≥ 0 (started from a scan: see each fit's docs).
    Fit,
}

impl Delay {
    /// Whether the delay is a fitted parameter.
    pub fn is_fitted(&self) -> bool {
        matches!(self, Self::Fit)
    }

    /// The known delay (s): the fixed one, 0 for none or a fitted one.
    pub fn fixed_s(&self) -> f64 {
        match *self {
            Self::Fixed { delay_s } => delay_s,
            _ => 0.0,
        }
    }

    /// Checks a fixed delay (finite, ≥ 0).
    pub(crate) fn check(&self) -> Result<()> {
        if let Self::Fixed { delay_s } = *self {
            ipmc_plant::InvalidParameter::check("delay_s", delay_s, "a delay >= 0", |d| d >= 0.0)?;
        }
        Ok(())
    }
}

/// The delay and the output's offset and drift, those a fit estimated (`None`: not fitted).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Nuisance {
    /// The input delay (s), when fitted ([`Delay::Fit`]).
    pub delay_s: Option<Estimate>,
    /// The output offset (output units), when fitted.
    pub offset: Option<Estimate>,
    /// The output drift (output units per second), when fitted.
    pub drift_per_s: Option<Estimate>,
}

/// How well a fit went: its simulation against the data, its residuals, the covariance its
/// intervals come from, and how its search ended.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct FitQuality {
    /// Fit % of the simulation, `100 (1 − ‖y − ŷ‖/‖y − ȳ‖)` ([`metrics::fit_percent`]).
    pub fit_percent: f64,
    /// The residuals' standard deviation `√(RSS/(N − p))` (output units).
    pub residual_std: f64,
    /// The residuals' lag-1 autocorrelation (near 0 for white residuals).
    pub residual_lag1: f64,
    /// The covariance the intervals come from (Newey–West when the residuals are coloured).
    pub covariance: CovarianceUsed,
    /// The condition number of the column-scaled Jacobian at the optimum (≤
    /// [`CONDITION_BOUND`]).
    pub condition: f64,
    /// Levenberg–Marquardt iterations.
    pub iterations: usize,
    /// Why the search stopped.
    pub termination: Termination,
}

impl FitQuality {
    /// The quality of the simulation `sim` of `rec` with `np` fitted parameters, squared
    /// error `cost`, and the rest as the search and the covariance left them.
    pub(crate) fn of(
        rec: &Recording,
        sim: &[f64],
        cost: f64,
        np: usize,
        covariance: CovarianceUsed,
        condition: f64,
        search: (usize, Termination),
    ) -> Result<Self> {
        let residuals = residuals(rec, sim);
        Ok(Self {
            fit_percent: metrics::fit_percent(rec.y(), sim)?,
            residual_std: (cost / (rec.len() - np) as f64).sqrt(),
            residual_lag1: uncertainty::lag1_autocorrelation(&residuals),
            covariance,
            condition,
            iterations: search.0,
            termination: search.1,
        })
    }
}

/// `y − ŷ`.
pub(crate) fn residuals(rec: &Recording, sim: &[f64]) -> Vec<f64> {
    rec.y().iter().zip(sim).map(|(y, m)| y - m).collect()
}

/// The column-scaled condition number of the Jacobian `j`, or [`Error::NotIdentifiable`]
/// naming the combination of `names` (in `coordinates`) the data leave free when it is above
/// [`CONDITION_BOUND`].
pub(crate) fn check_identifiable(
    j: &DMatrix<f64>,
    names: &[String],
    coordinates: &str,
) -> Result<f64> {
    let (condition, weakest) = identifiability::scaled_condition(j);
    if condition.is_nan() || condition > CONDITION_BOUND {
        return Err(Error::NotIdentifiable {
            combination: identifiability::describe_combination(&weakest, names, coordinates),
            condition,
            bound: CONDITION_BOUND,
        });
    }
    Ok(condition)
}

/// Reads the fitted optional parameters' estimates in order, from index `next`.
pub(crate) struct Estimates<'a> {
    /// The estimate of coordinate `i`.
    pub(crate) est: &'a dyn Fn(usize) -> Estimate,
    /// The next coordinate.
    pub(crate) next: usize,
}

impl Estimates<'_> {
    /// The next coordinate's estimate.
    pub(crate) fn take(&mut self) -> Estimate {
        self.next += 1;
        (self.est)(self.next - 1)
    }

    /// The next coordinate's estimate when `on`, `None` (and no coordinate used) otherwise.
    pub(crate) fn optional(&mut self, on: bool) -> Option<Estimate> {
        on.then(|| self.take())
    }

    /// The delay, offset and drift, those fitted, in this order.
    pub(crate) fn nuisance(&mut self, delay: bool, offset: bool, drift: bool) -> Nuisance {
        Nuisance {
            delay_s: self.optional(delay),
            offset: self.optional(offset),
            drift_per_s: self.optional(drift),
        }
    }
}
