//! `scene.json`: what a rendered sequence shows, for trackers that are not this crate's (a
//! peer needs to know which way the strip points, how thick it is and its polarity; this
//! crate's tracker learns all that from the frames).

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::scene::Highlight;
use super::sequence::SequenceOptions;
use crate::error::io_error;
use crate::{Error, Result};

/// The file name [`SceneDescription::save_json`] is meant for, beside `truth.csv`.
pub const SCENE_JSON: &str = "scene.json";

/// Which is darker, the strip or its background.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Polarity {
    /// A dark strip on a bright background (back-lit): `strip_level < background_level`.
    DarkStrip,
    /// A bright strip on a dark background (a front-lit electrode).
    BrightStrip,
}

/// A rendered sequence described for peers: geometry in the image, scale, levels, optics,
/// timing. Written as `scene.json` beside `truth.csv` by `ipmc render` and the robustness
/// bench.
///
/// Directions are unit vectors in image coordinates (x right, y down, pixel centres at
/// integers): `outward` is the rest axis from the clamp toward the free end (the way the tip
/// points), `lateral` the direction the tip moves for a positive displacement.
///
/// ```
/// use ipmc_vision::synth::{Polarity, SceneDescription, SequenceOptions};
///
/// let d = SceneDescription::new(&SequenceOptions::microscope())?;
/// assert_eq!((d.width_px, d.height_px, d.frames), (1920, 1080, 600));
/// assert!((d.outward[1] - 1.0).abs() < 1e-12); // hanging down: the tip points to +y
/// assert!(!d.clamp_in_view && !d.clamp_block);
/// assert_eq!(d.polarity, Polarity::DarkStrip);
/// assert!((d.thickness_px - 377.36).abs() < 0.01);
/// # Ok::<(), ipmc_vision::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct SceneDescription {
    /// Frame width (px).
    pub width_px: u32,
    /// Frame height (px).
    pub height_px: u32,
    /// Scale (mm per pixel, square pixels).
    pub mm_per_px: f64,
    /// Frame rate (frames per second).
    pub fps: f64,
    /// Frames delivered (dropped ones excluded).
    pub frames: usize,
    /// Indices of the frames the camera dropped (their files are missing).
    pub dropped_frames: Vec<usize>,
    /// Direction of the rest axis (rad from +x toward +y).
    pub rest_angle_rad: f64,
    /// Unit vector from the clamp toward the free end, in the image.
    pub outward: [f64; 2],
    /// Unit vector of +lateral (positive tip displacement), in the image.
    pub lateral: [f64; 2],
    /// Image position of the centreline at the clamp (px); may lie outside the frame.
    pub clamp_px: [f64; 2],
    /// Whether `clamp_px` lies inside the frame.
    pub clamp_in_view: bool,
    /// Whether a clamp block is drawn behind the clamp.
    pub clamp_block: bool,
    /// Image position of the straight strip's free end (px).
    pub rest_tip_px: [f64; 2],
    /// Strip length (mm).
    pub length_mm: f64,
    /// Strip thickness (mm).
    pub thickness_mm: f64,
    /// Strip length in the image (px).
    pub length_px: f64,
    /// Strip thickness in the image (px).
    pub thickness_px: f64,
    /// Background grey level (before vignetting, gradient and texture).
    pub background_level: f64,
    /// Strip grey level.
    pub strip_level: f64,
    /// Which is darker.
    pub polarity: Polarity,
    /// |strip − background| (grey levels).
    pub contrast_levels: f64,
    /// Pixel noise σ (grey levels).
    pub noise_sigma: f64,
    /// Optical blur σ (px).
    pub blur_sigma_px: f64,
    /// Vignetting (relative gain drop at the corners).
    pub vignetting: f64,
    /// Illumination gradient `[gx, gy]` (see [`Scene::gradient`](super::Scene::gradient)).
    pub gradient: [f64; 2],
    /// Background texture amplitude (grey levels).
    pub texture_amplitude: f64,
    /// Lighting flicker (relative, per frame).
    pub flicker: f64,
    /// The specular stripe, if any.
    pub highlight: Option<Highlight>,
    /// Whether a bubble crosses the view.
    pub bubble: bool,
    /// Seed of the texture, noise and flicker.
    pub seed: u64,
}

impl SceneDescription {
    /// The description of `spec`'s sequence.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a bad `fps` or `duration_s` (as
    /// [`SequenceOptions::frame_count`]).
    pub fn new(spec: &SequenceOptions) -> Result<Self> {
        let scene = &spec.scene;
        let n = spec.frame_count()?;
        let dropped: Vec<usize> = (0..n).filter(|&k| scene.is_dropped(k)).collect();
        let (outward, lateral) = scene.axes();
        let (w, h) = (f64::from(scene.width_px), f64::from(scene.height_px));
        let [cx, cy] = scene.clamp_px;
        let g = scene.geometry;
        Ok(Self {
            width_px: scene.width_px,
            height_px: scene.height_px,
            mm_per_px: scene.mm_per_px,
            fps: spec.fps,
            frames: n - dropped.len(),
            dropped_frames: dropped,
            rest_angle_rad: scene.rest_angle_rad,
            outward,
            lateral,
            clamp_px: scene.clamp_px,
            clamp_in_view: (-0.5..w - 0.5).contains(&cx) && (-0.5..h - 0.5).contains(&cy),
            clamp_block: scene.clamp.is_some(),
            rest_tip_px: scene.rest_tip_px(),
            length_mm: g.length_mm(),
            thickness_mm: g.thickness_mm(),
            length_px: g.length_mm() / scene.mm_per_px,
            thickness_px: g.thickness_mm() / scene.mm_per_px,
            background_level: scene.background_level,
            strip_level: scene.strip_level,
            polarity: if scene.strip_level > scene.background_level {
                Polarity::BrightStrip
            } else {
                Polarity::DarkStrip
            },
            contrast_levels: (scene.strip_level - scene.background_level).abs(),
            noise_sigma: scene.noise_sigma,
            blur_sigma_px: scene.blur_sigma_px,
            vignetting: scene.vignetting,
            gradient: scene.gradient,
            texture_amplitude: scene.texture_amplitude,
            flicker: scene.flicker,
            highlight: scene.highlight,
            bubble: scene.bubble.is_some(),
            seed: scene.seed,
        })
    }

    /// Writes the description as pretty JSON to `path` (conventionally [`SCENE_JSON`]).
    ///
    /// # Errors
    /// [`Error::Io`] naming `path` if it cannot be written.
    pub fn save_json(&self, path: impl AsRef<Path>) -> Result<()> {
        crate::error::save_json_atomic(path.as_ref(), self)
    }

    /// Reads a description written by [`SceneDescription::save_json`].
    ///
    /// # Errors
    /// [`Error::Io`] naming `path` if it cannot be read; [`Error::Decode`] naming it if it is
    /// not such a description.
    pub fn load_json(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| io_error(path, e))?;
        serde_json::from_str(&text).map_err(|e| Error::Decode {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }
}
