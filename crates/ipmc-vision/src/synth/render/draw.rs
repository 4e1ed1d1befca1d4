//! Drawing one frame's strip, end faces and bubble into their layers.

use super::super::coverage::Local;
use super::super::scene::ClampBlock;

use super::RUN_PX;
use super::Renderer;
use super::strip::{Body, Run, StripFrame};
use super::zone::{add_box, draw_zone, pixel_range, zone_grow_px};

impl Renderer {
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
    pub(super) fn draw_strip(&mut self, kappa: f64) {
        let frame = self.strip_frame(kappa);
        let margin = self.outline_spans(&frame);
        self.end_zones(&frame);
        let (w, h) = (self.width as i64, self.height as i64);
        for &z in &self.zone_boxes {
            add_box(&mut self.row_spans, z, w, h);
        }
        let clamp_box = self.clamp_box();
        if let Some(b) = clamp_box {
            add_box(&mut self.row_spans, b, w, h);
        }
        let Some(content) = self.content_box() else {
            self.strip_layer.active = false;
            return;
        };
        let (cx0, cx1, cy0, cy1) = content;
        self.strip_layer.begin(cx0, cx1, cy0, cy1);
        self.draw_body(&frame, content, margin);
        // 2. Near the end faces, where two edges meet: quadrature over sub-cells.
        for &z in &self.zone_boxes {
            draw_zone(
                &mut self.strip_layer,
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
        self.strip_levels(&frame);
        if let (Some(c), Some(b)) = (self.scene.clamp, clamp_box) {
            self.draw_clamp(c, b);
        }
    }

    /// The strip's frame for curvature κ: its sizes in pixels and its two end faces.
    fn strip_frame(&self, kappa: f64) -> StripFrame {
        let g = self.scene.geometry;
        let px_per_mm = 1.0 / self.scene.mm_per_px;
        StripFrame {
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
        }
    }

    /// Resets the row spans to the rows and columns the strip's body may touch: each
    /// centreline chord's box, grown by the half-thickness, the chord's sagitta, the reach and
    /// a pixel. Returns that margin (px).
    fn outline_spans(&mut self, frame: &StripFrame) -> f64 {
        let g = self.scene.geometry;
        let kappa = frame.kappa;
        let (w, h) = (self.width as i64, self.height as i64);
        for span in &mut self.row_spans {
            *span = (i64::MAX, i64::MIN);
        }
        let n = self.outline_points;
        self.outline.clear();
        for i in 0..n {
            let s_mm = g.length_mm() * i as f64 / (n - 1) as f64;
            self.outline
                .push(self.scene.image_point_px(g.point_at(kappa, s_mm)));
        }
        let chord_px = g.length_mm() * frame.px_per_mm / (n - 1) as f64;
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
        margin
    }

    /// The clamp block's pixel box `(x_lo, x_hi, y_lo, y_hi)`, grown by the reach, if there is
    /// a block.
    fn clamp_box(&self) -> Option<(f64, f64, f64, f64)> {
        self.scene.clamp.map(|c| {
            // The block's corners: axial in [−length, 0], lateral in ±width/2 (px), grown by
            // the reach.
            let (a, nn) = (self.axis, self.normal);
            let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for (ax, lat) in [
                (0.0, -0.5 * c.width_px()),
                (0.0, 0.5 * c.width_px()),
                (-c.length_px(), -0.5 * c.width_px()),
                (-c.length_px(), 0.5 * c.width_px()),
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
        })
    }

    /// The row spans' bounding box `(x0, x1, y0, y1)` (end-exclusive), or `None` when every
    /// span is empty.
    fn content_box(&self) -> Option<(i64, i64, i64, i64)> {
        let (mut cx0, mut cx1, mut cy0, mut cy1) = (i64::MAX, i64::MIN, i64::MAX, i64::MIN);
        for (y, &(a, b)) in self.row_spans.iter().enumerate() {
            if a < b {
                cx0 = cx0.min(a);
                cx1 = cx1.max(b);
                cy0 = cy0.min(y as i64);
                cy1 = cy1.max(y as i64 + 1);
            }
        }
        (cx0 < cx1).then_some((cx0, cx1, cy0, cy1))
    }

    /// The body (step 1): the two long edges' profile, pixel by pixel — or, on a strip wide
    /// enough for whole runs of a row to be inside it (or outside), run by run: a 377 px strip
    /// would otherwise cost ~10 ms of per-pixel arc lengths per frame. `margin` is the spans'
    /// (px).
    fn draw_body(&mut self, frame: &StripFrame, content: (i64, i64, i64, i64), margin: f64) {
        let (cx0, _, cy0, cy1) = content;
        let kappa = frame.kappa;
        let layer = &mut self.strip_layer;
        let use_runs = self.body_runs && frame.half_thickness_px >= RUN_PX as f64;
        let run_radius_px = 0.5 * (RUN_PX - 1) as f64;
        // Bounds √(1 + (κs')²) with s' up to the strip's length plus the spans' margin;
        // 1 % for rounding.
        let lipschitz = 1.01 * (1.0 + kappa.abs() * (frame.length_mm + margin * frame.mm_per_px));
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
    }

    /// The strip layer's values from its coverage: the strip's level, or with a highlight the
    /// stripe's level sampled at each pixel's centre.
    fn strip_levels(&mut self, frame: &StripFrame) {
        let layer = &mut self.strip_layer;
        match self.scene.highlight {
            None => {
                let strip_level = self.scene.strip_level as f32;
                for (c, v) in layer.cov.iter().zip(layer.val.iter_mut()) {
                    *v = c * strip_level;
                }
            }
            Some(hl) => {
                let strip_level = self.scene.strip_level;
                let sigma_px = hl.width_frac() * 2.0 * frame.half_thickness_px;
                let centre_px = hl.offset_frac() * frame.half_thickness_px;
                let k = -0.5 / (sigma_px * sigma_px);
                let rise = hl.level() - strip_level;
                let lw = layer.w;
                for (i, (&c, v)) in layer.cov.iter().zip(layer.val.iter_mut()).enumerate() {
                    if c <= 0.0 {
                        *v = 0.0;
                        continue;
                    }
                    let x = (layer.x0 + (i % lw) as i64) as f64;
                    let y = (layer.y0 + (i / lw) as i64) as f64;
                    let (a, l) = frame.local_mm(x, y);
                    let d = Local::new(frame.kappa, a, l).t_mm * frame.px_per_mm - centre_px;
                    *v = (f64::from(c) * (strip_level + rise * (k * d * d).exp())) as f32;
                }
            }
        }
    }

    /// The clamp block `c` added into the strip layer over its pixel box `(x_lo, x_hi, y_lo,
    /// y_hi)`.
    fn draw_clamp(&mut self, c: ClampBlock, (x_lo, x_hi, y_lo, y_hi): (f64, f64, f64, f64)) {
        let (w, h) = (self.width as i64, self.height as i64);
        let layer = &mut self.strip_layer;
        let (xa, xb) = pixel_range(x_lo, x_hi, w);
        let (ya, yb) = pixel_range(y_lo, y_hi, h);
        let level = c.level() as f32;
        let (a, nn) = (self.axis, self.normal);
        for y in ya..yb {
            for x in xa..xb {
                let dx = x as f64 - self.scene.clamp_px[0];
                let dy = y as f64 - self.scene.clamp_px[1];
                let along = dx * a[0] + dy * a[1];
                let across = dx * nn[0] + dy * nn[1];
                let cov =
                    self.profile
                        .slab(along + 0.5 * c.length_px(), 0.5 * c.length_px(), a[0], a[1])
                        * self.profile.slab(across, 0.5 * c.width_px(), nn[0], nn[1]);
                if cov > 0.0 {
                    let i = layer.index(x, y);
                    layer.cov[i] = (layer.cov[i] + cov as f32).min(1.0);
                    layer.val[i] += cov as f32 * level;
                }
            }
        }
    }

    /// Coverage of the bubble (rim and core) into the bubble layer.
    pub(super) fn draw_bubble(&mut self, frame_index: usize) {
        self.bubble_layer.active = false;
        let Some(bubble) = self.scene.bubble else {
            return;
        };
        let Some([bx, by]) = bubble.centre_px(frame_index) else {
            return;
        };
        let reach = bubble.radius_px() + self.reach_px;
        let (w, h) = (self.width as i64, self.height as i64);
        let (cx0, cx1) = pixel_range(bx - reach, bx + reach, w);
        let (cy0, cy1) = pixel_range(by - reach, by + reach, h);
        if cx0 >= cx1 || cy0 >= cy1 {
            return;
        }
        let layer = &mut self.bubble_layer;
        layer.begin(cx0, cx1, cy0, cy1);
        let (rim, core) = (bubble.rim_level(), bubble.core_level());
        let inner = bubble.radius_px() - bubble.rim_width_px();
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
                let disc = self.profile.coverage(bubble.radius_px() - rho, ex, ey);
                let inside = self.profile.coverage(inner - rho, ex, ey);
                let i = layer.index(x, y);
                layer.cov[i] = disc as f32;
                layer.val[i] = (rim * (disc - inside) + core * inside) as f32;
            }
        }
    }
}
