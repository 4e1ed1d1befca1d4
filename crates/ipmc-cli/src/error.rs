//! The CLI's one error type: what went wrong, with the library error (and its chain) that
//! caused it, printed on one line by `main`.

use std::error::Error as StdError;

use ipmc::{control, ident, plant, vision};

/// Why a command failed.
#[derive(Debug, thiserror::Error)]
pub(crate) enum CliError {
    /// A flag, a file or a value the CLI itself refuses, with its cause.
    #[error("{0}")]
    Message(String),
    /// The plant crate refused a model, a signal or a parameter.
    #[error("plant")]
    Plant(#[from] plant::Error),
    /// Identification failed or refused its data.
    #[error("identification")]
    Ident(#[from] ident::Error),
    /// A controller, a loop, the bound or a tuning run failed.
    #[error("control")]
    Control(#[from] control::Error),
    /// The camera, the tracker or the calibration failed.
    #[error("vision")]
    Vision(#[from] vision::Error),
    /// The rig (its drive, its camera, its run) failed.
    #[error("rig")]
    Rig(#[from] ipmc_rig::Error),
    /// The reproduction of the paper failed.
    #[error("reproduce")]
    Paper(#[from] ipmc_paper::Error),
    /// An operation on a file or a stream, named by `what`.
    #[error("{what}")]
    Io {
        /// The file or stream and what was done to it.
        what: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// An image that could not be read or written.
    #[error("{path}")]
    Image {
        /// The image's path.
        path: String,
        /// The decoder's or encoder's error.
        #[source]
        source: image::ImageError,
    },
}

impl CliError {
    /// `what` failed with the operating system's `source`.
    pub(crate) fn io(what: impl Into<String>, source: std::io::Error) -> Self {
        CliError::Io {
            what: what.into(),
            source,
        }
    }

    /// The message and its causes on one line: `context: cause: cause's cause`. A cause
    /// whose text the line already holds (an error that quotes its source) is not repeated.
    pub(crate) fn chain(&self) -> String {
        let mut line = self.to_string();
        let mut source = self.source();
        while let Some(s) = source {
            let text = s.to_string();
            if !line.contains(&text) {
                line.push_str(": ");
                line.push_str(&text);
            }
            source = s.source();
        }
        line
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_chain_keeps_the_library_error_and_its_sources_once() {
        let e = CliError::from(plant::Error::InvalidParameter(
            plant::InvalidParameter::new("ts_s", -1.0, "a sample period > 0"),
        ));
        let line = e.chain();
        assert!(line.starts_with("plant: "), "{line}");
        assert!(line.contains("ts_s"), "{line}");
        assert!(e.source().is_some());
        let io = CliError::io(
            "x.csv: read",
            std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        );
        assert_eq!(io.chain(), "x.csv: read: no such file");
        assert_eq!(CliError::Message("--ts: bad".into()).chain(), "--ts: bad");
    }
}
