//! The learning frames, read again.

use image::GrayImage;

use crate::Result;

/// The learning frames, read again: [`RouteLearner::finish`](super::RouteLearner::finish) visits them more than once
/// (the direction and polarity, then the path), so the learner itself keeps no frame.
///
/// A `Vec` or a slice of frames (`&mut &frames[..n]`) is one; a stream read once is replayed
/// from a spool ([`crate::pipeline`] does that).
pub trait LearningFrames {
    /// Calls `f(index, frame)` for every `step`-th learning frame (`step` ≥ 1) in order, from
    /// the first (index 0).
    ///
    /// # Errors
    /// Whatever reading a frame again can fail with.
    fn visit(&mut self, step: usize, f: &mut dyn FnMut(usize, &GrayImage)) -> Result<()>;
}

impl LearningFrames for &[GrayImage] {
    fn visit(&mut self, step: usize, f: &mut dyn FnMut(usize, &GrayImage)) -> Result<()> {
        for (i, frame) in self.iter().enumerate().step_by(step.max(1)) {
            f(i, frame);
        }
        Ok(())
    }
}

impl LearningFrames for Vec<GrayImage> {
    fn visit(&mut self, step: usize, f: &mut dyn FnMut(usize, &GrayImage)) -> Result<()> {
        self.as_slice().visit(step, f)
    }
}
