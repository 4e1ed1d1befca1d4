//! The strip's physical parameters from a recording: the grey-box family of ipmc-plant
//! ([`IpmcModel`]: gain K, fast time constant τ1, relaxation fraction β and time τr) fitted by
//! output error at the recording's **own sample times**, uniform or not, with 95 % intervals.
//!
//! The model is `G(s) = K (τr s + 1 − β) / ((τ1 s + 1)(τr s + 1))`, two first-order modes
//! `A/(τ1 s + 1) + B/(τr s + 1)` with `A = K (τr − (1 − β) τ1)/(τr − τ1)` and
//! `B = K (1 − β) − A`. Between two time stamps the input is held (zero-order hold), so each
//! mode is advanced exactly by `x ← e^(−Δt/τ) x + (1 − e^(−Δt/τ)) g u` whatever the gap: a
//! dropped frame is a longer step, not an error. Optional: a bending resonance
//! `ωn²/(s² + 2ζωn s + ωn²)` in series (a complex mode pair, advanced the same exact way), an
//! input delay (the held input's breakpoints shifted, integrated exactly across them), and the
//! nuisance parameters, an offset and a linear drift of the output.
//!
//! The fit:
//! 1. a start from the data: over a grid of (τ1, τr) the model is linear in (A, B, offset,
//!    drift), solved by least squares, so a step, a square or a sweep all give one;
//! 2. Levenberg–Marquardt on the simulated output's squared error (the paper's eq. 1), in
//!    `K, ln τ1, β, ln(τr − τ1)` so that the time constants stay ordered and positive (and
//!    `ln fn`, `logit ζ`, `√delay`), in stages: the strip; then the delay from a scan that
//!    regrids τ1 (a delay and the fast lag trade against each other); then the resonance from
//!    an (fn, ζ) grid that hands its lag `2ζ/ωn` back from the delay;
//! 3. the covariance from the Jacobian in the physical parameters at the optimum: `σ² (JᵀJ)⁻¹`
//!    with `σ² = RSS/(N − p)` for white residuals, the Newey–West sandwich when they are
//!    coloured (pixels, an unmodelled mode; see [`crate::uncertainty`]); 95 % intervals
//!    `±1.96` standard errors.
//!
//! ```
//! use ipmc_ident::dataset::Recording;
//! use ipmc_ident::greybox::{GreyBoxOptions, fit_greybox, simulate};
//! use ipmc_plant::IpmcModel;
//!
//! // A 1 V step filmed at 60 fps for 20 s, every 50th frame dropped.
//! let truth = IpmcModel::builder().gain(0.006).tau1_s(0.114).beta(1.0).tau_r_s(4.8).build()?;
//! let t: Vec<f64> = (0..1200).filter(|k| k % 50 != 49).map(|k| k as f64 / 60.0).collect();
//! let u = vec![1.0; t.len()];
//! let y = simulate(&truth, &t, &u)?;
//! let fit = fit_greybox(&Recording::new(t, u, y)?, &GreyBoxOptions::default())?;
//! assert!((fit.tau_r_s.value - 4.8).abs() < 1e-4);
//! assert!((fit.beta.value - 1.0).abs() < 1e-6);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use crate::censored;
use crate::dataset::Recording;
use crate::identifiability;
use crate::metrics;
pub use crate::search::Termination;
use crate::search::{self, Search, Simulate};
use crate::uncertainty::{self, CovarianceMethod, CovarianceUsed, Estimate};
use crate::{Error, Result};
use ipmc_plant::{InvalidParameter, IpmcModel};
use nalgebra::{Complex, DMatrix, DVector};

/// What to fit besides the strip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GreyBoxOptions {
    /// Fit a constant output offset (default true: a camera's zero is never exact).
    pub offset: bool,
    /// Fit a linear output drift (default false).
    pub drift: bool,
    /// Fit a bending resonance `ωn² / (s² + 2ζωn s + ωn²)` in series with the strip (default
    /// false). Its frequency is searched between 3 cycles per record and 0.45 / (median sample
    /// interval), i.e. below the recording's Nyquist frequency; its damping in (0, 1).
    pub resonance: bool,
    /// Fit an input delay (dead time) in seconds (default false).
    pub delay: bool,
    /// The largest delay searched (s); `None` (the default): a tenth of the record, at most
    /// 50 median sample intervals.
    pub max_delay_s: Option<f64>,
    /// Levenberg–Marquardt iterations at most (default 200).
    pub max_iterations: usize,
    /// Stop when the relative decrease of the squared error is below this (default 1e-12).
    pub tolerance: f64,
    /// How the intervals treat coloured residuals (default [`CovarianceMethod::Auto`]).
    pub covariance: CovarianceMethod,
    /// The output's resolution (a camera's pixel, in output units), when the recording is
    /// rounded to it: the fit is then the maximum likelihood of the readings as the intervals
    /// they are, with Gaussian noise before the rounding (EM), and the intervals come from its
    /// scores. `None` (the default): least squares on the readings as numbers, which pixels
    /// of a size comparable to the noise bias by about a standard error.
    pub quantum: Option<f64>,
}

impl Default for GreyBoxOptions {
    fn default() -> Self {
        Self {
            offset: true,
            drift: false,
            resonance: false,
            delay: false,
            max_delay_s: None,
            max_iterations: 200,
            tolerance: 1e-12,
            covariance: CovarianceMethod::Auto,
            quantum: None,
        }
    }
}

impl GreyBoxOptions {
    /// How many parameters the fit has.
    pub fn parameter_count(&self) -> usize {
        4 + 2 * usize::from(self.resonance)
            + usize::from(self.delay)
            + usize::from(self.offset)
            + usize::from(self.drift)
    }
}

