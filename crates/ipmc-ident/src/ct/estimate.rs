//! [`fit_ct`]: the start, the search, the identifiability check and the intervals.

use nalgebra::DMatrix;

use super::layout::Layout;
use super::model::Section;
use super::options::CtOptions;
use super::propagate::Params;
use super::result::{CtFit, PoleEstimate};
use super::start::start;
use crate::dataset::Recording;
use crate::fit::{self, Estimates, FitQuality};
use crate::search::{self, Search};
use crate::uncertainty::{self, Estimate};
use crate::{Error, Result};

/// Fits the continuous-time model of `o` to `rec` (see the module docs).
///
/// # Errors
/// [`Error::TooFewSamples`] when there are not at least two more samples than parameters;
/// [`Error::NotPersistentlyExciting`] for an input that is zero throughout;
/// [`Error::NotIdentifiable`] when the Jacobian at the optimum is conditioned beyond
/// [`CONDITION_BOUND`](super::CONDITION_BOUND); [`Error::Numerical`] when no start can be
/// found.
pub fn fit_ct(rec: &Recording, o: &CtOptions) -> Result<CtFit> {
    let fixed_delay_s = o.fit().delay().fixed_s();
    let n = rec.len();
    let np = o.parameter_count();
    if n <= np + 1 {
        return Err(Error::TooFewSamples {
            what: "a continuous-time fit",
            needed: np + 2,
            got: n,
        });
    }
    if rec.u().iter().all(|&u| u == 0.0) {
        return Err(Error::NotPersistentlyExciting {
            order: o.n_poles(),
            rank: 0,
            columns: np,
        });
    }
    let p = start(rec, o)?;
    let layout = Layout {
        orders: p.model.sections.iter().map(Section::order).collect(),
        n_zeros: o.n_zeros(),
        delay: o.fit().delay(),
        offset: o.fit().offset(),
        drift: o.fit().drift(),
    };
    let map_theta = |v: &[f64]| layout.params_of_theta(v, fixed_delay_s);
    // Keep a projected delay in the coordinates: they are taken back from the model.
    let lm = search::levenberg_marquardt(
        rec,
        p,
        &map_theta,
        &|q: &Params| layout.to_theta(q),
        o.fit().max_iterations(),
        o.fit().tolerance(),
    )
    .ok_or(Error::Numerical {
        what: "the continuous-time start's simulation",
    })?;
    intervals(rec, o, &layout, lm, &map_theta)
}

/// The identifiability check and the intervals at the search's optimum `lm`.
fn intervals(
    rec: &Recording,
    o: &CtOptions,
    layout: &Layout,
    lm: Search<Params>,
    map_theta: &dyn Fn(&[f64]) -> Params,
) -> Result<CtFit> {
    let Search {
        params: p,
        theta: th,
        cost,
        simulated: sim,
        iterations,
        termination,
    } = lm;
    let mut buf = vec![0.0; rec.len()];
    // The Jacobian in the physical coordinates, by the chain rule from the search's.
    let mut j = search::jacobian(rec, &th, &sim, map_theta, &mut buf).ok_or(Error::Numerical {
        what: "the continuous-time Jacobian at the optimum",
    })?;
    let phys = layout.to_phys(&p);
    for (c, (&x, l)) in phys.iter().zip(layout.is_log()).enumerate() {
        if l {
            j.column_mut(c).scale_mut(1.0 / x);
        }
    }
    let condition = fit::check_identifiable(&j, &layout.names(), "unit-scaled coordinates")?;
    let residuals = fit::residuals(rec, &sim);
    let (cov, covariance) =
        uncertainty::covariance(&j, &residuals, o.fit().covariance()).ok_or(Error::Numerical {
            what: "the continuous-time covariance (JᵀJ is singular)",
        })?;
    let est = |i: usize| Estimate::new(phys[i], cov[(i, i)]);
    let poles = pole_estimates(&p, &cov, &est);
    let mut next = Estimates {
        est: &est,
        next: 1 + p.model.n_poles(),
    };
    let zeros_tau_s = (0..o.n_zeros()).map(|_| next.take()).collect();
    let nuisance = next.nuisance(
        o.fit().delay().is_fitted(),
        o.fit().offset(),
        o.fit().drift(),
    );
    let quality = FitQuality::of(
        rec,
        &sim,
        cost,
        o.parameter_count(),
        covariance,
        condition,
        (iterations, termination),
    )?;
    Ok(CtFit {
        gain: est(0),
        model: p.model,
        poles,
        zeros_tau_s,
        nuisance,
        quality,
    })
}

/// The poles with their intervals, in the sections' order from coordinate 1: a second-order
/// section with ζ ≥ 1 as two real time constants, by the delta method.
fn pole_estimates(
    p: &Params,
    cov: &DMatrix<f64>,
    est: &dyn Fn(usize) -> Estimate,
) -> Vec<PoleEstimate> {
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
    poles
}
