//! The detector's settings.

use crate::Result;
use crate::evidence::EvidenceOptions;
use crate::pixels::Polarity;
use ipmc_plant::InvalidParameter;

/// Settings of the detector. Most are learnt from the footage by the route learner
/// ([`crate::route`]); the defaults suit a ~3 px thick strip and are only a starting point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorOptions {
    /// Strip darker or brighter than the background.
    pub(crate) polarity: Polarity,
    /// The coarse search: the centre-surround evidence filter ([`crate::evidence`]); its
    /// polarity is kept equal to [`DetectorOptions::polarity`] by the detector.
    pub(crate) evidence: EvidenceOptions,
    /// The strip's width across (px) the other sizes were derived from.
    pub(crate) width_px: f64,
    /// Half-width of the band around the centreline holding the strip (px): half the strip's
    /// measured width plus the edges' blur.
    pub(crate) half_band_px: f64,
    /// Half-width of the band's core (px), ≤ `half_band_px`: the centreline and the masses are
    /// summed over `|t| ≤ core` only — the cross-section with its blur, without the band's
    /// margin of pure noise. Truncating the same profile for the mass per length and the mass
    /// past the end leaves their ratio, the end, unbiased. 0 uses the whole band.
    pub(crate) core_half_px: f64,
    /// Width of the background flanks each side of the band (px) used for the background plane.
    pub(crate) flank_px: f64,
    /// Length of strip before the end over which the centreline parabola is fitted (px): long
    /// enough to average the noise of many cross-sections, short enough for the strip's arc to
    /// be a parabola; the part outside the frame is left out.
    pub(crate) fit_length_px: f64,
    /// How far beyond the end the box reaches (px): the end's blur plus room to see clutter.
    pub(crate) beyond_px: f64,
    /// Distance inside the end where the strip is at full mass (px): anti-aliasing (½ px) plus
    /// 3σ of the optical blur. The mass beyond it, over the mass per length just before it,
    /// places the end.
    pub(crate) end_gap_px: f64,
    /// Length of strip before [`DetectorOptions::end_gap_px`] over which the mass per length is
    /// measured (px).
    pub(crate) mass_length_px: f64,
    /// Sampling stride across the strip (px, ≥ 1): a strip hundreds of pixels wide is read on
    /// every `stride`-th line across it (every pixel along it), so the work grows with its
    /// length, not its area.
    pub(crate) stride_px: u32,
    /// Learnt strip mass per pixel of length divided by the local background level (flicker
    /// cancels in the ratio); `None` before learning (no mass check).
    pub(crate) mass_ratio: Option<f64>,
    /// Allowed relative deviation of the mass ratio from the learnt one (0.3 = ±30 %): partial
    /// occlusion or a merged object changes it by more; flicker and noise change it by less.
    pub(crate) mass_tolerance: f64,
    /// Noise σ of the footage in grey levels (sets the clutter test and the quality figure).
    pub(crate) noise_sigma: f64,
    /// Learnt strip contrast (grey levels, positive).
    pub(crate) contrast: f64,
    /// Largest RMS (grey levels) of the background flanks about their fitted surface before a
    /// detection is rejected as [`Miss::Clutter`]. `None` uses 2σ + 6 % of the contrast; the
    /// route learner sets 1.5 × the median seen while learning + 1 grey level, so it adapts
    /// to the footage's own noise and texture (a bubble rim beside the end adds far more).
    pub(crate) flank_rms_limit: Option<f64>,
    /// Least [`TipFit::snr`] of an accepted end: below it the evidence is too weak to be
    /// trusted and the detection is a [`Miss::NoStrip`]. Default 3.
    pub(crate) min_snr: f64,
}

impl Default for DetectorOptions {
    fn default() -> Self {
        Self {
            polarity: Polarity::Dark,
            evidence: EvidenceOptions::default(),
            width_px: 3.0,
            half_band_px: 4.0,
            core_half_px: 0.0,
            flank_px: 4.0,
            fit_length_px: 24.0,
            beyond_px: 6.0,
            end_gap_px: 2.5,
            mass_length_px: 8.0,
            stride_px: 1,
            mass_ratio: None,
            mass_tolerance: 0.3,
            noise_sigma: 4.0,
            contrast: 100.0,
            flank_rms_limit: None,
            min_snr: 3.0,
        }
    }
}

impl DetectorOptions {
    /// A builder from the defaults ([`DetectorOptions::default`]).
    pub fn builder() -> DetectorOptionsBuilder {
        DetectorOptionsBuilder {
            inner: Self::default(),
        }
    }

