//! The grey-box fit's coordinates: the search's (`K, ln τ1, β, ln(τr − τ1)`, …), the
//! physical ones (for the covariance), and their names.

use super::options::GreyBoxOptions;
use super::simulate::Params;

/// The search's coordinates: `K, ln τ1, β, ln(τr − τ1)`, then `ln fn, logit ζ` (resonance),
/// `√delay`, offset and drift, those that are fitted.
pub(super) fn to_theta(p: &Params, o: &GreyBoxOptions) -> Vec<f64> {
    let (f, z) = p.resonance.unwrap_or((1.0, 0.5));
    with_options(
        vec![p.gain, p.tau1_s.ln(), p.beta, (p.tau_r_s - p.tau1_s).ln()],
        [f.ln(), (z / (1.0 - z)).ln()],
        p.delay_s.sqrt(),
        p,
        o,
    )
}

pub(super) fn from_theta(th: &[f64], o: &GreyBoxOptions) -> Params {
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
pub(super) fn to_phys(p: &Params, o: &GreyBoxOptions) -> Vec<f64> {
    let (f, z) = p.resonance.unwrap_or((1.0, 0.5));
    with_options(
        vec![p.gain, p.tau1_s, p.beta, p.tau_r_s],
        [f, z],
        p.delay_s,
        p,
        o,
    )
}

pub(super) fn from_phys(v: &[f64], o: &GreyBoxOptions) -> Params {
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
    if o.resonance() {
        v.extend(resonance);
    }
    if o.fit().delay().is_fitted() {
        v.push(delay);
    }
    if o.fit().offset() {
        v.push(p.offset);
    }
    if o.fit().drift() {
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
        .resonance()
        .then(|| (next(true).unwrap_or(1.0), next(true).unwrap_or(0.5)));
    let delay_s = next(o.fit().delay().is_fitted()).unwrap_or(o.fit().delay().fixed_s());
    let offset = next(o.fit().offset()).unwrap_or(0.0);
    let drift = next(o.fit().drift()).unwrap_or(0.0);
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

/// The fitted parameters' names, in [`to_phys`]' order.
pub(super) fn parameter_names(o: &GreyBoxOptions) -> Vec<String> {
    let mut names = vec!["gain", "tau1_s", "beta", "tau_r_s"];
    if o.resonance() {
        names.extend(["resonance_hz", "damping"]);
    }
    if o.fit().delay().is_fitted() {
        names.push("delay_s");
    }
    if o.fit().offset() {
        names.push("offset");
    }
    if o.fit().drift() {
        names.push("drift_per_s");
    }
    names.into_iter().map(String::from).collect()
}
