//! The sub-pixel free end: the iterated refinement from a coarse start.

use image::GrayImage;

use super::checks::validate;
use super::edge_centre::{EDGE_CENTRE_MIN_HALF_PX, centre_on_edges};
use super::rect::for_each_in_rect;
use super::{DetectorOptions, Miss, TipFit, lateral_capture_px};
use crate::lsq::NormalEquations;

/// Weight of the part of a pixel's footprint beyond the line s = s₀, with the footprint's
/// extent along the axis `2·half` (a linear ramp: exact for an axis-aligned strip, within a
/// few 1/100 px of exact for tilted ones).
#[inline]
fn ramp(s: f64, s0: f64, half: f64) -> f64 {
    ((s - s0) / (2.0 * half) + 0.5).clamp(0.0, 1.0)
}

/// The misalignment (rad) of a refinement's frame from the strip up to which the end face's
/// rows are left out of a wide strip's centreline fit.
pub(super) const FACE_TILT_RAD: f64 = 0.05;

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
    params: &DetectorOptions,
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
    pub fn coarse(params: &DetectorOptions) -> Self {
        let cell = f64::from(params.evidence.cell_px());
        Self {
            along_px: 2.0 * cell,
            across_px: 2.5f64.max(cell),
        }
    }
}

/// [`refine_tip`] with control of the first pass ([`Capture`]).
pub fn refine_tip_from(
    img: &GrayImage,
    params: &DetectorOptions,
    start: [f64; 2],
    axis: [f64; 2],
    first: Capture,
) -> Result<TipFit, Miss> {
    let norm = (axis[0] * axis[0] + axis[1] * axis[1]).sqrt();
    if !(norm > 0.0 && norm.is_finite() && start[0].is_finite() && start[1].is_finite()) {
        return Err(Miss::NoStrip);
    }
    let u0 = [axis[0] / norm, axis[1] / norm];
    let plan = Plan::new(img, params, start, u0, first);
    let mut state = State {
        u: u0,
        tip: start,
        curv: 0.0,
        lateral_miss: f64::INFINITY,
        last_shift: f64::INFINITY,
        end_noise_px: 0.0,
        fit: None,
    };
    for iteration in 1..=MAX_ITERATIONS {
        let fit = plan.pass(img, params, iteration, &mut state)?;
        if state.last_shift < CONVERGED_PX.max(0.3 * state.end_noise_px) {
            break;
        }
        // A candidate that runs away is not the strip.
        let reach = params.fit_length_px + params.half_band_px + params.flank_px + plan.capture;
        if (fit.x_px - start[0]).abs() > reach || (fit.y_px - start[1]).abs() > reach {
            return Err(Miss::NoStrip);
        }
    }
    let fit = state.fit.ok_or(Miss::NoConvergence)?;
    // Still moving after every iteration: a faint end wandering in the noise, not found.
    let (last_shift, end_noise_px) = (state.last_shift, state.end_noise_px);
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
    Ok(centre_on_edges(img, params, fit))
}

/// What a refinement's passes share: the box's extent along the strip (s, from the current end
/// estimate) and across it, fixed by the settings, the start and the frame.
#[derive(Debug, Clone, Copy)]
struct Plan {
    /// Frame size (px).
    size: (usize, usize),
    /// The centreline fit's end (s, px; ∞ when the end face's rows count).
    fit_b: f64,
    /// The line from which the mass beyond is summed (s, px).
    s0: f64,
    /// The start of the mass per length's stretch (s, px).
    lam_a: f64,
    /// The box's near end (s, px).
    s_lo: f64,
    /// How far past the current end estimate the mass is summed (px).
    tail: f64,
    /// The first pass's widening of the band each side (px).
    widen: f64,
    /// The first pass's reach past the start (px).
    capture: f64,
    /// The line stride behind the end's box.
    stride: u32,
    /// Where dense reading starts (s, px).
    dense_s: f64,
    /// Where the centreline fit starts on the densely read pixels (s, px).
    line_a: f64,
    /// Whether the centreline has a curvature term.
    fit_curvature: bool,
    /// Whether a wide strip is centred on its edges once the iteration stops.
    centred_on_edges: bool,
    /// The band's capture margin (px).
    capture_margin: f64,
}

