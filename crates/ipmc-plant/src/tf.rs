//! Discrete-time transfer functions: [`TransferFunction`].

use std::f64::consts::PI;

use crate::InvalidParameter;
use crate::error::{check_finite, check_ts};
use crate::poly::{self, Complex64};
use crate::sim::Filter;
use crate::ss::StateSpace;
use crate::{Error, Result};

/// Sign of the feedback path in [`TransferFunction::feedback`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FeedbackSign {
    /// `G / (1 + G H)`: the usual negative feedback.
    #[default]
    Negative,
    /// `G / (1 − G H)`.
    Positive,
}

/// A discrete-time SISO transfer function `H(z) = num(z) / den(z)` with sample period `ts_s`.
///
/// Coefficients are in descending powers of `z` (numpy/scipy/python-control convention).
/// Construction validates the data and normalises the denominator to be monic; leading zeros
/// of the numerator are dropped. The system is proper (causal) by construction.
///
/// ```
/// use ipmc_plant::TransferFunction;
/// // The paper's eq. (2), at our assumed 1 ms sample period.
/// let h = TransferFunction::new(vec![5.25005e-5, -5.250045e-5], vec![1.0, -1.99125, 0.99125], 1e-3)?;
/// assert_eq!(h.order(), 2);
/// assert!(h.dc_gain().is_none()); // a pole at z = 1
/// let y = h.step_response(1000);
/// assert!(y[999] > 0.0);
/// # Ok::<(), ipmc_plant::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct TransferFunction {
    num: Vec<f64>,
    den: Vec<f64>,
    ts_s: f64,
}

impl TransferFunction {
    /// Builds `num(z)/den(z)` sampled every `ts_s` seconds.
    ///
    /// # Errors
    /// [`Error::Empty`] for an empty list, [`Error::NonFinite`] for a NaN/inf coefficient,
    /// [`Error::ZeroLeadingDenominator`], [`Error::Improper`] when the numerator degree is
    /// higher, [`Error::InvalidSamplePeriod`] unless `ts_s` is finite and > 0.
    pub fn new(num: Vec<f64>, den: Vec<f64>, ts_s: f64) -> Result<Self> {
        if num.is_empty() {
            return Err(Error::Empty { what: "numerator" });
        }
        if den.is_empty() {
            return Err(Error::Empty {
                what: "denominator",
            });
        }
        check_finite("numerator", &num)?;
        check_finite("denominator", &den)?;
        check_ts(ts_s)?;
        let lead = den[0];
        if lead == 0.0 {
            return Err(Error::ZeroLeadingDenominator);
        }
        let num = poly::trim_leading_zeros(&num);
        let (num_degree, den_degree) = (num.len() - 1, den.len() - 1);
        if num_degree > den_degree {
            return Err(Error::Improper {
                num_degree,
                den_degree,
            });
        }
        Ok(Self {
            num: poly::scale(num, 1.0 / lead),
            den: poly::scale(&den, 1.0 / lead),
            ts_s,
        })
    }

    /// Numerator coefficients, descending powers of `z`, without leading zeros.
    pub fn num(&self) -> &[f64] {
        &self.num
    }

    /// Monic denominator coefficients, descending powers of `z`.
    pub fn den(&self) -> &[f64] {
        &self.den
    }

    /// The numerator padded with leading zeros to the denominator's length (`b` of a
    /// difference equation `Σ a_k y[n−k] = Σ b_k u[n−k]`).
    pub fn num_padded(&self) -> Vec<f64> {
        poly::pad_to(&self.num, self.den.len())
    }

