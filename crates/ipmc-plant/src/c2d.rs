//! Continuous-time transfer functions and their discretisation: [`ContinuousTf`],
//! [`Discretization`].

use std::f64::consts::PI;

use nalgebra::DMatrix;

use crate::InvalidParameter;
use crate::error::{check_finite, check_ts};
use crate::poly::{self, Complex64};
use crate::ss::StateSpace;
use crate::tf::TransferFunction;
use crate::{Error, Result};

/// How a continuous model is turned into a discrete one.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Discretization {
    /// Zero-order hold: exact for piecewise-constant inputs (matrix exponential of the
    /// augmented `[[A, B], [0, 0]]·ts`). The right choice for a plant driven by a DAC.
    #[default]
    ZeroOrderHold,
    /// Tustin (bilinear) `s = (2/ts)(z − 1)/(z + 1)`; with `prewarp_hz` the frequency
    /// response matches exactly at that frequency instead of at 0 Hz only.
    Tustin {
        /// Frequency in Hz at which the response is matched, below the Nyquist frequency.
        prewarp_hz: Option<f64>,
    },
    /// Matched pole-zero: each finite pole and zero `s_i` maps to `z_i = e^{s_i ts}`, the
    /// gain matches at DC. Roots at `s = 0` are kept as `(z − 1)/ts` factors and the gain is
    /// matched on the rest, so integrators and PI controllers discretise (python-control's
    /// `matched` divides by zero there and returns NaN). Zeros at infinity are not mapped
    /// to `z = −1`, as python-control does.
    Matched,
}

/// A continuous-time SISO transfer function `G(s) = num(s)/den(s)`, descending powers of `s`.
///
/// ```
/// use ipmc_plant::{ContinuousTf, Discretization};
/// // A first-order lag 1/(0.1 s + 1), sampled at 10 ms with a zero-order hold.
/// let g = ContinuousTf::new(vec![1.0], vec![0.1, 1.0])?;
/// let h = g.discretize(0.01, Discretization::ZeroOrderHold)?;
/// approx::assert_relative_eq!(h.den()[1], -(-0.1_f64).exp(), max_relative = 1e-12);
/// # Ok::<(), ipmc_plant::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ContinuousTf {
    num: Vec<f64>,
    den: Vec<f64>,
}

impl ContinuousTf {
    /// Builds `num(s)/den(s)`, normalised to a monic denominator.
    ///
    /// # Errors
    /// [`Error::Empty`], [`Error::NonFinite`], [`Error::ZeroLeadingDenominator`],
    /// [`Error::Improper`] (as [`TransferFunction::new`]).
    pub fn new(num: Vec<f64>, den: Vec<f64>) -> Result<Self> {
        // Reuse the discrete validation with a placeholder sample period.
        let tf = TransferFunction::new(num, den, 1.0)?;
        Ok(Self {
            num: tf.num().to_vec(),
            den: tf.den().to_vec(),
        })
    }

    /// From coefficients already known to be finite and proper with a non-zero leading
    /// denominator coefficient (built by this crate from validated parameters).
    pub(crate) fn from_validated(num: Vec<f64>, den: Vec<f64>) -> Self {
        let num = poly::trim_leading_zeros(&num);
        let den = poly::trim_leading_zeros(&den);
        let lead = den[0];
        Self {
            num: poly::scale(num, 1.0 / lead),
            den: poly::scale(den, 1.0 / lead),
        }
    }

    /// Numerator coefficients, descending powers of `s`.
    pub fn num(&self) -> &[f64] {
        &self.num
    }
    /// Monic denominator coefficients, descending powers of `s`.
    pub fn den(&self) -> &[f64] {
        &self.den
    }
    /// The order: the degree of the denominator.
    pub fn order(&self) -> usize {
        self.den.len() - 1
    }

    /// Poles (roots of the denominator), sorted by real then imaginary part.
    ///
    /// # Errors
    /// [`Error::Numerical`] if the eigenvalue solver fails.
    pub fn poles(&self) -> Result<Vec<Complex64>> {
        poly::roots(&self.den)
    }

    /// Finite zeros, sorted by real then imaginary part.
    ///
    /// # Errors
    /// [`Error::Numerical`] if the eigenvalue solver fails.
    pub fn zeros(&self) -> Result<Vec<Complex64>> {
        poly::roots(&self.num)
    }

    /// `G(0)`, or `None` with a pole at `s = 0`.
    pub fn dc_gain(&self) -> Option<f64> {
        let d = *self.den.last()?;
        if d == 0.0 {
            None
        } else {
            self.num.last().map(|n| n / d)
        }
    }