    /// A builder starting from these settings (e.g. [`DetectorOptions::for_strip`]'s), to
    /// change some of them.
    pub fn to_builder(&self) -> DetectorOptionsBuilder {
        DetectorOptionsBuilder { inner: *self }
    }

    /// Strip darker or brighter than the background.
    pub fn polarity(&self) -> Polarity {
        self.polarity
    }

    /// The coarse search: the centre-surround evidence filter ([`crate::evidence`]); its
    /// polarity is kept equal to [`DetectorOptions::polarity`] by the detector.
    pub fn evidence(&self) -> EvidenceOptions {
        self.evidence
    }

    /// The strip's width across (px) the other sizes were derived from.
    pub fn width_px(&self) -> f64 {
        self.width_px
    }

    /// Half-width of the band around the centreline holding the strip (px): half the strip's
    /// measured width plus the edges' blur.
    pub fn half_band_px(&self) -> f64 {
        self.half_band_px
    }

    /// Half-width of the band's core (px), ≤ `half_band_px`: the centreline and the masses are
    /// summed over `|t| ≤ core` only — the cross-section with its blur, without the band's
    /// margin of pure noise. Truncating the same profile for the mass per length and the mass
    /// past the end leaves their ratio, the end, unbiased. 0 uses the whole band.
    pub fn core_half_px(&self) -> f64 {
        self.core_half_px
    }

    /// Width of the background flanks each side of the band (px) used for the background plane.
    pub fn flank_px(&self) -> f64 {
        self.flank_px
    }

    /// Length of strip before the end over which the centreline parabola is fitted (px): long
    /// enough to average the noise of many cross-sections, short enough for the strip's arc to
    /// be a parabola; the part outside the frame is left out.
    pub fn fit_length_px(&self) -> f64 {
        self.fit_length_px
    }

    /// How far beyond the end the box reaches (px): the end's blur plus room to see clutter.
    pub fn beyond_px(&self) -> f64 {
        self.beyond_px
    }

    /// Distance inside the end where the strip is at full mass (px): anti-aliasing (½ px) plus
    /// 3σ of the optical blur. The mass beyond it, over the mass per length just before it,
    /// places the end.
    pub fn end_gap_px(&self) -> f64 {
        self.end_gap_px
    }

    /// Length of strip before [`DetectorOptions::end_gap_px`] over which the mass per length is
    /// measured (px).
    pub fn mass_length_px(&self) -> f64 {
        self.mass_length_px
    }

    /// Sampling stride across the strip (px, ≥ 1): a strip hundreds of pixels wide is read on
    /// every `stride`-th line across it (every pixel along it), so the work grows with its
    /// length, not its area.
    pub fn stride_px(&self) -> u32 {
        self.stride_px
    }

    /// Learnt strip mass per pixel of length divided by the local background level (flicker
    /// cancels in the ratio); `None` before learning (no mass check).
    pub fn mass_ratio(&self) -> Option<f64> {
        self.mass_ratio
    }

    /// Allowed relative deviation of the mass ratio from the learnt one (0.3 = ±30 %): partial
    /// occlusion or a merged object changes it by more; flicker and noise change it by less.
    pub fn mass_tolerance(&self) -> f64 {
        self.mass_tolerance
    }

    /// Noise σ of the footage in grey levels (sets the clutter test and the quality figure).
    pub fn noise_sigma(&self) -> f64 {
        self.noise_sigma
    }

    /// Learnt strip contrast (grey levels, positive).
    pub fn contrast(&self) -> f64 {
        self.contrast
    }

    /// Largest RMS (grey levels) of the background flanks about their fitted surface before a
    /// detection is rejected as [`Miss::Clutter`](super::Miss::Clutter). `None` uses 2σ + 6 % of the contrast; the
    /// route learner sets 1.5 × the median seen while learning + 1 grey level, so it adapts
    /// to the footage's own noise and texture (a bubble rim beside the end adds far more).
    pub fn flank_rms_limit(&self) -> Option<f64> {
        self.flank_rms_limit
    }

    /// Least [`TipFit::snr`](super::TipFit::snr) of an accepted end: below it the evidence is too weak to be
    /// trusted and the detection is a [`Miss::NoStrip`](super::Miss::NoStrip). Default 3.
    pub fn min_snr(&self) -> f64 {
        self.min_snr
    }
}

/// Builds a [`DetectorOptions`]: starts from the defaults, one setter per setting, every setting
/// checked once by [`DetectorOptionsBuilder::build`].
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub struct DetectorOptionsBuilder {
    inner: DetectorOptions,
}

