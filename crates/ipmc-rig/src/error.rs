//! The one error type of `ipmc-rig`.

/// Everything that can go wrong on the rig. Each variant says what, in words that name the
/// port, the value or the limit concerned.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A setting outside its range.
    #[error(transparent)]
    InvalidParameter(#[from] ipmc_plant::InvalidParameter),
    /// A plant-layer error (a model, a signal).
    #[error(transparent)]
    Plant(#[from] ipmc_plant::Error),
    /// A control-layer error (a controller's settings).
    #[error(transparent)]
    Control(#[from] ipmc_control::Error),
    /// A vision error (a frame stream, route learning, the tracker).
    #[error(transparent)]
    Vision(#[from] ipmc_vision::Error),
    /// The serial link failed: it cannot be opened, a read or write failed, it closed, or the
    /// drive stopped answering.
    #[error("link: {what}")]
    Link {
        /// What happened.
        what: String,
    },
    /// The drive spoke another protocol version or sent a message that makes no sense.
    #[error("protocol: {what}")]
    Protocol {
        /// What happened.
        what: String,
    },
    /// A setting or command the safety layer refuses.
    #[error("safety: {what}")]
    Safety {
        /// What was refused.
        what: String,
    },
    /// The camera stream failed or never started.
    #[error("camera: {what}")]
    Camera {
        /// What happened.
        what: String,
    },
    /// The caller's log or recording could not be written (the run stops at 0 V).
    #[error("{what}")]
    Log {
        /// What could not be written, and why.
        what: String,
    },
    /// A text spec (a fault, a drive or camera address) that does not parse.
    #[error("{spec:?}: {why}")]
    Spec {
        /// The spec as given.
        spec: String,
        /// What is wrong, and what was expected.
        why: String,
    },
    /// A file or stream could not be read or written.
    #[error("{what}: {source}")]
    Io {
        /// The file or stream.
        what: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
}

/// `Result` with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
