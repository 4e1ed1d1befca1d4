//! # Synthetic camera footage of a bending IPMC strip, with exact ground truth
//!
//! Test and demo frames for the tip tracker, and the camera of the camera-in-the-loop
//! simulation. The main types:
//!
//! - [`Scene`]: the camera's view — image size and scale, where the strip is clamped and how it
//!   hangs (any direction, the clamp in the frame or far outside it), grey levels of either
//!   polarity, a specular [`Highlight`] along the strip, clamp block, vignetting, an
//!   illumination gradient, background texture, blur, noise, and the hard-mode disturbances
//!   ([`Scene::hard`]: flicker, a [`Bubble`], dropped frames, a [`Jump`]).
//!   [`Scene::microscope`] is the view through a 10× microscope (1920×1080 at 0.53 µm/px,
//!   only the end of a 377 px thick strip in view, entering from the top edge);
//!   [`SceneBuilder::rest_tip_px`] lays out any such view.
//! - [`Renderer`]: precomputes the background once, then [`Renderer::render_into`] draws a
//!   frame for a tip displacement (mm) into a reused [`GrayImage`] and returns its
//!   [`TruthTip`], without allocating (≈ 1.2 ms per 640×480 frame in release, one thread).
//! - [`SequenceOptions`], [`simulate_sequence`], [`render_sequence`]: the plant driven at 1 kHz,
//!   filmed at 60 fps, frame by frame through a callback; [`write_truth_csv`] and
//!   [`read_truth_csv`] for the ground truth (`frame,t_s,tip_x_px,tip_y_px,lateral_mm,occluded`);
//!   [`SceneDescription`] for `scene.json`, what the footage shows (for other trackers).
//!
//! ```
//! use ipmc_vision::synth::{Renderer, Scene};
//!
//! let scene = Scene::default(); // 640×480, 0.09 mm/px, clamped at (320, 70), hanging down
//! let mut renderer = Renderer::new(scene)?;
//! let mut frame = image::GrayImage::new(1, 1); // resized to 640×480 on first use
//! let truth = renderer.render_into(0, 2.0, &mut frame)?; // tip 2 mm toward +lateral
//! assert_eq!(frame.dimensions(), (640, 480));
//! // +lateral is image right for the hanging strip: x = 320 + 2 mm / 0.09 mm/px.
//! assert!((truth.x_px - (320.0 + 2.0 / 0.09)).abs() < 1e-9);
//! assert!(truth.y_px > 340.0 && truth.y_px < 347.8); // a bent strip is a little shorter
//! assert!(frame.get_pixel(truth.x_px.round() as u32, 200).0[0] > 100); // background
//! assert!(frame.get_pixel(320, 75).0[0] < 100); // the strip near the clamp
//! # Ok::<(), ipmc_vision::Error>(())
//! ```
//!
//! # Pixel convention and image mapping
//! **The centre of pixel column `c` is at `x = c`, of row `r` at `y = r`** (0-based, `y`
//! down); pixel `(c, r)` covers `[c − ½, c + ½] × [r − ½, r + ½]` — as everywhere in this
//! crate. All truth positions are `f64` pixel coordinates in this convention.
//!
//! The strip-local frame of [`ipmc_plant::geometry`] (mm; clamp at the origin, rest along
//! +axial, bending toward +lateral for κ > 0) maps to the image by
//! `p = clamp_px + (axial·a + lateral·n)/mm_per_px` with `a = (cos φ, sin φ)`,
//! `n = (sin φ, −cos φ)`, φ = [`Scene::rest_angle_rad`]. For the default hanging strip
//! (φ = π/2) the rest axis points down and **+lateral is image right (+x)**; clamped on the
//! left (φ = 0) the strip points right and +lateral is up; on the right (φ = π), left and
//! down. The truth tip is the centreline point at s = L mapped this way.
//!
//! # What is drawn, and how exactly
//! The strip is the set of points within ±h/2 of the centreline (along its normal) for
//! 0 ≤ s ≤ L, tested with [`strip_coordinates`]; its end faces are straight cuts
//! perpendicular to the centreline. A pixel's value is **the exact integral of the scene
//! against the pixel's response**: its unit square (the sensor integrates over the pixel)
//! convolved with the optical blur, a Gaussian of σ = [`Scene::blur_sigma_px`]. The blur acts
//! on the continuous image *before* the pixels sample it, as in a camera — blurring already
//! sampled pixels would keep their sampling bias: a discrete convolution preserves the
//! pixel-centre centroid of a box-sampled edge, which is off by up to 0.04 px with the edge's
//! sub-pixel phase.
//!
//! - Away from the end faces, over a pixel and its blur footprint (±(0.5 + 4.5σ) px) the long
//!   edges are straight to ≤ 0.003 px (radius ≥ 10.7 mm at the largest reachable bend), so a
//!   pixel is the response to the slab between the tangents at its foot point:
//!   `F(h/2 − t) + F(h/2 + t) − 1`, with F the CDF of (projection of the pixel square on the
//!   edge normal) + (blur), in closed form through the normal CDF's antiderivatives, tabulated
//!   once per renderer (error < 1e-5). Without blur F is the exact area.
//! - Within reach of an end face but of neither long edge (along the middle of a face wider
//!   than twice the reach), a pixel sees one straight edge: the same profile F of its
//!   distance from the face.
//! - Near an end face's corners, where two edges meet, pixels are integrated by quadrature over
//!   `supersample`² sub-cells per pixel (4 × 4 by default; more if σ < 1/4 px): each
//!   sub-cell's exact area times the exact integral of the response over it (with the
//!   sub-cells' own second moment taken out of the Gaussian). Against a brute-force
//!   integration these pixels are right to 2.6e-3 of full coverage at 4 × 4 and to 3e-4 at
//!   8 × 8 (+0.3 ms per frame).
//! - Pixels farther than the reach (0.75 + 4.5σ px) from every edge are classified from
//!   their centre; only the row spans around the centreline are visited, and on a strip
//!   ≥ 32 px thick whole runs of 16 pixels are classified at once from their centre (a
//!   Lipschitz bound on the distances makes that exact: the same image bit for bit).
//!
//! So the work per frame grows with the strip's outline and the frame's area, not with the
//! width of its end face: the microscope view (a 377 px face) renders in 10–15 ms per
//! 1920×1080 frame (release, one thread, a loaded 2-core machine on which the default scene
//! took 1.6 ms), most of it the frame-wide noise and compositing; with one quadrature box
//! around the whole face, pixel by pixel, a face at 45° took 5× as long. 3840×2160 frames
//! take ≈ 40 ms (`envelope_render_time_per_frame`, an ignored test, prints these).
//!
//! Hence the total darkness equals (background − strip level) × L·h/mm_per_px² to ~1e-4, and
//! the darkness-weighted centroid across the strip near the tip lies on the centreline to
//! < 0.01 px (tested; the residual is the annular sector's own area centroid, h²/12R).
//!
//! Composition, per pixel: `gain_flicker · [B(1 − c) + g·Σ levelᵢcᵢ]` for the strip and the
//! clamp block (disjoint, so their coverages add), then the bubble "over" that, plus
//! N(0, σ_noise²), rounded half up and clamped to 0..=255. `B` is the background level plus
//! the smooth value-noise texture, times the lighting gain `g` = vignetting × illumination
//! gradient (precomputed once). With a [`Highlight`] the strip's level varies across it
//! (sampled at each pixel's centre, weighted by its exact coverage). The clamp
//! block and the bubble use the same edge profile (exact along their edges; the block's
//! corners and the bubble's curvature are approximate to ~0.01 px, they are not measured).
//!
//! Noise: xoshiro256++ seeded from (seed, frame) and a 256-layer ziggurat — genuinely
//! Gaussian, ~1.5 ns per pixel. Frames are deterministic functions of (scene, frame index, tip
//! displacement), so they can be rendered in any order or in parallel (clone the renderer).
//!
//! Speed (release, one thread, 640×480, default scene): ≈ 1.2 ms per frame, of which noise
//! ≈ 0.5 ms (1.1–1.4 ms measured on a loaded 2-core machine); [`Renderer::new`] ≈ 15 ms (the
//! edge-profile table and background).
//!
//! # Defaults (assumptions)
//! | setting | default | why |
//! |---|---|---|
//! | image | 640×480 | a VGA lab camera at 60 fps |
//! | scale | 0.09 mm/px | the paper's resolution |
//! | clamp, rest direction | (320, 70) px, π/2 | hanging down, centred; the tip at rest is at y ≈ 347.8 |
//! | strip | 25 mm × 0.25 mm | [`StripGeometry::default`](ipmc_plant::geometry::StripGeometry) (2.78 px thick) |
//! | levels | background 185, strip 40, clamp 30 | a dark strip on a bright back light, no clipping |
//! | highlight, gradient | none, [0, 0] | a matte strip, even lighting |
//! | clamp block | 50 px across, 40 px along, behind s < 0 | the clamp's jaws; ends exactly at s = 0 |
//! | vignetting | 0.25 | gain 1 − v(r/r_corner)², an uncorrected lens |
//! | texture | 5 levels, 30 px features | uneven back light; far larger than the strip |
//! | noise | σ = 4 levels | the issue's default |
//! | blur | σ = 0.6 px | a focused lens spreads an edge over ~2 px |
//! | supersampling | 4×4 near the end faces | the issue's; 8×8 cuts the corner errors from 2.6e-3 to 3e-4 of a pixel |
//! | sequence | 60 fps, 10 s, 0.5 Hz 1.5 V sine, [`IpmcModel::default`](ipmc_plant::IpmcModel), 1 kHz plant | the paper's camera; a slow swing of ±8.5 mm the tracker can learn its route from |
//!
//! The microscope view ([`Scene::microscope`], [`SequenceOptions::microscope`]): 1920×1080 at
//! 0.53 µm/px, a 0.2 mm thick strip (377 px) whose end rests at (960, 648), no clamp block,
//! driven at 15 mV (±0.085 mm, ±160 px, ≤ 8.4 px per frame at 60 fps).
//!
//! Hard mode ([`Scene::hard`], [`SequenceOptions::hard`]) adds ±10 % flicker, a 14 px bubble
//! that rises across the tip's route around 3–4 s, dropped frames 97, 233, 301–302 and 410,
//! and a 3 mm jump from frame 360.

