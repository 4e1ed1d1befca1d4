//! A continuous-time transfer function fitted by output error at a recording's **own sample
//! times** (uniform or not), with 95 % intervals on every parameter: what MATLAB's `tfest`
//! does, from a step, a square or a sweep.
//!
//! # The model
//! `G(s) = K · Π (τz,i s + 1) / Π Dₖ(s) · e^(−s·delay_s)`, every factor of unit DC gain so that
//! `K` is the DC gain. The denominator is a cascade of sections `Dₖ`: one first-order
//! `τ s + 1` when `n_poles` is odd, and second-order `s²/ωn² + 2ζ s/ωn + 1` for the rest. A
//! second-order section with `ζ < 1` is a complex pair, with `ζ ≥ 1` two real poles
//! `τ = (ζ ± √(ζ² − 1))/ωn` — so the search passes between real and complex poles smoothly and
//! the fit does not have to guess in advance which poles are complex. Zeros are real,
//! `τz,i` of either sign (a negative one is a right-half-plane zero, `τz = 0` a zero at
//! infinity); `n_zeros < n_poles ≤` [`MAX_POLES`]. Optional nuisance parameters, as in
//! [`crate::greybox`]: an output offset (on by default) and a linear drift.
//!
//! # The simulation
//! A real state-space realisation (each section's states scaled to the same order, chained
//! input to output), integrated **exactly** from one time stamp to the next with the input held
//! (zero-order hold): `x ← Φ(Δ) x + Γ(Δ) u` with `[Φ Γ; 0 1] = exp([A B; 0 0] Δ)`. The
//! exponentials are cached per interval length (intervals equal to within 2⁻⁴⁰ relative share
//! one), so a 60 fps recording with dropped frames costs a handful of exponentials per
//! simulation, and jittered time stamps (every interval different) still work, at one
//! exponential per sample. A delay shifts the held input: the breakpoints `t_k + delay_s`
//! that fall between two time stamps split the interval and each piece is integrated exactly.
//! The state is at rest and the input 0 before the first time stamp.
//!
//! # The search
//! Coordinates `K`, `ln τ` per real pole, `(ln ωn, ln ζ)` per second-order section, `τz,i`,
//! `delay_s` (projected onto `≥ 0`), offset, drift: every pole stays in the left half-plane
//! whatever the step, and time constants from milliseconds to minutes have steps of the same
//! size.
//!
//! 1. **Start.** The recording is put on a uniform grid (its median interval; the input held,
//!    the output interpolated across dropped frames) and an equation-error (ARX) model of
//!    order `n_poles` is solved **with the rows from the first sample on**, the past taken at
//!    rest. Unlike [`crate::arx::arx`], which drops the first rows and so sees a step from rest
//!    as a constant, this determines an n-th order model from a single step. Its poles map to
//!    `s = ln z / ts` (those with no continuous counterpart, on the negative real axis or
//!    unstable, are replaced by a fast or a slow real pole). With the poles (and the delay)
//!    fixed the output is linear in `K·N(s)`, the offset and the drift: a least-squares solve
//!    gives them. Log-spaced real poles are the other candidate, and a fitted delay is
//!    scanned in quarter samples around each whole-sample ARX delay; the candidate with the
//!    lowest squared error starts the search. The ARX solve is followed by Steiglitz–McBride
//!    iterations (the data filtered through the current `1/F`), whose poles are a further
//!    candidate: with noise, plain ARX misses a lightly damped resonance that they find.
//!    (A Ho–Kalman realisation of the differenced
//!    step response would need uniform sampling and a step; this works for any input.)
//! 2. **Levenberg–Marquardt** on the squared error of the simulation (the paper's eq. 1), with a
//!    forward-difference Jacobian and Marquardt's diagonal scaling.
//! 3. **Identifiability and intervals.** At the optimum the Jacobian in the physical
//!    parameters, its columns scaled to unit norm, must have a condition number at most
//!    [`CONDITION_BOUND`]; otherwise the fit is refused with [`Error::NotIdentifiable`] naming
//!    the parameter combination (the weakest right singular vector) that the data do not
//!    determine. Then `cov = σ² (JᵀJ)⁻¹`, `σ² = RSS/(N − p)`, for white residuals, the
//!    Newey–West sandwich for coloured ones ([`crate::uncertainty::covariance`]); 95 %
//!    intervals `±1.96` standard errors, and by the delta method for poles reported as two
//!    real time constants.
//!
//! ```
//! use ipmc_ident::ct::{CtModel, CtOptions, Section, fit_ct};
//! use ipmc_ident::dataset::Recording;
//!
//! // K (0.05 s + 1) / ((0.5 s + 1)(0.1 s + 1)), a 1 V step at 60 fps, every 50th frame dropped.
//! let truth = CtModel::new(
//!     2.0,
//!     vec![Section::from_real_poles(0.5, 0.1)?],
//!     vec![0.05],
//!     0.0,
//! )?;
//! let t: Vec<f64> = (0..600).filter(|k| k % 50 != 49).map(|k| k as f64 / 60.0).collect();
//! let u = vec![1.0; t.len()];
//! let y = truth.simulate(&t, &u)?;
//! let fit = fit_ct(&Recording::new(t, u, y)?, &CtOptions::new(2, 1))?;
//! assert!((fit.gain.value - 2.0).abs() < 1e-6);
//! assert!((fit.zeros_tau_s[0].value - 0.05).abs() < 1e-6);
//! let tf = fit.model.to_continuous_tf()?; // ipmc-plant's ContinuousTf
//! assert!((tf.dc_gain().unwrap() - 2.0).abs() < 1e-6);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::collections::HashMap;

use faer::Mat;
use ipmc_plant::{
    Complex64, ContinuousTf, Discretization, InvalidParameter, TransferFunction, poly,
};
use nalgebra::{DMatrix, DVector};

use crate::arx::{fill_differences, from_difference_basis, scaled_lstsq};
use crate::dataset::Recording;
use crate::identifiability;
use crate::metrics;
pub use crate::search::Termination;
use crate::search::{self, Search, Simulate};
use crate::uncertainty::{self, CovarianceMethod, CovarianceUsed, Estimate};
use crate::{Error, Result};

/// The most poles accepted. Beyond it the derivatives of the cascade's output that the zeros
/// need (`A^m` rows), the ARX start's polynomial roots and the Jacobian's conditioning all
/// degrade, and no IPMC model needs more (the paper's has four).
pub const MAX_POLES: usize = 8;

pub use crate::identifiability::CONDITION_BOUND;

/// Intervals whose lengths agree in all but the last 12 bits of the mantissa (2⁻⁴⁰ ≈ 1e-12
/// relative) share one matrix exponential.
const CACHE_SHIFT: u32 = 12;

/// The largest entry of `[A B]·dt` whose exponential the simulation takes: a mode that decays
/// by e^(−10⁹) within one interval is long gone at the next sample, and larger norms cost the
/// exponential more squarings for no information (an infinite one never ends).
const MAX_EXP_NORM: f64 = 1e9;

/// Steiglitz–McBride iterations of the start.
const SM_ITERATIONS: usize = 20;

/// One factor of the denominator, of unit DC gain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Section {
    /// `1/(τ s + 1)`.
    Real {
        /// The time constant τ (s), > 0.
        tau_s: f64,
    },
    /// `1/(s²/ωn² + 2ζ s/ωn + 1)`: a complex pair for `ζ < 1`, two real poles for `ζ ≥ 1`.
    Pair {
        /// The natural frequency ωn (rad/s), > 0.
        wn_rad_s: f64,
        /// The damping ratio ζ, > 0.
        zeta: f64,
    },
}

