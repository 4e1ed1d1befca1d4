//! Route learning: the area the strip sweeps, the path of its free end, and the small
//! overlapping search regions that cover that path.
//!
//! [`RouteLearner`] takes the first frames of a run (a low-frequency sinusoid is ideal: the
//! strip sweeps its whole range at a speed the camera follows) and [`RouteLearner::finish`]
//! gives a [`Route`]:
//!
//! 1. **Noise**: σ from the median absolute horizontal difference of the first frame (robust to
//!    the strip and to smooth texture).
//! 2. **Swept area R**: per-pixel max − min over the frames; pixels that changed by more than
//!    max(8σ, 40 % of the strip's contrast) — above noise and ±10 % flicker — were crossed by
//!    the strip.
//! 3. **Direction of the free end and polarity**: the detector is tried on a dozen learning
//!    frames for each candidate direction (R's principal axes and the image axes, both signs)
//!    and for a dark and a bright strip; the pair that finds a strip end pointing that way in
//!    the most frames wins. Nothing assumes a vertical strip, and another moving object (a
//!    bubble) cannot win, because it has no strip end. [`RouteConfig::outward`] fixes the
//!    direction when it is known.
//! 4. **Free-end path**: the detector ([`crate::detect`]) run on R in each learning frame; the
//!    detections also teach the detector the strip's polarity, width, contrast and mass per
//!    length.
//! 5. **Regions C**: squares of [`RouteConfig::region_px`] centred along the path, each
//!    sharing [`RouteConfig::overlap`] of its side with the next, so the free end always lies
//!    well inside at least one.

use image::GrayImage;

use crate::detect::{Detector, DetectorParams, Polarity, TipFit, Window};
use crate::evidence::{EvidenceMap, EvidenceParams};
use crate::moments::Moments;
use crate::{Error, Result};
use ipmc_plant::InvalidParameter;

/// Settings of route learning, checked by [`RouteConfig::validate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RouteConfig {
    /// Side of a search region (px); `None` (the default) derives it from the measured strip:
    /// twice the refinement's box across the end, or four evidence boxes, plus 24 px of
    /// motion.
    pub region_px: Option<f64>,
    /// Fraction of a region's side shared with its neighbour, in [0, 0.9]; default 0.5.
    pub overlap: f64,
    /// Unit direction from the clamp to the free end in the image, if known (e.g. `[0, 1]` for
    /// a strip hanging down); `None` learns it from the motion.
    pub outward: Option<[f64; 2]>,
    /// Least usual [`TipFit::snr`] of the strip (its cross-section's contrast in noise σ) for
    /// the route to be learnt; default 6. Below it single frames cannot place the end to a
    /// pixel and the noise passes for the strip now and then: learning refuses rather than
    /// measure garbage.
    pub min_strip_snr: f64,
}

impl Default for RouteConfig {
    fn default() -> Self {
        Self {
            region_px: None,
            overlap: 0.5,
            outward: None,
            min_strip_snr: 6.0,
        }
    }
}

impl RouteConfig {
    /// Checks every setting.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `region_px` (finite, ≥ 16), `overlap` (in
    /// [0, 0.9]) or `outward` (finite, non-zero).
    pub fn validate(&self) -> Result<()> {
        if let Some(r) = self.region_px {
            InvalidParameter::check("region_px", r, "a finite value >= 16", |v| v >= 16.0)?;
        }
        InvalidParameter::check("overlap", self.overlap, "a value in [0, 0.9]", |v| {
            (0.0..=0.9).contains(&v)
        })?;
        InvalidParameter::check(
            "min_strip_snr",
            self.min_strip_snr,
            "a finite value >= 0",
            |v| v >= 0.0,
        )?;
        if let Some(o) = self.outward {
            let n = (o[0] * o[0] + o[1] * o[1]).sqrt();
            InvalidParameter::check("outward", n, "a finite, non-zero direction", |v| v > 0.0)?;
        }
        Ok(())
    }
}

/// A square search region.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Region {
    /// Centre (px).
    pub centre_px: [f64; 2],
    /// Side (px).
    pub size_px: f64,
}

impl Region {
    /// The region's pixels in a `width`×`height` frame.
    pub fn window(&self, width: u32, height: u32) -> Window {
        Window::centred(self.centre_px, self.size_px, width, height)
    }
}

