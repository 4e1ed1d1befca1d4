//! The scene: where the strip is in the image, how it and its surroundings look, and the
//! hard-mode disturbances.

use std::f64::consts::FRAC_PI_2;

use ipmc_plant::geometry::{Point, StripGeometry};

use crate::Result;
use ipmc_plant::InvalidParameter;

mod nuisances;

pub use nuisances::{
    Bubble, BubbleBuilder, ClampBlock, ClampBlockBuilder, HARD_JUMP, Highlight, Jump,
};

/// **Assumption.** Frame width (px): a VGA camera, the usual resolution of lab cameras at
/// 60 fps.
pub const DEFAULT_WIDTH_PX: u32 = 640;

/// **Assumption.** Frame height (px), VGA.
pub const DEFAULT_HEIGHT_PX: u32 = 480;

/// The paper's image resolution, 0.09 mm per pixel.
pub const DEFAULT_MM_PER_PX: f64 = 0.09;

/// **Assumption.** Image position of the clamp (the centreline at s = 0): centred across,
/// 70 px from the top, so the hanging 25 mm strip (278 px) ends near y ≈ 348 and swings
/// freely inside the frame.
pub const DEFAULT_CLAMP_PX: [f64; 2] = [320.0, 70.0];

/// **Assumption.** Direction of the strip's rest axis in the image: π/2, hanging straight
/// down (the paper's strip hangs from its clamp).
pub const DEFAULT_REST_ANGLE_RAD: f64 = FRAC_PI_2;

/// **Assumption.** Grey level of the back-lit background: bright but well below saturation,
/// so flicker and noise do not clip.
pub const DEFAULT_BACKGROUND_LEVEL: f64 = 185.0;

/// **Assumption.** Grey level of the strip: the opaque, dark strip seen against the back
/// light (contrast 145 levels).
pub const DEFAULT_STRIP_LEVEL: f64 = 40.0;

/// **Assumption.** Relative gain drop at the image corners from vignetting: gain
/// `1 − v·(r/r_corner)²`, a typical uncorrected lens.
pub const DEFAULT_VIGNETTING: f64 = 0.25;

/// **Assumption.** Amplitude of the smooth background texture (grey levels): uneven back
/// light and diffuser, strong enough to defeat a fixed global threshold's exactness.
pub const DEFAULT_TEXTURE_AMPLITUDE: f64 = 5.0;

/// **Assumption.** Feature size of the background texture (px): the lattice spacing of the
/// value noise, much larger than the strip's thickness so it never looks like an edge.
pub const DEFAULT_TEXTURE_FEATURE_PX: f64 = 30.0;

/// Standard deviation of the Gaussian pixel noise (grey levels): the issue's default.
pub const DEFAULT_NOISE_SIGMA: f64 = 4.0;

/// **Assumption.** Optical blur (px, Gaussian σ): a well-focused lens at this resolution
/// spreads an edge over about two pixels.
pub const DEFAULT_BLUR_SIGMA_PX: f64 = 0.6;

/// **Assumption.** Sub-cells per pixel side near the strip's end faces, where two edges meet
/// (the corners): 4 × 4, the issue's. Straight edges elsewhere are integrated exactly at any
/// setting. With the default blur, 4 × 4 leaves errors up to 2.6e-3 of a pixel's coverage at
/// the tip's corners (≈ 0.004 px of edge position; against 16 × 16), 8 × 8 leaves 3e-4 for
/// +0.3 ms per frame.
pub const DEFAULT_SUPERSAMPLE: u32 = 4;

/// Default seed of every random element of the scene.
pub const DEFAULT_SEED: u64 = 0x1f3d_5b79;

/// **Assumption.** Hard mode's lighting flicker: ±10 % whole-image gain per frame (mains
/// lighting beating against the frame rate).
pub const HARD_FLICKER: f64 = 0.10;

/// **Assumption.** Hard mode's dropped frames at 60 fps: three isolated frames and one
/// consecutive pair.
pub const HARD_DROPPED_FRAMES: [usize; 5] = [97, 233, 301, 302, 410];