    /// This transfer function with its output multiplied by `factor`: how a plant identified in
    /// one unit (metres, volts of a sensor) is folded into the toolkit's unit for the tip (mm).
    ///
    /// ```
    /// use ipmc_plant::TransferFunction;
    /// let m_per_v = TransferFunction::new(vec![0.006], vec![1.0, -0.5], 1e-3)?;
    /// let mm_per_v = m_per_v.scaled(1000.0)?;
    /// approx::assert_relative_eq!(mm_per_v.dc_gain().unwrap(), 12.0, max_relative = 1e-12);
    /// # Ok::<(), ipmc_plant::Error>(())
    /// ```
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `factor` unless it is finite and non-zero.
    pub fn scaled(&self, factor: f64) -> Result<Self> {
        crate::InvalidParameter::check("factor", factor, "a finite, non-zero scale", |k| k != 0.0)?;
        Ok(Self {
            num: poly::scale(&self.num, factor),
            den: self.den.clone(),
            ts_s: self.ts_s,
        })
    }

    /// Sample period in seconds.
    pub fn ts_s(&self) -> f64 {
        self.ts_s
    }

    /// The order: the degree of the denominator.
    pub fn order(&self) -> usize {
        self.den.len() - 1
    }

    /// Relative degree: denominator degree minus numerator degree (the input-output delay in
    /// samples). A zero numerator counts as strictly proper.
    pub fn relative_degree(&self) -> usize {
        if self.num.iter().all(|&c| c == 0.0) {
            return self.order().max(1);
        }
        self.order() - (self.num.len() - 1)
    }

    /// True when `y[n]` depends on `u[0..n-1]` only (relative degree ≥ 1).
    pub fn is_strictly_proper(&self) -> bool {
        self.relative_degree() >= 1
    }

    /// Poles: the roots of the denominator, sorted by real then imaginary part.
    ///
    /// # Errors
    /// [`Error::Numerical`] if the eigenvalue solver fails.
    pub fn poles(&self) -> Result<Vec<Complex64>> {
        poly::roots(&self.den)
    }

    /// Zeros: the finite roots of the numerator, sorted by real then imaginary part.
    ///
    /// # Errors
    /// [`Error::Numerical`] if the eigenvalue solver fails.
    pub fn zeros(&self) -> Result<Vec<Complex64>> {
        poly::roots(&self.num)
    }

    /// The steady-state gain `H(1)`, or `None` when a pole lies at `z = 1` (to within
    /// rounding of the denominator's coefficients), where the gain is unbounded.
    pub fn dc_gain(&self) -> Option<f64> {
        let d = poly::eval(&self.den, 1.0);
        if self.den_vanishes(d.abs()) {
            None
        } else {
            Some(poly::eval(&self.num, 1.0) / d)
        }
    }

    /// True when `|den(z)|` on the unit circle is at the rounding level of the denominator's
    /// coefficients: a pole lies there, to within what the coefficients can say.
    fn den_vanishes(&self, den_magnitude: f64) -> bool {
        let scale: f64 = self.den.iter().map(|c| c.abs()).sum();
        den_magnitude <= 8.0 * f64::EPSILON * scale
    }

    /// True when every pole lies strictly inside the unit circle.
    ///
    /// # Errors
    /// [`Error::Numerical`] if the poles cannot be computed.
    pub fn is_stable(&self) -> Result<bool> {
        Ok(self.poles()?.iter().all(|p| p.norm() < 1.0))
    }

    /// `H(e^{j 2π f ts})` at one frequency in Hz.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a negative or non-finite frequency;
    /// [`Error::PoleOnUnitCircle`] where the response is unbounded (e.g. 0 Hz for eq. (2)).
    pub fn freq_response_at(&self, frequency_hz: f64) -> Result<Complex64> {
        InvalidParameter::check("frequency_hz", frequency_hz, "a finite value >= 0", |f| {
            f >= 0.0
        })?;
        let z = Complex64::from_polar(1.0, 2.0 * PI * frequency_hz * self.ts_s);
        let d = poly::eval_complex(&self.den, z);
        if self.den_vanishes(d.norm()) {
            return Err(Error::PoleOnUnitCircle { frequency_hz });
        }
        Ok(poly::eval_complex(&self.num, z) / d)
    }

    /// The frequency response at each frequency in Hz (see [`Self::freq_response_at`]).
    ///
    /// # Errors
    /// As [`Self::freq_response_at`], for the first bad frequency.
    pub fn freq_response(&self, freqs_hz: &[f64]) -> Result<Vec<Complex64>> {
        freqs_hz.iter().map(|&f| self.freq_response_at(f)).collect()
    }