    /// `G(j 2π f)` at each frequency in Hz.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a negative or non-finite frequency;
    /// [`Error::PoleOnUnitCircle`] at a pole on the imaginary axis (the name is shared with
    /// the discrete case: the stability boundary).
    pub fn freq_response(&self, freqs_hz: &[f64]) -> Result<Vec<Complex64>> {
        freqs_hz
            .iter()
            .map(|&f| {
                InvalidParameter::check("frequency_hz", f, "a finite value >= 0", |f| f >= 0.0)?;
                let s = Complex64::new(0.0, 2.0 * PI * f);
                let d = poly::eval_complex(&self.den, s);
                let scale: f64 = self
                    .den
                    .iter()
                    .rev()
                    .enumerate()
                    .map(|(k, c)| c.abs() * s.norm().powi(k as i32))
                    .sum();
                if d.norm() <= 8.0 * f64::EPSILON * scale {
                    return Err(Error::PoleOnUnitCircle { frequency_hz: f });
                }
                Ok(poly::eval_complex(&self.num, s) / d)
            })
            .collect()
    }

    /// `self · other` in cascade.
    pub fn series(&self, other: &Self) -> Self {
        Self {
            num: poly::mul(&self.num, &other.num),
            den: poly::mul(&self.den, &other.den),
        }
    }

    /// The discrete model at sample period `ts_s`.
    ///
    /// # Errors
    /// [`Error::InvalidSamplePeriod`]; [`Error::InvalidParameter`] for a prewarp frequency
    /// that is not in (0, Nyquist); [`Error::Numerical`] if a matrix function fails.
    pub fn discretize(&self, ts_s: f64, method: Discretization) -> Result<TransferFunction> {
        check_ts(ts_s)?;
        match method {
            Discretization::ZeroOrderHold => self.zoh(ts_s),
            Discretization::Tustin { prewarp_hz } => self.tustin(ts_s, prewarp_hz),
            Discretization::Matched => self.matched(ts_s),
        }
    }

    fn zoh(&self, ts_s: f64) -> Result<TransferFunction> {
        let n = self.order();
        let b = poly::pad_to(&self.num, n + 1);
        let d = b[0];
        if n == 0 {
            return TransferFunction::new(vec![d], vec![1.0], ts_s);
        }
        // Controllable canonical form, then exp([[A, B], [0, 0]] ts) = [[Ad, Bd], [0, I]].
        let mut m = DMatrix::<f64>::zeros(n + 1, n + 1);
        for j in 0..n {
            m[(0, j)] = -self.den[j + 1] * ts_s;
        }
        for i in 1..n {
            m[(i, i - 1)] = ts_s;
        }
        m[(0, n)] = ts_s;
        let e = expm(&m)?;
        let ad = e.view((0, 0), (n, n)).into_owned();
        let bd = e.view((0, n), (n, 1)).column(0).into_owned();
        let c = nalgebra::RowDVector::from_iterator(n, (1..=n).map(|k| b[k] - d * self.den[k]));
        StateSpace::new(ad, bd, c, d, ts_s)?.to_tf()
    }

    fn tustin(&self, ts_s: f64, prewarp_hz: Option<f64>) -> Result<TransferFunction> {
        let c = match prewarp_hz {
            None => 2.0 / ts_s,
            Some(f) => {
                let nyquist = 0.5 / ts_s;
                InvalidParameter::check(
                    "prewarp_hz",
                    f,
                    "a frequency in (0, Nyquist = 0.5/ts_s)",
                    |f| f > 0.0 && f < nyquist,
                )?;
                let w = 2.0 * PI * f;
                w / (w * ts_s / 2.0).tan()
            }
        };
        let n = self.order();
        let substitute = |p: &[f64]| -> Vec<f64> {
            // Σ p_k s^(n−k) with s = c (z−1)/(z+1), times (z+1)^n.
            let p = poly::pad_to(p, n + 1);
            let mut out = vec![0.0; n + 1];
            for (k, &pk) in p.iter().enumerate() {
                let power = n - k;
                let mut term = vec![pk * c.powi(power as i32)];
                for _ in 0..power {
                    term = poly::mul(&term, &[1.0, -1.0]);
                }
                for _ in 0..k {
                    term = poly::mul(&term, &[1.0, 1.0]);
                }
                out = poly::add(&out, &term);
            }
            out
        };
        TransferFunction::new(substitute(&self.num), substitute(&self.den), ts_s)
    }

    fn matched(&self, ts_s: f64) -> Result<TransferFunction> {
        let map = |roots: Vec<Complex64>| -> (Vec<Complex64>, usize) {
            let at_origin = roots.iter().filter(|r| r.norm() == 0.0).count();
            let mapped = roots
                .into_iter()
                .filter(|r| r.norm() != 0.0)
                .collect::<Vec<_>>();
            (mapped, at_origin)
        };
        let num_is_zero = self.num.iter().all(|&c| c == 0.0);
        if num_is_zero {
            return TransferFunction::new(vec![0.0], vec![1.0], ts_s);
        }
        let (sz, zeros_at_origin) = map(self.zeros()?);
        let (sp, poles_at_origin) = map(self.poles()?);
        // The continuous model without its s = 0 roots: k Π(s − z_i) / Π(s − p_i).
        let k = self.num[0];
        let rest_dc = k * sz.iter().fold(Complex64::new(1.0, 0.0), |a, z| a * -z)
            / sp.iter().fold(Complex64::new(1.0, 0.0), |a, p| a * -p);
        let zz: Vec<Complex64> = sz.iter().map(|z| (z * ts_s).exp()).collect();
        let zp: Vec<Complex64> = sp.iter().map(|p| (p * ts_s).exp()).collect();
        let num_rest = poly::from_roots(&zz);
        let den_rest = poly::from_roots(&zp);
        let disc_dc = poly::eval(&num_rest, 1.0) / poly::eval(&den_rest, 1.0);
        if !(disc_dc.is_finite() && disc_dc != 0.0) {
            return Err(Error::Numerical {
                what: "matched pole-zero gain",
            });
        }
        let gain = rest_dc.re / disc_dc;
        // s ≈ (z − 1)/ts at low frequency: roots at the origin become (z − 1)/ts factors.
        let mut num = poly::scale(&num_rest, gain);
        for _ in 0..zeros_at_origin {
            num = poly::mul(&num, &[1.0 / ts_s, -1.0 / ts_s]);
        }
        let mut den = den_rest;
        for _ in 0..poles_at_origin {
            den = poly::mul(&den, &[1.0 / ts_s, -1.0 / ts_s]);
        }
        TransferFunction::new(num, den, ts_s)
    }
}

