//! [`fit_greybox`]: the stages of the search, the identifiability check and the intervals.

use ipmc_plant::IpmcModel;
use nalgebra::DMatrix;

use super::coords::{from_phys, parameter_names, to_phys};
use super::em::dequantised;
use super::options::GreyBoxOptions;
use super::result::GreyBoxFit;
use super::simulate::Params;
use super::start::{intervals, levenberg_marquardt, max_delay, scan_delay, scan_resonance, start};
use crate::censored;
use crate::dataset::Recording;
use crate::fit::{self, Delay, Estimates, FitOptions, FitQuality};
use crate::search::{self, Search};
use crate::uncertainty::{self, CovarianceUsed, Estimate};
use crate::{Error, Result};

/// Fits the grey-box strip to `rec` (see the module's docs).
///
/// # Errors
/// [`Error::TooFewSamples`] when there are not more samples than parameters;
/// [`Error::NotPersistentlyExciting`] for a zero input; [`Error::NotIdentifiable`] when the
/// Jacobian at the optimum is conditioned beyond
/// [`CONDITION_BOUND`](crate::identifiability::CONDITION_BOUND) (it names the combination
/// the data leave free); [`Error::Unresolved`] for a resonance above the recording's Nyquist
/// frequency; [`Error::Numerical`] when no start can be found.
pub fn fit_greybox(rec: &Recording, o: &GreyBoxOptions) -> Result<GreyBoxFit> {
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
    let (mut lm, mut iterations) = stages(rec, o)?;
    // Pixels: the readings as intervals, by EM on the unrounded values.
    let noise_sigma = match o.quantum() {
        None => None,
        Some(q) => {
            let (next, sigma, em) = dequantised(rec, o, q, lm)?;
            lm = next;
            iterations += em;
            Some(sigma)
        }
    };
    let termination = lm.termination;
    let (p, sim) = (lm.params, lm.simulated);
    let cost: f64 = rec.y().iter().zip(&sim).map(|(y, m)| (y - m).powi(2)).sum();
    let mut buf = vec![0.0; n];
    // The covariance in the physical parameters.
    let phys = to_phys(&p, o);
    let map_phys = |v: &[f64]| from_phys(v, o);
    let j = search::jacobian(rec, &phys, &sim, &map_phys, &mut buf).ok_or(Error::Numerical {
        what: "the grey-box Jacobian at the optimum",
    })?;
    let condition = fit::check_identifiable(&j, &parameter_names(o), "unit-scaled parameters")?;
    let (cov, covariance) = covariance(rec, o, &sim, &j, noise_sigma)?;
    let est = |i: usize| Estimate::new(phys[i], cov[(i, i)]);
    // K (1 − β) by the delta method: gradient (1 − β, −K) in (K, β).
    let (kk, bb) = (p.gain, p.beta);
    let dc_var = (1.0 - bb).powi(2) * cov[(0, 0)] + kk * kk * cov[(2, 2)]
        - 2.0 * (1.0 - bb) * kk * cov[(0, 2)];
    let mut next = Estimates { est: &est, next: 4 };
    let resonance_hz = next.optional(o.resonance());
    let damping = next.optional(o.resonance());
    let nuisance = next.nuisance(
        o.fit().delay().is_fitted(),
        o.fit().offset(),
        o.fit().drift(),
    );
    let quality = FitQuality::of(
        rec,
        &sim,
        cost,
        np,
        covariance,
        condition,
        (iterations, termination),
    )?;
    Ok(GreyBoxFit {
        model: model_of(&p)?,
        gain: est(0),
        tau1_s: est(1),
        beta: est(2),
        tau_r_s: est(3),
        static_gain: Estimate::new(kk * (1.0 - bb), dc_var),
        resonance_hz,
        damping,
        delay_s: p.delay_s,
        nuisance,
        reading_noise_std: noise_sigma,
        quality,
    })
}

/// The search in stages: the strip alone; then its delay; then its resonance. Each later
/// parameter starts from a scan around the earlier stage's optimum, which a joint grid could
/// not afford. The last search and the iterations of all.
fn stages(rec: &Recording, o: &GreyBoxOptions) -> Result<(Search<Params>, usize)> {
    let strip_only = GreyBoxOptions {
        resonance: false,
        fit: FitOptions {
            delay: if o.fit().delay().is_fitted() {
                Delay::None
            } else {
                o.fit().delay()
            },
            ..o.fit
        },
        ..*o
    };
    let mut first = start(rec, &strip_only)?;
    first.delay_s = strip_only.fit().delay().fixed_s();
    let mut lm = levenberg_marquardt(rec, &strip_only, first)?;
    let mut iterations = lm.iterations;
    if o.fit().delay().is_fitted() {
        let t = rec.t_s();
        let max = max_delay(o, t[t.len() - 1] - t[0], intervals(t).1);
        let with_delay = GreyBoxOptions {
            resonance: false,
            ..*o
        };
        lm = levenberg_marquardt(rec, &with_delay, scan_delay(rec, &lm.params, o, max))?;
        iterations += lm.iterations;
    }
    if o.resonance() {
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
    Ok((lm, iterations))
}

/// The parameters' covariance from the Jacobian `j` at the simulation `sim`: from the
/// residuals, or with pixels (`noise_sigma` from EM) from the scores.
fn covariance(
    rec: &Recording,
    o: &GreyBoxOptions,
    sim: &[f64],
    j: &DMatrix<f64>,
    noise_sigma: Option<f64>,
) -> Result<(DMatrix<f64>, CovarianceUsed)> {
    let (n, np) = (rec.len(), o.parameter_count());
    let covariance = match (o.quantum(), noise_sigma) {
        (Some(q), Some(sigma)) => {
            // The parameters' and the noise σ's gradients: σ is estimated with them, and
            // leaving it out would narrow the intervals.
            let both: Vec<(f64, f64)> = rec
                .y()
                .iter()
                .zip(sim)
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
            uncertainty::score_covariance(&gradients, &scores, o.fit().covariance())
                .map(|(c, used)| (c.view((0, 0), (np, np)).into_owned(), used))
        }
        _ => uncertainty::covariance(j, &fit::residuals(rec, sim), o.fit().covariance()),
    };
    covariance.ok_or(Error::Numerical {
        what: "the grey-box covariance (JᵀJ is singular)",
    })
}

/// The fitted strip, β clamped to the physical [0, 1].
fn model_of(p: &Params) -> Result<IpmcModel> {
    let mut model = IpmcModel::builder()
        .gain(p.gain)
        .tau1_s(p.tau1_s)
        .beta(p.beta.clamp(0.0, 1.0))
        .tau_r_s(p.tau_r_s);
    if let Some((f_hz, zeta)) = p.resonance {
        model = model.resonance(f_hz, zeta);
    }
    Ok(model.build()?)
}
