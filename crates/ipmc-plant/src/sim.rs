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

/// A transfer function simulated in transposed direct form II: O(order) per sample, no
/// allocation after construction. Build it with [`crate::TransferFunction::simulator`].
///
/// `y[n] = b[0] u[n] + s[0]`, then each state `s[i] = b[i+1] u[n] − a[i+1] y[n] + s[i+1]`.
/// For a strictly proper system `b[0] = 0`, so the next output is one multiply-add away from
/// the current one, the shortest dependency chain a recursive filter can have.
#[derive(Debug, Clone, PartialEq)]
pub struct Filter {
    b: Vec<f64>,
    a: Vec<f64>,
    s: Vec<f64>,
}

impl Filter {
    /// `b` and `a` of equal length, `a[0] = 1` (the caller normalises).
    pub(crate) fn new(b: &[f64], a: &[f64]) -> Self {
        debug_assert_eq!(b.len(), a.len());
        let order = a.len() - 1;
        Self {
            b: b.to_vec(),
            a: a.to_vec(),
            s: vec![0.0; order.max(1)],
        }
    }

    /// The order of the filter.
    pub fn order(&self) -> usize {
        self.a.len() - 1
    }
}

impl DiscreteSystem for Filter {
    #[inline]
    fn step(&mut self, u: f64) -> f64 {
        let n = self.a.len() - 1;
        if n == 0 {
            return self.b[0] * u;
        }
        let y = self.b[0] * u + self.s[0];
        for i in 0..n - 1 {
            self.s[i] = self.s[i + 1] + u * self.b[i + 1] - y * self.a[i + 1];
        }
        self.s[n - 1] = self.b[n] * u - self.a[n] * y;
        y
    }

    #[inline]
    fn output(&self) -> f64 {
        if self.order() == 0 { 0.0 } else { self.s[0] }
    }

    fn reset(&mut self) {
        self.s.fill(0.0);
    }
}
