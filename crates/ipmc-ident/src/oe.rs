//! Output-error identification: minimise the paper's eq. (1), the mean squared error of the
//! *simulated* output, over `B/F`.
//!
//! [`output_error`] runs three stages, each starting where the previous one stopped:
//! 1. ARX ([`crate::arx::arx`]) — unique, but biased by noise. When the data do not support
//!    it (a single step from rest: after the first `n` rows the input is constant, so the
//!    regressors are rank deficient) the start is instead the continuous-time fit of
//!    [`crate::ct::fit_ct`] (`nf` poles, up to `nb − 1` zeros, the delay `nk − 1` samples)
//!    discretised at the data's `ts` by ipmc-plant's zero-order hold, and the fit is then
//!    checked for local identifiability: the column-scaled output-error Jacobian at the optimum
//!    must have a condition number at most [`crate::identifiability::CONDITION_BOUND`], otherwise
//!    [`Error::NotIdentifiable`] names the coefficient combination the data leave free;
//! 2. Steiglitz–McBride iterations: filter `u` and `y` through the current `1/F` and solve the
//!    ARX problem again; for white output noise the fixed point is the output-error estimate.
//!    They usually land within rounding of the optimum; the iterate with the lowest simulated
//!    MSE is kept;
//! 3. Levenberg–Marquardt on eq. (1) with analytic gradients — the filtered regressors
//!    `∂ŷ/∂f_k = −q^{-k} ŷ/F`, `∂ŷ/∂b_k = q^{-(nk+k−1)} u/F` — in the difference basis of
//!    [`crate::arx`] (well conditioned for poles next to `z = 1`), with stability enforced: a
//!    step that puts a pole on or outside the unit circle is rejected like one that raises the
//!    cost. The [`TerminationReason`] says why it stopped.
//!
//! ```
//! use ipmc_ident::{ModelOrders, dataset::Dataset, oe::{OeOptions, output_error}};
//! use ipmc_plant::TransferFunction;
//! // A noiseless second-order system driven by a square wave.
//! let truth = TransferFunction::new(vec![0.5, 0.3], vec![1.0, -1.5, 0.7], 1.0)?;
//! let u: Vec<f64> = (0..300).map(|k| if (k / 9) % 2 == 0 { 1.0 } else { -1.0 }).collect();
//! let y = truth.forced_response(&u)?;
//! let fit = output_error(&Dataset::new(u, y, 1.0)?, &ModelOrders::new(2)?, &OeOptions::default())?;
//! assert!(fit.fit_percent > 99.999);
//! # Ok::<(), ipmc_ident::Error>(())
//! ```

use faer::Mat;
use ipmc_plant::{Complex64, DiscreteSystem, TransferFunction, poly};

use crate::arx::{Solver, fill_differences, from_difference_basis, regress};
use crate::dataset::Dataset;
use crate::metrics;
use crate::model::{ModelOrders, PolyModel};
use crate::{Error, Result};

/// The Steiglitz–McBride stage stops when an iteration lowers the best simulated MSE by less
/// than this fraction: from there Levenberg–Marquardt converges in a few steps.
const SM_GAIN: f64 = 1e-6;

/// Why the Levenberg–Marquardt stage stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum TerminationReason {
    /// The relative decrease of the cost in an accepted step fell below the tolerance.
    Converged,
    /// The accepted step changed no parameter by more than the tolerance (relative).
    StepTooSmall,
    /// No step within the damping range lowered the cost: a (local) minimum to rounding.
    NoFurtherDecrease,
    /// The iteration limit was reached first.
    MaxIterations,
}

impl TerminationReason {
    /// A short name: `converged`, `step_too_small`, `no_further_decrease`, `max_iterations`
    /// (as serialised too).
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Converged => "converged",
            Self::StepTooSmall => "step_too_small",
            Self::NoFurtherDecrease => "no_further_decrease",
            Self::MaxIterations => "max_iterations",
        }
    }
}

