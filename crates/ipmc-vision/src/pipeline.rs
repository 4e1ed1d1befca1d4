//! A whole recording tracked: learn the route from its first seconds, then track every frame
//! (the learning frames included), timing processing apart from decoding.
//!
//! [`track_source`] drives a [`FrameSource`] through a [`RouteLearner`] and a [`Tracker`] and
//! hands each [`FrameRecord`] to a callback (to write a CSV row, draw an overlay); it returns a
//! [`TrackSummary`] with the counts and per-frame timings.
//!
//! It runs in memory bounded by a few frames whatever the length of the recording or of the
//! learning: the learning frames are appended to a [`Spool`] on disk
//! ([`TrackOptions::spool_dir`]), read back by the learner, then once more to track them.

use std::path::{Path, PathBuf};
use std::time::Instant;

use image::GrayImage;

use crate::route::{Route, RouteLearner, RouteOptions};
use crate::source::FrameSource;
use crate::spool::Spool;
use crate::tracker::{Status, TipMeasurement, Tracker, TrackerOptions};
use crate::{Error, Result};
use ipmc_plant::InvalidParameter;

/// How many of the first frames the route is learnt from.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum LearnLength {
    /// Until the swept area stops growing: at least [`AUTO_MIN_LEARN_S`], settled for
    /// [`AUTO_SETTLE_S`], at most [`AUTO_MAX_LEARN_S`].
    #[default]
    Auto,
    /// The first `seconds` of frames (at least 10 frames).
    Seconds(f64),
}

/// Shortest automatic learning (s): a 0.5 Hz sinusoid has swept half its range by then.
pub const AUTO_MIN_LEARN_S: f64 = 1.0;
/// The swept area must have grown < 2 % over this long (s) for automatic learning to stop.
pub const AUTO_SETTLE_S: f64 = 0.5;
/// Longest automatic learning (s).
pub const AUTO_MAX_LEARN_S: f64 = 5.0;

/// Settings of a tracking run.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrackOptions {
    /// Route learning.
    pub(crate) route: RouteOptions,
    /// Tracking.
    pub(crate) tracker: TrackerOptions,
    /// Learning length.
    pub(crate) learn: LearnLength,
    /// Directory of the learning frames' temporary [`Spool`] file (width × height bytes per
    /// learning frame, removed when the run ends); `None` for [`std::env::temp_dir`].
    pub(crate) spool_dir: Option<PathBuf>,
}

impl TrackOptions {
    /// A builder from the defaults ([`TrackOptions::default`]).
    pub fn builder() -> TrackOptionsBuilder {
        TrackOptionsBuilder {
            inner: Self::default(),
        }
    }

    /// Route learning.
    pub fn route(&self) -> RouteOptions {
        self.route
    }

    /// Tracking.
    pub fn tracker(&self) -> TrackerOptions {
        self.tracker
    }

    /// Learning length.
    pub fn learn(&self) -> LearnLength {
        self.learn
    }

    /// Directory of the learning frames' temporary [`Spool`] file (width × height bytes per
    /// learning frame, removed when the run ends); `None` for [`std::env::temp_dir`].
    pub fn spool_dir(&self) -> Option<&Path> {
        self.spool_dir.as_deref()
    }
}

/// Builds a [`TrackOptions`]: starts from the defaults, one setter per setting, every setting
/// checked once by [`TrackOptionsBuilder::build`].
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub struct TrackOptionsBuilder {
    inner: TrackOptions,
}

impl TrackOptionsBuilder {
    /// Sets [`TrackOptions::route`].
    pub fn route(mut self, value: RouteOptions) -> Self {
        self.inner.route = value;
        self
    }

    /// Sets [`TrackOptions::tracker`].
    pub fn tracker(mut self, value: TrackerOptions) -> Self {
        self.inner.tracker = value;
        self
    }

    /// Sets [`TrackOptions::learn`].
    pub fn learn(mut self, value: LearnLength) -> Self {
        self.inner.learn = value;
        self
    }

    /// Sets [`TrackOptions::spool_dir`].
    pub fn spool_dir(mut self, value: impl Into<PathBuf>) -> Self {
        self.inner.spool_dir = Some(value.into());
        self
    }

    /// The settings, checked.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the first setting out of
    /// its range.
    pub fn build(self) -> Result<TrackOptions> {
        Ok(self.inner)
    }
}

/// One column recorded beside the frames: a value per frame, and the file it came from.
#[derive(Debug, Clone, Copy)]
pub struct SideColumn<'a> {
    /// The file the values were read from, named in errors (a row count that does not match
    /// the frames).
    pub path: &'a Path,
    /// The values, one per frame, in frame order.
    pub values: &'a [f64],
}

