//! Real polynomials in descending powers (`p[0] x^n + … + p[n]`): evaluation, arithmetic, roots.
//!
//! The coefficient convention is the one of [`crate::TransferFunction`] and of numpy/scipy.

use nalgebra::{Complex, DMatrix};

use crate::{Error, Result};

/// A complex number in double precision (nalgebra's re-export of `num_complex::Complex<f64>`).
pub type Complex64 = Complex<f64>;

/// The coefficients without leading zeros; a zero polynomial keeps a single `0.0`.
pub fn trim_leading_zeros(p: &[f64]) -> &[f64] {
    match p.iter().position(|&c| c != 0.0) {
        Some(first) => &p[first..],
        None => &p[p.len().saturating_sub(1)..],
    }
}

/// Degree of `p` after leading zeros are dropped (0 for a constant or the zero polynomial).
pub fn degree(p: &[f64]) -> usize {
    trim_leading_zeros(p).len().saturating_sub(1)
}

/// `p(x)` for real `x`, by Horner's rule.
pub fn eval(p: &[f64], x: f64) -> f64 {
    p.iter().fold(0.0, |acc, &c| acc * x + c)
}

/// `p(z)` for complex `z`, by Horner's rule.
pub fn eval_complex(p: &[f64], z: Complex64) -> Complex64 {
    p.iter()
        .fold(Complex64::new(0.0, 0.0), |acc, &c| acc * z + c)
}

/// The product `a·b`.
pub fn mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    if a.is_empty() || b.is_empty() {
        return Vec::new();
    }
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, &ai) in a.iter().enumerate() {
        for (j, &bj) in b.iter().enumerate() {
            out[i + j] += ai * bj;
        }
    }
    out
}

/// The sum `a + b`, aligned at the constant term.
pub fn add(a: &[f64], b: &[f64]) -> Vec<f64> {
    let n = a.len().max(b.len());
    let mut out = vec![0.0; n];
    for (o, &c) in out[n - a.len()..].iter_mut().zip(a) {
        *o += c;
    }
    for (o, &c) in out[n - b.len()..].iter_mut().zip(b) {
        *o += c;
    }
    out
}

/// `k·p`.
pub fn scale(p: &[f64], k: f64) -> Vec<f64> {
    p.iter().map(|c| c * k).collect()
}

/// `p` padded with leading zeros to `len` coefficients (unchanged when already that long).
pub fn pad_to(p: &[f64], len: usize) -> Vec<f64> {
    let mut out = vec![0.0; len.saturating_sub(p.len())];
    out.extend_from_slice(p);
    out
}

/// The monic real polynomial whose roots are `roots` (complex roots must come in conjugate
/// pairs; the imaginary parts of the expanded product are dropped).
pub fn from_roots(roots: &[Complex64]) -> Vec<f64> {
    let mut acc = vec![Complex64::new(1.0, 0.0)];
    for &r in roots {
        let mut next = vec![Complex64::new(0.0, 0.0); acc.len() + 1];
        for (i, &c) in acc.iter().enumerate() {
            next[i] += c;
            next[i + 1] -= c * r;
        }
        acc = next;
    }
    acc.into_iter().map(|c| c.re).collect()
}

