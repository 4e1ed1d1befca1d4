//! A discrete transfer function fitted to an empirical frequency response ([`crate::frf`]):
//! the frequency-domain counterpart of [`crate::oe::output_error`].
//!
//! The model is `H(z) = z^{−nk} B(z⁻¹)/F(z⁻¹)` of a [`ModelOrders`] (`nb` numerator
//! coefficients, `nf` denominator ones, delay `nk`), fitted to `H1` at the frequencies in the
//! band with coherence at least [`FrfFitOptions::min_coherence`], each weighted by the inverse
//! of its variance, `w = n_avg γ² / ((1 − γ²) |H1|²)` (`E|H1 − H|² ≈ (1 − γ²)|H|²/(n_avg γ²)`,
//! twice Bendat & Piersol's variance of the magnitude: the phase scatters as much) (so the fit is one of relative error,
//! trusting the frequencies the coherence trusts):
//!
//! 1. **Levy**'s linearisation: minimise `Σ w |B − H1 F|²`, linear in the coefficients;
//! 2. **Sanathanan–Koerner** iterations: the same, with `w / |F_prev|²`, which converges to
//!    (near) the minimiser of the true error `Σ w |H1 − B/F|²`;
//! 3. optionally a few **Gauss–Newton** steps (Levenberg-damped) on that weighted complex
//!    error itself.
//!
//! [`FrfFit::chi2_per_frequency`] is the weighted error per frequency: near 1 when the model
//! explains the estimate to within its own scatter.
//!
//! ```
//! use ipmc_ident::{ModelOrders, dataset::Dataset};
//! use ipmc_ident::frf::{WelchOptions, welch_frf};
//! use ipmc_ident::frf_fit::{FrfFitOptions, fit_frf};
//! use ipmc_plant::{TransferFunction, signals::Signal};
//!
//! let plant = TransferFunction::new(vec![0.02, 0.01], vec![1.0, -1.6, 0.7], 0.01)?;
//! let u = Signal::prbs(11, 1.0, 0.01, 1)?.sample(0.01, 120.0)?;
//! let y = plant.forced_response(&u)?;
//! let frf = welch_frf(&Dataset::new(u, y, 0.01)?, &WelchOptions::default())?;
//! let fit = fit_frf(&frf, &ModelOrders::new(2)?, &FrfFitOptions::default())?;
//! assert!((fit.tf.den()[1] + 1.6).abs() < 1e-3 && (fit.tf.den()[2] - 0.7).abs() < 1e-3);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use ipmc_plant::{Complex64, TransferFunction};
use nalgebra::{DMatrix, DVector};

use crate::frf::Frf;
use crate::model::{ModelOrders, PolyModel};
use crate::{Error, Result};

/// Settings of [`fit_frf`], made by [`FrfFitOptions::builder`] and checked once by
/// [`FrfFitOptionsBuilder::build`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrfFitOptions {
    band_hz: Option<(f64, f64)>,
    min_coherence: f64,
    sk_iterations: usize,
    gauss_newton_steps: usize,
}

/// Builder of [`FrfFitOptions`]: infallible setters, one [`build`](Self::build).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrfFitOptionsBuilder(FrfFitOptions);

impl Default for FrfFitOptions {
    fn default() -> Self {
        Self {
            band_hz: None,
            min_coherence: 0.5,
            sk_iterations: 30,
            gauss_newton_steps: 20,
        }
    }
}

impl FrfFitOptions {
    /// The builder, from the defaults.
    pub fn builder() -> FrfFitOptionsBuilder {
        FrfFitOptionsBuilder::default()
    }
    /// The band fitted (Hz); `None`: all frequencies.
    pub fn band_hz(&self) -> Option<(f64, f64)> {
        self.band_hz
    }
    /// The coherence below which a frequency is left out.
    pub fn min_coherence(&self) -> f64 {
        self.min_coherence
    }
    /// Sanathanan–Koerner iterations at most.
    pub fn sk_iterations(&self) -> usize {
        self.sk_iterations
    }
    /// Gauss–Newton steps at most.
    pub fn gauss_newton_steps(&self) -> usize {
        self.gauss_newton_steps
    }
}

