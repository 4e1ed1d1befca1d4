//! The tracker: per frame, choose where to search, detect, and say how sure it is.
//!
//! [`Tracker::track`] takes a frame, its time and (optionally) the drive current and returns a
//! [`TipMeasurement`] with a [`Status`]:
//!
//! - **Small-region search** ([`SearchMode::Small`], the paper's method): the region holding
//!   the last tip, plus the neighbouring region in the direction the strip is predicted to
//!   move. The direction comes from the drive current's sign (the tracker learns which sign
//!   moves the end which way from its own measurements) or, without a current, from the last
//!   motion; a small current and no motion means the strip holds still: one region only.
//! - **Full-frame search** ([`SearchMode::Full`]): the same detector over the whole frame every
//!   time — the baseline of the paper's "17 % faster".
//! - **Failure handling** (the paper's Fig. 3): a miss gives the predicted position with status
//!   [`Status::Predicted`] and enlarges the search window around the prediction (× 2 per miss,
//!   up to the whole area of interest); after [`TrackerOptions::relearn_after`] misses the whole
//!   frame is searched and the rows are [`Status::Lost`] until the end is found again; a find off
//!   the learnt route extends the route (re-learning it).
//!
//! # How a frame goes through the tracker
//!
//! [`Tracker::track`] reads top to bottom, each module calling only those below it:
//!
//! 1. **Where to search** (this module, with [`crate::route`]): the position predicted from the
//!    last one and its velocity; then the window — the small regions of the [`Route`] chosen
//!    from the current or the motion (`choose_regions`), a window around the prediction
//!    growing × 2 per miss, the swept area before the first find, or the whole frame.
//! 2. **Detect** ([`crate::detect`]): [`Detector::detect`] in that window — the evidence map and
//!    its candidates ([`crate::evidence`]), then the sub-pixel end ([`crate::detect::refine_tip`])
//!    and its checks; once more from the evidence's own axis if a stale direction failed it.
//! 3. **Judge** (this module): a find off the learnt path is a [`Miss::OffPath`]; a faint find
//!    far from the prediction waits for the next frame to confirm it ([`Miss::Unconfirmed`]).
//! 4. **Update** (this module, with [`crate::route`]): a find sets the velocity, learns which
//!    way a positive current moves the end, and after misses extends the route
//!    ([`Route::extend`]); a miss gives the prediction ([`Status::Predicted`]) or
//!    [`Status::Lost`].
//!
//! No module below the tracker calls back up: `tracker → route` (the route's accessors and
//! [`Route::extend`], which call only the [`Window`] geometry), `tracker → detect → evidence →
//! moments`, with [`Window`] and [`crate::detect::Polarity`] in a leaf module that calls
//! nothing. (Route learning, before tracking, goes `route → detect` through the same
//! [`Detector`].)

use image::GrayImage;

use crate::detect::{Detector, Miss, TipFit, Window};
use crate::route::Route;
use crate::{Error, Result};
use ipmc_plant::InvalidParameter;

/// Where to search in each frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub enum SearchMode {
    /// Small overlapping regions along the learnt route, chosen from the current and motion.
    #[default]
    Small,
    /// The whole frame, every frame.
    Full,
}

impl std::str::FromStr for SearchMode {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "small" => Ok(SearchMode::Small),
            "full" => Ok(SearchMode::Full),
            _ => Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "search",
                value: f64::NAN,
                expected: "`small` or `full`",
            })),
        }
    }
}

/// How a row's position was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub enum Status {
    /// Measured in this frame.
    Ok,
    /// Not seen in this frame; the position is predicted from the last motion.
    Predicted,
    /// Not seen for too long to predict; no position.
    Lost,
}

