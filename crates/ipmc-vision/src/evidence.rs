//! Detection evidence integrated over the strip's cross-section: where in a window the strip
//! is, even when no single pixel's gradient stands out of the noise.
//!
//! A per-pixel gradient threshold needs the strip's contrast to exceed ~6 noise σ *per pixel*;
//! a strip of contrast C and width w px carries C·w of darkness per pixel of length, which a
//! filter summing over its cross-section sees at C·w/σ. [`EvidenceMap`] computes a
//! centre-surround box filter on a grid of cells:
//!
//! ```text
//! D(cell) = polarity · (mean over the surround box − mean over the centre box)
//! ```
//!
//! with a centre box of side `box_px` (about the strip's width) and a surround three times as
//! wide, so smooth illumination (vignetting, gradients, texture much larger than the strip)
//! cancels and a strip inside the centre box gives `C·w/box·(1 − box/surround)`. The grid's
//! stride is half the box, so the work is one pass over the window's pixels (summing cells)
//! plus a few operations per cell: it scales with the strip's size in pixels.
//!
//! [`EvidenceMap::candidates`] then gives, for up to `out.len()` separate structures, the
//! centre of the most outward evidence (the end face's middle, not a corner), most outward
//! first; the sub-pixel end comes from [`crate::detect::refine_tip`].
//!
//! ```
//! use image::GrayImage;
//! use ipmc_vision::detect::{Polarity, Window};
//! use ipmc_vision::evidence::{EvidenceMap, EvidenceOptions};
//!
//! // A dark bar 3 px wide, contrast 20 (well below a per-pixel gradient threshold at σ = 5),
//! // ending at y = 30 on a flat background.
//! let img = GrayImage::from_fn(64, 64, |x, y| {
//!     image::Luma([if (30..33).contains(&x) && y <= 30 { 160 } else { 180 }])
//! });
//! let params = EvidenceOptions::builder()
//!     .box_px(4)
//!     .threshold(4.0)
//!     .polarity(Polarity::Dark)
//!     .build()?;
//! let mut map = EvidenceMap::new();
//! map.compute(&img, Window::full(&img), &params);
//! let mut out = [[0.0; 2]; 4];
//! let n = map.candidates([0.0, 1.0], 12.0, &mut out);
//! assert!(n >= 1);
//! assert!((out[0][0] - 31.0).abs() < 2.5 && (out[0][1] - 30.0).abs() < 3.0, "{:?}", out[0]);
//! # Ok::<(), ipmc_vision::Error>(())
//! ```

use image::GrayImage;

use crate::moments::Moments;
use crate::pixels::{Polarity, Window};

/// Settings of the evidence filter; the route learner derives them from the footage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvidenceOptions {
    /// Side of the centre box (px), ≥ 2; rounded down to an even number of pixels (two grid
    /// cells). About the strip's width: a box much smaller misses its middle, much larger
    /// only coarsens the grid.
    pub(crate) box_px: u32,
    /// Least evidence D (grey levels) of a cell that counts as strip.
    pub(crate) threshold: f64,
    /// Strip darker or brighter than the background.
    pub(crate) polarity: Polarity,
}

impl Default for EvidenceOptions {
    /// A 4 px box, threshold 20 grey levels, a dark strip (the detector's defaults).
    fn default() -> Self {
        Self {
            box_px: 4,
            threshold: 20.0,
            polarity: Polarity::Dark,
        }
    }
}

impl EvidenceOptions {
    /// A builder from the defaults ([`EvidenceOptions::default`]).
    pub fn builder() -> EvidenceOptionsBuilder {
        EvidenceOptionsBuilder {
            inner: Self::default(),
        }
    }

    /// A builder starting from these settings (e.g. [`DetectorOptions::for_strip`](crate::detect::DetectorOptions::for_strip)'s), to
    /// change some of them.
    pub fn to_builder(&self) -> EvidenceOptionsBuilder {
        EvidenceOptionsBuilder { inner: *self }
    }

    /// Side of the centre box (px), ≥ 2; rounded down to an even number of pixels (two grid
    /// cells). About the strip's width: a box much smaller misses its middle, much larger
    /// only coarsens the grid.
    pub fn box_px(&self) -> u32 {
        self.box_px
    }

    /// Least evidence D (grey levels) of a cell that counts as strip.
    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    /// Strip darker or brighter than the background.
    pub fn polarity(&self) -> Polarity {
        self.polarity
    }
}

/// Builds a [`EvidenceOptions`]: starts from the defaults, one setter per setting, every setting
/// checked once by [`EvidenceOptionsBuilder::build`].
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub struct EvidenceOptionsBuilder {
    inner: EvidenceOptions,
}

