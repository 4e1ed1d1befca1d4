//! The grey-box simulation: the strip (and its resonance) as first-order modes, advanced
//! exactly between time stamps through the shared integrator ([`crate::zoh`]), their
//! `(Φ, Γ)` in closed form.

use ipmc_plant::{InvalidParameter, IpmcModel};
use nalgebra::Complex;

use crate::search::Simulate;
use crate::zoh::{self, Discretise, ZohStep};
use crate::{Error, Result};

/// The model's response at times `t_s` to the input `u` (held between samples), from rest.
///
/// # Errors
/// [`Error::LengthMismatch`] for `u` and `t_s` of different lengths;
/// [`Error::NonFiniteSample`]; [`Error::NonUniformSampling`] for times that do not increase;
/// a model whose modes coincide (τr = τ1, or a resonance pole on one of them) as
/// [`Error::Numerical`].
pub fn simulate(model: &IpmcModel, t_s: &[f64], u: &[f64]) -> Result<Vec<f64>> {
    simulate_delayed(model, 0.0, t_s, u)
}

/// [`simulate`] with the input delayed by `delay_s` (the input before the first sample is 0:
/// the strip starts from rest).
///
/// # Errors
/// As [`simulate`]; a negative or non-finite delay as [`Error::InvalidParameter`].
pub fn simulate_delayed(
    model: &IpmcModel,
    delay_s: f64,
    t_s: &[f64],
    u: &[f64],
) -> Result<Vec<f64>> {
    InvalidParameter::check("delay_s", delay_s, "a finite delay ≥ 0 s", |d| d >= 0.0)?;
    if t_s.len() != u.len() {
        return Err(Error::LengthMismatch {
            u_len: u.len(),
            y_len: t_s.len(),
        });
    }
    crate::dataset::check_stamped(&[("t_s", t_s), ("u", u)])?;
    let mut p = Params::of(model);
    p.delay_s = delay_s;
    let mut y = vec![0.0; t_s.len()];
    if !p.simulate(t_s, u, &mut y) {
        return Err(Error::Numerical {
            what: "the grey-box modes (two poles coincide)",
        });
    }
    Ok(y)
}

/// The strip's parameters plus the optional and nuisance ones, in physical form.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Params {
    pub(super) gain: f64,
    pub(super) tau1_s: f64,
    pub(super) beta: f64,
    pub(super) tau_r_s: f64,
    /// (frequency in Hz, damping ratio).
    pub(super) resonance: Option<(f64, f64)>,
    pub(super) delay_s: f64,
    pub(super) offset: f64,
    pub(super) drift: f64,
}

/// The response as first-order modes `x' = p (x − g u)`: up to four real ones and one
/// complex-conjugate pair (simulated once, counted twice through its real part). As a real
/// state: the real modes first, then the pair's real and imaginary parts.
#[derive(Debug, Clone, Copy)]
struct Modes {
    /// (pole, DC gain) of the real modes.
    real: [(f64, f64); 4],
    n_real: usize,
    /// (pole, DC gain) of the upper member of the complex pair.
    pair: Option<(Complex<f64>, Complex<f64>)>,
}

impl Discretise for &Modes {
    fn order(&self) -> usize {
        self.n_real + if self.pair.is_some() { 2 } else { 0 }
    }

    /// The modes' `A` is diagonal but for the pair's 2 × 2 block, so `e^(A h)` is written
    /// out: `e^(p h)` on the diagonal (the pair's as the rotation-scaling of `z ↦ e^(p h) z`)
    /// and `Γ = (1 − e^(p h)) g`.
    fn discretise(&self, h: f64, phi: &mut [f64], gamma: &mut [f64]) -> bool {
        let n = self.order();
        phi.fill(0.0);
        for (i, &(p, g)) in self.real[..self.n_real].iter().enumerate() {
            let e = (p * h).exp();
            phi[i * n + i] = e;
            gamma[i] = (1.0 - e) * g;
        }
        if let Some((p, g)) = self.pair {
            let (i, e) = (self.n_real, (p * h).exp());
            let gain = (Complex::new(1.0, 0.0) - e) * g;
            phi[i * n + i] = e.re;
            phi[i * n + i + 1] = -e.im;
            phi[(i + 1) * n + i] = e.im;
            phi[(i + 1) * n + i + 1] = e.re;
            gamma[i] = gain.re;
            gamma[i + 1] = gain.im;
        }
        true
    }
}