impl DetectorOptionsBuilder {
    /// Sets [`DetectorOptions::polarity`].
    pub fn polarity(mut self, value: Polarity) -> Self {
        self.inner.polarity = value;
        self
    }

    /// Sets [`DetectorOptions::evidence`].
    pub fn evidence(mut self, value: EvidenceOptions) -> Self {
        self.inner.evidence = value;
        self
    }

    /// Sets [`DetectorOptions::width_px`].
    pub fn width_px(mut self, value: f64) -> Self {
        self.inner.width_px = value;
        self
    }

    /// Sets [`DetectorOptions::half_band_px`].
    pub fn half_band_px(mut self, value: f64) -> Self {
        self.inner.half_band_px = value;
        self
    }

    /// Sets [`DetectorOptions::core_half_px`].
    pub fn core_half_px(mut self, value: f64) -> Self {
        self.inner.core_half_px = value;
        self
    }

    /// Sets [`DetectorOptions::flank_px`].
    pub fn flank_px(mut self, value: f64) -> Self {
        self.inner.flank_px = value;
        self
    }

    /// Sets [`DetectorOptions::fit_length_px`].
    pub fn fit_length_px(mut self, value: f64) -> Self {
        self.inner.fit_length_px = value;
        self
    }

    /// Sets [`DetectorOptions::beyond_px`].
    pub fn beyond_px(mut self, value: f64) -> Self {
        self.inner.beyond_px = value;
        self
    }

    /// Sets [`DetectorOptions::end_gap_px`].
    pub fn end_gap_px(mut self, value: f64) -> Self {
        self.inner.end_gap_px = value;
        self
    }

    /// Sets [`DetectorOptions::mass_length_px`].
    pub fn mass_length_px(mut self, value: f64) -> Self {
        self.inner.mass_length_px = value;
        self
    }

    /// Sets [`DetectorOptions::stride_px`].
    pub fn stride_px(mut self, value: u32) -> Self {
        self.inner.stride_px = value;
        self
    }

    /// Sets [`DetectorOptions::mass_ratio`].
    pub fn mass_ratio(mut self, value: Option<f64>) -> Self {
        self.inner.mass_ratio = value;
        self
    }

    /// Sets [`DetectorOptions::mass_tolerance`].
    pub fn mass_tolerance(mut self, value: f64) -> Self {
        self.inner.mass_tolerance = value;
        self
    }

    /// Sets [`DetectorOptions::noise_sigma`].
    pub fn noise_sigma(mut self, value: f64) -> Self {
        self.inner.noise_sigma = value;
        self
    }

    /// Sets [`DetectorOptions::contrast`].
    pub fn contrast(mut self, value: f64) -> Self {
        self.inner.contrast = value;
        self
    }

    /// Sets [`DetectorOptions::flank_rms_limit`].
    pub fn flank_rms_limit(mut self, value: Option<f64>) -> Self {
        self.inner.flank_rms_limit = value;
        self
    }

    /// Sets [`DetectorOptions::min_snr`].
    pub fn min_snr(mut self, value: f64) -> Self {
        self.inner.min_snr = value;
        self
    }

    /// The settings, checked.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) naming the first setting out of
    /// its range.
    pub fn build(self) -> Result<DetectorOptions> {
        self.inner.check()?;
        Ok(self.inner)
    }
}

impl DetectorOptions {
    /// Checks every setting (sizes finite and in range, the evidence's settings).
    pub(crate) fn check(&self) -> Result<()> {
        let positive = |name, v: f64| {
            InvalidParameter::check(name, v, "a finite value > 0 (px)", |v| v > 0.0).map(|_| ())
        };
        let non_negative = |name, v: f64| {
            InvalidParameter::check(name, v, "a finite value >= 0", |v| v >= 0.0).map(|_| ())
        };
        positive("width_px", self.width_px)?;
        positive("half_band_px", self.half_band_px)?;
        non_negative("core_half_px", self.core_half_px)?;
        positive("flank_px", self.flank_px)?;
        positive("fit_length_px", self.fit_length_px)?;
        non_negative("beyond_px", self.beyond_px)?;
        non_negative("end_gap_px", self.end_gap_px)?;
        positive("mass_length_px", self.mass_length_px)?;
        InvalidParameter::check(
            "stride_px",
            f64::from(self.stride_px),
            "at least 1 px",
            |v| v >= 1.0,
        )?;
        if let Some(r) = self.mass_ratio {
            InvalidParameter::check("mass_ratio", r, "a finite value > 0", |v| v > 0.0)?;
        }
        non_negative("mass_tolerance", self.mass_tolerance)?;
        non_negative("noise_sigma", self.noise_sigma)?;
        non_negative("contrast", self.contrast)?;
        if let Some(l) = self.flank_rms_limit
            && (l.is_nan() || l < 0.0)
        {
            return Err(InvalidParameter::new(
                "flank_rms_limit",
                l,
                "a value >= 0 (may be infinite)",
            )
            .into());
        }
        non_negative("min_snr", self.min_snr)?;
        self.evidence.check()
    }
}

