//! The strip's geometry in one frame, and the coverage layers it is drawn into.

use super::super::coverage::{Local, halfplane_coverage, slab_coverage};
use super::super::profile::EdgeProfile;

/// The per-frame constants of the strip's coverage.
#[derive(Debug, Clone, Copy)]
pub(super) struct StripFrame {
    pub(super) kappa: f64,
    pub(super) clamp: [f64; 2],
    pub(super) axis: [f64; 2],
    pub(super) normal: [f64; 2],
    pub(super) mm_per_px: f64,
    pub(super) px_per_mm: f64,
    pub(super) length_mm: f64,
    pub(super) half_thickness_px: f64,
    pub(super) reach_px: f64,
    /// The end faces at s = 0 and s = L: a point on each (image px) and its unit normal
    /// pointing into the strip.
    pub(super) faces: [([f64; 2], [f64; 2]); 2],
    pub(super) face_closed_form: bool,
}

/// What the body pass found for a run of pixels along a row.
pub(super) enum Run {
    /// Every pixel is fully inside the strip, away from its end faces.
    Inside,
    /// Every pixel is outside it, beyond the reach of its edges.
    Outside,
    /// Neither: pixel by pixel.
    Mixed,
}

/// What the body pass found at a pixel.
pub(super) enum Body {
    /// The pixel's value.
    Value(f64),
    /// Near a corner of an end face: left to the quadrature.
    EndZone,
}

impl StripFrame {
    /// Strip-local (axial, lateral) in mm of the image point (x, y).
    #[inline(always)]
    pub(super) fn local_mm(&self, x: f64, y: f64) -> (f64, f64) {
        let dx = (x - self.clamp[0]) * self.mm_per_px;
        let dy = (y - self.clamp[1]) * self.mm_per_px;
        (
            dx * self.axis[0] + dy * self.axis[1],
            dx * self.normal[0] + dy * self.normal[1],
        )
    }

    /// Unit normal of the long edges in the image at tangent angle ψ: −sin ψ·a + cos ψ·n.
    /// The end faces' normal is the tangent, whose components are these swapped.
    #[inline(always)]
    pub(super) fn edge_normal(&self, p: &Local) -> (f64, f64) {
        let (sin_psi, cos_psi) = p.tangent_angle();
        (
            -sin_psi * self.axis[0] + cos_psi * self.normal[0],
            -sin_psi * self.axis[1] + cos_psi * self.normal[1],
        )
    }

    /// The pixel at (x, y) away from the end faces' corners: the response to the two long
    /// edges, or to one end face.
    ///
    /// Over a pixel and its blur footprint the long edges are straight to ≤ 0.003 px for
    /// every reachable curvature at the default scale, so the response is the profile of the
    /// slab between the tangents at the foot point; the end faces are straight cuts, so a
    /// pixel that sees one of them and neither long edge is the profile of that half-plane.
    /// Pixels within reach of a corner are [`Body::EndZone`].
    #[inline]
    pub(super) fn body(&self, x: f64, y: f64, profile: &EdgeProfile) -> Body {
        let (a, l) = self.local_mm(x, y);
        let p = Local::new(self.kappa, a, l);
        let t_px = p.t_mm * self.px_per_mm;
        let side_px = self.half_thickness_px - t_px.abs();
        if side_px <= -self.reach_px {
            return Body::Value(0.0);
        }
        let s_mm = p.arc_mm(self.kappa, a);
        // Distance to the end faces at this offset: arc lengths scale by 1 − κt off the
        // centreline.
        let stretch_px = (1.0 - self.kappa * p.t_mm) * self.px_per_mm;
        let d_end = (self.length_mm - s_mm) * stretch_px;
        let d_start = s_mm * stretch_px;
        if d_end <= -self.reach_px || d_start <= -self.reach_px {
            return Body::Value(0.0);
        }
        if d_end < self.reach_px || d_start < self.reach_px {
            if side_px < self.reach_px || !self.face_closed_form {
                return Body::EndZone;
            }
            // Within reach of a face but of no long edge (the middle of a wide face): the
            // footprint sees one straight edge, the face, whose response is the profile.
            let (q, e) = self.faces[usize::from(d_end < d_start)];
            let d = (x - q[0]) * e[0] + (y - q[1]) * e[1];
            return Body::Value(profile.coverage(d, e[0], e[1]));
        }
        if side_px >= self.reach_px {
            return Body::Value(1.0);
        }
        let (nx, ny) = self.edge_normal(&p);
        Body::Value(profile.slab(t_px, self.half_thickness_px, nx, ny))
    }