impl std::fmt::Display for TerminationReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Where the search started.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum OeStart {
    /// The ARX least squares ([`crate::arx::arx`]).
    Arx,
    /// The continuous-time fit ([`crate::ct::fit_ct`]) discretised at the data's `ts`: the
    /// ARX regressors were rank deficient (a step from rest).
    ContinuousTime,
}

impl OeStart {
    /// `arx` or `continuous_time` (as serialised too).
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Arx => "arx",
            Self::ContinuousTime => "continuous_time",
        }
    }
}

/// Settings of [`output_error`], made by [`OeOptions::builder`] and checked once by
/// [`OeOptionsBuilder::build`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OeOptions {
    sm_iterations: usize,
    lm_iterations: usize,
    tolerance: f64,
}

/// Builder of [`OeOptions`]: infallible setters, one [`build`](Self::build).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OeOptionsBuilder(OeOptions);

impl Default for OeOptions {
    /// 30 Steiglitz–McBride iterations at most, 100 Levenberg–Marquardt iterations at most,
    /// relative tolerance 1e-10 on the cost decrease and on the step.
    fn default() -> Self {
        Self {
            sm_iterations: 30,
            lm_iterations: 100,
            tolerance: 1e-10,
        }
    }
}

impl OeOptions {
    /// The builder, from the defaults.
    pub fn builder() -> OeOptionsBuilder {
        OeOptionsBuilder::default()
    }
    /// Steiglitz–McBride iterations at most.
    pub fn sm_iterations(&self) -> usize {
        self.sm_iterations
    }
    /// Levenberg–Marquardt iterations at most.
    pub fn lm_iterations(&self) -> usize {
        self.lm_iterations
    }
    /// The relative tolerance on the cost decrease and on the step.
    pub fn tolerance(&self) -> f64 {
        self.tolerance
    }
}

impl OeOptionsBuilder {
    /// The maximum number of Steiglitz–McBride iterations (0 skips the stage; default 30).
    pub fn sm_iterations(mut self, n: usize) -> Self {
        self.0.sm_iterations = n;
        self
    }
    /// The maximum number of Levenberg–Marquardt iterations (0 skips the stage; default 100).
    pub fn lm_iterations(mut self, n: usize) -> Self {
        self.0.lm_iterations = n;
        self
    }
    /// The relative tolerance on the cost decrease and on the step, in (0, 1) (default
    /// 1e-10).
    pub fn tolerance(mut self, tolerance: f64) -> Self {
        self.0.tolerance = tolerance;
        self
    }

    /// The options, every setting checked.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a tolerance outside (0, 1).
    pub fn build(self) -> Result<OeOptions> {
        let o = self.0;
        ipmc_plant::InvalidParameter::check(
            "tolerance",
            o.tolerance,
            "a relative tolerance in (0, 1)",
            |t| t > 0.0 && t < 1.0,
        )?;
        Ok(o)
    }
}

/// The result of [`output_error`].
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct OeFit {
    /// The identified polynomials.
    pub model: PolyModel,
    /// The same model as a transfer function at the data's sample period.
    #[cfg_attr(feature = "serde", serde(skip))]
    pub tf: TransferFunction,
    /// Eq. (1) on the estimation data: the MSE of the simulation from zero initial state.
    pub mse: f64,
    /// NRMSE fit in percent of that simulation ([`metrics::fit_percent`]).
    pub fit_percent: f64,
    /// Fit of the start, percent: the ARX one, or the continuous-time one (see [`OeFit::start`]).
    pub arx_fit_percent: f64,
    /// Where the search started.
    pub start: OeStart,
    /// Fit after the Steiglitz–McBride stage, percent.
    pub sm_fit_percent: f64,
    /// Steiglitz–McBride iterations run.
    pub sm_iterations: usize,
    /// Levenberg–Marquardt iterations run (accepted or rejected steps).
    pub lm_iterations: usize,
    /// Why the Levenberg–Marquardt stage stopped.
    pub termination: TerminationReason,
}

