//! The per-frame renderer: blurred coverage of the strip, clamp and bubble, compositing over
//! the precomputed background, flicker, noise and quantisation.

use image::GrayImage;

use super::noise::{Xoshiro, Ziggurat, hash3, unit_from_hash, value_noise};
use super::profile::{EdgeProfile, TAIL_SIGMAS, psf_cell_weight, reach_px};
use super::scene::Scene;
use crate::Result;

mod draw;
mod strip;
mod zone;

use strip::Layer;
use zone::{zone_grow_px, zone_subcells};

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
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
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

impl Renderer {
    /// Precomputes the background (texture × vignetting), the blurred edge profile and every
    /// per-frame buffer of `scene` (valid: it was built).
    ///
    /// # Errors
    /// None today.
    pub fn new(scene: Scene) -> Result<Self> {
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
            let side = (2.0 * (b.radius_px() + reach)).ceil() as usize + 3;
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
                Some((x_px - c[0]).hypot(y_px - c[1]) <= b.radius_px() + OCCLUSION_MARGIN_PX)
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
