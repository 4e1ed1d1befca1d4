//! What the fits at a recording's own time stamps are both asked: [`FitOptions`], made by
//! [`FitOptions::builder`] and held by [`CtOptions`](crate::ct::CtOptions) and
//! [`GreyBoxOptions`](crate::greybox::GreyBoxOptions).

use ipmc_plant::InvalidParameter;

use super::Delay;
use crate::Result;
use crate::uncertainty::CovarianceMethod;

/// The settings both fits share: the nuisance parameters fitted besides the model (delay,
/// offset, drift; reported in [`Nuisance`](super::Nuisance)), and the Levenberg–Marquardt
/// search and its intervals (reported in [`FitQuality`](super::FitQuality)). Checked once by
/// [`FitOptionsBuilder::build`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    pub(crate) delay: Delay,
    pub(crate) offset: bool,
    pub(crate) drift: bool,
    pub(crate) max_iterations: usize,
    pub(crate) tolerance: f64,
    pub(crate) covariance: CovarianceMethod,
}

/// Builder of [`FitOptions`]: infallible setters, one [`build`](Self::build).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FitOptionsBuilder(FitOptions);

impl Default for FitOptions {
    /// No delay, an offset, no drift, at most 200 iterations, tolerance 1e-12,
    /// [`CovarianceMethod::Auto`].
    fn default() -> Self {
        Self {
            delay: Delay::None,
            offset: true,
            drift: false,
            max_iterations: 200,
            tolerance: 1e-12,
            covariance: CovarianceMethod::Auto,
        }
    }
}

impl FitOptions {
    /// The builder, from the defaults ([`FitOptions::default`]).
    pub fn builder() -> FitOptionsBuilder {
        FitOptionsBuilder::default()
    }

    /// The input delay.
    pub fn delay(&self) -> Delay {
        self.delay
    }
    /// Whether a constant output offset is fitted.
    pub fn offset(&self) -> bool {
        self.offset
    }
    /// Whether a linear output drift is fitted.
    pub fn drift(&self) -> bool {
        self.drift
    }
    /// Levenberg–Marquardt iterations at most.
    pub fn max_iterations(&self) -> usize {
        self.max_iterations
    }
    /// The relative decrease of the squared error below which the search stops.
    pub fn tolerance(&self) -> f64 {
        self.tolerance
    }
    /// How the intervals treat coloured residuals.
    pub fn covariance(&self) -> CovarianceMethod {
        self.covariance
    }
    /// How many nuisance parameters are fitted: the delay, the offset and the drift (those
    /// asked for).
    pub fn nuisance_count(&self) -> usize {
        usize::from(self.delay.is_fitted()) + usize::from(self.offset) + usize::from(self.drift)
    }
}

impl FitOptionsBuilder {
    /// The input delay (dead time): none (the default), a known one, or fitted.
    pub fn delay(mut self, delay: Delay) -> Self {
        self.0.delay = delay;
        self
    }
    /// Fit a constant output offset (default true: a camera's zero is never exact).
    pub fn offset(mut self, on: bool) -> Self {
        self.0.offset = on;
        self
    }
    /// Fit a linear output drift (default false).
    pub fn drift(mut self, on: bool) -> Self {
        self.0.drift = on;
        self
    }
    /// Levenberg–Marquardt iterations at most, ≥ 1 (default 200).
    pub fn max_iterations(mut self, n: usize) -> Self {
        self.0.max_iterations = n;
        self
    }
    /// Stop when the relative decrease of the squared error is below this, > 0 (default
    /// 1e-12).
    pub fn tolerance(mut self, tolerance: f64) -> Self {
        self.0.tolerance = tolerance;
        self
    }
    /// How the intervals treat coloured residuals (default [`CovarianceMethod::Auto`]).
    pub fn covariance(mut self, method: CovarianceMethod) -> Self {
        self.0.covariance = method;
        self
    }

    /// The options, every setting checked.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) for a tolerance that is not
    /// finite and > 0, no iterations, or a fixed delay that is not finite and ≥ 0.
    pub fn build(self) -> Result<FitOptions> {
        let o = self.0;
        InvalidParameter::check("tolerance", o.tolerance, "a finite value > 0", |v| v > 0.0)?;
        if o.max_iterations == 0 {
            return Err(InvalidParameter::new("max_iterations", 0.0, "at least 1").into());
        }
        o.delay.check()?;
        Ok(o)
    }
}
