//! The drive-voltage limit: [`Limit`].

use crate::{Error, Result};

/// The paper's drive limit in volts: "The driving voltage of the IPMC actuator is limited to
/// |3 V| due to higher voltage the plant will be destroyed" (Tsiakmakis et al. 2023, §1).
pub const PAPER_LIMIT_V: f64 = 3.0;

/// A voltage clamp `[min_v, max_v]` applied before the drive reaches the strip.
///
/// ```
/// use ipmc_plant::Limit;
/// let sat = Limit::default(); // ±3 V
/// assert!((sat.apply(5.0) - 3.0).abs() < 1e-15);
/// assert!(sat.is_saturated(-3.0));
/// assert!(Limit::new(1.0, -1.0).is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limit {
    min_v: f64,
    max_v: f64,
}

impl Default for Limit {
    /// The paper's ±3 V ([`PAPER_LIMIT_V`]).
    fn default() -> Self {
        Self {
            min_v: -PAPER_LIMIT_V,
            max_v: PAPER_LIMIT_V,
        }
    }
}

impl Limit {
    /// A clamp to `[min_v, max_v]`.
    ///
    /// # Errors
    /// [`Error::NonFinite`] for a NaN bound (infinite bounds are allowed: no limit on that
    /// side); [`Error::InvalidParameter`] unless `min_v < max_v`.
    pub fn new(min_v: f64, max_v: f64) -> Result<Self> {
        for (index, v) in [min_v, max_v].into_iter().enumerate() {
            if v.is_nan() {
                return Err(Error::NonFinite {
                    what: "saturation bounds",
                    index,
                    value: v,
                });
            }
        }
        if min_v >= max_v {
            return Err(Error::InvalidParameter(crate::InvalidParameter {
                name: "min_v",
                value: min_v,
                expected: "a lower bound below max_v",
            }));
        }
        Ok(Self { min_v, max_v })
    }

    /// A symmetric clamp `±limit_v`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] unless `limit_v > 0` (and not NaN).
    pub fn symmetric(limit_v: f64) -> Result<Self> {
        if limit_v.is_nan() || limit_v <= 0.0 {
            return Err(Error::InvalidParameter(crate::InvalidParameter {
                name: "limit_v",
                value: limit_v,
                expected: "a limit > 0",
            }));
        }
        Self::new(-limit_v, limit_v)
    }

    /// No limit at all (`±∞`): the paper's "without applied voltage saturation" runs.
    pub fn none() -> Self {
        Self {
            min_v: f64::NEG_INFINITY,
            max_v: f64::INFINITY,
        }
    }

    /// Lower bound in volts.
    pub fn min_v(&self) -> f64 {
        self.min_v
    }

    /// Upper bound in volts.
    pub fn max_v(&self) -> f64 {
        self.max_v
    }

    /// `u` clamped to the limits. A NaN command maps to 0 V, the safe output.
    #[inline]
    pub fn apply(&self, u_v: f64) -> f64 {
        if u_v.is_nan() {
            return 0.0_f64.clamp(self.min_v, self.max_v);
        }
        u_v.clamp(self.min_v, self.max_v)
    }

    /// True when `u` is at or beyond a limit (the command would be clipped or is at the edge).
    #[inline]
    pub fn is_saturated(&self, u_v: f64) -> bool {
        // `|`, not `||`: no branch to mispredict when a loop chatters at the limit.
        (u_v <= self.min_v) | (u_v >= self.max_v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn clamps_and_flags() {
        let s = Limit::symmetric(2.0).unwrap();
        assert_relative_eq!(s.apply(-7.0), -2.0);
        assert_relative_eq!(s.apply(1.5), 1.5);
        assert_relative_eq!(s.apply(f64::NAN), 0.0);
        assert!(s.is_saturated(2.0));
        assert!(!s.is_saturated(1.999));
        assert_relative_eq!(Limit::none().apply(1e9), 1e9);
    }

    #[test]
    fn rejects_bad_bounds() {
        assert!(matches!(
            Limit::new(3.0, 3.0),
            Err(Error::InvalidParameter(_))
        ));
        assert!(matches!(
            Limit::new(f64::NAN, 3.0),
            Err(Error::NonFinite { index: 0, .. })
        ));
        assert!(matches!(
            Limit::symmetric(0.0),
            Err(Error::InvalidParameter(_))
        ));
        assert!(Limit::symmetric(f64::NAN).is_err());
    }
}
