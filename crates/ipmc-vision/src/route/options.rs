//! The settings of route learning.

use crate::Result;
use ipmc_plant::InvalidParameter;

/// Settings of route learning, made by [`RouteOptions::builder`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RouteOptions {
    /// Side of a search region (px); `None` (the default) derives it from the measured strip:
    /// twice the refinement's box across the end, or four evidence boxes, plus 24 px of
    /// motion.
    pub(crate) region_px: Option<f64>,
    /// Fraction of a region's side shared with its neighbour, in [0, 0.9]; default 0.5.
    pub(crate) overlap: f64,
    /// Unit direction from the clamp to the free end in the image, if known (e.g. `[0, 1]` for
    /// a strip hanging down); `None` learns it from the motion.
    pub(crate) outward: Option<[f64; 2]>,
    /// Least usual [`TipFit::snr`] of the strip (its cross-section's contrast in noise σ) for
    /// the route to be learnt; default 6. Below it single frames cannot place the end to a
    /// pixel and the noise passes for the strip now and then: learning refuses rather than
    /// measure garbage.
    pub(crate) min_strip_snr: f64,
}

impl Default for RouteOptions {
    fn default() -> Self {
        Self {
            region_px: None,
            overlap: 0.5,
            outward: None,
            min_strip_snr: 6.0,
        }
    }
}

impl RouteOptions {
    /// A builder from the defaults ([`RouteOptions::default`]).
    pub fn builder() -> RouteOptionsBuilder {
        RouteOptionsBuilder {
            inner: Self::default(),
        }
    }

    /// Side of a search region (px); `None` (the default) derives it from the measured strip:
    /// twice the refinement's box across the end, or four evidence boxes, plus 24 px of
    /// motion.
    pub fn region_px(&self) -> Option<f64> {
        self.region_px
    }

    /// Fraction of a region's side shared with its neighbour, in [0, 0.9]; default 0.5.
    pub fn overlap(&self) -> f64 {
        self.overlap
    }

    /// Unit direction from the clamp to the free end in the image, if known (e.g. `[0, 1]` for
    /// a strip hanging down); `None` learns it from the motion.
    pub fn outward(&self) -> Option<[f64; 2]> {
        self.outward
    }

    /// Least usual [`TipFit::snr`](crate::detect::TipFit::snr) of the strip (its cross-section's contrast in noise σ) for
    /// the route to be learnt; default 6. Below it single frames cannot place the end to a
    /// pixel and the noise passes for the strip now and then: learning refuses rather than
    /// measure garbage.
    pub fn min_strip_snr(&self) -> f64 {
        self.min_strip_snr
    }
}

/// Builds a [`RouteOptions`]: starts from the defaults, one setter per setting, every setting
/// checked once by [`RouteOptionsBuilder::build`].
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub struct RouteOptionsBuilder {
    inner: RouteOptions,
}

impl RouteOptionsBuilder {
    /// Sets [`RouteOptions::region_px`].
    pub fn region_px(mut self, value: Option<f64>) -> Self {
        self.inner.region_px = value;
        self
    }

    /// Sets [`RouteOptions::overlap`].
    pub fn overlap(mut self, value: f64) -> Self {
        self.inner.overlap = value;
        self
    }

    /// Sets [`RouteOptions::outward`].
    pub fn outward(mut self, value: Option<[f64; 2]>) -> Self {
        self.inner.outward = value;
        self
    }

    /// Sets [`RouteOptions::min_strip_snr`].
    pub fn min_strip_snr(mut self, value: f64) -> Self {
        self.inner.min_strip_snr = value;
        self
    }

    /// The settings, checked.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) naming the first setting out of
    /// its range.
    pub fn build(self) -> Result<RouteOptions> {
        self.inner.check()?;
        Ok(self.inner)
    }
}

impl RouteOptions {
    /// Checks every setting.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `region_px` (finite, ≥ 16), `overlap` (in
    /// [0, 0.9]) or `outward` (finite, non-zero).
    pub(crate) fn check(&self) -> Result<()> {
        if let Some(r) = self.region_px {
            InvalidParameter::check("region_px", r, "a finite value >= 16", |v| v >= 16.0)?;
        }
        InvalidParameter::check("overlap", self.overlap, "a value in [0, 0.9]", |v| {
            (0.0..=0.9).contains(&v)
        })?;
        InvalidParameter::check(
            "min_strip_snr",
            self.min_strip_snr,
            "a finite value >= 0",
            |v| v >= 0.0,
        )?;
        if let Some(o) = self.outward {
            let n = (o[0] * o[0] + o[1] * o[1]).sqrt();
            InvalidParameter::check("outward", n, "a finite, non-zero direction", |v| v > 0.0)?;
        }
        Ok(())
    }
}
