//! sensors (in progress).