impl Status {
    /// `ok`, `predicted` or `lost`, as written in the CSV.
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Predicted => "predicted",
            Status::Lost => "lost",
        }
    }
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Settings of the tracker, made by [`TrackerOptions::builder`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerOptions {
    /// Small regions or the full frame.
    pub(crate) search: SearchMode,
    /// Consecutive misses after which the frame is searched whole and rows become
    /// [`Status::Lost`]; default 5 (1/12 s at 60 fps: longer than a bubble passing the end,
    /// shorter than a prediction stays within a pixel).
    pub(crate) relearn_after: u32,
    /// Below this fraction of the largest |current| seen, with no motion, the strip is taken
    /// to hold still; default 0.05.
    pub(crate) hold_current_fraction: f64,
    /// Below this speed (px per frame) the strip is taken to hold still; default 0.25.
    pub(crate) hold_speed_px_per_frame: f64,
}

impl Default for TrackerOptions {
    fn default() -> Self {
        Self {
            search: SearchMode::Small,
            relearn_after: 5,
            hold_current_fraction: 0.05,
            hold_speed_px_per_frame: 0.25,
        }
    }
}

impl TrackerOptions {
    /// A builder from the defaults ([`TrackerOptions::default`]).
    pub fn builder() -> TrackerOptionsBuilder {
        TrackerOptionsBuilder {
            inner: Self::default(),
        }
    }

    /// Small regions or the full frame.
    pub fn search(&self) -> SearchMode {
        self.search
    }

    /// Consecutive misses after which the frame is searched whole and rows become
    /// [`Status::Lost`]; default 5 (1/12 s at 60 fps: longer than a bubble passing the end,
    /// shorter than a prediction stays within a pixel).
    pub fn relearn_after(&self) -> u32 {
        self.relearn_after
    }

    /// Below this fraction of the largest |current| seen, with no motion, the strip is taken
    /// to hold still; default 0.05.
    pub fn hold_current_fraction(&self) -> f64 {
        self.hold_current_fraction
    }

    /// Below this speed (px per frame) the strip is taken to hold still; default 0.25.
    pub fn hold_speed_px_per_frame(&self) -> f64 {
        self.hold_speed_px_per_frame
    }
}

/// Builds a [`TrackerOptions`]: starts from the defaults, one setter per setting, every setting
/// checked once by [`TrackerOptionsBuilder::build`].
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub struct TrackerOptionsBuilder {
    inner: TrackerOptions,
}

impl TrackerOptionsBuilder {
    /// Sets [`TrackerOptions::search`].
    pub fn search(mut self, value: SearchMode) -> Self {
        self.inner.search = value;
        self
    }

    /// Sets [`TrackerOptions::relearn_after`].
    pub fn relearn_after(mut self, value: u32) -> Self {
        self.inner.relearn_after = value;
        self
    }

    /// Sets [`TrackerOptions::hold_current_fraction`].
    pub fn hold_current_fraction(mut self, value: f64) -> Self {
        self.inner.hold_current_fraction = value;
        self
    }

    /// Sets [`TrackerOptions::hold_speed_px_per_frame`].
    pub fn hold_speed_px_per_frame(mut self, value: f64) -> Self {
        self.inner.hold_speed_px_per_frame = value;
        self
    }

    /// The settings, checked.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the first setting out of
    /// its range.
    pub fn build(self) -> Result<TrackerOptions> {
        self.inner.check()?;
        Ok(self.inner)
    }
}

impl TrackerOptions {
    /// Checks every setting.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `relearn_after` (≥ 1), `hold_current_fraction` (in
    /// [0, 1]) or `hold_speed_px_per_frame` (finite, ≥ 0).
    pub(crate) fn check(&self) -> Result<()> {
        InvalidParameter::check(
            "relearn_after",
            f64::from(self.relearn_after),
            "at least 1",
            |v| v >= 1.0,
        )?;
        InvalidParameter::check(
            "hold_current_fraction",
            self.hold_current_fraction,
            "a value in [0, 1]",
            |v| (0.0..=1.0).contains(&v),
        )?;
        InvalidParameter::check(
            "hold_speed_px_per_frame",
            self.hold_speed_px_per_frame,
            "a finite value >= 0",
            |v| v >= 0.0,
        )?;
        Ok(())
    }
}

/// The tracker's answer for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct TipMeasurement {
    /// Tip x (px); NaN when [`Status::Lost`].
    pub x_px: f64,
    /// Tip y (px); NaN when [`Status::Lost`].
    pub y_px: f64,
    /// How the position was obtained.
    pub status: Status,
    /// Why the detector rejected this frame, if it did.
    pub miss: Option<Miss>,
    /// The window searched for the free edge.
    pub searched: Window,
    /// The detector's fit when the end was found.
    pub fit: Option<TipFit>,
}

#[derive(Debug, Clone, Copy)]
struct Last {
    pos: [f64; 2],
    axis: [f64; 2],
    t_s: f64,
}

/// Tracks the free end frame by frame along a learnt [`Route`].
#[derive(Debug, Clone)]
pub struct Tracker {
    route: Route,
    config: TrackerOptions,
    last: Option<Last>,
    /// Velocity (px/s) from the last two measurements.
    velocity: [f64; 2],
    frame_dt_s: f64,
    misses: u32,
    /// Σ current × velocity along the route: its sign says which way a positive current moves.
    current_velocity: f64,
    max_abs_current_ma: f64,
    frames: u64,
    detector: Detector,
    /// An end found far from the prediction, waiting for the next frame to confirm it.
    pending: Option<[f64; 2]>,
}

impl Tracker {
    /// A tracker on `route`.
    ///
    /// # Errors
    /// None today (the options were checked when built).
    pub fn new(route: Route, config: TrackerOptions) -> Result<Self> {
        Ok(Self::fresh(route, config))
    }

