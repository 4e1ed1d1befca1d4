//! The route learner: statistics while frames arrive, the route from them at the end.

use image::GrayImage;

use super::frames::LearningFrames;
use super::mask::MaskMoments;
use super::options::RouteOptions;
use super::regions::Route;
use super::scan::grow_window;
use super::stats::{noise_sigma, percentile};
use crate::detect::{Detector, DetectorOptions, Polarity, Window};
use crate::evidence::{EvidenceMap, EvidenceOptions};
use crate::{Error, Result};

mod measure;
mod probe;

/// What [`RouteLearner::finish`] knows of the sweep before it reads a frame again.
struct Sweep {
    /// Threshold on max − min above which a pixel was swept (grey levels).
    threshold: u8,
    /// Bounding box of the swept pixels.
    window: Window,
    /// Every `step`-th learning frame is a probe frame.
    step: usize,
}

/// Learns the [`Route`] from the first frames of a run.
///
/// [`RouteLearner::push`] takes each learning frame as it streams and keeps only per-pixel
/// statistics (two bytes per pixel), never the frame; [`RouteLearner::finish`] then reads the
/// frames again through [`LearningFrames`].
#[derive(Debug, Clone)]
pub struct RouteLearner {
    config: RouteOptions,
    width: u32,
    height: u32,
    min: Vec<u8>,
    max: Vec<u8>,
    count: usize,
    sigma: f64,
    swept_history: Vec<usize>,
}

/// Learning frames probed when choosing the free end's direction and the strip's polarity.
const PROBE_FRAMES: usize = 12;

/// Ratio of consecutive evidence boxes tried when looking for the strip's end.
const LADDER_STEP: f64 = 1.5;

/// Frames between two measurements of the swept area (for [`RouteLearner::is_complete`]).
const SWEPT_CHECK_FRAMES: usize = 6;

impl RouteLearner {
    /// A learner for frames of any size (fixed by the first frame).
    ///
    /// # Errors
    /// None today (the options were checked when built).
    pub fn new(config: RouteOptions) -> Result<Self> {
        Ok(Self {
            config,
            width: 0,
            height: 0,
            min: Vec::new(),
            max: Vec::new(),
            count: 0,
            sigma: 0.0,
            swept_history: Vec::new(),
        })
    }

    /// Adds the next learning frame.
    ///
    /// # Errors
    /// [`Error::ImageTooSmall`] for a frame smaller than 32×32 px; [`Error::FrameSize`] (path
    /// `frame N`) for a frame whose size differs from the first.
    pub fn push(&mut self, frame: &GrayImage) -> Result<()> {
        let (w, h) = frame.dimensions();
        if self.count == 0 {
            if w < 32 || h < 32 {
                return Err(Error::ImageTooSmall {
                    what: "route learning frame",
                    width: w,
                    height: h,
                });
            }
            self.width = w;
            self.height = h;
            self.min = frame.as_raw().clone();
            self.max = frame.as_raw().clone();
            self.sigma = noise_sigma(frame);
        } else if (w, h) != (self.width, self.height) {
            return Err(Error::FrameSize {
                path: format!("frame {}", self.count).into(),
                width: self.width,
                height: self.height,
                found_width: w,
                found_height: h,
            });
        } else {
            for ((lo, hi), &v) in self.min.iter_mut().zip(&mut self.max).zip(frame.as_raw()) {
                *lo = (*lo).min(v);
                *hi = (*hi).max(v);
            }
        }
        self.count += 1;
        if self.count.is_multiple_of(SWEPT_CHECK_FRAMES) {
            let (area, _) = self.swept_mask_stats();
            self.swept_history.push(area);
        }
        Ok(())
    }

    /// Frames collected so far.
    pub fn len(&self) -> usize {
        self.count
    }

    /// True before the first frame.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Automatic learning length: true once at least `min_frames` were seen and the swept area
    /// grew by less than 2 % over the last `settle_frames` (the strip has covered its range).
    pub fn is_complete(&self, min_frames: usize, settle_frames: usize) -> bool {
        if self.count < min_frames.max(2 * SWEPT_CHECK_FRAMES) {
            return false;
        }
        let back = settle_frames.div_ceil(SWEPT_CHECK_FRAMES).max(1);
        let n = self.swept_history.len();
        if n <= back {
            return false;
        }
        let (then, now) = (self.swept_history[n - 1 - back], self.swept_history[n - 1]);
        now > 0 && (now - then) as f64 <= 0.02 * now as f64
    }

    /// Threshold on max − min, and the number of pixels above it.
    fn swept_mask_stats(&self) -> (usize, u8) {
        let mut hist = [0u64; 256];
        for (&lo, &hi) in self.min.iter().zip(&self.max) {
            hist[usize::from(hi - lo)] += 1;
        }
        let hi = percentile(&hist, 0.999);
        let sigma = self.sigma;
        let threshold = (8.0 * sigma).max(0.4 * hi).min(254.0) as u8;
        let area = hist[usize::from(threshold) + 1..].iter().sum::<u64>() as usize;
        (area, threshold)
    }

