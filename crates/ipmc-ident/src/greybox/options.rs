//! What [`fit_greybox`](super::fit_greybox) fits besides the strip: [`GreyBoxOptions`], made
//! by [`GreyBoxOptions::builder`].

use ipmc_plant::InvalidParameter;

use crate::Result;
use crate::fit::Delay;
use crate::uncertainty::CovarianceMethod;

/// What to fit besides the strip, checked once by [`GreyBoxOptionsBuilder::build`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GreyBoxOptions {
    pub(super) offset: bool,
    pub(super) drift: bool,
    pub(super) resonance: bool,
    pub(super) delay: Delay,
    pub(super) max_delay_s: Option<f64>,
    pub(super) max_iterations: usize,
    pub(super) tolerance: f64,
    pub(super) covariance: CovarianceMethod,
    pub(super) quantum: Option<f64>,
}

/// Builder of [`GreyBoxOptions`]: infallible setters, one [`build`](Self::build).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GreyBoxOptionsBuilder(GreyBoxOptions);

impl Default for GreyBoxOptions {
    /// An offset, no drift, no resonance, no delay, at most 200 iterations, tolerance 1e-12,
    /// [`CovarianceMethod::Auto`], the readings as numbers.
    fn default() -> Self {
        Self {
            offset: true,
            drift: false,
            resonance: false,
            delay: Delay::None,
            max_delay_s: None,
            max_iterations: 200,
            tolerance: 1e-12,
            covariance: CovarianceMethod::Auto,
            quantum: None,
        }
    }
}

impl GreyBoxOptions {
    /// The builder, from the defaults ([`GreyBoxOptions::default`]).
    pub fn builder() -> GreyBoxOptionsBuilder {
        GreyBoxOptionsBuilder::default()
    }

    /// Whether a constant output offset is fitted.
    pub fn offset(&self) -> bool {
        self.offset
    }
    /// Whether a linear output drift is fitted.
    pub fn drift(&self) -> bool {
        self.drift
    }
    /// Whether a bending resonance is fitted.
    pub fn resonance(&self) -> bool {
        self.resonance
    }
    /// The input delay.
    pub fn delay(&self) -> Delay {
        self.delay
    }
    /// The largest delay searched (s) with [`Delay::Fit`]; `None`: a tenth of the record, at
    /// most 50 median sample intervals.
    pub fn max_delay_s(&self) -> Option<f64> {
        self.max_delay_s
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
    /// The output's resolution (output units) the readings are rounded to, if any.
    pub fn quantum(&self) -> Option<f64> {
        self.quantum
    }

    /// How many parameters the fit has.
    pub fn parameter_count(&self) -> usize {
        4 + 2 * usize::from(self.resonance)
            + usize::from(self.delay.is_fitted())
            + usize::from(self.offset)
            + usize::from(self.drift)
    }
}

impl GreyBoxOptionsBuilder {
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
    /// Fit a bending resonance `ωn² / (s² + 2ζωn s + ωn²)` in series with the strip (default
    /// false). Its frequency is searched between 3 cycles per record and 0.45 / (median
    /// sample interval), i.e. below the recording's Nyquist frequency; its damping in (0, 1).
    pub fn resonance(mut self, on: bool) -> Self {
        self.0.resonance = on;
        self
    }
    /// The input delay (dead time): none (the default), a known one, or fitted.
    pub fn delay(mut self, delay: Delay) -> Self {
        self.0.delay = delay;
        self
    }
    /// The largest delay searched (s), > 0, with [`Delay::Fit`]; `None` (the default): a
    /// tenth of the record, at most 50 median sample intervals.
    pub fn max_delay_s(mut self, max: Option<f64>) -> Self {
        self.0.max_delay_s = max;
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
    /// The output's resolution (a camera's pixel, in output units, > 0), when the recording
    /// is rounded to it: the fit is then the maximum likelihood of the readings as the
    /// intervals they are, with Gaussian noise before the rounding (EM), and the intervals
    /// come from its scores. `None` (the default): least squares on the readings as numbers,
    /// which pixels of a size comparable to the noise bias by about a standard error.
    pub fn quantum(mut self, quantum: Option<f64>) -> Self {
        self.0.quantum = quantum;
        self
    }

    /// The options, every setting checked.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) for a tolerance that is not
    /// finite and > 0, no iterations, a maximum delay or a quantum that is not finite and > 0,
    /// a fixed delay that is not finite and ≥ 0.
    pub fn build(self) -> Result<GreyBoxOptions> {
        let o = self.0;
        InvalidParameter::check("tolerance", o.tolerance, "a finite value > 0", |v| v > 0.0)?;
        if o.max_iterations == 0 {
            return Err(InvalidParameter::new("max_iterations", 0.0, "at least 1").into());
        }
        if let Some(d) = o.max_delay_s {
            InvalidParameter::check("max_delay_s", d, "a finite delay > 0 s", |d| d > 0.0)?;
        }
        if let Some(q) = o.quantum {
            InvalidParameter::check("quantum", q, "a finite resolution > 0", |q| q > 0.0)?;
        }
        o.delay.check()?;
        Ok(o)
    }
}