/// The matrix exponential by balancing, scaling and squaring with a degree-13 Padé
/// approximant (nalgebra's implementation of Higham 2005), refusing non-finite results.
pub(crate) fn expm(m: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    check_finite("matrix", m.as_slice())?;
    let mut balanced = m.clone();
    let d = poly::balance(&mut balanced);
    let mut e = balanced.exp();
    // Undo the diagonal similarity D⁻¹ M D: exp(M) = D exp(D⁻¹ M D) D⁻¹.
    let n = e.nrows();
    for i in 0..n {
        for j in 0..n {
            e[(i, j)] *= d[i] / d[j];
        }
    }
    if e.iter().any(|v| !v.is_finite()) {
        return Err(Error::Numerical {
            what: "matrix exponential",
        });
    }
    Ok(e)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn zoh_of_a_lag_is_exact() {
        let tau = 0.3;
        let g = ContinuousTf::new(vec![2.0], vec![tau, 1.0]).unwrap();
        let h = g.discretize(0.05, Discretization::ZeroOrderHold).unwrap();
        let a = (-0.05 / tau).exp();
        assert_relative_eq!(h.den()[1], -a, max_relative = 1e-13);
        assert_relative_eq!(h.num()[0], 2.0 * (1.0 - a), max_relative = 1e-12);
    }

    #[test]
    fn tustin_prewarp_matches_at_the_prewarp_frequency() {
        let g = ContinuousTf::new(vec![1.0], vec![1.0, 2.0, 100.0]).unwrap();
        let f = 2.0;
        let h = g
            .discretize(
                0.01,
                Discretization::Tustin {
                    prewarp_hz: Some(f),
                },
            )
            .unwrap();
        let hd = h.freq_response_at(f).unwrap();
        let hc = g.freq_response(&[f]).unwrap()[0];
        assert!((hd - hc).norm() <= 1e-12 * hc.norm());
        assert!(matches!(
            g.discretize(
                0.01,
                Discretization::Tustin {
                    prewarp_hz: Some(50.0)
                }
            ),
            Err(Error::InvalidParameter(crate::InvalidParameter {
                name: "prewarp_hz",
                ..
            }))
        ));
    }

    #[test]
    fn matched_handles_a_pi_controller() {
        // PI: (2 s + 5)/s has a pole at the origin.
        let g = ContinuousTf::new(vec![2.0, 5.0], vec![1.0, 0.0]).unwrap();
        let ts = 1e-3;
        let h = g.discretize(ts, Discretization::Matched).unwrap();
        assert!(h.num().iter().chain(h.den()).all(|c| c.is_finite()));
        let p = h.poles().unwrap();
        assert_relative_eq!(p[0].re, 1.0, max_relative = 1e-14);
        let z = h.zeros().unwrap();
        assert_relative_eq!(z[0].re, (-2.5 * ts).exp(), max_relative = 1e-12);
        // At low frequency the discrete controller follows the continuous one.
        let f = 0.05;
        let hd = h.freq_response_at(f).unwrap();
        let hc = g.freq_response(&[f]).unwrap()[0];
        assert!((hd - hc).norm() <= 1e-2 * hc.norm());
    }

    #[test]
    fn rejects_bad_sample_period() {
        let g = ContinuousTf::new(vec![1.0], vec![1.0, 1.0]).unwrap();
        for m in [
            Discretization::ZeroOrderHold,
            Discretization::Matched,
            Discretization::Tustin { prewarp_hz: None },
        ] {
            assert!(matches!(
                g.discretize(-1.0, m),
                Err(Error::InvalidSamplePeriod { .. })
            ));
        }
        assert!(ContinuousTf::new(vec![1.0, 0.0, 0.0], vec![1.0, 1.0]).is_err());
        assert!(g.freq_response(&[-1.0]).is_err());
        let integrator = ContinuousTf::new(vec![1.0], vec![1.0, 0.0]).unwrap();
        assert!(matches!(
            integrator.freq_response(&[0.0]),
            Err(Error::PoleOnUnitCircle { .. })
        ));
    }
}
