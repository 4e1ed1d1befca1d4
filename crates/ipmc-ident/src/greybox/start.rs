//! The grey-box fit's starts and its search: the strip from a (τ1, τr) grid, the delay from a
//! scan, the resonance from an (fn, ζ) grid, each refining the stage before by
//! Levenberg–Marquardt.

use nalgebra::{DMatrix, DVector};

use super::coords::{from_theta, to_theta};
use super::options::GreyBoxOptions;
use super::simulate::Params;
use crate::dataset::Recording;
use crate::search::{self, Search};
use crate::zoh::{self, Lag, ZohStep};
use crate::{Error, Result};

/// Log-spaced points from `a` to `b`.
fn log_grid(a: f64, b: f64, n: usize) -> impl Iterator<Item = f64> {
    (0..n).map(move |i| (a.ln() + (b.ln() - a.ln()) * i as f64 / (n - 1) as f64).exp())
}

/// The shortest and the median sample interval.
pub(super) fn intervals(t: &[f64]) -> (f64, f64) {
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
    let cols = m + usize::from(o.fit().offset()) + usize::from(o.fit().drift());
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
        if o.fit().offset() {
            row[c] = 1.0;
            c += 1;
        }
        if o.fit().drift() {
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
    let offset = if o.fit().offset() { x[k] } else { 0.0 };
    let drift = if o.fit().drift() {
        x[k + usize::from(o.fit().offset())]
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
pub(super) fn start(rec: &Recording, o: &GreyBoxOptions) -> Result<Params> {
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
            let unit = |tau_s: f64, out: &mut [f64]| {
                let mut lag = ZohStep::new(Lag { tau_s });
                zoh::integrate(t, rec.u(), 0.0, &mut lag, |k, x| out[k] = x[0]);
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
pub(super) fn scan_delay(
    rec: &Recording,
    p: &Params,
    o: &GreyBoxOptions,
    max_delay_s: f64,
) -> Params {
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
pub(super) fn scan_resonance(rec: &Recording, p: &Params, o: &GreyBoxOptions) -> Result<Params> {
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
                delay_s: if o.fit().delay().is_fitted() {
                    (p.delay_s - lag_s).max(0.0)
                } else {
                    o.fit().delay().fixed_s()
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

/// The largest delay searched (s).
pub(super) fn max_delay(o: &GreyBoxOptions, span_s: f64, dt_median_s: f64) -> f64 {
    o.max_delay_s()
        .unwrap_or_else(|| (0.1 * span_s).min(50.0 * dt_median_s))
}

/// Levenberg–Marquardt on the simulated output's squared error over the coordinates `o`
/// fits, from `p`.
pub(super) fn levenberg_marquardt(
    rec: &Recording,
    o: &GreyBoxOptions,
    p: Params,
) -> Result<Search<Params>> {
    search::levenberg_marquardt(
        rec,
        p,
        &|v: &[f64]| from_theta(v, o),
        &|q: &Params| to_theta(q, o),
        o.fit().max_iterations(),
        o.fit().tolerance(),
    )
    .ok_or(Error::Numerical {
        what: "the grey-box start's simulation",
    })
}