impl FrfFitOptionsBuilder {
    /// Fit only frequencies in `[lo, hi]` Hz, `0 ≤ lo < hi` (default `None`: all).
    pub fn band_hz(mut self, band_hz: Option<(f64, f64)>) -> Self {
        self.0.band_hz = band_hz;
        self
    }
    /// Leave out frequencies with a coherence below this, in `[0, 1)` (default 0.5).
    pub fn min_coherence(mut self, min_coherence: f64) -> Self {
        self.0.min_coherence = min_coherence;
        self
    }
    /// Sanathanan–Koerner iterations at most (default 30; 0: Levy alone).
    pub fn sk_iterations(mut self, n: usize) -> Self {
        self.0.sk_iterations = n;
        self
    }
    /// Gauss–Newton steps on the weighted complex error after SK at most (default 20; 0:
    /// none); they stop when the error decreases by less than 1e-12 of itself.
    pub fn gauss_newton_steps(mut self, n: usize) -> Self {
        self.0.gauss_newton_steps = n;
        self
    }

    /// The options, every setting checked.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a coherence threshold outside `[0, 1)`;
    /// [`Error::InvalidBand`] for a band that is inverted or not finite.
    pub fn build(self) -> Result<FrfFitOptions> {
        let o = self.0;
        ipmc_plant::InvalidParameter::check(
            "min_coherence",
            o.min_coherence,
            "a coherence in [0, 1)",
            |c| (0.0..1.0).contains(&c),
        )?;
        if let Some((lo, hi)) = o.band_hz
            && !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo < hi)
        {
            return Err(Error::InvalidBand {
                f_lo_hz: lo,
                f_hi_hz: hi,
                reason: "expected 0 <= lo < hi, finite".into(),
            });
        }
        Ok(o)
    }
}

/// The fit.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct FrfFit {
    /// The coefficients (`b`, `f` in `q⁻¹`).
    pub model: PolyModel,
    /// The same as a transfer function at the recording's sample period.
    #[cfg_attr(feature = "serde", serde(skip))]
    pub tf: TransferFunction,
    /// The frequencies fitted (Hz).
    pub frequency_hz: Vec<f64>,
    /// `Σ w |H1 − Ĥ|²` over them.
    pub weighted_error: f64,
    /// The weighted error per frequency fitted (≈ 1 for a model within the estimate's
    /// scatter).
    pub chi2_per_frequency: f64,
    /// `100 (1 − √(Σ w |H1 − Ĥ|² / Σ w |H1|²))`: the weighted fit % in frequency.
    pub fit_percent: f64,
    /// Sanathanan–Koerner iterations run.
    pub sk_iterations: usize,
    /// Gauss–Newton steps accepted.
    pub gauss_newton_steps: usize,
    /// Whether every pole is inside the unit circle (the fit does not enforce it).
    pub stable: bool,
}