/// Image width of [`Scene::microscope`] (px): the 1920×1080 camera of Minas et al.,
/// *Optical Microscopy for High-Resolution IPMC Displacement Measurement* (Sensors 26(2):436,
/// 2026).
pub const MICROSCOPE_WIDTH_PX: u32 = 1920;

/// Image height of [`Scene::microscope`] (px).
pub const MICROSCOPE_HEIGHT_PX: u32 = 1080;

/// Scale of [`Scene::microscope`]: 0.53 µm per pixel, the ~0.53 µm/px of Minas et al.'s 10×
/// microscope (their calibration gives 0.536 × 0.518 µm/px; the renderer's pixels are square).
pub const MICROSCOPE_MM_PER_PX: f64 = 0.00053;

/// **Assumption.** Thickness of the strip in [`Scene::microscope`] (mm): 0.2 mm, a thin
/// Nafion IPMC, which at [`MICROSCOPE_MM_PER_PX`] is 377 px across — the widest strip of the
/// issue's envelope (≤ 400 px).
pub const MICROSCOPE_THICKNESS_MM: f64 = 0.2;

/// **Assumption.** Where [`Scene::microscope`] puts the straight strip's free end: centred
/// across the frame, 60 % of the way down (px), so the hanging strip's body fills the top of
/// the view and the background shows 432 px below its end.
pub const MICROSCOPE_REST_TIP_PX: [f64; 2] = [960.0, 648.0];

