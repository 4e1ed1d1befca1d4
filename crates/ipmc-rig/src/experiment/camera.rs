//! The camera loop: one controller update per tracked frame.

use super::Task;
use super::law::Law;
use super::log::{Recorder, Row};
use super::prepare::{learn, rest};
use super::state::{KEEP_ALIVE, Partial, Run, finish};
use super::summary::{Histogram, StopReason, Summary, empty_summary};
use crate::camera::{LiveCamera, LiveFrame};
use crate::drive::Drive;
use crate::faults::{Fault, FaultKind};
use crate::{Error, Result};
use ipmc_vision::tracker::{Status, TipMeasurement, Tracker};
use std::time::{Duration, Instant};

/// The camera-feedback run: route learning, the rest, then one controller update per tracked
/// frame until the duration, a stop or a fault.
pub(super) fn camera_run<D: Drive>(
    run: &mut Run<'_, D>,
    cam: &mut LiveCamera,
    task: &mut Task<'_>,
    fps: f64,
    recorder: &mut dyn Recorder,
) -> Result<Partial> {
    let period_s = 1.0 / fps;
    let stall_s = run.config.stall_s().unwrap_or((4.0 * period_s).max(0.05));
    let mut tracker = match prepare(run, cam, recorder)? {
        Ok(tracker) => tracker,
        Err(stopped) => return Ok(stopped),
    };
    let capacity = (run.config.duration_s() * fps * 1.1) as usize + 64;
    let mut tally = Tally {
        summary: empty_summary(0.0),
        latency: Histogram::new(),
        period_s,
    };
    let mut jitter = Histogram::new();
    let mut tip = Tip {
        lateral: tracker.route().lateral(),
        mm_per_px: run.config.mm_per_px(),
        zero_px: None,
        mm: 0.0,
        lost_since: None,
    };
    let mut last_frame_at = Instant::now();
    let mut arrivals = Arrivals {
        period_s,
        last_arrival: None,
        last_index: None,
    };
    let mut last_progress = Instant::now();
    let mut law = Law::new(task, capacity, run.drive.effective_limit_v())?;
    // Frames the reader dropped while learning and resting are not the run's.
    let dropped_before = cam.dropped();
    run.t0 = Instant::now();
    let stopping: Option<Fault> = loop {
        if let Some(f) = run.stop_requested() {
            break Some(f);
        }
        if run.t(Instant::now()) >= run.config.duration_s() {
            break None;
        }
        if let Some(f) = run.drain()? {
            break Some(f);
        }
        let frame = match cam.next_frame(Duration::from_millis(2)) {
            Ok(Some(f)) => f,
            Ok(None) => match no_frame(run, last_frame_at, stall_s) {
                Some(f) => break Some(f),
                None => continue,
            },
            Err(e) => break Some(run.fault(FaultKind::CameraStall, e.to_string())),
        };
        last_frame_at = frame.arrival;
        arrivals.count(&frame, &mut tally.summary, &mut jitter);
        let t = run.t(frame.arrival);
        let m = tracker.track(&frame.image, t, Some(run.current_ma()));
        if m.status == Status::Lost {
            tally.summary.lost_frames += 1;
        }
        if tip.update(&m, frame.arrival, run.config.lost_s()) {
            cam.recycle(frame);
            break Some(run.fault(
                FaultKind::TrackingLost,
                format!(
                    "the tip lost for more than {:.0} ms",
                    run.config.lost_s() * 1e3
                ),
            ));
        }
        let row = update(run, &mut law, &frame, t, tip.mm, m.status, &mut tally);
        cam.recycle(frame);
        let row = match row {
            Ok(row) => row,
            Err(f) => break Some(f),
        };
        if let Some(f) = run.after_update(
            &row,
            tally.summary.lost_frames,
            &tally.latency,
            &mut last_progress,
            recorder,
        ) {
            break Some(f);
        }
    };
    let dropped = cam.dropped() - dropped_before;
    let Tally {
        summary, latency, ..
    } = tally;
    finish(
        run, summary, stopping, law.hold, period_s, latency, jitter, dropped, recorder,
    )
}

/// Learning first (its failures are errors: nothing has been held yet), then the rest; `Err`
/// holds the partial result of a fault during the rest.
fn prepare<D: Drive>(
    run: &mut Run<'_, D>,
    cam: &mut LiveCamera,
    recorder: &mut dyn Recorder,
) -> Result<std::result::Result<Tracker, Partial>> {
    let mut tracker = if run.config.learn_s() > 0.0 {
        learn(run, cam, recorder)?
    } else {
        return Err(Error::Camera {
            what: "camera feedback needs route learning (learn_s > 0)".into(),
        });
    };
    if let Some(f) = rest(run, Some(cam), Some(&mut tracker), recorder)? {
        let mut summary = empty_summary(0.0);
        summary.stop = StopReason::Fault(f);
        return Ok(Err((summary, Some(Instant::now()))));
    }
    Ok(Ok(tracker))
}