/// Fits `spec` to `frf` (see the module docs).
///
/// # Errors
/// [`Error::TooFewSamples`] when fewer frequencies than half the parameters pass the band and
/// the coherence threshold; [`Error::NotPersistentlyExciting`] when the linear problem is rank
/// deficient; [`Error::Numerical`] when an iteration produces non-finite coefficients.
pub fn fit_frf(frf: &Frf, spec: &ModelOrders, o: &FrfFitOptions) -> Result<FrfFit> {
    let n_avg = frf.n_averages as f64;
    let mut pts: Vec<Point> = Vec::new();
    for k in 0..frf.len() {
        let f = frf.frequency_hz[k];
        let in_band = o.band_hz.is_none_or(|(lo, hi)| lo <= f && f <= hi);
        let g2 = frf.coherence[k];
        let h = frf.response[k];
        if !in_band || g2 < o.min_coherence || g2 <= 0.0 || h.norm_sqr() == 0.0 {
            continue;
        }
        let g2 = g2.min(1.0 - 1e-9);
        let w = n_avg * g2 / ((1.0 - g2) * h.norm_sqr());
        let q = Complex64::from_polar(1.0, -2.0 * std::f64::consts::PI * f * frf.ts_s);
        pts.push(Point { h, w, q, f });
    }
    let p = spec.parameters();
    if 2 * pts.len() < p + 1 {
        return Err(Error::TooFewSamples {
            what: "a frequency-domain fit (frequencies in band with enough coherence)",
            needed: p.div_ceil(2) + 1,
            got: pts.len(),
        });
    }
    let cols = Columns::new(spec);
    // Levy, then SK: weights w / |F_prev|².
    let mut theta = linear_step(&pts, &cols, None)?;
    let mut sk = 0;
    for _ in 0..o.sk_iterations {
        let next = linear_step(&pts, &cols, Some(&theta))?;
        let change = next
            .iter()
            .zip(&theta)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        let size = next.iter().map(|v| v.abs()).fold(1.0, f64::max);
        theta = next;
        sk += 1;
        if change <= 1e-12 * size {
            break;
        }
    }
    let mut cost = weighted_error(&pts, &cols, &theta);
    let mut gn = 0;
    let mut lambda = 1e-6;
    for _ in 0..o.gauss_newton_steps {
        let (jac, res) = jacobian(&pts, &cols, &theta);
        let jt = jac.transpose();
        let jtj = &jt * &jac;
        let g = &jt * &res;
        let mut accepted = false;
        for _ in 0..12 {
            let mut a = jtj.clone();
            for i in 0..p {
                a[(i, i)] += lambda * jtj[(i, i)].max(1e-300);
            }
            let Some(step) = a.lu().solve(&g) else {
                lambda *= 10.0;
                continue;
            };
            let trial: Vec<f64> = theta.iter().zip(step.iter()).map(|(t, s)| t - s).collect();
            let c = weighted_error(&pts, &cols, &trial);
            if c.is_finite() && c < cost {
                let converged = cost - c <= 1e-12 * cost;
                theta = trial;
                cost = c;
                if converged {
                    lambda = f64::NAN; // stop after this step
                }
                lambda = (lambda / 10.0).max(1e-12);
                accepted = true;
                break;
            }
            lambda *= 10.0;
        }
        if !accepted {
            break;
        }
        gn += 1;
        if lambda.is_nan() {
            break;
        }
    }
    if !(cost.is_finite() && theta.iter().all(|v| v.is_finite())) {
        return Err(Error::Numerical {
            what: "the frequency-domain fit",
        });
    }
    let model = PolyModel {
        spec: *spec,
        b: theta[..spec.nb()].to_vec(),
        f: theta[spec.nb()..].to_vec(),
    };
    let tf = model.to_tf(frf.ts_s)?;
    let stable = tf.is_stable().unwrap_or(false);
    let total: f64 = pts.iter().map(|p| p.w * p.h.norm_sqr()).sum();
    Ok(FrfFit {
        model,
        tf,
        frequency_hz: pts.iter().map(|p| p.f).collect(),
        weighted_error: cost,
        chi2_per_frequency: cost / pts.len() as f64,
        fit_percent: 100.0 * (1.0 - (cost / total).sqrt()),
        sk_iterations: sk,
        gauss_newton_steps: gn,
        stable,
    })
}

/// One frequency: the estimate, its weight, `q = e^{−iωTs}`.
struct Point {
    h: Complex64,
    w: f64,
    q: Complex64,
    f: f64,
}

/// The powers of `q` of each coefficient: `nk + i` for `b_i`, `i + 1` for `f_i`.
struct Columns {
    nb: usize,
    nf: usize,
    nk: usize,
}

impl Columns {
    fn new(spec: &ModelOrders) -> Self {
        Self {
            nb: spec.nb(),
            nf: spec.nf(),
            nk: spec.nk(),
        }
    }

    /// `(B(q), F(q))` of the coefficients `theta` at one frequency.
    fn eval(&self, theta: &[f64], q: Complex64) -> (Complex64, Complex64) {
        let mut b = Complex64::new(0.0, 0.0);
        let mut qk = q.powi(self.nk as i32);
        for &c in &theta[..self.nb] {
            b += qk * c;
            qk *= q;
        }
        let mut f = Complex64::new(1.0, 0.0);
        let mut qk = q;
        for &c in &theta[self.nb..self.nb + self.nf] {
            f += qk * c;
            qk *= q;
        }
        (b, f)
    }
}