/// Everything about the camera's view: image size and scale, where the strip hangs, the grey
/// levels, the optics and noise, and the optional hard-mode disturbances.
///
/// Build one with [`Scene::builder`] (from [`Scene::default`]) or [`Scene::to_builder`] (from
/// [`Scene::hard`] or [`Scene::microscope`]), e.g.
/// `Scene::builder().noise_sigma(0.0).build()?`; [`SceneBuilder::build`] checks every setting.
///
/// # Image mapping
/// The rest axis points along `a = (cos φ, sin φ)` in the image (φ = `rest_angle_rad`, from
/// +x toward +y), the strip's +lateral along `n = (sin φ, −cos φ)`: for the hanging strip
/// (φ = π/2) `a` is down (+y) and `n` is image right (+x); clamped on the left (φ = 0) +lateral
/// is up. A strip-local point (axial, lateral) in mm is at
/// `clamp_px + (axial·a + lateral·n)/mm_per_px`.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Image width (px), 1 to 16384.
    pub(crate) width_px: u32,
    /// Image height (px), 1 to 16384.
    pub(crate) height_px: u32,
    /// Scale: millimetres per pixel, finite and > 0. Default [`DEFAULT_MM_PER_PX`].
    pub(crate) mm_per_px: f64,
    /// Image position of the centreline at s = 0 (px). Default [`DEFAULT_CLAMP_PX`].
    pub(crate) clamp_px: [f64; 2],
    /// Direction φ of the rest axis (rad from +x toward +y). Default π/2 (hanging down).
    pub(crate) rest_angle_rad: f64,
    /// Length and thickness of the strip.
    pub(crate) geometry: StripGeometry,
    /// Background grey level, in [0, 255]. Default [`DEFAULT_BACKGROUND_LEVEL`].
    pub(crate) background_level: f64,
    /// Strip grey level, in [0, 255]: below `background_level` for a back-lit (dark) strip,
    /// above it for a front-lit bright electrode. Default [`DEFAULT_STRIP_LEVEL`].
    pub(crate) strip_level: f64,
    /// A specular stripe along the strip, or `None`. Default `None`.
    pub(crate) highlight: Option<Highlight>,
    /// The clamp block behind s < 0, or `None`. Default [`ClampBlock::default`].
    pub(crate) clamp: Option<ClampBlock>,
    /// Vignetting v in [0, 1): gain `1 − v·(r/r_corner)²` about the image centre, r the
    /// distance from it, r_corner that of the corner pixels. Default [`DEFAULT_VIGNETTING`].
    pub(crate) vignetting: f64,
    /// Illumination gradient `[gx, gy]`: the lighting gain (background and strip alike, as
    /// vignetting) is multiplied by `1 + gx·(x − cx)/(W/2) + gy·(y − cy)/(H/2)`, (cx, cy) the
    /// image centre and W × H the image: `[0.2, 0.0]` is 20 % brighter at the right edge and
    /// 20 % darker at the left. `|gx| + |gy| < 1`, so the gain stays > 0 to the corners.
    /// Default `[0, 0]`.
    pub(crate) gradient: [f64; 2],
    /// Background texture amplitude (grey levels), ≥ 0. Default
    /// [`DEFAULT_TEXTURE_AMPLITUDE`].
    pub(crate) texture_amplitude: f64,
    /// Background texture feature size (px), ≥ 1. Default [`DEFAULT_TEXTURE_FEATURE_PX`].
    pub(crate) texture_feature_px: f64,
    /// Gaussian pixel noise σ (grey levels), in [0, 100]. Default [`DEFAULT_NOISE_SIGMA`].
    pub(crate) noise_sigma: f64,
    /// Optical blur σ (px), in [0, 10]; 0 for none: a Gaussian applied to the continuous
    /// image before the pixels integrate it. Default [`DEFAULT_BLUR_SIGMA_PX`].
    pub(crate) blur_sigma_px: f64,
    /// Sub-cells per pixel side near the strip's end faces, 1 to 16 (raised to ⌈1/σ⌉, at
    /// most 16, under a blur narrower than a sub-cell). Default [`DEFAULT_SUPERSAMPLE`].
    pub(crate) supersample: u32,
    /// Seed of the texture, noise and flicker.
    pub(crate) seed: u64,
    /// Lighting flicker f in [0, 1): each frame's whole-image gain is uniform in
    /// [1 − f, 1 + f], from the seed and the frame index. Default 0 (off).
    pub(crate) flicker: f64,
    /// A bubble drifting in front of the strip. Default `None`.
    pub(crate) bubble: Option<Bubble>,
    /// Indices of frames the camera never delivers (used by
    /// [`render_sequence`](super::render_sequence); the renderer itself ignores them).
    /// Default empty.
    pub(crate) dropped_frames: Vec<usize>,
    /// A sudden jump of the tip (applied by [`simulate_sequence`](super::simulate_sequence)).
    /// Default `None`.
    pub(crate) jump: Option<Jump>,
}

impl Default for Scene {
    /// The defaults above: a 640×480 camera at 0.09 mm/px, the 25 mm strip hanging from
    /// (320, 70), a dark strip on a bright, slightly uneven back light, σ = 4 noise, σ = 0.6 px
    /// blur, no hard-mode disturbances.
    fn default() -> Self {
        Self {
            width_px: DEFAULT_WIDTH_PX,
            height_px: DEFAULT_HEIGHT_PX,
            mm_per_px: DEFAULT_MM_PER_PX,
            clamp_px: DEFAULT_CLAMP_PX,
            rest_angle_rad: DEFAULT_REST_ANGLE_RAD,
            geometry: StripGeometry::default(),
            background_level: DEFAULT_BACKGROUND_LEVEL,
            strip_level: DEFAULT_STRIP_LEVEL,
            highlight: None,
            clamp: Some(ClampBlock::default()),
            vignetting: DEFAULT_VIGNETTING,
            gradient: [0.0, 0.0],
            texture_amplitude: DEFAULT_TEXTURE_AMPLITUDE,
            texture_feature_px: DEFAULT_TEXTURE_FEATURE_PX,
            noise_sigma: DEFAULT_NOISE_SIGMA,
            blur_sigma_px: DEFAULT_BLUR_SIGMA_PX,
            supersample: DEFAULT_SUPERSAMPLE,
            seed: DEFAULT_SEED,
            flicker: 0.0,
            bubble: None,
            dropped_frames: Vec::new(),
            jump: None,
        }
    }
}

