//! # ipmc-vision: camera measurement of the IPMC free end
//!
//! Route learning, small overlapping search regions chosen from the drive current, edge
//! detection in those regions only, the edge centre as the tip, and pixel → mm calibration.
//!
//! This crate is at its start: today it holds its error type and the shared vocabulary it builds
//! on, re-exported from [`ipmc_plant`]. The work is planned in the project's issues.
//!
//! ```
//! // The strip geometry the tracker and renderer share lives in ipmc_plant.
//! let strip = ipmc_vision::ipmc_plant::geometry::StripGeometry::default();
//! assert_eq!(strip.length_mm(), 25.0);
//! ```

pub use ipmc_plant;

/// Everything that can go wrong in `ipmc-vision`.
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
