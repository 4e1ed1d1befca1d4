//! The simulation: a real state-space realisation of the cascade, advanced exactly between
//! time stamps through the shared integrator ([`crate::zoh`]), its `(Φ, Γ)` the exponential
//! of `[A B; 0 0]` over each step length.

use nalgebra::{DMatrix, DVector};

use super::model::{CtModel, Section};
use crate::search::Simulate;
use crate::zoh::{self, Discretise, ZohStep};

/// The largest entry of `[A B]·dt` whose exponential the simulation takes: a mode that decays
/// by e^(−10⁹) within one interval is long gone at the next sample, and larger norms cost the
/// exponential more squarings for no information (an infinite one never ends).
const MAX_EXP_NORM: f64 = 1e9;

/// The model plus the nuisance parameters.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Params {
    pub(super) model: CtModel,
    pub(super) offset: f64,
    pub(super) drift: f64,
}

/// A real realisation `x' = A x + B u`, `y = c·x`, and the output-derivative rows.
pub(super) struct Realisation {
    a: DMatrix<f64>,
    pub(super) b: DVector<f64>,
    /// `rows[j] = e_outᵀ Aʲ`: the j-th derivative of the cascade's output, j ≤ n_zeros.
    pub(super) rows: Vec<Vec<f64>>,
    /// `c = K Σ cⱼ rows[j]` with `N(s) = Σ cⱼ sʲ`.
    pub(super) c: Vec<f64>,
}

impl Realisation {
    pub(super) fn of(m: &CtModel, n_rows: usize) -> Self {
        let n = m.n_poles();
        let mut a = DMatrix::zeros(n, n);
        let mut b = DVector::zeros(n);
        let mut prev: Option<usize> = None;
        let mut i = 0;
        for s in &m.sections {
            match *s {
                Section::Real { tau_s } => {
                    a[(i, i)] = -1.0 / tau_s;
                    match prev {
                        Some(p) => a[(i, p)] = 1.0 / tau_s,
                        None => b[i] = 1.0 / tau_s,
                    }
                    prev = Some(i);
                    i += 1;
                }
                Section::Pair { wn_rad_s: w, zeta } => {
                    // x1 the output, x2 = x1'/ωn: both of the same order.
                    a[(i, i + 1)] = w;
                    a[(i + 1, i)] = -w;
                    a[(i + 1, i + 1)] = -2.0 * zeta * w;
                    match prev {
                        Some(p) => a[(i + 1, p)] = w,
                        None => b[i + 1] = w,
                    }
                    prev = Some(i);
                    i += 2;
                }
            }
        }
        let out = prev.unwrap_or(0);
        let mut rows = Vec::with_capacity(n_rows);
        let mut r = vec![0.0; n];
        r[out] = 1.0;
        for _ in 0..n_rows {
            let next: Vec<f64> = (0..n)
                .map(|j| (0..n).map(|k| r[k] * a[(k, j)]).sum())
                .collect();
            rows.push(std::mem::replace(&mut r, next));
        }
        // N(s) = Π (τz s + 1), ascending coefficients.
        let mut num = vec![1.0];
        for &z in &m.zeros_tau_s {
            let mut next = vec![0.0; num.len() + 1];
            for (k, &c) in num.iter().enumerate() {
                next[k] += c;
                next[k + 1] += c * z;
            }
            num = next;
        }
        let mut c = vec![0.0; n];
        for (j, &cj) in num.iter().enumerate() {
            if j < rows.len() {
                for k in 0..n {
                    c[k] += m.gain * cj * rows[j][k];
                }
            }
        }
        Self { a, b, rows, c }
    }
}

impl Discretise for &Realisation {
    fn order(&self) -> usize {
        self.b.len()
    }

    /// The exponential of `[A B; 0 0]·h`: `Φ(h)` and `Γ(h)` in its first `n` rows.
    fn discretise(&self, h: f64, phi: &mut [f64], gamma: &mut [f64]) -> bool {
        let n = self.b.len();
        let mut m = DMatrix::zeros(n + 1, n + 1);
        for i in 0..n {
            for j in 0..n {
                m[(i, j)] = self.a[(i, j)] * h;
            }
            m[(i, n)] = self.b[i] * h;
        }
        // A pole or gain driven to ±∞ by the search (τ = e^θ underflowing to 0): nalgebra's
        // scaling and squaring would square ~2⁶⁴ times for an infinite norm, a hang. Past
        // MAX_EXP_NORM the exponent is a pole faster than any sample period can show: refused,
        // so the search steps back.
        if m.iter().any(|v| !v.is_finite() || v.abs() > MAX_EXP_NORM) {
            return false;
        }
        let e = m.exp();
        if e.iter().any(|v| !v.is_finite()) {
            return false;
        }
        for i in 0..n {
            for j in 0..n {
                phi[i * n + j] = e[(i, j)];
            }
            gamma[i] = e[(i, n)];
        }
        true
    }
}

/// The states at every time stamp (row-major, `len × n`), the input delayed by `delay_s`.
pub(super) fn states(
    re: &Realisation,
    t: &[f64],
    u: &[f64],
    delay_s: f64,
    out: &mut Vec<f64>,
) -> bool {
    let n = re.b.len();
    out.clear();
    out.resize(t.len() * n, 0.0);
    let mut step = ZohStep::new(re);
    zoh::integrate(t, u, delay_s, &mut step, |k, x| {
        out[k * n..(k + 1) * n].copy_from_slice(x);
    }) && out.iter().all(|v| v.is_finite())
}

impl Simulate for Params {
    fn simulate(&self, t: &[f64], u: &[f64], y: &mut [f64]) -> bool {
        Params::simulate(self, t, u, y)
    }
}

impl Params {
    /// Writes the response into `y`; false when it is not defined (non-finite).
    pub(super) fn simulate(&self, t: &[f64], u: &[f64], y: &mut [f64]) -> bool {
        let re = Realisation::of(&self.model, self.model.zeros_tau_s.len() + 1);
        let mut xs = Vec::new();
        if !states(&re, t, u, self.model.delay_s, &mut xs) {
            return false;
        }
        let n = re.c.len();
        for k in 0..t.len() {
            let x = &xs[k * n..(k + 1) * n];
            y[k] = re.c.iter().zip(x).map(|(c, x)| c * x).sum::<f64>()
                + self.offset
                + self.drift * (t[k] - t[0]);
        }
        y.iter().all(|v| v.is_finite())
    }
}
