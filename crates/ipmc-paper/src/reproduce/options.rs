//! What to run and where to write.

use std::path::PathBuf;

/// What to run and where to write.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Output directory (created). The CLI's default is `target/ipmc-reproduce`.
    pub out_dir: PathBuf,
    /// Shorter runs and searches (≤ 20 s in all), same steps and outputs.
    pub quick: bool,
}
