//! A wide strip's centre between its two edges.

use image::GrayImage;

use super::rect::for_each_in_rect;
use super::refine::FACE_TILT_RAD;
use super::{DetectorOptions, TipFit};
use crate::lsq::NormalEquations;

/// Half-width of the core (px) from which the tip is placed between the strip's edges rather
/// than at its darkness-weighted centre: a strip 6 px wide or more.
pub(super) const EDGE_CENTRE_MIN_HALF_PX: f64 = 3.5;

/// The offset (px, along the normal) of the middle between the strip's two edges from the
/// fit's centreline, and the mean s of the pixels read: the cross-section profile over `s_range` (following the fitted
/// curvature) in 1 px bins, a line through its flanks as background, and the outermost
/// half-maximum crossings each side, interpolated.
fn edge_offset(
    img: &GrayImage,
    params: &DetectorOptions,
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
    let mut flank = NormalEquations::<2>::new();
    for b in 0..nb {
        if count[b] == 0.0 {
            continue;
        }
        let t = sum_t[b] / count[b];
        if t.abs() <= params.half_band_px {
            continue;
        }
        flank.add([1.0, t], sum_v[b] / count[b], 1.0);
    }
    let [[n, st], [_, stt]] = flank.matrix();
    if n < 2.0 || (n * stt - st * st).abs() < 1e-9 {
        return None;
    }
    let [level, slope] = flank.solve()?;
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

/// A strip wide enough to have edges of its own ([`EDGE_CENTRE_MIN_HALF_PX`]): `fit` moved to
/// the middle of its edges, which a highlight or a reflection inside it does not move (the
/// darkness-weighted centreline does); a narrower strip's `fit` as it is.
pub(super) fn centre_on_edges(
    img: &GrayImage,
    params: &DetectorOptions,
    mut fit: TipFit,
) -> TipFit {
    // A strip wide enough to have edges of its own: the tip is the middle of its edges, which
    // a highlight or a reflection inside it does not move (the darkness-weighted centreline
    // does).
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
    fit
}