impl DetectorOptions {
    /// The settings for a strip `width_px` wide whose edges spread over `edge_sigma_px` (the
    /// optical blur's σ with the pixel's own ½ px folded in), with footage noise
    /// `noise_sigma`: every size derived from the two.
    pub fn for_strip(width_px: f64, edge_sigma_px: f64, noise_sigma: f64) -> Self {
        let w = width_px.max(1.0);
        let blur = edge_sigma_px.clamp(0.3, 5.0);
        // Full mass 3σ of blur inside the end (plus the anti-aliased half pixel).
        let end_gap_px = (0.5 + 3.0 * blur).max(2.5);
        // The band: the cross-section and its blur tails (the measured width holds the blur
        // once; 2σ + ⅓ px more covers the tails and the anti-aliased rim) — or, for a wide
        // strip, a tenth of its width ([`LATERAL_CAPTURE_FRAC`]): a band that truncates the
        // cross-section moves the centreline only half way per pass, and the lateral miss of
        // a start (the motion left unpredicted) grows with the strip's size in pixels.
        let half_band_px = 0.5 * w + (0.3 + 2.0 * blur).max(1.5).max(lateral_capture_px(w));
        // Wide strips are read on every stride-th line: ~24 lines across the band.
        let stride_px = ((2.0 * half_band_px / 24.0).floor() as u32).max(1);
        let flank_px = (4.0f64).max(0.15 * w).max(2.0 * f64::from(stride_px));
        // Thin strips need many cross-sections (8 widths, ≥ 36 px); a wide one's
        // cross-sections each hold many pixels, so a length of about half its width suffices
        // — and a frame tilted by θ moves the strip's far end θ·L across, which the band's
        // lateral capture (a tenth of the width) must hold.
        let fit_length_px = (8.0 * w)
            .min(24.0 + (1.5 * w).min(48.0 + 0.5 * w))
            .max(36.0);
        Self {
            width_px: w,
            half_band_px,
            flank_px,
            fit_length_px,
            // Past the end: the band's half-width (a quarter of the width for a wide strip:
            // another object continuing the strip shows within that), at least the blur's reach.
            beyond_px: (half_band_px + 2.0)
                .min(0.25 * w + 10.0)
                .max(6.0)
                .max(2.0 * end_gap_px),
            end_gap_px,
            mass_length_px: (8.0f64).max(2.0 * end_gap_px).max(0.25 * w),
            stride_px,
            noise_sigma,
            ..Self::default()
        }
    }
}

/// Fraction of a strip's width by which a start may miss its centreline and still hold the
/// whole cross-section in the band (the band's margin for wide strips).
pub const LATERAL_CAPTURE_FRAC: f64 = 0.1;

/// The band's lateral margin for capture (px): [`LATERAL_CAPTURE_FRAC`] of the width.
pub fn lateral_capture_px(width_px: f64) -> f64 {
    LATERAL_CAPTURE_FRAC * width_px.max(0.0)
}

impl DetectorOptions {
    /// The settings for the coarse level of block size `f`: every size divided by f, the
    /// noise by f (a block mean of f² pixels), the same contrast; no mass or clutter test of
    /// its own (the full-resolution refinement checks the end).
    pub fn coarse(&self, f: u32) -> DetectorOptions {
        let k = f64::from(f.max(1));
        let mut p = DetectorOptions::for_strip(self.width_px / k, 0.6, self.noise_sigma / k);
        let b = ((f64::from(self.evidence.box_px) / k).round() as u32 / 2 * 2).max(2);
        p.polarity = self.polarity;
        p.evidence = EvidenceOptions {
            box_px: b,
            ..self.evidence
        };
        p.contrast = self.contrast;
        p.mass_ratio = None;
        p.flank_rms_limit = Some(f64::INFINITY);
        p.min_snr = self.min_snr;
        p
    }
}
