//! The words the detector and its evidence filter share: a rectangle of pixels ([`Window`])
//! and whether the strip is darker or brighter than its background ([`Polarity`]).
//!
//! A leaf module (it calls nothing else in the crate) so that [`crate::detect`] can call
//! [`crate::evidence`] without the evidence filter calling back into the detector. Both types
//! are public as `ipmc_vision::detect::{Window, Polarity}`.

use image::GrayImage;

/// A rectangle of pixels, half-open: columns `x0..x1`, rows `y0..y1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Window {
    /// First column.
    pub x0: u32,
    /// First row.
    pub y0: u32,
    /// One past the last column.
    pub x1: u32,
    /// One past the last row.
    pub y1: u32,
}

impl Window {
    /// The whole image.
    pub fn full(img: &GrayImage) -> Self {
        Self {
            x0: 0,
            y0: 0,
            x1: img.width(),
            y1: img.height(),
        }
    }

    /// The square of side `size_px` centred on `centre_px`, clipped to a `width`×`height`
    /// image (possibly empty if it lies outside).
    pub fn centred(centre_px: [f64; 2], size_px: f64, width: u32, height: u32) -> Self {
        let half = 0.5 * size_px;
        let clip = |v: f64, max: u32| -> u32 {
            if v.is_nan() || v <= 0.0 {
                0
            } else {
                (v.round() as u64).min(u64::from(max)) as u32
            }
        };
        Self {
            x0: clip(centre_px[0] - half, width),
            y0: clip(centre_px[1] - half, height),
            x1: clip(centre_px[0] + half, width),
            y1: clip(centre_px[1] + half, height),
        }
    }

    /// The smallest window holding both.
    pub fn union(&self, other: &Window) -> Window {
        if self.is_empty() {
            return *other;
        }
        if other.is_empty() {
            return *self;
        }
        Window {
            x0: self.x0.min(other.x0),
            y0: self.y0.min(other.y0),
            x1: self.x1.max(other.x1),
            y1: self.y1.max(other.y1),
        }
    }

    /// Width (px).
    pub fn width(&self) -> u32 {
        self.x1.saturating_sub(self.x0)
    }

    /// Height (px).
    pub fn height(&self) -> u32 {
        self.y1.saturating_sub(self.y0)
    }

    /// Number of pixels.
    pub fn area(&self) -> u64 {
        u64::from(self.width()) * u64::from(self.height())
    }

    /// True when it holds no pixel.
    pub fn is_empty(&self) -> bool {
        self.width() == 0 || self.height() == 0
    }

    /// Whether the point (x, y) in pixel coordinates lies inside (pixel footprints included).
    pub fn contains(&self, p: [f64; 2]) -> bool {
        p[0] >= f64::from(self.x0) - 0.5
            && p[0] < f64::from(self.x1) - 0.5
            && p[1] >= f64::from(self.y0) - 0.5
            && p[1] < f64::from(self.y1) - 0.5
    }
}

/// Whether the strip is darker (back-lit, the usual case) or brighter than its background.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Polarity {
    /// The strip is darker than the background.
    #[default]
    Dark,
    /// The strip is brighter than the background.
    Bright,
}

impl Polarity {
    /// +1 for dark (darkness = background − intensity), −1 for bright.
    pub fn sign(self) -> f64 {
        match self {
            Polarity::Dark => 1.0,
            Polarity::Bright => -1.0,
        }
    }
}
