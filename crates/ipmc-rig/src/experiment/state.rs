//! The state the phases share: the drive, the fault monitor and the telemetry counters; the
//! wait for a release and the stop's bookkeeping.

use super::RunOptions;
use super::law::HoldRecord;
use super::log::{Progress, Recorder, Row};
use super::summary::{Histogram, StopReason, Summary};
use crate::Result;
use crate::drive::{Drive, Reading, SafeDrive};
use crate::faults::{Fault, FaultKind, FaultMonitor};
use crate::protocol::Faults;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
/// A heartbeat when nothing was sent for this long (a fifth of the firmware's watchdog).
pub(super) const KEEP_ALIVE: Duration = Duration::from_millis(20);

/// Waits until `release`: a sleep to `spin` before it, then a spin.
pub(super) fn wait_until(release: Instant, spin: Duration) {
    let now = Instant::now();
    if release > now + spin {
        std::thread::sleep(release - now - spin);
    }
    while Instant::now() < release {
        std::hint::spin_loop();
    }
}

/// The state shared by the phases.
pub(super) struct Run<'d, D: Drive> {
    pub(super) drive: &'d mut SafeDrive<D>,
    pub(super) config: RunOptions,
    pub(super) monitor: FaultMonitor,
    pub(super) last: Option<Reading>,
    pub(super) last_seq: Option<u16>,
    pub(super) telemetry: u64,
    pub(super) telemetry_gaps: u64,
    pub(super) peak_applied_v: f64,
    pub(super) t0: Instant,
}

impl<D: Drive> Run<'_, D> {
    /// The operator's stop (Ctrl-C, SIGTERM) as a fault.
    pub(super) fn stop_requested(&self) -> Option<Fault> {
        let asked = self.config.stop().as_ref();
        asked.is_some_and(|s| s.load(Ordering::Relaxed)).then(|| {
            self.fault(
                FaultKind::Interrupted,
                "stop requested (Ctrl-C or SIGTERM)".into(),
            )
        })
    }

    pub(super) fn t(&self, at: Instant) -> f64 {
        at.saturating_duration_since(self.t0).as_secs_f64()
    }

    pub(super) fn fault(&self, kind: FaultKind, detail: String) -> Fault {
        Fault {
            kind,
            t_s: self.t(Instant::now()),
            detail,
        }
    }

    /// Handles one telemetry reading: counters, the current detectors, the drive's flags.
    pub(super) fn on_reading(&mut self, r: Reading) -> Option<Fault> {
        self.telemetry += 1;
        if let Some(prev) = self.last_seq {
            self.telemetry_gaps += u64::from(r.telemetry.seq.wrapping_sub(prev).saturating_sub(1));
        }
        self.last_seq = Some(r.telemetry.seq);
        self.peak_applied_v = self.peak_applied_v.max(r.applied_v().abs());
        self.last = Some(r);
        let latched = r.telemetry.faults.latched();
        if latched != Faults::default() {
            let cause = if latched.contains(Faults::RESET) {
                format!("; the drive reset, cause {}", self.reset_cause())
            } else {
                String::new()
            };
            return Some(Fault {
                kind: FaultKind::Drive,
                t_s: self.t(r.arrival),
                detail: format!(
                    "the drive latched {} ({:.1} mA, {:.3} V read back at the time){cause}",
                    latched.names(),
                    r.current_ma(),
                    r.measured_v()
                ),
            });
        }
        self.monitor.on_reading(self.t(r.arrival), &r)
    }

    /// Why the drive reset, from a fresh `INFO` (asked for here, waited for up to 200 ms);
    /// `unknown (no INFO after the reset)` if none came.
    pub(super) fn reset_cause(&mut self) -> String {
        let before = self.drive.inner().infos_received();
        if self.drive.inner().request_info().is_err() {
            return "unknown (the link failed)".into();
        }
        let asked = Instant::now();
        while asked.elapsed() < Duration::from_millis(200) {
            if self.drive.inner().infos_received() > before {
                let info = self.drive.inner().info();
                return format!(
                    "{} (MCUSR 0x{:02X})",
                    info.reset_cause.names(),
                    info.reset_cause.0
                );
            }
            if self
                .drive
                .inner()
                .next_reading(Duration::from_millis(10))
                .is_err()
            {
                break;
            }
        }
        "unknown (no INFO after the reset)".into()
    }

    /// Reads all pending telemetry; a fault, or a link silent for too long.
    pub(super) fn drain(&mut self) -> Result<Option<Fault>> {
        while let Some(r) = self.drive.inner().next_reading(Duration::ZERO)? {
            if let Some(f) = self.on_reading(r) {
                return Ok(Some(f));
            }
        }
        Ok(self.link_silent())
    }

    pub(super) fn link_silent(&self) -> Option<Fault> {
        let since = self
            .last
            .map_or(self.t0, |r| r.arrival)
            .elapsed()
            .as_secs_f64();
        (since > self.config.link_timeout_s()).then(|| {
            self.fault(
                FaultKind::Link,
                format!("no telemetry for {:.0} ms", since * 1e3),
            )
        })
    }

    /// After an update: the stuck-strip check on the measured tip, the row, and every 250 ms
    /// the progress line.
    pub(super) fn after_update(
        &mut self,
        row: &Row,
        lost_frames: u64,
        latency: &Histogram,
        last_progress: &mut Instant,
        recorder: &mut dyn Recorder,
    ) -> Option<Fault> {
        if let Some(f) = self.monitor.on_tip(row.t_s, row.tip_mm) {
            return Some(f);
        }
        if let Err(e) = recorder.row(row) {
            return Some(self.fault(FaultKind::Log, e.to_string()));
        }
        if last_progress.elapsed() > Duration::from_millis(250) {
            *last_progress = Instant::now();
            recorder.progress(&Progress {
                phase: "run",
                t_s: row.t_s,
                row: Some(*row),
                lost_frames,
                latency_p99_ms: latency.quantile(0.99),
            });
        }
        None
    }

    pub(super) fn applied_v(&self) -> f64 {
        self.last.map_or(0.0, |r| r.applied_v())
    }

    pub(super) fn current_ma(&self) -> f64 {
        self.last.map_or(0.0, |r| r.current_ma())
    }
}