/// The roots of `p`, sorted by real then imaginary part.
///
/// Roots at the origin (trailing zero coefficients) are returned exactly. The others are the
/// eigenvalues of the balanced companion matrix, each polished by Newton's method (kept only
/// where it lowers the residual).
///
/// Roots within 0.5 of `z = 1` — the poles of slow plants such as an IPMC strip — are found
/// instead in the shifted variable `w = z − 1`: the coefficients of `q(w) = p(1 + w)` are
/// computed in double-double arithmetic (the shift is additions only, so this is exact to
/// ~1e-32), then solved and polished in `w`. In `z` the information that separates roots
/// clustered at `1 − 1e-5` is below the rounding of `p(z)`; in `w` it is the leading digits.
/// Roots close to each other next to `z = 1` come out with a relative error in `1 − z` near
/// machine precision instead of ~1e-7.
pub fn roots(p: &[f64]) -> Result<Vec<Complex64>> {
    crate::error::check_finite("polynomial", p)?;
    let p = trim_leading_zeros(p);
    let zeros_at_origin = p.iter().rev().take_while(|&&c| c == 0.0).count();
    if zeros_at_origin == p.len() {
        // The zero polynomial: no meaningful finite root set.
        return Ok(Vec::new());
    }
    let core = &p[..p.len() - zeros_at_origin];
    let n = core.len() - 1;
    let mut out = vec![Complex64::new(0.0, 0.0); zeros_at_origin];
    if n >= 1 {
        let direct = companion_roots(core)?;
        let one = Complex64::new(1.0, 0.0);
        let near_one = |z: &Complex64| (z - one).norm() < 0.5;
        let mut found: Vec<Complex64> = direct.iter().copied().filter(|z| !near_one(z)).collect();
        if found.len() < n {
            let q = taylor_shift_to_one(core);
            let shifted = companion_roots(&q)?;
            let near: Vec<Complex64> = shifted
                .iter()
                .filter(|w| w.norm() < 0.5)
                .map(|w| one + w)
                .collect();
            if found.len() + near.len() == n {
                found.extend(near);
            } else {
                // The two solves disagree on which roots lie near 1 (a root on the 0.5
                // boundary): keep the direct ones, which are consistent as a set.
                found = direct;
            }
        }
        symmetrise(&mut found);
        out.extend(found);
    }
    sort_roots(&mut out);
    Ok(out)
}

/// Eigenvalues of the balanced companion matrix of `p` (degree ≥ 1, `p[0] ≠ 0`), each
/// polished by Newton's method on `p`.
fn companion_roots(p: &[f64]) -> Result<Vec<Complex64>> {
    let n = p.len() - 1;
    let lead = p[0];
    let mut companion = DMatrix::<f64>::zeros(n, n);
    for j in 0..n {
        companion[(0, j)] = -p[j + 1] / lead;
    }
    for i in 1..n {
        companion[(i, i - 1)] = 1.0;
    }
    balance(&mut companion);
    let eig = companion.complex_eigenvalues();
    eig.iter()
        .map(|&z| {
            if z.re.is_finite() && z.im.is_finite() {
                Ok(polish(p, z))
            } else {
                Err(Error::Numerical {
                    what: "polynomial roots",
                })
            }
        })
        .collect()
}

/// The coefficients of `q(w) = p(w + 1)` (descending powers of `w = z − 1`), by the
/// additions-only Taylor shift carried out in double-double arithmetic and rounded once at the
/// end: each coefficient is the exact shift of the given `p`, rounded once.
///
/// This is the basis in which a polynomial with roots next to `z = 1` keeps its information
/// (see [`roots`]); the delta-operator realisation of a slow plant starts from it. An empty
/// `p` gives an empty result. The same as [`taylor_shift`]`(p, &[], 1.0)`.
///
/// ```
/// // (z − 1)(z − 0.5) = z² − 1.5 z + 0.5 → w (w + 0.5) = w² + 0.5 w.
/// let q = ipmc_plant::poly::taylor_shift_to_one(&[1.0, -1.5, 0.5]);
/// assert_eq!(q, vec![1.0, 0.5, 0.0]);
/// ```
pub fn taylor_shift_to_one(p: &[f64]) -> Vec<f64> {
    taylor_shift(p, &[], 1.0)
}

