//! Discrete-time state space: [`StateSpace`].

use nalgebra::{DMatrix, DVector, RowDVector};

use crate::error::{check_finite, check_ts};
use crate::poly::{self, Complex64};
use crate::sim::DiscreteSystem;
use crate::tf::TransferFunction;
use crate::{Error, Result};

/// A discrete-time SISO state-space model `x[n+1] = A x[n] + B u[n]`, `y[n] = C x[n] + D u[n]`
/// with sample period `ts_s`.
///
/// ```
/// use ipmc_plant::{StateSpace, TransferFunction};
/// let h = TransferFunction::new(vec![0.5], vec![1.0, -0.5], 0.01)?;
/// let ss = h.to_state_space();
/// let back = ss.to_tf()?;
/// approx::assert_relative_eq!(back.den()[1], -0.5, max_relative = 1e-12);
/// # Ok::<(), ipmc_plant::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    a: DMatrix<f64>,
    b: DVector<f64>,
    c: RowDVector<f64>,
    d: f64,
    ts_s: f64,
}

impl StateSpace {
    /// Builds the model from its matrices.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] unless `A` is n×n, `B` n×1 and `C` 1×n;
    /// [`Error::NonFinite`]; [`Error::InvalidSamplePeriod`].
    pub fn new(
        a: DMatrix<f64>,
        b: DVector<f64>,
        c: RowDVector<f64>,
        d: f64,
        ts_s: f64,
    ) -> Result<Self> {
        let n = a.nrows();
        if a.ncols() != n {
            return Err(Error::DimensionMismatch {
                what: "A (columns)",
                expected: n,
                got: a.ncols(),
            });
        }
        if n == 0 {
            return Err(Error::Empty { what: "A" });
        }
        if b.len() != n {
            return Err(Error::DimensionMismatch {
                what: "B (rows)",
                expected: n,
                got: b.len(),
            });
        }
        if c.len() != n {
            return Err(Error::DimensionMismatch {
                what: "C (columns)",
                expected: n,
                got: c.len(),
            });
        }
        check_finite("A", a.as_slice())?;
        check_finite("B", b.as_slice())?;
        check_finite("C", c.as_slice())?;
        check_finite("D", &[d])?;
        check_ts(ts_s)?;
        Ok(Self { a, b, c, d, ts_s })
    }

    /// The controllable canonical form of `tf` (exact; no rounding beyond the coefficients).
    pub fn from_tf(tf: &TransferFunction) -> Self {
        let den = tf.den();
        let b = tf.num_padded();
        let n = tf.order();
        let d = b[0];
        let mut a = DMatrix::zeros(n, n);
        for j in 0..n {
            a[(0, j)] = -den[j + 1];
        }
        for i in 1..n {
            a[(i, i - 1)] = 1.0;
        }
        let mut bv = DVector::zeros(n);
        if n > 0 {
            bv[0] = 1.0;
        }
        // y = Σ (b_{k} − b_0 a_{k}) x_k after removing the direct feedthrough.
        let c = RowDVector::from_iterator(n, (1..=n).map(|k| b[k] - d * den[k]));
        Self {
            a,
            b: bv,
            c,
            d,
            ts_s: tf.ts_s(),
        }
    }

    /// The transfer function `C (zI − A)⁻¹ B + D`.
    ///
    /// Denominator: the characteristic polynomial of `A` (from its eigenvalues). Numerator: the
    /// denominator convolved with the Markov parameters `h₀ = D`, `h_k = C A^{k−1} B`, i.e.
    /// `num_j = Σ_{i ≤ j} den_i h_{j−i}`. Unlike `det(zI − A + BC) − det(zI − A)` (scipy's
    /// `ss2tf`), this does not subtract two nearly equal polynomials, which matters for the
    /// small numerators of plants with poles next to `z = 1`.
    ///
    /// # Errors
    /// [`Error::Numerical`] if an eigenvalue computation fails.
    pub fn to_tf(&self) -> Result<TransferFunction> {
        let n = self.order();
        let den = char_poly(&self.a)?;
        let mut markov = Vec::with_capacity(n + 1);
        markov.push(self.d);
        let mut v = self.b.clone();
        for _ in 0..n {
            markov.push(row_dot(&self.c, &v));
            v = &self.a * v;
        }
        let num: Vec<f64> = (0..=n)
            .map(|j| (0..=j).map(|i| den[i] * markov[j - i]).sum())
            .collect();
        TransferFunction::new(num, den, self.ts_s)
    }