impl EvidenceOptionsBuilder {
    /// Sets [`EvidenceOptions::box_px`].
    pub fn box_px(mut self, value: u32) -> Self {
        self.inner.box_px = value;
        self
    }

    /// Sets [`EvidenceOptions::threshold`].
    pub fn threshold(mut self, value: f64) -> Self {
        self.inner.threshold = value;
        self
    }

    /// Sets [`EvidenceOptions::polarity`].
    pub fn polarity(mut self, value: Polarity) -> Self {
        self.inner.polarity = value;
        self
    }

    /// The settings, checked.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) naming the first setting out of
    /// its range.
    pub fn build(self) -> crate::Result<EvidenceOptions> {
        self.inner.check()?;
        Ok(self.inner)
    }
}

impl EvidenceOptions {
    /// Checks every setting.
    pub(crate) fn check(&self) -> crate::Result<()> {
        ipmc_plant::InvalidParameter::check(
            "box_px",
            f64::from(self.box_px),
            "at least 2 px",
            |v| v >= 2.0,
        )?;
        ipmc_plant::InvalidParameter::check(
            "threshold",
            self.threshold,
            "a finite value >= 0",
            |v| v >= 0.0,
        )?;
        Ok(())
    }
}

impl EvidenceOptions {
    /// Grid stride (px): half the centre box, at least 1.
    pub fn cell_px(&self) -> u32 {
        (self.box_px / 2).max(1)
    }

    /// The filter's noise σ (grey levels) for pixel noise `sigma` (independent pixels): the
    /// centre mean's variance minus the part it shares with the surround.
    pub fn noise_of(&self, sigma: f64) -> f64 {
        let b = f64::from(2 * self.cell_px());
        let s = 3.0 * b;
        sigma * (1.0 / (b * b) - 1.0 / (s * s)).sqrt()
    }
}

/// Reusable buffers for the evidence over a window (allocated as the window first needs, then
/// reused: no allocation per frame at a steady window size).
#[derive(Debug, Clone, Default)]
pub struct EvidenceMap {
    /// One row of cell sums, `gw`.
    row: Vec<u32>,
    /// Integral image of the cell sums, `(gw + 1) × (gh + 1)`, modulo 2³².
    integral: Vec<u32>,
    /// The evidence per cell, `gw × gh`.
    value: Vec<f32>,
    gw: usize,
    gh: usize,
    /// Image position of cell (0, 0)'s first pixel, and the cell side (px).
    x0: u32,
    y0: u32,
    cell: u32,
    threshold: f32,
    /// Scratch list of end cells (projection, column, row).
    ends: Vec<(f64, u32, u32)>,
}

impl EvidenceMap {
    /// Empty buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// Computes the evidence over `window` of `img` (cells wholly inside the window).
    pub fn compute(&mut self, img: &GrayImage, window: Window, params: &EvidenceOptions) {
        let cell = params.cell_px();
        let (w, h) = img.dimensions();
        let x1 = window.x1.min(w);
        let y1 = window.y1.min(h);
        let gw = (x1.saturating_sub(window.x0) / cell) as usize;
        let gh = (y1.saturating_sub(window.y0) / cell) as usize;
        self.gw = gw;
        self.gh = gh;
        self.x0 = window.x0;
        self.y0 = window.y0;
        self.cell = cell;
        self.threshold = params.threshold as f32;
        let n = gw * gh;
        self.value.clear();
        self.value.resize(n, 0.0);
        if n == 0 {
            return;
        }
        // The integral image over the cells, a row of cells at a time: each image row of the
        // window adds its runs of `cell` pixels to one row of cell sums. It is kept modulo 2³²
        // (wrapping): a box's sum, far below 2³², comes out exact from the wrapped corners, at
        // half the memory of 64-bit sums for any frame size.
        let raw = img.as_raw().as_slice();
        let stride = w as usize;
        let c = cell as usize;
        let iw = gw + 1;
        self.integral.clear();
        self.integral.resize(iw * (gh + 1), 0);
        self.row.clear();
        self.row.resize(gw, 0);
        for gy in 0..gh {
            self.row.fill(0);
            for dy in 0..c {
                let y = window.y0 as usize + gy * c + dy;
                let start = y * stride + window.x0 as usize;
                let line = &raw[start..start + gw * c];
                for (sum, run) in self.row.iter_mut().zip(line.chunks_exact(c)) {
                    *sum += run.iter().map(|&v| u32::from(v)).sum::<u32>();
                }
            }
            let mut acc = 0u32;
            for gx in 0..gw {
                acc = acc.wrapping_add(self.row[gx]);
                self.integral[(gy + 1) * iw + gx + 1] =
                    self.integral[gy * iw + gx + 1].wrapping_add(acc);
            }
        }
        // Centre box: 2×2 cells; surround: 6×6 cells centred on it (clipped to the window).
        let pol = params.polarity.sign() as f32;
        let px_per_cell = (c * c) as f64;
        let box_sum = |ax: usize, ay: usize, bx: usize, by: usize| -> u32 {
            self.integral[by * iw + bx]
                .wrapping_add(self.integral[ay * iw + ax])
                .wrapping_sub(self.integral[ay * iw + bx])
                .wrapping_sub(self.integral[by * iw + ax])
        };
        for gy in 0..gh.saturating_sub(1) {
            for gx in 0..gw.saturating_sub(1) {
                let centre = box_sum(gx, gy, gx + 2, gy + 2) as f64 / (4.0 * px_per_cell);
                let (sx0, sy0) = (gx.saturating_sub(2), gy.saturating_sub(2));
                let (sx1, sy1) = ((gx + 4).min(gw), (gy + 4).min(gh));
                let area = ((sx1 - sx0) * (sy1 - sy0)) as f64 * px_per_cell;
                let surround = box_sum(sx0, sy0, sx1, sy1) as f64 / area;
                // The value belongs to the centre box's middle: stored at its top-left cell.
                self.value[gy * gw + gx] = pol * (surround - centre) as f32;
            }
        }
    }

