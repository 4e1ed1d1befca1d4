//! The time of each frame: from a frame rate or a `timestamps.csv`.

use std::path::Path;

use crate::csv_io::{check_row_count, read_timed_columns};
use crate::{Error, Result};
use ipmc_plant::InvalidParameter;

/// The time of each frame (s): finite and strictly increasing.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Timestamps {
    t_s: Vec<f64>,
}

impl Timestamps {
    /// `n_frames` frames at a steady rate: frame `i` at `i / fps_hz` s.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] unless `fps_hz` is finite and positive.
    pub fn from_fps(fps_hz: f64, n_frames: usize) -> Result<Self> {
        InvalidParameter::check("fps_hz", fps_hz, "a finite frame rate > 0 (1/s)", |f| {
            f > 0.0
        })?;
        Ok(Self {
            t_s: (0..n_frames).map(|i| i as f64 / fps_hz).collect(),
        })
    }

    /// Checks and wraps frame times (s).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if a time is not finite or the times do not strictly
    /// increase.
    pub fn new(t_s: Vec<f64>) -> Result<Self> {
        if let Some(&value) = t_s.iter().find(|t| !t.is_finite()) {
            return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "t_s",
                value,
                expected: "finite times (s)",
            }));
        }
        if let Some(w) = t_s.windows(2).find(|w| w[1] <= w[0]) {
            return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "t_s",
                value: w[1],
                expected: "strictly increasing times (s)",
            }));
        }
        Ok(Self { t_s })
    }

    /// Reads the `t_s` column (s) of a CSV (other columns ignored), one row per frame.
    ///
    /// # Errors
    /// [`Error::Io`] if the file cannot be read; [`Error::Csv`] naming the line for a missing
    /// `t_s` column, a cell that is not a finite number or a time that does not exceed the
    /// previous one; [`Error::FramesMismatch`] (“timestamps.csv has N rows for M frames”)
    /// unless there are exactly `n_frames` rows.
    pub fn read_csv(path: impl AsRef<Path>, n_frames: usize) -> Result<Self> {
        let path = path.as_ref();
        let [t_s] = read_timed_columns(path, ["t_s"])?;
        check_row_count(path, t_s.len(), n_frames)?;
        Ok(Self { t_s })
    }

    /// Reads the `t_s` column like [`Timestamps::read_csv`], for a stream whose frame count is
    /// not known yet: the count is checked when the stream ends
    /// ([`crate::pipeline::track_source`] does).
    ///
    /// # Errors
    /// As [`Timestamps::read_csv`], without the row-count check.
    pub fn read_csv_any(path: impl AsRef<Path>) -> Result<Self> {
        let [t_s] = read_timed_columns(path.as_ref(), ["t_s"])?;
        Ok(Self { t_s })
    }

    /// The times (s).
    pub fn t_s(&self) -> &[f64] {
        &self.t_s
    }

    /// The times (s), unwrapped.
    pub fn into_vec(self) -> Vec<f64> {
        self.t_s
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// Whether there are no frames.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }
}

/// Reads the `t_s` column (s) of a timestamps CSV with exactly `n_frames` rows; see
/// [`Timestamps::read_csv`].
///
/// # Errors
/// As [`Timestamps::read_csv`].
pub fn read_timestamps_csv(path: impl AsRef<Path>, n_frames: usize) -> Result<Vec<f64>> {
    Timestamps::read_csv(path, n_frames).map(Timestamps::into_vec)
}