/// What the loop counts as it goes: the summary so far, the capture-to-command latencies, and
/// the frame period they are held to (s).
struct Tally {
    summary: Summary,
    latency: Histogram,
    period_s: f64,
}

/// The controller's update on `frame`'s tip `tip_mm` at `t` (s): the command sent, its
/// latency counted, and the log's row; `Err` is the law's fault.
fn update<D: Drive>(
    run: &mut Run<'_, D>,
    law: &mut Law<'_, '_>,
    frame: &LiveFrame,
    t: f64,
    tip_mm: f64,
    status: Status,
    tally: &mut Tally,
) -> std::result::Result<Row, Fault> {
    let (r_mm, sent) = law.step(run, t, tip_mm)?;
    let lat_ms = frame.arrival.elapsed().as_secs_f64() * 1e3;
    tally.latency.record(lat_ms);
    if lat_ms > tally.period_s * 1e3 {
        tally.summary.deadline_misses += 1;
    }
    tally.summary.updates += 1;
    let e_mm = r_mm - tip_mm;
    Ok(Row {
        t_s: t,
        frame: Some(frame.index),
        capture_to_command_ms: lat_ms,
        tip_mm,
        r_mm,
        e_mm,
        u_cmd_v: sent,
        u_applied_v: run.applied_v(),
        current_ma: run.current_ma(),
        status: status.as_str(),
        fault: None,
    })
}

/// Between frames: the drive kept alive, and a camera silent for longer than `stall_s` is a
/// fault.
fn no_frame<D: Drive>(run: &mut Run<'_, D>, last_frame_at: Instant, stall_s: f64) -> Option<Fault> {
    if let Err(e) = run.drive.keep_alive(KEEP_ALIVE) {
        return Some(run.fault(FaultKind::Link, e.to_string()));
    }
    let since = last_frame_at.elapsed().as_secs_f64();
    (since > stall_s).then(|| {
        run.fault(
            FaultKind::CameraStall,
            format!(
                "no frame for {:.0} ms (stall limit {:.0} ms)",
                since * 1e3,
                stall_s * 1e3
            ),
        )
    })
}

/// The frames' arrivals: how many, the gaps in their indices, and their jitter.
struct Arrivals {
    period_s: f64,
    last_arrival: Option<Instant>,
    last_index: Option<usize>,
}

impl Arrivals {
    /// Counts `frame` in `summary` and its interval's jitter in `jitter`.
    fn count(&mut self, frame: &LiveFrame, summary: &mut Summary, jitter: &mut Histogram) {
        summary.frames += 1;
        if let Some(prev) = self.last_index {
            summary.dropped_frames += frame.index.saturating_sub(prev + 1) as u64;
        }
        self.last_index = Some(frame.index);
        if let Some(prev) = self.last_arrival {
            let dt = frame.arrival.saturating_duration_since(prev).as_secs_f64();
            jitter.record((dt - self.period_s).abs() * 1e3);
        }
        self.last_arrival = Some(frame.arrival);
    }
}

/// The measured tip (mm along the route's lateral direction, from the first tracked
/// position), and since when it is lost.
struct Tip {
    lateral: [f64; 2],
    mm_per_px: f64,
    zero_px: Option<[f64; 2]>,
    /// The latest tip (mm); kept while the tip is lost.
    mm: f64,
    lost_since: Option<Instant>,
}

impl Tip {
    /// Takes the measurement of the frame that arrived at `arrival`; `true` when the tip has
    /// been lost for more than `lost_s`.
    fn update(&mut self, m: &TipMeasurement, arrival: Instant, lost_s: f64) -> bool {
        match m.status {
            Status::Lost => {
                let since = *self.lost_since.get_or_insert(arrival);
                arrival.duration_since(since).as_secs_f64() > lost_s
            }
            Status::Ok | Status::Predicted => {
                self.lost_since = None;
                let p = [m.x_px, m.y_px];
                let p0 = *self.zero_px.get_or_insert(p);
                self.mm = ((p[0] - p0[0]) * self.lateral[0] + (p[1] - p0[1]) * self.lateral[1])
                    * self.mm_per_px;
                false
            }
        }
    }
}