impl Scene {
    /// A builder from the defaults ([`Scene::default`]).
    pub fn builder() -> SceneBuilder {
        SceneBuilder {
            inner: Self::default(),
        }
    }

    /// A builder starting from these settings (e.g. [`Scene::hard`]'s or
    /// [`Scene::microscope`]'s), to change some of them.
    pub fn to_builder(&self) -> SceneBuilder {
        SceneBuilder {
            inner: self.clone(),
        }
    }

    /// Image width (px), 1 to 16384.
    pub fn width_px(&self) -> u32 {
        self.width_px
    }

    /// Image height (px), 1 to 16384.
    pub fn height_px(&self) -> u32 {
        self.height_px
    }

    /// Scale: millimetres per pixel, finite and > 0. Default [`DEFAULT_MM_PER_PX`].
    pub fn mm_per_px(&self) -> f64 {
        self.mm_per_px
    }

    /// Image position of the centreline at s = 0 (px). Default [`DEFAULT_CLAMP_PX`].
    pub fn clamp_px(&self) -> [f64; 2] {
        self.clamp_px
    }

    /// Direction φ of the rest axis (rad from +x toward +y). Default π/2 (hanging down).
    pub fn rest_angle_rad(&self) -> f64 {
        self.rest_angle_rad
    }

    /// Length and thickness of the strip.
    pub fn geometry(&self) -> StripGeometry {
        self.geometry
    }

    /// Background grey level, in [0, 255]. Default [`DEFAULT_BACKGROUND_LEVEL`].
    pub fn background_level(&self) -> f64 {
        self.background_level
    }

    /// Strip grey level, in [0, 255]: below `background_level` for a back-lit (dark) strip,
    /// above it for a front-lit bright electrode. Default [`DEFAULT_STRIP_LEVEL`].
    pub fn strip_level(&self) -> f64 {
        self.strip_level
    }

    /// A specular stripe along the strip, or `None`. Default `None`.
    pub fn highlight(&self) -> Option<Highlight> {
        self.highlight
    }

    /// The clamp block behind s < 0, or `None`. Default [`ClampBlock::default`].
    pub fn clamp(&self) -> Option<ClampBlock> {
        self.clamp
    }

    /// Vignetting v in [0, 1): gain `1 − v·(r/r_corner)²` about the image centre, r the
    /// distance from it, r_corner that of the corner pixels. Default [`DEFAULT_VIGNETTING`].
    pub fn vignetting(&self) -> f64 {
        self.vignetting
    }

    /// Illumination gradient `[gx, gy]`: the lighting gain (background and strip alike, as
    /// vignetting) is multiplied by `1 + gx·(x − cx)/(W/2) + gy·(y − cy)/(H/2)`, (cx, cy) the
    /// image centre and W × H the image: `[0.2, 0.0]` is 20 % brighter at the right edge and
    /// 20 % darker at the left. `|gx| + |gy| < 1`, so the gain stays > 0 to the corners.
    /// Default `[0, 0]`.
    pub fn gradient(&self) -> [f64; 2] {
        self.gradient
    }

    /// Background texture amplitude (grey levels), ≥ 0. Default
    /// [`DEFAULT_TEXTURE_AMPLITUDE`].
    pub fn texture_amplitude(&self) -> f64 {
        self.texture_amplitude
    }

    /// Background texture feature size (px), ≥ 1. Default [`DEFAULT_TEXTURE_FEATURE_PX`].
    pub fn texture_feature_px(&self) -> f64 {
        self.texture_feature_px
    }

    /// Gaussian pixel noise σ (grey levels), in [0, 100]. Default [`DEFAULT_NOISE_SIGMA`].
    pub fn noise_sigma(&self) -> f64 {
        self.noise_sigma
    }