    /// A per-sample simulator of this system, at rest (see [`crate::DiscreteSystem`]).
    pub fn simulator(&self) -> Filter {
        Filter::new(&self.num_padded(), &self.den)
    }

    /// A simulator of concrete type [`FixedFilter<N>`](crate::FixedFilter) for a system of
    /// order exactly `N` (at least 1): no run-time dispatch per sample.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] when the order is not `N`.
    pub fn fixed_simulator<const N: usize>(&self) -> Result<crate::FixedFilter<N>> {
        if N == 0 || self.order() != N {
            return Err(Error::DimensionMismatch {
                what: "FixedFilter order",
                expected: self.order(),
                got: N,
            });
        }
        Ok(crate::FixedFilter::new(&self.num_padded(), &self.den))
    }

    /// The response to `u` from rest: `y[n]` for each `u[n]`.
    ///
    /// # Errors
    /// [`Error::Empty`] for an empty input; [`Error::NonFinite`] naming the first NaN or
    /// infinite sample.
    pub fn forced_response(&self, u: &[f64]) -> Result<Vec<f64>> {
        if u.is_empty() {
            return Err(Error::Empty {
                what: "input signal",
            });
        }
        check_finite("input signal", u)?;
        let mut y = vec![0.0; u.len()];
        crate::DiscreteSystem::simulate_into(&mut self.simulator(), u, &mut y);
        Ok(y)
    }

    /// The first `n` samples of the response to a unit step applied at sample 0.
    pub fn step_response(&self, n: usize) -> Vec<f64> {
        let mut f = self.simulator();
        (0..n)
            .map(|_| crate::DiscreteSystem::step(&mut f, 1.0))
            .collect()
    }

    /// The first `n` samples of the unit-pulse response `h[n]` (input 1 at sample 0, then 0).
    ///
    /// python-control's `impulse_response` uses a pulse of height `1/ts` (unit area) instead:
    /// its values are these divided by `ts_s`.
    pub fn impulse_response(&self, n: usize) -> Vec<f64> {
        let mut f = self.simulator();
        (0..n)
            .map(|k| crate::DiscreteSystem::step(&mut f, if k == 0 { 1.0 } else { 0.0 }))
            .collect()
    }

    fn same_ts(&self, other: &Self) -> Result<()> {
        // Sample periods are user data: compare to rounding, not bit for bit.
        if (self.ts_s - other.ts_s).abs() <= 1e-12 * self.ts_s.max(other.ts_s) {
            Ok(())
        } else {
            Err(Error::SamplePeriodMismatch {
                left_s: self.ts_s,
                right_s: other.ts_s,
            })
        }
    }

    /// `self · other`: the two systems in cascade.
    ///
    /// # Errors
    /// [`Error::SamplePeriodMismatch`] when the sample periods differ.
    pub fn series(&self, other: &Self) -> Result<Self> {
        self.same_ts(other)?;
        Self::new(
            poly::mul(&self.num, &other.num),
            poly::mul(&self.den, &other.den),
            self.ts_s,
        )
    }

    /// `self + other`: the two systems side by side, outputs summed.
    ///
    /// # Errors
    /// [`Error::SamplePeriodMismatch`] when the sample periods differ.
    pub fn parallel(&self, other: &Self) -> Result<Self> {
        self.same_ts(other)?;
        let num = poly::add(
            &poly::mul(&self.num, &other.den),
            &poly::mul(&other.num, &self.den),
        );
        Self::new(num, poly::mul(&self.den, &other.den), self.ts_s)
    }

