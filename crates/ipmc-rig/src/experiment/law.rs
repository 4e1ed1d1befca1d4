//! The control law both loops apply: the reference or input over time, the controller, the
//! command and the hold's record.

use super::Task;
use super::state::Run;
use crate::drive::Drive;
use crate::faults::{Fault, FaultKind};
use crate::{Error, Result};
use ipmc_control::closed_loop::Trace;
use ipmc_control::metrics::{self, Band, HoldTime};
use ipmc_plant::signals::{Signal, SignalIter};
/// The reference or input at a time, from a signal sampled at 1 ms.
pub(super) struct Sampler {
    iter: SignalIter,
    n: u64,
    value: f64,
}

impl Sampler {
    const TS_S: f64 = 1e-3;

    pub(super) fn new(signal: &Signal) -> Result<Self> {
        let mut iter = signal.iter(Self::TS_S)?;
        let value = iter.next().unwrap_or(0.0);
        Ok(Self { iter, n: 0, value })
    }

    /// The value at `t_s` (times must not decrease).
    pub(super) fn at(&mut self, t_s: f64) -> f64 {
        let k = (t_s / Self::TS_S).round().max(0.0) as u64;
        if k > self.n {
            if let Some(v) = self.iter.nth((k - self.n - 1) as usize) {
                self.value = v;
            }
            self.n = k;
        }
        self.value
    }
}

/// The hold's record: one entry per controller update.
pub(super) struct HoldRecord {
    pub(super) r: Vec<f64>,
    e: Vec<f64>,
    saturated: Vec<bool>,
}

impl HoldRecord {
    pub(super) fn with_capacity(n: usize) -> Self {
        Self {
            r: Vec::with_capacity(n),
            e: Vec::with_capacity(n),
            saturated: Vec::with_capacity(n),
        }
    }

    pub(super) fn hold(self, ts_s: f64, band: Band) -> HoldTime {
        let trace = Trace::of_errors(ts_s, self.r, self.e, self.saturated);
        metrics::hold_time(&trace, band, metrics::DEFAULT_DWELL_S)
    }
}

/// What both loops do with a measurement: the controller on the reference (closed loop) or
/// the input (open loop), the command through the safety layer, and the hold's record.
pub(super) struct Law<'t, 'c> {
    task: &'t mut Task<'c>,
    signal: Sampler,
    pub(super) hold: HoldRecord,
    limit_v: f64,
}

impl<'t, 'c> Law<'t, 'c> {
    /// The law of `task` (its controller reset), for about `updates` updates.
    pub(super) fn new(task: &'t mut Task<'c>, updates: usize, limit_v: f64) -> Result<Self> {
        let (signal, capacity) = match task {
            Task::Closed {
                reference,
                controller,
            } => {
                controller.reset();
                (Sampler::new(reference)?, updates)
            }
            Task::Open { input } => (Sampler::new(input)?, 0),
        };
        Ok(Self {
            task,
            signal,
            hold: HoldRecord::with_capacity(capacity),
            limit_v,
        })
    }

    /// One update at `t_s` on the measured `y_mm`: the reference (NaN open loop) and the
    /// voltage sent, or the fault that stops the run.
    pub(super) fn step<D: Drive>(
        &mut self,
        run: &mut Run<'_, D>,
        t_s: f64,
        y_mm: f64,
    ) -> std::result::Result<(f64, f64), Fault> {
        let (r_mm, u) = match &mut *self.task {
            Task::Closed { controller, .. } => {
                let r = self.signal.at(t_s);
                (r, controller.update(r, y_mm))
            }
            Task::Open { .. } => (f64::NAN, self.signal.at(t_s)),
        };
        let sent = run.drive.command(u).map_err(|e| {
            let kind = if matches!(e, Error::Safety { .. }) {
                FaultKind::Drive
            } else {
                FaultKind::Link
            };
            run.fault(kind, e.to_string())
        })?;
        if r_mm.is_finite() {
            self.hold.r.push(r_mm);
            self.hold.e.push(r_mm - y_mm);
            self.hold.saturated.push(u.abs() >= self.limit_v);
        }
        Ok((r_mm, sent))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipmc_plant::signals::Signal;

    #[test]
    #[allow(clippy::float_cmp)] // a step's two levels, exactly
    fn sampler_follows_the_signal() {
        let s = Signal::step(5.0, 0.5).unwrap();
        let mut r = Sampler::new(&s).unwrap();
        assert_eq!(r.at(0.0), 0.0);
        assert_eq!(r.at(0.4), 0.0);
        assert_eq!(r.at(0.6), 5.0);
        assert_eq!(r.at(10.0), 5.0);
    }
}
