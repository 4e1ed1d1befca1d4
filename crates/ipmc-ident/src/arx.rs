//! Linear least squares in a well-conditioned basis: ARX, and the regression that the
//! Steiglitz–McBride iterations of [`crate::oe`] repeat on prefiltered data.
//!
//! # Why a difference basis
//! At 1 kHz an IPMC's poles sit within 1e-2 … 2.5e-4 of `z = 1`, so the lagged regressors
//! `y[n−1], …, y[n−4]` agree to four or more digits and their least-squares problem is
//! numerically near-singular. The same span is given by backward differences
//! `y[n−1], ∇y[n−1], ∇²y[n−1], …` (`∇x[n] = x[n] − x[n−1]`), which are far from collinear; with
//! every column scaled to unit norm the QR factorisation is well conditioned, and the solution
//! maps back to lag coefficients exactly through binomial coefficients (`θ = T θ'`).

use faer::Mat;
use faer::prelude::*;

use crate::dataset::Dataset;
use crate::model::{ModelOrders, PolyModel};
use crate::{Error, Result};

/// Columns whose distance from the span of the previous ones, relative to their own norm, is
/// below this are taken as dependent. Rounding leaves ~1e-13 at 10⁵ samples; a genuinely
/// exciting input leaves orders of magnitude more even for slow plants in the difference basis.
pub const RANK_TOLERANCE: f64 = 1e-9;

/// ARX by linear least squares: `F(q⁻¹) y = B(q⁻¹) u + e` with `F` of order `spec.nf()`.
///
/// Fast and unique, but biased when the noise is not white through `1/F` — which is why
/// [`crate::oe`] uses it only as a start.
///
/// # Errors
/// [`Error::TooFewSamples`] when there are fewer rows than `4 × parameters`;
/// [`Error::NotPersistentlyExciting`] when the regressors are rank deficient (e.g. a constant
/// input).
pub fn arx(data: &Dataset, spec: &ModelOrders) -> Result<PolyModel> {
    regress(data.y(), data.y(), data.u(), spec, Solver::Qr)
}

/// How [`regress`] solves its least-squares problem.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Solver {
    /// Householder QR with a rank check: robust, the first solve on user data.
    Qr,
    /// Normal equations by Cholesky on the unit-norm scaled difference basis (≈ 10× faster
    /// at 10⁴ rows; the basis keeps them well conditioned), falling back to QR if Cholesky
    /// fails. For repeated solves on data that already passed the QR rank check.
    Normal,
}

/// Least squares of `target[n]` on `−∇ʲ yreg[n−1]` (j < nf) and `∇ʲ ureg[n−nk]` (j < nb).
pub(crate) fn regress(
    target: &[f64],
    yreg: &[f64],
    ureg: &[f64],
    spec: &ModelOrders,
    solver: Solver,
) -> Result<PolyModel> {
    let len = target.len();
    let start = spec.max_lag();
    let p = spec.parameters();
    let rows = len.saturating_sub(start);
    if rows < 4 * p {
        return Err(Error::TooFewSamples {
            what: "the regression",
            needed: start + 4 * p,
            got: len,
        });
    }
    let mut a = Mat::<f64>::zeros(rows, p);
    fill_differences(yreg, 1, spec.nf(), start, -1.0, &mut a, 0);
    fill_differences(ureg, spec.nk(), spec.nb(), start, 1.0, &mut a, spec.nf());
    let mut rhs = Mat::<f64>::zeros(rows, 1);
    for r in 0..rows {
        rhs[(r, 0)] = target[start + r];
    }
    let theta = match solver {
        Solver::Qr => scaled_lstsq(a, rhs, spec.nf())?,
        Solver::Normal => match scaled_normal_equations(&a, &rhs) {
            Some(theta) => theta,
            None => scaled_lstsq(a, rhs, spec.nf())?,
        },
    };
    Ok(PolyModel {
        spec: *spec,
        f: from_difference_basis(&theta[..spec.nf()]),
        b: from_difference_basis(&theta[spec.nf()..]),
    })
}

/// Writes `sign · ∇ʲ x[n − lag]` for `j < count`, rows `n = start..`, into columns
/// `col0..col0+count` of `a`.
pub(crate) fn fill_differences(
    x: &[f64],
    lag: usize,
    count: usize,
    start: usize,
    sign: f64,
    a: &mut Mat<f64>,
    col0: usize,
) {
    let len = x.len();
    // d[n] = ∇ʲ x[n − lag], valid for n ≥ lag + j; rows start at n = start ≥ lag + count − 1.
    let mut d: Vec<f64> = (0..len)
        .map(|n| if n >= lag { x[n - lag] } else { 0.0 })
        .collect();
    for j in 0..count {
        for (r, n) in (start..len).enumerate() {
            a[(r, col0 + j)] = sign * d[n];
        }
        if j + 1 < count {
            for n in (1..len).rev() {
                d[n] -= d[n - 1];
            }
        }
    }
}