mod coverage;
mod describe;
mod noise;
mod profile;
mod render;
mod scene;
mod sequence;

#[cfg(test)]
mod tests;

pub use coverage::{StripCoordinates, strip_coordinates};
pub use describe::{Polarity, SCENE_JSON, SceneDescription};
pub use image::GrayImage;
pub use render::{Renderer, TruthTip};
pub use scene::{
    Bubble, BubbleBuilder, ClampBlock, ClampBlockBuilder, DEFAULT_BACKGROUND_LEVEL,
    DEFAULT_BLUR_SIGMA_PX, DEFAULT_CLAMP_PX, DEFAULT_HEIGHT_PX, DEFAULT_MM_PER_PX,
    DEFAULT_NOISE_SIGMA, DEFAULT_REST_ANGLE_RAD, DEFAULT_SEED, DEFAULT_STRIP_LEVEL,
    DEFAULT_SUPERSAMPLE, DEFAULT_TEXTURE_AMPLITUDE, DEFAULT_TEXTURE_FEATURE_PX, DEFAULT_VIGNETTING,
    DEFAULT_WIDTH_PX, HARD_DROPPED_FRAMES, HARD_FLICKER, HARD_JUMP, Highlight, Jump,
    MICROSCOPE_HEIGHT_PX, MICROSCOPE_MM_PER_PX, MICROSCOPE_REST_TIP_PX, MICROSCOPE_THICKNESS_MM,
    MICROSCOPE_WIDTH_PX, Scene, SceneBuilder,
};
pub use sequence::{
    DEFAULT_DRIVE_AMPLITUDE_V, DEFAULT_DRIVE_FREQUENCY_HZ, DEFAULT_DURATION_S, DEFAULT_FPS,
    DEFAULT_PLANT_TS_S, FrameSample, MICROSCOPE_DRIVE_AMPLITUDE_V, SequenceOptions,
    SequenceOptionsBuilder, TRUTH_CSV_HEADER, TruthRow, read_truth_csv, render_sequence,
    simulate_sequence, write_truth_csv,
};
