//! Before the run: learning the route (camera feedback) and the rest at 0 V.

use super::law::Sampler;
use super::log::{Progress, Recorder};
use super::state::Run;
use crate::camera::LiveCamera;
use crate::drive::Drive;
use crate::faults::Fault;
use crate::{Error, Result};
use ipmc_plant::signals::Signal;
use ipmc_vision::route::RouteLearner;
use ipmc_vision::source::GrayImage;
use ipmc_vision::tracker::Tracker;
use std::time::{Duration, Instant};
/// Learns the route from the paper's sinusoid; returns the tracker.
pub(super) fn learn<D: Drive>(
    run: &mut Run<'_, D>,
    cam: &mut LiveCamera,
    recorder: &mut dyn Recorder,
) -> Result<Tracker> {
    let sine = Signal::sine(0.5, 1.5, 0.0)?;
    let mut input = Sampler::new(&sine)?;
    let start = Instant::now();
    let (w, h) = cam.size();
    let n = (run.config.learn_s() * cam.fps().unwrap_or(60.0)).ceil() as usize + 2;
    // Bounded: at most 60 s of frames, each checked against vision's memory budget.
    let bytes = n as u64 * u64::from(w) * u64::from(h);
    if bytes > ipmc_vision::source::DEFAULT_MEMORY_BUDGET_BYTES {
        return Err(Error::Camera {
            what: format!(
                "learning would keep {n} frames of {w}×{h} px ({bytes} bytes); shorten learn_s"
            ),
        });
    }
    let mut learner = RouteLearner::new(run.config.route())?;
    let mut frames: Vec<GrayImage> = Vec::with_capacity(n);
    let stall = Duration::from_secs(2);
    while start.elapsed().as_secs_f64() < run.config.learn_s() {
        if let Some(f) = run.stop_requested() {
            return Err(Error::Safety {
                what: format!("while learning the route: {}", f.detail),
            });
        }
        if let Some(f) = run.drain()? {
            return Err(Error::Safety {
                what: format!(
                    "while learning the route: {}: {}",
                    f.kind.as_str(),
                    f.detail
                ),
            });
        }
        let Some(frame) = cam.next_frame(stall)? else {
            return Err(Error::Camera {
                what: format!(
                    "no frame for {} s while learning the route",
                    stall.as_secs()
                ),
            });
        };
        let t = start.elapsed().as_secs_f64();
        run.drive.command(input.at(t))?;
        learner.push(&frame.image)?;
        if frames.len() < n {
            frames.push(frame.image.clone());
        }
        cam.recycle(frame);
        recorder.progress(&Progress {
            phase: "learn",
            t_s: t,
            row: None,
            lost_frames: 0,
            latency_p99_ms: 0.0,
        });
    }
    // Learning the route takes longer than the watchdog allows without a command: hold 0 V
    // and keep the drive alive from this thread while another learns.
    run.drive.command(0.0)?;
    let route = std::thread::scope(|s| -> Result<_> {
        let job = s.spawn(move || learner.finish(&mut frames));
        while !job.is_finished() {
            std::thread::sleep(Duration::from_millis(20));
            run.drive.command(0.0)?;
        }
        job.join()
            .map_err(|_| Error::Camera {
                what: "route learning panicked".into(),
            })?
            .map_err(Error::from)
    })?;
    Ok(Tracker::new(route, run.config.tracker())?)
}

/// Waits at 0 V for `rest_s`, tracking (camera) or reading (laser) to settle.
pub(super) fn rest<D: Drive>(
    run: &mut Run<'_, D>,
    mut cam: Option<&mut LiveCamera>,
    tracker: Option<&mut Tracker>,
    recorder: &mut dyn Recorder,
) -> Result<Option<Fault>> {
    run.drive.command(0.0)?;
    let start = Instant::now();
    let mut tracker = tracker;
    let mut beat = Instant::now();
    while start.elapsed().as_secs_f64() < run.config.rest_s() {
        if let Some(f) = run.stop_requested() {
            return Ok(Some(f));
        }
        if let Some(f) = run.drain()? {
            return Ok(Some(f));
        }
        if let Some(cam) = cam.as_deref_mut() {
            if let Some(frame) = cam.next_frame(Duration::from_millis(5))? {
                if let Some(t) = tracker.as_deref_mut() {
                    t.track(
                        &frame.image,
                        start.elapsed().as_secs_f64(),
                        Some(run.current_ma()),
                    );
                }
                cam.recycle(frame);
            }
        } else {
            std::thread::sleep(Duration::from_millis(2));
        }
        if beat.elapsed() > Duration::from_millis(20) {
            run.drive.command(0.0)?;
            beat = Instant::now();
        }
        recorder.progress(&Progress {
            phase: "rest",
            t_s: start.elapsed().as_secs_f64(),
            row: None,
            lost_frames: 0,
            latency_p99_ms: 0.0,
        });
    }
    Ok(None)
}
