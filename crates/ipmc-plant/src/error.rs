//! The one error type of `ipmc-plant`.

/// Everything that can go wrong in `ipmc-plant`.
///
/// Every variant names the offending value, and where there is one the index or parameter, so
/// that a caller can report it without guessing.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A coefficient list, signal or buffer that must hold at least one value was empty.
    #[error("{what} is empty")]
    Empty {
        /// What was empty, e.g. `"denominator"`.
        what: &'static str,
    },
    /// A value that must be finite was NaN or infinite.
    #[error("{what}[{index}] is not finite ({})", crate::Num(*value))]
    NonFinite {
        /// What held the value, e.g. `"numerator"`.
        what: &'static str,
        /// Position of the value in its list (0 for a scalar).
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// The leading denominator coefficient (highest power) was zero.
    #[error("the leading denominator coefficient is zero")]
    ZeroLeadingDenominator,
    /// The numerator degree exceeds the denominator degree: the system is not causal.
    #[error(
        "improper transfer function: numerator degree {num_degree} > denominator degree {den_degree}"
    )]
    Improper {
        /// Degree of the numerator (after leading zeros are dropped).
        num_degree: usize,
        /// Degree of the denominator.
        den_degree: usize,
    },
    /// A sample period that is not strictly positive and finite.
    #[error("sample period ts_s must be finite and > 0, got {}", crate::Num(*ts_s))]
    InvalidSamplePeriod {
        /// The offending sample period in seconds.
        ts_s: f64,
    },
    /// Two systems with different sample periods were combined.
    #[error("sample periods differ: {} s and {} s", crate::Num(*left_s), crate::Num(*right_s))]
    SamplePeriodMismatch {
        /// Sample period of the left operand in seconds.
        left_s: f64,
        /// Sample period of the right operand in seconds.
        right_s: f64,
    },
    /// A scalar parameter outside its allowed range.
    #[error(transparent)]
    InvalidParameter(#[from] InvalidParameter),
    /// Matrix or buffer dimensions that do not fit together.
    #[error("dimension mismatch in {what}: expected {expected}, got {got}")]
    DimensionMismatch {
        /// What was being built or checked.
        what: &'static str,
        /// The size required.
        expected: usize,
        /// The size given.
        got: usize,
    },
    /// The frequency response was asked for where the system has a pole on the stability
    /// boundary (the unit circle in z, the imaginary axis in s): it is unbounded there.
    #[error(
        "the response is unbounded at {frequency_hz} Hz: a pole lies on the stability boundary"
    )]
    PoleOnUnitCircle {
        /// The frequency in Hz.
        frequency_hz: f64,
    },
    /// A numerical routine did not converge or produced a non-finite result.
    #[error("numerical failure in {what}")]
    Numerical {
        /// The routine that failed, e.g. `"matrix exponential"`.
        what: &'static str,
    },
    /// A textual specification (e.g. of a drive signal) could not be parsed.
    #[error("cannot parse {input:?}: {reason}")]
    Parse {
        /// The text (or the token of it) that could not be parsed.
        input: String,
        /// Why, in words.
        reason: String,
    },
}

/// A scalar parameter (a gain, a frequency, a length…) outside its allowed range.
///
/// The one parameter error of the workspace: `ipmc-plant`'s [`Error`] and the error types of
/// `ipmc-ident`, `ipmc-control` and `ipmc-vision` each wrap it in their `InvalidParameter`
/// variant (and convert from it with `?`). Build it with [`InvalidParameter::new`] or check a
/// value with [`InvalidParameter::check`].
///
/// ```
/// use ipmc_plant::InvalidParameter;
///
/// let err = InvalidParameter::check("kp", -1.0, "a finite value >= 0", |v| v >= 0.0)
///     .expect_err("negative");
/// assert_eq!(err.name, "kp");
/// assert_eq!(err.to_string(), "kp = -1 is invalid: expected a finite value >= 0");
/// assert_eq!(InvalidParameter::check("kp", 2.0, "a finite value >= 0", |v| v >= 0.0), Ok(2.0));
/// ```
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{name} = {} is invalid: expected {expected}", crate::Num(*value))]
pub struct InvalidParameter {
    /// Name of the parameter, with its unit, e.g. `"frequency_hz"`.
    pub name: &'static str,
    /// The offending value.
    pub value: f64,
    /// The allowed range in words, e.g. `"a finite value >= 0"`.
    pub expected: &'static str,
}

