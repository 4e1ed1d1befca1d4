//! What [`fit_ct`](super::fit_ct) returns: [`CtFit`], its poles as [`PoleEstimate`]s.

use super::model::CtModel;
use crate::fit::{FitQuality, Nuisance};
use crate::uncertainty::Estimate;

/// A pole (or pole pair) with its intervals.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub enum PoleEstimate {
    /// A real pole `1/(τ s + 1)`.
    Real {
        /// τ (s).
        tau_s: Estimate,
    },
    /// A complex pair `1/(s²/ωn² + 2ζ s/ωn + 1)`, ζ < 1.
    Pair {
        /// ωn (rad/s).
        wn_rad_s: Estimate,
        /// ζ.
        zeta: Estimate,
    },
}

/// The fit.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct CtFit {
    /// The fitted model.
    pub model: CtModel,
    /// K, the DC gain (output units per input unit).
    pub gain: Estimate,
    /// The poles: real ones as time constants, complex pairs as (ωn, ζ), slowest first within
    /// each section.
    pub poles: Vec<PoleEstimate>,
    /// The zeros' time constants τz (s).
    pub zeros_tau_s: Vec<Estimate>,
    /// The delay, offset and drift, those fitted.
    pub nuisance: Nuisance,
    /// Fit %, residuals, covariance, the Jacobian's condition, the search.
    pub quality: FitQuality,
}

impl CtFit {
    /// K as the DC gain (the same estimate as [`CtFit::gain`]: every factor has unit DC gain).
    pub fn dc_gain(&self) -> Estimate {
        self.gain
    }
}