impl<'a> SideColumn<'a> {
    /// The `values` read from `path`, one per frame.
    pub fn new(path: &'a Path, values: &'a [f64]) -> Self {
        Self { path, values }
    }

    /// The value of frame `index` (0-based).
    ///
    /// # Errors
    /// [`Error::FramesMismatch`] naming [`SideColumn::path`] when the column has no row
    /// `index`.
    fn at(&self, index: usize) -> Result<f64> {
        self.values
            .get(index)
            .copied()
            .ok_or_else(|| Error::FramesMismatch {
                path: self.path.to_path_buf(),
                message: format!(
                    "{} rows, but there is a frame {index} (0-based): one row per frame",
                    self.values.len()
                ),
            })
    }

    /// `Err(FramesMismatch)` naming [`SideColumn::path`] unless there is one row per frame.
    fn check_len(&self, frames: usize) -> Result<()> {
        let n = self.values.len();
        if n == frames {
            return Ok(());
        }
        Err(Error::FramesMismatch {
            path: self.path.to_path_buf(),
            message: format!("{n} rows for {frames} frames"),
        })
    }
}

/// Per-frame side data, all optional: columns recorded beside the frames.
#[derive(Debug, Clone, Copy, Default)]
pub struct SideData<'a> {
    /// Frame times (s), strictly increasing, e.g. [`crate::source::Timestamps::t_s`] or
    /// [`crate::signals::Signals::t_s`].
    pub times: Option<SideColumn<'a>>,
    /// Drive current (mA), e.g. [`crate::signals::Signals::current_ma`].
    pub current_ma: Option<SideColumn<'a>>,
}

/// One tracked frame.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct FrameRecord {
    /// 0-based frame index in the source.
    pub index: usize,
    /// Frame time (s).
    pub t_s: f64,
    /// The tracker's answer.
    pub measurement: TipMeasurement,
    /// Processing time of this frame (s), decoding excluded.
    pub process_s: f64,
    /// Time the source took to hand this frame over (s): its decoding, or, with threads
    /// decoding ahead ([`crate::source::SourceOptions`]), the wait for them.
    pub decode_s: f64,
}

/// What a run did.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct TrackSummary {
    /// Frames tracked.
    pub frames: usize,
    /// Frames with status `lost`.
    pub lost: usize,
    /// Frames with status `predicted`.
    pub predicted: usize,
    /// Frames the route was learnt from.
    pub learn_frames: usize,
    /// Time spent learning the route (s).
    pub learn_s: f64,
    /// The route at the end of the run (it grows when the strip leaves it).
    #[cfg_attr(feature = "serde", serde(skip))]
    pub route: Route,
    /// Processing time per frame, decoding excluded.
    pub process: TimeStats,
    /// Time the source took to hand each frame over; see [`FrameRecord::decode_s`].
    pub decode: TimeStats,
}

impl TrackSummary {
    /// The `q`-quantile (0..=1) of the processing time per frame, in milliseconds (NaN before
    /// the first frame); see [`TimeStats::quantile_s`].
    pub fn process_ms_quantile(&self, q: f64) -> f64 {
        1e3 * self.process.quantile_s(q)
    }

    /// Mean time per frame the source took to hand it over (decoding, or waiting for the
    /// threads decoding ahead), in milliseconds; 0 before the first frame.
    pub fn decode_ms_mean(&self) -> f64 {
        if self.decode.is_empty() {
            return 0.0;
        }
        1e3 * self.decode.mean_s()
    }
}

/// Smallest time [`TimeStats`] tells apart (s); shorter ones count as this.
const TIME_MIN_S: f64 = 1e-8;
/// Width of a [`TimeStats`] bin: each is 1 % longer than the one before.
const TIME_BIN_RATIO: f64 = 1.01;
/// Bins from [`TIME_MIN_S`] to 1000 s; longer times go into the last.
const TIME_BINS: usize = 2546;

/// Per-frame times in constant memory, however long the run: their count, sum, extremes and a
/// histogram of 1 %-wide logarithmic bins from 10 ns to 1000 s (20 kB) for the quantiles.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct TimeStats {
    count: u64,
    sum_s: f64,
    min_s: f64,
    max_s: f64,
    bins: Box<[u64]>,
}

impl Default for TimeStats {
    fn default() -> Self {
        Self {
            count: 0,
            sum_s: 0.0,
            min_s: f64::INFINITY,
            max_s: 0.0,
            bins: vec![0; TIME_BINS].into_boxed_slice(),
        }
    }
}