    /// A fresh tracker on this one's route (as extended so far) and settings: no last
    /// position, no motion, no misses.
    pub fn restarted(&self) -> Self {
        Self::fresh(self.route.clone(), self.config)
    }

    fn fresh(route: Route, config: TrackerOptions) -> Self {
        Self {
            route,
            config,
            last: None,
            velocity: [0.0; 2],
            frame_dt_s: 0.0,
            misses: 0,
            current_velocity: 0.0,
            max_abs_current_ma: 0.0,
            frames: 0,
            detector: Detector::new(),
            pending: None,
        }
    }

    /// The route (extended as the tracker re-learns it).
    pub fn route(&self) -> &Route {
        &self.route
    }

    /// The settings.
    pub fn config(&self) -> &TrackerOptions {
        &self.config
    }

    /// Frames processed.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Measures the free end in `frame` taken at `t_s` seconds, with the drive current (mA) at
    /// that time if recorded. Frames must come in time order; a gap (a dropped frame) is fine.
    ///
    /// Does not allocate. A frame of another size than the route's is a miss searched whole.
    pub fn track(
        &mut self,
        frame: &GrayImage,
        t_s: f64,
        current_ma: Option<f64>,
    ) -> TipMeasurement {
        self.frames += 1;
        let dt = self.last.map_or(0.0, |l| (t_s - l.t_s).max(0.0));
        let predicted = self.last.map(|l| {
            [
                l.pos[0] + self.velocity[0] * dt,
                l.pos[1] + self.velocity[1] * dt,
            ]
        });
        if let Some(i) = current_ma.filter(|i| i.is_finite()) {
            self.max_abs_current_ma = self.max_abs_current_ma.max(i.abs());
        }
        let searched = self.search_window(frame, predicted, current_ma);
        let result = self
            .detect_in(frame, searched, predicted)
            .and_then(|fit| self.confirm(fit, predicted));
        match result {
            Ok(fit) => self.found(fit, (t_s, dt), current_ma, searched),
            Err(miss) => self.missed(miss, predicted, searched),
        }
    }

    /// Where to look in `frame`: the small regions around the last end, a growing window
    /// around the `predicted` end after misses, the swept area at first, else the whole frame.
    fn search_window(
        &self,
        frame: &GrayImage,
        predicted: Option<[f64; 2]>,
        current_ma: Option<f64>,
    ) -> Window {
        let (w, h) = frame.dimensions();
        let full = Window::full(frame);
        match (self.config.search, predicted, self.last) {
            _ if (w, h) != (self.route.width(), self.route.height()) => full,
            (SearchMode::Full, _, _) => full,
            (_, Some(p), Some(last)) if self.misses == 0 => {
                self.choose_regions(last.pos, p, current_ma, w, h)
            }
            (_, Some(p), Some(_)) if self.misses < self.config.relearn_after => {
                let size = self.route.regions()[0].size_px * f64::from(1u32 << self.misses.min(4));
                let win = Window::centred(p, size, w, h);
                let swept = self.route.swept();
                if win.area() >= swept.area() {
                    swept
                } else {
                    win
                }
            }
            _ if self.misses == 0 && self.last.is_none() => self.route.swept(),
            _ => full,
        }
    }

    /// The detector on `frame` in `searched`, from the last end's axis and (after a find) the
    /// `predicted` position; a stale direction can fail a good end, so a miss is retried from
    /// the evidence's own axis.
    fn detect_in(
        &mut self,
        frame: &GrayImage,
        searched: Window,
        predicted: Option<[f64; 2]>,
    ) -> std::result::Result<TipFit, Miss> {
        let params = self.route.params();
        let outward = self.route.outward();
        let axis = self.last.map(|l| l.axis);
        let hint = if self.misses == 0 { predicted } else { None };
        let detector = &mut self.detector;
        detector
            .detect(frame, params, searched, outward, axis, hint)
            .or_else(|miss| {
                if axis.is_some() {
                    detector.detect(frame, params, searched, outward, None, None)
                } else {
                    Err(miss)
                }
            })
    }

