//! The detector: strip evidence in a search window, then the sub-pixel free end of the strip.
//!
//! [`Detector::detect`] runs two steps:
//!
//! 1. The coarse end: the centre-surround evidence of [`crate::evidence`], integrated over
//!    the strip's cross-section (a strip the eye sees is found at 4 noise σ of contrast, where
//!    a per-pixel gradient threshold sees nothing), and its ends along the outward direction
//!    (from clamp to free end) — local extremes, so a bubble beside the tip does not hide it;
//!    each end is the middle of its end face. (The per-pixel gradient search of the first
//!    version, [`find_extreme_edge`], stays as a free function.)
//! 2. [`refine_tip`]: the centre of the free-edge region, sub-pixel. In a small box aligned with
//!    the strip (s along it, t across), a plane fitted to the background *flanks* on both sides
//!    is subtracted, leaving the strip's darkness `w` (its contrast × coverage). Then
//!    - the centreline is the `w`-weighted regression of t on s over the last
//!      [`DetectorParams::fit_length_px`] before the end — the edge centre, so the strip's
//!      thickness cancels (the paper's thickness correction);
//!    - the end is where the mass runs out: with λ the mass per pixel of length just before
//!      the end and `M` the mass beyond a line s₀ inside the strip, the end is s₀ + M/λ.
//!      Mass is conserved by anti-aliasing and optical blur, so this is unbiased for any blur.
//!
//!    Both are iterated in the updated frame until the tip moves < 0.02 px. A strip 48 px wide
//!    or more is found coarse to fine ([`Detector`]: the frame averaged over blocks first), read
//!    densely near its end and on a stride of lines behind it, and its centre and axis taken
//!    from its edges (its face's texture would pull a darkness centroid). Every size (band,
//!    flanks, fit length, the end's gap) comes from the measured strip
//!    ([`DetectorParams::for_strip`]); a strip 6 px wide or more is then centred between its
//!    edges (a highlight inside it moves its darkness centroid, not its edges); a strip
//!    hundreds of pixels wide is read on every
//!    `stride`-th line across it, and only the end's part of the box must be in the frame (a
//!    strip entering from a frame edge). [`TipFit::snr`] is the quality figure. The result is
//!    checked ([`Miss`] says why it was rejected): clutter in the flanks (a bubble), a mass per
//!    length unlike the learnt strip (occlusion), mass beyond the end (another object), or no
//!    convergence.
//!
//! # Pixel convention
//! The centre of pixel column c is x = c, of row r is y = r (0-based, y down).
//!
//! ```
//! use image::GrayImage;
//! use ipmc_vision::detect::{find_extreme_edge, refine_tip, DetectorParams, Window};
//!
//! // A dark vertical bar 3 px wide (x in 18.5..21.5) ending at y = 30.5 on a bright background.
//! let img = GrayImage::from_fn(40, 48, |x, y| {
//!     image::Luma([if (19..=21).contains(&x) && y <= 30 { 40 } else { 200 }])
//! });
//! let outward = [0.0, 1.0]; // the strip hangs down: its free end points to +y
//! let params = DetectorParams::default();
//! let (cx, cy) = find_extreme_edge(&img, Window::full(&img), 40, outward)
//!     .expect("an edge");
//! let fit = refine_tip(&img, &params, [cx as f64, cy as f64], outward).expect("a tip");
//! assert!((fit.x_px - 20.0).abs() < 0.01 && (fit.y_px - 30.5).abs() < 0.01);
//! ```

use image::GrayImage;

use crate::evidence::{EvidenceMap, EvidenceParams};
use crate::moments::Moments;
pub use crate::pixels::{Polarity, Window};

/// Settings of the detector. Most are learnt from the footage by the route learner
/// ([`crate::route`]); the defaults suit a ~3 px thick strip and are only a starting point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorParams {
    /// Strip darker or brighter than the background.
    pub polarity: Polarity,
    /// The coarse search: the centre-surround evidence filter ([`crate::evidence`]); its
    /// polarity is kept equal to [`DetectorParams::polarity`] by the detector.
    pub evidence: EvidenceParams,
    /// The strip's width across (px) the other sizes were derived from.
    pub width_px: f64,
    /// Half-width of the band around the centreline holding the strip (px): half the strip's
    /// measured width plus the edges' blur.
    pub half_band_px: f64,
    /// Half-width of the band's core (px), ≤ `half_band_px`: the centreline and the masses are
    /// summed over `|t| ≤ core` only — the cross-section with its blur, without the band's
    /// margin of pure noise. Truncating the same profile for the mass per length and the mass
    /// past the end leaves their ratio, the end, unbiased. 0 uses the whole band.
    pub core_half_px: f64,
    /// Width of the background flanks each side of the band (px) used for the background plane.
    pub flank_px: f64,
    /// Length of strip before the end over which the centreline parabola is fitted (px): long
    /// enough to average the noise of many cross-sections, short enough for the strip's arc to
    /// be a parabola; the part outside the frame is left out.
    pub fit_length_px: f64,
    /// How far beyond the end the box reaches (px): the end's blur plus room to see clutter.
    pub beyond_px: f64,
    /// Distance inside the end where the strip is at full mass (px): anti-aliasing (½ px) plus
    /// 3σ of the optical blur. The mass beyond it, over the mass per length just before it,
    /// places the end.
    pub end_gap_px: f64,
    /// Length of strip before [`DetectorParams::end_gap_px`] over which the mass per length is
    /// measured (px).
    pub mass_length_px: f64,
    /// Sampling stride across the strip (px, ≥ 1): a strip hundreds of pixels wide is read on
    /// every `stride`-th line across it (every pixel along it), so the work grows with its
    /// length, not its area.
    pub stride_px: u32,
    /// Learnt strip mass per pixel of length divided by the local background level (flicker
    /// cancels in the ratio); `None` before learning (no mass check).
    pub mass_ratio: Option<f64>,
    /// Allowed relative deviation of the mass ratio from the learnt one (0.3 = ±30 %): partial
    /// occlusion or a merged object changes it by more; flicker and noise change it by less.
    pub mass_tolerance: f64,
    /// Noise σ of the footage in grey levels (sets the clutter test and the quality figure).
    pub noise_sigma: f64,
    /// Learnt strip contrast (grey levels, positive).
    pub contrast: f64,
    /// Largest RMS (grey levels) of the background flanks about their fitted surface before a
    /// detection is rejected as [`Miss::Clutter`]. `None` uses 2σ + 6 % of the contrast; the
    /// route learner sets 1.5 × the median seen while learning + 1 grey level, so it adapts
    /// to the footage's own noise and texture (a bubble rim beside the end adds far more).
    pub flank_rms_limit: Option<f64>,
    /// Least [`TipFit::snr`] of an accepted end: below it the evidence is too weak to be
    /// trusted and the detection is a [`Miss::NoStrip`]. Default 3.
    pub min_snr: f64,
}

impl Default for DetectorParams {
    fn default() -> Self {
        Self {
            polarity: Polarity::Dark,
            evidence: EvidenceParams {
                box_px: 4,
                threshold: 20.0,
                polarity: Polarity::Dark,
            },
            width_px: 3.0,
            half_band_px: 4.0,
            core_half_px: 0.0,
            flank_px: 4.0,
            fit_length_px: 24.0,
            beyond_px: 6.0,
            end_gap_px: 2.5,
            mass_length_px: 8.0,
            stride_px: 1,
            mass_ratio: None,
            mass_tolerance: 0.3,
            noise_sigma: 4.0,
            contrast: 100.0,
            flank_rms_limit: None,
            min_snr: 3.0,
        }
    }
}

