//! Steps 3 to 5 of [`RouteLearner::finish`]: the free end in every learning frame, the strip
//! measured from those finds, and the route along the free end's path.

use super::super::axis::rest_outward;
use super::super::frames::LearningFrames;
use super::super::regions::{Route, cover, path_of, region_for, step_of};
use super::super::stats::median;
use super::probe::End;
use super::{RouteLearner, Sweep};
use crate::detect::{Detector, DetectorOptions, TipFit, Window};
use crate::{Error, Result};

/// The strip as measured on every learning frame (step 4).
pub(super) struct Strip {
    /// Detector settings for the measured strip, with the limits learnt from its finds.
    params: DetectorOptions,
    /// The free end in every learning frame where it was found.
    fits: Vec<TipFit>,
    /// The cross-section's width (px).
    width_px: f64,
    /// Median signal-to-noise of a cross-section.
    typical_snr: f64,
    /// The detector's search window for `params`.
    swept: Window,
}

impl RouteLearner {
    /// Steps 3 and 4: the free end in every learning frame; then the strip measured — its
    /// width (the cross-section's), contrast, the edges' blur — every size derived from them,
    /// and the end found again with those.
    pub(super) fn measure_strip(
        &self,
        frames: &mut dyn LearningFrames,
        detector: &mut Detector,
        sweep: &Sweep,
        end: &End,
    ) -> Result<Strip> {
        let dir = end.direction;
        let fits = self.detect_all(frames, detector, (&end.params, end.swept), dir)?;
        let width_px = median(fits.iter().map(|f| f.width_px).collect());
        let contrast = median(fits.iter().map(|f| f.mass_per_px / width_px).collect());
        let mut params = self.for_measured_strip(width_px, contrast, end.params.polarity);
        let swept = self.search_window(sweep.window, &params);
        let fits = self.detect_all(frames, detector, (&params, swept), dir)?;
        let typical_snr = median(fits.iter().map(|f| f.snr).collect());
        if typical_snr < self.config.min_strip_snr {
            return Err(Error::RouteLearning {
                reason: format!(
                    "the strip stands out of the noise by only {typical_snr:.1} σ per \
                     cross-section (at least {} is needed to place its end to a pixel in one \
                     frame): more light or contrast, less noise",
                    self.config.min_strip_snr
                ),
            });
        }
        params.mass_ratio = Some(median(fits.iter().map(TipFit::mass_ratio).collect()));
        params.flank_rms_limit =
            Some(1.3 * median(fits.iter().map(|f| f.flank_rms).collect()) + 0.5);
        // Weak evidence is no measurement: an end whose cross-section stands out of the noise
        // by much less than the strip's usually does is a `predicted` row, not a guess.
        params.min_snr = params
            .min_snr
            .max(0.4 * median(fits.iter().map(|f| f.snr).collect()));
        Ok(Strip {
            params,
            fits,
            width_px,
            typical_snr,
            swept,
        })
    }

    /// Step 3: the free end, pointing along `dir`, in every learning frame; too few finds is
    /// an error.
    fn detect_all(
        &self,
        frames: &mut dyn LearningFrames,
        detector: &mut Detector,
        (params, swept): (&DetectorOptions, Window),
        dir: [f64; 2],
    ) -> Result<Vec<TipFit>> {
        let n_frames = self.count;
        let mut fits = Vec::with_capacity(n_frames);
        frames.visit(1, &mut |_, f| {
            fits.extend(detector.detect(f, params, swept, dir, None, None).ok());
        })?;
        if fits.len() < 10 {
            return Err(Error::RouteLearning {
                reason: format!(
                    "the free end was found in only {} of {n_frames} learning frames",
                    fits.len()
                ),
            });
        }
        Ok(fits)
    }

    /// Step 5, the route: the rest axis, measured (not snapped to the image's axes): the free
    /// end's path runs across it, so the path's principal axis is the lateral direction (exact
    /// for a sweep symmetric about rest); the strip points out along the fits' own axes. Then
    /// the regions along the path.
    pub(super) fn route_along(&self, strip: Strip, probe_dir: [f64; 2]) -> Route {
        let (w, h) = (self.width, self.height);
        let Strip {
            params,
            fits,
            width_px,
            typical_snr,
            mut swept,
        } = strip;
        let outward = match self.config.outward {
            Some(_) => probe_dir,
            None => rest_outward(&fits, probe_dir, width_px),
        };
        let lateral = [outward[1], -outward[0]];
        let path = path_of(&fits, lateral);
        let region_px = match self.config.region_px {
            Some(r) => r,
            None => region_for(&params, &fits),
        };
        let spacing_px = region_px * (1.0 - self.config.overlap);
        let regions = cover(&path, spacing_px, region_px);
        for r in &regions {
            swept = swept.union(&r.window(w, h));
        }
        Route {
            width: w,
            height: h,
            outward,
            swept,
            path,
            regions,
            spacing_px,
            params,
            learnt_frames: self.count,
            step_px: step_of(&fits),
            typical_snr,
        }
    }
}
