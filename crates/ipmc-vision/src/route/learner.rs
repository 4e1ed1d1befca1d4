//! The route learner: statistics while frames arrive, the route from them at the end.

use image::GrayImage;

use super::axis::rest_outward;
use super::frames::LearningFrames;
use super::mask::MaskMoments;
use super::options::RouteOptions;
use super::regions::{Route, cover, path_of, region_for, step_of};
use super::scan::{grow_window, peak_evidence, scan_in_tiles};
use super::stats::{median, noise_sigma, percentile};
use crate::detect::{Detector, DetectorOptions, Polarity, TipFit, Window};
use crate::evidence::{EvidenceMap, EvidenceOptions};
use crate::{Error, Result};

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
        let sigma = self.sigma;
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
        let (w, h) = (self.width, self.height);
        let swept0 = mask.bounding(w, h);
        let step = (n_frames / PROBE_FRAMES).max(1);

        // 1. Scale and polarity: the evidence filter's signal-to-noise on the moving pixels
        // rises with its box until the box holds the strip's width, then levels off; the
        // smallest box reaching 70 % of the best is about the strip's width.
        let max_box = (w.min(h) / 2).max(2);
        let boxes: Vec<u32> = std::iter::successors(Some(2u32), |b| Some(b * 2))
            .take_while(|&b| b <= max_box)
            .collect();
        let scan_window = grow_window(swept0, f64::from(max_box), w, h);
        let mut snr = vec![[Vec::new(), Vec::new()]; boxes.len()];
        let mut map = EvidenceMap::new();
        frames.visit(step, &mut |_, f| {
            for (&b, per) in boxes.iter().zip(&mut snr) {
                let p = EvidenceOptions {
                    box_px: b,
                    threshold: 0.0,
                    polarity: Polarity::Dark,
                };
                // The filter's noise measured on the frame itself (pixel noise, texture and
                // vignetting alike), not assumed white.
                let (measured, [dark, bright]) = scan_in_tiles(
                    &mut map,
                    f,
                    scan_window,
                    &p,
                    (&self.min, &self.max),
                    threshold,
                );
                let noise = measured.max(p.noise_of(sigma));
                per[0].push(dark / noise);
                per[1].push(bright / noise);
            }
        })?;
        let curve =
            |pol: usize| -> Vec<f64> { snr.iter().map(|per| median(per[pol].clone())).collect() };
        let (dark, bright) = (curve(0), curve(1));
        let best_of = |c: &[f64]| c.iter().copied().fold(0.0f64, f64::max);
        let (pol_first, curve) = if best_of(&dark) >= best_of(&bright) {
            (Polarity::Dark, dark)
        } else {
            (Polarity::Bright, bright)
        };
        let top = best_of(&curve);
        let box0 = boxes
            .iter()
            .zip(&curve)
            .find(|(_, s)| **s >= 0.7 * top)
            .map_or(2, |(&b, _)| b);

        // 2. Direction and polarity: the pair with which the detector finds a strip end
        // pointing that way in the most probe frames. Candidates are the swept area's
        // principal axes and the image axes, both signs; other moving things (a bubble's
        // trail) do not produce strip ends, so they cannot win. A strip far wider than the
        // scan's box (its edges look like thin strips to small boxes) finds no end at that
        // scale: the next larger boxes are tried.
        let candidates: Vec<[f64; 2]> = match self.config.outward {
            Some(o) => {
                let n = (o[0] * o[0] + o[1] * o[1]).sqrt();
                vec![[o[0] / n, o[1] / n]]
            }
            None => {
                let e1 = mask.principal_axis();
                let e2 = [-e1[1], e1[0]];
                vec![
                    e1,
                    [-e1[0], -e1[1]],
                    e2,
                    [-e2[0], -e2[1]],
                    [0.0, 1.0],
                    [0.0, -1.0],
                    [1.0, 0.0],
                    [-1.0, 0.0],
                ]
            }
        };
        let pols = [Polarity::Dark, Polarity::Bright];
        let mut detector = Detector::new();
        let mut probed = 0usize;
        let mut chosen = None;
        // Widths from the scan's box up in steps of 1.5 (a wide strip's band must hold it).
        let ladder: Vec<u32> =
            std::iter::successors(Some(f64::from(box0)), |b| Some(b * LADDER_STEP))
                .map(|b| (b.round() as u32 / 2 * 2).max(2))
                .take_while(|&b| b <= max_box)
                .collect();
        let mut ladder = ladder;
        let mut rung = 0;
        // Widths of the ends found on a rung that did not win: a strip far wider than the box
        // (a microscope view) is found now and then, and its width says which box to try.
        let mut widths_seen: Vec<f64> = Vec::new();
        let mut jumps = 0;
        while rung < ladder.len() {
            let b = ladder[rung];
            rung += 1;
            // The filter's noise and the strip's evidence at this box, measured on the middle
            // learning frame (the scan's figures belong to its own boxes).
            let (mut noise_b, mut peak_b) = (0.0f64, 0.0f64);
            let pol_index = usize::from(pol_first == Polarity::Bright);
            frames.visit(n_frames / 2, &mut |i, f| {
                if i > 0 {
                    let e = EvidenceOptions {
                        box_px: b,
                        threshold: 0.0,
                        polarity: Polarity::Dark,
                    };
                    map.compute(f, scan_window, &e);
                    // The white-noise figure: the measured spread of a map over a wide strip
                    // is the strip itself, not noise.
                    noise_b = e.noise_of(sigma);
                    let rows = 0..map.grid().1;
                    peak_b =
                        peak_evidence(&map, &self.min, &self.max, threshold, w, rows)[pol_index];
                }
            })?;
            let params =
                self.provisional(f64::from(b), pol_first, peak_b / noise_b.max(1e-9), noise_b);
            let grow = params.fit_length_px + params.half_band_px + params.flank_px + 4.0;
            let swept = grow_window(swept0, grow, w, h);
            let mut found = vec![[0usize; 2]; candidates.len()];
            probed = 0;
            frames.visit(step, &mut |_, f| {
                probed += 1;
                for (&d, count) in candidates.iter().zip(&mut found) {
                    for (pol, c) in pols.iter().zip(count.iter_mut()) {
                        let p = DetectorOptions {
                            polarity: *pol,
                            ..params
                        };
                        // The end must point the candidate way (within 45°).
                        if let Ok(fit) = detector.detect(f, &p, swept, d, None, None)
                            && fit.axis[0] * d[0] + fit.axis[1] * d[1]
                                > std::f64::consts::FRAC_1_SQRT_2
                        {
                            *c += 1;
                            widths_seen.push(fit.width_px);
                        }
                    }
                }
            })?;
            let mut best = (0usize, [0.0, 1.0], Polarity::Dark);
            for (&d, count) in candidates.iter().zip(&found) {
                for (&pol, &c) in pols.iter().zip(count) {
                    if c > best.0 {
                        best = (c, d, pol);
                    }
                }
            }
            if best.0 >= 3 {
                chosen = Some((best, params, swept));
                break;
            }
            // Ends found, too few, and wider than this rung's strip: next, the box their width
            // asks for (at most three such jumps), unless a rung tried is it.
            if jumps < 3 && !widths_seen.is_empty() {
                let wanted = median(std::mem::take(&mut widths_seen)) / LADDER_STEP;
                let b_new = ((wanted.round() as u32) / 2 * 2).clamp(2, max_box);
                let near = |t: u32| (f64::from(t) / f64::from(b_new)).ln().abs() < 0.1;
                if b_new > b && !ladder[..rung].iter().any(|&t| near(t)) {
                    jumps += 1;
                    ladder.insert(rung, b_new);
                }
            }
            widths_seen.clear();
        }
        let Some((best, mut params, mut swept)) = chosen else {
            return Err(Error::RouteLearning {
                reason: format!(
                    "no strip end found in {probed} probe frames (looked in every direction, \
                     dark and bright strips, strips {box0} to {max_box} px wide)"
                ),
            });
        };
        let probe_dir = best.1;
        params.polarity = best.2;

        // 3. The free end in every learning frame; too few finds is an error.
        let mut detect_all = |params: &DetectorOptions, swept: Window| -> Result<Vec<TipFit>> {
            let mut fits = Vec::with_capacity(n_frames);
            frames.visit(1, &mut |_, f| {
                fits.extend(
                    detector
                        .detect(f, params, swept, probe_dir, None, None)
                        .ok(),
                );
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
        };
        let fits = detect_all(&params, swept)?;
        // 4. The strip measured: its width (the cross-section's), contrast, the edges' blur;
        // every size derived from them, then the end found again with those.
        let width_px = median(fits.iter().map(|f| f.width_px).collect());
        let contrast = median(fits.iter().map(|f| f.mass_per_px / width_px).collect());
        params = self.for_measured_strip(width_px, contrast, params.polarity);
        let grow = params.fit_length_px + params.half_band_px + params.flank_px + 4.0;
        swept = grow_window(swept0, grow, w, h);
        let fits = detect_all(&params, swept)?;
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

        // 5. The rest axis, measured (not snapped to the image's axes): the free end's path
        // runs across it, so the path's principal axis is the lateral direction (exact for a
        // sweep symmetric about rest); the strip points out along the fits' own axes.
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
        let route = Route {
            width: w,
            height: h,
            outward,
            swept,
            path,
            regions,
            spacing_px,
            params,
            learnt_frames: n_frames,
            step_px: step_of(&fits),
            typical_snr,
        };
        Ok(route)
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