impl DetectorParams {
    /// The settings for a strip `width_px` wide whose edges spread over `edge_sigma_px` (the
    /// optical blur's σ with the pixel's own ½ px folded in), with footage noise
    /// `noise_sigma`: every size derived from the two.
    pub fn for_strip(width_px: f64, edge_sigma_px: f64, noise_sigma: f64) -> Self {
        let w = width_px.max(1.0);
        let blur = edge_sigma_px.clamp(0.3, 5.0);
        // Full mass 3σ of blur inside the end (plus the anti-aliased half pixel).
        let end_gap_px = (0.5 + 3.0 * blur).max(2.5);
        // The band: the cross-section and its blur tails (the measured width holds the blur
        // once; 2σ + ⅓ px more covers the tails and the anti-aliased rim) — or, for a wide
        // strip, a tenth of its width ([`LATERAL_CAPTURE_FRAC`]): a band that truncates the
        // cross-section moves the centreline only half way per pass, and the lateral miss of
        // a start (the motion left unpredicted) grows with the strip's size in pixels.
        let half_band_px = 0.5 * w + (0.3 + 2.0 * blur).max(1.5).max(lateral_capture_px(w));
        // Wide strips are read on every stride-th line: ~24 lines across the band.
        let stride_px = ((2.0 * half_band_px / 24.0).floor() as u32).max(1);
        let flank_px = (4.0f64).max(0.15 * w).max(2.0 * f64::from(stride_px));
        // Thin strips need many cross-sections (8 widths, ≥ 36 px); a wide one's
        // cross-sections each hold many pixels, so a length of about half its width suffices
        // — and a frame tilted by θ moves the strip's far end θ·L across, which the band's
        // lateral capture (a tenth of the width) must hold.
        let fit_length_px = (8.0 * w)
            .min(24.0 + (1.5 * w).min(48.0 + 0.5 * w))
            .max(36.0);
        Self {
            width_px: w,
            half_band_px,
            flank_px,
            fit_length_px,
            // Past the end: the band's half-width (a quarter of the width for a wide strip:
            // another object continuing the strip shows within that), at least the blur's reach.
            beyond_px: (half_band_px + 2.0)
                .min(0.25 * w + 10.0)
                .max(6.0)
                .max(2.0 * end_gap_px),
            end_gap_px,
            mass_length_px: (8.0f64).max(2.0 * end_gap_px).max(0.25 * w),
            stride_px,
            noise_sigma,
            ..Self::default()
        }
    }
}

/// Fraction of a strip's width by which a start may miss its centreline and still hold the
/// whole cross-section in the band (the band's margin for wide strips).
pub const LATERAL_CAPTURE_FRAC: f64 = 0.1;

/// The band's lateral margin for capture (px): [`LATERAL_CAPTURE_FRAC`] of the width.
pub fn lateral_capture_px(width_px: f64) -> f64 {
    LATERAL_CAPTURE_FRAC * width_px.max(0.0)
}

/// Why a detection was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Miss {
    /// No feature edge in the window.
    NoEdges,
    /// The fitting box around the candidate leaves the frame.
    OutOfFrame,
    /// No strip mass where the edges are (wrong polarity, or an edge of something else).
    NoStrip,
    /// The background flanks are not smooth: something (a bubble) is next to the end.
    Clutter,
    /// Mass per length unlike the learnt strip: the end is partly hidden or merged.
    Mass,
    /// Mass beyond the end: another object continues past it.
    Beyond,
    /// The iteration did not settle.
    NoConvergence,
    /// An end far from where the strip was predicted, not yet confirmed by the next frame:
    /// a faint strip's noise can pass every check once, the strip's end passes twice.
    Unconfirmed,
    /// An end off the learnt path of the free end (along the strip, inside or beyond it).
    OffPath,
}

impl std::fmt::Display for Miss {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Miss::NoEdges => "no edges",
            Miss::OutOfFrame => "fit box leaves the frame",
            Miss::NoStrip => "no strip mass",
            Miss::Clutter => "clutter next to the end",
            Miss::Mass => "mass per length unlike the strip",
            Miss::Beyond => "mass beyond the end",
            Miss::NoConvergence => "no convergence",
            Miss::Unconfirmed => "far from the prediction, awaiting confirmation",
            Miss::OffPath => "off the learnt path of the free end",
        })
    }
}

/// A located free end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipFit {
    /// Tip x (px): the centre of the free end, on the centreline.
    pub x_px: f64,
    /// Tip y (px).
    pub y_px: f64,
    /// Unit direction of the strip at its end, pointing out of the free end.
    pub axis: [f64; 2],
    /// Strip mass per pixel of length (grey levels × px).
    pub mass_per_px: f64,
    /// Local background level (grey levels).
    pub background: f64,
    /// RMS of the flank pixels about their plane (grey levels).
    pub flank_rms: f64,
    /// Width of the strip's cross-section: √12 × its weighted standard deviation (px); blur
    /// widens it slightly.
    pub width_px: f64,
    /// Iterations used.
    pub iterations: u32,
    /// The centreline's curvature at the end (px⁻¹): t = γ·s² in the frame of the end and
    /// [`TipFit::axis`].
    pub curvature_per_px: f64,
    /// The quality figure: the strip's mass per length over its noise, `λ / (σ·√(2·half
    /// band))` — the cross-section's contrast in noise σ. Weak evidence has a low value.
    pub snr: f64,
}

impl TipFit {
    /// Mass per length over background, the flicker-free signature of the strip.
    pub fn mass_ratio(&self) -> f64 {
        self.mass_per_px / self.background.abs().max(1.0)
    }
}

#[inline]
fn at(raw: &[u8], stride: usize, x: usize, y: usize) -> i32 {
    i32::from(raw[y * stride + x])
}

/// L1 gradient at an interior pixel.
#[inline]
fn grad_l1(raw: &[u8], stride: usize, x: usize, y: usize) -> i32 {
    (at(raw, stride, x + 1, y) - at(raw, stride, x - 1, y)).abs()
        + (at(raw, stride, x, y + 1) - at(raw, stride, x, y - 1)).abs()
}

/// The feature edge pixel farthest along `outward` in `window`, as (column, row).
///
/// Feature edges: interior pixels whose L1 gradient exceeds `threshold` (grey levels) and that
/// have at least two such pixels among their 8 neighbours. `outward` need not be normalised.
/// Does not allocate; cost ≈ one gradient per pixel of the window.
pub fn find_extreme_edge(
    img: &GrayImage,
    window: Window,
    threshold: i32,
    outward: [f64; 2],
) -> Option<(u32, u32)> {
    // One candidate with an unbounded merge radius: the most outward edge of all.
    let mut one = [(0, 0)];
    (find_extreme_edges(img, window, threshold, outward, f64::INFINITY, &mut one) == 1)
        .then_some(one[0])
}

