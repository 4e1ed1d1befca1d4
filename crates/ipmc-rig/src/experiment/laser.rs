//! The laser loop: one controller update per 1 ms release, on the latest telemetry.

use super::Task;
use super::law::Law;
use super::log::{Recorder, Row};
use super::prepare::rest;
use super::state::{Partial, Run, finish, wait_until};
use super::summary::{Histogram, StopReason, empty_summary};
use crate::Result;
use crate::camera::LiveCamera;
use crate::drive::Drive;
use crate::faults::{Fault, FaultKind};
use std::time::{Duration, Instant};
pub(super) fn laser_run<D: Drive>(
    run: &mut Run<'_, D>,
    mut cam: Option<&mut LiveCamera>,
    task: &mut Task<'_>,
    recorder: &mut dyn Recorder,
) -> Result<Partial> {
    let info = run.drive.inner().info();
    let period_s = 1.0 / f64::from(info.telemetry_hz);
    let mut summary = empty_summary(0.0);
    if let Some(f) = rest(run, cam.as_deref_mut(), None, recorder)? {
        summary.stop = StopReason::Fault(f);
        return Ok((summary, Some(Instant::now())));
    }
    let capacity = (run.config.duration_s() / period_s * 1.1) as usize + 64;
    let mut latency = Histogram::new();
    let mut jitter = Histogram::new();
    // The laser's scale is the drive's own calibration (CALIBRATION), not a constant here.
    let cal = run.drive.inner().calibration().values;
    let full_scale = run.drive.inner().info().laser_full_scale;
    let laser_mm = move |counts: u16| cal.laser_mm(counts, full_scale);
    let zero_mm = run.last.map_or(0.0, |r| laser_mm(r.telemetry.laser_adc));
    let mut law = Law::new(task, capacity, run.drive.effective_limit_v())?;
    let mut last_progress = Instant::now();
    let period = Duration::from_secs_f64(period_s);
    // The host's own 1 kHz clock (sleep, then spin to the release), reading the latest
    // telemetry at each release: the loop's timing does not depend on how the link delivers.
    run.t0 = Instant::now();
    let mut release = run.t0 + period;
    let stopping: Option<Fault> = loop {
        if let Some(f) = run.stop_requested() {
            break Some(f);
        }
        if run.t(release) >= run.config.duration_s() {
            break None;
        }
        // Frames are not used; keep the pipe flowing.
        if let Some(c) = cam.as_deref_mut() {
            while let Ok(Some(f)) = c.next_frame(Duration::ZERO) {
                c.recycle(f);
            }
        }
        wait_until(release, Duration::from_secs_f64(run.config.spin_s()));
        let woke = Instant::now();
        let late = woke.saturating_duration_since(release);
        jitter.record(late.as_secs_f64() * 1e3);
        if late > Duration::from_micros(100) {
            summary.late_wakes += 1;
        }
        let seen = run.telemetry;
        let fault = match run.drain() {
            Ok(f) => f,
            Err(e) => Some(run.fault(FaultKind::Link, e.to_string())),
        };
        if let Some(f) = fault {
            break Some(f);
        }
        if run.telemetry == seen {
            summary.stale_readings += 1;
        }
        let Some(reading) = run.last else {
            release += period;
            continue;
        };
        let t = run.t(release);
        let spot_mm = laser_mm(reading.telemetry.laser_adc) - zero_mm;
        let (r_mm, sent) = match law.step(run, t, spot_mm) {
            Ok(x) => x,
            Err(f) => break Some(f),
        };
        let done = Instant::now();
        let lat_ms = done.saturating_duration_since(release).as_secs_f64() * 1e3;
        latency.record(lat_ms);
        if done > release + period {
            summary.deadline_misses += 1;
        }
        summary.updates += 1;
        let row = Row {
            t_s: t,
            frame: None,
            capture_to_command_ms: lat_ms,
            tip_mm: spot_mm,
            r_mm,
            e_mm: r_mm - spot_mm,
            u_cmd_v: sent,
            u_applied_v: reading.applied_v(),
            current_ma: reading.current_ma(),
            status: "laser",
            fault: None,
        };
        if let Some(f) = run.after_update(&row, 0, &latency, &mut last_progress, recorder) {
            break Some(f);
        }
        // The next release; after an overrun, the next one still ahead (missed periods are
        // deadline misses, not a burst of catch-up updates).
        release += period;
        let now = Instant::now();
        while release + period < now {
            release += period;
            summary.deadline_misses += 1;
        }
    };
    let dropped = cam.map_or(0, |c| c.dropped());
    finish(
        run, summary, stopping, law.hold, period_s, latency, jitter, dropped, recorder,
    )
}
