//! The scene's optional parts: a specular [`Highlight`], the [`ClampBlock`], and hard mode's
//! [`Bubble`] and [`Jump`]. Each is checked when made, so a [`Scene`](super::Scene) holding
//! one does not check it again.

use ipmc_plant::InvalidParameter;

use super::check_level;
use crate::{Error, Result};

/// One of the issue's envelope's nuisances: a specular stripe along a shiny electrode.
///
/// The strip's emitted level at a pixel becomes
/// `strip_level + (level − strip_level)·exp(−½((t − offset)/σ)²)`, with `t` the across-strip
/// coordinate of the pixel's centre (px, positive toward +lateral), `σ = width_frac × thickness`
/// and `offset = offset_frac × thickness/2` (both px). The stripe's level is sampled at the
/// pixel centre and weighted by the pixel's (exactly integrated) coverage of the strip: it is
/// not integrated over the pixel and the blur as the strip's outline is. It is a nuisance for
/// the tracker, not something measured, so that is enough.
///
/// Made by [`Highlight::new`], which checks its three settings; `scene.json` holds it as
/// `{"level": …, "width_frac": …, "offset_frac": …}` and is checked the same way when read.
///
/// ```
/// use ipmc_vision::synth::Highlight;
///
/// let h = Highlight::new(250.0, 0.1, 0.5)?;
/// assert_eq!((h.level(), h.width_frac(), h.offset_frac()), (250.0, 0.1, 0.5));
/// assert!(Highlight::new(250.0, 1.5, 0.5).is_err()); // σ wider than the strip
/// # Ok::<(), ipmc_vision::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "HighlightFields")]
pub struct Highlight {
    level: f64,
    width_frac: f64,
    offset_frac: f64,
}

/// [`Highlight`] as read from JSON, before its check.
#[derive(serde::Deserialize)]
struct HighlightFields {
    level: f64,
    width_frac: f64,
    offset_frac: f64,
}

impl TryFrom<HighlightFields> for Highlight {
    type Error = Error;

    fn try_from(f: HighlightFields) -> Result<Self> {
        Self::new(f.level, f.width_frac, f.offset_frac)
    }
}

impl Highlight {
    /// A stripe at grey `level` (in [0, 255]), of Gaussian σ `width_frac` of the strip's
    /// thickness (in (0, 1]), centred `offset_frac` of the half-thickness across the strip
    /// (in [−1, 1]; 0 on the centreline, +1 on the +lateral edge).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `highlight.level`, `highlight.width_frac` or
    /// `highlight.offset_frac`.
    pub fn new(level: f64, width_frac: f64, offset_frac: f64) -> Result<Self> {
        check_level("highlight.level", level)?;
        InvalidParameter::check(
            "highlight.width_frac",
            width_frac,
            "a fraction of the thickness in (0, 1]",
            |w| w > 0.0 && w <= 1.0,
        )?;
        InvalidParameter::check(
            "highlight.offset_frac",
            offset_frac,
            "a fraction of the half-thickness in [-1, 1]",
            |o| (-1.0..=1.0).contains(&o),
        )?;
        Ok(Self {
            level,
            width_frac,
            offset_frac,
        })
    }

    /// Grey level at the stripe's centre, in [0, 255] (above the background for a mirror-like
    /// electrode, or anywhere else).
    pub fn level(&self) -> f64 {
        self.level
    }

    /// Gaussian σ of the stripe as a fraction of the strip's thickness, in (0, 1].
    pub fn width_frac(&self) -> f64 {
        self.width_frac
    }

    /// Centre of the stripe across the strip as a fraction of the half-thickness, in [−1, 1]
    /// (0: on the centreline; +1: on the +lateral edge).
    pub fn offset_frac(&self) -> f64 {
        self.offset_frac
    }
}

/// The clamp block drawn behind the strip's fixed end, in the rest frame of the strip.
///
/// A rectangle centred on the rest axis, `width_px` across it and `length_px` along it,
/// covering `−length_px ≤ axial ≤ 0`: it ends exactly where the strip begins (s = 0). Made by
/// [`ClampBlock::builder`] (from [`ClampBlock::default`]).
///
/// ```
/// use ipmc_vision::synth::ClampBlock;
///
/// let c = ClampBlock::builder().width_px(80.0).build()?;
/// assert_eq!((c.width_px(), c.length_px(), c.level()), (80.0, 40.0, 30.0));
/// assert!(ClampBlock::builder().length_px(0.0).build().is_err());
/// # Ok::<(), ipmc_vision::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClampBlock {
    width_px: f64,
    length_px: f64,
    level: f64,
}