/// The most outward feature edge pixel of each separate structure in `window`: up to
/// `out.len()` candidates (column, row), most outward first; returns how many were found.
///
/// Edge pixels within `merge_px` of a candidate belong to its structure (the candidate moves to
/// the most outward of them); a new structure replaces the least outward candidate when the
/// list is full. Same cost as [`find_extreme_edge`] and no allocation.
pub fn find_extreme_edges(
    img: &GrayImage,
    window: Window,
    threshold: i32,
    outward: [f64; 2],
    merge_px: f64,
    out: &mut [(u32, u32)],
) -> usize {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let k_max = out.len();
    if w < 3 || h < 3 || k_max == 0 {
        return 0;
    }
    let raw = img.as_raw().as_slice();
    let x0 = (window.x0 as usize).max(1);
    let y0 = (window.y0 as usize).max(1);
    let x1 = (window.x1 as usize).min(w - 1);
    let y1 = (window.y1 as usize).min(h - 1);
    let merge2 = merge_px * merge_px;
    let mut proj = [f64::NEG_INFINITY; 16];
    let k_max = k_max.min(proj.len());
    let mut count = 0usize;
    for y in y0..y1 {
        let row = &raw[y * w..(y + 1) * w];
        let up = &raw[(y - 1) * w..y * w];
        let down = &raw[(y + 1) * w..(y + 2) * w];
        let py = outward[1] * y as f64;
        for x in x0..x1 {
            let g = (i32::from(row[x + 1]) - i32::from(row[x - 1])).abs()
                + (i32::from(down[x]) - i32::from(up[x])).abs();
            if g <= threshold {
                continue;
            }
            let p = outward[0] * x as f64 + py;
            // Worst kept candidate: a pixel below it (list full) cannot matter.
            let worst = (0..count).min_by(|&a, &b| proj[a].total_cmp(&proj[b]));
            if count == k_max && worst.is_some_and(|i| p <= proj[i]) {
                // It may still extend a structure whose candidate is better: only if more
                // outward than that candidate, which then is > worst too — handled below.
                let near = (0..count).find(|&i| {
                    let (cx, cy) = (f64::from(out[i].0), f64::from(out[i].1));
                    (cx - x as f64).powi(2) + (cy - y as f64).powi(2) <= merge2
                });
                if near.is_none_or(|i| p <= proj[i]) {
                    continue;
                }
            }
            let near = (0..count).find(|&i| {
                let (cx, cy) = (f64::from(out[i].0), f64::from(out[i].1));
                (cx - x as f64).powi(2) + (cy - y as f64).powi(2) <= merge2
            });
            if let Some(i) = near {
                if p <= proj[i] || edge_neighbours(raw, w, h, x, y, threshold) < 2 {
                    continue;
                }
                out[i] = (x as u32, y as u32);
                proj[i] = p;
            } else {
                if edge_neighbours(raw, w, h, x, y, threshold) < 2 {
                    continue;
                }
                if count < k_max {
                    out[count] = (x as u32, y as u32);
                    proj[count] = p;
                    count += 1;
                } else if let Some(i) = worst {
                    out[i] = (x as u32, y as u32);
                    proj[i] = p;
                }
            }
        }
    }
    // Most outward first.
    for i in 1..count {
        let mut j = i;
        while j > 0 && proj[j] > proj[j - 1] {
            proj.swap(j, j - 1);
            out.swap(j, j - 1);
            j -= 1;
        }
    }
    count
}

/// Number of the 8 neighbours of (x, y) that are edge pixels (interior pixels only).
fn edge_neighbours(raw: &[u8], w: usize, h: usize, x: usize, y: usize, threshold: i32) -> u32 {
    let mut n = 0;
    for dy in [-1i64, 0, 1] {
        for dx in [-1i64, 0, 1] {
            if dx == 0 && dy == 0 {
                continue;
            }
            let (nx, ny) = (x as i64 + dx, y as i64 + dy);
            if nx < 1 || ny < 1 || nx as usize >= w - 1 || ny as usize >= h - 1 {
                continue;
            }
            if grad_l1(raw, w, nx as usize, ny as usize) > threshold {
                n += 1;
            }
        }
    }
    n
}

/// The strip's direction at the coarse tip `(cx, cy)`: the principal axis of the feature edges
/// within `radius_px`, signed to point along `outward`. `None` if fewer than 4 edges.
///
/// Used when there is no previous direction (first detection, re-acquisition): the two long
/// sides of the strip dominate the edge cloud, so its axis is the strip's whatever corner of
/// the end face the coarse tip is.
pub fn edge_axis(
    img: &GrayImage,
    tip: (u32, u32),
    radius_px: f64,
    threshold: i32,
    outward: [f64; 2],
) -> Option<[f64; 2]> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w < 3 || h < 3 {
        return None;
    }
    let raw = img.as_raw().as_slice();
    let r = radius_px.ceil().max(1.0) as i64;
    let (cx, cy) = (i64::from(tip.0), i64::from(tip.1));
    let mut m = Moments::default();
    for y in (cy - r).max(1)..=(cy + r).min(h as i64 - 2) {
        for x in (cx - r).max(1)..=(cx + r).min(w as i64 - 2) {
            let (dx, dy) = ((x - cx) as f64, (y - cy) as f64);
            if dx * dx + dy * dy > radius_px * radius_px {
                continue;
            }
            if grad_l1(raw, w, x as usize, y as usize) > threshold {
                m.add(dx, dy);
            }
        }
    }
    (m.count() >= 4.0).then(|| m.major_axis_along(outward))
}

/// Weight of the part of a pixel's footprint beyond the line s = s₀, with the footprint's
/// extent along the axis `2·half` (a linear ramp: exact for an axis-aligned strip, within a
/// few 1/100 px of exact for tilted ones).
#[inline]
fn ramp(s: f64, s0: f64, half: f64) -> f64 {
    ((s - s0) / (2.0 * half) + 0.5).clamp(0.0, 1.0)
}

/// The misalignment (rad) of a refinement's frame from the strip up to which the end face's
/// rows are left out of a wide strip's centreline fit.
const FACE_TILT_RAD: f64 = 0.05;

/// Maximum refinement iterations; in practice 2–4 are needed.
const MAX_ITERATIONS: u32 = 8;
/// The iteration stops when the tip moves less than this (px): well below the noise of one
/// estimate (~0.03 px), so a further step would only re-sample the noise.
const CONVERGED_PX: f64 = 0.02;
/// After [`MAX_ITERATIONS`], a last step larger than this (px) means no convergence.
const STALLED_PX: f64 = 0.1;

/// The sub-pixel free end, starting from a coarse tip `start` (px) and a strip direction `axis`
/// (toward the free end). See the module docs for the method and [`Miss`] for rejections.
/// Reads only a box of about `(fit_length + beyond) × 2(half_band + flank)` px around the end;
/// does not allocate.
///
/// The centreline is fitted as a parabola t = α + βs + γs² (s along the current axis, t
/// across, both from the current estimate) over the last `fit_length_px` up to the end: a bent
/// strip's arc needs the γ term (a straight-line fit over 24 px would be off by κL²/12 ≈
/// 0.08 px at the strip's largest bending), and the end face, cut square, is symmetric in t so
/// its rows count too. The background under the band is a 5-term surface
/// (1, s, t, st, s²) fitted to the flanks, which follows smooth texture and vignetting.
pub fn refine_tip(
    img: &GrayImage,
    params: &DetectorParams,
    start: [f64; 2],
    axis: [f64; 2],
) -> Result<TipFit, Miss> {
    refine_tip_from(img, params, start, axis, Capture::coarse(params))
}

/// How far the first pass of a refinement reaches beyond its start: a start may lie beside
/// the centreline or short of the end by about this much.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capture {
    /// Reach past the start along the strip (px, ≥ 0), clipped to the frame.
    pub along_px: f64,
    /// Widening of the band each side (px, ≥ 0).
    pub across_px: f64,
}

impl Capture {
    /// No widening: a start predicted from the previous frame's fit lies on the end, and the
    /// normal box saves a pass.
    pub const NONE: Capture = Capture {
        along_px: 0.0,
        across_px: 0.0,
    };

