//! The per-frame renderer: blurred coverage of the strip, clamp and bubble, compositing over
//! the precomputed background, flicker, noise and quantisation.

use image::GrayImage;

use super::coverage::{Local, halfplane_coverage, slab_coverage};
use super::noise::{Xoshiro, Ziggurat, hash3, unit_from_hash, value_noise};
use super::profile::{EdgeProfile, TAIL_SIGMAS, psf_cell_weight, reach_px};
use super::scene::Scene;
use crate::Result;

/// The occlusion test enlarges the bubble by this much (px).
const OCCLUSION_MARGIN_PX: f64 = 3.0;

/// Longest spacing of the centreline samples that bound the strip's rows (px).
const OUTLINE_STEP_PX: f64 = 2.0;

/// Most centreline samples used to bound the strip's rows.
const MAX_OUTLINE_POINTS: usize = 4096;

/// Pixels per run of the body pass on wide strips (see `StripFrame::run`).
const RUN_PX: i64 = 16;

/// Random streams of [`hash3`]: independent per purpose.
const STREAM_NOISE: u64 = 1;
const STREAM_FLICKER: u64 = 2;

/// The ground truth of one rendered frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthTip {
    /// Image x of the centreline's end (s = L), px (pixel centres at integers).
    pub x_px: f64,
    /// Image y of the centreline's end, px (y down).
    pub y_px: f64,
    /// The tip's lateral displacement the frame was drawn for (mm).
    pub lateral_mm: f64,
    /// Whether the bubble, enlarged by 3 px, covers the tip.
    pub occluded: bool,
}

/// Renders frames of a [`Scene`]; holds the precomputed background, edge-profile table and
/// reusable buffers, so [`Renderer::render_into`] does not allocate (once `out` has the
/// scene's size).
///
/// Frames depend only on (scene, frame index, tip displacement): they can be rendered in any
/// order, or in parallel by cloning the renderer.
#[derive(Debug, Clone)]
pub struct Renderer {
    scene: Scene,
    width: usize,
    height: usize,
    /// Rest axis and +lateral unit vectors in the image.
    axis: [f64; 2],
    normal: [f64; 2],
    /// (background level + texture) × lighting gain, row-major.
    background: Vec<f32>,
    /// Lighting gain (vignetting × illumination gradient), row-major.
    gain: Vec<f32>,
    /// A pixel's (blurred) response to a straight edge.
    profile: EdgeProfile,
    /// Distance from an edge beyond which a pixel does not see it (px).
    reach_px: f64,
    /// Weights of the sub-cells at and around a pixel for the end-face quadrature: `n` per
    /// pixel, over the pixel and `zone_margin_px` pixels each side.
    cell_weights: Vec<f64>,
    zone_margin_px: usize,
    /// Sub-cells per pixel side in the end-face zones.
    zone_subcells: usize,
    /// Sub-cell coverages and their row sums of the end-face quadrature.
    zone_cells: Vec<f64>,
    zone_rows: Vec<f64>,
    /// The current frame's quadrature zones around the end faces' corners: pixel boxes
    /// `(x_lo, x_hi, y_lo, y_hi)`.
    zone_boxes: Vec<(f64, f64, f64, f64)>,
    /// Whether pixels that see an end face but no long edge take the face's closed form
    /// (tests compare against quadrature over the whole face).
    face_closed_form: bool,
    /// Whether the body pass may classify wide strips run by run (tests compare against
    /// pixel by pixel).
    body_runs: bool,
    strip_layer: Layer,
    bubble_layer: Layer,
    /// Per image row: the columns the strip and clamp may touch, `[start, end)`.
    row_spans: Vec<(i64, i64)>,
    /// Centreline samples in image px, and how many to take.
    outline: Vec<[f64; 2]>,
    outline_points: usize,
    levels: Vec<f32>,
    ziggurat: Ziggurat,
}