impl Default for ClampBlock {
    /// **Assumption.** A dark (level 30) block 50 px across, 40 px along the axis: the jaws
    /// of a small clamp at 0.09 mm/px (4.5 mm × 3.6 mm).
    fn default() -> Self {
        Self {
            width_px: 50.0,
            length_px: 40.0,
            level: 30.0,
        }
    }
}

impl ClampBlock {
    /// The settings, from [`ClampBlock::default`].
    pub fn builder() -> ClampBlockBuilder {
        ClampBlockBuilder {
            inner: Self::default(),
        }
    }

    /// Extent across the rest axis (px), > 0.
    pub fn width_px(&self) -> f64 {
        self.width_px
    }

    /// Extent along the rest axis, behind s = 0 (px), > 0.
    pub fn length_px(&self) -> f64 {
        self.length_px
    }

    /// Grey level, in [0, 255].
    pub fn level(&self) -> f64 {
        self.level
    }
}

/// The settings of a [`ClampBlock`], checked once by [`ClampBlockBuilder::build`].
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub struct ClampBlockBuilder {
    inner: ClampBlock,
}

impl ClampBlockBuilder {
    /// Extent across the rest axis (px), in (0, 100000].
    pub fn width_px(mut self, value: f64) -> Self {
        self.inner.width_px = value;
        self
    }

    /// Extent along the rest axis, behind s = 0 (px), in (0, 100000].
    pub fn length_px(mut self, value: f64) -> Self {
        self.inner.length_px = value;
        self
    }

    /// Grey level, in [0, 255].
    pub fn level(mut self, value: f64) -> Self {
        self.inner.level = value;
        self
    }

    /// The block, checked.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `clamp.width_px`, `clamp.length_px` or
    /// `clamp.level`.
    pub fn build(self) -> Result<ClampBlock> {
        let c = self.inner;
        InvalidParameter::check("clamp.width_px", c.width_px, "a finite width > 0 px", |w| {
            w > 0.0 && w <= 1e5
        })?;
        InvalidParameter::check(
            "clamp.length_px",
            c.length_px,
            "a finite length > 0 px",
            |l| l > 0.0 && l <= 1e5,
        )?;
        check_level("clamp.level", c.level)?;
        Ok(c)
    }
}

/// A gas bubble drifting in front of the strip (hard mode): a disc with a dark rim and a
/// bright core, composited over the strip (it occludes).
///
/// Its centre is `start_px + velocity_px_per_frame · (frame − first_frame)` from
/// `first_frame` on; before that it is absent. Made by [`Bubble::builder`].
///
/// ```
/// use ipmc_vision::synth::Bubble;
///
/// let b = Bubble::builder(12.0, [320.0, 200.0], [0.0, -1.0], 5).rim_level(40.0).build()?;
/// assert_eq!(b.centre_px(7), Some([320.0, 198.0]));
/// assert_eq!(b.centre_px(4), None);
/// assert!(Bubble::builder(1.5, [0.0, 0.0], [0.0, 0.0], 0).build().is_err()); // radius ≤ rim
/// # Ok::<(), ipmc_vision::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bubble {
    radius_px: f64,
    start_px: [f64; 2],
    velocity_px_per_frame: [f64; 2],
    first_frame: usize,
    rim_width_px: f64,
    rim_level: f64,
    core_level: f64,
}

impl Bubble {
    /// A bubble of outer radius `radius_px` centred at `start_px` at `first_frame`, moving
    /// `velocity_px_per_frame`.
    ///
    /// **Assumption.** By default a 2 px rim at level 60 and a core at level 225 (a bubble
    /// refracts the back light: dark outline, bright centre).
    pub fn builder(
        radius_px: f64,
        start_px: [f64; 2],
        velocity_px_per_frame: [f64; 2],
        first_frame: usize,
    ) -> BubbleBuilder {
        BubbleBuilder {
            inner: Self {
                radius_px,
                start_px,
                velocity_px_per_frame,
                first_frame,
                rim_width_px: 2.0,
                rim_level: 60.0,
                core_level: 225.0,
            },
        }
    }

