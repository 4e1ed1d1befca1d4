//! Uncertainty of fitted parameters: a value with its standard error and 95 % interval, and
//! the parameter covariance it comes from, shared by every fit that reports one (the grey-box
//! strip, the continuous-time model).
//!
//! The covariance of an output-error fit is `σ² (JᵀJ)⁻¹` when its residuals are white. A
//! camera's residuals often are not: pixels round a slowly moving tip to the same value for
//! many frames, and an unmodelled mode leaves its trace. Then that formula is too narrow, and
//! [`covariance`] switches to the Newey–West sandwich, which the residuals' own
//! autocorrelation widens ([`CovarianceMethod`]).
//!
//! ```
//! use ipmc_ident::uncertainty::Estimate;
//! let e = Estimate::new(2.0, 0.01); // variance 0.01: standard error 0.1
//! assert!(e.covers(2.19) && !e.covers(2.2));
//! ```

use nalgebra::DMatrix;

/// The 95 % two-sided normal quantile.
pub const Z95: f64 = 1.959_963_984_540_054;

/// A fitted value with its standard error and 95 % interval.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Estimate {
    /// The value.
    pub value: f64,
    /// Its standard error.
    pub std_err: f64,
    /// `value ± 1.96 std_err`.
    pub ci95: [f64; 2],
}

impl Estimate {
    /// The estimate `value` with variance `variance` (a negative one, from round-off, is 0).
    pub fn new(value: f64, variance: f64) -> Self {
        let std_err = variance.max(0.0).sqrt();
        Self {
            value,
            std_err,
            ci95: [value - Z95 * std_err, value + Z95 * std_err],
        }
    }

    /// Whether `x` is inside the 95 % interval.
    pub fn covers(&self, x: f64) -> bool {
        self.ci95[0] <= x && x <= self.ci95[1]
    }
}

/// How a fit's parameter covariance treats its residuals.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum CovarianceMethod {
    /// `σ² (JᵀJ)⁻¹` while the residuals look white (their lag-1 autocorrelation within the
    /// 99 % band `±2.576/√N`), Newey–West otherwise (the default).
    #[default]
    Auto,
    /// `σ² (JᵀJ)⁻¹` always: right for white residuals, too narrow for coloured ones.
    White,
    /// The Newey–West (Bartlett-kernel) sandwich `(JᵀJ)⁻¹ S (JᵀJ)⁻¹` with `lags` lags, or,
    /// for `None`, the bandwidth of Andrews' AR(1) rule from the residuals' lag-1
    /// autocorrelation.
    NeweyWest {
        /// The number of lags (`None`: from the data).
        lags: Option<usize>,
    },
}

/// Which covariance a fit used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub enum CovarianceUsed {
    /// `σ² (JᵀJ)⁻¹`.
    White,
    /// Newey–West with this many lags.
    NeweyWest {
        /// The lags.
        lags: usize,
    },
}

/// The most lags Newey–West uses (a bound on the work, `N · lags · p²`).
pub const MAX_NEWEY_WEST_LAGS: usize = 200;

/// The residuals' lag-1 autocorrelation (0 for an all-zero residual).
pub fn lag1_autocorrelation(residuals: &[f64]) -> f64 {
    let r0: f64 = residuals.iter().map(|r| r * r).sum();
    let r1: f64 = residuals.windows(2).map(|w| w[0] * w[1]).sum();
    if r0 > 0.0 { r1 / r0 } else { 0.0 }
}