    /// Optical blur σ (px), in [0, 10]; 0 for none: a Gaussian applied to the continuous
    /// image before the pixels integrate it. Default [`DEFAULT_BLUR_SIGMA_PX`].
    pub fn blur_sigma_px(&self) -> f64 {
        self.blur_sigma_px
    }

    /// Sub-cells per pixel side near the strip's end faces, 1 to 16 (raised to ⌈1/σ⌉, at
    /// most 16, under a blur narrower than a sub-cell). Default [`DEFAULT_SUPERSAMPLE`].
    pub fn supersample(&self) -> u32 {
        self.supersample
    }

    /// Seed of the texture, noise and flicker.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Lighting flicker f in [0, 1): each frame's whole-image gain is uniform in
    /// [1 − f, 1 + f], from the seed and the frame index. Default 0 (off).
    pub fn flicker(&self) -> f64 {
        self.flicker
    }

    /// A bubble drifting in front of the strip. Default `None`.
    pub fn bubble(&self) -> Option<Bubble> {
        self.bubble
    }

    /// Indices of frames the camera never delivers (used by
    /// [`render_sequence`](super::render_sequence); the renderer itself ignores them).
    /// Default empty.
    pub fn dropped_frames(&self) -> &[usize] {
        &self.dropped_frames
    }

    /// A sudden jump of the tip (applied by [`simulate_sequence`](super::simulate_sequence)).
    /// Default `None`.
    pub fn jump(&self) -> Option<Jump> {
        self.jump
    }
}

/// Builds a [`Scene`]: starts from the defaults, one setter per setting, every setting
/// checked once by [`SceneBuilder::build`].
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub struct SceneBuilder {
    inner: Scene,
}

impl SceneBuilder {
    /// Moves [`Scene::clamp_px`] so that the straight strip's free end is at `tip_px` (its rest
    /// direction unchanged), with the settings given so far: the way to lay out a view where
    /// only the end is in the frame, e.g. the strip entering from the left edge with
    /// `rest_angle_rad = 0`. Set the geometry, scale and angle first.
    ///
    /// ```
    /// use ipmc_vision::synth::Scene;
    ///
    /// let scene = Scene::microscope()
    ///     .to_builder()
    ///     .rest_angle_rad(0.0)
    ///     .rest_tip_px([1152.0, 540.0])
    ///     .build()?;
    /// let tip = scene.rest_tip_px();
    /// assert!((tip[0] - 1152.0).abs() < 1e-6 && (tip[1] - 540.0).abs() < 1e-6);
    /// assert!(scene.clamp_px()[0] < 0.0); // the strip enters from the left edge
    /// # Ok::<(), ipmc_vision::Error>(())
    /// ```
    pub fn rest_tip_px(mut self, tip_px: [f64; 2]) -> Self {
        self.inner = self.inner.with_rest_tip_px(tip_px);
        self
    }

    /// Sets [`Scene::width_px`].
    pub fn width_px(mut self, value: u32) -> Self {
        self.inner.width_px = value;
        self
    }

    /// Sets [`Scene::height_px`].
    pub fn height_px(mut self, value: u32) -> Self {
        self.inner.height_px = value;
        self
    }

    /// Sets [`Scene::mm_per_px`].
    pub fn mm_per_px(mut self, value: f64) -> Self {
        self.inner.mm_per_px = value;
        self
    }

    /// Sets [`Scene::clamp_px`].
    pub fn clamp_px(mut self, value: [f64; 2]) -> Self {
        self.inner.clamp_px = value;
        self
    }

    /// Sets [`Scene::rest_angle_rad`].
    pub fn rest_angle_rad(mut self, value: f64) -> Self {
        self.inner.rest_angle_rad = value;
        self
    }

    /// Sets [`Scene::geometry`].
    pub fn geometry(mut self, value: StripGeometry) -> Self {
        self.inner.geometry = value;
        self
    }

    /// Sets [`Scene::background_level`].
    pub fn background_level(mut self, value: f64) -> Self {
        self.inner.background_level = value;
        self
    }

