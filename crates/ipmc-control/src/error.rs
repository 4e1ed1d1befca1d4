//! The one error type of `ipmc-control`.

/// Everything that can go wrong in `ipmc-control`. Every variant names the offending value.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An error from the plant layer (an invalid model, signal or limit).
    #[error(transparent)]
    Plant {
        /// The underlying `ipmc-plant` error.
        #[from]
        source: ipmc_plant::Error,
    },
    /// A gain or setting that is NaN, infinite or outside its range.
    #[error(transparent)]
    InvalidParameter(#[from] ipmc_plant::InvalidParameter),
    /// The closed loop diverged: the output left any plausible range.
    #[error("the closed loop diverged at t = {} s (|y| = {magnitude:e})", ipmc_plant::Num(*t_s))]
    Diverged {
        /// When, in seconds.
        t_s: f64,
        /// The magnitude reached.
        magnitude: f64,
    },
    /// The loop's sensor failed ([`crate::closed_loop::Sensor::measure`]); its error is the
    /// source.
    #[error("sensor: {0}")]
    Sensor(#[source] crate::closed_loop::SensorError),
    /// A tuning problem that cannot be set up (e.g. too few factors for the array).
    #[error("tuning: {reason}")]
    Tuning {
        /// Why, in words.
        reason: String,
    },
    /// The optimisation solver (LP/QP) failed: neither a solution nor a proof of
    /// infeasibility.
    #[error("solver: {reason}")]
    Solver {
        /// What it reported.
        reason: String,
    },
}

/// `Result` with [`Error`] as the error type.
pub type Result<T> = std::result::Result<T, Error>;
