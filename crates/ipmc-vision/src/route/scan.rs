//! The evidence scan of whole frames in tiles, and its peak.

use image::GrayImage;

use crate::detect::Window;
use crate::evidence::{EvidenceMap, EvidenceOptions};

/// Most evidence cells computed at once by [`scan_in_tiles`] (≈ 2 MB of buffers).
const SCAN_TILE_CELLS: usize = 1 << 18;

/// The evidence over `window` in bands of rows (so its buffers stay at [`SCAN_TILE_CELLS`]
/// whatever the frame's size): its noise σ — 1.4826 × the median absolute deviation of its
/// cells, most of which are background, sampled to about 20000 — and the largest evidence of
/// each polarity on the pixels the strip swept ([`peak_evidence`]).
pub(super) fn scan_in_tiles(
    map: &mut EvidenceMap,
    frame: &GrayImage,
    window: Window,
    params: &EvidenceOptions,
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
pub(super) fn peak_evidence(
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

pub(super) fn grow_window(w: Window, by: f64, width: u32, height: u32) -> Window {
    let b = by.ceil() as u32;
    Window {
        x0: w.x0.saturating_sub(b),
        y0: w.y0.saturating_sub(b),
        x1: (w.x1 + b).min(width),
        y1: (w.y1 + b).min(height),
    }
}
