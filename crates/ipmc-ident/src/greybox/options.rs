//! What [`fit_greybox`](super::fit_greybox) fits besides the strip: [`GreyBoxOptions`], made
//! by [`GreyBoxOptions::builder`].

use ipmc_plant::InvalidParameter;

use crate::Result;
use crate::fit::FitOptions;

/// What to fit besides the strip, checked once by [`GreyBoxOptionsBuilder::build`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GreyBoxOptions {
    pub(super) fit: FitOptions,
    pub(super) resonance: bool,
    pub(super) max_delay_s: Option<f64>,
    pub(super) quantum: Option<f64>,
}

/// Builder of [`GreyBoxOptions`]: infallible setters, one [`build`](Self::build).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GreyBoxOptionsBuilder(GreyBoxOptions);

impl GreyBoxOptions {
    /// The builder, from the defaults ([`GreyBoxOptions::default`]: the shared settings'
    /// [`FitOptions::default`], no resonance, the delay scan's default range, the readings as
    /// numbers).
    pub fn builder() -> GreyBoxOptionsBuilder {
        GreyBoxOptionsBuilder::default()
    }

    /// The settings shared with the continuous-time fit: delay, offset, drift, and the
    /// search.
    pub fn fit(&self) -> &FitOptions {
        &self.fit
    }
    /// Whether a bending resonance is fitted.
    pub fn resonance(&self) -> bool {
        self.resonance
    }
    /// The largest delay searched (s) with [`Delay::Fit`](crate::Delay::Fit); `None`: a tenth
    /// of the record, at most 50 median sample intervals.
    pub fn max_delay_s(&self) -> Option<f64> {
        self.max_delay_s
    }
    /// The output's resolution (output units) the readings are rounded to, if any.
    pub fn quantum(&self) -> Option<f64> {
        self.quantum
    }

    /// How many parameters the fit has.
    pub fn parameter_count(&self) -> usize {
        4 + 2 * usize::from(self.resonance) + self.fit.nuisance_count()
    }
}

impl GreyBoxOptionsBuilder {
    /// The settings shared with the continuous-time fit: delay, offset, drift, and the
    /// search (default [`FitOptions::default`]).
    pub fn fit(mut self, fit: FitOptions) -> Self {
        self.0.fit = fit;
        self
    }
    /// Fit a bending resonance `ωn² / (s² + 2ζωn s + ωn²)` in series with the strip (default
    /// false). Its frequency is searched between 3 cycles per record and 0.45 / (median
    /// sample interval), i.e. below the recording's Nyquist frequency; its damping in (0, 1).
    pub fn resonance(mut self, on: bool) -> Self {
        self.0.resonance = on;
        self
    }
    /// The largest delay searched (s), > 0, with [`Delay::Fit`](crate::Delay::Fit); `None`
    /// (the default): a tenth of the record, at most 50 median sample intervals.
    pub fn max_delay_s(mut self, max: Option<f64>) -> Self {
        self.0.max_delay_s = max;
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

    /// The options, every setting of the grey box's own checked (the shared ones were, by
    /// [`FitOptionsBuilder::build`](crate::fit::FitOptionsBuilder::build)).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) for a maximum delay or a
    /// quantum that is not finite and > 0.
    pub fn build(self) -> Result<GreyBoxOptions> {
        let o = self.0;
        if let Some(d) = o.max_delay_s {
            InvalidParameter::check("max_delay_s", d, "a finite delay > 0 s", |d| d > 0.0)?;
        }
        if let Some(q) = o.quantum {
            InvalidParameter::check("quantum", q, "a finite resolution > 0", |q| q > 0.0)?;
        }
        Ok(o)
    }
}