    /// For a coarse start from the evidence: two evidence cells along, one (at least 2.5 px)
    /// across.
    pub fn coarse(params: &DetectorParams) -> Self {
        let cell = f64::from(params.evidence.cell_px());
        Self {
            along_px: 2.0 * cell,
            across_px: 2.5f64.max(cell),
        }
    }
}

/// [`refine_tip`] with control of the first pass ([`Capture`]).
#[allow(clippy::needless_range_loop)] // index loops mirror the normal equations
pub fn refine_tip_from(
    img: &GrayImage,
    params: &DetectorParams,
    start: [f64; 2],
    axis: [f64; 2],
    first: Capture,
) -> Result<TipFit, Miss> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let raw = img.as_raw().as_slice();
    let norm = (axis[0] * axis[0] + axis[1] * axis[1]).sqrt();
    if !(norm > 0.0 && norm.is_finite() && start[0].is_finite() && start[1].is_finite()) {
        return Err(Miss::NoStrip);
    }
    let mut u = [axis[0] / norm, axis[1] / norm];
    let mut tip = start;
    let pol = params.polarity.sign();
    let fit_a = -params.fit_length_px;
    let s0 = -params.end_gap_px;
    let mass_length = params.mass_length_px;
    let lam_a = s0 - mass_length;
    // The end face, cut square, is symmetric in t only in the strip's own frame: in a frame
    // tilted by θ its corners end θ·w/2 apart, pulling the centroid of its rows toward the
    // tilt. A thin strip's face is a pixel or two and its rows help; a wide one's would feed
    // the tilt back (a 400 px face at 0.01 rad runs away), so its rows are left out once
    // the smear at FACE_TILT_RAD exceeds half a pixel.
    let face_smear = 0.5 * params.width_px * FACE_TILT_RAD;
    let fit_b = if face_smear <= 0.5 {
        f64::INFINITY
    } else {
        s0 - face_smear
    };
    let s_lo = fit_a.min(lam_a) - 1.0;
    // How far past the current end estimate the mass is summed: the same blur tail; a coarse
    // start may lie up to an evidence cell or two short of the end, so its first pass reaches
    // that much farther (mass conservation places the end in one step from there).
    // (2σ of blur past the end: the gap is ½ + 3σ.)
    let tail = 0.5 + 2.0 * (params.end_gap_px - 0.5) / 3.0 + 0.5;
    // The first pass's widening, halved until the end's box fits in the frame (an end near a
    // frame edge is found; the passes after it check the end's own box).
    let mut widen = first.across_px.max(0.0);
    {
        let u0 = [axis[0] / norm, axis[1] / norm];
        let fits = |hb: f64| end_box_in_frame(start, u0, [lam_a - 1.0, tail], hb, w, h);
        while widen > 0.5 && !fits(params.half_band_px + widen) {
            widen *= 0.5;
        }
        if widen <= 0.5 {
            widen = 0.0;
        }
    }
    let capture = if first.along_px > 0.0 {
        // As far as asked, or as the frame lets the band reach: an end that close to the
        // frame's edge is still found (a later pass checks the end's own box is in view).
        let n = [-axis[1] / norm, axis[0] / norm];
        let hb = params.half_band_px + widen;
        let room = reach_in_frame(start, [axis[0] / norm, axis[1] / norm], n, hb, w, h);
        first.along_px.min((room - tail).max(0.0))
    } else {
        0.0
    };
    let stride = params.stride_px.max(1);
    // Every pixel is read from just before the mass per length on (the end's own box); the
    // strip behind it on every stride-th line across it.
    let dense_s = lam_a - 2.0;
    // The centreline is fitted on the pixels read densely: a wide strip's sparse lines would
    // each stand for `stride` lines, and the lattice's phase against the box would move its
    // weight along s from pass to pass. (A thin strip, stride 1, is read densely throughout.)
    let line_a = if stride > 1 {
        fit_a.max(dense_s + 1.0)
    } else {
        fit_a
    };
    // Its curvature term only where the fit is longer than the strip is wide: over a shorter
    // length a strip bent at 1 % strain (radius ≥ 50 widths) departs from a line by less than
    // L²/(400 w) < 0.01 w px — nothing to fit, and a free γ makes the end's slope noisy.
    let line_length = (fit_b.min(0.0) - line_a).max(0.0);
    let fit_curvature = line_length >= params.width_px;
    let mut last_shift = f64::INFINITY;
    let mut end_noise_px = 0.0f64;
    let mut fit = None;
    // The centreline's curvature term (px⁻¹) from the previous pass: the band and flanks
    // follow the bent strip (t measured from the parabola), not its tangent at the end.
    let mut curv = 0.0f64;
    // How far the strip may lie beside the band (px): unknown at the start. The core widens
    // by it only within the band's capture margin (a wide strip's; a thin strip's band is its
    // cross-section and blur, and its core stays the cross-section).
    let mut lateral_miss = f64::INFINITY;
    // A wide strip read on a stride is centred on its edges once the iteration stops.
    let centred_on_edges = params.stride_px > 1 && params.core_half_px >= EDGE_CENTRE_MIN_HALF_PX;
    let capture_px = lateral_capture_px(params.width_px);
    let capture_margin = if params.half_band_px - 0.5 * params.width_px <= capture_px + 1e-9 {
        (params.half_band_px - params.core_half_px).max(0.0)
    } else {
        0.0
    };
    for iteration in 1..=MAX_ITERATIONS {
        // The start may sit on a corner of the end face, beside the centreline: the first pass
        // uses a band 2.5 px wider so the whole cross-section is in it.
        let s_hi = tail + if iteration == 1 { capture } else { 0.0 };
        let hb = params.half_band_px + if iteration == 1 { widen } else { 0.0 };
        let outer = hb + params.flank_px;
        // The core holds the cross-section and the lateral miss still possible: the whole
        // band (its capture margin) at first, then the last pass's lateral move twice over —
        // beyond that, the band's margin is pure noise with a long lever arm in t.
        let core = if params.core_half_px > 0.0 {
            let tight = params.core_half_px.min(params.half_band_px);
            (tight + lateral_miss.min(capture_margin)).min(params.half_band_px)
                + (hb - params.half_band_px)
        } else {
            hb
        };
        let n = [-u[1], u[0]];
        // The end's part of the box (the mass per length and beyond) must be in the frame; the
        // centreline fit behind it uses what is in view (a strip entering from a frame edge).
        if !end_box_in_frame(tip, u, [lam_a - 1.0, s_hi], hb, w, h) {
            return Err(Miss::OutOfFrame);
        }

        // Pass 1: the background surface on the flanks (normal equations).
        let mut ata = [[0.0f64; 5]; 5];
        let mut atb = [0.0f64; 5];
        let mut sum_ii = 0.0;
        let mut n_flank = 0.0f64;
        let bend = curv.abs() * s_lo * s_lo;
        for_each_in_rect(
            tip,
            u,
            [s_lo, s_hi],
            outer + bend,
            (w, h, stride, dense_s),
            |k, s, t, kw| {
                let t = t - curv * s * s;
                if t.abs() <= hb || t.abs() > outer {
                    return;
                }
                let v = f64::from(raw[k]);
                let row = [1.0, s, t, s * t, s * s];
                for i in 0..5 {
                    for j in i..5 {
                        ata[i][j] += kw * row[i] * row[j];
                    }
                    atb[i] += kw * row[i] * v;
                }
                sum_ii += kw * v * v;
                n_flank += kw;
            },
        );
        for i in 0..5 {
            for j in 0..i {
                ata[i][j] = ata[j][i];
            }
        }
        let Some(c) = solve(ata, atb) else {
            return Err(Miss::NoStrip);
        };
        let resid_ss = (sum_ii - (0..5).map(|i| c[i] * atb[i]).sum::<f64>()).max(0.0);
        let flank_rms = (resid_ss / (n_flank - 5.0).max(1.0)).sqrt();

        // Pass 2: darkness in the band: the centreline parabola, λ, the mass past s0.
        let half = 0.5 * (u[0].abs() + u[1].abs());
        let mut m = [0.0f64; 5]; // Σ w s^k
        let mut tm = [0.0f64; 3]; // Σ w t s^k
        let mut mtt = 0.0;
        let (mut mass_lambda, mut mass_beyond) = (0.0, 0.0);
        for_each_in_rect(
            tip,
            u,
            [s_lo, s_hi],
            hb + bend,
            (w, h, stride, dense_s),
            |k, s, t, kw| {
                let t = t - curv * s * s;
                if t.abs() > core {
                    return;
                }
                let v = f64::from(raw[k]);
                let bg = c[0] + c[1] * s + c[2] * t + c[3] * s * t + c[4] * s * s;
                let dark = pol * (bg - v);
                let wgt = kw * dark;
                // The fit's ends cut across the strip at sub-pixel positions (a pixel weighs
                // what of it lies inside): a hard cut of a wide strip in a tilted frame keeps
                // one row more on one side than the other, a bias of a pixel across.
                let inside = ramp(s, line_a, half) - ramp(s, fit_b, half);
                if inside > 0.0 {
                    let wgt = wgt * inside;
                    let s2 = s * s;
                    m[0] += wgt;
                    m[1] += wgt * s;
                    m[2] += wgt * s2;
                    m[3] += wgt * s2 * s;
                    m[4] += wgt * s2 * s2;
                    tm[0] += wgt * t;
                    tm[1] += wgt * t * s;
                    tm[2] += wgt * t * s2;
                    mtt += wgt * t * t;
                }
                let beyond = ramp(s, s0, half);
                mass_beyond += wgt * beyond;
                mass_lambda += wgt * (ramp(s, lam_a, half) - beyond);
            },
        );
        let lambda = mass_lambda / mass_length;
        // The end's own noise (px): that of the mass summed past s0 over λ. The iteration
        // re-samples the band each pass, so it cannot settle much below it.
        end_noise_px = params.noise_sigma * ((tail + params.end_gap_px) * 2.0 * core).sqrt()
            / lambda.max(1e-9);
        let snr = lambda / (params.noise_sigma.max(0.5) * (2.0 * core).sqrt());
        if !(lambda > 0.0 && m[0] > 0.0) || snr < params.min_snr {
            return Err(Miss::NoStrip);
        }
        let normal = [[m[0], m[1], m[2]], [m[1], m[2], m[3]], [m[2], m[3], m[4]]];
        let line = if fit_curvature {
            solve(normal, tm)
        } else {
            solve([[m[0], m[1]], [m[1], m[2]]], [tm[0], tm[1]]).map(|[a, b]| [a, b, 0.0])
        };
        let Some([alpha, beta, gamma]) = line else {
            return Err(Miss::NoStrip);
        };
        let s_end = s0 + mass_beyond / lambda;
        let gamma_total = gamma + curv;
        let t_end = alpha + (beta + gamma_total * s_end) * s_end;
        let slope = beta + 2.0 * gamma_total * s_end;
        let new_tip = [
            tip[0] + s_end * u[0] + t_end * n[0],
            tip[1] + s_end * u[1] + t_end * n[1],
        ];
        // A first pass from a coarse start can tilt the axis wildly; a wide box turned by much
        // leaves the frame at its corners. The axis turns by at most 0.15 rad per pass.
        let slope = slope.clamp(-0.15, 0.15);
        let (ux, uy) = (u[0] + slope * n[0], u[1] + slope * n[1]);
        let un = (ux * ux + uy * uy).sqrt();
        let lateral_move = t_end.abs() + slope.abs() * params.fit_length_px;
        last_shift = if centred_on_edges && iteration > 1 && lateral_move < 0.25 * capture_margin {
            // A wide strip is centred on its edges after the iteration: its darkness
            // centroid's lateral wander (the face's texture re-sampled) does not matter while
            // well inside the band's capture; the end's position along it does.
            s_end.abs()
        } else {
            ((new_tip[0] - tip[0]).powi(2) + (new_tip[1] - tip[1]).powi(2)).sqrt()
        };
        // Cross-section variance about the fitted parabola: Σw(t − f)² = Σwt² − cᵀ(Σw t s^k).
        let var_t = (mtt - alpha * tm[0] - beta * tm[1] - gamma * tm[2]) / m[0];
        tip = new_tip;
        // In the frame of the new end and tangent the parabola is t = γ s² again.
        curv = gamma_total;
        u = [ux / un, uy / un];
        lateral_miss = 2.0 * (t_end.abs() + slope.abs() * params.fit_length_px) + 0.5;
        fit = Some(TipFit {
            x_px: tip[0],
            y_px: tip[1],
            axis: u,
            mass_per_px: lambda,
            background: c[0],
            flank_rms,
            width_px: (12.0 * var_t.max(0.0)).sqrt(),
            iterations: iteration,
            curvature_per_px: gamma_total,
            snr,
        });
        if last_shift < CONVERGED_PX.max(0.3 * end_noise_px) {
            break;
        }
        // A candidate that runs away is not the strip.
        let reach = params.fit_length_px + params.half_band_px + params.flank_px + capture;
        if (tip[0] - start[0]).abs() > reach || (tip[1] - start[1]).abs() > reach {
            return Err(Miss::NoStrip);
        }
    }
    let fit = fit.ok_or(Miss::NoConvergence)?;
    // Still moving after every iteration: a faint end wandering in the noise, not found.
    let settled = last_shift < CONVERGED_PX.max(0.3 * end_noise_px);
    if last_shift > STALLED_PX.max(2.0 * end_noise_px)
        || (!settled
            && fit.iterations == MAX_ITERATIONS
            && params.min_snr > 0.0
            && fit.snr < 3.0 * params.min_snr)
    {
        return Err(Miss::NoConvergence);
    }
    validate(img, params, &fit)?;
    // A strip wide enough to have edges of its own: the tip is the middle of its edges, which
    // a highlight or a reflection inside it does not move (the darkness-weighted centreline
    // does).
    let mut fit = fit;
    if params.core_half_px >= EDGE_CENTRE_MIN_HALF_PX {
        let n = [-fit.axis[1], fit.axis[0]];
        if params.stride_px == 1 {
            let range = [-params.fit_length_px, -params.end_gap_px];
            if let Some((d, _)) = edge_offset(img, params, &fit, range) {
                fit.x_px += d * n[0];
                fit.y_px += d * n[1];
            }
        } else {
            // A strip hundreds of pixels wide: its darkness centroid carries the texture of
            // its whole face (a lever arm of half the width), so both the centre and the axis
            // come from its edges, in two halves of the densely read end zone (the face's own
            // rows left out).
            let a = (-params.fit_length_px).max(-(params.mass_length_px + params.end_gap_px));
            let b = -params.end_gap_px - 0.5 * params.width_px * FACE_TILT_RAD;
            let mid = 0.5 * (a + b);
            if b - a > 8.0
                && let (Some((d1, s1)), Some((d2, s2))) = (
                    edge_offset(img, params, &fit, [a, mid]),
                    edge_offset(img, params, &fit, [mid, b]),
                )
                && s2 > s1
            {
                let slope = ((d2 - d1) / (s2 - s1)).clamp(-0.15, 0.15);
                let d = d2 - slope * s2;
                fit.x_px += d * n[0];
                fit.y_px += d * n[1];
                let (ux, uy) = (fit.axis[0] + slope * n[0], fit.axis[1] + slope * n[1]);
                let un = ux.hypot(uy);
                fit.axis = [ux / un, uy / un];
            }
        }
    }
    Ok(fit)
}

