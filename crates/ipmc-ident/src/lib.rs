//! # ipmc-ident: black-box identification of IPMC actuators
//!
//! Identification of a discrete transfer function from sweep + step recordings by minimising the
//! output mean squared error (the paper's eq. 1): `Dataset` → ARX start → refinement →
//! output-error search → a 4th-order model → reduction to 2nd order → validation.
//!
//! This crate is at its start: today it holds its error type and the shared vocabulary it builds
//! on, re-exported from [`ipmc_plant`]. The work is planned in the project's issues.
//!
//! ```
//! // Every identified model is an ipmc_plant::TransferFunction.
//! let h = ipmc_ident::ipmc_plant::model::paper_model(1e-3).map_err(ipmc_ident::Error::from)?;
//! assert_eq!(h.order(), 2);
//! # Ok::<(), ipmc_ident::Error>(())
//! ```

pub use ipmc_plant;

/// Everything that can go wrong in `ipmc-ident`.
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