/// Levy's (`prev` = None) or an SK step: minimise `Σ w/|F_prev|² |B − H F|²`.
fn linear_step(pts: &[Point], c: &Columns, prev: Option<&[f64]>) -> Result<Vec<f64>> {
    let p = c.nb + c.nf;
    let mut a = DMatrix::<f64>::zeros(2 * pts.len(), p);
    let mut rhs = DVector::<f64>::zeros(2 * pts.len());
    for (r, pt) in pts.iter().enumerate() {
        let mut w = pt.w;
        if let Some(theta) = prev {
            let (_, f) = c.eval(theta, pt.q);
            w /= f.norm_sqr().max(1e-300);
        }
        let s = w.sqrt();
        // B − H F = Σ b_i q^{nk+i} − H Σ f_i q^i − H.
        let mut qk = pt.q.powi(c.nk as i32);
        for i in 0..c.nb {
            a[(2 * r, i)] = s * qk.re;
            a[(2 * r + 1, i)] = s * qk.im;
            qk *= pt.q;
        }
        let mut qk = pt.q;
        for i in 0..c.nf {
            let v = -pt.h * qk;
            a[(2 * r, c.nb + i)] = s * v.re;
            a[(2 * r + 1, c.nb + i)] = s * v.im;
            qk *= pt.q;
        }
        rhs[2 * r] = s * pt.h.re;
        rhs[2 * r + 1] = s * pt.h.im;
    }
    // Columns scaled to unit norm: the weights span decades.
    let norms: Vec<f64> = (0..p).map(|j| a.column(j).norm()).collect();
    for (j, &n) in norms.iter().enumerate() {
        if n > 0.0 {
            a.column_mut(j).scale_mut(1.0 / n);
        }
    }
    let svd = a.svd(true, true);
    let smax = svd.singular_values.max();
    let rank = svd
        .singular_values
        .iter()
        .filter(|&&v| v > 1e-12 * smax)
        .count();
    if rank < p {
        return Err(Error::NotPersistentlyExciting {
            order: c.nf,
            rank,
            columns: p,
        });
    }
    let x = svd
        .solve(&rhs, 1e-12 * smax)
        .map_err(|_| Error::Numerical {
            what: "the Levy / Sanathanan-Koerner least squares",
        })?;
    let theta: Vec<f64> = (0..p)
        .map(|j| if norms[j] > 0.0 { x[j] / norms[j] } else { 0.0 })
        .collect();
    if theta.iter().all(|v| v.is_finite()) {
        Ok(theta)
    } else {
        Err(Error::Numerical {
            what: "the Levy / Sanathanan-Koerner least squares",
        })
    }
}

/// `Σ w |H − B/F|²`.
fn weighted_error(pts: &[Point], c: &Columns, theta: &[f64]) -> f64 {
    pts.iter()
        .map(|pt| {
            let (b, f) = c.eval(theta, pt.q);
            pt.w * (pt.h - b / f).norm_sqr()
        })
        .sum()
}

/// The stacked real residuals `√w (H − B/F)` and their Jacobian in the coefficients.
fn jacobian(pts: &[Point], c: &Columns, theta: &[f64]) -> (DMatrix<f64>, DVector<f64>) {
    let p = c.nb + c.nf;
    let mut j = DMatrix::<f64>::zeros(2 * pts.len(), p);
    let mut r = DVector::<f64>::zeros(2 * pts.len());
    for (row, pt) in pts.iter().enumerate() {
        let s = pt.w.sqrt();
        let (b, f) = c.eval(theta, pt.q);
        let e = (pt.h - b / f) * s;
        r[2 * row] = e.re;
        r[2 * row + 1] = e.im;
        // ∂e/∂b_i = −√w q^{nk+i}/F, ∂e/∂f_i = √w B q^i / F².
        let mut qk = pt.q.powi(c.nk as i32);
        for i in 0..c.nb {
            let d = -qk / f * s;
            j[(2 * row, i)] = d.re;
            j[(2 * row + 1, i)] = d.im;
            qk *= pt.q;
        }
        let mut qk = pt.q;
        for i in 0..c.nf {
            let d = b * qk / (f * f) * s;
            j[(2 * row, c.nb + i)] = d.re;
            j[(2 * row + 1, c.nb + i)] = d.im;
            qk *= pt.q;
        }
    }
    (j, r)
}
