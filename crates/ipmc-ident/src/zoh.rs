//! The one exact zero-order-hold integrator of the fits at a recording's own time stamps: the
//! input `u[j]` is held from `t[j] + delay` to `t[j + 1] + delay` (0 before `t[0] + delay`:
//! the model starts from rest), and the state is advanced exactly across each piece, the
//! delayed breakpoints that fall between two time stamps splitting the interval. What a
//! state is and how one piece is advanced (a matrix exponential, first-order modes) is the
//! [`Hold`] of each model family.

/// A state advanced exactly over `h` seconds with the input held at `v`.
pub(crate) trait Hold {
    /// Advances by `h` (nothing for `h ≤ 0`); false when the step is not defined (its
    /// transition not finite).
    fn advance(&mut self, h: f64, v: f64) -> bool;
}

/// Walks the time stamps `t` with `u` delayed by `delay_s`, calling `record(k, state)` at
/// each `t[k]`; false as soon as a step of `state` fails.
pub(crate) fn integrate<H: Hold>(
    t: &[f64],
    u: &[f64],
    delay_s: f64,
    state: &mut H,
    mut record: impl FnMut(usize, &H),
) -> bool {
    let (mut now, mut held, mut j) = (t[0], 0.0, 0);
    for k in 0..t.len() {
        // Breakpoints at or before t[k]: each piece before them integrated exactly.
        while j < t.len() && t[j] + delay_s <= t[k] {
            if !state.advance(t[j] + delay_s - now, held) {
                return false;
            }
            now = t[j] + delay_s;
            held = u[j];
            j += 1;
        }
        if !state.advance(t[k] - now, held) {
            return false;
        }
        now = t[k];
        record(k, state);
    }
    true
}

/// A first-order lag of unit DC gain, `τ x' = v − x`: the one-mode [`Hold`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct Lag {
    /// The time constant τ (s).
    pub(crate) tau_s: f64,
    /// The state.
    pub(crate) x: f64,
}

impl Hold for Lag {
    #[inline]
    fn advance(&mut self, h: f64, v: f64) -> bool {
        if h > 0.0 {
            let e = (-h / self.tau_s).exp();
            self.x = e * self.x + (1.0 - e) * v;
        }
        true
    }
}
