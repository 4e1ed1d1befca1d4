//! Watching the loop as it runs: the [`Observer`] called after every plant sample (progress,
//! early stop), `()` for none.

/// One plant sample of the loop as it was recorded in the [`Trace`](super::Trace).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Sample {
    /// The sample's index `n` (0 first).
    pub index: usize,
    /// Its time `n·ts_s` in seconds.
    pub t_s: f64,
    /// The reference (mm).
    pub r: f64,
    /// The plant's output: the tip (mm).
    pub y: f64,
    /// The error `r − y` (mm).
    pub e: f64,
    /// The applied (limited) voltage over the sample (V).
    pub u_v: f64,
    /// True where the controller's command was at or beyond the limit.
    pub saturated: bool,
    /// What the controller last read (mm).
    pub measured: f64,
}

/// Called by [`run_observed`](super::run_observed) after every plant sample, once the sample
/// is recorded; returning `false` stops the loop there (the trace then ends with that sample).
///
/// `()` observes nothing and costs nothing; a closure `FnMut(&Sample) -> bool` is an observer.
///
/// ```
/// use ipmc_control::closed_loop::{LoopOptions, Sample, simulate_observed};
/// use ipmc_control::pid::Pid;
/// use ipmc_plant::model;
///
/// let mut plant = model::paper_model_mm(1e-3)?.simulator();
/// let mut pid = Pid::paper(0.05, 30.0, 0.0, 1e-3)?;
/// // Stop once the error is within 2 % of the 1 mm setpoint.
/// let mut settled = |s: &Sample| s.index < 10 || s.e.abs() > 0.02;
/// let trace = simulate_observed(&mut plant, &mut pid, &vec![1.0; 5000], &LoopOptions::new(1e-3)?, &mut settled)?;
/// assert!(trace.e.len() < 5000);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub trait Observer {
    /// Sees `sample`; `true` to go on, `false` to stop after it.
    fn on_sample(&mut self, sample: &Sample) -> bool;
}

impl Observer for () {
    #[inline(always)]
    fn on_sample(&mut self, _sample: &Sample) -> bool {
        true
    }
}

impl<F: FnMut(&Sample) -> bool> Observer for F {
    #[inline]
    fn on_sample(&mut self, sample: &Sample) -> bool {
        self(sample)
    }
}