impl Modes {
    #[inline]
    fn output(&self, x: &[f64]) -> f64 {
        let mut y: f64 = x[..self.n_real].iter().sum();
        if self.pair.is_some() {
            y += 2.0 * x[self.n_real];
        }
        y
    }
}

impl Simulate for Params {
    fn simulate(&self, t: &[f64], u: &[f64], y: &mut [f64]) -> bool {
        Params::simulate(self, t, u, y)
    }
}

impl Params {
    pub(super) fn of(m: &IpmcModel) -> Self {
        Self {
            gain: m.gain(),
            tau1_s: m.tau1_s(),
            beta: m.beta(),
            tau_r_s: m.tau_r_s(),
            resonance: m.resonance().map(|r| (r.frequency_hz, r.damping)),
            delay_s: 0.0,
            offset: 0.0,
            drift: 0.0,
        }
    }

    /// The partial fractions of the strip `K (τr s + 1 − β) / ((τ1 s + 1)(τr s + 1))` times
    /// the resonance, or `None` when they are not defined (a non-positive time constant or
    /// frequency, two poles that coincide, a non-finite value).
    fn modes(&self) -> Option<Modes> {
        if !(self.tau1_s > 0.0 && self.tau_r_s > 0.0) {
            return None;
        }
        let c = |re: f64| Complex::new(re, 0.0);
        let mut poles = [
            c(-1.0 / self.tau1_s),
            c(-1.0 / self.tau_r_s),
            c(0.0),
            c(0.0),
        ];
        let mut n = 2;
        // N(s): the numerator over the denominator's leading coefficient.
        let mut lead = self.gain / (self.tau1_s * self.tau_r_s);
        if let Some((f_hz, zeta)) = self.resonance {
            if !(f_hz > 0.0 && zeta > 0.0) {
                return None;
            }
            let wn = 2.0 * std::f64::consts::PI * f_hz;
            let root = c(zeta * zeta - 1.0).sqrt() * wn;
            poles[2] = c(-zeta * wn) + root;
            poles[3] = c(-zeta * wn) - root;
            n = 4;
            lead *= wn * wn;
        }
        let poles = &poles[..n];
        let scale = poles.iter().map(|p| p.norm()).fold(0.0, f64::max);
        let mut modes = Modes {
            real: [(0.0, 0.0); 4],
            n_real: 0,
            pair: None,
        };
        for (i, &p) in poles.iter().enumerate() {
            let mut den = c(1.0);
            for (j, &q) in poles.iter().enumerate() {
                if j != i {
                    if (p - q).norm() <= 1e-9 * scale {
                        return None;
                    }
                    den *= p - q;
                }
            }
            let residue = (p * self.tau_r_s + c(1.0 - self.beta)) * lead / den;
            let g = -residue / p;
            if !(g.re.is_finite() && g.im.is_finite()) {
                return None;
            }
            if p.im == 0.0 {
                modes.real[modes.n_real] = (p.re, g.re);
                modes.n_real += 1;
            } else if p.im > 0.0 {
                modes.pair = Some((p, g));
            }
        }
        Some(modes)
    }

    /// Writes the response into `y`; false when it is not defined (see [`Params::modes`]) or
    /// not finite.
    pub(super) fn simulate(&self, t: &[f64], u: &[f64], y: &mut [f64]) -> bool {
        let Some(modes) = self.modes() else {
            return false;
        };
        if !(self.delay_s >= 0.0 && self.delay_s.is_finite()) {
            return false;
        }
        let mut step = ZohStep::new(&modes);
        let t0 = t[0];
        zoh::integrate(t, u, self.delay_s, &mut step, |k, x| {
            y[k] = modes.output(x) + self.offset + self.drift * (t[k] - t0);
        });
        y.iter().all(|v| v.is_finite())
    }
}