/// The coefficients of `q(w) = p(w + c)` (descending powers of `w`), with `p = hi + lo` given
/// in double-double (`lo` holds the low parts of the coefficients, or is empty when they are
/// plain `f64`s), by the additions-only Taylor shift carried out in double-double arithmetic
/// and rounded once at the end.
///
/// For `c = ±1` (or a power of two) the scaling by `c` is exact and each step is a
/// double-double addition, so each coefficient is the shift of `hi + lo` to double-double
/// accuracy, rounded once; for other `c` the products `c · (hi + lo)` come from an error-free
/// product of the high part (double-double accurate but for the rounding of `c · lo`).
/// `c = 1` takes a polynomial in `z` to `w = z − 1`; `c = −1` takes it back. An empty `hi` gives
/// an empty result.
///
/// # Panics
/// If `lo` is neither empty nor as long as `hi`.
///
/// ```
/// use ipmc_plant::poly::taylor_shift;
///
/// // p(z) = z² − 2z + 1 = (z − 1)²; p(w + 1) = w².
/// assert_eq!(taylor_shift(&[1.0, -2.0, 1.0], &[], 1.0), vec![1.0, 0.0, 0.0]);
/// // And back: q(w) = w², q(z − 1) = z² − 2z + 1.
/// assert_eq!(taylor_shift(&[1.0, 0.0, 0.0], &[], -1.0), vec![1.0, -2.0, 1.0]);
/// // A low part below the high part's precision survives: (1 + 2⁻⁶⁰) z + 0 → (1 + 2⁻⁶⁰) w + 1.
/// let tiny = 2f64.powi(-60);
/// assert_eq!(taylor_shift(&[1.0, 0.0], &[tiny, 0.0], 1.0), vec![1.0, 1.0]);
/// // A general shift: p(z) = z² at z = w + 3 is w² + 6w + 9.
/// assert_eq!(taylor_shift(&[1.0, 0.0, 0.0], &[], 3.0), vec![1.0, 6.0, 9.0]);
/// ```
pub fn taylor_shift(hi: &[f64], lo: &[f64], c: f64) -> Vec<f64> {
    assert!(
        lo.is_empty() || lo.len() == hi.len(),
        "taylor_shift: lo has {} coefficients, hi has {}",
        lo.len(),
        hi.len()
    );
    let mut h = hi.to_vec();
    let mut l = if lo.is_empty() {
        vec![0.0; hi.len()]
    } else {
        lo.to_vec()
    };
    let deg = h.len().saturating_sub(1);
    for i in 0..deg {
        for j in 1..=deg - i {
            let (ch, cl) = dd_scale(h[j - 1], l[j - 1], c);
            let (sh, sl) = dd_add(h[j], l[j], ch, cl);
            h[j] = sh;
            l[j] = sl;
        }
    }
    h.iter().zip(&l).map(|(h, l)| h + l).collect()
}

/// `c · (hi + lo)` as an (unnormalised) double-double: exact by plain products when `c` is ±1,
/// else by an error-free product of the high part (exact too when `c` is a power of two,
/// barring overflow and underflow).
#[allow(clippy::float_cmp)] // exactly ±1, where the plain products are exact
fn dd_scale(hi: f64, lo: f64, c: f64) -> (f64, f64) {
    if c.abs() == 1.0 {
        (c * hi, c * lo)
    } else {
        let p = c * hi;
        (p, c.mul_add(hi, -p) + c * lo)
    }
}

/// Knuth's error-free sum: `a + b = s + e` exactly.
fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}

/// Double-double addition `(ah + al) + (bh + bl)`, renormalised.
fn dd_add(ah: f64, al: f64, bh: f64, bl: f64) -> (f64, f64) {
    let (s, e) = two_sum(ah, bh);
    let e = e + (al + bl);
    let h = s + e;
    (h, e - (h - s))
}

/// Sorts roots by real part, then imaginary part (the reference files' order).
pub fn sort_roots(r: &mut [Complex64]) {
    r.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
}

/// Newton steps on `p` from `z`, keeping each step only while it lowers `|p(z)|`.
fn polish(p: &[f64], mut z: Complex64) -> Complex64 {
    let dp: Vec<f64> = {
        let n = p.len() - 1;
        p[..n]
            .iter()
            .enumerate()
            .map(|(i, &c)| c * (n - i) as f64)
            .collect()
    };
    let mut residual = eval_complex(p, z).norm();
    for _ in 0..8 {
        let d = eval_complex(&dp, z);
        if d.norm() == 0.0 {
            break;
        }
        let candidate = z - eval_complex(p, z) / d;
        let r = eval_complex(p, candidate).norm();
        if r.is_nan() || r >= residual {
            break;
        }
        z = candidate;
        residual = r;
    }
    z
}

/// Snaps nearly-real roots to the real axis and replaces each complex root with the mean of
/// itself and its partner's conjugate, so the set is exactly closed under conjugation.
fn symmetrise(r: &mut [Complex64]) {
    let scale = r.iter().map(|z| z.norm()).fold(0.0, f64::max).max(1.0);
    for z in r.iter_mut() {
        if z.im.abs() <= 64.0 * f64::EPSILON * scale {
            z.im = 0.0;
        }
    }
    let mut used = vec![false; r.len()];
    for i in 0..r.len() {
        if used[i] || r[i].im == 0.0 {
            continue;
        }
        let target = r[i].conj();
        let partner = (0..r.len())
            .filter(|&j| j != i && !used[j] && r[j].im != 0.0)
            .min_by(|&a, &b| (r[a] - target).norm().total_cmp(&(r[b] - target).norm()));
        if let Some(j) = partner {
            let mean = (r[i] + r[j].conj()) * 0.5;
            r[i] = mean;
            r[j] = mean.conj();
            used[i] = true;
            used[j] = true;
        }
    }
}