    /// Image position (px) of the middle of the centre box stored at cell (gx, gy).
    fn position(&self, gx: usize, gy: usize) -> [f64; 2] {
        let c = f64::from(self.cell);
        [
            f64::from(self.x0) + (gx as f64 + 1.0) * c - 0.5,
            f64::from(self.y0) + (gy as f64 + 1.0) * c - 0.5,
        ]
    }

    /// Whether the cell's evidence passes the threshold and a neighbour's does too (a strip
    /// is a run of cells; an isolated noise cell is not).
    fn is_strip(&self, gx: usize, gy: usize) -> bool {
        let t = self.threshold;
        if self.value[gy * self.gw + gx] <= t {
            return false;
        }
        let (w, h) = (self.gw.saturating_sub(1), self.gh.saturating_sub(1));
        for dy in -1i64..=1 {
            for dx in -1i64..=1 {
                if dx == 0 && dy == 0 {
                    continue;
                }
                let (nx, ny) = (gx as i64 + dx, gy as i64 + dy);
                if nx >= 0
                    && ny >= 0
                    && (nx as usize) < w
                    && (ny as usize) < h
                    && self.value[ny as usize * self.gw + nx as usize] > t
                {
                    return true;
                }
            }
        }
        false
    }

    /// The evidence (grey levels) at cell (gx, gy); for tests and overlays.
    pub fn value_at(&self, gx: usize, gy: usize) -> Option<f32> {
        (gx + 1 < self.gw && gy + 1 < self.gh).then(|| self.value[gy * self.gw + gx])
    }

    /// Image position (px) of cell (0, 0)'s first pixel, and the cell side (px), of the last
    /// computation.
    pub fn origin(&self) -> (u32, u32, u32) {
        (self.x0, self.y0, self.cell)
    }

    /// Grid size in cells (columns, rows) of the last computation.
    pub fn grid(&self) -> (usize, usize) {
        (self.gw, self.gh)
    }

    /// Evidence values of every cell of the last computation (row-major; the last row and
    /// column hold no box and are 0).
    pub fn values(&self) -> &[f32] {
        &self.value
    }