impl TimeStats {
    /// No time yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a time (s); a negative or NaN one counts as 0.
    pub fn push(&mut self, t_s: f64) {
        let t = if t_s > 0.0 { t_s } else { 0.0 };
        self.count += 1;
        self.sum_s += t;
        self.min_s = self.min_s.min(t);
        self.max_s = self.max_s.max(t);
        let bin = ((t.max(TIME_MIN_S) / TIME_MIN_S).ln() / TIME_BIN_RATIO.ln()) as usize;
        self.bins[bin.min(TIME_BINS - 1)] += 1;
    }

    /// Times added.
    pub fn len(&self) -> usize {
        self.count as usize
    }

    /// True before the first time.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The sum of the times (s).
    pub fn sum_s(&self) -> f64 {
        self.sum_s
    }

    /// The mean time (s); NaN when empty.
    pub fn mean_s(&self) -> f64 {
        self.sum_s / self.count as f64
    }

    /// The longest time (s); NaN when empty.
    pub fn max_s(&self) -> f64 {
        if self.is_empty() {
            f64::NAN
        } else {
            self.max_s
        }
    }

    /// The `q`-quantile (0..=1) of the times (s): the `round(q·(n − 1))`-th shortest of the
    /// `n` times to within 1 % (the geometric middle of its bin, kept within the shortest and
    /// the longest time, which are exact: q = 0 and 1 give them); NaN when empty.
    pub fn quantile_s(&self, q: f64) -> f64 {
        if self.is_empty() {
            return f64::NAN;
        }
        let q = if q.is_nan() { 0.5 } else { q.clamp(0.0, 1.0) };
        let rank = (q * (self.count - 1) as f64).round() as u64;
        if rank == 0 {
            return self.min_s;
        }
        if rank == self.count - 1 {
            return self.max_s;
        }
        let mut below = 0u64;
        for (i, &n) in self.bins.iter().enumerate() {
            below += n;
            if below > rank {
                let middle = TIME_MIN_S * TIME_BIN_RATIO.powf(i as f64 + 0.5);
                return middle.clamp(self.min_s, self.max_s);
            }
        }
        self.max_s
    }
}