    /// The closed loop with `self` forward and `feedback` in the return path:
    /// `G / (1 ± G H)`.
    ///
    /// # Errors
    /// [`Error::SamplePeriodMismatch`]; [`Error::ZeroLeadingDenominator`] when the loop is
    /// algebraic with `1 ± G(∞)H(∞) = 0` (no causal closed loop exists).
    pub fn feedback(&self, feedback: &Self, sign: FeedbackSign) -> Result<Self> {
        self.same_ts(feedback)?;
        let s = match sign {
            FeedbackSign::Negative => 1.0,
            FeedbackSign::Positive => -1.0,
        };
        let num = poly::mul(&self.num, &feedback.den);
        let den = poly::add(
            &poly::mul(&self.den, &feedback.den),
            &poly::scale(&poly::mul(&self.num, &feedback.num), s),
        );
        Self::new(num, den, self.ts_s)
    }

    /// Removes each pole-zero pair closer than `tolerance` (distance in the z-plane) and
    /// returns the simplified system with the same leading numerator coefficient (the
    /// high-frequency gain convention of `minreal`).
    ///
    /// Pairs are taken greedily, closest first. A real pole cancels only a real zero and a
    /// complex pair only a complex pair, so the result has real coefficients.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a negative or non-finite tolerance;
    /// [`Error::Numerical`] if the roots cannot be computed.
    pub fn cancel_pole_zero(&self, tolerance: f64) -> Result<Self> {
        InvalidParameter::check("tolerance", tolerance, "a finite value >= 0", |t| t >= 0.0)?;
        let mut poles = self.poles()?;
        let mut zeros = self.zeros()?;
        loop {
            // Real roots cancel real roots; a complex root cancels only a complex one, and
            // then both conjugates go, so the polynomials stay real.
            let mut best: Option<(usize, usize, f64)> = None;
            for (i, p) in poles.iter().enumerate() {
                for (j, z) in zeros.iter().enumerate() {
                    let d = (p - z).norm();
                    let same_kind = (p.im == 0.0) == (z.im == 0.0) && p.im >= 0.0 && z.im >= 0.0;
                    if same_kind && d <= tolerance && best.is_none_or(|(_, _, bd)| d < bd) {
                        best = Some((i, j, d));
                    }
                }
            }
            let Some((i, j, _)) = best else { break };
            let (p, z) = (poles.remove(i), zeros.remove(j));
            if p.im != 0.0 {
                // Roots are exactly conjugate-symmetric (see `poly::roots`).
                if let Some(k) = poles.iter().position(|&q| q == p.conj()) {
                    poles.remove(k);
                }
                if let Some(k) = zeros.iter().position(|&q| q == z.conj()) {
                    zeros.remove(k);
                }
            }
        }
        let gain = self.num[0];
        let num = if self.num.iter().all(|&c| c == 0.0) {
            vec![0.0]
        } else {
            poly::scale(&poly::from_roots(&zeros), gain)
        };
        Self::new(num, poly::from_roots(&poles), self.ts_s)
    }