/// A learnt route: where the free end moves and the regions to search.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    width: u32,
    height: u32,
    outward: [f64; 2],
    swept: Window,
    path: Vec<[f64; 2]>,
    regions: Vec<Region>,
    spacing_px: f64,
    params: DetectorParams,
    learnt_frames: usize,
    step_px: f64,
    typical_snr: f64,
}

impl Route {
    /// Frame width (px).
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Frame height (px).
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Unit direction from the clamp to the free end.
    pub fn outward(&self) -> [f64; 2] {
        self.outward
    }

    /// Unit direction across the rest axis, the one displacements are measured along:
    /// `outward` turned by −90° (for a strip hanging down, +x, image right).
    pub fn lateral(&self) -> [f64; 2] {
        [self.outward[1], -self.outward[0]]
    }

    /// The area of interest: the swept area R grown by the detector's box (px).
    pub fn swept(&self) -> Window {
        self.swept
    }

    /// The free end's path (px), ordered along [`Route::lateral`].
    pub fn path(&self) -> &[[f64; 2]] {
        &self.path
    }

    /// The search regions, ordered along the path.
    pub fn regions(&self) -> &[Region] {
        &self.regions
    }

    /// Distance between neighbouring region centres (px).
    pub fn spacing_px(&self) -> f64 {
        self.spacing_px
    }

    /// The detector settings learnt with the route.
    pub fn params(&self) -> &DetectorParams {
        &self.params
    }

    /// The free end's step between consecutive learning frames (px, 90th percentile): the
    /// motion the tracker expects per frame.
    pub fn step_px(&self) -> f64 {
        self.step_px
    }

    /// How far `p` (px) lies from the learnt path along [`Route::outward`] (px), where the path
    /// spans `p`'s lateral position; `None` beyond its ends (the route extends there).
    pub fn off_path_px(&self, p: [f64; 2]) -> Option<f64> {
        let lat = self.lateral();
        let out = self.outward;
        let key = |q: [f64; 2]| q[0] * lat[0] + q[1] * lat[1];
        let k = key(p);
        let i = self.path.partition_point(|q| key(*q) < k);
        if i == 0 || i >= self.path.len() {
            return None;
        }
        let (a, b) = (self.path[i - 1], self.path[i]);
        let (ka, kb) = (key(a), key(b));
        let f = if kb > ka { (k - ka) / (kb - ka) } else { 0.5 };
        let q = [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])];
        Some(((p[0] - q[0]) * out[0] + (p[1] - q[1]) * out[1]).abs())
    }

    /// The strip's usual [`TipFit::snr`] while learning (median).
    pub fn typical_snr(&self) -> f64 {
        self.typical_snr
    }

    /// How many frames the route was learnt from.
    pub fn learnt_frames(&self) -> usize {
        self.learnt_frames
    }

    /// Index of the region whose centre is nearest `p` (px).
    pub fn nearest_region(&self, p: [f64; 2]) -> usize {
        let mut best = (0, f64::INFINITY);
        for (i, r) in self.regions.iter().enumerate() {
            let d = (r.centre_px[0] - p[0]).powi(2) + (r.centre_px[1] - p[1]).powi(2);
            if d < best.1 {
                best = (i, d);
            }
        }
        best.0
    }

    /// Unit tangent of the route at region `i`, pointing toward higher indices.
    pub fn tangent(&self, i: usize) -> [f64; 2] {
        let n = self.regions.len();
        if n < 2 {
            return self.lateral();
        }
        let (a, b) = if i + 1 < n {
            (i, i + 1)
        } else {
            (n - 2, n - 1)
        };
        let d = [
            self.regions[b].centre_px[0] - self.regions[a].centre_px[0],
            self.regions[b].centre_px[1] - self.regions[a].centre_px[1],
        ];
        let len = (d[0] * d[0] + d[1] * d[1]).sqrt();
        if len > 0.0 {
            [d[0] / len, d[1] / len]
        } else {
            self.lateral()
        }
    }

    /// Extends the route to a free-end position found off it (after a re-acquisition): adds a
    /// region centred on `p` unless one already covers it with half a spacing to spare.
    /// Regions stay ordered along the lateral direction. Returns whether one was added.
    pub fn extend(&mut self, p: [f64; 2]) -> bool {
        let i = self.nearest_region(p);
        let r = self.regions[i];
        let half = 0.5 * r.size_px - 0.5 * self.spacing_px;
        if (r.centre_px[0] - p[0]).abs() <= half && (r.centre_px[1] - p[1]).abs() <= half {
            return false;
        }
        let lat = self.lateral();
        let key = |c: [f64; 2]| c[0] * lat[0] + c[1] * lat[1];
        let k = key(p);
        let at = self.regions.partition_point(|r| key(r.centre_px) < k);
        self.regions.insert(
            at,
            Region {
                centre_px: p,
                size_px: r.size_px,
            },
        );
        let sw = Window::centred(p, r.size_px, self.width, self.height);
        self.swept = self.swept.union(&sw);
        true
    }
}

