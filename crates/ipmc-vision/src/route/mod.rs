//! Route learning: the area the strip sweeps, the path of its free end, and the small
//! overlapping search regions that cover that path.
//!
//! [`RouteLearner`] takes the first frames of a run (a low-frequency sinusoid is ideal: the
//! strip sweeps its whole range at a speed the camera follows) and [`RouteLearner::finish`]
//! gives a [`Route`]:
//!
//! 1. **Noise**: σ from the median absolute horizontal difference of the first frame (robust to
//!    the strip and to smooth texture).
//! 2. **Swept area R**: per-pixel max − min over the frames; pixels that changed by more than
//!    max(8σ, 40 % of the strip's contrast) — above noise and ±10 % flicker — were crossed by
//!    the strip.
//! 3. **Direction of the free end and polarity**: the detector is tried on a dozen learning
//!    frames for each candidate direction (R's principal axes and the image axes, both signs)
//!    and for a dark and a bright strip; the pair that finds a strip end pointing that way in
//!    the most frames wins. Nothing assumes a vertical strip, and another moving object (a
//!    bubble) cannot win, because it has no strip end. [`RouteOptions::outward`] fixes the
//!    direction when it is known.
//! 4. **Free-end path**: the detector ([`crate::detect`]) run on R in each learning frame; the
//!    detections also teach the detector the strip's polarity, width, contrast and mass per
//!    length.
//! 5. **Regions C**: squares of [`RouteOptions::region_px`] centred along the path, each
//!    sharing [`RouteOptions::overlap`] of its side with the next, so the free end always lies
//!    well inside at least one.

mod axis;
mod frames;
mod learner;
mod mask;
mod options;
mod regions;
mod scan;
mod stats;
#[cfg(test)]
mod tests;

pub use frames::LearningFrames;
pub use learner::RouteLearner;
pub use options::{RouteOptions, RouteOptionsBuilder};
pub use regions::{Region, Route};
