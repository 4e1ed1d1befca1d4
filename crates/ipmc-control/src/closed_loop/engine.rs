//! The sample loop behind [`run_observed`](super::run_observed), one copy per schedule (a
//! reading at every plant sample, or at the sensor's rate) and latency line (none, or some),
//! chosen once before the first sample so that the per-sample code branches on neither.

use ipmc_plant::DiscreteSystem;

use super::{LoopOptions, Observer, Sample, Sensor, Trace};
use crate::controller::Controller;
use crate::{Error, Result};

/// What the loop drives: the plant, the controller, the sensor and the observer.
pub(super) struct Parts<'a, P: ?Sized, C: ?Sized, S: ?Sized, O: ?Sized> {
    pub plant: &'a mut P,
    pub controller: &'a mut C,
    pub sensor: &'a mut S,
    pub observer: &'a mut O,
}

/// Runs every sample of `r` into `trace` (allocated to `r`'s length by the caller).
/// `PERIODIC`: the sensor reads every `period_s` seconds, not every sample; `DELAYED`: its
/// readings pass a latency line of `sensor.latency()` readings.
pub(super) fn samples<P, C, S, O, const PERIODIC: bool, const DELAYED: bool>(
    parts: Parts<'_, P, C, S, O>,
    r: &[f64],
    config: &LoopOptions,
    period_s: f64,
    trace: &mut Trace,
) -> Result<()>
where
    P: DiscreteSystem + ?Sized,
    C: Controller + ?Sized,
    S: Sensor + ?Sized,
    O: Observer + ?Sized,
{
    let Parts {
        plant,
        controller,
        sensor,
        observer,
    } = parts;
    let (ts_s, limit, divergence) = (config.ts_s(), config.limit(), config.divergence_limit());
    // The latency line: the last `latency + 1` readings (zero before the first).
    let mut in_flight = if DELAYED {
        vec![0.0; sensor.latency().saturating_add(1).min(r.len() + 1)]
    } else {
        Vec::new()
    };
    let mut head = 0;
    let mut last_reading = 0.0;
    let mut seen = 0.0;
    let mut next_read_s = 0.0;
    let mut u_applied = 0.0;
    let mut saturated = false;
    let (mut measurements, mut missed) = (0, 0);
    for (index, &ri) in r.iter().enumerate() {
        let t = index as f64 * ts_s;
        let y = plant.output();
        let magnitude = y.abs();
        // The limit is finite, so ∞ exceeds it; NaN is caught apart (`|`: one branch).
        if magnitude.is_nan() | (magnitude > divergence) {
            return Err(Error::Diverged { t_s: t, magnitude });
        }
        // Half a plant sample of slack absorbs rounding in the frame times.
        let due = !PERIODIC || t + 0.5 * ts_s >= next_read_s;
        if due {
            if PERIODIC {
                next_read_s += period_s;
            }
            measurements += 1;
            match sensor.measure(t, y) {
                Ok(Some(reading)) => last_reading = reading,
                Ok(None) => missed += 1,
                Err(e) => return Err(Error::Sensor(e)),
            }
            seen = if DELAYED {
                in_flight[head] = last_reading;
                // A wrap-around instead of `%`: a division per sample costs more than the plant.
                head += 1;
                if head == in_flight.len() {
                    head = 0;
                }
                // After the write, `head` is the oldest entry: the one `latency` readings back.
                in_flight[head]
            } else {
                last_reading
            };
            let command = controller.update(ri, seen);
            saturated = limit.is_saturated(command);
            u_applied = limit.apply(command);
        }
        sensor.drive(u_applied);
        plant.step(u_applied);
        let e = ri - y;
        trace.t_s.push(t);
        trace.y.push(y);
        trace.e.push(e);
        trace.u.push(u_applied);
        trace.saturated.push(saturated);
        trace.measured.push(seen);
        trace.parameters.extend_from_slice(controller.parameters());
        let sample = Sample {
            index,
            t_s: t,
            r: ri,
            y,
            e,
            u_v: u_applied,
            saturated,
            measured: seen,
        };
        if !observer.on_sample(&sample) {
            trace.r.truncate(index + 1);
            break;
        }
    }
    trace.measurements = measurements;
    trace.missed = missed;
    Ok(())
}
