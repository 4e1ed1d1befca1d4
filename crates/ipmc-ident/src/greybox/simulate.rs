//! The grey-box simulation: the strip (and its resonance) as first-order modes, each advanced
//! exactly between time stamps through the shared integrator ([`crate::zoh`]).

use ipmc_plant::{InvalidParameter, IpmcModel};
use nalgebra::Complex;

use crate::search::Simulate;
use crate::zoh::{self, Hold};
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
/// complex-conjugate pair (simulated once, counted twice through its real part).
#[derive(Debug, Clone, Copy)]
struct Modes {
    /// (pole, DC gain) of the real modes.
    real: [(f64, f64); 4],
    n_real: usize,
    /// (pole, DC gain) of the upper member of the complex pair.
    pair: Option<(Complex<f64>, Complex<f64>)>,
}

/// The modes' state, and the transition factors of the last two step lengths (a camera's
/// frame interval repeats, and a delay alternates two sub-steps).
#[derive(Debug, Clone, Copy, Default)]
struct State {
    real: [f64; 4],
    pair: Complex<f64>,
    cache: [Factors; 2],
    /// The cache slot used last.
    last: usize,
}

/// `e^(p h)` of each mode for one step length `h`.
#[derive(Debug, Clone, Copy, Default)]
struct Factors {
    h: f64,
    real: [f64; 4],
    pair: Complex<f64>,
}

/// Step lengths closer than this (relative) share their factors. Frame times `k / fps` differ
/// by the same interval only to rounding (a few 1e-13 of it over a minute); the error of
/// sharing is below 1e-11 of a step's change, far under any measurement's.
const SAME_STEP: f64 = 1e-11;

impl Modes {
    /// Advances `x` by `h` seconds with the input held at `u` (exact ZOH).
    #[inline]
    fn advance(&self, x: &mut State, h: f64, u: f64) {
        if h <= 0.0 {
            return;
        }
        let slot = if (x.cache[x.last].h - h).abs() <= SAME_STEP * h {
            x.last
        } else if (x.cache[1 - x.last].h - h).abs() <= SAME_STEP * h {
            1 - x.last
        } else {
            // Replace the slot not used last.
            let slot = 1 - x.last;
            let f = &mut x.cache[slot];
            f.h = h;
            for i in 0..self.n_real {
                f.real[i] = (self.real[i].0 * h).exp();
            }
            if let Some((p, _)) = self.pair {
                f.pair = (p * h).exp();
            }
            slot
        };
        x.last = slot;
        let f = x.cache[slot];
        for i in 0..self.n_real {
            let (e, g) = (f.real[i], self.real[i].1);
            x.real[i] = e * x.real[i] + (1.0 - e) * g * u;
        }
        if let Some((_, g)) = self.pair {
            let e = f.pair;
            x.pair = e * x.pair + (Complex::new(1.0, 0.0) - e) * g * u;
        }
    }

    #[inline]
    fn output(&self, x: &State) -> f64 {
        let mut y: f64 = x.real[..self.n_real].iter().sum();
        if self.pair.is_some() {
            y += 2.0 * x.pair.re;
        }
        y
    }
}

/// The modes with their state: the grey-box [`Hold`].
struct Stepper<'a> {
    modes: &'a Modes,
    x: State,
}

impl Hold for Stepper<'_> {
    #[inline]
    fn advance(&mut self, h: f64, v: f64) -> bool {
        self.modes.advance(&mut self.x, h, v);
        true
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
        let mut x = Stepper {
            modes: &modes,
            x: State::default(),
        };
        let t0 = t[0];
        zoh::integrate(t, u, self.delay_s, &mut x, |k, x| {
            y[k] = modes.output(&x.x) + self.offset + self.drift * (t[k] - t0);
        });
        y.iter().all(|v| v.is_finite())
    }
}
