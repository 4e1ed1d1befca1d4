//! What [`fit_greybox`](super::fit_greybox) returns: [`GreyBoxFit`].

use ipmc_plant::IpmcModel;

use super::simulate::simulate_delayed;
use crate::Result;
use crate::fit::{FitQuality, Nuisance};
use crate::uncertainty::Estimate;

/// The fit.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct GreyBoxFit {
    /// The fitted strip (with its resonance, when fitted; its delay is
    /// [`GreyBoxFit::delay_s`]). Not serialised: its parameters are the estimates.
    ///
    /// A fully relaxing strip (β = 1) is estimated on either side of 1 by the noise: the
    /// estimate [`GreyBoxFit::beta`] is kept as it is (so that its interval keeps its
    /// coverage), and the model takes the nearest physical β in [0, 1].
    #[cfg_attr(feature = "serde", serde(skip))]
    pub model: IpmcModel,
    /// K (output units per volt).
    pub gain: Estimate,
    /// τ1 (s).
    pub tau1_s: Estimate,
    /// β (the fraction that relaxes back).
    pub beta: Estimate,
    /// τr (s).
    pub tau_r_s: Estimate,
    /// The DC gain `K (1 − β)` (output units per volt).
    pub static_gain: Estimate,
    /// The resonance frequency `ωn / 2π` (Hz), when fitted.
    pub resonance_hz: Option<Estimate>,
    /// The resonance's damping ratio ζ, when fitted.
    pub damping: Option<Estimate>,
    /// The model's input delay (s): the fitted one ([`Nuisance::delay_s`]), the fixed one, or
    /// 0.
    pub delay_s: f64,
    /// The delay, offset and drift, those fitted.
    pub nuisance: Nuisance,
    /// With [`GreyBoxOptions::quantum`](super::GreyBoxOptions::quantum): the readings' noise
    /// before the rounding to pixels (its maximum-likelihood standard deviation), in output
    /// units.
    pub reading_noise_std: Option<f64>,
    /// Fit %, residuals, covariance, the Jacobian's condition, the search.
    pub quality: FitQuality,
}

impl GreyBoxFit {
    /// The fitted strip's response (with its delay, without offset or drift) at `t_s` to `u`,
    /// from rest: what to compare with a fresh recording.
    ///
    /// # Errors
    /// As [`simulate`](super::simulate).
    pub fn response(&self, t_s: &[f64], u: &[f64]) -> Result<Vec<f64>> {
        // The model's β is the physical one (see `model`).
        simulate_delayed(&self.model, self.delay_s, t_s, u)
    }
}
