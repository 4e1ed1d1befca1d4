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
//!      [`DetectorOptions::fit_length_px`] before the end — the edge centre, so the strip's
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
//!    ([`DetectorOptions::for_strip`]); a strip 6 px wide or more is then centred between its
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
//! use ipmc_vision::detect::{find_extreme_edge, refine_tip, DetectorOptions, Window};
//!
//! // A dark vertical bar 3 px wide (x in 18.5..21.5) ending at y = 30.5 on a bright background.
//! let img = GrayImage::from_fn(40, 48, |x, y| {
//!     image::Luma([if (19..=21).contains(&x) && y <= 30 { 40 } else { 200 }])
//! });
//! let outward = [0.0, 1.0]; // the strip hangs down: its free end points to +y
//! let params = DetectorOptions::default();
//! let (cx, cy) = find_extreme_edge(&img, Window::full(&img), 40, outward)
//!     .expect("an edge");
//! let fit = refine_tip(&img, &params, [cx as f64, cy as f64], outward).expect("a tip");
//! assert!((fit.x_px - 20.0).abs() < 0.01 && (fit.y_px - 30.5).abs() < 0.01);
//! ```

mod checks;
mod detector;
mod edge_centre;
mod edges;
mod fit;
mod options;
mod rect;
mod refine;
#[cfg(test)]
mod tests;

pub use crate::pixels::{Polarity, Window};
pub use detector::{COARSE_MIN_WIDTH_PX, Detector, coarse_factor};
pub use edges::{edge_axis, find_extreme_edge, find_extreme_edges};
pub use fit::{Miss, TipFit};
pub use options::{
    DetectorOptions, DetectorOptionsBuilder, LATERAL_CAPTURE_FRAC, lateral_capture_px,
};
pub use refine::{Capture, refine_tip, refine_tip_from};