/// Least squares with every column scaled to unit norm, a rank check on `R`, and the scaling
/// undone. `nf` only labels the error (the model order).
pub(crate) fn scaled_lstsq(mut a: Mat<f64>, rhs: Mat<f64>, nf: usize) -> Result<Vec<f64>> {
    let p = a.ncols();
    let mut scale = vec![0.0; p];
    for (j, s) in scale.iter_mut().enumerate() {
        let norm = a.col(j).norm_l2();
        if !norm.is_finite() {
            return Err(Error::Numerical {
                what: "regressor matrix",
            });
        }
        *s = norm;
        if norm > 0.0 {
            for i in 0..a.nrows() {
                a[(i, j)] /= norm;
            }
        }
    }
    let qr = a.qr();
    let r = qr.thin_R();
    let rank = (0..p)
        .filter(|&i| scale[i] > 0.0 && r[(i, i)].abs() > RANK_TOLERANCE)
        .count();
    if rank < p {
        return Err(Error::NotPersistentlyExciting {
            order: nf,
            rank,
            columns: p,
        });
    }
    let x = qr.solve_lstsq(&rhs);
    let theta: Vec<f64> = (0..p).map(|j| x[(j, 0)] / scale[j]).collect();
    if theta.iter().any(|t| !t.is_finite()) {
        return Err(Error::Numerical {
            what: "least squares",
        });
    }
    Ok(theta)
}

/// Least squares through the normal equations of the column-scaled matrix; `None` when the
/// Cholesky factorisation fails or the result is not finite.
fn scaled_normal_equations(a: &Mat<f64>, rhs: &Mat<f64>) -> Option<Vec<f64>> {
    let p = a.ncols();
    let scale: Vec<f64> = (0..p).map(|j| a.col(j).norm_l2()).collect();
    if scale.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return None;
    }
    let ata = a.transpose() * a;
    let atb = a.transpose() * rhs;
    let gram = nalgebra::DMatrix::from_fn(p, p, |i, j| ata[(i, j)] / (scale[i] * scale[j]));
    let g = nalgebra::DVector::from_fn(p, |i, _| atb[(i, 0)] / scale[i]);
    let x = gram.cholesky()?.solve(&g);
    let theta: Vec<f64> = (0..p).map(|j| x[j] / scale[j]).collect();
    theta.iter().all(|t| t.is_finite()).then_some(theta)
}

/// Lag coefficients from difference-basis ones: `∇ʲ x[m] = Σᵢ (−1)ⁱ C(j, i) x[m − i]`.
pub(crate) fn from_difference_basis(theta_d: &[f64]) -> Vec<f64> {
    let n = theta_d.len();
    let mut out = vec![0.0; n];
    for (j, &t) in theta_d.iter().enumerate() {
        let mut c = 1.0; // C(j, i), built incrementally
        for (i, o) in out.iter_mut().enumerate().take(j + 1) {
            let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
            *o += sign * c * t;
            c = c * (j - i) as f64 / (i + 1) as f64;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn difference_basis_maps_back_exactly() {
        // ∇² x[m] = x[m] − 2 x[m−1] + x[m−2]
        assert_eq!(
            from_difference_basis(&[0.0, 0.0, 1.0]),
            vec![1.0, -2.0, 1.0]
        );
        assert_eq!(from_difference_basis(&[1.0, 1.0]), vec![2.0, -1.0]);
    }

    fn noiseless(spec: &ModelOrders, b: &[f64], f: &[f64], n: usize) -> Dataset {
        let model = PolyModel {
            spec: *spec,
            b: b.to_vec(),
            f: f.to_vec(),
        };
        let h = model.to_tf(1.0).unwrap();
        // A square wave with a few periods plus a slow ramp: rich enough for order 2.
        let u: Vec<f64> = (0..n)
            .map(|k| if (k / 7) % 2 == 0 { 1.0 } else { -1.0 } + 0.001 * k as f64)
            .collect();
        let y = h.forced_response(&u).unwrap();
        Dataset::new(u, y, 1.0).unwrap()
    }

    #[test]
    fn recovers_a_noiseless_system() {
        let spec = ModelOrders::new(2).unwrap();
        let data = noiseless(&spec, &[0.5, 0.3], &[-1.5, 0.7], 400);
        let m = arx(&data, &spec).unwrap();
        for (a, b) in m.b.iter().zip([0.5, 0.3]) {
            assert_relative_eq!(*a, b, max_relative = 1e-9);
        }
        for (a, b) in m.f.iter().zip([-1.5, 0.7]) {
            assert_relative_eq!(*a, b, max_relative = 1e-9);
        }
    }

    #[test]
    fn constant_input_is_not_exciting() {
        let spec = ModelOrders::new(2).unwrap();
        let u = vec![1.0; 200];
        let y: Vec<f64> = (0..200).map(|k| 1.0 - 0.9_f64.powi(k)).collect();
        let data = Dataset::new(u, y, 1.0).unwrap();
        assert!(matches!(
            arx(&data, &spec),
            Err(Error::NotPersistentlyExciting { order: 2, .. })
        ));
    }

    #[test]
    fn a_single_sine_cannot_identify_order_four() {
        // A sinusoid obeys a 2nd-order recurrence: its lags span only two dimensions.
        let truth =
            ipmc_plant::TransferFunction::new(vec![0.1, 0.05], vec![1.0, -1.2, 0.5], 1e-3).unwrap();
        let u: Vec<f64> = (0..2000).map(|k| (0.05 * k as f64).sin()).collect();
        let y = truth.forced_response(&u).unwrap();
        let data = Dataset::new(u, y, 1e-3).unwrap();
        assert!(matches!(
            arx(&data, &ModelOrders::new(4).unwrap()),
            Err(Error::NotPersistentlyExciting { order: 4, .. })
        ));
        // …while order 1 (two parameters) is fine.
        assert!(arx(&data, &ModelOrders::new(1).unwrap()).is_ok());
    }

    #[test]
    fn too_few_samples() {
        let spec = ModelOrders::new(4).unwrap();
        let data = Dataset::new(vec![1.0; 20], vec![0.5; 20], 1.0).unwrap();
        assert!(matches!(
            arx(&data, &spec),
            Err(Error::TooFewSamples { .. })
        ));
    }
}