/// The fit.
#[derive(Debug, Clone, PartialEq)]
pub struct GreyBoxFit {
    /// The fitted strip (with its resonance, when fitted; the delay is [`GreyBoxFit::delay_s`]).
    ///
    /// A fully relaxing strip (β = 1) is estimated on either side of 1 by the noise: the
    /// estimate [`GreyBoxFit::beta`] is kept as it is (so that its interval keeps its
    /// coverage), and the model takes the nearest physical β in [0, 1].
    pub model: IpmcModel,
    /// K (output units per volt).
    pub gain: Estimate,
    /// τ1 (s).
    pub tau1_s: Estimate,
    /// β (the fraction that relaxes back).
    pub beta: Estimate,
    /// τr (s).
    pub tau_r_s: Estimate,
    /// The DC gain `K (1 − β)`.
    pub static_gain: Estimate,
    /// The resonance frequency `ωn / 2π` (Hz), when fitted.
    pub resonance_hz: Option<Estimate>,
    /// The resonance's damping ratio ζ, when fitted.
    pub damping: Option<Estimate>,
    /// The input delay (s), when fitted.
    pub delay_s: Option<Estimate>,
    /// The output offset, when fitted.
    pub offset: Option<Estimate>,
    /// The output drift per second, when fitted.
    pub drift_per_s: Option<Estimate>,
    /// Fit % of the simulation (`100 (1 − ‖y − ŷ‖/‖y − ȳ‖)`).
    pub fit_percent: f64,
    /// The residuals' standard deviation `√(RSS/(N − p))`.
    pub residual_std: f64,
    /// With [`GreyBoxOptions::quantum`]: the readings' noise before the rounding to pixels
    /// (its maximum-likelihood standard deviation), in output units.
    pub reading_noise_std: Option<f64>,
    /// The residuals' lag-1 autocorrelation (near 0 for white residuals).
    pub residual_lag1: f64,
    /// The covariance the intervals come from (Newey–West when the residuals are coloured).
    pub covariance: CovarianceUsed,
    /// Levenberg–Marquardt iterations.
    pub iterations: usize,
    /// Why it stopped.
    pub termination: Termination,
}