    /// The state matrix `A`.
    pub fn a(&self) -> &DMatrix<f64> {
        &self.a
    }
    /// The input matrix `B` (n×1).
    pub fn b(&self) -> &DVector<f64> {
        &self.b
    }
    /// The output matrix `C` (1×n).
    pub fn c(&self) -> &RowDVector<f64> {
        &self.c
    }
    /// The feedthrough `D`.
    pub fn d(&self) -> f64 {
        self.d
    }
    /// Sample period in seconds.
    pub fn ts_s(&self) -> f64 {
        self.ts_s
    }
    /// The number of states.
    pub fn order(&self) -> usize {
        self.a.nrows()
    }

    /// Eigenvalues of `A`, sorted by real then imaginary part.
    ///
    /// # Errors
    /// [`Error::Numerical`] if the eigenvalue solver fails.
    pub fn poles(&self) -> Result<Vec<Complex64>> {
        let mut p: Vec<Complex64> = self.a.complex_eigenvalues().iter().copied().collect();
        if p.iter().any(|z| !z.re.is_finite() || !z.im.is_finite()) {
            return Err(Error::Numerical {
                what: "eigenvalues",
            });
        }
        poly::sort_roots(&mut p);
        Ok(p)
    }

    /// Finite zeros (those of [`Self::to_tf`]), sorted by real then imaginary part.
    ///
    /// # Errors
    /// [`Error::Numerical`] if an eigenvalue computation fails.
    pub fn zeros(&self) -> Result<Vec<Complex64>> {
        self.to_tf()?.zeros()
    }

    /// The steady-state gain `C (I − A)⁻¹ B + D`, solved directly (no polynomial
    /// expansion), or `None` when `I − A` is singular (a pole at `z = 1`).
    pub fn dc_gain(&self) -> Option<f64> {
        let n = self.order();
        let m = DMatrix::<f64>::identity(n, n) - &self.a;
        // A pivot at rounding level relative to the matrix means a pole at z = 1.
        let scale = m.abs().max() * n as f64 * 8.0 * f64::EPSILON;
        let lu = m.lu();
        if lu.u().diagonal().iter().any(|p| p.abs() <= scale) {
            return None;
        }
        let x = lu.solve(&self.b)?;
        let g = row_dot(&self.c, &x) + self.d;
        g.is_finite().then_some(g)
    }

    /// True when every pole lies strictly inside the unit circle.
    ///
    /// # Errors
    /// [`Error::Numerical`] if the eigenvalue solver fails.
    pub fn is_stable(&self) -> Result<bool> {
        Ok(self.poles()?.iter().all(|p| p.norm() < 1.0))
    }

    /// The frequency response at each frequency in Hz, `C (zI − A)⁻¹ B + D` at
    /// `z = e^{j 2π f ts}`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a negative or non-finite frequency;
    /// [`Error::PoleOnUnitCircle`] where `zI − A` is exactly singular.
    pub fn freq_response(&self, freqs_hz: &[f64]) -> Result<Vec<Complex64>> {
        let n = self.order();
        let a = self.a.map(|v| Complex64::new(v, 0.0));
        let b = self.b.map(|v| Complex64::new(v, 0.0));
        freqs_hz
            .iter()
            .map(|&f| {
                crate::InvalidParameter::check("frequency_hz", f, "a finite value >= 0", |f| {
                    f >= 0.0
                })?;
                let z = Complex64::from_polar(1.0, 2.0 * std::f64::consts::PI * f * self.ts_s);
                let m = DMatrix::<Complex64>::identity(n, n) * z - &a;
                let x = m
                    .lu()
                    .solve(&b)
                    .ok_or(Error::PoleOnUnitCircle { frequency_hz: f })?;
                Ok(self
                    .c
                    .iter()
                    .zip(x.iter())
                    .map(|(c, x)| x * *c)
                    .sum::<Complex64>()
                    + self.d)
            })
            .collect()
    }