    /// The centre at `frame` (px), or `None` before `first_frame`.
    pub fn centre_px(&self, frame: usize) -> Option<[f64; 2]> {
        let k = frame.checked_sub(self.first_frame)? as f64;
        Some([
            self.start_px[0] + self.velocity_px_per_frame[0] * k,
            self.start_px[1] + self.velocity_px_per_frame[1] * k,
        ])
    }

    /// Outer radius (px), > `rim_width_px`.
    pub fn radius_px(&self) -> f64 {
        self.radius_px
    }

    /// Centre at `first_frame` (px).
    pub fn start_px(&self) -> [f64; 2] {
        self.start_px
    }

    /// Motion of the centre per frame (px).
    pub fn velocity_px_per_frame(&self) -> [f64; 2] {
        self.velocity_px_per_frame
    }

    /// First frame the bubble is in.
    pub fn first_frame(&self) -> usize {
        self.first_frame
    }

    /// Width of the dark rim (px), > 0.
    pub fn rim_width_px(&self) -> f64 {
        self.rim_width_px
    }

    /// Grey level of the rim, in [0, 255].
    pub fn rim_level(&self) -> f64 {
        self.rim_level
    }

    /// Grey level of the core, in [0, 255].
    pub fn core_level(&self) -> f64 {
        self.core_level
    }
}

/// The settings of a [`Bubble`], checked once by [`BubbleBuilder::build`].
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub struct BubbleBuilder {
    inner: Bubble,
}

impl BubbleBuilder {
    /// Width of the dark rim (px), > 0 and < the radius.
    pub fn rim_width_px(mut self, value: f64) -> Self {
        self.inner.rim_width_px = value;
        self
    }

    /// Grey level of the rim, in [0, 255].
    pub fn rim_level(mut self, value: f64) -> Self {
        self.inner.rim_level = value;
        self
    }

    /// Grey level of the core, in [0, 255].
    pub fn core_level(mut self, value: f64) -> Self {
        self.inner.core_level = value;
        self
    }

    /// The bubble, checked.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the first bad setting (`bubble.rim_width_px`,
    /// `bubble.radius_px` — at most 1000 px —, `bubble.start_px`,
    /// `bubble.velocity_px_per_frame`, `bubble.rim_level`, `bubble.core_level`).
    pub fn build(self) -> Result<Bubble> {
        let b = self.inner;
        InvalidParameter::check(
            "bubble.rim_width_px",
            b.rim_width_px,
            "a finite width > 0 px",
            |w| w > 0.0,
        )?;
        InvalidParameter::check(
            "bubble.radius_px",
            b.radius_px,
            "a finite radius > rim_width_px and <= 1000 px",
            |r| r > b.rim_width_px && r <= 1000.0,
        )?;
        for v in b.start_px {
            InvalidParameter::check("bubble.start_px", v, "finite coordinates", |_| true)?;
        }
        for v in b.velocity_px_per_frame {
            InvalidParameter::check(
                "bubble.velocity_px_per_frame",
                v,
                "a finite velocity",
                |_| true,
            )?;
        }
        check_level("bubble.rim_level", b.rim_level)?;
        check_level("bubble.core_level", b.core_level)?;
        Ok(b)
    }
}

/// A sudden jump of the tip (hard mode): from `from_frame` on, the tip's lateral displacement
/// gets `offset_mm` added. Made by [`Jump::new`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jump {
    from_frame: usize,
    offset_mm: f64,
}

/// **Assumption.** Hard mode's jump: from frame 360 (6 s at 60 fps) the tip is 3 mm further
/// toward +lateral, as if the strip slipped in its clamp.
pub const HARD_JUMP: Jump = Jump {
    from_frame: 360,
    offset_mm: 3.0,
};

impl Jump {
    /// `offset_mm` (finite) added to the tip's lateral displacement from `from_frame` on.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `jump.offset_mm` when it is not finite.
    pub fn new(from_frame: usize, offset_mm: f64) -> Result<Self> {
        InvalidParameter::check("jump.offset_mm", offset_mm, "a finite offset", |_| true)?;
        Ok(Self {
            from_frame,
            offset_mm,
        })
    }

    /// First frame with the offset.
    pub fn from_frame(&self) -> usize {
        self.from_frame
    }

    /// Extra lateral displacement (mm), finite.
    pub fn offset_mm(&self) -> f64 {
        self.offset_mm
    }
}