impl Section {
    /// The second-order section of two real poles with time constants `tau_a_s`, `tau_b_s`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a time constant that is not finite and > 0.
    pub fn from_real_poles(tau_a_s: f64, tau_b_s: f64) -> Result<Self> {
        InvalidParameter::check("tau_s", tau_a_s, "a time constant > 0", |t| t > 0.0)?;
        InvalidParameter::check("tau_s", tau_b_s, "a time constant > 0", |t| t > 0.0)?;
        let wn = 1.0 / (tau_a_s * tau_b_s).sqrt();
        Ok(Self::Pair {
            wn_rad_s: wn,
            zeta: 0.5 * (tau_a_s + tau_b_s) * wn,
        })
    }

    fn order(&self) -> usize {
        match self {
            Self::Real { .. } => 1,
            Self::Pair { .. } => 2,
        }
    }

    /// The denominator factor, descending powers of `s`.
    fn den(&self) -> Vec<f64> {
        match *self {
            Self::Real { tau_s } => vec![tau_s, 1.0],
            Self::Pair { wn_rad_s, zeta } => {
                vec![1.0 / (wn_rad_s * wn_rad_s), 2.0 * zeta / wn_rad_s, 1.0]
            }
        }
    }

    fn check(&self) -> Result<()> {
        match *self {
            Self::Real { tau_s } => {
                InvalidParameter::check("tau_s", tau_s, "a time constant > 0", |t| t > 0.0)?;
            }
            Self::Pair { wn_rad_s, zeta } => {
                InvalidParameter::check("wn_rad_s", wn_rad_s, "a frequency > 0", |w| w > 0.0)?;
                InvalidParameter::check("zeta", zeta, "a damping ratio > 0", |z| z > 0.0)?;
            }
        }
        Ok(())
    }
}

/// A continuous-time model `K Π(τz s + 1)/Π Dₖ(s) · e^(−s delay_s)` (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct CtModel {
    gain: f64,
    sections: Vec<Section>,
    zeros_tau_s: Vec<f64>,
    delay_s: f64,
}

impl CtModel {
    /// A model from its DC gain, denominator sections, zero time constants and input delay.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming a non-finite gain or zero, a bad section parameter
    /// or a negative delay; [`Error::InvalidOrder`] for no section, more than [`MAX_POLES`]
    /// poles, or as many zeros as poles.
    pub fn new(
        gain: f64,
        sections: Vec<Section>,
        zeros_tau_s: Vec<f64>,
        delay_s: f64,
    ) -> Result<Self> {
        InvalidParameter::check("gain", gain, "a finite gain", |_| true)?;
        for s in &sections {
            s.check()?;
        }
        for &z in &zeros_tau_s {
            InvalidParameter::check("zero_tau_s", z, "a finite time constant", |_| true)?;
        }
        InvalidParameter::check("delay_s", delay_s, "a delay >= 0", |d| d >= 0.0)?;
        let n = sections.iter().map(Section::order).sum();
        check_orders(n, zeros_tau_s.len())?;
        Ok(Self {
            gain,
            sections,
            zeros_tau_s,
            delay_s,
        })
    }

    /// The DC gain K.
    pub fn gain(&self) -> f64 {
        self.gain
    }
    /// The denominator sections.
    pub fn sections(&self) -> &[Section] {
        &self.sections
    }
    /// The zeros' time constants `τz` (the zero is at `s = −1/τz`).
    pub fn zeros_tau_s(&self) -> &[f64] {
        &self.zeros_tau_s
    }
    /// The input delay (s).
    pub fn delay_s(&self) -> f64 {
        self.delay_s
    }
    /// The number of poles.
    pub fn n_poles(&self) -> usize {
        self.sections.iter().map(Section::order).sum()
    }

    /// The delay-free part as ipmc-plant's [`ContinuousTf`] (the delay is [`Self::delay_s`]).
    ///
    /// # Errors
    /// As [`ContinuousTf::new`] (coefficients that overflow).
    pub fn to_continuous_tf(&self) -> Result<ContinuousTf> {
        let mut num = vec![self.gain];
        for &z in &self.zeros_tau_s {
            num = poly::mul(&num, &[z, 1.0]);
        }
        let mut den = vec![1.0];
        for s in &self.sections {
            den = poly::mul(&den, &s.den());
        }
        Ok(ContinuousTf::new(num, den)?)
    }

    /// The model sampled every `ts_s` with a zero-order hold (ipmc-plant's
    /// [`ContinuousTf::discretize`]), the delay as whole samples `z^(−delay_s/ts_s)`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `delay_s` when it is not a whole number of samples
    /// (to 1e-6 of one); those of [`ContinuousTf::discretize`].
    pub fn to_discrete(&self, ts_s: f64) -> Result<TransferFunction> {
        let h = self
            .to_continuous_tf()?
            .discretize(ts_s, Discretization::ZeroOrderHold)?;
        let k = self.delay_s / ts_s;
        if (k - k.round()).abs() > 1e-6 || k > 1e6 {
            return Err(InvalidParameter::new(
                "delay_s",
                self.delay_s,
                "a whole number of samples at this ts_s",
            )
            .into());
        }
        if k.round() == 0.0 {
            return Ok(h);
        }
        let mut den = h.den().to_vec();
        den.extend(std::iter::repeat_n(0.0, k.round() as usize));
        Ok(TransferFunction::new(h.num().to_vec(), den, ts_s)?)
    }

    /// The response at times `t_s` (strictly increasing) to `u` held between them, from rest.
    ///
    /// # Errors
    /// [`Error::LengthMismatch`]; [`Error::NonFiniteSample`]; [`Error::NonUniformSampling`]
    /// for times that do not increase; [`Error::Numerical`] if the response overflows.
    pub fn simulate(&self, t_s: &[f64], u: &[f64]) -> Result<Vec<f64>> {
        if t_s.len() != u.len() {
            return Err(Error::LengthMismatch {
                u_len: u.len(),
                y_len: t_s.len(),
            });
        }
        crate::dataset::check_stamped(&[("t_s", t_s), ("u", u)])?;
        let p = Params {
            model: self.clone(),
            offset: 0.0,
            drift: 0.0,
        };
        let mut y = vec![0.0; t_s.len()];
        if t_s.is_empty() || !p.simulate(t_s, u, &mut y) {
            return if t_s.is_empty() {
                Ok(y)
            } else {
                Err(Error::Numerical {
                    what: "the continuous-time simulation (the response overflows)",
                })
            };
        }
        Ok(y)
    }
}

fn check_orders(n_poles: usize, n_zeros: usize) -> Result<()> {
    if n_poles == 0 || n_poles > MAX_POLES {
        return Err(Error::InvalidOrder {
            name: "n_poles",
            value: n_poles,
            reason: "expected 1 ..= 8 (ct::MAX_POLES)",
        });
    }
    if n_zeros >= n_poles {
        return Err(Error::InvalidOrder {
            name: "n_zeros",
            value: n_zeros,
            reason: "expected fewer zeros than poles (n_zeros < n_poles: a strictly proper model)",
        });
    }
    Ok(())
}

/// The input delay: none, a known one, or fitted.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Delay {
    /// No delay.
    #[default]
    None,
    /// A known delay, not fitted.
    Fixed {
        /// The delay (s), ≥ 0.
        delay_s: f64,
    },
    /// Fitted, ≥ 0 (started from a scan, see the module docs).
    Fit,
}

/// What to fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CtOptions {
    /// Poles, 1 ..= [`MAX_POLES`].
    pub n_poles: usize,
    /// Zeros, < `n_poles`.
    pub n_zeros: usize,
    /// The input delay (default none).
    pub delay: Delay,
    /// Fit a constant output offset (default true).
    pub offset: bool,
    /// Fit a linear output drift (default false).
    pub drift: bool,
    /// Levenberg–Marquardt iterations at most (default 200).
    pub max_iterations: usize,
    /// Stop when the relative decrease of the squared error is below this (default 1e-12).
    pub tolerance: f64,
    /// How the intervals treat coloured residuals (default [`CovarianceMethod::Auto`]).
    pub covariance: CovarianceMethod,
}