impl InvalidParameter {
    /// The error for parameter `name` with the offending `value` and the allowed range in words.
    #[must_use]
    pub const fn new(name: &'static str, value: f64, expected: &'static str) -> Self {
        Self {
            name,
            value,
            expected,
        }
    }

    /// `Ok(value)` if `value` is finite and satisfies `ok`, else the error naming it.
    ///
    /// # Errors
    /// `InvalidParameter { name, value, expected }` if `value` is NaN or infinite or `ok(value)`
    /// is false (`ok` is not called for a non-finite value).
    pub fn check(
        name: &'static str,
        value: f64,
        expected: &'static str,
        ok: impl FnOnce(f64) -> bool,
    ) -> std::result::Result<f64, Self> {
        if value.is_finite() && ok(value) {
            Ok(value)
        } else {
            Err(Self::new(name, value, expected))
        }
    }
}

/// An [`std::io::Error`] kept as the cause (`source()`) of another crate's error, behind an
/// [`Arc`](std::sync::Arc) so that error types holding it stay `Clone` and `PartialEq`.
///
/// It is transparent: it displays as the `io::Error` does, its own `source()` is the
/// `io::Error`'s, and it derefs to the `io::Error` (for [`kind`](std::io::Error::kind),
/// [`raw_os_error`](std::io::Error::raw_os_error)…). Two are equal when they share the error
/// or have the same kind and message. `ipmc-ident`'s and `ipmc-vision`'s `Error::Io` hold one
/// as their `source`.
///
/// ```
/// use std::error::Error as _;
/// use std::io;
///
/// let cause = ipmc_plant::IoError::from(io::Error::new(io::ErrorKind::NotFound, "gone"));
/// assert_eq!(cause.kind(), io::ErrorKind::NotFound);
/// assert_eq!(cause.to_string(), "gone");
/// assert_eq!(cause.clone(), cause);
/// assert!(cause.source().is_none());
/// ```
#[derive(Debug, Clone)]
pub struct IoError(std::sync::Arc<std::io::Error>);

impl IoError {
    /// The `io::Error`.
    #[must_use]
    pub fn get(&self) -> &std::io::Error {
        &self.0
    }
}

impl From<std::io::Error> for IoError {
    fn from(err: std::io::Error) -> Self {
        Self(std::sync::Arc::new(err))
    }
}

impl std::ops::Deref for IoError {
    type Target = std::io::Error;

    fn deref(&self) -> &std::io::Error {
        &self.0
    }
}

impl PartialEq for IoError {
    fn eq(&self, other: &Self) -> bool {
        std::sync::Arc::ptr_eq(&self.0, &other.0)
            || (self.0.kind() == other.0.kind() && self.0.to_string() == other.0.to_string())
    }
}

impl std::fmt::Display for IoError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl std::error::Error for IoError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.0.source()
    }
}

/// `Result` with [`Error`] as the error type.
pub type Result<T> = std::result::Result<T, Error>;

/// Checks that every value in `values` is finite; names the first one that is not.
pub(crate) fn check_finite(what: &'static str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(Error::NonFinite {
            what,
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}

/// Checks a sample period: finite and strictly positive.
pub(crate) fn check_ts(ts_s: f64) -> Result<()> {
    if ts_s.is_finite() && ts_s > 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidSamplePeriod { ts_s })
    }
}