    /// Classifies the pixels within `radius_px` of (x, y) along the row from (x, y) alone.
    ///
    /// The pixel tests of [`StripFrame::body`] are on `h/2 − |t|`, which is 1-Lipschitz in
    /// image px (`t` is the distance from the centreline's circle), and on the end distances
    /// `(L − s)(1 − κt)` and `s(1 − κt)`, whose gradients are at most `√(1 + (κs')²)` px per px
    /// (s' the arc from the face): `lipschitz` bounds that over the row spans. A run passes
    /// only when every pixel in it gives the same answer as alone, so the image is the same
    /// bit for bit.
    #[inline]
    pub(super) fn run(&self, x: f64, y: f64, radius_px: f64, lipschitz: f64) -> Run {
        let (a, l) = self.local_mm(x, y);
        let p = Local::new(self.kappa, a, l);
        let side_px = self.half_thickness_px - (p.t_mm * self.px_per_mm).abs();
        if side_px <= -self.reach_px - radius_px {
            return Run::Outside;
        }
        let s_mm = p.arc_mm(self.kappa, a);
        let stretch_px = (1.0 - self.kappa * p.t_mm) * self.px_per_mm;
        let d_end = (self.length_mm - s_mm) * stretch_px;
        let d_start = s_mm * stretch_px;
        let end_radius_px = radius_px * lipschitz;
        if d_end.min(d_start) <= -self.reach_px - end_radius_px {
            return Run::Outside;
        }
        if side_px >= self.reach_px + radius_px
            && d_end.min(d_start) >= self.reach_px + end_radius_px
        {
            return Run::Inside;
        }
        Run::Mixed
    }

    /// Exact area fraction of the strip in the square cell of side `size` centred at (x, y):
    /// the slab's area times the end faces' (a product exact unless a corner is inside).
    #[inline]
    pub(super) fn cell(&self, x: f64, y: f64, size: f64) -> f64 {
        let (a, l) = self.local_mm(x, y);
        let p = Local::new(self.kappa, a, l);
        let t_px = p.t_mm * self.px_per_mm;
        let side_px = self.half_thickness_px - t_px.abs();
        if side_px <= -size {
            return 0.0;
        }
        let s_mm = p.arc_mm(self.kappa, a);
        let stretch_px = (1.0 - self.kappa * p.t_mm) * self.px_per_mm;
        let d_end = (self.length_mm - s_mm) * stretch_px;
        let d_start = s_mm * stretch_px;
        if d_end <= -size || d_start <= -size {
            return 0.0;
        }
        if side_px >= size && d_end >= size && d_start >= size {
            return 1.0;
        }
        let (nx, ny) = self.edge_normal(&p);
        slab_coverage(t_px, self.half_thickness_px, nx, ny, size)
            * halfplane_coverage(d_end, ny, nx, size)
            * halfplane_coverage(d_start, ny, nx, size)
    }
}

/// A coverage layer: coverage `cov` and emitted level `val` (level × coverage) over a box of
/// the image, with per-row spans of content.
#[derive(Debug, Clone, Default)]
pub(super) struct Layer {
    /// Image position of the box's first column and row.
    pub(super) x0: i64,
    pub(super) y0: i64,
    pub(super) w: usize,
    pub(super) h: usize,
    pub(super) cov: Vec<f32>,
    pub(super) val: Vec<f32>,
    /// Per box row, the local columns holding content; empty as (0, 0).
    pub(super) spans: Vec<(usize, usize)>,
    pub(super) active: bool,
}

impl Layer {
    pub(super) fn with_capacity(n_pixels: usize, n_rows: usize) -> Self {
        Self {
            cov: Vec::with_capacity(n_pixels),
            val: Vec::with_capacity(n_pixels),
            spans: Vec::with_capacity(n_rows),
            ..Self::default()
        }
    }

    /// Starts a frame with content in image columns `[x0, x1)` and rows `[y0, y1)`.
    pub(super) fn begin(&mut self, x0: i64, x1: i64, y0: i64, y1: i64) {
        self.x0 = x0;
        self.y0 = y0;
        self.w = (x1 - x0) as usize;
        self.h = (y1 - y0) as usize;
        let n = self.w * self.h;
        for buf in [&mut self.cov, &mut self.val] {
            buf.clear();
            buf.resize(n, 0.0);
        }
        self.spans.clear();
        self.spans.resize(self.h, (0, 0));
        self.active = true;
    }

    /// Index of image pixel (x, y), which must lie in the box.
    #[inline(always)]
    pub(super) fn index(&self, x: i64, y: i64) -> usize {
        (y - self.y0) as usize * self.w + (x - self.x0) as usize
    }

    /// The layer on image row `y`: first image column, and the coverage and value slices of
    /// its span.
    #[inline]
    pub(super) fn row(&self, y: usize) -> Option<(usize, &[f32], &[f32])> {
        if !self.active {
            return None;
        }
        let ly = usize::try_from(y as i64 - self.y0)
            .ok()
            .filter(|&l| l < self.h)?;
        let (a, b) = self.spans[ly];
        if a >= b {
            return None;
        }
        let base = ly * self.w;
        Some((
            (self.x0 + a as i64) as usize,
            &self.cov[base + a..base + b],
            &self.val[base + a..base + b],
        ))
    }
}