    /// Sets [`Scene::strip_level`].
    pub fn strip_level(mut self, value: f64) -> Self {
        self.inner.strip_level = value;
        self
    }

    /// Sets [`Scene::highlight`].
    pub fn highlight(mut self, value: Option<Highlight>) -> Self {
        self.inner.highlight = value;
        self
    }

    /// Sets [`Scene::clamp`].
    pub fn clamp(mut self, value: Option<ClampBlock>) -> Self {
        self.inner.clamp = value;
        self
    }

    /// Sets [`Scene::vignetting`].
    pub fn vignetting(mut self, value: f64) -> Self {
        self.inner.vignetting = value;
        self
    }

    /// Sets [`Scene::gradient`].
    pub fn gradient(mut self, value: [f64; 2]) -> Self {
        self.inner.gradient = value;
        self
    }

    /// Sets [`Scene::texture_amplitude`].
    pub fn texture_amplitude(mut self, value: f64) -> Self {
        self.inner.texture_amplitude = value;
        self
    }

    /// Sets [`Scene::texture_feature_px`].
    pub fn texture_feature_px(mut self, value: f64) -> Self {
        self.inner.texture_feature_px = value;
        self
    }

    /// Sets [`Scene::noise_sigma`].
    pub fn noise_sigma(mut self, value: f64) -> Self {
        self.inner.noise_sigma = value;
        self
    }

    /// Sets [`Scene::blur_sigma_px`].
    pub fn blur_sigma_px(mut self, value: f64) -> Self {
        self.inner.blur_sigma_px = value;
        self
    }

    /// Sets [`Scene::supersample`].
    pub fn supersample(mut self, value: u32) -> Self {
        self.inner.supersample = value;
        self
    }

    /// Sets [`Scene::seed`].
    pub fn seed(mut self, value: u64) -> Self {
        self.inner.seed = value;
        self
    }

    /// Sets [`Scene::flicker`].
    pub fn flicker(mut self, value: f64) -> Self {
        self.inner.flicker = value;
        self
    }

    /// Sets [`Scene::bubble`].
    pub fn bubble(mut self, value: Option<Bubble>) -> Self {
        self.inner.bubble = value;
        self
    }

    /// Sets [`Scene::dropped_frames`].
    pub fn dropped_frames(mut self, value: Vec<usize>) -> Self {
        self.inner.dropped_frames = value;
        self
    }

    /// Sets [`Scene::jump`].
    pub fn jump(mut self, value: Option<Jump>) -> Self {
        self.inner.jump = value;
        self
    }

    /// The settings, checked.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) naming the first setting out of
    /// its range.
    pub fn build(self) -> Result<Scene> {
        self.inner.check()?;
        Ok(self.inner)
    }
}

impl Scene {
    /// Hard mode: the default scene plus every disturbance.
    ///
    /// - flicker ±10 % ([`HARD_FLICKER`]);
    /// - a 14 px bubble rising straight up from below the image (centre (342, 500) px at
    ///   frame 0, 0.85 px/frame): it reaches the tip's route (y ≈ 347 px near the rest
    ///   position) at frame 180 (3 s at 60 fps) just as the default ±8 mm swing carries the
    ///   tip through x ≈ 342 px, so the tip is occluded for a few frames around 180; it then
    ///   rises across the strip's body and leaves the top of the image near frame 600;
    /// - dropped frames [`HARD_DROPPED_FRAMES`] (97, 233, the pair 301–302, 410);
    /// - a 3 mm jump from frame 360 ([`HARD_JUMP`]).
    pub fn hard() -> Self {
        Self {
            flicker: HARD_FLICKER,
            bubble: Some(
                Bubble::builder(14.0, [342.0, 500.0], [0.0, -0.85], 0)
                    .build()
                    .expect("hard mode's bubble is valid"),
            ),
            dropped_frames: HARD_DROPPED_FRAMES.to_vec(),
            jump: Some(HARD_JUMP),
            ..Self::default()
        }
    }

