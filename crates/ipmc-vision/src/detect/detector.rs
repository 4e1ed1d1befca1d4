//! The whole detector in a window: evidence, candidates, refinement, coarse to fine.

use image::GrayImage;

use super::refine::{Capture, refine_tip, refine_tip_from};
use super::{DetectorOptions, Miss, TipFit};
use crate::evidence::{EvidenceMap, EvidenceOptions};
use crate::pixels::Window;

/// The whole detector in a window: the evidence ([`crate::evidence`]), its candidates — the
/// most outward strip evidence of each separate structure, tried most outward first — and the
/// sub-pixel end ([`refine_tip`]). The first candidate that passes the checks is the end, so a
/// bubble or a frame edge beyond the tip costs a try, not the frame.
///
/// Holds the evidence buffers: reuse one per tracker (no allocation per frame at a steady
/// window size).
///
/// A strip [`COARSE_MIN_WIDTH_PX`] wide or more (a microscope view's is hundreds of pixels) is
/// found coarse to fine: the frame is averaged over f×f blocks (f a power of two that leaves
/// the strip [`COARSE_MIN_WIDTH_PX`]/2 to [`COARSE_MIN_WIDTH_PX`] px wide), the whole detector
/// runs there with every size divided by f, and its end and axis start the refinement in the
/// full frame. The evidence cells of a 400 px strip are 200 px across; its coarse end, refined
/// at 1/f of the scale, lies within a pixel or two of the end instead.
#[derive(Debug, Clone, Default)]
pub struct Detector {
    map: EvidenceMap,
    coarse: GrayImage,
}

/// Strip width (px, [`DetectorOptions::width_px`]) from which [`Detector::detect`]
/// works coarse to fine.
pub const COARSE_MIN_WIDTH_PX: f64 = 48.0;

/// The block size f of the coarse level for a strip `width_px` wide: the largest power of two
/// with `width_px / f ≥ COARSE_MIN_WIDTH_PX / 2`; 1 below [`COARSE_MIN_WIDTH_PX`].
pub fn coarse_factor(width_px: f64) -> u32 {
    let mut f = 1u32;
    while f < 64 && width_px / f64::from(2 * f) >= 0.5 * COARSE_MIN_WIDTH_PX {
        f *= 2;
    }
    f
}

/// `img` averaged over `f`×`f` blocks into `out` (`⌊w/f⌋ × ⌊h/f⌋`, resized only when that
/// changes): coarse pixel (i, j) is the mean of full pixels `[i·f, i·f+f) × [j·f, j·f+f)`,
/// centred at full `(i·f + (f−1)/2, j·f + (f−1)/2)`.
pub(super) fn block_mean_into(img: &GrayImage, f: u32, out: &mut GrayImage) {
    let (w, h) = ((img.width() / f) as usize, (img.height() / f) as usize);
    if out.dimensions() != (w as u32, h as u32) {
        *out = GrayImage::new(w as u32, h as u32);
    }
    let f = f as usize;
    let stride = img.width() as usize;
    let raw = img.as_raw();
    let area = (f * f) as u32;
    let dst = &mut **out;
    for j in 0..h {
        let row = &mut dst[j * w..(j + 1) * w];
        for (i, o) in row.iter_mut().enumerate() {
            let mut sum = 0u32;
            for y in j * f..(j + 1) * f {
                let line = &raw[y * stride + i * f..y * stride + (i + 1) * f];
                sum += line.iter().map(|&v| u32::from(v)).sum::<u32>();
            }
            *o = ((sum + area / 2) / area) as u8;
        }
    }
}
/// Most coarse candidates [`Detector::detect`] tries.
const MAX_CANDIDATES: usize = 6;

impl Detector {
    /// A detector with empty buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// The evidence map of the last [`Detector::detect`] (for overlays and diagnostics).
    pub fn evidence(&self) -> &EvidenceMap {
        &self.map
    }

    /// The free end in `window`. `outward` is the learnt direction from clamp to free end;
    /// `axis` the strip's direction in the previous frame, if any; `hint` the end predicted
    /// from the previous frame — it starts the refinement when the most outward candidate lies
    /// near it (fewer iterations), but candidates still come from the evidence, so a wrong hint
    /// cannot invent an end.
    ///
    /// # Errors
    /// The first candidate's [`Miss`], or [`Miss::NoEdges`] when no evidence passes.
    pub fn detect(
        &mut self,
        img: &GrayImage,
        params: &DetectorOptions,
        window: Window,
        outward: [f64; 2],
        axis: Option<[f64; 2]>,
        hint: Option<[f64; 2]>,
    ) -> Result<TipFit, Miss> {
        let f = coarse_factor(params.width_px);
        if f > 1 && img.width() / f >= 16 && img.height() / f >= 16 {
            return self.detect_coarse_to_fine(img, params, f, window, outward, axis, hint);
        }
        self.detect_at(img, params, window, outward, axis, hint)
    }

