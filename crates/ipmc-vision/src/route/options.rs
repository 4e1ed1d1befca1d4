//! The settings of route learning.

use crate::Result;
use ipmc_plant::InvalidParameter;

/// Settings of route learning, checked by [`RouteConfig::validate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RouteConfig {
    /// Side of a search region (px); `None` (the default) derives it from the measured strip:
    /// twice the refinement's box across the end, or four evidence boxes, plus 24 px of
    /// motion.
    pub region_px: Option<f64>,
    /// Fraction of a region's side shared with its neighbour, in [0, 0.9]; default 0.5.
    pub overlap: f64,
    /// Unit direction from the clamp to the free end in the image, if known (e.g. `[0, 1]` for
    /// a strip hanging down); `None` learns it from the motion.
    pub outward: Option<[f64; 2]>,
    /// Least usual [`TipFit::snr`] of the strip (its cross-section's contrast in noise σ) for
    /// the route to be learnt; default 6. Below it single frames cannot place the end to a
    /// pixel and the noise passes for the strip now and then: learning refuses rather than
    /// measure garbage.
    pub min_strip_snr: f64,
}

impl Default for RouteConfig {
    fn default() -> Self {
        Self {
            region_px: None,
            overlap: 0.5,
            outward: None,
            min_strip_snr: 6.0,
        }
    }
}

impl RouteConfig {
    /// Checks every setting.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `region_px` (finite, ≥ 16), `overlap` (in
    /// [0, 0.9]) or `outward` (finite, non-zero).
    pub fn validate(&self) -> Result<()> {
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
