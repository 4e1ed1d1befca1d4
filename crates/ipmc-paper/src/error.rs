//! The one error type of `ipmc-paper`: the layers it wires together, its own settings, its
//! figures and files.

use std::path::PathBuf;

use crate::figure::FigureError;

/// Everything that can stop the virtual experiment or a reproduction.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// From the plant layer.
    #[error(transparent)]
    Plant(#[from] ipmc_plant::Error),
    /// From identification.
    #[error(transparent)]
    Ident(#[from] ipmc_ident::Error),
    /// From control (the loop, and through it a failing sensor).
    #[error(transparent)]
    Control(#[from] ipmc_control::Error),
    /// From vision.
    #[error(transparent)]
    Vision(#[from] ipmc_vision::Error),
    /// A setting of the experiment out of range.
    #[error(transparent)]
    InvalidParameter(#[from] ipmc_plant::InvalidParameter),
    /// A figure could not be drawn or written.
    #[error(transparent)]
    Figure(#[from] FigureError),
    /// A file or directory could not be written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: ipmc_plant::IoError,
    },
}

/// `Result` with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
