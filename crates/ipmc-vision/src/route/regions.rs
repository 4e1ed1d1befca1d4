//! A learnt route: its search regions, their size and how they cover the path.

use crate::detect::{DetectorOptions, TipFit, Window};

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
    pub(super) width: u32,
    pub(super) height: u32,
    pub(super) outward: [f64; 2],
    pub(super) swept: Window,
    pub(super) path: Vec<[f64; 2]>,
    pub(super) regions: Vec<Region>,
    pub(super) spacing_px: f64,
    pub(super) params: DetectorOptions,
    pub(super) learnt_frames: usize,
    pub(super) step_px: f64,
    pub(super) typical_snr: f64,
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
    pub fn params(&self) -> &DetectorOptions {
        &self.params
    }

    /// The free end's step between consecutive learning frames (px, 90th percentile): the
    /// motion the tracker expects per frame.
    pub fn step_px(&self) -> f64 {
        self.step_px
    }

    /// How far `p` (px) lies from the learnt path along [`Route::outward`] (px), where the path
    /// spans `p`'s lateral position; `None` beyond its ends (the route extends there).
    pub fn off_path_px(&self, p: [f64; 2]) -> Option<f64> {
        let lat = self.lateral();
        let out = self.outward;
        let key = |q: [f64; 2]| q[0] * lat[0] + q[1] * lat[1];
        let k = key(p);
        let i = self.path.partition_point(|q| key(*q) < k);
        if i == 0 || i >= self.path.len() {
            return None;
        }
        let (a, b) = (self.path[i - 1], self.path[i]);
        let (ka, kb) = (key(a), key(b));
        let f = if kb > ka { (k - ka) / (kb - ka) } else { 0.5 };
        let q = [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])];
        Some(((p[0] - q[0]) * out[0] + (p[1] - q[1]) * out[1]).abs())
    }

    /// The strip's usual [`TipFit::snr`] while learning (median).
    pub fn typical_snr(&self) -> f64 {
        self.typical_snr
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

/// The side of a search region (px) for the measured strip: twice the refinement's box across
/// the end (band and flanks) or four evidence boxes, plus twice the largest step between
/// consecutive detections while learning (at least 12 px): the tracker adds the neighbouring
/// region the strip moves into, so a region need only hold the end and one step of motion.
pub(super) fn region_for(params: &DetectorOptions, fits: &[TipFit]) -> f64 {
    let across = 2.0 * (params.half_band_px + params.flank_px);
    let step = step_of(fits);
    (2.0 * across).max(4.0 * f64::from(params.evidence.box_px)) + (2.0 * step).max(12.0)
}

/// The free end's step between consecutive detections (px), 90th percentile: one frame's
/// motion (a step across missed frames is not, hence not the largest).
pub(super) fn step_of(fits: &[TipFit]) -> f64 {
    // A high quantile, not the largest: a step across missed frames is not one frame's motion.
    let mut steps: Vec<f64> = fits
        .windows(2)
        .map(|p| (p[1].x_px - p[0].x_px).hypot(p[1].y_px - p[0].y_px))
        .collect();
    if steps.is_empty() {
        0.0
    } else {
        let k = (steps.len() * 9 / 10).min(steps.len() - 1);
        *steps.select_nth_unstable_by(k, f64::total_cmp).1
    }
}
/// The free end's path: detections sorted along `lateral`, averaged in 2 px bins.
pub(super) fn path_of(fits: &[TipFit], lateral: [f64; 2]) -> Vec<[f64; 2]> {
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
pub(super) fn cover(path: &[[f64; 2]], spacing: f64, size: f64) -> Vec<Region> {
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