    /// [`Detector::detect`] at the coarse level of block size `f`, then the refinement in the
    /// full frame from its end and axis.
    #[allow(clippy::too_many_arguments)]
    fn detect_coarse_to_fine(
        &mut self,
        img: &GrayImage,
        params: &DetectorOptions,
        f: u32,
        window: Window,
        outward: [f64; 2],
        axis: Option<[f64; 2]>,
        hint: Option<[f64; 2]>,
    ) -> Result<TipFit, Miss> {
        let mut coarse = std::mem::take(&mut self.coarse);
        block_mean_into(img, f, &mut coarse);
        let k = f64::from(f);
        let off = 0.5 * (k - 1.0);
        let to_coarse = |p: [f64; 2]| [(p[0] - off) / k, (p[1] - off) / k];
        let cw = Window {
            x0: window.x0 / f,
            y0: window.y0 / f,
            x1: window.x1.div_ceil(f).min(coarse.width()),
            y1: window.y1.div_ceil(f).min(coarse.height()),
        };
        let low = params.coarse(f);
        let found = self.detect_at(&coarse, &low, cw, outward, axis, hint.map(to_coarse));
        self.coarse = coarse;
        let fit = found?;
        let start = [fit.x_px * k + off, fit.y_px * k + off];
        // The coarse end is good to a coarse pixel or two: that much capture each way.
        let capture = Capture {
            along_px: 2.0 * k,
            across_px: 2.0 * k,
        };
        refine_tip_from(img, params, start, fit.axis, capture)
    }

    /// [`Detector::detect`] at the frame's own resolution.
    fn detect_at(
        &mut self,
        img: &GrayImage,
        params: &DetectorOptions,
        window: Window,
        outward: [f64; 2],
        axis: Option<[f64; 2]>,
        hint: Option<[f64; 2]>,
    ) -> Result<TipFit, Miss> {
        let evidence = EvidenceOptions {
            polarity: params.polarity,
            ..params.evidence
        };
        self.map.compute(img, window, &evidence);
        let cell = f64::from(evidence.cell_px());
        let mut candidates = [[0.0f64; 2]; MAX_CANDIDATES];
        // Ends this close are one end face (the band is the face's width plus its blur).
        let face_px = 2.0 * params.half_band_px + cell;
        let found = self.map.candidates(outward, face_px, &mut candidates);
        let hint_px = 4.0f64.max(2.0 * cell);
        let axis_radius_px = 12.0f64.max(3.0 * f64::from(evidence.box_px));
        let mut first_miss = Miss::NoEdges;
        for (k, &c) in candidates[..found].iter().enumerate() {
            if let (Some(p), Some(a)) = (hint, axis)
                && (p[0] - c[0]).hypot(p[1] - c[1]) <= hint_px
                && let Ok(fit) = refine_tip_from(img, params, p, a, Capture::NONE)
            {
                return Ok(fit);
            }
            // Initial directions: the previous frame's; else the principal axis of the strip's
            // evidence near the candidate, then the learnt outward direction.
            let guesses = match axis {
                Some(a) => [Some(a), None],
                None => [
                    self.map.axis_near(c, axis_radius_px, outward),
                    Some(outward),
                ],
            };
            for a in guesses.into_iter().flatten() {
                let r = refine_robust(img, params, c, a, cell);
                match r {
                    Ok(fit) => return Ok(fit),
                    Err(miss) if k == 0 && first_miss == Miss::NoEdges => first_miss = miss,
                    Err(_) => {}
                }
            }
        }
        Err(first_miss)
    }
}

/// [`refine_tip`] from a coarse candidate, with a short-fit fallback.
fn refine_robust(
    img: &GrayImage,
    params: &DetectorOptions,
    c: [f64; 2],
    a: [f64; 2],
    cell_px: f64,
) -> Result<TipFit, Miss> {
    // Start inside the end: the candidate is the middle of the last boxes holding the strip,
    // which may reach past its end by up to half a box; the first pass reaches two cells out.
    let back = if cell_px <= 4.0 {
        cell_px
    } else {
        0.5 * cell_px
    };
    let start = [c[0] - back * a[0], c[1] - back * a[1]];
    refine_tip(img, params, start, a).or_else(|miss| {
        // Something next to the strip (a bubble by its side) spoils the long fit: a third of
        // it (at least 12 px) still locates the end, a little less precisely.
        let short_px = (params.fit_length_px / 3.0).max(12.0);
        match miss {
            Miss::Clutter | Miss::NoConvergence | Miss::Mass if params.fit_length_px > short_px => {
                let short = DetectorOptions {
                    fit_length_px: short_px,
                    ..*params
                };
                refine_tip(img, &short, start, a).map_err(|_| miss)
            }
            _ => Err(miss),
        }
    })
}
