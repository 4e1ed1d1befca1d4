//! What to run and where to write.

use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// What to run and where to write: [`ReproduceOptions::builder`], the setters,
/// [`ReproduceOptionsBuilder::build`].
#[derive(Debug, Clone, PartialEq)]
pub struct ReproduceOptions {
    out_dir: PathBuf,
    quick: bool,
}

/// [`ReproduceOptions`] being set up; [`ReproduceOptionsBuilder::build`] checks them.
#[derive(Debug, Clone, PartialEq)]
#[must_use = "a builder does nothing until build() is called"]
pub struct ReproduceOptionsBuilder(ReproduceOptions);

impl ReproduceOptions {
    /// A full run into `out_dir`.
    pub fn builder(out_dir: impl Into<PathBuf>) -> ReproduceOptionsBuilder {
        ReproduceOptionsBuilder(Self {
            out_dir: out_dir.into(),
            quick: false,
        })
    }

    /// Output directory (created). The CLI's default is `target/ipmc-reproduce`.
    pub fn out_dir(&self) -> &Path {
        &self.out_dir
    }

    /// Shorter runs and searches (≤ 20 s in all), same steps and outputs. Default false.
    pub fn quick(&self) -> bool {
        self.quick
    }
}

impl ReproduceOptionsBuilder {
    /// Shorter runs and searches (≤ 20 s in all), same steps and outputs. Default false.
    pub fn quick(mut self, quick: bool) -> Self {
        self.0.quick = quick;
        self
    }

    /// The options, checked.
    ///
    /// # Errors
    /// [`Error::Io`] for an empty output directory.
    pub fn build(self) -> Result<ReproduceOptions> {
        if self.0.out_dir.as_os_str().is_empty() {
            return Err(Error::Io {
                path: self.0.out_dir,
                source: std::io::Error::new(
                    std::io::ErrorKind::InvalidInput,
                    "an empty output directory",
                )
                .into(),
            });
        }
        Ok(self.0)
    }
}
