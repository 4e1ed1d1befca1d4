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

use crate::detect::{
    DetectorParams, Miss, Polarity, TipFit, Window, edge_axis, find_extreme_edges, refine_tip,
    refine_tip_from,
};
use crate::error::check_param;
use crate::{Error, Result};

/// Settings of route learning, checked by [`RouteConfig::validate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RouteConfig {
    /// Side of a search region (px), default 48: the end plus ~20 px of strip behind it and
    /// room for a few frames of motion at 60 fps.
    pub region_px: f64,
    /// Fraction of a region's side shared with its neighbour, in [0, 0.9]; default 0.5.
    pub overlap: f64,
    /// Unit direction from the clamp to the free end in the image, if known (e.g. `[0, 1]` for
    /// a strip hanging down); `None` learns it from the motion.
    pub outward: Option<[f64; 2]>,
}

impl Default for RouteConfig {
    fn default() -> Self {
        Self {
            region_px: 48.0,
            overlap: 0.5,
            outward: None,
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
        check_param("region_px", self.region_px, "a finite value >= 16", |v| {
            v >= 16.0
        })?;
        check_param("overlap", self.overlap, "a value in [0, 0.9]", |v| {
            (0.0..=0.9).contains(&v)
        })?;
        if let Some(o) = self.outward {
            let n = (o[0] * o[0] + o[1] * o[1]).sqrt();
            check_param("outward", n, "a finite, non-zero direction", |v| v > 0.0)?;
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
        let w = self.width as usize;
        // Moments of the swept mask.
        let mut pts: Vec<[f64; 2]> = Vec::with_capacity(area);
        for (i, (&lo, &hi)) in self.min.iter().zip(&self.max).enumerate() {
            if hi - lo > threshold {
                pts.push([(i % w) as f64, (i / w) as f64]);
            }
        }
        let mut swept = bounding(&pts, self.width, self.height);
        let contrast = f64::from(percentile_of(&self.min, &self.max, 0.999));

        let mut params = DetectorParams {
            noise_sigma: sigma,
            contrast,
            // 6 σ of each gradient component (σ√2 each), summed in L1; or 30 % of the edge.
            edge_threshold: (6.0 * std::f64::consts::SQRT_2 * sigma)
                .max(0.3 * contrast)
                .round() as i32,
            half_band_px: 6.0,
            ..DetectorParams::default()
        };
        let grow = params.fit_length_px + params.half_band_px + params.flank_px + 4.0;
        swept = grow_window(swept, grow, self.width, self.height);

        // Direction and polarity: the pair with which the detector finds a strip end pointing
        // that way in the most probe frames. Candidates are the swept area's principal axes
        // and the image axes, both signs; other moving things (a bubble's trail) do not
        // produce strip ends, so they cannot win.
        let step = (n_frames / PROBE_FRAMES).max(1);
        let candidates: Vec<[f64; 2]> = match self.config.outward {
            Some(o) => {
                let n = (o[0] * o[0] + o[1] * o[1]).sqrt();
                vec![[o[0] / n, o[1] / n]]
            }
            None => {
                let e1 = principal_axis(&pts);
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
        let mut found = vec![[0usize; 2]; candidates.len()];
        let mut probed = 0usize;
        frames.visit(step, &mut |_, f| {
            probed += 1;
            for (&d, count) in candidates.iter().zip(&mut found) {
                for (pol, c) in pols.iter().zip(count.iter_mut()) {
                    let p = DetectorParams {
                        polarity: *pol,
                        ..params
                    };
                    // The end must point the candidate way (within 45°).
                    if detect_in(f, &p, swept, d, None).is_ok_and(|fit| {
                        fit.axis[0] * d[0] + fit.axis[1] * d[1] > std::f64::consts::FRAC_1_SQRT_2
                    }) {
                        *c += 1;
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
        if best.0 < 3 {
            return Err(Error::RouteLearning {
                reason: format!(
                    "no strip end found in {probed} probe frames (looked in every direction, \
                     dark and bright strips)"
                ),
            });
        }
        let outward = match self.config.outward {
            Some(_) => best.1,
            None => snap_to_image_axis(best.1),
        };
        params.polarity = best.2;

        // The free end in every learning frame; too few finds is an error.
        let mut detect_all = |params: &DetectorParams| -> Result<Vec<TipFit>> {
            let mut fits = Vec::with_capacity(n_frames);
            frames.visit(1, &mut |_, f| {
                fits.extend(detect_in(f, params, swept, outward, None).ok());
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
        let fits = detect_all(&params)?;
        // Learn the strip: width, then the band from it, and the mass per length.
        let width_px = median(fits.iter().map(|f| f.width_px).collect());
        // The band holds the cross-section and its blur tails (the measured width includes the
        // blur once; 1.5 px more covers its tails and the anti-aliased rim).
        params.half_band_px = (0.5 * width_px + 1.5).max(2.5);
        params.fit_length_px = (8.0 * width_px).max(36.0);
        params.beyond_px = (params.half_band_px + 2.0).max(6.0);
        params.contrast = median(fits.iter().map(|f| f.mass_per_px / width_px).collect());
        params.edge_threshold = (6.0 * std::f64::consts::SQRT_2 * sigma)
            .max(0.3 * params.contrast)
            .round() as i32;
        let fits = detect_all(&params)?;
        params.mass_ratio = Some(median(fits.iter().map(TipFit::mass_ratio).collect()));
        params.flank_rms_limit =
            Some(1.5 * median(fits.iter().map(|f| f.flank_rms).collect()) + 1.0);

        let lateral = [outward[1], -outward[0]];
        let path = path_of(&fits, lateral);
        let spacing_px = self.config.region_px * (1.0 - self.config.overlap);
        let regions = cover(&path, spacing_px, self.config.region_px);
        for r in &regions {
            swept = swept.union(&r.window(self.width, self.height));
        }
        let route = Route {
            width: self.width,
            height: self.height,
            outward,
            swept,
            path,
            regions,
            spacing_px,
            params,
            learnt_frames: n_frames,
        };
        Ok(route)
    }
}

/// Coarse edges → axis → sub-pixel end in `window`, with `axis` from the previous frame if
/// any. The candidates (the most outward feature edge of each separate structure, up to
/// [`MAX_CANDIDATES`]) are tried most outward first; the first that passes the detector's
/// checks is the end. So a bubble or a frame edge beyond the tip costs a try, not the frame.
///
/// `hint`, the end predicted from the previous frame with its direction, starts the refinement
/// when the most outward candidate lies within [`HINT_PX`] of it (fewer iterations); the
/// candidates are still found by the edge search, so a wrong hint cannot invent an end.
pub(crate) fn detect_in(
    img: &GrayImage,
    params: &DetectorParams,
    window: Window,
    outward: [f64; 2],
    axis: Option<[f64; 2]>,
) -> std::result::Result<TipFit, Miss> {
    detect_with_hint(img, params, window, outward, axis, None)
}

/// Distance (px) within which a predicted end may start the refinement of a coarse candidate.
const HINT_PX: f64 = 4.0;

/// [`detect_in`] with a predicted end position.
pub(crate) fn detect_with_hint(
    img: &GrayImage,
    params: &DetectorParams,
    window: Window,
    outward: [f64; 2],
    axis: Option<[f64; 2]>,
    hint: Option<[f64; 2]>,
) -> std::result::Result<TipFit, Miss> {
    let mut candidates = [(0u32, 0u32); MAX_CANDIDATES];
    let found = find_extreme_edges(
        img,
        window,
        params.edge_threshold,
        outward,
        // Edges this close belong to one structure: the strip's cross-section and its flanks.
        2.0 * (params.half_band_px + params.flank_px),
        &mut candidates,
    );
    let mut first_miss = Miss::NoEdges;
    for (k, &(cx, cy)) in candidates[..found].iter().enumerate() {
        if let (Some(p), Some(a)) = (hint, axis)
            && (p[0] - f64::from(cx)).hypot(p[1] - f64::from(cy)) <= HINT_PX
            && let Ok(fit) = refine_tip_from(img, params, p, a, false)
        {
            return Ok(fit);
        }
        // Initial directions: the previous frame's; else the principal axis of the edges
        // within AXIS_RADIUS_PX (short, so a neighbouring object does not tilt it), then the
        // learnt outward direction.
        let guesses = match axis {
            Some(a) => [Some(a), None],
            None => [
                edge_axis(
                    img,
                    (cx, cy),
                    AXIS_RADIUS_PX,
                    params.edge_threshold,
                    outward,
                ),
                Some(outward),
            ],
        };
        for a in guesses.into_iter().flatten() {
            match refine_robust(img, params, (cx, cy), a) {
                Ok(fit) => return Ok(fit),
                Err(miss) if k == 0 && first_miss == Miss::NoEdges => first_miss = miss,
                Err(_) => {}
            }
        }
    }
    Err(first_miss)
}

/// [`refine_tip`] from a coarse edge pixel, with a short-fit fallback.
fn refine_robust(
    img: &GrayImage,
    params: &DetectorParams,
    (cx, cy): (u32, u32),
    a: [f64; 2],
) -> std::result::Result<TipFit, Miss> {
    // Start a pixel inside the end: the coarse edge pixel sits on the end face's blur.
    let start = [f64::from(cx) - a[0], f64::from(cy) - a[1]];
    refine_tip(img, params, start, a).or_else(|miss| match miss {
        // Something next to the strip (a bubble by its side) spoils the long fit: the last
        // SHORT_FIT_PX alone still locate the end, a little less precisely.
        Miss::Clutter | Miss::NoConvergence | Miss::Mass if params.fit_length_px > SHORT_FIT_PX => {
            let short = DetectorParams {
                fit_length_px: SHORT_FIT_PX,
                ..*params
            };
            refine_tip(img, &short, start, a).map_err(|_| miss)
        }
        _ => Err(miss),
    })
}

/// Radius (px) of the edges whose principal axis gives the first direction guess.
const AXIS_RADIUS_PX: f64 = 12.0;

/// Centreline fit length (px) of the fallback when clutter spoils the full-length fit.
const SHORT_FIT_PX: f64 = 12.0;

/// Most coarse candidates [`detect_in`] tries.
const MAX_CANDIDATES: usize = 6;

/// Within this angle (rad, 10°) of an image axis, a learnt outward direction is taken to be
/// that axis: cameras are usually squared to the rig, and the swept area's principal axis is
/// only as exact as the sweep is symmetric (a 1.7° tilt would leak 0.07 mm of the tip's axial
/// shortening into a 10 mm displacement). [`RouteConfig::outward`] gives any other direction.
const SNAP_RAD: f64 = 10.0 * std::f64::consts::PI / 180.0;

fn snap_to_image_axis(d: [f64; 2]) -> [f64; 2] {
    for axis in [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]] {
        if d[0] * axis[0] + d[1] * axis[1] >= SNAP_RAD.cos() {
            return axis;
        }
    }
    d
}

/// The major principal axis of a point set.
fn principal_axis(pts: &[[f64; 2]]) -> [f64; 2] {
    let n = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p[0]).sum::<f64>() / n,
        pts.iter().map(|p| p[1]).sum::<f64>() / n,
    );
    let (mut cxx, mut cxy, mut cyy) = (0.0, 0.0, 0.0);
    for p in pts {
        let (dx, dy) = (p[0] - mx, p[1] - my);
        cxx += dx * dx;
        cxy += dx * dy;
        cyy += dy * dy;
    }
    let angle = 0.5 * (2.0 * cxy).atan2(cxx - cyy);
    [angle.cos(), angle.sin()]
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

fn percentile_of(min: &[u8], max: &[u8], q: f64) -> u8 {
    let mut hist = [0u64; 256];
    for (&lo, &hi) in min.iter().zip(max) {
        hist[usize::from(hi - lo)] += 1;
    }
    percentile(&hist, q) as u8
}

fn bounding(pts: &[[f64; 2]], width: u32, height: u32) -> Window {
    let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, 0.0f64, 0.0f64);
    for p in pts {
        x0 = x0.min(p[0]);
        y0 = y0.min(p[1]);
        x1 = x1.max(p[0]);
        y1 = y1.max(p[1]);
    }
    Window {
        x0: x0.max(0.0) as u32,
        y0: y0.max(0.0) as u32,
        x1: ((x1 + 1.0) as u32).min(width),
        y1: ((y1 + 1.0) as u32).min(height),
    }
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
            region_px: 4.0,
            ..RouteConfig::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(Error::InvalidParameter {
                name: "region_px",
                ..
            })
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