/// The summary before the stop's figures, and when the stopping fault was detected.
pub(super) type Partial = (Summary, Option<Instant>);

#[allow(clippy::too_many_arguments)]
pub(super) fn finish<D: Drive>(
    run: &mut Run<'_, D>,
    mut summary: Summary,
    stopping: Option<Fault>,
    hold: HoldRecord,
    ts_s: f64,
    latency: Histogram,
    jitter: Histogram,
    reader_dropped: u64,
    recorder: &mut dyn Recorder,
) -> Result<Partial> {
    let fault_at = stopping.as_ref().map(|_| Instant::now());
    summary.run_s = run
        .t(Instant::now())
        .min(run.config.duration_s().max(0.0) + 1.0);
    let r_end = hold.r.last().copied();
    if let Some(r) = r_end {
        summary.band_mm = run.config.band().half_width_mm(r);
        summary.hold = Some(hold.hold(ts_s, run.config.band()));
    }
    summary.latency = latency.summary();
    summary.jitter = jitter.summary();
    summary.dropped_frames += reader_dropped;
    if let Some(f) = stopping {
        let row = Row {
            t_s: f.t_s,
            frame: None,
            capture_to_command_ms: f64::NAN,
            tip_mm: f64::NAN,
            r_mm: f64::NAN,
            e_mm: f64::NAN,
            u_cmd_v: 0.0,
            u_applied_v: run.applied_v(),
            current_ma: run.current_ma(),
            status: "stop",
            fault: Some(f.kind),
        };
        let _ = recorder.row(&row);
        summary.stop = StopReason::Fault(f);
    }
    Ok((summary, fault_at))
}
