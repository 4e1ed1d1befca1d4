//! The start of a continuous-time fit (see the module docs): equation-error and
//! Steiglitz–McBride poles on a uniform grid, log-spaced real poles, a delay scan, and the
//! linear least squares that gives the rest for each candidate.

use faer::Mat;
use ipmc_plant::{Complex64, TransferFunction, poly};
use nalgebra::{DMatrix, DVector};

use super::model::{CtModel, Section};
use super::options::CtOptions;
use super::propagate::{Params, Realisation, states};
use crate::arx::{fill_differences, from_difference_basis, scaled_lstsq};
use crate::dataset::Recording;
use crate::fit::Delay;
use crate::{Error, Result};

/// Steiglitz–McBride iterations of the start.
const SM_ITERATIONS: usize = 20;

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
    let m = o.n_zeros();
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
    let cols = m + 1 + usize::from(o.fit().offset()) + usize::from(o.fit().drift());
    let len = rec.len();
    let mut a = DMatrix::zeros(len, cols);
    for k in 0..len {
        let x = &xs[k * n..(k + 1) * n];
        for j in 0..=m {
            a[(k, j)] = re.rows[j].iter().zip(x).map(|(r, x)| r * x).sum::<f64>();
        }
        let mut c = m + 1;
        if o.fit().offset() {
            a[(k, c)] = 1.0;
            c += 1;
        }
        if o.fit().drift() {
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
    let offset = if o.fit().offset() {
        c += 1;
        coef[c - 1]
    } else {
        0.0
    };
    let drift = if o.fit().drift() { coef[c] } else { 0.0 };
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
pub(super) fn start(rec: &Recording, o: &CtOptions) -> Result<Params> {
    let t = rec.t_s();
    let span = t[t.len() - 1] - t[0];
    let (ts, ug, yg) = uniform_grid(rec, o.fit().offset());
    let n = o.n_poles();
    let slow = 10.0 * span;
    let mut candidates: Vec<(Vec<Section>, Vec<f64>)> = Vec::new();
    let delays_around = |nk: usize| -> Vec<f64> {
        match o.fit().delay() {
            Delay::None => vec![0.0],
            Delay::Fixed { delay_s } => vec![delay_s],
            Delay::Fit => (-2..=2)
                .map(|q| ((nk as f64 - 1.0) + 0.25 * f64::from(q)) * ts)
                .filter(|d| *d >= 0.0)
                .collect(),
        }
    };
    let nk_range: Vec<usize> = match o.fit().delay() {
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
    let all_delays: Vec<f64> = match o.fit().delay() {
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