    /// Learns the route from the statistics pushed and the same learning frames read again
    /// through `frames` (in the order they were pushed).
    ///
    /// # Errors
    /// [`Error::RouteLearning`] when there are fewer than 10 frames, the strip did not move
    /// enough to see its sweep, the free end's direction is ambiguous (set
    /// [`RouteOptions::outward`]), or the free end was found in fewer than 10 frames; what
    /// `frames` fails with.
    pub fn finish(self, frames: &mut dyn LearningFrames) -> Result<Route> {
        let n_frames = self.count;
        if n_frames < 10 {
            return Err(Error::RouteLearning {
                reason: format!("{n_frames} learning frames; at least 10 are needed"),
            });
        }
        let (area, threshold) = self.swept_mask_stats();
        if area < 50 {
            return Err(Error::RouteLearning {
                reason: format!(
                    "the strip did not move in {n_frames} frames (only {area} pixels changed by \
                     more than {threshold} grey levels); learn over a sinusoid run"
                ),
            });
        }
        let mask = MaskMoments::of(&self.min, &self.max, threshold, self.width as usize);
        let sweep = Sweep {
            threshold,
            window: mask.bounding(self.width, self.height),
            step: (n_frames / PROBE_FRAMES).max(1),
        };
        // 1. Scale and polarity from the evidence scan; 2. the free end's direction (and the
        // polarity) from the detector; 3.–4. the strip measured on every learning frame;
        // 5. the route along its free end's path.
        let mut map = EvidenceMap::new();
        let scale = self.scan_scale(frames, &mut map, &sweep)?;
        let candidates = self.direction_candidates(&mask);
        let mut detector = Detector::new();
        let end = self.find_end(frames, &mut map, &mut detector, &sweep, &scale, &candidates)?;
        let strip = self.measure_strip(frames, &mut detector, &sweep, &end)?;
        Ok(self.route_along(strip, end.direction))
    }

    /// The detector's search window: the swept area `window` grown by what the detector's
    /// `params` look at around an end.
    fn search_window(&self, window: Window, params: &DetectorOptions) -> Window {
        let grow = params.fit_length_px + params.half_band_px + params.flank_px + 4.0;
        grow_window(window, grow, self.width, self.height)
    }

    /// Detector settings from the evidence scan alone: a strip about `box_px` wide whose
    /// evidence stands `snr` times above the filter's measured noise `noise` (grey levels).
    fn provisional(
        &self,
        box_px: f64,
        polarity: Polarity,
        snr: f64,
        noise: f64,
    ) -> DetectorOptions {
        // The box ladder steps by 1.5: the strip may be up to that much wider than the box,
        // and a band narrower than the strip puts its flanks on the strip (no background).
        let mut p = DetectorOptions::for_strip(LADDER_STEP * box_px, 0.8, self.sigma);
        p.polarity = polarity;
        let b = (box_px.round() as u32).max(2);
        let e = EvidenceOptions {
            box_px: b,
            threshold: 0.0,
            polarity,
        };
        p.evidence = EvidenceOptions {
            // Above 5σ of the filter's noise, and 30 % of the strip's own evidence (smooth
            // texture and flicker stay below it).
            threshold: (5.0 * noise).max(0.3 * snr * noise),
            ..e
        };
        p.contrast = snr * noise;
        p
    }

    /// Detector settings for the measured strip.
    fn for_measured_strip(
        &self,
        width_px: f64,
        contrast: f64,
        polarity: Polarity,
    ) -> DetectorOptions {
        // The measured width is the cross-section's √12·std: the strip's own width widened by
        // the blur; its excess over the width of the mass (λ / contrast) bounds the blur.
        let edge_sigma = 0.6;
        let mut p = DetectorOptions::for_strip(width_px, edge_sigma, self.sigma);
        p.polarity = polarity;
        p.contrast = contrast;
        // The measured width holds the blur already: its half and half a pixel is the core
        // (the refinement widens it by the lateral miss still possible).
        p.core_half_px = 0.5 * width_px + 0.5;
        let b = ((width_px.round() as u32).max(2) / 2 * 2).max(2);
        let e = EvidenceOptions {
            box_px: b,
            threshold: 0.0,
            polarity,
        };
        let noise = e.noise_of(self.sigma);
        // The strip's evidence in a box of its width: C·w/b·(1 − 1/3).
        let signal = contrast * width_px.min(f64::from(b)) / f64::from(b) * (2.0 / 3.0);
        p.evidence = EvidenceOptions {
            threshold: (5.0 * noise).max(0.25 * signal),
            ..e
        };
        p
    }
}