/// Parlett–Reinsch balancing by powers of two (exact in floating point): a diagonal
/// similarity that equalises row and column norms, so eigenvalues (and matrix exponentials)
/// of companion-like matrices with widely spread coefficients are computed accurately.
pub(crate) fn balance(m: &mut DMatrix<f64>) -> Vec<f64> {
    let n = m.nrows();
    let mut d = vec![1.0; n];
    let radix = 2.0_f64;
    let mut converged = false;
    let mut sweeps = 0;
    while !converged && sweeps < 64 {
        converged = true;
        sweeps += 1;
        for i in 0..n {
            let (mut c, mut r) = (0.0, 0.0);
            for j in 0..n {
                if j != i {
                    c += m[(j, i)].abs();
                    r += m[(i, j)].abs();
                }
            }
            if c == 0.0 || r == 0.0 {
                continue;
            }
            let s = c + r;
            let mut f = 1.0;
            let (mut cc, mut rr) = (c, r);
            while cc < rr / radix {
                cc *= radix;
                rr /= radix;
                f *= radix;
            }
            while cc >= rr * radix {
                cc /= radix;
                rr *= radix;
                f /= radix;
            }
            if (cc + rr) < 0.95 * s {
                converged = false;
                d[i] *= f;
                for j in 0..n {
                    m[(i, j)] /= f;
                    m[(j, i)] *= f;
                }
            }
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn arithmetic() {
        assert_eq!(mul(&[1.0, 2.0], &[1.0, -3.0]), vec![1.0, -1.0, -6.0]);
        assert_eq!(add(&[1.0, 2.0, 3.0], &[1.0, 1.0]), vec![1.0, 3.0, 4.0]);
        assert_eq!(trim_leading_zeros(&[0.0, 0.0, 2.0]), &[2.0]);
        assert_eq!(trim_leading_zeros(&[0.0, 0.0]), &[0.0]);
        assert_relative_eq!(eval(&[1.0, -3.0, 2.0], 3.0), 2.0);
    }

    #[test]
    fn roots_of_known_polynomials() {
        // (z - 1)(z - 0.99125)(z - 0.5)
        let p = from_roots(&[
            Complex64::new(1.0, 0.0),
            Complex64::new(0.99125, 0.0),
            Complex64::new(0.5, 0.0),
        ]);
        let r = roots(&p).unwrap();
        assert_relative_eq!(r[0].re, 0.5, max_relative = 1e-14);
        assert_relative_eq!(r[1].re, 0.99125, max_relative = 1e-13);
        assert_relative_eq!(r[2].re, 1.0, max_relative = 1e-13);
        // z^2 (z^2 + 1): two exact zeros and ±j.
        let r = roots(&[1.0, 0.0, 1.0, 0.0, 0.0]).unwrap();
        assert_eq!(r.len(), 4);
        assert_relative_eq!(r[0].im, -1.0, max_relative = 1e-14);
        assert_relative_eq!(r[3].im, 1.0, max_relative = 1e-14);
        assert_eq!(r[1], Complex64::new(0.0, 0.0));
    }

    #[test]
    fn taylor_shift_is_exact_for_small_cases() {
        // (z − 1)² (z − 2) shifted: w² (w − 1) = w³ − w².
        let p = from_roots(&[
            Complex64::new(1.0, 0.0),
            Complex64::new(1.0, 0.0),
            Complex64::new(2.0, 0.0),
        ]);
        assert_eq!(taylor_shift_to_one(&p), vec![1.0, -1.0, 0.0, 0.0]);
    }

    #[test]
    fn roots_reject_nan() {
        assert!(matches!(
            roots(&[1.0, f64::NAN]),
            Err(Error::NonFinite { index: 1, .. })
        ));
    }
}
