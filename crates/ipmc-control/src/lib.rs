//! # ipmc-control: PID and MRAC control of IPMC actuators under the ±3 V limit
//!
//! The paper's discrete PID (error `r − α·y`, α = 1000, output clamped to ±3 V) and an MRAC
//! with four adaptation gains, Taguchi tuning, closed-loop simulation and the hold time: how long
//! the tip is held before the drive voltage saturates.
//!
//! This crate is at its start: today it holds its error type and the shared vocabulary it builds
//! on, re-exported from [`ipmc_plant`]. The work is planned in the project's issues.
//!
//! ```
//! // The limit every controller respects lives in ipmc_plant.
//! let sat = ipmc_control::ipmc_plant::Saturation::default();
//! assert_eq!(sat.apply(10.0), 3.0);
//! ```

pub use ipmc_plant;

/// Everything that can go wrong in `ipmc-control`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An error from the plant layer (an invalid model, signal or parameter).
    #[error(transparent)]
    Plant {
        /// The underlying `ipmc-plant` error.
        #[from]
        source: ipmc_plant::Error,
    },
}

/// `Result` with [`Error`] as the error type.
pub type Result<T> = std::result::Result<T, Error>;