    /// The ends of the strip evidence along `outward`: up to `out.len()` image positions (px),
    /// most outward first; returns how many.
    ///
    /// An end is a strip cell with no strip cell within two cells of it farther out — a local
    /// extreme of the projection, so a bubble beside the tip does not hide it — and ends within
    /// `face_px` of a more outward one are the same end face. An end's position is the mean of
    /// the strip cells within one cell of its projection and `face_px` of it: the middle of a
    /// wide end face, not a corner.
    pub fn candidates(&mut self, outward: [f64; 2], face_px: f64, out: &mut [[f64; 2]]) -> usize {
        const MAX: usize = 16;
        let k_max = out.len().min(MAX);
        if k_max == 0 || self.gw < 2 || self.gh < 2 {
            return 0;
        }
        let (gw, gh) = (self.gw - 1, self.gh - 1);
        let proj_of = |m: &Self, gx: usize, gy: usize| -> f64 {
            let p = m.position(gx, gy);
            outward[0] * p[0] + outward[1] * p[1]
        };
        // Local extremes among the strip cells.
        let mut ends = std::mem::take(&mut self.ends);
        ends.clear();
        for gy in 0..gh {
            for gx in 0..gw {
                if self.value[gy * self.gw + gx] <= self.threshold || !self.is_strip(gx, gy) {
                    continue;
                }
                let proj = proj_of(self, gx, gy);
                let mut extreme = true;
                'around: for ny in gy.saturating_sub(2)..(gy + 3).min(gh) {
                    for nx in gx.saturating_sub(2)..(gx + 3).min(gw) {
                        if (nx, ny) != (gx, gy)
                            && self.value[ny * self.gw + nx] > self.threshold
                            && proj_of(self, nx, ny) > proj + 1e-9
                            && self.is_strip(nx, ny)
                        {
                            extreme = false;
                            break 'around;
                        }
                    }
                }
                if extreme {
                    ends.push((proj, gx as u32, gy as u32));
                }
            }
        }
        ends.sort_unstable_by(|a, b| b.0.total_cmp(&a.0));
        let face2 = face_px * face_px;
        let mut count = 0usize;
        let mut accepted = [(0.0f64, [0.0f64; 2]); MAX];
        for &(proj, gx, gy) in &ends {
            let p = self.position(gx as usize, gy as usize);
            let same_face = accepted[..count]
                .iter()
                .any(|(_, q)| (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) <= face2);
            if same_face {
                continue;
            }
            accepted[count] = (proj, p);
            count += 1;
            if count == k_max {
                break;
            }
        }
        self.ends = ends;
        // The middle of each end face: the mean of the outermost cells within half a face of
        // the end, re-centred a few times (a corner cell walks to the face's middle; a bubble
        // beside the end stays out).
        let c = f64::from(self.cell);
        let half = (0.5 * face_px).max(c);
        for (slot, &(proj, p0)) in out.iter_mut().zip(accepted[..count].iter()) {
            let mut p = p0;
            for _ in 0..4 {
                let r = (half / c).ceil() as i64 + 1;
                let (cx, cy) = (
                    ((p[0] + 0.5 - f64::from(self.x0)) / c - 1.0).round() as i64,
                    ((p[1] + 0.5 - f64::from(self.y0)) / c - 1.0).round() as i64,
                );
                let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
                for gy in (cy - r).max(0)..=(cy + r).min(gh as i64 - 1) {
                    for gx in (cx - r).max(0)..=(cx + r).min(gw as i64 - 1) {
                        let (gx, gy) = (gx as usize, gy as usize);
                        if !self.is_strip(gx, gy) {
                            continue;
                        }
                        let q = self.position(gx, gy);
                        let pq = outward[0] * q[0] + outward[1] * q[1];
                        if pq >= proj - c
                            && (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) <= half * half
                        {
                            sx += q[0];
                            sy += q[1];
                            n += 1.0;
                        }
                    }
                }
                if n == 0.0 {
                    break;
                }
                let next = [sx / n, sy / n];
                let moved = (next[0] - p[0]).hypot(next[1] - p[1]);
                p = next;
                if moved < 0.5 * c {
                    break;
                }
            }
            *slot = p;
        }
        count
    }

    /// The strip's direction near `p` (px): the principal axis of the strip cells within
    /// `radius_px`, signed along `outward`; `None` with fewer than 3 cells or no clear axis.
    pub fn axis_near(&self, p: [f64; 2], radius_px: f64, outward: [f64; 2]) -> Option<[f64; 2]> {
        if self.gw < 2 || self.gh < 2 {
            return None;
        }
        let c = f64::from(self.cell);
        let r = (radius_px / c).ceil() as i64 + 1;
        let (cx, cy) = (
            ((p[0] + 0.5 - f64::from(self.x0)) / c - 1.0).round() as i64,
            ((p[1] + 0.5 - f64::from(self.y0)) / c - 1.0).round() as i64,
        );
        let mut m = Moments::default();
        for gy in (cy - r).max(0)..=(cy + r).min(self.gh as i64 - 2) {
            for gx in (cx - r).max(0)..=(cx + r).min(self.gw as i64 - 2) {
                let (gx, gy) = (gx as usize, gy as usize);
                if self.value[gy * self.gw + gx] <= self.threshold {
                    continue;
                }
                let q = self.position(gx, gy);
                let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
                if dx * dx + dy * dy > radius_px * radius_px {
                    continue;
                }
                m.add(dx, dy);
            }
        }
        (m.count() >= 3.0).then(|| m.major_axis_along(outward))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic Gaussian-ish noise (sum of uniforms) for tests.
    fn noisy(img: &mut GrayImage, sigma: f64, seed: u64) {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for p in img.pixels_mut() {
            let z: f64 = (0..12).map(|_| next()).sum::<f64>() - 6.0;
            p.0[0] = (f64::from(p.0[0]) + sigma * z).round().clamp(0.0, 255.0) as u8;
        }
    }

    #[test]
    fn finds_a_low_contrast_strip_end_at_4_sigma() {
        // Contrast 20 at σ = 5: a per-pixel 6σ gradient threshold sees nothing.
        for seed in 0..5 {
            let mut img = GrayImage::from_fn(120, 100, |x, y| {
                image::Luma([if (58..61).contains(&x) && y <= 60 {
                    160
                } else {
                    180
                }])
            });
            noisy(&mut img, 5.0, seed);
            let p = EvidenceOptions {
                box_px: 4,
                threshold: 0.0,
                polarity: Polarity::Dark,
            };
            let params = EvidenceOptions {
                threshold: 5.0 * p.noise_of(5.0),
                ..p
            };
            let mut map = EvidenceMap::new();
            map.compute(&img, Window::full(&img), &params);
            let mut out = [[0.0; 2]; 4];
            let n = map.candidates([0.0, 1.0], 12.0, &mut out);
            assert!(n >= 1, "seed {seed}");
            assert!(
                (out[0][0] - 59.0).abs() < 3.0 && (out[0][1] - 60.0).abs() < 4.0,
                "seed {seed}: {:?}",
                out[0]
            );
            let axis = map.axis_near(out[0], 16.0, [0.0, 1.0]).expect("axis");
            assert!(axis[1] > 0.95, "{axis:?}");
        }
    }

    #[test]
    fn flat_noise_gives_no_candidate_and_polarity_picks_the_strip() {
        let mut img = GrayImage::from_pixel(96, 96, image::Luma([128]));
        noisy(&mut img, 4.0, 7);
        let p = EvidenceOptions {
            box_px: 4,
            threshold: 5.0
                * EvidenceOptions {
                    box_px: 4,
                    threshold: 0.0,
                    polarity: Polarity::Dark,
                }
                .noise_of(4.0),
            polarity: Polarity::Dark,
        };
        let mut map = EvidenceMap::new();
        map.compute(&img, Window::full(&img), &p);
        let mut out = [[0.0; 2]; 4];
        assert_eq!(map.candidates([0.0, 1.0], 12.0, &mut out), 0);
        let bright = GrayImage::from_fn(96, 96, |x, y| {
            image::Luma([if (40..44).contains(&x) && y < 50 {
                220
            } else {
                100
            }])
        });
        // In the wrong polarity only the background around the strip responds (its surround
        // holds the bright strip), never the strip itself; the refinement finds no mass there.
        map.compute(&bright, Window::full(&bright), &p);
        let n = map.candidates([0.0, 1.0], 4.0, &mut out);
        let on_strip = |q: &[f64; 2]| (40.0..=43.0).contains(&q[0]) && q[1] < 49.5;
        assert!(!out[..n].iter().any(on_strip), "{out:?}");
        let p = EvidenceOptions {
            polarity: Polarity::Bright,
            ..p
        };
        map.compute(&bright, Window::full(&bright), &p);
        assert_eq!(map.candidates([0.0, 1.0], 12.0, &mut out), 1);
        assert!((out[0][0] - 41.5).abs() < 1.5, "{:?}", out[0]);
    }

    #[test]
    fn wide_end_face_gives_its_middle() {
        // A 60 px wide strip entering from the top, ending at y = 70: the candidate is the
        // middle of the end face, not a corner.
        let img = GrayImage::from_fn(200, 160, |x, y| {
            image::Luma([if (70..130).contains(&x) && y <= 70 {
                50
            } else {
                200
            }])
        });
        let params = EvidenceOptions {
            box_px: 40,
            threshold: 20.0,
            polarity: Polarity::Dark,
        };
        let mut map = EvidenceMap::new();
        map.compute(&img, Window::full(&img), &params);
        let mut out = [[0.0; 2]; 2];
        let n = map.candidates([0.0, 1.0], 150.0, &mut out);
        assert_eq!(n, 1);
        assert!((out[0][0] - 99.5).abs() < 12.0, "{:?}", out[0]);
        assert!((out[0][1] - 70.0).abs() < 25.0, "{:?}", out[0]);
    }
}
