//! Robust statistics of frames: noise σ, median, percentiles.

use image::GrayImage;

/// Noise σ (grey levels) of a frame: 1.4826 × the median |I(x+1) − I(x)| / √2 (robust to the
/// strip and to smooth texture).
pub(super) fn noise_sigma(f: &GrayImage) -> f64 {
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

pub(super) fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The value below which fraction `q` of the histogram's mass lies.
pub(super) fn percentile(hist: &[u64; 256], q: f64) -> f64 {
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