/// Identifies `B/F` of structure `spec` from `data` by minimising the simulated MSE.
///
/// The simulation starts from zero initial state at the first sample: record from rest (or
/// remove the initial offset with [`Dataset::remove_offset`]).
///
/// # Errors
/// As [`crate::arx::arx`] (too few samples); when the ARX start is rank deficient, those of
/// [`crate::ct::fit_ct`] ([`Error::NotPersistentlyExciting`] for an input that is zero
/// throughout) and [`Error::NotIdentifiable`] when the Jacobian at the optimum is conditioned
/// beyond [`crate::identifiability::CONDITION_BOUND`]; [`Error::Numerical`] if no stable model is found.
pub fn output_error(data: &Dataset, spec: &ModelOrders, options: &OeOptions) -> Result<OeFit> {
    let (u, y) = (data.u(), data.y());
    let mut sim = Simulation::new(u.len());
    let (start, start_kind) = match crate::arx::arx(data, spec) {
        Ok(m) => (m, OeStart::Arx),
        Err(e @ Error::NotPersistentlyExciting { .. }) => match continuous_start(data, spec) {
            Some(m) => (m?, OeStart::ContinuousTime),
            None => return Err(e),
        },
        Err(e) => return Err(e),
    };
    let arx_cost = sim.cost(&start, u, y);
    let arx_fit = fit_of(&mut sim, &start, u, y)?;

    // Stage 2: Steiglitz–McBride, keeping the best stable iterate.
    let mut best = (start.clone(), arx_cost);
    let mut current = start;
    let mut sm_iterations = 0;
    let (mut uf, mut yf) = (vec![0.0; u.len()], vec![0.0; u.len()]);
    for _ in 0..options.sm_iterations {
        sm_iterations += 1;
        let f = stabilised(&current.f)?;
        inverse_filter(&f, u, &mut uf)?;
        inverse_filter(&f, y, &mut yf)?;
        let next = match regress(&yf, &yf, &uf, spec, Solver::Normal) {
            Ok(m) => m,
            Err(_) => break,
        };
        let cost = sim.cost(&next, u, y);
        let previous_best = best.1;
        if cost < best.1 {
            best = (next.clone(), cost);
        }
        let change = relative_change(&current, &next);
        current = next;
        // Levenberg–Marquardt finishes the job: stop once an iteration gains little
        // (SM_GAIN relative) or the parameters settle.
        let gain = (previous_best - best.1) / previous_best;
        if change < options.tolerance.sqrt() || (sm_iterations > 1 && gain < SM_GAIN) {
            break;
        }
    }
    if !best.1.is_finite() {
        return Err(Error::Numerical {
            what: "output-error start (no stable model)",
        });
    }
    let sm_fit = fit_of(&mut sim, &best.0, u, y)?;

    // Stage 3: Levenberg–Marquardt on eq. (1).
    let (model, lm_iterations, termination) = levenberg_marquardt(best.0, best.1, u, y, options)?;
    if start_kind == OeStart::ContinuousTime {
        check_identifiable(&model, u)?;
    }
    let tf = model.to_tf(data.ts_s())?;
    sim.run(&model, u);
    let mse = metrics::mse(y, &sim.yhat)?;
    let fit_percent = metrics::fit_percent(y, &sim.yhat)?;
    Ok(OeFit {
        model,
        tf,
        mse,
        fit_percent,
        arx_fit_percent: arx_fit,
        start: start_kind,
        sm_fit_percent: sm_fit,
        sm_iterations,
        lm_iterations,
        termination,
    })
}