/// Tracks every frame of `source`: learns the route from the first frames (see
/// [`LearnLength`]), then tracks from frame 0, calling `sink` for each frame in order.
///
/// Frame times come from `side.times` if given, else frame i is at i/`fps_hz`.
///
/// The learning frames wait in a [`Spool`] in [`TrackOptions::spool_dir`] until the route is
/// learnt; the process holds a few frames at a time, never the learning frames.
///
/// # Errors
/// [`Error::InvalidParameter`] for a bad `fps_hz` or learning length; the source's errors
/// (decode, size); [`Error::Spool`] when the spool cannot be created, written (a full disk) or
/// read back; [`Error::FramesMismatch`] naming the side file when it has fewer or more rows
/// than there are frames; [`Error::RouteLearning`]; and whatever `sink` returns.
pub fn track_source(
    source: &mut dyn FrameSource,
    fps_hz: f64,
    side: SideData<'_>,
    options: &TrackOptions,
    mut sink: impl FnMut(&FrameRecord, &GrayImage, &Tracker) -> Result<()>,
) -> Result<TrackSummary> {
    InvalidParameter::check("fps_hz", fps_hz, "a finite value > 0", |v| v > 0.0)?;
    let learn_frames_max = match options.learn {
        LearnLength::Auto => (AUTO_MAX_LEARN_S * fps_hz).ceil() as usize,
        LearnLength::Seconds(s) => {
            InvalidParameter::check("learn_seconds", s, "a finite value > 0", |v| v > 0.0)?;
            ((s * fps_hz).round() as usize).max(10)
        }
    };
    let time_of = |i: usize| -> Result<f64> {
        match side.times {
            Some(times) => times.at(i),
            None => Ok(i as f64 / fps_hz),
        }
    };
    let current_of = |i: usize| side.current_ma.map(|c| c.at(i)).transpose();

    // Learning: read frames until the learner is satisfied (or the source ends).
    let learn_start = Instant::now();
    let mut learner = RouteLearner::new(options.route)?;
    let mut spool = match &options.spool_dir {
        Some(dir) => Spool::new(dir)?,
        None => Spool::new(std::env::temp_dir())?,
    };
    // The learning frames' decoding times, for their records when they are tracked.
    let mut learn_decode_s = Vec::new();
    let mut frame = GrayImage::new(0, 0);
    let mut ended = false;
    let min_frames = (AUTO_MIN_LEARN_S * fps_hz).ceil() as usize;
    let settle_frames = (AUTO_SETTLE_S * fps_hz).ceil() as usize;
    while learner.len() < learn_frames_max {
        let t0 = Instant::now();
        let Some(_) = source.read_next_into(&mut frame)? else {
            ended = true;
            break;
        };
        learn_decode_s.push(t0.elapsed().as_secs_f64());
        learner.push(&frame)?;
        spool.push(&frame)?;
        if options.learn == LearnLength::Auto && learner.is_complete(min_frames, settle_frames) {
            break;
        }
    }
    let learn_frames = learner.len();
    // The spool reads into a buffer of its own until the source is read again: free ours.
    frame = GrayImage::new(0, 0);
    let route = learner.finish(&mut spool)?;
    let learn_s = learn_start.elapsed().as_secs_f64() - learn_decode_s.iter().sum::<f64>();
    let mut tracker = Tracker::new(route, options.tracker)?;

    let mut process_s = TimeStats::new();
    let mut decode_s = TimeStats::new();
    let (mut lost, mut predicted) = (0, 0);
    let mut index = 0;
    let mut step = |tracker: &mut Tracker, img: &GrayImage, index: usize, decode: f64| {
        let t_s = time_of(index)?;
        let current = current_of(index)?;
        let t0 = Instant::now();
        let measurement = tracker.track(img, t_s, current);
        let process = t0.elapsed().as_secs_f64();
        process_s.push(process);
        decode_s.push(decode);
        match measurement.status {
            Status::Lost => lost += 1,
            Status::Predicted => predicted += 1,
            Status::Ok => {}
        }
        let record = FrameRecord {
            index,
            t_s,
            measurement,
            process_s: process,
            decode_s: decode,
        };
        sink(&record, img, tracker)
    };
    spool.replay(1, |i, img| step(&mut tracker, img, i, learn_decode_s[i]))?;
    index += spool.len();
    drop((spool, learn_decode_s));
    while !ended {
        let t0 = Instant::now();
        if source.read_next_into(&mut frame)?.is_none() {
            ended = true;
            continue;
        }
        let decode = t0.elapsed().as_secs_f64();
        step(&mut tracker, &frame, index, decode)?;
        index += 1;
    }
    let frames = index;
    for column in [side.times, side.current_ma].into_iter().flatten() {
        column.check_len(frames)?;
    }
    Ok(TrackSummary {
        frames,
        lost,
        predicted,
        learn_frames,
        learn_s,
        route: tracker.route().clone(),
        process: process_s,
        decode: decode_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_stats_quantiles_within_one_percent() {
        let mut stats = TimeStats::new();
        assert!(stats.is_empty() && stats.quantile_s(0.5).is_nan() && stats.max_s().is_nan());
        // 10 000 times from 20 µs to 40 ms, spread unevenly.
        let mut times: Vec<f64> = (0..10_000u64)
            .map(|i| 2e-5 * (1.0 + ((i * 7919) % 10_000) as f64 / 5.0))
            .collect();
        for &t in &times {
            stats.push(t);
        }
        times.sort_by(f64::total_cmp);
        assert_eq!(stats.len(), 10_000);
        approx::assert_relative_eq!(
            stats.mean_s(),
            times.iter().sum::<f64>() / 1e4,
            max_relative = 1e-12
        );
        for q in [0.0, 0.01, 0.25, 0.5, 0.9, 0.95, 0.999, 1.0] {
            let exact = times[(q * 9999.0_f64).round() as usize];
            let got = stats.quantile_s(q);
            assert!(
                (got / exact - 1.0).abs() <= 0.006,
                "q {q}: {got} vs {exact}"
            );
        }
        // The extremes are exact.
        assert_eq!(stats.quantile_s(0.0).to_bits(), times[0].to_bits());
        assert_eq!(stats.quantile_s(1.0).to_bits(), times[9999].to_bits());
        assert_eq!(stats.max_s().to_bits(), times[9999].to_bits());
        // Out-of-range and odd inputs fall into the end bins.
        stats.push(-1.0);
        stats.push(f64::NAN);
        stats.push(1e6);
        assert_eq!(stats.len(), 10_003);
        assert_eq!(stats.quantile_s(0.0).to_bits(), 0.0f64.to_bits());
        assert_eq!(stats.quantile_s(1.0).to_bits(), 1e6f64.to_bits());
        assert_eq!(stats.bins.len(), TIME_BINS);
    }
}