/// The learning frames, read again: [`RouteLearner::finish`] visits them more than once
/// (the direction and polarity, then the path), so the learner itself keeps no frame.
///
/// A `Vec` or a slice of frames (`&mut &frames[..n]`) is one; a stream read once is replayed
/// from a spool ([`crate::pipeline`] does that).
pub trait LearningFrames {
    /// Calls `f(index, frame)` for every `step`-th learning frame (`step` ≥ 1) in order, from
    /// the first (index 0).
    ///
    /// # Errors
    /// Whatever reading a frame again can fail with.
    fn visit(&mut self, step: usize, f: &mut dyn FnMut(usize, &GrayImage)) -> Result<()>;
}

impl LearningFrames for &[GrayImage] {
    fn visit(&mut self, step: usize, f: &mut dyn FnMut(usize, &GrayImage)) -> Result<()> {
        for (i, frame) in self.iter().enumerate().step_by(step.max(1)) {
            f(i, frame);
        }
        Ok(())
    }
}

impl LearningFrames for Vec<GrayImage> {
    fn visit(&mut self, step: usize, f: &mut dyn FnMut(usize, &GrayImage)) -> Result<()> {
        self.as_slice().visit(step, f)
    }
}

/// Learns the [`Route`] from the first frames of a run.
///
/// [`RouteLearner::push`] takes each learning frame as it streams and keeps only per-pixel
/// statistics (two bytes per pixel), never the frame; [`RouteLearner::finish`] then reads the
/// frames again through [`LearningFrames`].
#[derive(Debug, Clone)]
pub struct RouteLearner {
    config: RouteConfig,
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
    /// The [`RouteConfig::validate`] errors.
    pub fn new(config: RouteConfig) -> Result<Self> {
        config.validate()?;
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
    /// [`RouteConfig::outward`]), or the free end was found in fewer than 10 frames; what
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
                let p = EvidenceParams {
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
                    let e = EvidenceParams {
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
                        let p = DetectorParams {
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
        let mut detect_all = |params: &DetectorParams, swept: Window| -> Result<Vec<TipFit>> {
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
    fn provisional(&self, box_px: f64, polarity: Polarity, snr: f64, noise: f64) -> DetectorParams {
        // The box ladder steps by 1.5: the strip may be up to that much wider than the box,
        // and a band narrower than the strip puts its flanks on the strip (no background).
        let mut p = DetectorParams::for_strip(LADDER_STEP * box_px, 0.8, self.sigma);
        p.polarity = polarity;
        let b = (box_px.round() as u32).max(2);
        let e = EvidenceParams {
            box_px: b,
            threshold: 0.0,
            polarity,
        };
        p.evidence = EvidenceParams {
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
    ) -> DetectorParams {
        // The measured width is the cross-section's √12·std: the strip's own width widened by
        // the blur; its excess over the width of the mass (λ / contrast) bounds the blur.
        let edge_sigma = 0.6;
        let mut p = DetectorParams::for_strip(width_px, edge_sigma, self.sigma);
        p.polarity = polarity;
        p.contrast = contrast;
        // The measured width holds the blur already: its half and half a pixel is the core
        // (the refinement widens it by the lateral miss still possible).
        p.core_half_px = 0.5 * width_px + 0.5;
        let b = ((width_px.round() as u32).max(2) / 2 * 2).max(2);
        let e = EvidenceParams {
            box_px: b,
            threshold: 0.0,
            polarity,
        };
        let noise = e.noise_of(self.sigma);
        // The strip's evidence in a box of its width: C·w/b·(1 − 1/3).
        let signal = contrast * width_px.min(f64::from(b)) / f64::from(b) * (2.0 / 3.0);
        p.evidence = EvidenceParams {
            threshold: (5.0 * noise).max(0.25 * signal),
            ..e
        };
        p
    }
}

/// Most evidence cells computed at once by [`scan_in_tiles`] (≈ 2 MB of buffers).
const SCAN_TILE_CELLS: usize = 1 << 18;

/// The evidence over `window` in bands of rows (so its buffers stay at [`SCAN_TILE_CELLS`]
/// whatever the frame's size): its noise σ — 1.4826 × the median absolute deviation of its
/// cells, most of which are background, sampled to about 20000 — and the largest evidence of
/// each polarity on the pixels the strip swept ([`peak_evidence`]).
fn scan_in_tiles(
    map: &mut EvidenceMap,
    frame: &GrayImage,
    window: Window,
    params: &EvidenceParams,
    (min, max): (&[u8], &[u8]),
    threshold: u8,
) -> (f64, [f64; 2]) {
    let c = params.cell_px();
    let gw = (window.width() / c) as usize;
    let gh = (window.height() / c) as usize;
    if gw < 2 || gh < 2 {
        return (0.0, [0.0; 2]);
    }
    let step = (gw * gh / 20_000).max(1);
    let rows = (SCAN_TILE_CELLS / gw).max(16) as u32;
    let mut sample: Vec<f32> = Vec::with_capacity(gw * gh / step + gw + 1);
    let mut best = [0.0f64; 2];
    // A band's cells see 2 cells up and 3 down (the surround) and the next row down (the
    // pair test): margins of 3 and 5 cells leave its own rows exact.
    let mut gy0 = 0u32;
    while (gy0 as usize) < gh {
        let own = rows.min(gh as u32 - gy0);
        let top = gy0.saturating_sub(3);
        let bottom = (gy0 + own + 5).min(gh as u32);
        let tile = Window {
            x0: window.x0,
            y0: window.y0 + top * c,
            x1: window.x0 + gw as u32 * c,
            y1: window.y0 + bottom * c,
        };
        map.compute(frame, tile, params);
        let (tw, th) = map.grid();
        let v = map.values();
        let first = (gy0 - top) as usize;
        let last = (first + own as usize).min(th.saturating_sub(1));
        for ty in first..last {
            let gy = gy0 as usize + (ty - first);
            for gx in 0..tw.saturating_sub(1) {
                if (gy * gw + gx).is_multiple_of(step) {
                    sample.push(v[ty * tw + gx]);
                }
            }
        }
        let peak = peak_evidence(map, min, max, threshold, frame.width(), first..last);
        best = [best[0].max(peak[0]), best[1].max(peak[1])];
        gy0 += own;
    }
    if sample.is_empty() {
        return (0.0, best);
    }
    let mid = sample.len() / 2;
    let med = *sample.select_nth_unstable_by(mid, f32::total_cmp).1;
    for x in &mut sample {
        *x = (*x - med).abs();
    }
    let mad = *sample.select_nth_unstable_by(mid, f32::total_cmp).1;
    (1.4826 * f64::from(mad), best)
}

/// The largest evidence of each polarity on the pixels the strip swept (a cell and a neighbour
/// both above it, so one noisy cell does not count), over the map's grid rows `rows`.
fn peak_evidence(
    map: &EvidenceMap,
    min: &[u8],
    max: &[u8],
    threshold: u8,
    width: u32,
    rows: std::ops::Range<usize>,
) -> [f64; 2] {
    let (gw, gh) = map.grid();
    let v = map.values();
    let (x0, y0, cell) = map.origin();
    let mut best = [0.0f64; 2];
    for gy in rows.start..rows.end.min(gh.saturating_sub(2)) {
        for gx in 0..gw.saturating_sub(2) {
            let (px, py) = (
                (x0 + (gx as u32 + 1) * cell) as usize,
                (y0 + (gy as u32 + 1) * cell) as usize,
            );
            let i = py * width as usize + px;
            if i >= min.len() || max[i] - min[i] <= threshold {
                continue;
            }
            let a = v[gy * gw + gx];
            let right = v[gy * gw + gx + 1];
            let down = v[(gy + 1) * gw + gx];
            let pair_dark = a.min(right.max(down));
            let pair_bright = (-a).min((-right).max(-down));
            best[0] = best[0].max(f64::from(pair_dark));
            best[1] = best[1].max(f64::from(pair_bright));
        }
    }
    best
}

/// The rest axis (outward, from clamp to free end) from the fits, measured rather than
/// assumed square to the image.
///
/// A bent strip's tip axis turns by θ from the rest axis while its path turns by −2θ/3
/// (constant curvature), so the tip axis is perpendicular to the path exactly where the strip
/// is straight. In the frame of the path's principal axis `e` (≈ lateral) the path is fitted
/// as a parabola; the angle between tip axis and path normal, linear in the position along
/// `e`, gives the straight position by its root, and the tip axis there is the rest axis. This
/// holds for one-sided sweeps too. When the path is too short or too straight to place the
/// root (a microscope view sees 10⁻³ rad of turning), the fits' mean axis is the rest axis.
fn rest_outward(fits: &[TipFit], probe: [f64; 2], width_px: f64) -> [f64; 2] {
    let (mut ax, mut ay) = (0.0, 0.0);
    for f in fits {
        ax += f.axis[0];
        ay += f.axis[1];
    }
    let n = ax.hypot(ay);
    let mean_axis = if n > 0.0 { [ax / n, ay / n] } else { probe };
    let pts: Vec<[f64; 2]> = fits.iter().map(|f| [f.x_px, f.y_px]).collect();
    let e = principal_axis(&pts);
    // v: the path's normal, pointing out along the strip.
    let mut v = [-e[1], e[0]];
    if v[0] * mean_axis[0] + v[1] * mean_axis[1] < 0.0 {
        v = [-v[0], -v[1]];
    }
    let e = [v[1], -v[0]];
    let u: Vec<f64> = pts.iter().map(|p| p[0] * e[0] + p[1] * e[1]).collect();
    let (lo, hi) = u
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
            (l.min(x), h.max(x))
        });
    if hi - lo < (2.0 * width_px).max(5.0) {
        return mean_axis;
    }
    let mid = 0.5 * (lo + hi);
    let half = 0.5 * (hi - lo);
    // Positions scaled to [−1, 1] keep the normal equations well conditioned.
    let z: Vec<f64> = u.iter().map(|x| (x - mid) / half).collect();
    let wv: Vec<f64> = pts.iter().map(|p| p[0] * v[0] + p[1] * v[1]).collect();
    let Some([_, c1, c2]) = crate::lsq::polynomial::<3>(&z, &wv) else {
        return mean_axis;
    };
    // Angles from the (e, v) frame: the tip axis's turn from v, the path tangent's from e.
    let alpha: Vec<f64> = fits
        .iter()
        .map(|f| {
            (-(f.axis[0] * e[0] + f.axis[1] * e[1])).atan2(f.axis[0] * v[0] + f.axis[1] * v[1])
        })
        .collect();
    let g: Vec<f64> = z
        .iter()
        .zip(&alpha)
        .map(|(&zi, &ai)| ai - ((c1 + 2.0 * c2 * zi) / half).atan())
        .collect();
    let (Some([g0, g1]), Some([a0, a1])) = (
        crate::lsq::polynomial::<2>(&z, &g),
        crate::lsq::polynomial::<2>(&z, &alpha),
    ) else {
        return mean_axis;
    };
    // The root must be resolved: g's change over the path well above its scatter.
    let resid = (g
        .iter()
        .zip(&z)
        .map(|(gi, zi)| (gi - g0 - g1 * zi).powi(2))
        .sum::<f64>()
        / g.len() as f64)
        .sqrt();
    let z0 = if g1.abs() > 3.0 * resid / (g.len() as f64).sqrt() && g1.abs() > 1e-9 {
        (-g0 / g1).clamp(-3.0, 3.0)
    } else {
        0.0
    };
    let phi = a0 + a1 * z0;
    let (sin, cos) = phi.sin_cos();
    [-sin * e[0] + cos * v[0], -sin * e[1] + cos * v[1]]
}

/// The side of a search region (px) for the measured strip: twice the refinement's box across
/// the end (band and flanks) or four evidence boxes, plus twice the largest step between
/// consecutive detections while learning (at least 12 px): the tracker adds the neighbouring
/// region the strip moves into, so a region need only hold the end and one step of motion.
fn region_for(params: &DetectorParams, fits: &[TipFit]) -> f64 {
    let across = 2.0 * (params.half_band_px + params.flank_px);
    let step = step_of(fits);
    (2.0 * across).max(4.0 * f64::from(params.evidence.box_px)) + (2.0 * step).max(12.0)
}

/// The free end's step between consecutive detections (px), 90th percentile: one frame's
/// motion (a step across missed frames is not, hence not the largest).
fn step_of(fits: &[TipFit]) -> f64 {
    // A high quantile, not the largest: a step across missed frames is not one frame's motion.
    let mut steps: Vec<f64> = fits
        .windows(2)
        .map(|p| (p[1].x_px - p[0].x_px).hypot(p[1].y_px - p[0].y_px))
        .collect();
    if steps.is_empty() {
        0.0
    } else {
        let k = (steps.len() * 9 / 10).min(steps.len() - 1);
        *steps.select_nth_unstable_by(k, f64::total_cmp).1
    }
}

/// Moments and bounding box of the swept mask (pixels whose max − min exceeds a threshold),
/// computed without storing the pixels.
struct MaskMoments {
    moments: Moments,
    bbox: [usize; 4],
}

impl MaskMoments {
    fn of(min: &[u8], max: &[u8], threshold: u8, width: usize) -> Self {
        let mut m = Self {
            moments: Moments::default(),
            bbox: [usize::MAX, usize::MAX, 0, 0],
        };
        for (i, (&lo, &hi)) in min.iter().zip(max).enumerate() {
            if hi - lo > threshold {
                let (x, y) = (i % width, i / width);
                m.moments.add(x as f64, y as f64);
                m.bbox = [
                    m.bbox[0].min(x),
                    m.bbox[1].min(y),
                    m.bbox[2].max(x),
                    m.bbox[3].max(y),
                ];
            }
        }
        m
    }

    fn bounding(&self, width: u32, height: u32) -> Window {
        Window {
            x0: self.bbox[0].min(width as usize) as u32,
            y0: self.bbox[1].min(height as usize) as u32,
            x1: (self.bbox[2] + 1).min(width as usize) as u32,
            y1: (self.bbox[3] + 1).min(height as usize) as u32,
        }
    }

    fn principal_axis(&self) -> [f64; 2] {
        self.moments.major_axis()
    }
}

/// The major principal axis of a point set.
fn principal_axis(pts: &[[f64; 2]]) -> [f64; 2] {
    let mut m = Moments::default();
    for p in pts {
        m.add(p[0], p[1]);
    }
    m.major_axis()
}

/// Noise σ (grey levels) of a frame: 1.4826 × the median |I(x+1) − I(x)| / √2 (robust to the
/// strip and to smooth texture).
fn noise_sigma(f: &GrayImage) -> f64 {
    let raw = f.as_raw();
    let w = f.width() as usize;
    let mut hist = [0u64; 256];
    for row in raw.chunks_exact(w) {
        for pair in row.windows(2) {
            hist[usize::from(pair[0].abs_diff(pair[1]))] += 1;
        }
    }
    let median = percentile(&hist, 0.5);
    // Integer differences: a median of 0 means σ below ~0.5; keep a floor of 0.5.
    (1.4826 * median / std::f64::consts::SQRT_2).max(0.5)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The value below which fraction `q` of the histogram's mass lies.
fn percentile(hist: &[u64; 256], q: f64) -> f64 {
    let total: u64 = hist.iter().sum();
    let target = (q * total as f64).ceil() as u64;
    let mut acc = 0;
    for (v, &c) in hist.iter().enumerate() {
        acc += c;
        if acc >= target.max(1) {
            return v as f64;
        }
    }
    255.0
}

fn grow_window(w: Window, by: f64, width: u32, height: u32) -> Window {
    let b = by.ceil() as u32;
    Window {
        x0: w.x0.saturating_sub(b),
        y0: w.y0.saturating_sub(b),
        x1: (w.x1 + b).min(width),
        y1: (w.y1 + b).min(height),
    }
}

/// The free end's path: detections sorted along `lateral`, averaged in 2 px bins.
fn path_of(fits: &[TipFit], lateral: [f64; 2]) -> Vec<[f64; 2]> {
    let key = |f: &TipFit| f.x_px * lateral[0] + f.y_px * lateral[1];
    let mut sorted: Vec<&TipFit> = fits.iter().collect();
    sorted.sort_by(|a, b| key(a).total_cmp(&key(b)));
    let mut path = Vec::new();
    let mut i = 0;
    while i < sorted.len() {
        let k0 = key(sorted[i]);
        let mut j = i;
        let (mut sx, mut sy) = (0.0, 0.0);
        while j < sorted.len() && key(sorted[j]) < k0 + 2.0 {
            sx += sorted[j].x_px;
            sy += sorted[j].y_px;
            j += 1;
        }
        let n = (j - i) as f64;
        path.push([sx / n, sy / n]);
        i = j;
    }
    path
}

/// Region centres every `spacing` px of arc length along the path, from half a spacing before
/// its first point to half a spacing after its last.
fn cover(path: &[[f64; 2]], spacing: f64, size: f64) -> Vec<Region> {
    let mut cum = vec![0.0];
    for pair in path.windows(2) {
        let d = ((pair[1][0] - pair[0][0]).powi(2) + (pair[1][1] - pair[0][1]).powi(2)).sqrt();
        cum.push(cum[cum.len() - 1] + d);
    }
    let total = cum[cum.len() - 1];
    let point_at = |s: f64| -> [f64; 2] {
        if path.len() == 1 {
            return path[0];
        }
        // Piecewise linear, extrapolated along the end segments.
        let k = cum.partition_point(|&c| c < s).clamp(1, path.len() - 1);
        let (a, b) = (path[k - 1], path[k]);
        let seg = (cum[k] - cum[k - 1]).max(1e-9);
        let f = (s - cum[k - 1]) / seg;
        [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
    };
    let count = ((total + spacing) / spacing).ceil().max(1.0) as usize;
    let start = 0.5 * total - 0.5 * spacing * (count as f64 - 1.0);
    (0..count)
        .map(|i| Region {
            centre_px: point_at(start + spacing * i as f64),
            size_px: size,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_is_checked() {
        let bad = RouteConfig {
            region_px: Some(4.0),
            ..RouteConfig::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "region_px",
                ..
            }))
        ));
        let bad = RouteConfig {
            overlap: 1.0,
            ..RouteConfig::default()
        };
        assert!(RouteLearner::new(bad).is_err());
        let bad = RouteConfig {
            outward: Some([0.0, 0.0]),
            ..RouteConfig::default()
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn too_few_or_static_frames_are_typed_errors() {
        let frame = GrayImage::from_pixel(64, 64, image::Luma([100]));
        let mut learner = RouteLearner::new(RouteConfig::default()).expect("config");
        for _ in 0..5 {
            learner.push(&frame).expect("push");
        }
        assert!(matches!(
            learner.clone().finish(&mut vec![frame.clone(); 5]),
            Err(Error::RouteLearning { .. })
        ));
        for _ in 0..10 {
            learner.push(&frame).expect("push");
        }
        let err = learner
            .finish(&mut vec![frame.clone(); 15])
            .expect_err("static");
        assert!(err.to_string().contains("did not move"), "{err}");
        let mut learner = RouteLearner::new(RouteConfig::default()).expect("config");
        assert!(matches!(
            learner.push(&GrayImage::new(8, 8)),
            Err(Error::ImageTooSmall { .. })
        ));
        learner.push(&frame).expect("push");
        assert!(matches!(
            learner.push(&GrayImage::new(65, 64)),
            Err(Error::FrameSize { .. })
        ));
    }

    #[test]
    fn regions_cover_the_path_with_overlap() {
        let path: Vec<[f64; 2]> = (0..=50).map(|i| [200.0 + 2.0 * i as f64, 300.0]).collect();
        let regions = cover(&path, 24.0, 48.0);
        // 100 px of path: 6 regions 24 px apart centred on it, the ends covered.
        assert_eq!(regions.len(), 6);
        assert!(regions[0].centre_px[0] <= 200.0 && regions[5].centre_px[0] >= 300.0);
        for pair in regions.windows(2) {
            approx::assert_abs_diff_eq!(
                pair[1].centre_px[0] - pair[0].centre_px[0],
                24.0,
                epsilon = 1e-9
            );
        }
    }
}
