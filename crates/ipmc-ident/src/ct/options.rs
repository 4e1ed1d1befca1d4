//! What [`fit_ct`](super::fit_ct) fits: [`CtOptions`], made by [`CtOptions::builder`].

use ipmc_plant::InvalidParameter;

use super::model::check_orders;
use crate::Result;
use crate::fit::Delay;
use crate::uncertainty::CovarianceMethod;

/// What to fit, checked once by [`CtOptionsBuilder::build`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CtOptions {
    n_poles: usize,
    n_zeros: usize,
    delay: Delay,
    offset: bool,
    drift: bool,
    max_iterations: usize,
    tolerance: f64,
    covariance: CovarianceMethod,
}

/// Builder of [`CtOptions`]: infallible setters, one [`build`](Self::build).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CtOptionsBuilder(CtOptions);

impl CtOptions {
    /// `n_poles` poles and `n_zeros` zeros, no delay, an offset, no drift, at most 200
    /// iterations, tolerance 1e-12, [`CovarianceMethod::Auto`].
    pub fn builder(n_poles: usize, n_zeros: usize) -> CtOptionsBuilder {
        CtOptionsBuilder(Self {
            n_poles,
            n_zeros,
            delay: Delay::None,
            offset: true,
            drift: false,
            max_iterations: 200,
            tolerance: 1e-12,
            covariance: CovarianceMethod::Auto,
        })
    }

    /// Poles, 1 ..= [`MAX_POLES`](super::MAX_POLES).
    pub fn n_poles(&self) -> usize {
        self.n_poles
    }
    /// Zeros, < `n_poles`.
    pub fn n_zeros(&self) -> usize {
        self.n_zeros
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
    /// How many parameters the fit has: K, the poles, the zeros, the delay, offset and drift
    /// (those fitted).
    pub fn parameter_count(&self) -> usize {
        1 + self.n_poles
            + self.n_zeros
            + usize::from(self.delay.is_fitted())
            + usize::from(self.offset)
            + usize::from(self.drift)
    }
}

impl CtOptionsBuilder {
    /// The input delay (default [`Delay::None`]).
    pub fn delay(mut self, delay: Delay) -> Self {
        self.0.delay = delay;
        self
    }
    /// Fit a constant output offset (default true).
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
    /// [`Error::InvalidOrder`](crate::Error::InvalidOrder) for `n_poles` of 0 or above
    /// [`MAX_POLES`](super::MAX_POLES), or `n_zeros ≥ n_poles`;
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) for a tolerance that is not
    /// finite and > 0, no iterations, or a fixed delay that is not finite and ≥ 0.
    pub fn build(self) -> Result<CtOptions> {
        let o = self.0;
        check_orders(o.n_poles, o.n_zeros)?;
        InvalidParameter::check("tolerance", o.tolerance, "a finite value > 0", |v| v > 0.0)?;
        if o.max_iterations == 0 {
            return Err(InvalidParameter::new("max_iterations", 0.0, "at least 1").into());
        }
        o.delay.check()?;
        Ok(o)
    }
}