    /// A find checked against the route and the track: off the learnt path it is a miss; far
    /// from where the end should be and weak it waits for the next frame's confirmation.
    fn confirm(
        &mut self,
        fit: TipFit,
        predicted: Option<[f64; 2]>,
    ) -> std::result::Result<TipFit, Miss> {
        let params = self.route.params();
        // A find far from where the strip should be and under half as strong as the strip
        // usually is, is taken only when the next frame finds the end near it too (or where it
        // would be at the speed it implies): faint noise can pass every check once, the strip
        // passes twice.
        let jump_px = (4.0 * self.route.step_px())
            .max(2.0 * (params.half_band_px + params.flank_px))
            .max(4.0);
        // The end lies on the learnt path (the strip bends, it does not stretch): a find well
        // inside or beyond it is something else.
        let off_path_px = (2.0 * params.half_band_px).max(4.0);
        let pos = [fit.x_px, fit.y_px];
        if self.route.off_path_px(pos).is_some_and(|d| d > off_path_px) {
            return Err(Miss::OffPath);
        }
        let near = |p: [f64; 2]| (p[0] - pos[0]).hypot(p[1] - pos[1]) <= jump_px;
        let expected = predicted.filter(|_| self.misses < self.config.relearn_after);
        // Through the pending find at constant velocity from the last measured end.
        let through = self
            .pending
            .zip(self.last)
            .map(|(q, l)| [2.0 * q[0] - l.pos[0], 2.0 * q[1] - l.pos[1]]);
        let confirmed = fit.snr >= 0.5 * self.route.typical_snr()
            || expected.is_some_and(near)
            || self.pending.is_some_and(near)
            || through.is_some_and(near);
        if confirmed {
            self.pending = None;
            Ok(fit)
        } else {
            self.pending = Some(pos);
            Err(Miss::Unconfirmed)
        }
    }

    /// A confirmed find at `t_s`, `dt` after the last: the velocity (and the current's sign)
    /// learnt from it, the route grown after misses, the measurement.
    fn found(
        &mut self,
        fit: TipFit,
        (t_s, dt): (f64, f64),
        current_ma: Option<f64>,
        searched: Window,
    ) -> TipMeasurement {
        let pos = [fit.x_px, fit.y_px];
        if let Some(last) = self.last
            && dt > 0.0
        {
            let v = [(pos[0] - last.pos[0]) / dt, (pos[1] - last.pos[1]) / dt];
            if self.misses == 0 {
                self.frame_dt_s = dt;
                if let Some(i) = current_ma.filter(|i| i.is_finite()) {
                    let k = self.route.nearest_region(pos);
                    let tan = self.route.tangent(k);
                    self.current_velocity += i * (v[0] * tan[0] + v[1] * tan[1]);
                }
            }
            // After misses the displacement spans a gap: still the best velocity.
            self.velocity = v;
        }
        // Found after misses: possibly off the learnt route, which then grows there.
        if self.misses > 0 && self.config.search == SearchMode::Small {
            self.route.extend(pos);
        }
        self.misses = 0;
        self.last = Some(Last {
            pos,
            axis: fit.axis,
            t_s,
        });
        TipMeasurement {
            x_px: pos[0],
            y_px: pos[1],
            status: Status::Ok,
            miss: None,
            searched,
            fit: Some(fit),
        }
    }

    /// No end measured: the `predicted` position while the track is young enough, else lost.
    fn missed(
        &mut self,
        miss: Miss,
        predicted: Option<[f64; 2]>,
        searched: Window,
    ) -> TipMeasurement {
        self.misses = self.misses.saturating_add(1);
        let (x, y, status) = match predicted {
            Some(p) if self.misses < self.config.relearn_after => (p[0], p[1], Status::Predicted),
            _ => (f64::NAN, f64::NAN, Status::Lost),
        };
        TipMeasurement {
            x_px: x,
            y_px: y,
            status,
            miss: Some(miss),
            searched,
            fit: None,
        }
    }

    /// The small-region window: the region of the last tip, and the neighbour the strip is
    /// predicted to move into (from the current, else from the motion), and the region of the
    /// predicted position.
    fn choose_regions(
        &self,
        last: [f64; 2],
        predicted: [f64; 2],
        current_ma: Option<f64>,
        w: u32,
        h: u32,
    ) -> Window {
        let regions = self.route.regions();
        let k = self.route.nearest_region(last);
        let tan = self.route.tangent(k);
        let speed_px_per_frame =
            (self.velocity[0] * tan[0] + self.velocity[1] * tan[1]) * self.frame_dt_s;
        let moving = speed_px_per_frame.abs() > self.config.hold_speed_px_per_frame;
        // The current says which way once its sign has been learnt; otherwise the motion does.
        let by_current = current_ma.filter(|i| {
            i.is_finite()
                && self.current_velocity != 0.0
                && i.abs() > self.config.hold_current_fraction * self.max_abs_current_ma
        });
        let direction = match by_current {
            Some(i) => Some((i * self.current_velocity).signum()),
            None if moving => Some(speed_px_per_frame.signum()),
            None => None,
        };
        let mut win = regions[k].window(w, h);
        if let Some(d) = direction {
            let next = if d > 0.0 {
                (k + 1).min(regions.len() - 1)
            } else {
                k.saturating_sub(1)
            };
            win = win.union(&regions[next].window(w, h));
        }
        let kp = self.route.nearest_region(predicted);
        if kp != k {
            win = win.union(&regions[kp].window(w, h));
        }
        win
    }
}
