//! Per-sample simulation: the [`DiscreteSystem`] trait.

/// A discrete-time single-input single-output system simulated one sample at a time.
///
/// # Contract
/// `step(u[n])` returns `y[n]` and advances the internal state from `x[n]` to `x[n+1]`.
/// For a *strictly proper* system (every IPMC plant in this crate) `y[n]` depends on
/// `u[0..n-1]` only, so [`DiscreteSystem::output`] gives `y[n]` before `u[n]` is known: a
/// feedback loop measures `y = sys.output()`, computes `u`, then calls `sys.step(u)`.
/// Implementations do no allocation in `step`.
pub trait DiscreteSystem {
    /// Applies `u` (the input at the current sample `n`), returns `y[n]` and advances one sample.
    fn step(&mut self, u: f64) -> f64;

    /// The part of `y[n]` that does not depend on `u[n]` (`C x[n]` in state-space terms).
    /// For a strictly proper system this is `y[n]` itself.
    fn output(&self) -> f64;

    /// Returns the state to zero (the system at rest).
    fn reset(&mut self);

    /// Runs `step` over `u`, writing `y[n]` for each `u[n]` into `y` (the shorter length wins).
    fn simulate_into(&mut self, u: &[f64], y: &mut [f64]) {
        for (yn, &un) in y.iter_mut().zip(u) {
            *yn = self.step(un);
        }
    }
}
