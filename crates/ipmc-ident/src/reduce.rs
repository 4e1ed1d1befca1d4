//! reduce (in progress).