impl GreyBoxFit {
    /// The fitted strip's response (with its delay, without offset or drift) at `t_s` to `u`,
    /// from rest: what to compare with a fresh recording.
    ///
    /// # Errors
    /// As [`simulate`].
    pub fn response(&self, t_s: &[f64], u: &[f64]) -> Result<Vec<f64>> {
        // The model's β is the physical one (see `model`).
        simulate_delayed(&self.model, self.delay_s.map_or(0.0, |d| d.value), t_s, u)
    }
}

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
struct Params {
    gain: f64,
    tau1_s: f64,
    beta: f64,
    tau_r_s: f64,
    /// (frequency in Hz, damping ratio).
    resonance: Option<(f64, f64)>,
    delay_s: f64,
    offset: f64,
    drift: f64,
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

impl Simulate for Params {
    fn simulate(&self, t: &[f64], u: &[f64], y: &mut [f64]) -> bool {
        Params::simulate(self, t, u, y)
    }
}

impl Params {
    fn of(m: &IpmcModel) -> Self {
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
    fn simulate(&self, t: &[f64], u: &[f64], y: &mut [f64]) -> bool {
        let Some(modes) = self.modes() else {
            return false;
        };
        if !(self.delay_s >= 0.0 && self.delay_s.is_finite()) {
            return false;
        }
        let mut x = State::default();
        let t0 = t[0];
        let d = self.delay_s;
        // u[j] drives the strip from t[j] + d until t[j + 1] + d; before t[0] + d, 0.
        let (mut now, mut held, mut j) = (t0, 0.0, 0);
        for k in 0..t.len() {
            while j < t.len() && t[j] + d <= t[k] {
                modes.advance(&mut x, t[j] + d - now, held);
                now = t[j] + d;
                held = u[j];
                j += 1;
            }
            modes.advance(&mut x, t[k] - now, held);
            now = t[k];
            y[k] = modes.output(&x) + self.offset + self.drift * (t[k] - t0);
        }
        y.iter().all(|v| v.is_finite())
    }
}

/// The search's coordinates: `K, ln τ1, β, ln(τr − τ1)`, then `ln fn, logit ζ` (resonance),
/// `√delay`, offset and drift, those that are fitted.
fn to_theta(p: &Params, o: &GreyBoxOptions) -> Vec<f64> {
    let (f, z) = p.resonance.unwrap_or((1.0, 0.5));
    with_options(
        vec![p.gain, p.tau1_s.ln(), p.beta, (p.tau_r_s - p.tau1_s).ln()],
        [f.ln(), (z / (1.0 - z)).ln()],
        p.delay_s.sqrt(),
        p,
        o,
    )
}

fn from_theta(th: &[f64], o: &GreyBoxOptions) -> Params {
    let tau1 = th[1].exp();
    let mut p = unpack(th, o);
    p.tau1_s = tau1;
    p.tau_r_s = tau1 + th[3].exp();
    if let Some((f, z)) = p.resonance {
        p.resonance = Some((f.exp(), 1.0 / (1.0 + (-z).exp())));
    }
    p.delay_s *= p.delay_s;
    p
}

/// The physical coordinates (for the covariance): `K, τ1, β, τr`, `fn, ζ`, delay, offset and
/// drift, those that are fitted.
fn to_phys(p: &Params, o: &GreyBoxOptions) -> Vec<f64> {
    let (f, z) = p.resonance.unwrap_or((1.0, 0.5));
    with_options(
        vec![p.gain, p.tau1_s, p.beta, p.tau_r_s],
        [f, z],
        p.delay_s,
        p,
        o,
    )
}

fn from_phys(v: &[f64], o: &GreyBoxOptions) -> Params {
    unpack(v, o)
}

/// The four strip coordinates `v` followed by the fitted optional ones.
fn with_options(
    mut v: Vec<f64>,
    resonance: [f64; 2],
    delay: f64,
    p: &Params,
    o: &GreyBoxOptions,
) -> Vec<f64> {
    if o.resonance {
        v.extend(resonance);
    }
    if o.delay {
        v.push(delay);
    }
    if o.offset {
        v.push(p.offset);
    }
    if o.drift {
        v.push(p.drift);
    }
    v
}

/// The coordinates read back in [`with_options`]' order (not transformed: the strip's four
/// as they are, the resonance as its pair, the delay as its one coordinate).
fn unpack(v: &[f64], o: &GreyBoxOptions) -> Params {
    let mut rest = v[4..].iter().copied();
    let mut next = |on: bool| if on { rest.next() } else { None };
    let resonance = o
        .resonance
        .then(|| (next(true).unwrap_or(1.0), next(true).unwrap_or(0.5)));
    let delay_s = next(o.delay).unwrap_or(0.0);
    let offset = next(o.offset).unwrap_or(0.0);
    let drift = next(o.drift).unwrap_or(0.0);
    Params {
        gain: v[0],
        tau1_s: v[1],
        beta: v[2],
        tau_r_s: v[3],
        resonance,
        delay_s,
        offset,
        drift,
    }
}

/// Log-spaced points from `a` to `b`.
fn log_grid(a: f64, b: f64, n: usize) -> impl Iterator<Item = f64> {
    (0..n).map(move |i| (a.ln() + (b.ln() - a.ln()) * i as f64 / (n - 1) as f64).exp())
}

/// The shortest and the median sample interval.
fn intervals(t: &[f64]) -> (f64, f64) {
    let mut dt: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    dt.sort_by(f64::total_cmp);
    (dt[0], dt[dt.len() / 2])
}

/// Least squares of `y` on the given model responses plus the fitted offset and drift
/// columns: the coefficients and the squared error, or `None` for a singular or non-finite
/// problem. The normal equations are accumulated in one pass (no N-row matrix: the start
/// solves hundreds of these).
fn linear_fit(
    rec: &Recording,
    columns: &[&[f64]],
    o: &GreyBoxOptions,
) -> Option<(DVector<f64>, f64)> {
    const MAX: usize = 4;
    let t = rec.t_s();
    let m = columns.len();
    let cols = m + usize::from(o.offset) + usize::from(o.drift);
    debug_assert!(cols <= MAX);
    let mut ata = [[0.0; MAX]; MAX];
    let mut atb = [0.0; MAX];
    let mut btb = 0.0;
    let mut row = [0.0; MAX];
    for (k, &y) in rec.y().iter().enumerate() {
        for (c, col) in columns.iter().enumerate() {
            row[c] = col[k];
        }
        let mut c = m;
        if o.offset {
            row[c] = 1.0;
            c += 1;
        }
        if o.drift {
            row[c] = t[k] - t[0];
        }
        for a in 0..cols {
            atb[a] += row[a] * y;
            for b in a..cols {
                ata[a][b] += row[a] * row[b];
            }
        }
        btb += y * y;
    }
    let normal = DMatrix::from_fn(cols, cols, |a, b| ata[a.min(b)][a.max(b)]);
    let rhs = DVector::from_column_slice(&atb[..cols]);
    // A point where the columns are nearly collinear is simply skipped.
    let x = normal.clone().cholesky().map(|c| c.solve(&rhs))?;
    // ‖Ax − b‖² = bᵀb − 2 xᵀAᵀb + xᵀAᵀAx, enough to rank grid points.
    let r = (btb - 2.0 * x.dot(&rhs) + x.dot(&(&normal * &x))).max(0.0);
    r.is_finite().then_some((x, r))
}

/// The offset and drift from a [`linear_fit`]'s coefficients after its `k` model columns.
fn linear_nuisance(x: &DVector<f64>, k: usize, o: &GreyBoxOptions) -> (f64, f64) {
    let offset = if o.offset { x[k] } else { 0.0 };
    let drift = if o.drift {
        x[k + usize::from(o.offset)]
    } else {
        0.0
    };
    (offset, drift)
}

/// Refits (K, β, offset, drift) linearly for `p`'s poles and delay: the response is
/// `K (1 − β) m_a + K β m_b` with `m_a` the response of `R/(τ1 s + 1)` and `m_b` that of
/// `τr s R/((τ1 s + 1)(τr s + 1))` (R the resonance or 1). The squared error and the model.
fn refit_linear(
    rec: &Recording,
    p: &Params,
    o: &GreyBoxOptions,
    ma: &mut [f64],
    mb: &mut [f64],
) -> Option<(f64, Params)> {
    let unit = |beta: f64| Params {
        gain: 1.0,
        beta,
        offset: 0.0,
        drift: 0.0,
        ..*p
    };
    if !(unit(0.0).simulate(rec.t_s(), rec.u(), ma) && unit(1.0).simulate(rec.t_s(), rec.u(), mb)) {
        return None;
    }
    let (x, r) = linear_fit(rec, &[ma, mb], o)?;
    let gain = x[0] + x[1];
    if gain.abs() < f64::MIN_POSITIVE {
        return None;
    }
    let (offset, drift) = linear_nuisance(&x, 2, o);
    Some((
        r,
        Params {
            gain,
            beta: x[1] / gain,
            offset,
            drift,
            ..*p
        },
    ))
}

/// The strip's start: over a log grid of (τ1, τr) the model is linear in (A, B, offset,
/// drift).
fn start(rec: &Recording, o: &GreyBoxOptions) -> Result<Params> {
    let t = rec.t_s();
    let span = t[t.len() - 1] - t[0];
    let dt_min = intervals(t).0;
    let lo = (2.0 * dt_min).max(1e-6);
    let n = rec.len();
    let mut best: Option<(f64, Params)> = None;
    let mut m1 = vec![0.0; n];
    let mut m2 = vec![0.0; n];
    for tau1 in log_grid(lo, (span / 3.0).max(2.0 * lo), 16) {
        for tau_r in log_grid(2.0 * tau1, 20.0 * span.max(tau1), 16) {
            // The unit-gain modes.
            let unit = |tau: f64, out: &mut [f64]| {
                let mut x = 0.0;
                out[0] = 0.0;
                for k in 1..n {
                    let e = (-(t[k] - t[k - 1]) / tau).exp();
                    x = e * x + (1.0 - e) * rec.u()[k - 1];
                    out[k] = x;
                }
            };
            unit(tau1, &mut m1);
            unit(tau_r, &mut m2);
            let Some((x, r)) = linear_fit(rec, &[&m1, &m2], o) else {
                continue;
            };
            // A and B back to K and β: A τr + B τ1 = K τr, A + B = K (1 − β).
            let gain = x[0] + x[1] * tau1 / tau_r;
            if gain.abs() < f64::MIN_POSITIVE {
                continue;
            }
            let (offset, drift) = linear_nuisance(&x, 2, o);
            let p = Params {
                gain,
                tau1_s: tau1,
                beta: 1.0 - (x[0] + x[1]) / gain,
                tau_r_s: tau_r,
                resonance: None,
                delay_s: 0.0,
                offset,
                drift,
            };
            if best.is_none_or(|(r0, _)| r < r0) {
                best = Some((r, p));
            }
        }
    }
    best.map(|(_, p)| p).ok_or(Error::Numerical {
        what: "the grey-box start (no grid point gave a finite least-squares fit)",
    })
}

/// The delay's start: a scan over `[0, max]` with τ1 regridded near `p`'s (a delay and the
/// fast lag trade against each other) and the linear parameters refitted.
fn scan_delay(rec: &Recording, p: &Params, o: &GreyBoxOptions, max_delay_s: f64) -> Params {
    let n = rec.len();
    let (mut m1, mut m2) = (vec![0.0; n], vec![0.0; n]);
    let mut best: Option<(f64, Params)> = None;
    for i in 0..=40 {
        for tau1 in log_grid(0.25 * p.tau1_s, 1.25 * p.tau1_s, 12) {
            let q = Params {
                delay_s: max_delay_s * f64::from(i) / 40.0,
                tau1_s: tau1.min(0.99 * p.tau_r_s),
                ..*p
            };
            if let Some((r, q)) = refit_linear(rec, &q, o, &mut m1, &mut m2)
                && best.is_none_or(|(r0, _)| r < r0)
            {
                best = Some((r, q));
            }
        }
    }
    best.map_or(*p, |(_, q)| q)
}

/// The resonance's start: a grid over (fn, ζ) with `p`'s other parameters and the linear
/// ones refitted; fn from 3 cycles per record to 0.45 / (median sample interval).
fn scan_resonance(rec: &Recording, p: &Params, o: &GreyBoxOptions) -> Result<Params> {
    let t = rec.t_s();
    let span = t[t.len() - 1] - t[0];
    let f_hi = 0.45 / intervals(t).1;
    let f_lo = (3.0 / span).min(0.5 * f_hi);
    let n = rec.len();
    let (mut m1, mut m2) = (vec![0.0; n], vec![0.0; n]);
    let mut best: Option<(f64, Params)> = None;
    for f in log_grid(f_lo, f_hi, 24) {
        for zeta in [0.02, 0.05, 0.1, 0.2, 0.35, 0.5, 0.7] {
            // Without its resonance the strip took the resonance's low-frequency lag 2ζ/ωn as
            // delay: hand it back.
            let lag_s = zeta / (std::f64::consts::PI * f);
            let q = Params {
                resonance: Some((f, zeta)),
                delay_s: if o.delay {
                    (p.delay_s - lag_s).max(0.0)
                } else {
                    0.0
                },
                ..*p
            };
            if let Some((r, q)) = refit_linear(rec, &q, o, &mut m1, &mut m2)
                && best.is_none_or(|(r0, _)| r < r0)
            {
                best = Some((r, q));
            }
        }
    }
    best.map(|(_, q)| q).ok_or(Error::Numerical {
        what: "the grey-box resonance start (no grid point gave a finite fit)",
    })
}

/// The fitted parameters' names, in [`to_phys`]' order.
fn parameter_names(o: &GreyBoxOptions) -> Vec<String> {
    let mut names = vec!["gain", "tau1_s", "beta", "tau_r_s"];
    if o.resonance {
        names.extend(["resonance_hz", "damping"]);
    }
    if o.delay {
        names.push("delay_s");
    }
    if o.offset {
        names.push("offset");
    }
    if o.drift {
        names.push("drift_per_s");
    }
    names.into_iter().map(String::from).collect()
}

/// The largest delay searched (s).
fn max_delay(o: &GreyBoxOptions, span_s: f64, dt_median_s: f64) -> f64 {
    o.max_delay_s
        .unwrap_or_else(|| (0.1 * span_s).min(50.0 * dt_median_s))
}

/// Levenberg–Marquardt on the simulated output's squared error over the coordinates `o`
/// fits, from `p`.
fn levenberg_marquardt(rec: &Recording, o: &GreyBoxOptions, p: Params) -> Result<Search<Params>> {
    search::levenberg_marquardt(
        rec,
        p,
        &|v: &[f64]| from_theta(v, o),
        &|q: &Params| to_theta(q, o),
        o.max_iterations,
        o.tolerance,
    )
    .ok_or(Error::Numerical {
        what: "the grey-box start's simulation",
    })
}

/// The most EM iterations of a fit to pixels.
const MAX_EM_ITERATIONS: usize = 200;

/// Levenberg–Marquardt iterations per EM iteration: a partial M-step (generalised EM) that
/// still increases the likelihood, at a fraction of a full search's cost.
const EM_INNER_ITERATIONS: usize = 3;

/// Maximum likelihood of readings rounded to `q` by EM: the unrounded values' conditional
/// means given the model and the noise σ (see [`crate::censored`]) are fitted by least squares
/// (warm-started), σ² is updated from their conditional second moments, until both settle.
/// The search at the end, the noise σ, and the Levenberg–Marquardt iterations it took.
fn dequantised(
    rec: &Recording,
    o: &GreyBoxOptions,
    q: f64,
    mut lm: Search<Params>,
) -> Result<(Search<Params>, f64, usize)> {
    let n = rec.len() as f64;
    // The readings' scatter less the rounding's own q²/12, at least a tenth of a pixel.
    let mut sigma2 = (lm.cost / n - q * q / 12.0).max(0.01 * q * q);
    let mut unrounded = vec![0.0; rec.len()];
    let mut variance = vec![0.0; rec.len()];
    let mut iterations = 0;
    let inner = GreyBoxOptions {
        max_iterations: EM_INNER_ITERATIONS,
        ..*o
    };
    for _ in 0..MAX_EM_ITERATIONS {
        let sigma = sigma2.sqrt();
        for (k, (&y, &m)) in rec.y().iter().zip(&lm.simulated).enumerate() {
            let (mean, var) = censored::moments(y, q, m, sigma);
            unrounded[k] = m + mean;
            variance[k] = var;
        }
        let star = Recording::new(rec.t_s().to_vec(), rec.u().to_vec(), unrounded.clone())?;
        let next = levenberg_marquardt(&star, &inner, lm.params)?;
        iterations += next.iterations;
        let next_sigma2 = unrounded
            .iter()
            .zip(&next.simulated)
            .zip(&variance)
            .map(|((z, m), v)| (z - m).powi(2) + v)
            .sum::<f64>()
            / n;
        // Settled: σ² and every search coordinate still within a part in 10⁸.
        let moved = to_theta(&lm.params, o)
            .iter()
            .zip(to_theta(&next.params, o))
            .map(|(a, b)| (a - b).abs() / a.abs().max(1e-3))
            .fold(0.0, f64::max);
        let settled = (next_sigma2 / sigma2 - 1.0).abs() < 1e-8 && moved < 1e-8;
        lm = next;
        sigma2 = next_sigma2.max(1e-6 * q * q);
        if settled {
            break;
        }
    }
    Ok((lm, sigma2.sqrt(), iterations))
}

/// Fits the grey-box strip to `rec` (see the module's docs).
///
/// # Errors
/// [`Error::InvalidParameter`] for a bad tolerance, maximum delay or no iterations;
/// [`Error::TooFewSamples`] when there are not more samples than parameters;
/// [`Error::NotPersistentlyExciting`] for a zero input; [`Error::NotIdentifiable`] when the
/// Jacobian at the optimum is conditioned beyond
/// [`CONDITION_BOUND`](crate::identifiability::CONDITION_BOUND) (it names the combination
/// the data leave free); [`Error::Unresolved`] for a resonance above the recording's Nyquist
/// frequency; [`Error::Numerical`] when no start can be found.
pub fn fit_greybox(rec: &Recording, o: &GreyBoxOptions) -> Result<GreyBoxFit> {
    InvalidParameter::check("tolerance", o.tolerance, "a finite value > 0", |v| v > 0.0)?;
    if o.max_iterations == 0 {
        return Err(InvalidParameter::new("max_iterations", 0.0, "at least 1").into());
    }
    if let Some(d) = o.max_delay_s {
        InvalidParameter::check("max_delay_s", d, "a finite delay > 0 s", |d| d > 0.0)?;
    }
    if let Some(q) = o.quantum {
        InvalidParameter::check("quantum", q, "a finite resolution > 0", |q| q > 0.0)?;
    }
    let n = rec.len();
    let np = o.parameter_count();
    if n <= np + 1 {
        return Err(Error::TooFewSamples {
            what: "a grey-box fit",
            needed: np + 2,
            got: n,
        });
    }
    if rec.u().iter().all(|&u| u.abs() < f64::MIN_POSITIVE) {
        return Err(Error::NotPersistentlyExciting {
            order: 2,
            rank: 0,
            columns: np,
        });
    }
    // Stages: the strip alone; then its delay; then its resonance. Each later parameter starts
    // from a scan around the earlier stage's optimum, which a joint grid could not afford.
    let strip_only = GreyBoxOptions {
        resonance: false,
        delay: false,
        ..*o
    };
    let mut lm = levenberg_marquardt(rec, &strip_only, start(rec, &strip_only)?)?;
    let mut iterations = lm.iterations;
    if o.delay {
        let t = rec.t_s();
        let max = max_delay(o, t[t.len() - 1] - t[0], intervals(t).1);
        let with_delay = GreyBoxOptions {
            resonance: false,
            ..*o
        };
        lm = levenberg_marquardt(rec, &with_delay, scan_delay(rec, &lm.params, o, max))?;
        iterations += lm.iterations;
    }
    if o.resonance {
        lm = levenberg_marquardt(rec, o, scan_resonance(rec, &lm.params, o)?)?;
        iterations += lm.iterations;
    }
    if let Some((f_hz, _)) = lm.params.resonance {
        let nyquist_hz = 0.5 / intervals(rec.t_s()).1;
        if f_hz > nyquist_hz {
            return Err(Error::Unresolved {
                parameter: "resonance_hz",
                value: f_hz,
                limit: nyquist_hz,
                reason: "above the recording's Nyquist frequency (half its median frame \
                         rate): fit without the resonance, or record faster",
            });
        }
    }
    // Pixels: the readings as intervals, by EM on the unrounded values.
    let noise_sigma = match o.quantum {
        None => None,
        Some(q) => {
            let (next, sigma, em) = dequantised(rec, o, q, lm)?;
            lm = next;
            iterations += em;
            Some(sigma)
        }
    };
    let Search {
        params: p,
        simulated: sim,
        termination,
        ..
    } = lm;
    let cost: f64 = rec.y().iter().zip(&sim).map(|(y, m)| (y - m).powi(2)).sum();
    let mut buf = vec![0.0; n];
    // The covariance in the physical parameters.
    let phys = to_phys(&p, o);
    let map_phys = |v: &[f64]| from_phys(v, o);
    let j = search::jacobian(rec, &phys, &sim, &map_phys, &mut buf).ok_or(Error::Numerical {
        what: "the grey-box Jacobian at the optimum",
    })?;
    let sigma2 = cost / (n - np) as f64;
    let (condition, weakest) = identifiability::scaled_condition(&j);
    if condition.is_nan() || condition > identifiability::CONDITION_BOUND {
        return Err(Error::NotIdentifiable {
            combination: identifiability::describe_combination(
                &weakest,
                &parameter_names(o),
                "unit-scaled parameters",
            ),
            condition,
            bound: identifiability::CONDITION_BOUND,
        });
    }
    let residuals: Vec<f64> = rec.y().iter().zip(&sim).map(|(y, m)| y - m).collect();
    let covariance = match (o.quantum, noise_sigma) {
        (Some(q), Some(sigma)) => {
            // The parameters' and the noise σ's gradients: σ is estimated with them, and
            // leaving it out would narrow the intervals.
            let both: Vec<(f64, f64)> = rec
                .y()
                .iter()
                .zip(&sim)
                .map(|(&y, &m)| censored::scores(y, q, m, sigma))
                .collect();
            let gradients = DMatrix::from_fn(n, np + 1, |k, i| {
                if i < np {
                    both[k].0 * j[(k, i)]
                } else {
                    both[k].1
                }
            });
            let scores: Vec<f64> = both.iter().map(|s| s.0).collect();
            uncertainty::score_covariance(&gradients, &scores, o.covariance)
                .map(|(c, used)| (c.view((0, 0), (np, np)).into_owned(), used))
        }
        _ => uncertainty::covariance(&j, &residuals, o.covariance),
    };
    let (cov, covariance) = covariance.ok_or(Error::Numerical {
        what: "the grey-box covariance (JᵀJ is singular)",
    })?;
    let est = |i: usize| Estimate::new(phys[i], cov[(i, i)]);
    // K (1 − β) by the delta method: gradient (1 − β, −K) in (K, β).
    let (kk, bb) = (p.gain, p.beta);
    let dc_var = (1.0 - bb).powi(2) * cov[(0, 0)] + kk * kk * cov[(2, 2)]
        - 2.0 * (1.0 - bb) * kk * cov[(0, 2)];
    let mut idx = 4;
    let mut optional = |on: bool| {
        on.then(|| {
            idx += 1;
            est(idx - 1)
        })
    };
    let resonance_hz = optional(o.resonance);
    let damping = optional(o.resonance);
    let delay_s = optional(o.delay);
    let offset = optional(o.offset);
    let drift_per_s = optional(o.drift);
    let fit_percent = metrics::fit_percent(rec.y(), &sim)?;
    let mut model = IpmcModel::builder()
        .gain(p.gain)
        .tau1_s(p.tau1_s)
        .beta(p.beta.clamp(0.0, 1.0))
        .tau_r_s(p.tau_r_s);
    if let Some((f_hz, zeta)) = p.resonance {
        model = model.resonance(f_hz, zeta);
    }
    Ok(GreyBoxFit {
        model: model.build()?,
        gain: est(0),
        tau1_s: est(1),
        beta: est(2),
        tau_r_s: est(3),
        static_gain: Estimate::new(kk * (1.0 - bb), dc_var),
        resonance_hz,
        damping,
        delay_s,
        offset,
        drift_per_s,
        fit_percent,
        residual_std: sigma2.sqrt(),
        reading_noise_std: noise_sigma,
        residual_lag1: uncertainty::lag1_autocorrelation(&residuals),
        covariance,
        iterations,
        termination,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipmc_plant::sensors::GaussianNoise;

    /// Each parameter's interval covered the truth in 93–97 % of the replicas.
    fn assert_coverage(names: &[&str], covered: &[usize], replicas: usize) {
        for (name, &c) in names.iter().zip(covered) {
            let rate = c as f64 / replicas as f64;
            eprintln!(
                "{name}: 95 % interval covered the truth in {:.1} % of {replicas}",
                100.0 * rate
            );
            assert!((0.93..=0.97).contains(&rate), "{name}: coverage {rate}");
        }
    }

    fn strip() -> IpmcModel {
        IpmcModel::builder()
            .gain(0.006)
            .tau1_s(0.114)
            .beta(1.0)
            .tau_r_s(4.8)
            .build()
            .unwrap()
    }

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

    #[test]
    fn uneven_mode_simulation_matches_the_discretised_model() {
        // On a uniform grid the two-mode ZOH simulation equals ipmc-plant's ZOH transfer
        // function, an independent discretisation (matrix exponential).
        let m = strip();
        let t: Vec<f64> = (0..2000).map(|k| k as f64 * 1e-3).collect();
        let u: Vec<f64> = (0..2000).map(|k| ((k / 300) % 2) as f64).collect();
        let ours = simulate(&m, &t, &u).unwrap();
        let tf = m.discretize(1e-3).unwrap();
        let theirs = tf.forced_response(&u).unwrap();
        let scale = theirs.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for (a, b) in ours.iter().zip(&theirs) {
            assert!((a - b).abs() < 1e-9 * scale, "{a} vs {b}");
        }
    }

    #[test]
    fn a_camera_step_with_dropped_frames_identifies_the_strip() {
        let (t, u) = camera_step();
        let truth = strip();
        let y = simulate(&truth, &t, &u).unwrap();
        let fit = fit_greybox(
            &Recording::new(t, u, y).unwrap(),
            &GreyBoxOptions::default(),
        )
        .unwrap();
        assert!((fit.gain.value - 0.006).abs() < 1e-9, "{fit:?}");
        assert!((fit.tau1_s.value - 0.114).abs() < 1e-6, "{fit:?}");
        assert!((fit.beta.value - 1.0).abs() < 1e-6, "{fit:?}");
        assert!((fit.tau_r_s.value - 4.8).abs() < 1e-4, "{fit:?}");
        assert!(fit.fit_percent > 99.99);
    }

    #[test]
    fn drift_and_offset_are_separated_from_the_strip() {
        let (t, u) = camera_step();
        let truth = IpmcModel::builder()
            .gain(0.006)
            .tau1_s(0.114)
            .beta(0.5)
            .tau_r_s(4.0)
            .build()
            .unwrap();
        let mut y = simulate(&truth, &t, &u).unwrap();
        for (y, t) in y.iter_mut().zip(&t) {
            *y += 2e-4 + 1e-5 * t;
        }
        let o = GreyBoxOptions {
            drift: true,
            ..GreyBoxOptions::default()
        };
        let fit = fit_greybox(&Recording::new(t, u, y).unwrap(), &o).unwrap();
        assert!((fit.beta.value - 0.5).abs() < 1e-5, "{fit:?}");
        assert!((fit.offset.unwrap().value - 2e-4).abs() < 1e-8, "{fit:?}");
        assert!(
            (fit.drift_per_s.unwrap().value - 1e-5).abs() < 1e-9,
            "{fit:?}"
        );
    }

    /// The intervals cover the truth 95 % of the time: 400 noisy replicas of the camera step
    /// (σ = 0.03 mm of a 6 mm swing), each parameter's coverage within 93–97 %.
    #[test]
    fn intervals_cover_the_truth() {
        let (t, u) = camera_step();
        let truth = IpmcModel::builder()
            .gain(0.006)
            .tau1_s(0.114)
            .beta(0.5)
            .tau_r_s(4.0)
            .build()
            .unwrap();
        let clean = simulate(&truth, &t, &u).unwrap();
        let mut noise = GaussianNoise::new(3e-5, 2026).unwrap();
        let replicas = 400;
        let mut covered = [0usize; 5];
        for _ in 0..replicas {
            let y: Vec<f64> = clean.iter().map(|c| c + noise.sample()).collect();
            let fit = fit_greybox(
                &Recording::new(t.clone(), u.clone(), y).unwrap(),
                &GreyBoxOptions::default(),
            )
            .unwrap();
            let checks = [
                fit.gain.covers(0.006),
                fit.tau1_s.covers(0.114),
                fit.beta.covers(0.5),
                fit.tau_r_s.covers(4.0),
                fit.static_gain.covers(0.003),
            ];
            for (c, ok) in covered.iter_mut().zip(checks) {
                *c += usize::from(ok);
            }
        }
        assert_coverage(
            &["K", "tau1", "beta", "tau_r", "K(1-beta)"],
            &covered,
            replicas,
        );
    }

    fn resonant() -> IpmcModel {
        IpmcModel::builder()
            .gain(0.006)
            .tau1_s(0.114)
            .beta(0.5)
            .tau_r_s(4.0)
            .resonance(8.0, 0.15)
            .build()
            .unwrap()
    }

    #[test]
    fn resonant_simulation_matches_the_discretised_model() {
        // The four-mode ZOH simulation (one complex pair) against ipmc-plant's matrix
        // exponential discretisation of the same continuous model.
        let m = resonant();
        let t: Vec<f64> = (0..3000).map(|k| k as f64 * 5e-3).collect();
        let u: Vec<f64> = (0..3000).map(|k| ((k / 270) % 2) as f64 - 0.3).collect();
        let ours = simulate(&m, &t, &u).unwrap();
        let theirs = m.discretize(5e-3).unwrap().forced_response(&u).unwrap();
        let scale = theirs.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for (a, b) in ours.iter().zip(&theirs) {
            assert!((a - b).abs() < 1e-9 * scale, "{a} vs {b}");
        }
    }

    #[test]
    fn a_whole_frame_delay_is_the_shifted_input() {
        // Two frames of delay at a uniform 60 fps: ipmc-plant's discretised model driven by
        // the input two samples late.
        let m = resonant();
        let t: Vec<f64> = (0..1200).map(|k| k as f64 / 60.0).collect();
        let u: Vec<f64> = (0..1200).map(|k| ((k / 170) % 2) as f64 - 0.4).collect();
        let ours = simulate_delayed(&m, 2.0 / 60.0, &t, &u).unwrap();
        let late: Vec<f64> = (0..1200)
            .map(|k| if k < 2 { 0.0 } else { u[k - 2] })
            .collect();
        let theirs = m
            .discretize(1.0 / 60.0)
            .unwrap()
            .forced_response(&late)
            .unwrap();
        let scale = theirs.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for (a, b) in ours.iter().zip(&theirs) {
            assert!((a - b).abs() < 1e-9 * scale, "{a} vs {b}");
        }
    }

    #[test]
    fn a_fractional_delay_matches_a_fine_grid() {
        // A delay of 1.42 frames at 60 fps with dropped frames, against the discretised strip
        // on a 1/6000 s grid (which holds the sample times and the delayed breakpoints) whose
        // input is the held, delayed input.
        let m = IpmcModel::builder()
            .gain(0.006)
            .tau1_s(0.114)
            .beta(0.5)
            .tau_r_s(4.0)
            .build()
            .unwrap();
        let delay = 142.0 / 6000.0;
        let (t, u) = camera_step();
        let ours = simulate_delayed(&m, delay, &t, &u).unwrap();
        let fine_ts = 1.0 / 6000.0;
        let steps = (t[t.len() - 1] / fine_ts).round() as usize + 1;
        let held = |time: f64| {
            // The input of the last sample at or before `time − delay` (0 before the first).
            let s = time - delay;
            match t.iter().rposition(|&tk| tk <= s + 1e-9) {
                Some(j) => u[j],
                None => 0.0,
            }
        };
        let fine_u: Vec<f64> = (0..steps).map(|k| held(k as f64 * fine_ts)).collect();
        let fine = m
            .discretize(fine_ts)
            .unwrap()
            .forced_response(&fine_u)
            .unwrap();
        let scale = fine.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for (k, &tk) in t.iter().enumerate() {
            let i = (tk / fine_ts).round() as usize;
            assert!(
                (ours[k] - fine[i]).abs() < 1e-9 * scale,
                "t {tk}: {} vs {}",
                ours[k],
                fine[i]
            );
        }
        assert!(simulate_delayed(&m, -1e-3, &t, &u).is_err());
    }

    #[test]
    fn a_camera_step_identifies_the_resonance_and_the_delay() {
        let (t, u) = camera_step();
        let truth = resonant();
        let y = simulate_delayed(&truth, 0.03, &t, &u).unwrap();
        let o = GreyBoxOptions {
            resonance: true,
            delay: true,
            ..GreyBoxOptions::default()
        };
        let fit = fit_greybox(&Recording::new(t.clone(), u.clone(), y).unwrap(), &o).unwrap();
        let r = fit.resonance_hz.unwrap();
        let z = fit.damping.unwrap();
        let d = fit.delay_s.unwrap();
        assert!((fit.gain.value - 0.006).abs() < 1e-8, "{fit:?}");
        assert!((fit.tau1_s.value - 0.114).abs() < 1e-5, "{fit:?}");
        assert!((fit.beta.value - 0.5).abs() < 1e-5, "{fit:?}");
        assert!((fit.tau_r_s.value - 4.0).abs() < 1e-3, "{fit:?}");
        assert!((r.value - 8.0).abs() < 1e-4, "{fit:?}");
        assert!((z.value - 0.15).abs() < 1e-5, "{fit:?}");
        assert!((d.value - 0.03).abs() < 1e-6, "{fit:?}");
        // The response with the delay is the truth's.
        let again = fit.response(&t, &u).unwrap();
        let truth_y = simulate_delayed(&truth, 0.03, &t, &u).unwrap();
        for (a, b) in again.iter().zip(&truth_y) {
            assert!((a - b).abs() < 1e-7, "{a} vs {b}");
        }
    }

    /// Coverage with the resonance and the delay fitted too: 200 noisy replicas, each
    /// parameter's 95 % interval within 93–97 %.
    #[test]
    fn resonance_and_delay_intervals_cover_the_truth() {
        let (t, u) = camera_step();
        let truth = resonant();
        let clean = simulate_delayed(&truth, 0.03, &t, &u).unwrap();
        let mut noise = GaussianNoise::new(3e-5, 7).unwrap();
        let o = GreyBoxOptions {
            resonance: true,
            delay: true,
            ..GreyBoxOptions::default()
        };
        let replicas = 200;
        let mut covered = [0usize; 7];
        for _ in 0..replicas {
            let y: Vec<f64> = clean.iter().map(|c| c + noise.sample()).collect();
            let fit = fit_greybox(&Recording::new(t.clone(), u.clone(), y).unwrap(), &o).unwrap();
            let checks = [
                fit.gain.covers(0.006),
                fit.tau1_s.covers(0.114),
                fit.beta.covers(0.5),
                fit.tau_r_s.covers(4.0),
                fit.resonance_hz.unwrap().covers(8.0),
                fit.damping.unwrap().covers(0.15),
                fit.delay_s.unwrap().covers(0.03),
            ];
            for (c, ok) in covered.iter_mut().zip(checks) {
                *c += usize::from(ok);
            }
        }
        assert_coverage(
            &["K", "tau1", "beta", "tau_r", "f_n", "zeta", "delay"],
            &covered,
            replicas,
        );
    }

    #[test]
    fn a_resonance_the_recording_cannot_resolve_is_refused() {
        // No resonance in the strip, a 60 fps step: the resonance the fit would need lies
        // above 30 Hz, where the recording says nothing.
        let (t, u) = camera_step();
        let y = simulate(&strip(), &t, &u).unwrap();
        let mut noise = GaussianNoise::new(3e-5, 3).unwrap();
        let y: Vec<f64> = y.iter().map(|y| y + noise.sample()).collect();
        let o = GreyBoxOptions {
            resonance: true,
            ..GreyBoxOptions::default()
        };
        match fit_greybox(&Recording::new(t, u, y).unwrap(), &o) {
            Err(Error::Unresolved { parameter, .. }) => assert_eq!(parameter, "resonance_hz"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn fitting_a_delay_that_is_not_there_lands_on_the_same_strip() {
        // A scan whose every non-zero candidate lies beyond the record keeps 0, where √delay
        // has no slope (a zero Jacobian column): the search must still move the strip's
        // coordinates to the optimum the fit without a delay finds.
        let (t, u) = camera_step();
        let truth = IpmcModel::builder()
            .gain(0.006)
            .tau1_s(0.114)
            .beta(0.5)
            .tau_r_s(4.0)
            .build()
            .unwrap();
        let mut noise = GaussianNoise::new(3e-5, 11).unwrap();
        let y: Vec<f64> = simulate(&truth, &t, &u)
            .unwrap()
            .iter()
            .map(|y| y + noise.sample())
            .collect();
        let rec = Recording::new(t, u, y).unwrap();
        let plain = fit_greybox(&rec, &GreyBoxOptions::default()).unwrap();
        let delayed = fit_greybox(
            &rec,
            &GreyBoxOptions {
                delay: true,
                max_delay_s: Some(1e6),
                ..GreyBoxOptions::default()
            },
        )
        .unwrap();
        let d = delayed.delay_s.unwrap();
        assert!(d.covers(0.0), "{d:?}");
        for (a, b) in [
            (plain.gain, delayed.gain),
            (plain.tau1_s, delayed.tau1_s),
            (plain.beta, delayed.beta),
            (plain.tau_r_s, delayed.tau_r_s),
        ] {
            assert!(
                (a.value - b.value).abs() < 0.05 * a.std_err,
                "{a:?} vs {b:?}"
            );
        }
    }

    #[test]
    fn bad_recordings_are_refused() {
        let (t, _) = camera_step();
        let zeros = vec![0.0; t.len()];
        let r = Recording::new(t.clone(), zeros.clone(), zeros.clone()).unwrap();
        assert!(matches!(
            fit_greybox(&r, &GreyBoxOptions::default()),
            Err(Error::NotPersistentlyExciting { .. })
        ));
        // A simulation at times that go back is refused too, not silently skipped.
        assert!(matches!(
            simulate(&strip(), &[0.0, 0.1, 0.05], &[1.0; 3]),
            Err(Error::NonUniformSampling { index: 2, .. })
        ));
        let mut back = t.clone();
        back[5] = back[4];
        assert!(matches!(
            Recording::new(back, zeros.clone(), zeros),
            Err(Error::NonUniformSampling { index: 5, .. })
        ));
    }
}