/// What changes from pass to pass.
#[derive(Debug, Clone, Copy)]
struct State {
    /// The current axis (unit).
    u: [f64; 2],
    /// The current end estimate (px).
    tip: [f64; 2],
    /// The centreline's curvature term (px⁻¹) from the previous pass: the band and flanks
    /// follow the bent strip (t measured from the parabola), not its tangent at the end.
    curv: f64,
    /// How far the strip may lie beside the band (px): unknown at the start. The core widens
    /// by it only within the band's capture margin (a wide strip's; a thin strip's band is its
    /// cross-section and blur, and its core stays the cross-section).
    lateral_miss: f64,
    /// The last pass's move (px).
    last_shift: f64,
    /// The end's own noise (px).
    end_noise_px: f64,
    /// The last pass's result.
    fit: Option<TipFit>,
}

/// One pass's box across the strip.
#[derive(Debug, Clone, Copy)]
struct Band {
    /// The box's far end (s, px).
    s_hi: f64,
    /// The band's half-width (px).
    hb: f64,
    /// The flanks' outer half-width (px).
    outer: f64,
    /// The core's half-width (px).
    core: f64,
    /// The extra half-width the curvature needs at the box's near end (px).
    bend: f64,
}

impl Plan {
    fn new(
        img: &GrayImage,
        params: &DetectorOptions,
        start: [f64; 2],
        u0: [f64; 2],
        first: Capture,
    ) -> Self {
        let (w, h) = (img.width() as usize, img.height() as usize);
        let fit_a = -params.fit_length_px;
        let s0 = -params.end_gap_px;
        let lam_a = s0 - params.mass_length_px;
        // The end face, cut square, is symmetric in t only in the strip's own frame: in a frame
        // tilted by θ its corners end θ·w/2 apart, pulling the centroid of its rows toward the
        // tilt. A thin strip's face is a pixel or two and its rows help; a wide one's would
        // feed the tilt back (a 400 px face at 0.01 rad runs away), so its rows are left out
        // once the smear at FACE_TILT_RAD exceeds half a pixel.
        let face_smear = 0.5 * params.width_px * FACE_TILT_RAD;
        let fit_b = if face_smear <= 0.5 {
            f64::INFINITY
        } else {
            s0 - face_smear
        };
        let s_lo = fit_a.min(lam_a) - 1.0;
        // How far past the current end estimate the mass is summed: the same blur tail; a
        // coarse start may lie up to an evidence cell or two short of the end, so its first
        // pass reaches that much farther (mass conservation places the end in one step from
        // there). (2σ of blur past the end: the gap is ½ + 3σ.)
        let tail = 0.5 + 2.0 * (params.end_gap_px - 0.5) / 3.0 + 0.5;
        // The first pass's widening, halved until the end's box fits in the frame (an end near
        // a frame edge is found; the passes after it check the end's own box).
        let mut widen = first.across_px.max(0.0);
        let fits = |hb: f64| end_box_in_frame(start, u0, [lam_a - 1.0, tail], hb, w, h);
        while widen > 0.5 && !fits(params.half_band_px + widen) {
            widen *= 0.5;
        }
        if widen <= 0.5 {
            widen = 0.0;
        }
        let capture = if first.along_px > 0.0 {
            // As far as asked, or as the frame lets the band reach: an end that close to the
            // frame's edge is still found (a later pass checks the end's own box is in view).
            let n = [-u0[1], u0[0]];
            let hb = params.half_band_px + widen;
            let room = reach_in_frame(start, u0, n, hb, w, h);
            first.along_px.min((room - tail).max(0.0))
        } else {
            0.0
        };
        let stride = params.stride_px.max(1);
        // Every pixel is read from just before the mass per length on (the end's own box); the
        // strip behind it on every stride-th line across it.
        let dense_s = lam_a - 2.0;
        // The centreline is fitted on the pixels read densely: a wide strip's sparse lines
        // would each stand for `stride` lines, and the lattice's phase against the box would
        // move its weight along s from pass to pass. (A thin strip, stride 1, is read densely
        // throughout.)
        let line_a = if stride > 1 {
            fit_a.max(dense_s + 1.0)
        } else {
            fit_a
        };
        // Its curvature term only where the fit is longer than the strip is wide: over a
        // shorter length a strip bent at 1 % strain (radius ≥ 50 widths) departs from a line by
        // less than L²/(400 w) < 0.01 w px — nothing to fit, and a free γ makes the end's slope
        // noisy.
        let line_length = (fit_b.min(0.0) - line_a).max(0.0);
        let capture_px = lateral_capture_px(params.width_px);
        let capture_margin = if params.half_band_px - 0.5 * params.width_px <= capture_px + 1e-9 {
            (params.half_band_px - params.core_half_px).max(0.0)
        } else {
            0.0
        };
        Self {
            size: (w, h),
            fit_b,
            s0,
            lam_a,
            s_lo,
            tail,
            widen,
            capture,
            stride,
            dense_s,
            line_a,
            fit_curvature: line_length >= params.width_px,
            centred_on_edges: params.stride_px > 1
                && params.core_half_px >= EDGE_CENTRE_MIN_HALF_PX,
            capture_margin,
        }
    }