/// The covariance of least-squares parameters from the Jacobian `j` (N × p, the model's
/// sensitivity to each parameter at the optimum) and the residuals, with `N − p` degrees of
/// freedom. `None` when `JᵀJ` is singular.
///
/// Newey–West estimates `S = Σ_l w_l Σ_k (g_k g_{k−l}ᵀ + g_{k−l} g_kᵀ)` (the `l = 0` term once)
/// over the scores `g_k = r_k J_k`, with Bartlett weights `w_l = 1 − l/(L + 1)`, scaled by
/// `N/(N − p)`. Andrews' (1991) rule for the Bartlett kernel under an AR(1) residual with
/// coefficient ρ: `L = 1.1447 (α N)^(1/3)`, `α = 4ρ² / ((1 − ρ)² (1 + ρ)²)`, at most
/// [`MAX_NEWEY_WEST_LAGS`].
pub fn covariance(
    j: &DMatrix<f64>,
    residuals: &[f64],
    method: CovarianceMethod,
) -> Option<(DMatrix<f64>, CovarianceUsed)> {
    let (n, p) = j.shape();
    debug_assert_eq!(n, residuals.len());
    let inverse = (j.transpose() * j).try_inverse()?;
    let dof = n.saturating_sub(p).max(1) as f64;
    let Some(lags) = newey_west_lags(residuals, method) else {
        let sigma2 = residuals.iter().map(|r| r * r).sum::<f64>() / dof;
        return Some((inverse * sigma2, CovarianceUsed::White));
    };
    // The scores, one row per sample.
    let g = DMatrix::from_fn(n, p, |k, i| residuals[k] * j[(k, i)]);
    let s0 = g.transpose() * &g;
    let s = newey_west(&g, s0, lags) * (n as f64 / dof);
    Some((&inverse * s * &inverse, CovarianceUsed::NeweyWest { lags }))
}

/// The covariance of maximum-likelihood parameters from each sample's log-likelihood
/// gradient `g_k` (the rows of `gradients`, N × p; for an output-error fit `s_k J_k` with
/// `s_k = ∂ log L_k / ∂ŷ_k`, plus the gradients in any noise parameters): the outer product
/// of the gradients `A = Σ g_k g_kᵀ`, inverted while `scores` (the `s_k`) look white, or as
/// the Newey–West sandwich `A⁻¹ S A⁻¹` (chosen as in [`covariance`]), scaled by `N/(N − p)`.
/// `None` when `A` is singular.
pub fn score_covariance(
    gradients: &DMatrix<f64>,
    scores: &[f64],
    method: CovarianceMethod,
) -> Option<(DMatrix<f64>, CovarianceUsed)> {
    let (n, p) = gradients.shape();
    debug_assert_eq!(n, scores.len());
    let scale = n as f64 / n.saturating_sub(p).max(1) as f64;
    let a = gradients.transpose() * gradients;
    let inverse = a.clone().try_inverse()?;
    let Some(lags) = newey_west_lags(scores, method) else {
        return Some((inverse * scale, CovarianceUsed::White));
    };
    let s = newey_west(gradients, a, lags);
    Some((
        &inverse * s * &inverse * scale,
        CovarianceUsed::NeweyWest { lags },
    ))
}

/// The lags [`covariance`] uses for `residuals` under `method`, `None` for the white formula.
fn newey_west_lags(residuals: &[f64], method: CovarianceMethod) -> Option<usize> {
    let n = residuals.len();
    let rho = lag1_autocorrelation(residuals);
    let lags = match method {
        CovarianceMethod::White => None,
        CovarianceMethod::Auto if rho.abs() <= 2.576 / (n as f64).sqrt() => None,
        CovarianceMethod::NeweyWest { lags: Some(l) } => Some(l),
        CovarianceMethod::Auto | CovarianceMethod::NeweyWest { lags: None } => {
            let rho = rho.clamp(-0.99, 0.99);
            let alpha = 4.0 * rho * rho / ((1.0 - rho).powi(2) * (1.0 + rho).powi(2));
            Some((1.1447 * (alpha * n as f64).cbrt()).ceil() as usize)
        }
    };
    lags.map(|l| l.min(MAX_NEWEY_WEST_LAGS).min(n.saturating_sub(1)))
}

/// `S = Σ_l w_l Σ_k (g_k g_{k−l}ᵀ + g_{k−l} g_kᵀ)` with Bartlett weights, from the lag-0 term
/// `s0 = Σ g_k g_kᵀ`.
fn newey_west(g: &DMatrix<f64>, s0: DMatrix<f64>, lags: usize) -> DMatrix<f64> {
    let n = g.nrows();
    let mut s = s0;
    for l in 1..=lags {
        let w = 1.0 - l as f64 / (lags as f64 + 1.0);
        let cross = g.rows(l, n - l).transpose() * g.rows(0, n - l);
        s += (&cross + cross.transpose()) * w;
    }
    s
}
