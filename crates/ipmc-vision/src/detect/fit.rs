//! What a detection returns: a located free end, or why none was found.

/// Why a detection was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub enum Miss {
    /// No feature edge in the window.
    NoEdges,
    /// The fitting box around the candidate leaves the frame.
    OutOfFrame,
    /// No strip mass where the edges are (wrong polarity, or an edge of something else).
    NoStrip,
    /// The background flanks are not smooth: something (a bubble) is next to the end.
    Clutter,
    /// Mass per length unlike the learnt strip: the end is partly hidden or merged.
    Mass,
    /// Mass beyond the end: another object continues past it.
    Beyond,
    /// The iteration did not settle.
    NoConvergence,
    /// An end far from where the strip was predicted, not yet confirmed by the next frame:
    /// a faint strip's noise can pass every check once, the strip's end passes twice.
    Unconfirmed,
    /// An end off the learnt path of the free end (along the strip, inside or beyond it).
    OffPath,
}

impl std::fmt::Display for Miss {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Miss::NoEdges => "no edges",
            Miss::OutOfFrame => "fit box leaves the frame",
            Miss::NoStrip => "no strip mass",
            Miss::Clutter => "clutter next to the end",
            Miss::Mass => "mass per length unlike the strip",
            Miss::Beyond => "mass beyond the end",
            Miss::NoConvergence => "no convergence",
            Miss::Unconfirmed => "far from the prediction, awaiting confirmation",
            Miss::OffPath => "off the learnt path of the free end",
        })
    }
}

/// A located free end.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct TipFit {
    /// Tip x (px): the centre of the free end, on the centreline.
    pub x_px: f64,
    /// Tip y (px).
    pub y_px: f64,
    /// Unit direction of the strip at its end, pointing out of the free end.
    pub axis: [f64; 2],
    /// Strip mass per pixel of length (grey levels × px).
    pub mass_per_px: f64,
    /// Local background level (grey levels).
    pub background: f64,
    /// RMS of the flank pixels about their plane (grey levels).
    pub flank_rms: f64,
    /// Width of the strip's cross-section: √12 × its weighted standard deviation (px); blur
    /// widens it slightly.
    pub width_px: f64,
    /// Iterations used.
    pub iterations: u32,
    /// The centreline's curvature at the end (px⁻¹): t = γ·s² in the frame of the end and
    /// [`TipFit::axis`].
    pub curvature_per_px: f64,
    /// The quality figure: the strip's mass per length over its noise, `λ / (σ·√(2·half
    /// band))` — the cross-section's contrast in noise σ. Weak evidence has a low value.
    pub snr: f64,
}

impl TipFit {
    /// Mass per length over background, the flicker-free signature of the strip.
    pub fn mass_ratio(&self) -> f64 {
        self.mass_per_px / self.background.abs().max(1.0)
    }
}
