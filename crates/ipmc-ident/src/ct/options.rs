//! What [`fit_ct`](super::fit_ct) fits: [`CtOptions`], made by [`CtOptions::builder`].

use super::model::check_orders;
use crate::Result;
use crate::fit::FitOptions;

/// What to fit, checked once by [`CtOptionsBuilder::build`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CtOptions {
    n_poles: usize,
    n_zeros: usize,
    fit: FitOptions,
}

/// Builder of [`CtOptions`]: infallible setters, one [`build`](Self::build).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CtOptionsBuilder(CtOptions);

impl CtOptions {
    /// `n_poles` poles and `n_zeros` zeros, the shared settings at their defaults
    /// ([`FitOptions::default`]: no delay, an offset, no drift, at most 200 iterations,
    /// tolerance 1e-12, [`CovarianceMethod::Auto`](crate::uncertainty::CovarianceMethod::Auto)).
    pub fn builder(n_poles: usize, n_zeros: usize) -> CtOptionsBuilder {
        CtOptionsBuilder(Self {
            n_poles,
            n_zeros,
            fit: FitOptions::default(),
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
    /// The settings shared with the grey box: delay, offset, drift, and the search.
    pub fn fit(&self) -> &FitOptions {
        &self.fit
    }
    /// How many parameters the fit has: K, the poles, the zeros, the delay, offset and drift
    /// (those fitted).
    pub fn parameter_count(&self) -> usize {
        1 + self.n_poles + self.n_zeros + self.fit.nuisance_count()
    }
}

impl CtOptionsBuilder {
    /// The settings shared with the grey box: delay, offset, drift, and the search (default
    /// [`FitOptions::default`]).
    pub fn fit(mut self, fit: FitOptions) -> Self {
        self.0.fit = fit;
        self
    }

    /// The options, the orders checked (the shared settings were, by
    /// [`FitOptionsBuilder::build`](crate::fit::FitOptionsBuilder::build)).
    ///
    /// # Errors
    /// [`Error::InvalidOrder`](crate::Error::InvalidOrder) for `n_poles` of 0 or above
    /// [`MAX_POLES`](super::MAX_POLES), or `n_zeros ≥ n_poles`.
    pub fn build(self) -> Result<CtOptions> {
        let o = self.0;
        check_orders(o.n_poles, o.n_zeros)?;
        Ok(o)
    }
}