/// Whether the band `|t| ≤ hb` over `s ∈ s_range` of the frame at `tip` with axis `u` lies in
/// a `w`×`h` image (flank pixels outside the frame are only fewer flank pixels).
fn end_box_in_frame(
    tip: [f64; 2],
    u: [f64; 2],
    s_range: [f64; 2],
    hb: f64,
    w: usize,
    h: usize,
) -> bool {
    let n = [-u[1], u[0]];
    let mut bx = [f64::INFINITY, f64::NEG_INFINITY];
    let mut by = [f64::INFINITY, f64::NEG_INFINITY];
    for s in s_range {
        for t in [-hb, hb] {
            let x = tip[0] + s * u[0] + t * n[0];
            let y = tip[1] + s * u[1] + t * n[1];
            bx = [bx[0].min(x), bx[1].max(x)];
            by = [by[0].min(y), by[1].max(y)];
        }
    }
    bx[0] >= 0.0 && by[0] >= 0.0 && bx[1] <= (w - 1) as f64 && by[1] <= (h - 1) as f64
}

/// How far (px) from `p` along `u` a segment `hb` wide each side along `n` stays in a `w`×`h`
/// frame (0 when `p`'s own segment does not).
fn reach_in_frame(p: [f64; 2], u: [f64; 2], n: [f64; 2], hb: f64, w: usize, h: usize) -> f64 {
    let (xmax, ymax) = ((w - 1) as f64, (h - 1) as f64);
    let mut reach = f64::INFINITY;
    for side in [-hb, hb] {
        let q = [p[0] + side * n[0], p[1] + side * n[1]];
        for (c, d, hi) in [(q[0], u[0], xmax), (q[1], u[1], ymax)] {
            if !(0.0..=hi).contains(&c) {
                return 0.0;
            }
            if d > 1e-12 {
                reach = reach.min((hi - c) / d);
            } else if d < -1e-12 {
                reach = reach.min(c / -d);
            }
        }
    }
    reach
}