impl CtOptions {
    /// `n_poles` poles and `n_zeros` zeros, no delay, an offset, no drift (checked by
    /// [`fit_ct`]).
    pub fn new(n_poles: usize, n_zeros: usize) -> Self {
        Self {
            n_poles,
            n_zeros,
            delay: Delay::None,
            offset: true,
            drift: false,
            max_iterations: 200,
            tolerance: 1e-12,
            covariance: CovarianceMethod::Auto,
        }
    }
}

/// A pole (or pole pair) with its intervals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PoleEstimate {
    /// A real pole `1/(τ s + 1)`.
    Real {
        /// τ (s).
        tau_s: Estimate,
    },
    /// A complex pair `1/(s²/ωn² + 2ζ s/ωn + 1)`, ζ < 1.
    Pair {
        /// ωn (rad/s).
        wn_rad_s: Estimate,
        /// ζ.
        zeta: Estimate,
    },
}

/// The fit.
#[derive(Debug, Clone, PartialEq)]
pub struct CtFit {
    /// The fitted model.
    pub model: CtModel,
    /// K, the DC gain (output units per input unit).
    pub gain: Estimate,
    /// The poles: real ones as time constants, complex pairs as (ωn, ζ), slowest first within
    /// each section.
    pub poles: Vec<PoleEstimate>,
    /// The zeros' time constants τz.
    pub zeros_tau_s: Vec<Estimate>,
    /// The delay, when fitted.
    pub delay_s: Option<Estimate>,
    /// The output offset, when fitted.
    pub offset: Option<Estimate>,
    /// The output drift per second, when fitted.
    pub drift_per_s: Option<Estimate>,
    /// Fit % of the simulation (`100 (1 − ‖y − ŷ‖/‖y − ȳ‖)`).
    pub fit_percent: f64,
    /// The residuals' standard deviation `√(RSS/(N − p))`.
    pub residual_std: f64,
    /// The residuals' lag-1 autocorrelation (near 0 for white residuals; the intervals assume
    /// it).
    pub residual_lag1: f64,
    /// The covariance the intervals come from (Newey–West when the residuals are coloured).
    pub covariance: CovarianceUsed,
    /// The condition number of the column-scaled Jacobian at the optimum (≤
    /// [`CONDITION_BOUND`]).
    pub condition: f64,
    /// Levenberg–Marquardt iterations.
    pub iterations: usize,
    /// Why it stopped.
    pub termination: Termination,
}

impl CtFit {
    /// K as the DC gain (the same estimate as [`CtFit::gain`]: every factor has unit DC gain).
    pub fn dc_gain(&self) -> Estimate {
        self.gain
    }
}

/// The model plus the nuisance parameters.
#[derive(Debug, Clone, PartialEq)]
struct Params {
    model: CtModel,
    offset: f64,
    drift: f64,
}

/// A real realisation `x' = A x + B u`, `y = c·x`, and the output-derivative rows.
struct Realisation {
    a: DMatrix<f64>,
    b: DVector<f64>,
    /// `rows[j] = e_outᵀ Aʲ`: the j-th derivative of the cascade's output, j ≤ n_zeros.
    rows: Vec<Vec<f64>>,
    /// `c = K Σ cⱼ rows[j]` with `N(s) = Σ cⱼ sʲ`.
    c: Vec<f64>,
}

impl Realisation {
    fn of(m: &CtModel, n_rows: usize) -> Self {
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

/// Exact zero-order-hold steps `Φ(Δ)`, `Γ(Δ)`, cached per interval length.
struct Propagator<'a> {
    re: &'a Realisation,
    index: HashMap<u64, usize>,
    phi: Vec<f64>,
    gamma: Vec<f64>,
}

impl<'a> Propagator<'a> {
    fn new(re: &'a Realisation) -> Self {
        Self {
            re,
            index: HashMap::new(),
            phi: Vec::new(),
            gamma: Vec::new(),
        }
    }

    /// The cache slot for an interval `dt` > 0, or `None` if its exponential is not finite.
    fn slot(&mut self, dt: f64) -> Option<usize> {
        let key = dt.to_bits() >> CACHE_SHIFT;
        if let Some(&i) = self.index.get(&key) {
            return Some(i);
        }
        let n = self.re.b.len();
        let mut m = DMatrix::zeros(n + 1, n + 1);
        for i in 0..n {
            for j in 0..n {
                m[(i, j)] = self.re.a[(i, j)] * dt;
            }
            m[(i, n)] = self.re.b[i] * dt;
        }
        // A pole or gain driven to ±∞ by the search (τ = e^θ underflowing to 0): nalgebra's
        // scaling and squaring would square ~2⁶⁴ times for an infinite norm, a hang. Past
        // MAX_EXP_NORM the exponent is a pole faster than any sample period can show: refused,
        // so the search steps back.
        if m.iter().any(|v| !v.is_finite() || v.abs() > MAX_EXP_NORM) {
            return None;
        }
        let e = m.exp();
        if e.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let slot = self.index.len();
        for i in 0..n {
            for j in 0..n {
                self.phi.push(e[(i, j)]);
            }
            self.gamma.push(e[(i, n)]);
        }
        self.index.insert(key, slot);
        Some(slot)
    }