/// The step-capable start: the continuous-time fit with `nf` poles discretised at `ts`, the
/// most zeros the data determine (from `nb − 1` down to none). `None` when `nf` is beyond
/// [`crate::ct::MAX_POLES`].
fn continuous_start(data: &Dataset, spec: &ModelOrders) -> Option<Result<PolyModel>> {
    use crate::ct::{CtModel, CtOptions, Delay, MAX_POLES, fit_ct};
    use crate::fit::FitOptions;
    let (nf, nb, nk) = (spec.nf(), spec.nb(), spec.nk());
    if nf > MAX_POLES {
        return None;
    }
    let rec = crate::dataset::Recording::from_dataset(data);
    let ts = data.ts_s();
    let mut last = None;
    for n_zeros in (0..nb.min(nf)).rev() {
        let o = FitOptions::builder()
            .delay(Delay::Fixed {
                delay_s: (nk - 1) as f64 * ts,
            })
            .offset(false)
            .build()
            .and_then(|fit| CtOptions::builder(nf, n_zeros).fit(fit).build());
        let fit = match o.and_then(|o| fit_ct(&rec, &o)) {
            Ok(fit) => fit,
            Err(e @ Error::NotIdentifiable { .. }) => {
                last = Some(e);
                continue;
            }
            Err(e) => return Some(Err(e)),
        };
        // The delay-free part at ts; the whole-sample delay is the spec's nk.
        let m = &fit.model;
        let h = match CtModel::new(
            m.gain(),
            m.sections().to_vec(),
            m.zeros_tau_s().to_vec(),
            0.0,
        )
        .and_then(|m| m.to_discrete(ts))
        {
            Ok(h) => h,
            Err(e) => return Some(Err(e)),
        };
        let num = h.num_padded();
        let mut b: Vec<f64> = num[1..].to_vec();
        b.resize(nb, 0.0);
        return Some(Ok(PolyModel {
            spec: *spec,
            b,
            f: h.den()[1..].to_vec(),
        }));
    }
    last.map(Err)
}

/// Local identifiability of `model` from the input `u`: the output-error Jacobian (in the
/// difference basis, columns scaled to unit norm) at `model` has a condition number at most
/// [`crate::identifiability::CONDITION_BOUND`].
fn check_identifiable(model: &PolyModel, u: &[f64]) -> Result<()> {
    let spec = model.spec;
    let (nf, p, n) = (spec.nf(), spec.parameters(), u.len());
    let mut sim = Simulation::new(n);
    if !sim.run(model, u) {
        return Err(Error::Numerical {
            what: "the identifiability check's simulation",
        });
    }
    let (mut yf, mut uf) = (vec![0.0; n], vec![0.0; n]);
    inverse_filter(&model.f, &sim.yhat, &mut yf)?;
    inverse_filter(&model.f, u, &mut uf)?;
    let mut jac = Mat::<f64>::zeros(n, p);
    fill_differences(&yf, 1, nf, 0, -1.0, &mut jac, 0);
    fill_differences(&uf, spec.nk(), spec.nb(), 0, 1.0, &mut jac, nf);
    let j = nalgebra::DMatrix::from_fn(n, p, |r, c| jac[(r, c)]);
    let (condition, weakest) = crate::identifiability::scaled_condition(&j);
    if condition <= crate::identifiability::CONDITION_BOUND {
        return Ok(());
    }
    // The weakest direction back in the coefficients f₁…, b₁….
    let d: Vec<f64> = (0..p)
        .map(|c| {
            let norm = j.column(c).norm();
            if norm > 0.0 {
                weakest[c] / norm
            } else {
                weakest[c]
            }
        })
        .collect();
    let mut lag = from_difference_basis(&d[..nf]);
    lag.extend(from_difference_basis(&d[nf..]));
    let size = lag.iter().map(|v| v * v).sum::<f64>().sqrt();
    let lag: Vec<f64> = lag
        .iter()
        .map(|v| v / size.max(f64::MIN_POSITIVE))
        .collect();
    let names: Vec<String> = (1..=nf)
        .map(|k| format!("f{k}"))
        .chain((1..=spec.nb()).map(|k| format!("b{k}")))
        .collect();
    Err(Error::NotIdentifiable {
        combination: crate::identifiability::describe_combination(&lag, &names, "the coefficients"),
        condition,
        bound: crate::identifiability::CONDITION_BOUND,
    })
}

