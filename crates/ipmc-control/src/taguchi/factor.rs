//! One parameter to tune: a [`Factor`]'s range on a [`Scale`], and its three levels.

use super::LEVELS;
use crate::Result;

/// How a factor's range is spread over its three levels and shrunk by the refinement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Scale {
    /// Levels low, (low + high)/2, high; ranges shrink in x.
    #[default]
    Linear,
    /// Levels low, √(low·high) (the geometric mean), high; ranges shrink in ln x. For gains
    /// spanning decades; needs `low > 0`.
    Log,
}

impl Scale {
    /// x → the coordinate the range is measured in (x, or ln x).
    pub(super) fn forward(self, x: f64) -> f64 {
        match self {
            Self::Linear => x,
            Self::Log => x.ln(),
        }
    }

    /// The inverse of [`Scale::forward`].
    pub(super) fn inverse(self, u: f64) -> f64 {
        match self {
            Self::Linear => u,
            Self::Log => u.exp(),
        }
    }

    /// The three levels of `low..=high`.
    pub(super) fn levels(self, low: f64, high: f64) -> [f64; LEVELS] {
        let middle = match self {
            Self::Linear => 0.5 * low + 0.5 * high,
            Self::Log => low.sqrt() * high.sqrt(),
        };
        [low, middle.clamp(low, high), high]
    }
}

/// One parameter to tune: a name, a range `low < high` and a [`Scale`]. Its levels are low,
/// middle and high ([`Factor::levels`]). Built validated by [`Factor::new`].
#[derive(Debug, Clone, PartialEq)]
pub struct Factor {
    name: String,
    low: f64,
    high: f64,
    scale: Scale,
}

impl Factor {
    /// A factor over `low..=high`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) if `low` or `high` is not finite, `high <= low`, the width
    /// `high − low` overflows, or the scale is [`Scale::Log`] and `low <= 0`.
    pub fn new(name: impl Into<String>, low: f64, high: f64, scale: Scale) -> Result<Self> {
        let low = ipmc_plant::InvalidParameter::check("factor.low", low, "finite", |_| true)?;
        let high = ipmc_plant::InvalidParameter::check(
            "factor.high",
            high,
            "finite, greater than low, with a finite high − low",
            |h| h > low && (h - low).is_finite(),
        )?;
        if scale == Scale::Log {
            ipmc_plant::InvalidParameter::check(
                "factor.low",
                low,
                "> 0 for a log-scaled factor",
                |l| l > 0.0,
            )?;
        }
        Ok(Self {
            name: name.into(),
            low,
            high,
            scale,
        })
    }

    /// A [`Scale::Linear`] factor; see [`Factor::new`].
    ///
    /// # Errors
    /// As [`Factor::new`].
    pub fn linear(name: impl Into<String>, low: f64, high: f64) -> Result<Self> {
        Self::new(name, low, high, Scale::Linear)
    }

    /// A [`Scale::Log`] factor; see [`Factor::new`].
    ///
    /// # Errors
    /// As [`Factor::new`].
    pub fn log(name: impl Into<String>, low: f64, high: f64) -> Result<Self> {
        Self::new(name, low, high, Scale::Log)
    }

    /// The name (e.g. `"kp"`).
    #[must_use]
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The lower end of the range.
    #[must_use]
    pub fn low(&self) -> f64 {
        self.low
    }

    /// The upper end of the range.
    #[must_use]
    pub fn high(&self) -> f64 {
        self.high
    }

    /// The scale.
    #[must_use]
    pub fn scale(&self) -> Scale {
        self.scale
    }

    /// The three levels over the whole range: low, middle (arithmetic or geometric mean), high.
    #[must_use]
    pub fn levels(&self) -> [f64; LEVELS] {
        self.scale.levels(self.low, self.high)
    }

    /// The next range after `range`: the level value `best` ± `shrink` × the current
    /// half-width on the factor's scale, translated back inside `low..=high` (its width kept),
    /// and whether it is narrower than `tolerance` × the original width.
    pub(super) fn refine(
        &self,
        range: (f64, f64),
        best: f64,
        shrink: f64,
        tolerance: f64,
    ) -> ((f64, f64), bool) {
        let s = self.scale;
        let (u_min, u_max) = (s.forward(self.low), s.forward(self.high));
        let half = 0.5 * (s.forward(range.1) - s.forward(range.0)) * shrink;
        let centre = s.forward(best);
        let (mut a, mut c) = (centre - half, centre + half);
        if a < u_min {
            c += u_min - a;
            a = u_min;
        }
        if c > u_max {
            a -= c - u_max;
            c = u_max;
        }
        let lo = if a <= u_min {
            self.low
        } else {
            s.inverse(a).clamp(self.low, self.high)
        };
        let hi = if c >= u_max {
            self.high
        } else {
            s.inverse(c).clamp(lo, self.high)
        };
        let converged = s.forward(hi) - s.forward(lo) < tolerance * (u_max - u_min);
        ((lo, hi), converged)
    }
}