    /// `x ← Φ(dt) x + Γ(dt) v`.
    fn advance(&mut self, dt: f64, v: f64, x: &mut [f64], tmp: &mut [f64]) -> bool {
        if dt <= 0.0 {
            return true;
        }
        let Some(s) = self.slot(dt) else {
            return false;
        };
        let n = x.len();
        let phi = &self.phi[s * n * n..(s + 1) * n * n];
        let gamma = &self.gamma[s * n..(s + 1) * n];
        for i in 0..n {
            let row = &phi[i * n..(i + 1) * n];
            tmp[i] = row.iter().zip(x.iter()).map(|(a, b)| a * b).sum::<f64>() + gamma[i] * v;
        }
        x.copy_from_slice(tmp);
        true
    }
}

/// The states at every time stamp (row-major, `len × n`), the input delayed by `delay_s`.
fn states(re: &Realisation, t: &[f64], u: &[f64], delay_s: f64, out: &mut Vec<f64>) -> bool {
    let n = re.b.len();
    let len = t.len();
    out.clear();
    out.resize(len * n, 0.0);
    let mut prop = Propagator::new(re);
    let mut x = vec![0.0; n];
    let mut tmp = vec![0.0; n];
    let brk = |j: usize| t[j] + delay_s;
    let mut j = 0;
    let mut v = 0.0;
    let mut now = t[0];
    while j < len && brk(j) <= now {
        v = u[j];
        j += 1;
    }
    for k in 1..len {
        while j < len && brk(j) < t[k] {
            if !prop.advance(brk(j) - now, v, &mut x, &mut tmp) {
                return false;
            }
            now = brk(j);
            v = u[j];
            j += 1;
        }
        if !prop.advance(t[k] - now, v, &mut x, &mut tmp) {
            return false;
        }
        now = t[k];
        while j < len && brk(j) <= now {
            v = u[j];
            j += 1;
        }
        out[k * n..(k + 1) * n].copy_from_slice(&x);
    }
    out.iter().all(|v| v.is_finite())
}

impl Simulate for Params {
    fn simulate(&self, t: &[f64], u: &[f64], y: &mut [f64]) -> bool {
        Params::simulate(self, t, u, y)
    }
}

impl Params {
    /// Writes the response into `y`; false when it is not defined (non-finite).
    fn simulate(&self, t: &[f64], u: &[f64], y: &mut [f64]) -> bool {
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

/// The layout of the search and physical coordinates.
#[derive(Debug, Clone)]
struct Layout {
    /// Per section: its order (1 or 2).
    orders: Vec<usize>,
    n_zeros: usize,
    delay: Delay,
    offset: bool,
    drift: bool,
}

impl Layout {
    fn len(&self) -> usize {
        1 + self.orders.iter().sum::<usize>()
            + self.n_zeros
            + usize::from(self.delay == Delay::Fit)
            + usize::from(self.offset)
            + usize::from(self.drift)
    }

    /// Names of the physical coordinates, for errors.
    fn names(&self) -> Vec<String> {
        let mut v = vec!["K".to_string()];
        for (i, &o) in self.orders.iter().enumerate() {
            if o == 1 {
                v.push(format!("tau_s[{i}]"));
            } else {
                v.push(format!("wn_rad_s[{i}]"));
                v.push(format!("zeta[{i}]"));
            }
        }
        for i in 0..self.n_zeros {
            v.push(format!("zero_tau_s[{i}]"));
        }
        if self.delay == Delay::Fit {
            v.push("delay_s".into());
        }
        if self.offset {
            v.push("offset".into());
        }
        if self.drift {
            v.push("drift_per_s".into());
        }
        v
    }

    /// Physical coordinates: K, τ or (ωn, ζ), τz, delay, offset, drift.
    fn to_phys(&self, p: &Params) -> Vec<f64> {
        let mut v = vec![p.model.gain];
        for s in &p.model.sections {
            match *s {
                Section::Real { tau_s } => v.push(tau_s),
                Section::Pair { wn_rad_s, zeta } => {
                    v.push(wn_rad_s);
                    v.push(zeta);
                }
            }
        }
        v.extend_from_slice(&p.model.zeros_tau_s);
        if self.delay == Delay::Fit {
            v.push(p.model.delay_s);
        }
        if self.offset {
            v.push(p.offset);
        }
        if self.drift {
            v.push(p.drift);
        }
        v
    }

    /// Which physical coordinates are searched in logarithms.
    fn is_log(&self) -> Vec<bool> {
        let mut v = vec![false];
        for &o in &self.orders {
            v.extend(std::iter::repeat_n(true, o));
        }
        v.resize(self.len(), false);
        v
    }

    fn to_theta(&self, p: &Params) -> Vec<f64> {
        self.to_phys(p)
            .into_iter()
            .zip(self.is_log())
            .map(|(x, l)| if l { x.ln() } else { x })
            .collect()
    }

    fn params_of_phys(&self, v: &[f64], fixed_delay_s: f64) -> Params {
        let mut it = v.iter().copied();
        let mut next = || it.next().unwrap_or(0.0);
        let gain = next();
        let sections = self
            .orders
            .iter()
            .map(|&o| {
                if o == 1 {
                    Section::Real { tau_s: next() }
                } else {
                    let w = next();
                    Section::Pair {
                        wn_rad_s: w,
                        zeta: next(),
                    }
                }
            })
            .collect();
        let zeros_tau_s = (0..self.n_zeros).map(|_| next()).collect();
        let delay_s = if self.delay == Delay::Fit {
            next().max(0.0)
        } else {
            fixed_delay_s
        };
        let offset = if self.offset { next() } else { 0.0 };
        let drift = if self.drift { next() } else { 0.0 };
        Params {
            model: CtModel {
                gain,
                sections,
                zeros_tau_s,
                delay_s,
            },
            offset,
            drift,
        }
    }

    fn params_of_theta(&self, th: &[f64], fixed_delay_s: f64) -> Params {
        let v: Vec<f64> = th
            .iter()
            .zip(self.is_log())
            .map(|(&x, l)| if l { x.exp() } else { x })
            .collect();
        self.params_of_phys(&v, fixed_delay_s)
    }
}

/// Sections from continuous poles: conjugate pairs, then real poles two by two (slowest
/// first), the fastest real pole alone when their number is odd.
fn sections_of(poles: &[Complex64]) -> Vec<Section> {
    let mut out = Vec::new();
    let mut real: Vec<f64> = Vec::new();
    for p in poles {
        if p.im > 0.0 {
            let w = p.norm();
            out.push(Section::Pair {
                wn_rad_s: w,
                zeta: (-p.re / w).max(1e-3),
            });
        } else if p.im == 0.0 {
            real.push(-1.0 / p.re);
        }
    }
    real.sort_by(|a, b| b.total_cmp(a));
    let mut chunks = real.chunks_exact(2);
    for c in &mut chunks {
        // Two equal time constants would make the search symmetric in them: part them.
        let (a, b) = if (c[0] - c[1]).abs() <= 1e-6 * c[0] {
            (c[0] * 1.2, c[1] / 1.2)
        } else {
            (c[0], c[1])
        };
        if let Ok(s) = Section::from_real_poles(a, b) {
            out.push(s);
        }
    }
    if let [tau_s] = chunks.remainder() {
        out.push(Section::Real { tau_s: *tau_s });
    }
    out
}

/// `s = ln z / ts`, replacing poles with no stable continuous counterpart.
fn to_continuous_poles(z: &[Complex64], ts: f64, slow_tau_s: f64) -> Vec<Complex64> {
    let mut out = Vec::with_capacity(z.len());
    let mut i = 0;
    while i < z.len() {
        let p = z[i];
        let r = p.norm();
        let is_pair = p.im.abs() > 1e-9 * r.max(1e-300) && i + 1 < z.len();
        if is_pair {
            let mut s = p.ln() / ts;
            if s.re >= -1e-3 * s.norm() {
                s.re = -0.05 * s.norm();
            }
            let s = Complex64::new(s.re, s.im.abs());
            out.push(s);
            out.push(s.conj());
            i += 2;
            continue;
        }
        let s = if p.re > 0.0 && r < 1.0 {
            (r.ln() / ts).min(-1.0 / slow_tau_s)
        } else if p.re <= 0.0 {
            // On the negative real axis: no continuous pole; a fast one, half a sample.
            -2.0 / ts
        } else {
            -1.0 / slow_tau_s
        };
        out.push(Complex64::new(s, 0.0));
        i += 1;
    }
    out
}

/// The recording on a uniform grid: `(ts, u held, y interpolated)`.
fn uniform_grid(rec: &Recording, offset: bool) -> (f64, Vec<f64>, Vec<f64>) {
    let t = rec.t_s();
    let n = t.len();
    let mut steps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    steps.sort_by(f64::total_cmp);
    let span = t[n - 1] - t[0];
    let ts = steps[steps.len() / 2].max(span / (4 * n) as f64);
    let m = ((span / ts).floor() as usize + 1).min(4 * n);
    let y0 = if offset { rec.y()[0] } else { 0.0 };
    let mut ug = Vec::with_capacity(m);
    let mut yg = Vec::with_capacity(m);
    let mut j = 0;
    for k in 0..m {
        let tk = t[0] + k as f64 * ts;
        while j + 1 < n && t[j + 1] <= tk + 1e-9 * ts {
            j += 1;
        }
        ug.push(rec.u()[j]);
        let y = if j + 1 < n {
            let w = ((tk - t[j]) / (t[j + 1] - t[j])).clamp(0.0, 1.0);
            rec.y()[j] * (1.0 - w) + rec.y()[j + 1] * w
        } else {
            rec.y()[j]
        };
        yg.push(y - y0);
    }
    (ts, ug, yg)
}

/// Equation error of order `n` with delay `nk` samples, rows from the first sample on with
/// the past at rest, then Steiglitz–McBride iterations (the data filtered by the current
/// `1/F`, which for white output noise converge towards the output-error poles): the poles
/// of `F` of the ARX solve and of the last stable iterate.
fn arx_poles(u: &[f64], y: &[f64], n: usize, nk: usize) -> Vec<Vec<Complex64>> {
    let rows = y.len();
    if rows < 4 * 2 * n {
        return Vec::new();
    }
    let solve = |uf: &[f64], yf: &[f64]| -> Option<Vec<f64>> {
        let mut a = Mat::<f64>::zeros(rows, 2 * n);
        fill_differences(yf, 1, n, 0, -1.0, &mut a, 0);
        fill_differences(uf, nk, n, 0, 1.0, &mut a, n);
        let mut rhs = Mat::<f64>::zeros(rows, 1);
        for (r, &v) in yf.iter().enumerate() {
            rhs[(r, 0)] = v;
        }
        let theta = scaled_lstsq(a, rhs, n).ok()?;
        let mut den = vec![1.0];
        den.extend(from_difference_basis(&theta[..n]));
        Some(den)
    };
    let poles = |den: &[f64]| -> Option<Vec<Complex64>> {
        let mut r = poly::roots(den).ok()?;
        if r.len() != n {
            return None;
        }
        // Conjugates next to each other.
        r.sort_by(|a, b| {
            a.re.total_cmp(&b.re)
                .then(a.im.abs().total_cmp(&b.im.abs()))
        });
        Some(r)
    };
    let mut out = Vec::new();
    let Some(mut den) = solve(u, y) else {
        return out;
    };
    let Some(first) = poles(&den) else {
        return out;
    };
    out.push(first);
    let mut last = None;
    for _ in 0..SM_ITERATIONS {
        let Some(r) = poles(&den) else { break };
        if r.iter().any(|p| p.norm() >= 1.0) {
            break;
        }
        last = Some(r);
        let mut num = vec![0.0; n + 1];
        num[0] = 1.0;
        let Ok(filter) = TransferFunction::new(num, den.clone(), 1.0) else {
            break;
        };
        let (Ok(uf), Ok(yf)) = (filter.forced_response(u), filter.forced_response(y)) else {
            break;
        };
        match solve(&uf, &yf) {
            Some(d) => den = d,
            None => break,
        }
    }
    if let Some(r) = poles(&den).filter(|r| r.iter().all(|p| p.norm() < 1.0)) {
        out.push(r);
    } else if let Some(r) = last {
        out.push(r);
    }
    out
}

/// With the poles and delay of `shape` fixed, the least-squares `K N(s)`, offset and drift;
/// `None` when the gain comes out zero or the solve fails.
fn linear_fit(rec: &Recording, shape: &CtModel, o: &CtOptions) -> Option<(f64, Params)> {
    let m = o.n_zeros;
    let probe = CtModel {
        gain: 1.0,
        zeros_tau_s: Vec::new(),
        ..shape.clone()
    };
    let re = Realisation::of(&probe, m + 1);
    let mut xs = Vec::new();
    let (t, n) = (rec.t_s(), re.b.len());
    if !states(&re, t, rec.u(), shape.delay_s, &mut xs) {
        return None;
    }
    let cols = m + 1 + usize::from(o.offset) + usize::from(o.drift);
    let len = rec.len();
    let mut a = DMatrix::zeros(len, cols);
    for k in 0..len {
        let x = &xs[k * n..(k + 1) * n];
        for j in 0..=m {
            a[(k, j)] = re.rows[j].iter().zip(x).map(|(r, x)| r * x).sum::<f64>();
        }
        let mut c = m + 1;
        if o.offset {
            a[(k, c)] = 1.0;
            c += 1;
        }
        if o.drift {
            a[(k, c)] = t[k] - t[0];
        }
    }
    let mut scale = vec![1.0; cols];
    for (j, s) in scale.iter_mut().enumerate() {
        let norm = a.column(j).norm();
        if !(norm.is_finite() && norm > 0.0) {
            return None;
        }
        *s = norm;
        a.column_mut(j).scale_mut(1.0 / norm);
    }
    let b = DVector::from_column_slice(rec.y());
    let x = a.clone().svd(true, true).solve(&b, 1e-12).ok()?;
    let r = (&a * &x - &b).norm_squared();
    let coef: Vec<f64> = x.iter().zip(&scale).map(|(x, s)| x / s).collect();
    let gain = coef[0];
    if !(gain.is_finite() && gain.abs() > f64::MIN_POSITIVE && r.is_finite()) {
        return None;
    }
    // N(s) = 1 + c₁ s + … → its roots → τz = −1/s (the real part of it for a complex pair).
    let mut zeros_tau_s = Vec::with_capacity(m);
    if m > 0 {
        let desc: Vec<f64> = coef[..=m].iter().rev().map(|c| c / gain).collect();
        let roots = poly::roots(&desc).unwrap_or_default();
        for z in roots.iter().take(m) {
            let tz = (-1.0 / z).re;
            zeros_tau_s.push(if tz.is_finite() { tz } else { 0.0 });
        }
        zeros_tau_s.resize(m, 0.0);
    }
    let mut c = m + 1;
    let offset = if o.offset {
        c += 1;
        coef[c - 1]
    } else {
        0.0
    };
    let drift = if o.drift { coef[c] } else { 0.0 };
    Some((
        r,
        Params {
            model: CtModel {
                gain,
                zeros_tau_s,
                ..shape.clone()
            },
            offset,
            drift,
        },
    ))
}

/// The start (see the module docs): the best linear fit over candidate poles and delays.
fn start(rec: &Recording, o: &CtOptions) -> Result<Params> {
    let t = rec.t_s();
    let span = t[t.len() - 1] - t[0];
    let (ts, ug, yg) = uniform_grid(rec, o.offset);
    let n = o.n_poles;
    let slow = 10.0 * span;
    let mut candidates: Vec<(Vec<Section>, Vec<f64>)> = Vec::new();
    let delays_around = |nk: usize| -> Vec<f64> {
        match o.delay {
            Delay::None => vec![0.0],
            Delay::Fixed { delay_s } => vec![delay_s],
            Delay::Fit => (-2..=2)
                .map(|q| ((nk as f64 - 1.0) + 0.25 * f64::from(q)) * ts)
                .filter(|d| *d >= 0.0)
                .collect(),
        }
    };
    let nk_range: Vec<usize> = match o.delay {
        Delay::None => vec![1],
        Delay::Fixed { delay_s } => vec![((delay_s / ts).round() as usize).min(1000) + 1],
        Delay::Fit => (1..=12.min(ug.len() / 10).max(1)).collect(),
    };
    for nk in nk_range {
        for z in arx_poles(&ug, &yg, n, nk) {
            let s = to_continuous_poles(&z, ts, slow);
            let sections = sections_of(&s);
            if sections.iter().map(Section::order).sum::<usize>() == n {
                candidates.push((sections, delays_around(nk)));
            }
        }
    }
    // Log-spaced real poles from three samples to a third of the record.
    let lo = 3.0 * ts;
    let hi = (span / 3.0).max(2.0 * lo);
    let taus: Vec<Complex64> = (0..n)
        .map(|i| {
            let f = if n > 1 {
                i as f64 / (n - 1) as f64
            } else {
                0.5
            };
            Complex64::new(-1.0 / (lo.ln() + (hi.ln() - lo.ln()) * f).exp(), 0.0)
        })
        .collect();
    let all_delays: Vec<f64> = match o.delay {
        Delay::Fit => (0..=48).map(|q| 0.25 * f64::from(q) * ts).collect(),
        _ => delays_around(1),
    };
    candidates.push((sections_of(&taus), all_delays));
    let mut best: Option<(f64, Params)> = None;
    for (sections, delays) in candidates {
        for d in delays {
            let shape = CtModel {
                gain: 1.0,
                sections: sections.clone(),
                zeros_tau_s: Vec::new(),
                delay_s: d,
            };
            if let Some((r, p)) = linear_fit(rec, &shape, o)
                && best.as_ref().is_none_or(|(r0, _)| r < *r0)
            {
                best = Some((r, p));
            }
        }
    }
    best.map(|(_, p)| p).ok_or(Error::Numerical {
        what: "the continuous-time start (no candidate gave a finite least-squares fit)",
    })
}

/// Fits the continuous-time model of `o` to `rec` (see the module docs).
///
/// # Errors
/// [`Error::InvalidOrder`] for `n_poles` of 0 or above [`MAX_POLES`], or `n_zeros ≥ n_poles`;
/// [`Error::InvalidParameter`] for a bad tolerance, no iterations or a negative fixed delay;
/// [`Error::TooFewSamples`] when there are not at least two more samples than parameters;
/// [`Error::NotPersistentlyExciting`] for an input that is zero throughout;
/// [`Error::NotIdentifiable`] when the Jacobian at the optimum is conditioned beyond
/// [`CONDITION_BOUND`]; [`Error::Numerical`] when no start can be found.
pub fn fit_ct(rec: &Recording, o: &CtOptions) -> Result<CtFit> {
    check_orders(o.n_poles, o.n_zeros)?;
    InvalidParameter::check("tolerance", o.tolerance, "a finite value > 0", |v| v > 0.0)?;
    if o.max_iterations == 0 {
        return Err(InvalidParameter::new("max_iterations", 0.0, "at least 1").into());
    }
    let fixed_delay_s = match o.delay {
        Delay::Fixed { delay_s } => {
            InvalidParameter::check("delay_s", delay_s, "a delay >= 0", |d| d >= 0.0)?
        }
        _ => 0.0,
    };
    let n = rec.len();
    let np = 1
        + o.n_poles
        + o.n_zeros
        + usize::from(o.delay == Delay::Fit)
        + usize::from(o.offset)
        + usize::from(o.drift);
    if n <= np + 1 {
        return Err(Error::TooFewSamples {
            what: "a continuous-time fit",
            needed: np + 2,
            got: n,
        });
    }
    if rec.u().iter().all(|&u| u == 0.0) {
        return Err(Error::NotPersistentlyExciting {
            order: o.n_poles,
            rank: 0,
            columns: np,
        });
    }
    let p = start(rec, o)?;
    let layout = Layout {
        orders: p.model.sections.iter().map(Section::order).collect(),
        n_zeros: o.n_zeros,
        delay: o.delay,
        offset: o.offset,
        drift: o.drift,
    };
    let map_theta = |v: &[f64]| layout.params_of_theta(v, fixed_delay_s);
    // Keep a projected delay in the coordinates: they are taken back from the model.
    let Search {
        params: p,
        theta: th,
        cost,
        simulated: sim,
        iterations,
        termination,
    } = search::levenberg_marquardt(
        rec,
        p,
        &map_theta,
        &|q: &Params| layout.to_theta(q),
        o.max_iterations,
        o.tolerance,
    )
    .ok_or(Error::Numerical {
        what: "the continuous-time start's simulation",
    })?;
    let mut buf = vec![0.0; n];

    // The Jacobian in the physical coordinates, by the chain rule from the search's.
    let jt = search::jacobian(rec, &th, &sim, &map_theta, &mut buf).ok_or(Error::Numerical {
        what: "the continuous-time Jacobian at the optimum",
    })?;
    let phys = layout.to_phys(&p);
    let mut j = jt;
    for (c, (&x, l)) in phys.iter().zip(layout.is_log()).enumerate() {
        if l {
            j.column_mut(c).scale_mut(1.0 / x);
        }
    }
    let (condition, weakest) = identifiability::scaled_condition(&j);
    if condition.is_nan() || condition > CONDITION_BOUND {
        return Err(Error::NotIdentifiable {
            combination: identifiability::describe_combination(
                &weakest,
                &layout.names(),
                "unit-scaled coordinates",
            ),
            condition,
            bound: CONDITION_BOUND,
        });
    }
    let sigma2 = cost / (n - np) as f64;
    let residuals: Vec<f64> = rec.y().iter().zip(&sim).map(|(y, m)| y - m).collect();
    let (cov, covariance) =
        uncertainty::covariance(&j, &residuals, o.covariance).ok_or(Error::Numerical {
            what: "the continuous-time covariance (JᵀJ is singular)",
        })?;
    let est = |i: usize| Estimate::new(phys[i], cov[(i, i)]);
    let mut idx = 1;
    let mut poles = Vec::new();
    for s in &p.model.sections {
        match *s {
            Section::Real { .. } => {
                poles.push(PoleEstimate::Real { tau_s: est(idx) });
                idx += 1;
            }
            Section::Pair { wn_rad_s: w, zeta } => {
                let (iw, iz) = (idx, idx + 1);
                idx += 2;
                if zeta < 1.0 {
                    poles.push(PoleEstimate::Pair {
                        wn_rad_s: est(iw),
                        zeta: est(iz),
                    });
                    continue;
                }
                // Two real poles τ = (ζ ± √(ζ² − 1))/ωn, by the delta method.
                let root = (zeta * zeta - 1.0).max(0.0).sqrt();
                for sign in [1.0, -1.0] {
                    let tau = (zeta + sign * root) / w;
                    let dw = -tau / w;
                    let dz = if root > 0.0 {
                        (1.0 + sign * zeta / root) / w
                    } else {
                        f64::INFINITY
                    };
                    let var = dw * dw * cov[(iw, iw)]
                        + dz * dz * cov[(iz, iz)]
                        + 2.0 * dw * dz * cov[(iw, iz)];
                    poles.push(PoleEstimate::Real {
                        tau_s: Estimate::new(tau, var),
                    });
                }
            }
        }
    }
    let zeros_tau_s = (0..o.n_zeros).map(|k| est(idx + k)).collect();
    idx += o.n_zeros;
    let mut nuisance = |on: bool| {
        on.then(|| {
            idx += 1;
            est(idx - 1)
        })
    };
    let delay_s = nuisance(o.delay == Delay::Fit);
    let offset = nuisance(o.offset);
    let drift_per_s = nuisance(o.drift);
    let fit_percent = metrics::fit_percent(rec.y(), &sim)?;
    Ok(CtFit {
        gain: est(0),
        model: p.model,
        poles,
        zeros_tau_s,
        delay_s,
        offset,
        drift_per_s,
        fit_percent,
        residual_std: sigma2.sqrt(),
        residual_lag1: uncertainty::lag1_autocorrelation(&residuals),
        covariance,
        condition,
        iterations,
        termination,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipmc_plant::IpmcModel;
    use ipmc_plant::sensors::GaussianNoise;

    /// 20 s at 60 fps with 1 % of the frames dropped, a 1 V step from rest at 0.5 s.
    fn camera_step() -> (Vec<f64>, Vec<f64>) {
        let t: Vec<f64> = (0..1200)
            .filter(|k| k % 100 != 37)
            .map(|k| k as f64 / 60.0)
            .collect();
        let u = t
            .iter()
            .map(|&t| if t >= 0.5 { 1.0 } else { 0.0 })
            .collect();
        (t, u)
    }

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs()
    }

    /// The real time constants and complex pairs of a fit, slowest first.
    fn split(fit: &CtFit) -> (Vec<f64>, Vec<(f64, f64)>) {
        let mut real = Vec::new();
        let mut pairs = Vec::new();
        for p in &fit.poles {
            match p {
                PoleEstimate::Real { tau_s } => real.push(tau_s.value),
                PoleEstimate::Pair { wn_rad_s, zeta } => pairs.push((wn_rad_s.value, zeta.value)),
            }
        }
        real.sort_by(|a, b| b.total_cmp(a));
        (real, pairs)
    }

    #[test]
    fn an_instantaneous_response_ends_in_a_refusal_not_a_hang() {
        // y = u (to 1e-9): the best one-pole fit has τ → 0, e^θ underflows and [A B]·dt goes
        // infinite. The exponential is refused there, the search steps back, and the fit ends.
        let t: Vec<f64> = (0..400).map(|k| k as f64 * 0.01).collect();
        let u: Vec<f64> = (0..400)
            .map(|k| if (k / 25) % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let y: Vec<f64> = u
            .iter()
            .enumerate()
            .map(|(k, v)| v + 1e-9 * ((k * 7919) % 13) as f64)
            .collect();
        let rec = Recording::new(t, u, y).unwrap();
        // As the discrete fit's start asks for it (`oe`): no offset, a fixed zero delay.
        let options = CtOptions {
            delay: Delay::Fixed { delay_s: 0.0 },
            offset: false,
            ..CtOptions::new(1, 0)
        };
        let fit = fit_ct(&rec, &options);
        assert!(
            matches!(fit, Err(Error::NotIdentifiable { .. })),
            "{:?}",
            fit.map(|f| f.poles)
        );
    }

    #[test]
    fn simulation_matches_ipmc_plants_zoh_discretisation() {
        // The resonant 4-pole strip: our cascade and exponentials against ipmc-plant's
        // controllable-form ZOH transfer function, an independent path.
        let strip = IpmcModel::builder()
            .gain(0.006)
            .tau1_s(0.114)
            .beta(0.5)
            .tau_r_s(4.0)
            .resonance(8.0, 0.15)
            .build()
            .unwrap();
        let ours = CtModel::new(
            0.003,
            vec![
                Section::from_real_poles(4.0, 0.114).unwrap(),
                Section::Pair {
                    wn_rad_s: 2.0 * std::f64::consts::PI * 8.0,
                    zeta: 0.15,
                },
            ],
            vec![8.0],
            0.0,
        )
        .unwrap();
        // At 60 fps (at 1 kHz the plant's 4th-order z-polynomials, poles within 2.5e-4 of
        // z = 1, themselves round at the 1e-9 level).
        let ts = 1.0 / 60.0;
        let t: Vec<f64> = (0..1200).map(|k| k as f64 * ts).collect();
        let u: Vec<f64> = (0..1200).map(|k| ((k / 90) % 2) as f64).collect();
        let y = ours.simulate(&t, &u).unwrap();
        let reference = strip.discretize(ts).unwrap().forced_response(&u).unwrap();
        let scale = reference.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for (a, b) in y.iter().zip(&reference) {
            assert!((a - b).abs() < 1e-9 * scale, "{a} vs {b}");
        }
        // And our own conversion through ContinuousTf agrees with the plant's model.
        let h = ours.to_discrete(ts).unwrap();
        let again = h.forced_response(&u).unwrap();
        for (a, b) in again.iter().zip(&reference) {
            assert!((a - b).abs() < 1e-9 * scale, "{a} vs {b}");
        }
        // A delay of 7 samples: the shifted-breakpoint integration against z⁻⁷.
        let delayed = CtModel::new(0.003, ours.sections().to_vec(), vec![8.0], 7.0 * ts).unwrap();
        let y = delayed.simulate(&t, &u).unwrap();
        let reference = delayed
            .to_discrete(ts)
            .unwrap()
            .forced_response(&u)
            .unwrap();
        for (a, b) in y.iter().zip(&reference) {
            assert!((a - b).abs() < 1e-9 * scale, "{a} vs {b}");
        }
        assert!(delayed.to_discrete(2.0 * ts / 3.0).is_err());
    }

    #[test]
    fn a_fractional_delay_splits_the_hold_exactly() {
        // A first-order lag, a unit step at t = 0 delayed by d: y = K (1 − e^(−(t − d)/τ)).
        let m = CtModel::new(1.5, vec![Section::Real { tau_s: 0.2 }], vec![], 0.03).unwrap();
        let t: Vec<f64> = (0..200)
            .map(|k| k as f64 / 60.0 + 1e-4 * ((k * 7) % 5) as f64)
            .collect();
        let u = vec![1.0; t.len()];
        let y = m.simulate(&t, &u).unwrap();
        for (tk, yk) in t.iter().zip(&y) {
            let exact = if *tk - t[0] > 0.03 {
                1.5 * (1.0 - (-(tk - t[0] - 0.03) / 0.2).exp())
            } else {
                0.0
            };
            assert!((yk - exact).abs() < 1e-12, "t {tk}: {yk} vs {exact}");
        }
    }

    #[test]
    fn two_poles_and_a_zero_from_a_camera_step() {
        let (t, u) = camera_step();
        let truth = CtModel::new(
            0.006,
            vec![Section::from_real_poles(1.5, 0.114).unwrap()],
            vec![0.5],
            0.0,
        )
        .unwrap();
        let y: Vec<f64> = truth
            .simulate(&t, &u)
            .unwrap()
            .iter()
            .map(|y| y + 1e-4)
            .collect();
        let fit = fit_ct(&Recording::new(t, u, y).unwrap(), &CtOptions::new(2, 1)).unwrap();
        let (real, pairs) = split(&fit);
        assert!(pairs.is_empty(), "{fit:?}");
        assert!(rel(fit.gain.value, 0.006) < 1e-6, "{fit:?}");
        assert!(rel(real[0], 1.5) < 1e-6, "{fit:?}");
        assert!(rel(real[1], 0.114) < 1e-6, "{fit:?}");
        assert!(rel(fit.zeros_tau_s[0].value, 0.5) < 1e-6, "{fit:?}");
        assert!(rel(fit.offset.unwrap().value, 1e-4) < 1e-6, "{fit:?}");
        assert!(fit.fit_percent > 99.99);
    }

    #[test]
    fn the_resonant_strip_from_a_camera_step() {
        let (t, u) = camera_step();
        let strip = IpmcModel::builder()
            .gain(0.006)
            .tau1_s(0.114)
            .beta(0.5)
            .tau_r_s(4.0)
            .resonance(8.0, 0.15)
            .build()
            .unwrap();
        let truth = CtModel::new(
            0.003,
            vec![
                Section::from_real_poles(4.0, 0.114).unwrap(),
                Section::Pair {
                    wn_rad_s: 2.0 * std::f64::consts::PI * 8.0,
                    zeta: 0.15,
                },
            ],
            vec![8.0],
            0.0,
        )
        .unwrap();
        let y = truth.simulate(&t, &u).unwrap();
        // The truth is the plant's strip (checked on a uniform grid above): same DC gain.
        assert!(rel(strip.static_gain(), 0.003) < 1e-12);
        let fit = fit_ct(&Recording::new(t, u, y).unwrap(), &CtOptions::new(4, 1)).unwrap();
        let (real, pairs) = split(&fit);
        assert_eq!((real.len(), pairs.len()), (2, 1), "{fit:?}");
        assert!(rel(fit.gain.value, 0.003) < 1e-6, "{fit:?}");
        assert!(rel(real[0], 4.0) < 1e-5, "{fit:?}");
        assert!(rel(real[1], 0.114) < 1e-5, "{fit:?}");
        assert!(
            rel(pairs[0].0, 2.0 * std::f64::consts::PI * 8.0) < 1e-5,
            "{fit:?}"
        );
        assert!(rel(pairs[0].1, 0.15) < 1e-5, "{fit:?}");
        assert!(rel(fit.zeros_tau_s[0].value, 8.0) < 1e-5, "{fit:?}");
        let tf = fit.model.to_continuous_tf().unwrap();
        assert!(rel(tf.dc_gain().unwrap(), 0.003) < 1e-6);
    }

    #[test]
    fn a_delay_of_30_ms_is_recovered() {
        let (t, u) = camera_step();
        let truth = CtModel::new(
            0.006,
            vec![Section::from_real_poles(0.8, 0.05).unwrap()],
            vec![],
            0.030,
        )
        .unwrap();
        let y = truth.simulate(&t, &u).unwrap();
        let o = CtOptions {
            delay: Delay::Fit,
            ..CtOptions::new(2, 0)
        };
        let fit = fit_ct(&Recording::new(t, u, y).unwrap(), &o).unwrap();
        let d = fit.delay_s.unwrap();
        assert!((d.value - 0.030).abs() < 1e-7, "{fit:?}");
        let (real, _) = split(&fit);
        assert!(
            rel(real[0], 0.8) < 1e-6 && rel(real[1], 0.05) < 1e-5,
            "{fit:?}"
        );
    }

    #[test]
    fn jittered_time_stamps_work() {
        // Every interval different (±2 ms of jitter): one exponential per sample.
        let t: Vec<f64> = (0..600)
            .map(|k| k as f64 / 60.0 + 2e-3 * (((k * 7919) % 101) as f64 / 50.0 - 1.0))
            .collect();
        let u: Vec<f64> = t
            .iter()
            .map(|&t| if t >= 0.3 { 1.0 } else { 0.0 })
            .collect();
        let truth = CtModel::new(
            2.0,
            vec![Section::Pair {
                wn_rad_s: 12.0,
                zeta: 0.3,
            }],
            vec![],
            0.0,
        )
        .unwrap();
        let y = truth.simulate(&t, &u).unwrap();
        let fit = fit_ct(&Recording::new(t, u, y).unwrap(), &CtOptions::new(2, 0)).unwrap();
        let (_, pairs) = split(&fit);
        assert!(
            rel(pairs[0].0, 12.0) < 1e-6 && rel(pairs[0].1, 0.3) < 1e-6,
            "{fit:?}"
        );
        assert!(rel(fit.gain.value, 2.0) < 1e-6);
    }

    /// The intervals cover the truth 95 % of the time: 1000 noisy replicas of a first-order
    /// step (K, τ only), each parameter's coverage within 93–97 %.
    #[test]
    fn intervals_cover_the_truth() {
        let t: Vec<f64> = (0..300)
            .filter(|k| k % 100 != 37)
            .map(|k| k as f64 / 60.0)
            .collect();
        let u: Vec<f64> = t
            .iter()
            .map(|&t| if t >= 0.5 { 1.0 } else { 0.0 })
            .collect();
        let truth = CtModel::new(0.006, vec![Section::Real { tau_s: 0.4 }], vec![], 0.0).unwrap();
        let clean = truth.simulate(&t, &u).unwrap();
        let mut noise = GaussianNoise::new(1e-4, 2027).unwrap();
        let o = CtOptions {
            offset: false,
            ..CtOptions::new(1, 0)
        };
        let replicas = 1000;
        let mut covered = [0usize; 2];
        for _ in 0..replicas {
            let y: Vec<f64> = clean.iter().map(|c| c + noise.sample()).collect();
            let fit = fit_ct(&Recording::new(t.clone(), u.clone(), y).unwrap(), &o).unwrap();
            let PoleEstimate::Real { tau_s } = fit.poles[0] else {
                panic!("{fit:?}")
            };
            covered[0] += usize::from(fit.gain.covers(0.006));
            covered[1] += usize::from(tau_s.covers(0.4));
        }
        for (name, c) in ["K", "tau_s"].iter().zip(covered) {
            let rate = c as f64 / replicas as f64;
            eprintln!(
                "{name}: 95 % interval covered the truth in {:.1} % of {replicas}",
                100.0 * rate
            );
            assert!((0.93..=0.97).contains(&rate), "{name}: coverage {rate}");
        }
    }

    #[test]
    fn the_noisy_resonant_strip_lands_within_its_intervals() {
        // σ = 0.03 mm on a 3 mm step: the start's Steiglitz–McBride poles find the resonance
        // (plain ARX, biased by the noise, does not), and every estimate is within 4 standard
        // errors of the truth.
        let (t, u) = camera_step();
        let truth = CtModel::new(
            0.003,
            vec![
                Section::from_real_poles(4.0, 0.114).unwrap(),
                Section::Pair {
                    wn_rad_s: 2.0 * std::f64::consts::PI * 8.0,
                    zeta: 0.15,
                },
            ],
            vec![8.0],
            0.0,
        )
        .unwrap();
        let mut noise = GaussianNoise::new(3e-5, 7).unwrap();
        let y: Vec<f64> = truth
            .simulate(&t, &u)
            .unwrap()
            .into_iter()
            .map(|y| y + noise.sample())
            .collect();
        let fit = fit_ct(&Recording::new(t, u, y).unwrap(), &CtOptions::new(4, 1)).unwrap();
        let near = |e: &Estimate, x: f64| (e.value - x).abs() < 4.0 * e.std_err;
        assert!(near(&fit.gain, 0.003), "{fit:?}");
        assert!(near(&fit.zeros_tau_s[0], 8.0), "{fit:?}");
        let mut taus = Vec::new();
        for p in &fit.poles {
            match p {
                PoleEstimate::Real { tau_s } => taus.push(*tau_s),
                PoleEstimate::Pair { wn_rad_s, zeta } => {
                    assert!(near(wn_rad_s, 2.0 * std::f64::consts::PI * 8.0), "{fit:?}");
                    assert!(near(zeta, 0.15), "{fit:?}");
                }
            }
        }
        taus.sort_by(|a, b| b.value.total_cmp(&a.value));
        assert_eq!(taus.len(), 2, "{fit:?}");
        assert!(near(&taus[0], 4.0) && near(&taus[1], 0.114), "{fit:?}");
    }

    #[test]
    fn bad_requests_are_refused_naming_the_value() {
        let (t, u) = camera_step();
        let truth = CtModel::new(1.0, vec![Section::Real { tau_s: 0.3 }], vec![], 0.0).unwrap();
        let y = truth.simulate(&t, &u).unwrap();
        let rec = Recording::new(t.clone(), u.clone(), y.clone()).unwrap();
        assert!(matches!(
            fit_ct(&rec, &CtOptions::new(2, 2)),
            Err(Error::InvalidOrder {
                name: "n_zeros",
                value: 2,
                ..
            })
        ));
        assert!(matches!(
            fit_ct(&rec, &CtOptions::new(MAX_POLES + 1, 0)),
            Err(Error::InvalidOrder {
                name: "n_poles",
                value: 9,
                ..
            })
        ));
        assert!(matches!(
            fit_ct(&rec, &CtOptions::new(0, 0)),
            Err(Error::InvalidOrder {
                name: "n_poles",
                ..
            })
        ));
        let o = CtOptions {
            delay: Delay::Fixed { delay_s: -0.01 },
            ..CtOptions::new(1, 0)
        };
        assert!(matches!(fit_ct(&rec, &o), Err(Error::InvalidParameter(p)) if p.name == "delay_s"));
        // Ten parameters (K, 4 poles, 3 zeros, offset, drift) from 10 samples.
        let short = Recording::new(t[..10].to_vec(), u[..10].to_vec(), y[..10].to_vec()).unwrap();
        let o = CtOptions {
            drift: true,
            ..CtOptions::new(4, 3)
        };
        assert!(matches!(
            fit_ct(&short, &o),
            Err(Error::TooFewSamples {
                needed: 12,
                got: 10,
                ..
            })
        ));
        let zeros = vec![0.0; t.len()];
        let flat = Recording::new(t.clone(), zeros.clone(), y.clone()).unwrap();
        assert!(matches!(
            fit_ct(&flat, &CtOptions::new(1, 0)),
            Err(Error::NotPersistentlyExciting { rank: 0, .. })
        ));
        let mut bad = u.clone();
        bad[3] = f64::NAN;
        assert!(matches!(
            truth.simulate(&t, &bad),
            Err(Error::NonFiniteSample {
                column: "u",
                index: 3,
                ..
            })
        ));
        assert!(matches!(
            Recording::new(t.clone(), bad, y),
            Err(Error::NonFiniteSample {
                column: "u",
                index: 3,
                ..
            })
        ));
        assert!(matches!(
            CtModel::new(1.0, vec![Section::Real { tau_s: -1.0 }], vec![], 0.0),
            Err(Error::InvalidParameter(p)) if p.name == "tau_s"
        ));
    }

    #[test]
    fn a_model_the_data_do_not_determine_is_refused() {
        // A first-order step fitted with three poles and two zeros: the extra pole–zero pairs
        // cancel and move freely without changing the response.
        let (t, u) = camera_step();
        let truth = CtModel::new(1.0, vec![Section::Real { tau_s: 0.3 }], vec![], 0.0).unwrap();
        let y = truth.simulate(&t, &u).unwrap();
        let rec = Recording::new(t, u, y).unwrap();
        let err = fit_ct(&rec, &CtOptions::new(3, 2)).unwrap_err();
        assert!(matches!(err, Error::NotIdentifiable { .. }), "{err:?}");
        eprintln!("{err}");
    }
}