/// Half-width of the core (px) from which the tip is placed between the strip's edges rather
/// than at its darkness-weighted centre: a strip 6 px wide or more.
const EDGE_CENTRE_MIN_HALF_PX: f64 = 3.5;

/// The offset (px, along the normal) of the middle between the strip's two edges from the
/// fit's centreline, and the mean s of the pixels read: the cross-section profile over `s_range` (following the fitted
/// curvature) in 1 px bins, a line through its flanks as background, and the outermost
/// half-maximum crossings each side, interpolated.
fn edge_offset(
    img: &GrayImage,
    params: &DetectorParams,
    fit: &TipFit,
    s_range: [f64; 2],
) -> Option<(f64, f64)> {
    const BINS: usize = 1024;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let raw = img.as_raw().as_slice();
    let outer = params.half_band_px + params.flank_px;
    let nb = (2.0 * outer).ceil() as usize + 1;
    if nb > BINS {
        return None;
    }
    let mut sum_v = [0.0f64; BINS];
    let mut sum_t = [0.0f64; BINS];
    let mut count = [0.0f64; BINS];
    let tip = [fit.x_px, fit.y_px];
    let curv = fit.curvature_per_px;
    let bend = curv.abs() * s_range[0] * s_range[0];
    let (mut sum_s, mut n_s) = (0.0f64, 0.0f64);
    for_each_in_rect(
        tip,
        fit.axis,
        s_range,
        outer + bend,
        (w, h, 1, f64::NEG_INFINITY),
        |k, s, t, _| {
            let t = t - curv * s * s;
            if t.abs() > outer {
                return;
            }
            sum_s += s;
            n_s += 1.0;
            let b = ((t + outer).floor() as usize).min(nb - 1);
            sum_v[b] += f64::from(raw[k]);
            sum_t[b] += t;
            count[b] += 1.0;
        },
    );
    // Background: a line through the flank bins (|t| > half band).
    let (mut n, mut st, mut sv, mut stt, mut stv) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for b in 0..nb {
        if count[b] == 0.0 {
            continue;
        }
        let t = sum_t[b] / count[b];
        if t.abs() <= params.half_band_px {
            continue;
        }
        let v = sum_v[b] / count[b];
        n += 1.0;
        st += t;
        sv += v;
        stt += t * t;
        stv += t * v;
    }
    let det = n * stt - st * st;
    if n < 2.0 || det.abs() < 1e-9 {
        return None;
    }
    let slope = (n * stv - st * sv) / det;
    let level = (sv - slope * st) / n;
    let pol = params.polarity.sign();
    let mut prof = [(0.0f64, 0.0f64); BINS];
    let mut m = 0usize;
    for b in 0..nb {
        if count[b] > 0.0 {
            let t = sum_t[b] / count[b];
            prof[m] = (t, pol * (level + slope * t - sum_v[b] / count[b]));
            m += 1;
        }
    }
    let prof = &prof[..m];
    let peak = prof.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    if peak.is_nan() || peak <= 0.0 {
        return None;
    }
    let half = 0.5 * peak;
    let cross = |a: (f64, f64), b: (f64, f64)| a.0 + (half - a.1) / (b.1 - a.1) * (b.0 - a.0);
    let left = (1..m)
        .find(|&i| prof[i].1 >= half)
        .map(|i| cross(prof[i - 1], prof[i]))?;
    let right = (0..m - 1)
        .rev()
        .find(|&i| prof[i].1 >= half)
        .map(|i| cross(prof[i + 1], prof[i]))?;
    let mid = 0.5 * (left + right);
    // Only a correction within the band: anything larger is not this strip's edges.
    (mid.abs() < 0.5 * params.half_band_px).then_some((mid, sum_s / n_s.max(1.0)))
}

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

/// Strip width (px, [`DetectorParams::width_px`]) from which [`Detector::detect`]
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
fn block_mean_into(img: &GrayImage, f: u32, out: &mut GrayImage) {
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

impl DetectorParams {
    /// The settings for the coarse level of block size `f`: every size divided by f, the
    /// noise by f (a block mean of f² pixels), the same contrast; no mass or clutter test of
    /// its own (the full-resolution refinement checks the end).
    pub fn coarse(&self, f: u32) -> DetectorParams {
        let k = f64::from(f.max(1));
        let mut p = DetectorParams::for_strip(self.width_px / k, 0.6, self.noise_sigma / k);
        let b = ((f64::from(self.evidence.box_px) / k).round() as u32 / 2 * 2).max(2);
        p.polarity = self.polarity;
        p.evidence = EvidenceParams {
            box_px: b,
            ..self.evidence
        };
        p.contrast = self.contrast;
        p.mass_ratio = None;
        p.flank_rms_limit = Some(f64::INFINITY);
        p.min_snr = self.min_snr;
        p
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
        params: &DetectorParams,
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
        params: &DetectorParams,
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
        params: &DetectorParams,
        window: Window,
        outward: [f64; 2],
        axis: Option<[f64; 2]>,
        hint: Option<[f64; 2]>,
    ) -> Result<TipFit, Miss> {
        let evidence = EvidenceParams {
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
    params: &DetectorParams,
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
                let short = DetectorParams {
                    fit_length_px: short_px,
                    ..*params
                };
                refine_tip(img, &short, start, a).map_err(|_| miss)
            }
            _ => Err(miss),
        }
    })
}