/// The per-frame constants of the strip's coverage.
#[derive(Debug, Clone, Copy)]
struct StripFrame {
    kappa: f64,
    clamp: [f64; 2],
    axis: [f64; 2],
    normal: [f64; 2],
    mm_per_px: f64,
    px_per_mm: f64,
    length_mm: f64,
    half_thickness_px: f64,
    reach_px: f64,
    /// The end faces at s = 0 and s = L: a point on each (image px) and its unit normal
    /// pointing into the strip.
    faces: [([f64; 2], [f64; 2]); 2],
    face_closed_form: bool,
}

/// What the body pass found for a run of pixels along a row.
enum Run {
    /// Every pixel is fully inside the strip, away from its end faces.
    Inside,
    /// Every pixel is outside it, beyond the reach of its edges.
    Outside,
    /// Neither: pixel by pixel.
    Mixed,
}

/// What the body pass found at a pixel.
enum Body {
    /// The pixel's value.
    Value(f64),
    /// Near a corner of an end face: left to the quadrature.
    EndZone,
}

impl StripFrame {
    /// Strip-local (axial, lateral) in mm of the image point (x, y).
    #[inline(always)]
    fn local_mm(&self, x: f64, y: f64) -> (f64, f64) {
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
    fn edge_normal(&self, p: &Local) -> (f64, f64) {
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
    fn body(&self, x: f64, y: f64, profile: &EdgeProfile) -> Body {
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
    fn run(&self, x: f64, y: f64, radius_px: f64, lipschitz: f64) -> Run {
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
    fn cell(&self, x: f64, y: f64, size: f64) -> f64 {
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
struct Layer {
    /// Image position of the box's first column and row.
    x0: i64,
    y0: i64,
    w: usize,
    h: usize,
    cov: Vec<f32>,
    val: Vec<f32>,
    /// Per box row, the local columns holding content; empty as (0, 0).
    spans: Vec<(usize, usize)>,
    active: bool,
}

impl Layer {
    fn with_capacity(n_pixels: usize, n_rows: usize) -> Self {
        Self {
            cov: Vec::with_capacity(n_pixels),
            val: Vec::with_capacity(n_pixels),
            spans: Vec::with_capacity(n_rows),
            ..Self::default()
        }
    }

    /// Starts a frame with content in image columns `[x0, x1)` and rows `[y0, y1)`.
    fn begin(&mut self, x0: i64, x1: i64, y0: i64, y1: i64) {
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
    fn index(&self, x: i64, y: i64) -> usize {
        (y - self.y0) as usize * self.w + (x - self.x0) as usize
    }

    /// The layer on image row `y`: first image column, and the coverage and value slices of
    /// its span.
    #[inline]
    fn row(&self, y: usize) -> Option<(usize, &[f32], &[f32])> {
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

impl Renderer {
    /// Validates `scene` and precomputes the background (texture × vignetting), the blurred
    /// edge profile and every per-frame buffer.
    ///
    /// # Errors
    /// As [`Scene::validate`].
    pub fn new(scene: Scene) -> Result<Self> {
        scene.validate()?;
        let width = scene.width_px as usize;
        let height = scene.height_px as usize;
        let (axis, normal) = scene.axes();

        let mut texture = Vec::new();
        value_noise(
            width,
            height,
            scene.texture_feature_px,
            scene.seed,
            &mut texture,
        );
        let (cx, cy) = (0.5 * (width as f64 - 1.0), 0.5 * (height as f64 - 1.0));
        let r2_corner = cx * cx + cy * cy;
        // The gradient's ±1 falls on the frame's edges (x = −½ and W − ½), not on the outer
        // pixels' centres.
        let [gx, gy] = scene.gradient;
        let (gx, gy) = (gx / (0.5 * width as f64), gy / (0.5 * height as f64));
        let mut background = Vec::with_capacity(width * height);
        let mut gains = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                let vignette = if r2_corner > 0.0 {
                    1.0 - scene.vignetting * (dx * dx + dy * dy) / r2_corner
                } else {
                    1.0
                };
                let gain = vignette * (1.0 + gx * dx + gy * dy);
                let tex = scene.texture_amplitude * f64::from(texture[y * width + x]);
                background.push(((scene.background_level + tex) * gain) as f32);
                gains.push(gain as f32);
            }
        }

        let sigma = scene.blur_sigma_px;
        let n = zone_subcells(scene.supersample, sigma);
        // The quadrature covers the pixel and its blur footprint, 0.5 + 4.5σ px each side.
        let zone_margin_px = (TAIL_SIGMAS * sigma).ceil() as usize;
        let taps = (2 * zone_margin_px + 1) * n;
        let cell = 1.0 / n as f64;
        let lo = -0.5 - zone_margin_px as f64;
        // Averaging the strip over sub-cells and the response over sub-cells each add a
        // sub-cell box (variance δ²/12) to the blur once the Gaussian is wider than a
        // sub-cell; take it out of the Gaussian so the zone matches the body's profile.
        let sigma_cells = if sigma >= cell {
            (sigma * sigma - cell * cell / 6.0).sqrt()
        } else {
            sigma * (5.0_f64 / 6.0).sqrt()
        };
        let mut cell_weights: Vec<f64> = (0..taps)
            .map(|k| {
                let a = lo + k as f64 * cell;
                psf_cell_weight(a, a + cell, sigma_cells)
            })
            .collect();
        let total: f64 = cell_weights.iter().sum();
        cell_weights.iter_mut().for_each(|w| *w /= total);

        let reach = reach_px(sigma);
        // The largest quadrature zone (see `end_zones`): a face's two corner boxes merged,
        // at most 4 growths plus the rounding on a side.
        let zone_side_px = (4.0 * zone_grow_px(reach)).ceil() as usize + 3;
        let zone_cells_side = (zone_side_px + 2 * zone_margin_px) * n;

        let n_pixels = width * height;
        let bubble_pixels = scene.bubble.map_or(0, |b| {
            let side = (2.0 * (b.radius_px + reach)).ceil() as usize + 3;
            (side * side).min(n_pixels)
        });
        let length_px = scene.geometry.length_mm() / scene.mm_per_px;
        let n_outline =
            ((length_px / OUTLINE_STEP_PX).ceil() as usize + 1).clamp(2, MAX_OUTLINE_POINTS);
        Ok(Self {
            width,
            height,
            axis,
            normal,
            background,
            gain: gains,
            profile: EdgeProfile::new(sigma),
            reach_px: reach,
            cell_weights,
            zone_margin_px,
            zone_subcells: n,
            zone_cells: Vec::with_capacity(zone_cells_side * zone_cells_side),
            zone_rows: Vec::with_capacity(zone_cells_side * zone_side_px),
            zone_boxes: Vec::with_capacity(4),
            face_closed_form: true,
            body_runs: true,
            strip_layer: Layer::with_capacity(n_pixels, height),
            // The bubble's box, not the frame: 4K frames would hold 66 MB of it otherwise.
            bubble_layer: Layer::with_capacity(bubble_pixels, height),
            row_spans: vec![(0, 0); height],
            outline: Vec::with_capacity(n_outline),
            outline_points: n_outline,
            levels: vec![0.0; width],
            ziggurat: Ziggurat::new(),
            scene,
        })
    }

    /// The scene being rendered.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The ground truth for `frame_index` and `tip_lateral_mm` without drawing: the image
    /// position of the centreline's end and whether the bubble covers it.
    ///
    /// # Errors
    /// [`Error::Plant`](crate::Error::Plant) (`InvalidParameter` naming `"tip_lateral_mm"`)
    /// if the displacement is not finite or beyond the strip's reach
    /// ([`StripGeometry::max_tip_lateral_mm`](ipmc_plant::geometry::StripGeometry::max_tip_lateral_mm)).
    pub fn truth_tip(&self, frame_index: usize, tip_lateral_mm: f64) -> Result<TruthTip> {
        let kappa = self.scene.geometry.curvature_for_tip(tip_lateral_mm)?;
        Ok(self.truth_for(frame_index, tip_lateral_mm, kappa))
    }

    fn truth_for(&self, frame_index: usize, tip_lateral_mm: f64, kappa: f64) -> TruthTip {
        let g = &self.scene.geometry;
        let [x_px, y_px] = self.scene.image_point_px(g.point_at(kappa, g.length_mm()));
        let occluded = self
            .scene
            .bubble
            .and_then(|b| {
                let c = b.centre_px(frame_index)?;
                Some((x_px - c[0]).hypot(y_px - c[1]) <= b.radius_px + OCCLUSION_MARGIN_PX)
            })
            .unwrap_or(false);
        TruthTip {
            x_px,
            y_px,
            lateral_mm: tip_lateral_mm,
            occluded,
        }
    }

    /// The whole-image lighting gain of `frame_index`: uniform in [1 − f, 1 + f] from the seed
    /// and the frame index (1 without flicker).
    pub fn flicker_gain(&self, frame_index: usize) -> f64 {
        let f = self.scene.flicker;
        if f == 0.0 {
            return 1.0;
        }
        let u = unit_from_hash(hash3(self.scene.seed, STREAM_FLICKER, frame_index as u64));
        1.0 + f * (2.0 * u - 1.0)
    }

    /// Draws frame `frame_index` with the tip displaced by `tip_lateral_mm` into `out`
    /// (reallocated only if its size differs from the scene's) and returns its ground truth.
    ///
    /// The noise and flicker depend only on the seed and `frame_index`.
    ///
    /// # Errors
    /// As [`Renderer::truth_tip`]; `out` is untouched then.
    pub fn render_into(
        &mut self,
        frame_index: usize,
        tip_lateral_mm: f64,
        out: &mut GrayImage,
    ) -> Result<TruthTip> {
        let kappa = self.scene.geometry.curvature_for_tip(tip_lateral_mm)?;
        let truth = self.truth_for(frame_index, tip_lateral_mm, kappa);
        if out.dimensions() != (self.scene.width_px, self.scene.height_px) {
            *out = GrayImage::new(self.scene.width_px, self.scene.height_px);
        }
        self.draw_strip(kappa);
        self.draw_bubble(frame_index);
        let gain = self.flicker_gain(frame_index) as f32;
        self.composite(frame_index, gain, out);
        Ok(truth)
    }

    /// [`Renderer::render_into`] into a new image.
    ///
    /// # Errors
    /// As [`Renderer::truth_tip`].
    pub fn render(
        &mut self,
        frame_index: usize,
        tip_lateral_mm: f64,
    ) -> Result<(GrayImage, TruthTip)> {
        let mut out = GrayImage::new(self.scene.width_px, self.scene.height_px);
        let truth = self.render_into(frame_index, tip_lateral_mm, &mut out)?;
        Ok((out, truth))
    }

    /// The quadrature zones for curvature κ into `zone_boxes`: pixel boxes
    /// `(x_lo, x_hi, y_lo, y_hi)` holding every pixel within reach of an end face's corner.
    ///
    /// A pixel within reach of a long edge and of a face is within √2·reach of their corner,
    /// so a box grown by √2·reach + 1 around each corner holds them all (the pixels along the
    /// middle of a wide face take the face's closed form in [`StripFrame::body`]). The zones'
    /// cost is then independent of the face's width: a box around a whole 377 px face at 45°
    /// would be ~270 × 270 px of quadrature. When a face's two corner boxes overlap (a thin
    /// strip) they are merged into the box around the face.
    fn end_zones(&mut self, frame: &StripFrame) {
        let g = &self.scene.geometry;
        let grow = zone_grow_px(self.reach_px);
        self.zone_boxes.clear();
        for s_mm in [0.0, g.length_mm()] {
            let c = self.scene.image_point_px(g.point_at(frame.kappa, s_mm));
            let psi = frame.kappa * s_mm;
            let (sp, cp) = psi.sin_cos();
            let nx = -sp * self.axis[0] + cp * self.normal[0];
            let ny = -sp * self.axis[1] + cp * self.normal[1];
            let (hx, hy) = (frame.half_thickness_px * nx, frame.half_thickness_px * ny);
            let overlap = hx.abs() < grow && hy.abs() < grow;
            if overlap || !frame.face_closed_form {
                self.zone_boxes.push((
                    c[0] - hx.abs() - grow,
                    c[0] + hx.abs() + grow,
                    c[1] - hy.abs() - grow,
                    c[1] + hy.abs() + grow,
                ));
            } else {
                for sign in [-1.0, 1.0] {
                    let (x, y) = (c[0] + sign * hx, c[1] + sign * hy);
                    self.zone_boxes
                        .push((x - grow, x + grow, y - grow, y + grow));
                }
            }
        }
    }

    /// Coverage of the strip and clamp block into the strip layer.
    fn draw_strip(&mut self, kappa: f64) {
        let g = self.scene.geometry;
        let px_per_mm = 1.0 / self.scene.mm_per_px;
        let frame = StripFrame {
            kappa,
            clamp: self.scene.clamp_px,
            axis: self.axis,
            normal: self.normal,
            mm_per_px: self.scene.mm_per_px,
            px_per_mm,
            length_mm: g.length_mm(),
            half_thickness_px: 0.5 * g.thickness_mm() * px_per_mm,
            reach_px: self.reach_px,
            faces: [(self.scene.clamp_px, self.axis), {
                let end = self.scene.image_point_px(g.point_at(kappa, g.length_mm()));
                // The tangent at s = L, cos ψ·a + sin ψ·n, reversed to point inward.
                let (sp, cp) = (kappa * g.length_mm()).sin_cos();
                let tangent = [
                    cp * self.axis[0] + sp * self.normal[0],
                    cp * self.axis[1] + sp * self.normal[1],
                ];
                (end, [-tangent[0], -tangent[1]])
            }],
            face_closed_form: self.face_closed_form,
        };
        let (w, h) = (self.width as i64, self.height as i64);
        for span in &mut self.row_spans {
            *span = (i64::MAX, i64::MIN);
        }

        // Rows and columns the strip may touch: each centreline chord's box, grown by the
        // half-thickness, the chord's sagitta, the reach and a pixel.
        let n = self.outline_points;
        self.outline.clear();
        for i in 0..n {
            let s_mm = g.length_mm() * i as f64 / (n - 1) as f64;
            self.outline
                .push(self.scene.image_point_px(g.point_at(kappa, s_mm)));
        }
        let chord_px = g.length_mm() * px_per_mm / (n - 1) as f64;
        let sagitta_px = chord_px * chord_px * kappa.abs() * self.scene.mm_per_px / 8.0;
        let margin = frame.half_thickness_px + sagitta_px + self.reach_px + 1.0;
        for pair in self.outline.windows(2) {
            let (p, q) = (pair[0], pair[1]);
            let boxed = (
                p[0].min(q[0]) - margin,
                p[0].max(q[0]) + margin,
                p[1].min(q[1]) - margin,
                p[1].max(q[1]) + margin,
            );
            add_box(&mut self.row_spans, boxed, w, h);
        }
        self.end_zones(&frame);
        for &z in &self.zone_boxes {
            add_box(&mut self.row_spans, z, w, h);
        }
        let clamp_box = self.scene.clamp.map(|c| {
            // The block's corners: axial in [−length, 0], lateral in ±width/2 (px), grown by
            // the reach.
            let (a, nn) = (self.axis, self.normal);
            let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for (ax, lat) in [
                (0.0, -0.5 * c.width_px),
                (0.0, 0.5 * c.width_px),
                (-c.length_px, -0.5 * c.width_px),
                (-c.length_px, 0.5 * c.width_px),
            ] {
                let x = self.scene.clamp_px[0] + ax * a[0] + lat * nn[0];
                let y = self.scene.clamp_px[1] + ax * a[1] + lat * nn[1];
                x_lo = x_lo.min(x);
                x_hi = x_hi.max(x);
                y_lo = y_lo.min(y);
                y_hi = y_hi.max(y);
            }
            let grow = self.reach_px + 1.0;
            (x_lo - grow, x_hi + grow, y_lo - grow, y_hi + grow)
        });
        if let Some(b) = clamp_box {
            add_box(&mut self.row_spans, b, w, h);
        }

        // The content's bounding box.
        let (mut cx0, mut cx1, mut cy0, mut cy1) = (i64::MAX, i64::MIN, i64::MAX, i64::MIN);
        for (y, &(a, b)) in self.row_spans.iter().enumerate() {
            if a < b {
                cx0 = cx0.min(a);
                cx1 = cx1.max(b);
                cy0 = cy0.min(y as i64);
                cy1 = cy1.max(y as i64 + 1);
            }
        }
        if cx0 >= cx1 {
            self.strip_layer.active = false;
            return;
        }
        let layer = &mut self.strip_layer;
        layer.begin(cx0, cx1, cy0, cy1);

        // 1. The body: the two long edges' profile, pixel by pixel — or, on a strip wide
        // enough for whole runs of a row to be inside it (or outside), run by run: a 377 px
        // strip would otherwise cost ~10 ms of per-pixel arc lengths per frame.
        let use_runs = self.body_runs && frame.half_thickness_px >= RUN_PX as f64;
        let run_radius_px = 0.5 * (RUN_PX - 1) as f64;
        // Bounds √(1 + (κs')²) with s' up to the strip's length plus the spans' margin;
        // 1 % for rounding.
        let lipschitz = 1.01 * (1.0 + kappa.abs() * (g.length_mm() + margin * frame.mm_per_px));
        for y in cy0..cy1 {
            let (a, b) = self.row_spans[y as usize];
            if a >= b {
                continue;
            }
            let ly = (y - cy0) as usize;
            layer.spans[ly] = ((a - cx0) as usize, (b - cx0) as usize);
            let mut x = a;
            while x < b {
                let end = (x + RUN_PX).min(b);
                if use_runs && end - x == RUN_PX {
                    let centre = x as f64 + run_radius_px;
                    match frame.run(centre, y as f64, run_radius_px, lipschitz) {
                        Run::Inside => {
                            let i = layer.index(x, y);
                            layer.cov[i..i + RUN_PX as usize].fill(1.0);
                            x = end;
                            continue;
                        }
                        Run::Outside => {
                            x = end;
                            continue;
                        }
                        Run::Mixed => {}
                    }
                }
                for xx in x..end {
                    if let Body::Value(c) = frame.body(xx as f64, y as f64, &self.profile) {
                        let i = layer.index(xx, y);
                        layer.cov[i] = c as f32;
                    }
                }
                x = end;
            }
        }
        // 2. Near the end faces, where two edges meet: quadrature over sub-cells.
        for &z in &self.zone_boxes {
            draw_zone(
                layer,
                &frame,
                z,
                (w, h),
                self.zone_subcells,
                self.zone_margin_px,
                &self.cell_weights,
                &mut self.zone_cells,
                &mut self.zone_rows,
            );
        }
        // 3. Levels (the highlight's sampled at the pixel centre), then the clamp block:
        // disjoint from the strip (axial < 0 against ≥ 0), so the coverages add; the product
        // of its two slabs is exact away from its corners.
        match self.scene.highlight {
            None => {
                let strip_level = self.scene.strip_level as f32;
                for (c, v) in layer.cov.iter().zip(layer.val.iter_mut()) {
                    *v = c * strip_level;
                }
            }
            Some(hl) => {
                let strip_level = self.scene.strip_level;
                let sigma_px = hl.width_frac * 2.0 * frame.half_thickness_px;
                let centre_px = hl.offset_frac * frame.half_thickness_px;
                let k = -0.5 / (sigma_px * sigma_px);
                let rise = hl.level - strip_level;
                let lw = layer.w;
                for (i, (&c, v)) in layer.cov.iter().zip(layer.val.iter_mut()).enumerate() {
                    if c <= 0.0 {
                        *v = 0.0;
                        continue;
                    }
                    let x = (layer.x0 + (i % lw) as i64) as f64;
                    let y = (layer.y0 + (i / lw) as i64) as f64;
                    let (a, l) = frame.local_mm(x, y);
                    let d = Local::new(kappa, a, l).t_mm * px_per_mm - centre_px;
                    *v = (f64::from(c) * (strip_level + rise * (k * d * d).exp())) as f32;
                }
            }
        }
        if let (Some(c), Some((x_lo, x_hi, y_lo, y_hi))) = (self.scene.clamp, clamp_box) {
            let (xa, xb) = pixel_range(x_lo, x_hi, w);
            let (ya, yb) = pixel_range(y_lo, y_hi, h);
            let level = c.level as f32;
            let (a, nn) = (self.axis, self.normal);
            for y in ya..yb {
                for x in xa..xb {
                    let dx = x as f64 - self.scene.clamp_px[0];
                    let dy = y as f64 - self.scene.clamp_px[1];
                    let along = dx * a[0] + dy * a[1];
                    let across = dx * nn[0] + dy * nn[1];
                    let cov =
                        self.profile
                            .slab(along + 0.5 * c.length_px, 0.5 * c.length_px, a[0], a[1])
                            * self.profile.slab(across, 0.5 * c.width_px, nn[0], nn[1]);
                    if cov > 0.0 {
                        let i = layer.index(x, y);
                        layer.cov[i] = (layer.cov[i] + cov as f32).min(1.0);
                        layer.val[i] += cov as f32 * level;
                    }
                }
            }
        }
    }

    /// Coverage of the bubble (rim and core) into the bubble layer.
    fn draw_bubble(&mut self, frame_index: usize) {
        self.bubble_layer.active = false;
        let Some(bubble) = self.scene.bubble else {
            return;
        };
        let Some([bx, by]) = bubble.centre_px(frame_index) else {
            return;
        };
        let reach = bubble.radius_px + self.reach_px;
        let (w, h) = (self.width as i64, self.height as i64);
        let (cx0, cx1) = pixel_range(bx - reach, bx + reach, w);
        let (cy0, cy1) = pixel_range(by - reach, by + reach, h);
        if cx0 >= cx1 || cy0 >= cy1 {
            return;
        }
        let layer = &mut self.bubble_layer;
        layer.begin(cx0, cx1, cy0, cy1);
        let (rim, core) = (bubble.rim_level, bubble.core_level);
        let inner = bubble.radius_px - bubble.rim_width_px;
        for y in cy0..cy1 {
            let ly = (y - cy0) as usize;
            layer.spans[ly] = (0, layer.w);
            for x in cx0..cx1 {
                let (dx, dy) = (x as f64 - bx, y as f64 - by);
                let rho = dx.hypot(dy);
                if rho >= reach {
                    continue;
                }
                // The circle taken straight over the pixel's footprint (its curvature moves
                // the blurred rim by ~σ²/2R, 0.01 px: the bubble is a distractor, not measured).
                let (ex, ey) = if rho > 1e-9 {
                    (dx / rho, dy / rho)
                } else {
                    (1.0, 0.0)
                };
                let disc = self.profile.coverage(bubble.radius_px - rho, ex, ey);
                let inside = self.profile.coverage(inner - rho, ex, ey);
                let i = layer.index(x, y);
                layer.cov[i] = disc as f32;
                layer.val[i] = (rim * (disc - inside) + core * inside) as f32;
            }
        }
    }

    /// Background, layers, flicker, noise and quantisation, row by row.
    fn composite(&mut self, frame_index: usize, gain: f32, out: &mut GrayImage) {
        let width = self.width;
        let sigma = self.scene.noise_sigma as f32;
        let mut rng = Xoshiro::new(hash3(self.scene.seed, STREAM_NOISE, frame_index as u64));
        let zig = &self.ziggurat;
        let buf: &mut [u8] = out;
        for (y, out_row) in buf.chunks_exact_mut(width).enumerate() {
            let levels = &mut self.levels;
            levels.copy_from_slice(&self.background[y * width..(y + 1) * width]);
            let vig = &self.gain[y * width..(y + 1) * width];
            // Strip and clamp, then the bubble in front ("over" what is behind it):
            // L = L(1 − c) + g·(level × c).
            for layer in [&self.strip_layer, &self.bubble_layer] {
                if let Some((x0, cov, val)) = layer.row(y) {
                    let (lv, vg) = (&mut levels[x0..x0 + cov.len()], &vig[x0..x0 + cov.len()]);
                    for (((l, &g), &c), &v) in lv.iter_mut().zip(vg).zip(cov).zip(val) {
                        *l = *l * (1.0 - c) + g * v;
                    }
                }
            }
            // `as u8` saturates to 0..=255: adding ½ then truncating rounds half up.
            if sigma > 0.0 {
                let mut pairs = out_row.chunks_exact_mut(2);
                let mut level_pairs = levels.chunks_exact(2);
                for (o, l) in (&mut pairs).zip(&mut level_pairs) {
                    let bits = rng.next_u64();
                    let z0 = zig.sample(bits as u32, &mut rng);
                    let z1 = zig.sample((bits >> 32) as u32, &mut rng);
                    o[0] = (l[0] * gain + sigma * z0 + 0.5) as u8;
                    o[1] = (l[1] * gain + sigma * z1 + 0.5) as u8;
                }
                for (o, &l) in pairs
                    .into_remainder()
                    .iter_mut()
                    .zip(level_pairs.remainder())
                {
                    let z = zig.sample(rng.next_u64() as u32, &mut rng);
                    *o = (l * gain + sigma * z + 0.5) as u8;
                }
            } else {
                for (o, &l) in out_row.iter_mut().zip(levels.iter()) {
                    *o = (l * gain + 0.5) as u8;
                }
            }
        }
    }

    /// Lets pixels that see an end face but no long edge take the face's closed form (the
    /// default), or integrates every pixel near a face by quadrature in one box around it.
    #[cfg(test)]
    pub(crate) fn set_face_closed_form(&mut self, on: bool) {
        self.face_closed_form = on;
    }

    /// Lets the body pass classify wide strips run by run (the default), or not.
    #[cfg(test)]
    pub(crate) fn set_body_runs(&mut self, on: bool) {
        self.body_runs = on;
    }

    /// The noiseless level (before flicker, noise and quantisation) of every pixel of the
    /// last drawn frame; for tests.
    #[cfg(test)]
    pub(crate) fn levels_of_last_frame(&self) -> Vec<f32> {
        let width = self.width;
        let mut all = Vec::with_capacity(width * self.height);
        for y in 0..self.height {
            let mut levels = self.background[y * width..(y + 1) * width].to_vec();
            let vig = &self.gain[y * width..(y + 1) * width];
            for layer in [&self.strip_layer, &self.bubble_layer] {
                if let Some((x0, cov, val)) = layer.row(y) {
                    for (k, (&c, &v)) in cov.iter().zip(val).enumerate() {
                        let x = x0 + k;
                        levels[x] = levels[x] * (1.0 - c) + vig[x] * v;
                    }
                }
            }
            all.extend_from_slice(&levels);
        }
        all
    }
}

/// The pixels of an end-face zone `(x_lo, x_hi, y_lo, y_hi)`: each is the integral of the
/// strip against the pixel's response (its square convolved with the blur), by quadrature
/// over sub-cells of side 1/n whose exact areas come from [`StripFrame::cell`] and whose
/// weights are the exact integrals of the response over them. Separable: rows of sub-cells
/// first, then columns. Overwrites the body pass there.
#[allow(clippy::too_many_arguments)]
fn draw_zone(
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
fn zone_grow_px(reach_px: f64) -> f64 {
    std::f64::consts::SQRT_2 * reach_px + 1.0
}

/// Sub-cells per pixel side in the end-face zones: the scene's `supersample`, raised so that
/// a sub-cell is no wider than the blur's σ (up to 16) — the quadrature's sub-cell blur is
/// then removed exactly to second order.
fn zone_subcells(supersample: u32, sigma_px: f64) -> usize {
    let n = supersample as usize;
    if sigma_px > 0.0 {
        n.max((1.0 / sigma_px).ceil().min(16.0) as usize)
    } else {
        n
    }
}

/// The pixels `[start, end)` (clipped to `[0, n)`) whose centres lie in `[lo − 1, hi + 1]`
/// at least: every pixel a shape inside `[lo, hi]` can touch.
fn pixel_range(lo: f64, hi: f64, n: i64) -> (i64, i64) {
    let n_f = n as f64;
    // `clamp` before `as`: huge or negative values saturate inside the image.
    let a = lo.floor().clamp(0.0, n_f) as i64;
    let b = (hi.ceil() + 1.0).clamp(0.0, n_f) as i64;
    (a, b)
}

/// Adds the box (x_lo, x_hi, y_lo, y_hi) in image px to the per-row column spans, clipped to
/// the image.
fn add_box(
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
