//! The one Levenberg–Marquardt search of the fits at a recording's own time stamps (the grey
//! box, the continuous-time transfer function): the simulated output's squared error, a
//! forward-difference Jacobian, damping by factors of ten, and a termination reason to
//! inspect.

use nalgebra::{DMatrix, DVector};

use crate::dataset::Recording;

/// Why the search stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub enum Termination {
    /// The squared error stopped decreasing (relative change below the tolerance, or no
    /// decrease at any damping: the optimum to rounding).
    Converged,
    /// The iteration limit was reached.
    MaxIterations,
    /// The model could not be simulated at the point (a Jacobian step left its domain).
    Stalled,
}

/// A model the search can simulate at a recording's time stamps.
pub(crate) trait Simulate {
    /// Writes the response to `u` at `t` into `y`; false where it is not defined or finite.
    fn simulate(&self, t: &[f64], u: &[f64], y: &mut [f64]) -> bool;
}

/// Where a search ended.
pub(crate) struct Search<P> {
    /// The model.
    pub(crate) params: P,
    /// Its search coordinates.
    pub(crate) theta: Vec<f64>,
    /// The squared error.
    pub(crate) cost: f64,
    /// The simulated output at `params`.
    pub(crate) simulated: Vec<f64>,
    /// Iterations taken.
    pub(crate) iterations: usize,
    /// Why it stopped.
    pub(crate) termination: Termination,
}

/// The sum of squared errors of `p` on `rec` (its simulation left in `buf`), `None` where it
/// cannot be simulated.
pub(crate) fn rss<P: Simulate>(rec: &Recording, p: &P, buf: &mut [f64]) -> Option<f64> {
    if !p.simulate(rec.t_s(), rec.u(), buf) {
        return None;
    }
    let s: f64 = rec
        .y()
        .iter()
        .zip(buf.iter())
        .map(|(y, m)| (y - m).powi(2))
        .sum();
    s.is_finite().then_some(s)
}

/// The forward-difference Jacobian of the simulated output in coordinates `v` (the output at
/// `v` is `base`), mapped to a model by `map`.
pub(crate) fn jacobian<P: Simulate>(
    rec: &Recording,
    v: &[f64],
    base: &[f64],
    map: &dyn Fn(&[f64]) -> P,
    buf: &mut [f64],
) -> Option<DMatrix<f64>> {
    let n = rec.len();
    let mut j = DMatrix::zeros(n, v.len());
    let mut w = v.to_vec();
    for i in 0..v.len() {
        let h = 1e-7 * v[i].abs().max(1e-3);
        w[i] = v[i] + h;
        if !map(&w).simulate(rec.t_s(), rec.u(), buf) {
            return None;
        }
        for k in 0..n {
            j[(k, i)] = (buf[k] - base[k]) / h;
        }
        w[i] = v[i];
    }
    Some(j)
}

/// Levenberg–Marquardt from `start` (coordinates `to_theta(start)`), models from coordinates
/// by `map`; an accepted step's coordinates are taken back through `to_theta(map(θ))`, so a
/// map that projects (a delay held at 0) keeps the search where the model is. `None` when
/// the start cannot be simulated.
pub(crate) fn levenberg_marquardt<P: Simulate>(
    rec: &Recording,
    start: P,
    map: &dyn Fn(&[f64]) -> P,
    to_theta: &dyn Fn(&P) -> Vec<f64>,
    max_iterations: usize,
    tolerance: f64,
) -> Option<Search<P>> {
    let n = rec.len();
    let mut p = start;
    let mut buf = vec![0.0; n];
    let mut sim = vec![0.0; n];
    let mut cost = rss(rec, &p, &mut sim)?;
    let mut th = to_theta(&p);
    let mut lambda = 1e-3;
    let mut termination = Termination::MaxIterations;
    let mut iterations = 0;
    while iterations < max_iterations {
        iterations += 1;
        let Some(j) = jacobian(rec, &th, &sim, map, &mut buf) else {
            termination = Termination::Stalled;
            break;
        };
        let r = DVector::from_iterator(n, rec.y().iter().zip(&sim).map(|(y, m)| y - m));
        let jtj = j.transpose() * &j;
        let g = j.transpose() * &r;
        let mut improved = false;
        while lambda < 1e12 {
            let mut a = jtj.clone();
            for i in 0..th.len() {
                a[(i, i)] += lambda * jtj[(i, i)].max(1e-300);
            }
            let Some(step) = a.cholesky().map(|c| c.solve(&g)) else {
                lambda *= 10.0;
                continue;
            };
            let trial: Vec<f64> = th.iter().zip(step.iter()).map(|(t, s)| t + s).collect();
            let q = map(&trial);
            match rss(rec, &q, &mut buf) {
                Some(c) if c < cost => {
                    let rel = (cost - c) / cost.max(f64::MIN_POSITIVE);
                    th = to_theta(&q);
                    p = q;
                    cost = c;
                    std::mem::swap(&mut sim, &mut buf);
                    lambda = (lambda / 10.0).max(1e-12);
                    improved = true;
                    if rel < tolerance {
                        termination = Termination::Converged;
                    }
                    break;
                }
                _ => lambda *= 10.0,
            }
        }
        // No decrease at any damping: the optimum to rounding.
        if !improved || termination == Termination::Converged {
            termination = Termination::Converged;
            break;
        }
    }
    Some(Search {
        params: p,
        theta: th,
        cost,
        simulated: sim,
        iterations,
        termination,
    })
}