/// The checks a located end must pass (see [`Miss`]).
fn validate(img: &GrayImage, params: &DetectorParams, fit: &TipFit) -> Result<(), Miss> {
    // Flanks: noise plus a little texture; a bubble rim or another object adds far more.
    let clutter_limit = params
        .flank_rms_limit
        .unwrap_or(2.0 * params.noise_sigma + 0.06 * params.contrast);
    if fit.flank_rms > clutter_limit {
        return Err(Miss::Clutter);
    }
    if let Some(expected) = params.mass_ratio {
        let ratio = fit.mass_ratio();
        if (ratio - expected).abs() > params.mass_tolerance * expected {
            return Err(Miss::Mass);
        }
    }
    // Mass beyond the end (from the blur's reach past it to the box edge) must be noise only.
    let gap = params.end_gap_px;
    let (beyond, samples) = mass_in_box(img, params, fit, gap, params.beyond_px + gap);
    // Half a pixel's length of strip (a twentieth of the box's depth for a wide strip's deep
    // box), or 4σ of the sum's own noise when the strip is faint.
    let noise = params.noise_sigma * samples.sqrt();
    let length = 0.5f64.max(0.05 * params.beyond_px);
    if beyond > (length * fit.mass_per_px).max(4.0 * noise) {
        return Err(Miss::Beyond);
    }
    Ok(())
}

/// Darkness (background = the fit's level) in the band between s_a and s_b past the end, and
/// the number of pixels summed.
fn mass_in_box(
    img: &GrayImage,
    params: &DetectorParams,
    fit: &TipFit,
    s_a: f64,
    s_b: f64,
) -> (f64, f64) {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let raw = img.as_raw().as_slice();
    let pol = params.polarity.sign();
    let (mut mass, mut n) = (0.0, 0.0);
    let tip = [fit.x_px, fit.y_px];
    let hb = params.half_band_px;
    // The background: for a wide strip's box (hundreds of pixels across, read on a stride), a
    // plane (1, s, t) through the box's own flanks, so vignetting and a gradient do not pass
    // for mass; else (and where the flanks are out of view) the fit's level.
    let (mut ata, mut atb) = ([[0.0f64; 3]; 3], [0.0f64; 3]);
    for_each_in_rect(
        tip,
        fit.axis,
        [s_a, s_b],
        hb + params.flank_px,
        (w, h, 1, s_a),
        |k, s, t, _| {
            if t.abs() <= hb {
                return;
            }
            let row = [1.0, s, t];
            for i in 0..3 {
                for j in 0..3 {
                    ata[i][j] += row[i] * row[j];
                }
                atb[i] += row[i] * f64::from(raw[k]);
            }
        },
    );
    let plane = if params.stride_px > 1 && ata[0][0] >= 12.0 {
        solve(ata, atb).unwrap_or([fit.background, 0.0, 0.0])
    } else {
        [fit.background, 0.0, 0.0]
    };
    // Past the end every pixel is read (the box is the end's own).
    for_each_in_rect(
        tip,
        fit.axis,
        [s_a, s_b],
        hb,
        (w, h, 1, s_a),
        |k, s, t, _| {
            let bg = plane[0] + plane[1] * s + plane[2] * t;
            mass += pol * (bg - f64::from(raw[k]));
            n += 1.0;
        },
    );
    (mass, n)
}

/// Calls `f(index, s, t, weight)` for every pixel of a `w`-wide, `h`-high image whose centre
/// lies in the rectangle `s ∈ [s_range]`, `|t| ≤ t_max` of the frame at `tip` with axis `u` (s
/// along it, t across: n = (−u_y, u_x)). Rows are cut to the rectangle's span, so no pixel
/// outside it is visited; s and t advance by one addition per pixel.
///
/// With `stride` > 1, pixels with `s < dense_s` are visited only on every `stride`-th line
/// across the strip — image rows `y ≡ 0 (mod stride)` when the strip runs closer to vertical,
/// columns `x ≡ 0` otherwise — with weight `stride`; those with `s ≥ dense_s` (the end's box)
/// all, with weight 1. Each line visited crosses the strip pixel by pixel, so its edges (its
/// centreline) stay sub-pixel, and so does the end; the weighted sums estimate the full ones
/// without bias, and the lattice is the same in every frame.
#[inline(always)]
fn for_each_in_rect(
    tip: [f64; 2],
    u: [f64; 2],
    s_range: [f64; 2],
    t_max: f64,
    (w, h, stride, dense_s): (usize, usize, u32, f64),
    mut f: impl FnMut(usize, f64, f64, f64),
) {
    let [s_lo, s_hi] = s_range;
    let (u0, u1) = (u[0], u[1]);
    let stride = stride.max(1) as usize;
    let vertical = u1.abs() >= u0.abs();
    let reach = s_lo.abs().max(s_hi.abs()) + t_max;
    let ya = (tip[1] - reach).ceil().max(0.0) as usize;
    let yb = ((tip[1] + reach).floor().max(0.0) as usize).min(h.saturating_sub(1));
    // The dx interval where a·dx + b lies in [lo, hi].
    let span = |a: f64, b: f64, lo: f64, hi: f64| -> (f64, f64) {
        if a.abs() < 1e-12 {
            if (lo..=hi).contains(&b) {
                (f64::NEG_INFINITY, f64::INFINITY)
            } else {
                (1.0, -1.0)
            }
        } else {
            let (p, q) = ((lo - b) / a, (hi - b) / a);
            (p.min(q), p.max(q))
        }
    };
    // Pixel columns [xa, xb] of a dx interval, clipped to the image (xa > xb when empty).
    let columns = |lo: f64, hi: f64| -> (i64, i64) {
        if lo > hi {
            return (1, 0);
        }
        let xa = (tip[0] + lo).ceil().max(0.0) as i64;
        let xb = ((tip[0] + hi).floor() as i64).min(w as i64 - 1);
        (xa, xb)
    };
    let sparse_w = stride as f64;
    for y in ya..=yb {
        let dy = y as f64 - tip[1];
        // s = u0·dx + u1·dy, t = −u1·dx + u0·dy.
        let (a0, a1) = span(u0, u1 * dy, s_lo, s_hi);
        let (b0, b1) = span(-u1, u0 * dy, -t_max, t_max);
        let (lo, hi) = (a0.max(b0), a1.min(b1));
        if lo > hi {
            continue;
        }
        let (xa, xb) = columns(lo, hi);
        if xa > xb {
            continue;
        }
        let row = y * w;
        let mut visit = |from: i64, to: i64, step: usize, weight: f64| {
            let mut x = from;
            if step > 1 {
                x = (x + step as i64 - 1).div_euclid(step as i64) * step as i64;
            }
            if x > to {
                return;
            }
            let dx = x as f64 - tip[0];
            let mut s = u0 * dx + u1 * dy;
            let mut t = -u1 * dx + u0 * dy;
            let (ds, dt) = (u0 * step as f64, -u1 * step as f64);
            while x <= to {
                f(row + x as usize, s, t, weight);
                s += ds;
                t += dt;
                x += step as i64;
            }
        };
        if stride == 1 {
            visit(xa, xb, 1, 1.0);
            continue;
        }
        // The dense columns (s ≥ dense_s) of this row, then the sparse ones either side.
        let (d0, d1) = span(u0, u1 * dy, dense_s, f64::INFINITY);
        let (da, db) = columns(lo.max(d0), hi.min(d1));
        let (da, db) = (da.max(xa), db.min(xb));
        let sparse_row = !vertical || y % stride == 0;
        let step = if vertical { 1 } else { stride };
        if da > db {
            if sparse_row {
                visit(xa, xb, step, sparse_w);
            }
            continue;
        }
        if sparse_row {
            visit(xa, da - 1, step, sparse_w);
        }
        visit(da, db, 1, 1.0);
        if sparse_row {
            visit(db + 1, xb, step, sparse_w);
        }
    }
}