/// A reusable simulation buffer.
struct Simulation {
    yhat: Vec<f64>,
}

impl Simulation {
    fn new(n: usize) -> Self {
        Self { yhat: vec![0.0; n] }
    }

    /// Simulates `model` from rest into `self.yhat`; false if the model is unusable.
    fn run(&mut self, model: &PolyModel, u: &[f64]) -> bool {
        match model.to_tf(1.0) {
            Ok(h) => {
                h.simulator().simulate_into(u, &mut self.yhat);
                self.yhat.iter().all(|v| v.is_finite())
            }
            Err(_) => false,
        }
    }

    /// Eq. (1) for `model` (∞ for an unstable or unusable model).
    fn cost(&mut self, model: &PolyModel, u: &[f64], y: &[f64]) -> f64 {
        if !is_stable(&model.f) || !self.run(model, u) {
            return f64::INFINITY;
        }
        let sse: f64 = y
            .iter()
            .zip(&self.yhat)
            .map(|(a, b)| (a - b) * (a - b))
            .sum();
        sse / y.len() as f64
    }
}

/// Fit % of `model`'s simulation, reusing `sim`'s buffer (−∞ for an unusable model).
fn fit_of(sim: &mut Simulation, model: &PolyModel, u: &[f64], y: &[f64]) -> Result<f64> {
    if !is_stable(&model.f) || !sim.run(model, u) {
        return Ok(f64::NEG_INFINITY);
    }
    metrics::fit_percent(y, &sim.yhat)
}

fn denominator(f: &[f64]) -> Vec<f64> {
    let mut den = Vec::with_capacity(f.len() + 1);
    den.push(1.0);
    den.extend_from_slice(f);
    den
}

/// All roots of `1 + f₁ z⁻¹ + …` strictly inside the unit circle.
fn is_stable(f: &[f64]) -> bool {
    poly::roots(&denominator(f)).is_ok_and(|r| r.iter().all(|p| p.norm() < 1.0))
}

/// `F` with every root outside (or on) the unit circle reflected inside, so `1/F` can filter.
fn stabilised(f: &[f64]) -> Result<Vec<f64>> {
    let roots = poly::roots(&denominator(f))?;
    if roots.iter().all(|p| p.norm() < 1.0) {
        return Ok(f.to_vec());
    }
    let inside: Vec<Complex64> = roots
        .iter()
        .map(|&p| {
            let r = p.norm();
            if r < 1.0 {
                p
            } else {
                // 1/p̄ mirrors across the circle; a root on it is pulled just inside.
                let q = (1.0 / p).conj();
                if q.norm() >= 1.0 { q * (1.0 - 1e-6) } else { q }
            }
        })
        .collect();
    Ok(poly::from_roots(&inside)[1..].to_vec())
}

/// `out = x / F(q⁻¹)`.
fn inverse_filter(f: &[f64], x: &[f64], out: &mut [f64]) -> Result<()> {
    let mut num = vec![0.0; f.len() + 1];
    num[0] = 1.0;
    let h = TransferFunction::new(num, denominator(f), 1.0)?;
    h.simulator().simulate_into(x, out);
    Ok(())
}

fn relative_change(a: &PolyModel, b: &PolyModel) -> f64 {
    let pa = a.f.iter().chain(&a.b);
    let pb = b.f.iter().chain(&b.b);
    pa.zip(pb)
        .map(|(x, y)| (x - y).abs() / x.abs().max(y.abs()).max(f64::MIN_POSITIVE))
        .fold(0.0, f64::max)
}

