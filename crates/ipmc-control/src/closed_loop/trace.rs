//! What the loop records: the [`Trace`].

use super::LoopOptions;

/// Everything recorded by the loop, one entry per plant sample.
#[derive(Debug, Clone, PartialEq, Default)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Trace {
    /// Sample period in seconds.
    pub ts_s: f64,
    /// Time in seconds.
    pub t_s: Vec<f64>,
    /// Reference (mm).
    pub r: Vec<f64>,
    /// Plant output: the tip (mm).
    pub y: Vec<f64>,
    /// Error `r − y` (mm; of the true output, not the measurement).
    pub e: Vec<f64>,
    /// The applied (limited) voltage (V).
    pub u: Vec<f64>,
    /// True where the controller's command was at or beyond the limit.
    pub saturated: Vec<bool>,
    /// What the controller last read (mm; 0 before its first reading arrives).
    pub measured: Vec<f64>,
    /// The controller's adaptive parameters, `parameters().len()` values per sample
    /// (empty for fixed-gain controllers).
    pub parameters: Vec<f64>,
    /// Number of adaptive parameters per sample in [`Trace::parameters`].
    pub parameter_count: usize,
    /// Measurements the sensor was asked for (controller updates).
    pub measurements: usize,
    /// Of those, the ones it missed (`None`).
    pub missed: usize,
}

impl Trace {
    /// An empty trace for a run of `config` over `r` with `parameter_count` adaptive
    /// parameters, its columns allocated to `r`'s length.
    pub(super) fn for_run(config: &LoopOptions, r: &[f64], parameter_count: usize) -> Self {
        let n = r.len();
        Self {
            ts_s: config.ts_s(),
            t_s: Vec::with_capacity(n),
            r: r.to_vec(),
            y: Vec::with_capacity(n),
            e: Vec::with_capacity(n),
            u: Vec::with_capacity(n),
            saturated: Vec::with_capacity(n),
            measured: Vec::with_capacity(n),
            parameters: Vec::with_capacity(n * parameter_count),
            parameter_count,
            measurements: 0,
            missed: 0,
        }
    }

    /// A trace of what the hold metrics ([`hold_time`](crate::metrics::hold_time)) read, from
    /// a log of one's own (a rig's): the sample period `ts_s` (s), and per sample the
    /// reference `r` (mm), the error `e` (mm) and whether the drive was saturated. The other
    /// columns are empty.
    pub fn of_errors(ts_s: f64, r: Vec<f64>, e: Vec<f64>, saturated: Vec<bool>) -> Self {
        Self {
            ts_s,
            r,
            e,
            saturated,
            ..Self::default()
        }
    }
}