    /// The controllable canonical state-space realisation.
    pub fn to_state_space(&self) -> StateSpace {
        StateSpace::from_tf(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn tf(num: &[f64], den: &[f64]) -> TransferFunction {
        TransferFunction::new(num.to_vec(), den.to_vec(), 0.01).unwrap()
    }

    #[test]
    fn scaling_the_output_scales_the_response_and_refuses_a_degenerate_factor() {
        let h = tf(&[0.5, 0.2], &[1.0, -0.7, 0.1]);
        let k = h.scaled(-250.0).unwrap();
        assert_eq!(k.den(), h.den());
        for (a, b) in k.step_response(40).iter().zip(h.step_response(40)) {
            assert_relative_eq!(*a, -250.0 * b, max_relative = 1e-12);
        }
        for bad in [0.0, f64::NAN, f64::INFINITY] {
            let err = h.scaled(bad).unwrap_err();
            assert!(
                matches!(&err, Error::InvalidParameter(p) if p.name == "factor"),
                "{err}"
            );
        }
    }

    #[test]
    fn rejects_bad_input() {
        let new = |n: &[f64], d: &[f64], ts| TransferFunction::new(n.to_vec(), d.to_vec(), ts);
        assert!(matches!(
            new(&[1.0, f64::NAN], &[1.0, 0.5], 0.1),
            Err(Error::NonFinite {
                what: "numerator",
                index: 1,
                ..
            })
        ));
        assert!(matches!(
            new(&[1.0], &[f64::INFINITY, 0.5], 0.1),
            Err(Error::NonFinite {
                what: "denominator",
                index: 0,
                ..
            })
        ));
        assert_eq!(
            new(&[1.0], &[0.0, 1.0], 0.1),
            Err(Error::ZeroLeadingDenominator)
        );
        assert_eq!(
            new(&[1.0, 2.0, 3.0], &[1.0, 0.5], 0.1),
            Err(Error::Improper {
                num_degree: 2,
                den_degree: 1
            })
        );
        assert_eq!(
            new(&[1.0], &[1.0, 0.5], 0.0),
            Err(Error::InvalidSamplePeriod { ts_s: 0.0 })
        );
        assert!(matches!(
            new(&[1.0], &[1.0], -1e-3),
            Err(Error::InvalidSamplePeriod { .. })
        ));
        assert!(matches!(
            new(&[1.0], &[1.0], f64::NAN),
            Err(Error::InvalidSamplePeriod { .. })
        ));
        assert_eq!(
            new(&[], &[1.0], 0.1),
            Err(Error::Empty { what: "numerator" })
        );
        assert_eq!(
            new(&[1.0], &[], 0.1),
            Err(Error::Empty {
                what: "denominator"
            })
        );
        // Leading numerator zeros are dropped, so this one is proper.
        assert_eq!(
            new(&[0.0, 0.0, 1.0], &[1.0, 0.5], 0.1).unwrap().num(),
            &[1.0]
        );
        let h = tf(&[1.0], &[1.0, -0.5]);
        assert!(matches!(
            h.freq_response(&[1.0, -2.0]),
            Err(Error::InvalidParameter(crate::InvalidParameter {
                name: "frequency_hz",
                value: -2.0,
                ..
            }))
        ));
        assert!(h.cancel_pole_zero(-1.0).is_err());
        let integrator = tf(&[1.0], &[1.0, -1.0]);
        assert_eq!(
            integrator.freq_response_at(0.0),
            Err(Error::PoleOnUnitCircle { frequency_hz: 0.0 })
        );
        assert!(integrator.freq_response_at(1.0).is_ok());
        let other = TransferFunction::new(vec![1.0], vec![1.0, -0.5], 0.02).unwrap();
        assert!(matches!(
            h.series(&other),
            Err(Error::SamplePeriodMismatch { .. })
        ));
    }

    #[test]
    fn forced_response_rejects_bad_signals() {
        let h = tf(&[1.0], &[1.0, -0.5]);
        assert_eq!(
            h.forced_response(&[]),
            Err(Error::Empty {
                what: "input signal"
            })
        );
        assert!(matches!(
            h.forced_response(&[0.0, 1.0, f64::NAN]),
            Err(Error::NonFinite {
                what: "input signal",
                index: 2,
                ..
            })
        ));
        assert_eq!(
            h.forced_response(&[1.0, 0.0, 0.0]).unwrap(),
            vec![0.0, 1.0, 0.5]
        );
    }

    #[test]
    fn fixed_simulator_matches_filter() {
        use crate::DiscreteSystem;
        let h = tf(&[0.3, 0.1], &[1.0, -1.2, 0.5]);
        assert!(h.fixed_simulator::<3>().is_err());
        let mut f = h.fixed_simulator::<2>().unwrap();
        let y: Vec<f64> = (0..50).map(|k| f.step((k % 7) as f64)).collect();
        let u: Vec<f64> = (0..50).map(|k| (k % 7) as f64).collect();
        assert_eq!(y, h.forced_response(&u).unwrap());
    }

    #[test]
    fn high_order_filter_equals_the_cascade() {
        use crate::DiscreteSystem;
        let g = tf(&[0.1, 0.05, 0.02], &[1.0, -1.5, 0.7, -0.1]);
        let h = tf(&[0.3, 0.0, 0.1], &[1.0, -0.9, 0.3, -0.02]);
        let gh = g.series(&h).unwrap();
        assert_eq!(gh.order(), 6);
        let (mut fg, mut fh, mut fgh) = (g.simulator(), h.simulator(), gh.simulator());
        for k in 0..200 {
            let u = ((k * 37) % 11) as f64 - 5.0;
            let cascade = fh.step(fg.step(u));
            assert_relative_eq!(fgh.step(u), cascade, epsilon = 1e-12, max_relative = 1e-10);
        }
        fgh.reset();
        assert_relative_eq!(fgh.output(), 0.0);
    }

    #[test]
    fn normalises_to_monic() {
        let h = tf(&[2.0, 4.0], &[2.0, -1.0]);
        assert_eq!(h.num(), &[1.0, 2.0]);
        assert_eq!(h.den(), &[1.0, -0.5]);
        assert!(!h.is_strictly_proper());
        assert_eq!(h.relative_degree(), 0);
    }

    #[test]
    fn composition() {
        let g = tf(&[0.5], &[1.0, -0.5]);
        let k = tf(&[2.0], &[1.0]);
        let s = g.series(&k).unwrap();
        assert_relative_eq!(s.dc_gain().unwrap(), 2.0, max_relative = 1e-14);
        let p = g.parallel(&k).unwrap();
        assert_relative_eq!(p.dc_gain().unwrap(), 3.0, max_relative = 1e-14);
        // Unity negative feedback around g: 0.5/(z − 0.5 + 0.5) = 0.5/z.
        let cl = g
            .feedback(&tf(&[1.0], &[1.0]), FeedbackSign::Negative)
            .unwrap();
        assert_eq!(cl.den(), &[1.0, 0.0]);
        assert_relative_eq!(cl.dc_gain().unwrap(), 0.5, max_relative = 1e-14);
        let pos = g
            .feedback(&tf(&[0.5], &[1.0]), FeedbackSign::Positive)
            .unwrap();
        assert_relative_eq!(pos.den()[1], -0.75, max_relative = 1e-14);
        // Step response of the series system equals that of g scaled by 2.
        for (a, b) in s.step_response(20).iter().zip(g.step_response(20)) {
            assert_relative_eq!(*a, 2.0 * b, max_relative = 1e-14);
        }
    }

    #[test]
    fn paper_model_cancels_to_first_order() {
        let h = crate::model::paper_model(1e-3).unwrap();
        assert!(h.dc_gain().is_none());
        let reduced = h.cancel_pole_zero(1e-5).unwrap();
        assert_eq!(reduced.order(), 1);
        assert_relative_eq!(reduced.den()[1], -0.99125, max_relative = 1e-12);
        assert_relative_eq!(
            reduced.dc_gain().unwrap(),
            5.25005e-5 / 0.00875,
            max_relative = 1e-9
        );
        // Nothing cancels with a tiny tolerance.
        assert_eq!(h.cancel_pole_zero(1e-9).unwrap().order(), 2);
    }

    #[test]
    fn cancels_complex_pairs() {
        // (z² − z + 0.5)(z − 0.2) over (z² − z + 0.5)(z − 0.9)(z − 0.1)
        let pair = [1.0, -1.0, 0.5];
        let num = crate::poly::mul(&pair, &[1.0, -0.2]);
        let den = crate::poly::mul(&crate::poly::mul(&pair, &[1.0, -0.9]), &[1.0, -0.1]);
        let h = tf(&num, &den).cancel_pole_zero(1e-8).unwrap();
        assert_eq!(h.order(), 2);
        assert_eq!(h.num().len(), 2);
        assert_relative_eq!(
            h.dc_gain().unwrap(),
            0.8 / (0.1 * 0.9),
            max_relative = 1e-12
        );
    }

    #[test]
    fn stability_and_pulse() {
        assert!(tf(&[1.0], &[1.0, -0.5]).is_stable().unwrap());
        assert!(!tf(&[1.0], &[1.0, -1.5]).is_stable().unwrap());
        let h = tf(&[1.0], &[1.0, -0.5]).impulse_response(4);
        assert_eq!(h, vec![0.0, 1.0, 0.5, 0.25]);
    }
}
