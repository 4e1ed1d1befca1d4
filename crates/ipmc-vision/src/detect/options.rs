//! The detector's settings.

use crate::evidence::EvidenceOptions;
use crate::pixels::Polarity;

/// Settings of the detector. Most are learnt from the footage by the route learner
/// ([`crate::route`]); the defaults suit a ~3 px thick strip and are only a starting point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorOptions {
    /// Strip darker or brighter than the background.
    pub polarity: Polarity,
    /// The coarse search: the centre-surround evidence filter ([`crate::evidence`]); its
    /// polarity is kept equal to [`DetectorOptions::polarity`] by the detector.
    pub evidence: EvidenceOptions,
    /// The strip's width across (px) the other sizes were derived from.
    pub width_px: f64,
    /// Half-width of the band around the centreline holding the strip (px): half the strip's
    /// measured width plus the edges' blur.
    pub half_band_px: f64,
    /// Half-width of the band's core (px), ≤ `half_band_px`: the centreline and the masses are
    /// summed over `|t| ≤ core` only — the cross-section with its blur, without the band's
    /// margin of pure noise. Truncating the same profile for the mass per length and the mass
    /// past the end leaves their ratio, the end, unbiased. 0 uses the whole band.
    pub core_half_px: f64,
    /// Width of the background flanks each side of the band (px) used for the background plane.
    pub flank_px: f64,
    /// Length of strip before the end over which the centreline parabola is fitted (px): long
    /// enough to average the noise of many cross-sections, short enough for the strip's arc to
    /// be a parabola; the part outside the frame is left out.
    pub fit_length_px: f64,
    /// How far beyond the end the box reaches (px): the end's blur plus room to see clutter.
    pub beyond_px: f64,
    /// Distance inside the end where the strip is at full mass (px): anti-aliasing (½ px) plus
    /// 3σ of the optical blur. The mass beyond it, over the mass per length just before it,
    /// places the end.
    pub end_gap_px: f64,
    /// Length of strip before [`DetectorOptions::end_gap_px`] over which the mass per length is
    /// measured (px).
    pub mass_length_px: f64,
    /// Sampling stride across the strip (px, ≥ 1): a strip hundreds of pixels wide is read on
    /// every `stride`-th line across it (every pixel along it), so the work grows with its
    /// length, not its area.
    pub stride_px: u32,
    /// Learnt strip mass per pixel of length divided by the local background level (flicker
    /// cancels in the ratio); `None` before learning (no mass check).
    pub mass_ratio: Option<f64>,
    /// Allowed relative deviation of the mass ratio from the learnt one (0.3 = ±30 %): partial
    /// occlusion or a merged object changes it by more; flicker and noise change it by less.
    pub mass_tolerance: f64,
    /// Noise σ of the footage in grey levels (sets the clutter test and the quality figure).
    pub noise_sigma: f64,
    /// Learnt strip contrast (grey levels, positive).
    pub contrast: f64,
    /// Largest RMS (grey levels) of the background flanks about their fitted surface before a
    /// detection is rejected as [`Miss::Clutter`]. `None` uses 2σ + 6 % of the contrast; the
    /// route learner sets 1.5 × the median seen while learning + 1 grey level, so it adapts
    /// to the footage's own noise and texture (a bubble rim beside the end adds far more).
    pub flank_rms_limit: Option<f64>,
    /// Least [`TipFit::snr`] of an accepted end: below it the evidence is too weak to be
    /// trusted and the detection is a [`Miss::NoStrip`]. Default 3.
    pub min_snr: f64,
}

impl Default for DetectorOptions {
    fn default() -> Self {
        Self {
            polarity: Polarity::Dark,
            evidence: EvidenceOptions {
                box_px: 4,
                threshold: 20.0,
                polarity: Polarity::Dark,
            },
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