/// Solves the N×N system by Gaussian elimination with partial pivoting; `None` if singular.
pub(crate) fn solve_small<const N: usize>(a: [[f64; N]; N], b: [f64; N]) -> Option<[f64; N]> {
    solve(a, b)
}

/// Solves the N×N system by Gaussian elimination with partial pivoting; `None` if singular.
#[allow(clippy::needless_range_loop)]
fn solve<const N: usize>(mut a: [[f64; N]; N], mut b: [f64; N]) -> Option<[f64; N]> {
    let scale = a.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    if !(scale > 0.0 && scale.is_finite()) {
        return None;
    }
    for k in 0..N {
        let p = (k..N).max_by(|&i, &j| a[i][k].abs().total_cmp(&a[j][k].abs()))?;
        if a[p][k].abs() <= 1e-13 * scale {
            return None;
        }
        a.swap(k, p);
        b.swap(k, p);
        for i in k + 1..N {
            let f = a[i][k] / a[k][k];
            for j in k..N {
                a[i][j] -= f * a[k][j];
            }
            b[i] -= f * b[k];
        }
    }
    let mut x = [0.0; N];
    for k in (0..N).rev() {
        let mut acc = b[k];
        for j in k + 1..N {
            acc -= a[k][j] * x[j];
        }
        x[k] = acc / a[k][k];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    /// A bar from the top edge down to `end_y` (exclusive pixel coverage computed exactly for an
    /// axis-aligned bar x ∈ [xa, xb], y ≤ end_y) on a flat background.
    fn bar(width: u32, height: u32, xa: f64, xb: f64, end_y: f64) -> GrayImage {
        GrayImage::from_fn(width, height, |x, y| {
            let cov_x = ((x as f64 + 0.5).min(xb) - (x as f64 - 0.5).max(xa)).clamp(0.0, 1.0);
            let cov_y = ((y as f64 + 0.5).min(end_y) - (y as f64 - 0.5)).clamp(0.0, 1.0);
            let v = 200.0 - 160.0 * cov_x * cov_y;
            image::Luma([v.round() as u8])
        })
    }

    /// A strip 300 px wide (read on a stride of lines) from a start 6 px beside it and an
    /// axis tilted by 0.01 rad: found to a few hundredths of a pixel, and coarse to fine by the
    /// detector from the whole frame.
    #[test]
    fn wide_strip_is_found_to_sub_pixel_from_a_poor_start() {
        let (xa, end) = (150.3, 240.6);
        // Blurred as optics blur (σ = 0.8 px): a sharp step's half-maximum crossing,
        // interpolated linearly between two pixels, would be off by up to 0.1 px.
        let img = image::imageops::blur(&bar(640, 300, xa, xa + 300.0, end), 0.8);
        let mut params = DetectorParams::for_strip(300.0, 0.6, 1.0);
        params.core_half_px = 150.5;
        assert!(params.stride_px > 1);
        let truth = [xa + 150.0, end];
        let fit = refine_tip_from(
            &img,
            &params,
            [truth[0] + 6.0, truth[1] - 3.0],
            [0.01, 1.0],
            Capture::coarse(&params),
        )
        .expect("fit");
        assert_abs_diff_eq!(fit.x_px, truth[0], epsilon = 0.05);
        assert_abs_diff_eq!(fit.y_px, truth[1], epsilon = 0.05);
        assert!(fit.axis[0].abs() < 1e-3, "{:?}", fit.axis);
        let fit = Detector::new()
            .detect(&img, &params, Window::full(&img), [0.0, 1.0], None, None)
            .expect("coarse to fine");
        assert_abs_diff_eq!(fit.x_px, truth[0], epsilon = 0.05);
        assert_abs_diff_eq!(fit.y_px, truth[1], epsilon = 0.05);
    }

    #[test]
    fn coarse_level_keeps_the_strip_24_to_48_px_wide() {
        assert_eq!(coarse_factor(3.0), 1);
        assert_eq!(coarse_factor(47.9), 1);
        assert_eq!(coarse_factor(48.0), 2);
        assert_eq!(coarse_factor(377.0), 8);
        for w in [48.0, 60.0, 100.0, 377.0, 1000.0] {
            let k = f64::from(coarse_factor(w));
            assert!((24.0..48.0).contains(&(w / k)), "{w}: {k}");
        }
        let img = GrayImage::from_fn(9, 5, |x, y| image::Luma([(x + 10 * y) as u8]));
        let mut out = GrayImage::new(1, 1);
        block_mean_into(&img, 2, &mut out);
        assert_eq!(out.dimensions(), (4, 2));
        // (0+1+10+11)/4 = 5.5 → 6 (rounded half up).
        assert_eq!(out.get_pixel(0, 0).0[0], 6);
    }

    #[test]
    fn axis_aligned_bar_sub_pixel() {
        for (xa, end) in [(18.3, 30.2), (18.75, 30.9), (19.1, 31.45)] {
            let img = bar(40, 48, xa, xa + 2.8, end);
            let params = DetectorParams::default();
            let (cx, cy) =
                find_extreme_edge(&img, Window::full(&img), 40, [0.0, 1.0]).expect("edge");
            let fit =
                refine_tip(&img, &params, [f64::from(cx), f64::from(cy)], [0.0, 1.0]).expect("fit");
            // 8-bit rounding of the coverage limits the accuracy to ~0.01 px here.
            assert_abs_diff_eq!(fit.x_px, xa + 1.4, epsilon = 0.03);
            assert_abs_diff_eq!(fit.y_px, end, epsilon = 0.02);
            assert_abs_diff_eq!(fit.mass_per_px, 160.0 * 2.8, epsilon = 3.0);
        }
    }

    #[test]
    fn empty_image_has_no_edges() {
        let img = GrayImage::from_pixel(32, 32, image::Luma([128]));
        assert!(find_extreme_edge(&img, Window::full(&img), 40, [0.0, 1.0]).is_none());
        let tiny = GrayImage::new(2, 2);
        assert!(find_extreme_edge(&tiny, Window::full(&tiny), 40, [0.0, 1.0]).is_none());
    }

    #[test]
    fn flat_image_is_no_strip_and_edges_out_of_frame_are_reported() {
        let img = GrayImage::from_pixel(64, 64, image::Luma([128]));
        let params = DetectorParams::default();
        assert_eq!(
            refine_tip(&img, &params, [32.0, 32.0], [0.0, 1.0]),
            Err(Miss::NoStrip)
        );
        assert_eq!(
            refine_tip(&img, &params, [1.0, 32.0], [0.0, 1.0]),
            Err(Miss::OutOfFrame)
        );
    }

    #[test]
    fn window_geometry() {
        let w = Window::centred([10.0, 10.0], 8.0, 100, 100);
        assert_eq!((w.x0, w.y0, w.x1, w.y1), (6, 6, 14, 14));
        let clipped = Window::centred([2.0, 98.0], 8.0, 100, 100);
        assert_eq!((clipped.x0, clipped.y1), (0, 100));
        assert_eq!(w.union(&clipped).area(), 14 * 94);
        assert!(w.contains([10.0, 10.0]) && !w.contains([20.0, 10.0]));
    }
}