    /// Pass `iteration`'s box across the strip.
    fn band(&self, params: &DetectorOptions, iteration: u32, state: &State) -> Band {
        // The start may sit on a corner of the end face, beside the centreline: the first pass
        // uses a band 2.5 px wider so the whole cross-section is in it.
        let s_hi = self.tail + if iteration == 1 { self.capture } else { 0.0 };
        let hb = params.half_band_px + if iteration == 1 { self.widen } else { 0.0 };
        // The core holds the cross-section and the lateral miss still possible: the whole
        // band (its capture margin) at first, then the last pass's lateral move twice over —
        // beyond that, the band's margin is pure noise with a long lever arm in t.
        let core = if params.core_half_px > 0.0 {
            let tight = params.core_half_px.min(params.half_band_px);
            (tight + state.lateral_miss.min(self.capture_margin)).min(params.half_band_px)
                + (hb - params.half_band_px)
        } else {
            hb
        };
        Band {
            s_hi,
            hb,
            outer: hb + params.flank_px,
            core,
            bend: state.curv.abs() * self.s_lo * self.s_lo,
        }
    }

    /// One pass: the background, the band's sums, the new end and axis into `state`.
    fn pass(
        &self,
        img: &GrayImage,
        params: &DetectorOptions,
        iteration: u32,
        state: &mut State,
    ) -> Result<TipFit, Miss> {
        let (w, h) = self.size;
        let band = self.band(params, iteration, state);
        let (tip, u) = (state.tip, state.u);
        let n = [-u[1], u[0]];
        // The end's part of the box (the mass per length and beyond) must be in the frame; the
        // centreline fit behind it uses what is in view (a strip entering from a frame edge).
        if !end_box_in_frame(tip, u, [self.lam_a - 1.0, band.s_hi], band.hb, w, h) {
            return Err(Miss::OutOfFrame);
        }
        let (c, flank_rms) = self.background(img, &band, state).ok_or(Miss::NoStrip)?;
        let sums = self.band_sums(img, params, &band, state, &c);
        let lambda = sums.mass_lambda / params.mass_length_px;
        // The end's own noise (px): that of the mass summed past s0 over λ. The iteration
        // re-samples the band each pass, so it cannot settle much below it.
        state.end_noise_px = params.noise_sigma
            * ((self.tail + params.end_gap_px) * 2.0 * band.core).sqrt()
            / lambda.max(1e-9);
        let snr = lambda / (params.noise_sigma.max(0.5) * (2.0 * band.core).sqrt());
        if !(lambda > 0.0 && sums.line.weight() > 0.0) || snr < params.min_snr {
            return Err(Miss::NoStrip);
        }
        let line = if self.fit_curvature {
            sums.line.solve()
        } else {
            sums.line.solve_leading::<2>().map(|[a, b]| [a, b, 0.0])
        };
        let Some([alpha, beta, gamma]) = line else {
            return Err(Miss::NoStrip);
        };
        let s_end = self.s0 + sums.mass_beyond / lambda;
        let gamma_total = gamma + state.curv;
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
        state.last_shift = if self.centred_on_edges
            && iteration > 1
            && lateral_move < 0.25 * self.capture_margin
        {
            // A wide strip is centred on its edges after the iteration: its darkness
            // centroid's lateral wander (the face's texture re-sampled) does not matter while
            // well inside the band's capture; the end's position along it does.
            s_end.abs()
        } else {
            ((new_tip[0] - tip[0]).powi(2) + (new_tip[1] - tip[1]).powi(2)).sqrt()
        };
        // Cross-section variance about the fitted parabola: Σw(t − f)² = Σwt² − cᵀ(Σw t s^k).
        let var_t = sums.line.residual_ss(&[alpha, beta, gamma]) / sums.line.weight();
        state.tip = new_tip;
        // In the frame of the new end and tangent the parabola is t = γ s² again.
        state.curv = gamma_total;
        state.u = [ux / un, uy / un];
        state.lateral_miss = 2.0 * (t_end.abs() + slope.abs() * params.fit_length_px) + 0.5;
        let fit = TipFit {
            x_px: new_tip[0],
            y_px: new_tip[1],
            axis: state.u,
            mass_per_px: lambda,
            background: c[0],
            flank_rms,
            width_px: (12.0 * var_t.max(0.0)).sqrt(),
            iterations: iteration,
            curvature_per_px: gamma_total,
            snr,
        };
        state.fit = Some(fit);
        Ok(fit)
    }