    /// The microscope view (the issue's anchor, Minas et al. 2026): a 1920×1080 frame at
    /// 0.53 µm/px ([`MICROSCOPE_MM_PER_PX`]) where only the end of the strip is in view.
    ///
    /// - The default 25 mm strip, [`MICROSCOPE_THICKNESS_MM`] = 0.2 mm thick: 377 px across
    ///   and 47 170 px long, so the clamp is 46 500 px above the frame and the strip enters
    ///   from the top edge; no clamp block.
    /// - At rest its free end is at [`MICROSCOPE_REST_TIP_PX`] (960, 648); with
    ///   [`SequenceOptions::microscope`](super::SequenceOptions::microscope)'s drive it swings
    ///   ±0.085 mm (±160 px), at most 8.4 px per frame at 60 fps.
    /// - Levels, noise, blur, vignetting and texture as [`Scene::default`].
    ///
    /// ```
    /// use ipmc_vision::synth::{Renderer, Scene};
    ///
    /// let scene = Scene::microscope();
    /// let thickness_px = scene.geometry().thickness_mm() / scene.mm_per_px();
    /// assert!((thickness_px - 377.4).abs() < 0.1);
    /// assert!(scene.clamp_px()[1] < -46_000.0); // far above the frame
    /// let tip = Renderer::new(scene)?.truth_tip(0, 0.0)?;
    /// assert!((tip.x_px - 960.0).abs() < 1e-6 && (tip.y_px - 648.0).abs() < 1e-6);
    /// # Ok::<(), ipmc_vision::Error>(())
    /// ```
    pub fn microscope() -> Self {
        let geometry = StripGeometry::new(
            ipmc_plant::geometry::DEFAULT_LENGTH_MM,
            MICROSCOPE_THICKNESS_MM,
        )
        .expect("the microscope strip's constants are valid");
        Self {
            width_px: MICROSCOPE_WIDTH_PX,
            height_px: MICROSCOPE_HEIGHT_PX,
            mm_per_px: MICROSCOPE_MM_PER_PX,
            geometry,
            clamp: None,
            ..Self::default()
        }
        .with_rest_tip_px(MICROSCOPE_REST_TIP_PX)
    }

    /// Image position (px) of the free end of the straight (unbent) strip:
    /// `clamp_px + (length/mm_per_px)·a`.
    pub fn rest_tip_px(&self) -> [f64; 2] {
        self.image_point_px(Point {
            axial_mm: self.geometry.length_mm(),
            lateral_mm: 0.0,
        })
    }

    /// This scene with `clamp_px` moved so that the straight strip's free end is at `tip_px`
    /// (its rest direction unchanged); see [`SceneBuilder::rest_tip_px`].
    pub(crate) fn with_rest_tip_px(mut self, tip_px: [f64; 2]) -> Self {
        let (a, _) = self.axes();
        let length_px = self.geometry.length_mm() / self.mm_per_px;
        self.clamp_px = [tip_px[0] - length_px * a[0], tip_px[1] - length_px * a[1]];
        self
    }

