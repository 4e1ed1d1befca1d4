//! The one exact zero-order-hold integrator of the fits at a recording's own time stamps: the
//! input `u[j]` is held from `t[j] + delay` to `t[j + 1] + delay` (0 before `t[0] + delay`:
//! the model starts from rest), and the state is advanced exactly across each piece, the
//! delayed breakpoints that fall between two time stamps splitting the interval.
//!
//! Every model family is a linear state `x' = A x + B v` and takes the same step,
//! `x ← Φ(h) x + Γ(h) v` with `Φ(h) = e^(A h)` and `Γ(h) = ∫₀ʰ e^(A s) B ds` ([`ZohStep`]). A
//! family only says how to build that pair for a step length ([`Discretise`]): the
//! continuous-time cascade through a matrix exponential, the grey box's modes (a diagonal `A`
//! with one 2 × 2 block) in closed form, which is the same exponential written out.

/// A linear state `x' = A x + B v` whose exact zero-order-hold pair `(Φ(h), Γ(h))` can be
/// built for a step length.
pub(crate) trait Discretise {
    /// Step lengths closer than this (relative) share their `(Φ, Γ)`. Frame times `k / fps`
    /// differ by the same interval only to rounding (a few 1e-13 of it over a minute); the
    /// error of sharing is below 1e-11 of a step's change, far under any measurement's.
    const SAME_STEP: f64 = 1e-11;

    /// The state's dimension `n`.
    fn order(&self) -> usize;

    /// Writes `Φ(h)` (row-major, `n × n`) into `phi` and `Γ(h)` into `gamma`, for `h > 0`;
    /// false when the pair is not defined (not finite).
    fn discretise(&self, h: f64, phi: &mut [f64], gamma: &mut [f64]) -> bool;
}

/// How many step lengths keep their `(Φ, Γ)`: a camera's frame interval repeats, and a delay
/// splits it into two alternating sub-steps.
const SLOTS: usize = 2;

/// A state advanced exactly by `x ← Φ(h) x + Γ(h) v`, the pairs of the last [`SLOTS`] step
/// lengths kept (allocated once, at [`ZohStep::new`]).
pub(crate) struct ZohStep<D> {
    system: D,
    n: usize,
    x: Vec<f64>,
    tmp: Vec<f64>,
    /// The step length of each slot (NaN: empty).
    h: [f64; SLOTS],
    /// `SLOTS` matrices `Φ`, row-major.
    phi: Vec<f64>,
    /// `SLOTS` vectors `Γ`.
    gamma: Vec<f64>,
    /// The slot used last, and the one replaced next.
    last: usize,
    next: usize,
}

impl<D: Discretise> ZohStep<D> {
    /// The system at rest.
    pub(crate) fn new(system: D) -> Self {
        let n = system.order();
        Self {
            system,
            n,
            x: vec![0.0; n],
            tmp: vec![0.0; n],
            h: [f64::NAN; SLOTS],
            phi: vec![0.0; SLOTS * n * n],
            gamma: vec![0.0; SLOTS * n],
            last: 0,
            next: 0,
        }
    }

    /// The state.
    #[inline]
    pub(crate) fn state(&self) -> &[f64] {
        &self.x
    }

    /// The slot holding the pair of `h`, built if no slot holds it; `None` when it is not
    /// defined.
    #[inline]
    fn slot(&mut self, h: f64) -> Option<usize> {
        let same = |c: f64| (c - h).abs() <= D::SAME_STEP * h;
        if same(self.h[self.last]) {
            return Some(self.last);
        }
        if let Some(s) = (0..SLOTS).find(|&s| same(self.h[s])) {
            return Some(s);
        }
        // Replace in turn, never the slot used last.
        let mut s = self.next;
        if s == self.last {
            s = (s + 1) % SLOTS;
        }
        let n = self.n;
        self.h[s] = f64::NAN;
        let ok = self.system.discretise(
            h,
            &mut self.phi[s * n * n..(s + 1) * n * n],
            &mut self.gamma[s * n..(s + 1) * n],
        );
        if !ok {
            return None;
        }
        self.h[s] = h;
        self.next = (s + 1) % SLOTS;
        Some(s)
    }

    /// `x ← Φ(h) x + Γ(h) v` (nothing for `h ≤ 0`); false when the step is not defined.
    #[inline]
    pub(crate) fn advance(&mut self, h: f64, v: f64) -> bool {
        if h <= 0.0 {
            return true;
        }
        let Some(s) = self.slot(h) else {
            return false;
        };
        self.last = s;
        let n = self.n;
        let phi = &self.phi[s * n * n..(s + 1) * n * n];
        let gamma = &self.gamma[s * n..(s + 1) * n];
        for (i, out) in self.tmp.iter_mut().enumerate() {
            let row = &phi[i * n..(i + 1) * n];
            *out = row.iter().zip(&self.x).map(|(a, b)| a * b).sum::<f64>() + gamma[i] * v;
        }
        self.x.copy_from_slice(&self.tmp);
        true
    }
}

/// Walks the time stamps `t` with `u` delayed by `delay_s`, calling `record(k, x)` with the
/// state at each `t[k]`; false as soon as a step fails.
pub(crate) fn integrate<D: Discretise>(
    t: &[f64],
    u: &[f64],
    delay_s: f64,
    step: &mut ZohStep<D>,
    mut record: impl FnMut(usize, &[f64]),
) -> bool {
    let (mut now, mut held, mut j) = (t[0], 0.0, 0);
    for k in 0..t.len() {
        // Breakpoints at or before t[k]: each piece before them integrated exactly.
        while j < t.len() && t[j] + delay_s <= t[k] {
            if !step.advance(t[j] + delay_s - now, held) {
                return false;
            }
            now = t[j] + delay_s;
            held = u[j];
            j += 1;
        }
        if !step.advance(t[k] - now, held) {
            return false;
        }
        now = t[k];
        record(k, step.state());
    }
    true
}

/// A first-order lag of unit DC gain, `τ x' = v − x` (τ in s): `Φ = e^(−h/τ)`, `Γ = 1 − Φ`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Lag {
    /// The time constant τ (s).
    pub(crate) tau_s: f64,
}

impl Discretise for Lag {
    /// Only equal step lengths share: the grey box's start ranks a grid of fits on these
    /// lags, and a fit started 1e-11 away can end a fraction of a standard error away along a
    /// flat direction (a delay at 0), so the start is kept to the exact step.
    const SAME_STEP: f64 = 0.0;

    fn order(&self) -> usize {
        1
    }

    fn discretise(&self, h: f64, phi: &mut [f64], gamma: &mut [f64]) -> bool {
        let e = (-h / self.tau_s).exp();
        phi[0] = e;
        gamma[0] = 1.0 - e;
        true
    }
}
