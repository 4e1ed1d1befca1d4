//! The quadrature of an end face's zone, and the boxes and pixel ranges it covers.

use super::strip::{Layer, StripFrame};

/// The pixels of an end-face zone `(x_lo, x_hi, y_lo, y_hi)`: each is the integral of the
/// strip against the pixel's response (its square convolved with the blur), by quadrature
/// over sub-cells of side 1/n whose exact areas come from [`StripFrame::cell`] and whose
/// weights are the exact integrals of the response over them. Separable: rows of sub-cells
/// first, then columns. Overwrites the body pass there.
#[allow(clippy::too_many_arguments)]
pub(super) fn draw_zone(
    layer: &mut Layer,
    frame: &StripFrame,
    (x_lo, x_hi, y_lo, y_hi): (f64, f64, f64, f64),
    (w, h): (i64, i64),
    n: usize,
    margin: usize,
    weights: &[f64],
    cells: &mut Vec<f64>,
    rows: &mut Vec<f64>,
) {
    let (zx0, zx1) = pixel_range(x_lo, x_hi, w);
    let (zy0, zy1) = pixel_range(y_lo, y_hi, h);
    if zx0 >= zx1 || zy0 >= zy1 {
        return;
    }
    let (zw, zh) = ((zx1 - zx0) as usize, (zy1 - zy0) as usize);
    let (mx, my) = ((zw + 2 * margin) * n, (zh + 2 * margin) * n);
    let size = 1.0 / n as f64;
    // Sub-cell (i, j) spans [gx + i/n, gx + (i+1)/n], gx the left edge of the first pixel's
    // footprint.
    let gx = zx0 as f64 - 0.5 - margin as f64;
    let gy = zy0 as f64 - 0.5 - margin as f64;
    cells.clear();
    for j in 0..my {
        let cy = gy + (j as f64 + 0.5) * size;
        for i in 0..mx {
            cells.push(frame.cell(gx + (i as f64 + 0.5) * size, cy, size));
        }
    }
    rows.clear();
    for j in 0..my {
        let row = &cells[j * mx..(j + 1) * mx];
        for px in 0..zw {
            let taps = &row[px * n..px * n + weights.len()];
            rows.push(taps.iter().zip(weights).map(|(c, w)| c * w).sum());
        }
    }
    for py in 0..zh {
        for px in 0..zw {
            let value: f64 = weights
                .iter()
                .enumerate()
                .map(|(k, wk)| wk * rows[(py * n + k) * zw + px])
                .sum();
            let (x, y) = (zx0 + px as i64, zy0 + py as i64);
            let i = layer.index(x, y);
            layer.cov[i] = value.clamp(0.0, 1.0) as f32;
        }
    }
}

/// How far an end-face zone extends beyond the face's segment (px): √2·reach (the reach
/// measured along either image axis at any angle) plus a pixel.
pub(super) fn zone_grow_px(reach_px: f64) -> f64 {
    std::f64::consts::SQRT_2 * reach_px + 1.0
}

/// Sub-cells per pixel side in the end-face zones: the scene's `supersample`, raised so that
/// a sub-cell is no wider than the blur's σ (up to 16) — the quadrature's sub-cell blur is
/// then removed exactly to second order.
pub(super) fn zone_subcells(supersample: u32, sigma_px: f64) -> usize {
    let n = supersample as usize;
    if sigma_px > 0.0 {
        n.max((1.0 / sigma_px).ceil().min(16.0) as usize)
    } else {
        n
    }
}

/// The pixels `[start, end)` (clipped to `[0, n)`) whose centres lie in `[lo − 1, hi + 1]`
/// at least: every pixel a shape inside `[lo, hi]` can touch.
pub(super) fn pixel_range(lo: f64, hi: f64, n: i64) -> (i64, i64) {
    let n_f = n as f64;
    // `clamp` before `as`: huge or negative values saturate inside the image.
    let a = lo.floor().clamp(0.0, n_f) as i64;
    let b = (hi.ceil() + 1.0).clamp(0.0, n_f) as i64;
    (a, b)
}

/// Adds the box (x_lo, x_hi, y_lo, y_hi) in image px to the per-row column spans, clipped to
/// the image.
pub(super) fn add_box(
    spans: &mut [(i64, i64)],
    (x_lo, x_hi, y_lo, y_hi): (f64, f64, f64, f64),
    w: i64,
    h: i64,
) {
    if !(x_lo.is_finite() && x_hi.is_finite() && y_lo.is_finite() && y_hi.is_finite()) {
        return;
    }
    let (xa, xb) = pixel_range(x_lo, x_hi, w);
    let (ya, yb) = pixel_range(y_lo, y_hi, h);
    if xa >= xb || ya >= yb {
        return;
    }
    for span in &mut spans[ya as usize..yb as usize] {
        span.0 = span.0.min(xa);
        span.1 = span.1.max(xb);
    }
}
