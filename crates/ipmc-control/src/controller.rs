//! The [`Controller`] trait: one `update` per sample.

/// A discrete-time controller run once per sample: given the reference `r[n]` and the
/// measurement `y[n]`, return the command `u[n]`.
///
/// Implementations do no allocation in `update`. The command they return is what the
/// controller *wants*; a closed-loop simulation clamps it to the drive limit. Controllers that
/// clamp internally (the paper's PID) say so.
pub trait Controller {
    /// The command for this sample.
    fn update(&mut self, r: f64, y: f64) -> f64;

    /// Back to the initial state (integrators, filters, adaptive parameters).
    fn reset(&mut self);

    /// Adaptive parameters, for recording (empty for fixed-gain controllers).
    fn parameters(&self) -> &[f64] {
        &[]
    }
}