/// Levenberg–Marquardt on eq. (1) from `start` (whose cost is `cost`).
fn levenberg_marquardt(
    start: PolyModel,
    mut cost: f64,
    u: &[f64],
    y: &[f64],
    options: &OeOptions,
) -> Result<(PolyModel, usize, TerminationReason)> {
    let spec = start.spec;
    let (nf, p, n) = (spec.nf(), spec.parameters(), u.len());
    let mut model = start;
    let mut sim = Simulation::new(n);
    let mut trial_sim = Simulation::new(n);
    let (mut yf, mut uf) = (vec![0.0; n], vec![0.0; n]);
    let mut jac = Mat::<f64>::zeros(n, p);
    let mut residual = Mat::<f64>::zeros(n, 1);
    // The normal equations of the scaled difference-basis Jacobian: its columns are far from
    // collinear (see `crate::arx`), so forming JᵀJ (p × p) loses little, and each damping
    // trial is then a p × p Cholesky solve instead of an n × p QR.
    let mut gram = nalgebra::DMatrix::<f64>::zeros(p, p);
    let mut gradient = nalgebra::DVector::<f64>::zeros(p);
    // Damping relative to the unit-norm scaled problem: 1e-3 is a mild start.
    let mut lambda: f64 = 1e-3;
    let mut iterations = 0;
    let mut termination = TerminationReason::MaxIterations;
    let mut need_jacobian = true;
    let mut scale = vec![0.0; p];
    while iterations < options.lm_iterations {
        if need_jacobian {
            if !sim.run(&model, u) {
                return Err(Error::Numerical {
                    what: "Levenberg-Marquardt simulation",
                });
            }
            inverse_filter(&model.f, &sim.yhat, &mut yf)?;
            inverse_filter(&model.f, u, &mut uf)?;
            // Rows n = 0.. with zero initial state: the zero-padded differences are exact.
            fill_differences(&yf, 1, nf, 0, -1.0, &mut jac, 0);
            fill_differences(&uf, spec.nk(), spec.nb(), 0, 1.0, &mut jac, nf);
            for (j, s) in scale.iter_mut().enumerate() {
                let norm = jac.col(j).norm_l2();
                *s = if norm > 0.0 { norm } else { 1.0 };
                for i in 0..n {
                    jac[(i, j)] /= *s;
                }
            }
            for i in 0..n {
                residual[(i, 0)] = y[i] - sim.yhat[i];
            }
            let jtj = jac.transpose() * &jac;
            let jte = jac.transpose() * &residual;
            for i in 0..p {
                gradient[i] = jte[(i, 0)];
                for j in 0..p {
                    gram[(i, j)] = jtj[(i, j)];
                }
            }
            need_jacobian = false;
        }
        iterations += 1;
        let mut damped = gram.clone();
        for i in 0..p {
            damped[(i, i)] += lambda;
        }
        let Some(chol) = damped.cholesky() else {
            lambda *= 10.0;
            if lambda > 1e8 {
                termination = TerminationReason::NoFurtherDecrease;
                break;
            }
            continue;
        };
        let step = chol.solve(&gradient);
        let delta: Vec<f64> = (0..p).map(|j| step[j] / scale[j]).collect();
        let df = from_difference_basis(&delta[..nf]);
        let db = from_difference_basis(&delta[nf..]);
        let trial = PolyModel {
            spec,
            f: model.f.iter().zip(&df).map(|(a, d)| a + d).collect(),
            b: model.b.iter().zip(&db).map(|(a, d)| a + d).collect(),
        };
        let trial_cost = trial_sim.cost(&trial, u, y);
        if trial_cost < cost {
            let decrease = (cost - trial_cost) / cost;
            let change = relative_change(&model, &trial);
            model = trial;
            cost = trial_cost;
            std::mem::swap(&mut sim, &mut trial_sim);
            lambda = (lambda / 10.0).max(1e-12);
            need_jacobian = true;
            if decrease < options.tolerance {
                termination = TerminationReason::Converged;
                break;
            }
            if change < options.tolerance {
                termination = TerminationReason::StepTooSmall;
                break;
            }
        } else {
            lambda *= 10.0;
            if lambda > 1e8 {
                termination = TerminationReason::NoFurtherDecrease;
                break;
            }
        }
    }
    Ok((model, iterations, termination))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipmc_plant::sensors::GaussianNoise;

    /// A 1 V step from rest at the first sample, 60 fps: the ARX start cannot use it.
    fn step(truth: &TransferFunction, n: usize) -> (Vec<f64>, Vec<f64>) {
        let u = vec![1.0; n];
        let y = truth.forced_response(&u).unwrap();
        (u, y)
    }

    fn second_order() -> TransferFunction {
        // 2 / ((0.5 s + 1)(0.1 s + 1)) with a zero at −1/0.05, sampled at 60 fps.
        ipmc_plant::ContinuousTf::new(vec![0.1, 2.0], vec![0.05, 0.6, 1.0])
            .unwrap()
            .discretize(1.0 / 60.0, ipmc_plant::Discretization::ZeroOrderHold)
            .unwrap()
    }

    #[test]
    fn a_step_from_rest_identifies_a_second_order_model() {
        let truth = second_order();
        let (u, y) = step(&truth, 600);
        let data = Dataset::new(u.clone(), y, 1.0 / 60.0).unwrap();
        let spec = ModelOrders::new(2).unwrap();
        assert!(matches!(
            crate::arx::arx(&data, &spec),
            Err(Error::NotPersistentlyExciting { .. })
        ));
        let fit = output_error(&data, &spec, &OeOptions::default()).unwrap();
        assert_eq!(fit.start, OeStart::ContinuousTime);
        assert!(fit.fit_percent > 99.999, "{fit:?}");
        for (a, b) in fit.tf.den().iter().zip(truth.den()) {
            assert!(
                (a - b).abs() < 1e-7,
                "{:?} vs {:?}",
                fit.tf.den(),
                truth.den()
            );
        }
        for (a, b) in fit.tf.num_padded().iter().zip(truth.num_padded()) {
            assert!(
                (a - b).abs() < 1e-7,
                "{:?} vs {:?}",
                fit.tf.num(),
                truth.num()
            );
        }
    }

    #[test]
    fn a_noisy_step_still_identifies_it() {
        let truth = second_order();
        let (u, clean) = step(&truth, 1200);
        let mut noise = GaussianNoise::new(0.01, 7).unwrap();
        let y: Vec<f64> = clean.iter().map(|c| c + noise.sample()).collect();
        let data = Dataset::new(u, y, 1.0 / 60.0).unwrap();
        let fit =
            output_error(&data, &ModelOrders::new(2).unwrap(), &OeOptions::default()).unwrap();
        let g = fit.tf.dc_gain().unwrap();
        assert!((g - 2.0).abs() < 0.01, "DC gain {g}");
        assert!(fit.tf.is_stable().unwrap());
    }

    #[test]
    fn a_zero_input_is_still_refused() {
        let data = Dataset::new(vec![0.0; 300], vec![0.0; 300], 0.01).unwrap();
        assert!(matches!(
            output_error(&data, &ModelOrders::new(2).unwrap(), &OeOptions::default()),
            Err(Error::NotPersistentlyExciting { .. })
        ));
    }

    #[test]
    fn too_many_parameters_for_a_step_are_refused_by_name() {
        // A noiseless first-order step fitted with four poles: the extra ones cancel zeros.
        let truth = TransferFunction::new(vec![0.2], vec![1.0, -0.8], 1.0).unwrap();
        let (u, y) = step(&truth, 400);
        let data = Dataset::new(u, y, 1.0).unwrap();
        let err =
            output_error(&data, &ModelOrders::new(4).unwrap(), &OeOptions::default()).unwrap_err();
        assert!(matches!(err, Error::NotIdentifiable { .. }), "{err:?}");
        eprintln!("{err}");
    }
}