    /// Checks every setting.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) naming the first bad
    /// setting (ranges in the field docs; NaN and infinities are always rejected).
    pub(crate) fn check(&self) -> Result<()> {
        InvalidParameter::check("width_px", f64::from(self.width_px), "1 to 16384 px", |w| {
            (1.0..=16384.0).contains(&w)
        })?;
        InvalidParameter::check(
            "height_px",
            f64::from(self.height_px),
            "1 to 16384 px",
            |h| (1.0..=16384.0).contains(&h),
        )?;
        InvalidParameter::check(
            "mm_per_px",
            self.mm_per_px,
            "a finite scale > 0 mm/px",
            |m| m > 0.0,
        )?;
        for v in self.clamp_px {
            InvalidParameter::check("clamp_px", v, "finite coordinates", |_| true)?;
        }
        InvalidParameter::check(
            "rest_angle_rad",
            self.rest_angle_rad,
            "a finite angle",
            |_| true,
        )?;
        // The strip in pixels must stay a sane size for the per-frame buffers.
        InvalidParameter::check(
            "mm_per_px",
            self.geometry.length_mm() / self.mm_per_px,
            "a scale at which the strip is at most 100000 px long",
            |l| l <= 1e5,
        )?;
        check_level("background_level", self.background_level)?;
        check_level("strip_level", self.strip_level)?;
        // The highlight, clamp block, bubble and jump were checked when made.
        InvalidParameter::check("vignetting", self.vignetting, "a value in [0, 1)", |v| {
            (0.0..1.0).contains(&v)
        })?;
        for g in self.gradient {
            InvalidParameter::check("gradient", g, "finite components", |_| true)?;
        }
        InvalidParameter::check(
            "gradient",
            self.gradient[0].abs() + self.gradient[1].abs(),
            "|gx| + |gy| < 1, so the lighting gain stays > 0 at the corners",
            |s| s < 1.0,
        )?;
        InvalidParameter::check(
            "texture_amplitude",
            self.texture_amplitude,
            "a finite amplitude >= 0 grey levels",
            |a| a >= 0.0,
        )?;
        InvalidParameter::check(
            "texture_feature_px",
            self.texture_feature_px,
            "a finite size >= 1 px",
            |f| f >= 1.0,
        )?;
        InvalidParameter::check(
            "noise_sigma",
            self.noise_sigma,
            "a value in [0, 100] grey levels",
            |s| (0.0..=100.0).contains(&s),
        )?;
        InvalidParameter::check(
            "blur_sigma_px",
            self.blur_sigma_px,
            "a value in [0, 10] px",
            |s| (0.0..=10.0).contains(&s),
        )?;
        InvalidParameter::check(
            "supersample",
            f64::from(self.supersample),
            "1 to 16 sub-cells per axis",
            |n| (1.0..=16.0).contains(&n),
        )?;
        InvalidParameter::check("flicker", self.flicker, "a value in [0, 1)", |f| {
            (0.0..1.0).contains(&f)
        })?;
        Ok(())
    }

    /// Unit vectors in the image of the rest axis `a = (cos φ, sin φ)` (outward: from the
    /// clamp toward the free end) and of +lateral `n = (sin φ, −cos φ)`.
    pub fn axes(&self) -> ([f64; 2], [f64; 2]) {
        let (s, c) = self.rest_angle_rad.sin_cos();
        ([c, s], [s, -c])
    }

    /// Image position (px) of the strip-local point `point` (mm).
    pub fn image_point_px(&self, point: Point) -> [f64; 2] {
        let (a, n) = self.axes();
        let inv = 1.0 / self.mm_per_px;
        [
            self.clamp_px[0] + (point.axial_mm * a[0] + point.lateral_mm * n[0]) * inv,
            self.clamp_px[1] + (point.axial_mm * a[1] + point.lateral_mm * n[1]) * inv,
        ]
    }

    /// Strip-local coordinates (mm) of the image position `px`: the inverse of
    /// [`Scene::image_point_px`].
    pub fn strip_point_mm(&self, px: [f64; 2]) -> Point {
        let (a, n) = self.axes();
        let dx = (px[0] - self.clamp_px[0]) * self.mm_per_px;
        let dy = (px[1] - self.clamp_px[1]) * self.mm_per_px;
        Point {
            axial_mm: dx * a[0] + dy * a[1],
            lateral_mm: dx * n[0] + dy * n[1],
        }
    }

    /// Whether `frame` is one the camera never delivers.
    pub fn is_dropped(&self, frame: usize) -> bool {
        self.dropped_frames.contains(&frame)
    }
}

pub(crate) fn check_level(name: &'static str, level: f64) -> Result<()> {
    InvalidParameter::check(name, level, "a grey level in [0, 255]", |l| {
        (0.0..=255.0).contains(&l)
    })?;
    Ok(())
}