    /// A per-sample simulator of this model, at rest.
    pub fn simulator(&self) -> StateSpaceSimulator {
        StateSpaceSimulator {
            x: DVector::zeros(self.order()),
            next: DVector::zeros(self.order()),
            ss: self.clone(),
        }
    }
}

/// `c · x` for a row and a column of equal length, without a temporary matrix.
fn row_dot(c: &RowDVector<f64>, x: &DVector<f64>) -> f64 {
    c.iter().zip(x.iter()).map(|(c, x)| c * x).sum()
}

/// Characteristic polynomial `det(zI − M)` from the eigenvalues of `M`.
fn char_poly(m: &DMatrix<f64>) -> Result<Vec<f64>> {
    if m.nrows() == 0 {
        return Ok(vec![1.0]);
    }
    let mut balanced = m.clone();
    poly::balance(&mut balanced);
    let eig: Vec<Complex64> = balanced.complex_eigenvalues().iter().copied().collect();
    if eig.iter().any(|z| !z.re.is_finite() || !z.im.is_finite()) {
        return Err(Error::Numerical {
            what: "characteristic polynomial",
        });
    }
    Ok(poly::from_roots(&eig))
}

/// The per-sample simulator of a [`StateSpace`] model (no allocation per sample).
#[derive(Debug, Clone)]
pub struct StateSpaceSimulator {
    ss: StateSpace,
    x: DVector<f64>,
    next: DVector<f64>,
}

impl StateSpaceSimulator {
    /// The current state `x[n]`.
    pub fn state(&self) -> &DVector<f64> {
        &self.x
    }
}

impl DiscreteSystem for StateSpaceSimulator {
    fn step(&mut self, u: f64) -> f64 {
        let y = self.output() + self.ss.d * u;
        self.next.gemv(1.0, &self.ss.a, &self.x, 0.0);
        self.next.axpy(u, &self.ss.b, 1.0);
        std::mem::swap(&mut self.x, &mut self.next);
        y
    }

    fn output(&self) -> f64 {
        row_dot(&self.ss.c, &self.x)
    }

    fn reset(&mut self) {
        self.x.fill(0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn rejects_bad_matrices() {
        let a = DMatrix::from_row_slice(2, 2, &[0.5, 0.0, 0.0, 0.2]);
        let b = DVector::from_vec(vec![1.0, 1.0]);
        let c = RowDVector::from_vec(vec![1.0, 1.0]);
        assert!(matches!(
            StateSpace::new(a.clone(), DVector::from_vec(vec![1.0]), c.clone(), 0.0, 0.1),
            Err(Error::DimensionMismatch {
                what: "B (rows)",
                expected: 2,
                got: 1
            })
        ));
        let mut bad = a.clone();
        bad[(1, 1)] = f64::NAN;
        assert!(matches!(
            StateSpace::new(bad, b.clone(), c.clone(), 0.0, 0.1),
            Err(Error::NonFinite { what: "A", .. })
        ));
        assert!(matches!(
            StateSpace::new(a, b, c, 0.0, -1.0),
            Err(Error::InvalidSamplePeriod { .. })
        ));
    }

    #[test]
    fn gains_and_responses_agree_with_the_transfer_function() {
        let h = TransferFunction::new(vec![0.2, 0.1], vec![1.0, -1.2, 0.5], 0.01).unwrap();
        let ss = h.to_state_space();
        assert_relative_eq!(
            ss.dc_gain().unwrap(),
            h.dc_gain().unwrap(),
            max_relative = 1e-12
        );
        let f = [0.0, 1.0, 10.0, 49.0];
        for (a, b) in ss
            .freq_response(&f)
            .unwrap()
            .iter()
            .zip(h.freq_response(&f).unwrap())
        {
            assert!((a - b).norm() <= 1e-12 * b.norm());
        }
        assert!(ss.is_stable().unwrap());
        assert_relative_eq!(ss.zeros().unwrap()[0].re, -0.5, max_relative = 1e-12);
        // A pole at z = 1 has no DC gain.
        let integ = TransferFunction::new(vec![1.0], vec![1.0, -1.0], 0.01).unwrap();
        assert!(integ.to_state_space().dc_gain().is_none());
        let paper = crate::model::paper_model(1e-3).unwrap();
        assert!(paper.to_state_space().dc_gain().is_none());
    }
}