    /// Pass 1: the background surface (1, s, t, st, s²) on the flanks, and the flanks' RMS
    /// about it; `None` when it is not determined.
    fn background(&self, img: &GrayImage, band: &Band, state: &State) -> Option<([f64; 5], f64)> {
        let (w, h) = self.size;
        let raw = img.as_raw().as_slice();
        let curv = state.curv;
        let mut eq = NormalEquations::<5>::new();
        for_each_in_rect(
            state.tip,
            state.u,
            [self.s_lo, band.s_hi],
            band.outer + band.bend,
            (w, h, self.stride, self.dense_s),
            |k, s, t, kw| {
                let t = t - curv * s * s;
                if t.abs() <= band.hb || t.abs() > band.outer {
                    return;
                }
                eq.add([1.0, s, t, s * t, s * s], f64::from(raw[k]), kw);
            },
        );
        let c = eq.solve()?;
        let flank_rms = (eq.residual_ss(&c) / (eq.weight() - 5.0).max(1.0)).sqrt();
        Some((c, flank_rms))
    }

    /// Pass 2: darkness in the band: the centreline parabola's normal equations, the mass of
    /// the stretch for λ and the mass past s0.
    fn band_sums(
        &self,
        img: &GrayImage,
        params: &DetectorOptions,
        band: &Band,
        state: &State,
        c: &[f64; 5],
    ) -> BandSums {
        let (w, h) = self.size;
        let raw = img.as_raw().as_slice();
        let (pol, curv, u) = (params.polarity.sign(), state.curv, state.u);
        let half = 0.5 * (u[0].abs() + u[1].abs());
        let mut sums = BandSums {
            line: NormalEquations::new(),
            mass_lambda: 0.0,
            mass_beyond: 0.0,
        };
        for_each_in_rect(
            state.tip,
            u,
            [self.s_lo, band.s_hi],
            band.hb + band.bend,
            (w, h, self.stride, self.dense_s),
            |k, s, t, kw| {
                let t = t - curv * s * s;
                if t.abs() > band.core {
                    return;
                }
                let v = f64::from(raw[k]);
                let bg = c[0] + c[1] * s + c[2] * t + c[3] * s * t + c[4] * s * s;
                let dark = pol * (bg - v);
                let wgt = kw * dark;
                // The fit's ends cut across the strip at sub-pixel positions (a pixel weighs
                // what of it lies inside): a hard cut of a wide strip in a tilted frame keeps
                // one row more on one side than the other, a bias of a pixel across.
                let inside = ramp(s, self.line_a, half) - ramp(s, self.fit_b, half);
                if inside > 0.0 {
                    sums.line.add([1.0, s, s * s], t, wgt * inside);
                }
                let beyond = ramp(s, self.s0, half);
                sums.mass_beyond += wgt * beyond;
                sums.mass_lambda += wgt * (ramp(s, self.lam_a, half) - beyond);
            },
        );
        sums
    }
}

/// The sums of one pass over the band.
#[derive(Debug, Clone, Copy)]
struct BandSums {
    /// The centreline t = α + βs + γs², weighted by darkness.
    line: NormalEquations<3>,
    /// The darkness over the stretch for the mass per length.
    mass_lambda: f64,
    /// The darkness past s0.
    mass_beyond: f64,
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
