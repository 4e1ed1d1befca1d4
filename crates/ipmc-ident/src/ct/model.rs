//! The continuous-time model: its denominator sections and [`CtModel`].

use ipmc_plant::{ContinuousTf, Discretization, InvalidParameter, TransferFunction, poly};

use super::propagate::Params;
use crate::{Error, Result};

/// The most poles accepted. Beyond it the derivatives of the cascade's output that the zeros
/// need (`A^m` rows), the ARX start's polynomial roots and the Jacobian's conditioning all
/// degrade, and no IPMC model needs more (the paper's has four).
pub const MAX_POLES: usize = 8;

/// One factor of the denominator, of unit DC gain.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub enum Section {
    /// `1/(τ s + 1)`.
    Real {
        /// The time constant τ (s), > 0.
        tau_s: f64,
    },
    /// `1/(s²/ωn² + 2ζ s/ωn + 1)`: a complex pair for `ζ < 1`, two real poles for `ζ ≥ 1`.
    Pair {
        /// The natural frequency ωn (rad/s), > 0.
        wn_rad_s: f64,
        /// The damping ratio ζ, > 0.
        zeta: f64,
    },
}

impl Section {
    /// The second-order section of two real poles with time constants `tau_a_s`, `tau_b_s`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a time constant that is not finite and > 0.
    pub fn from_real_poles(tau_a_s: f64, tau_b_s: f64) -> Result<Self> {
        InvalidParameter::check("tau_s", tau_a_s, "a time constant > 0", |t| t > 0.0)?;
        InvalidParameter::check("tau_s", tau_b_s, "a time constant > 0", |t| t > 0.0)?;
        let wn = 1.0 / (tau_a_s * tau_b_s).sqrt();
        Ok(Self::Pair {
            wn_rad_s: wn,
            zeta: 0.5 * (tau_a_s + tau_b_s) * wn,
        })
    }

    pub(super) fn order(&self) -> usize {
        match self {
            Self::Real { .. } => 1,
            Self::Pair { .. } => 2,
        }
    }

    /// The denominator factor, descending powers of `s`.
    pub(super) fn den(&self) -> Vec<f64> {
        match *self {
            Self::Real { tau_s } => vec![tau_s, 1.0],
            Self::Pair { wn_rad_s, zeta } => {
                vec![1.0 / (wn_rad_s * wn_rad_s), 2.0 * zeta / wn_rad_s, 1.0]
            }
        }
    }

    fn check(&self) -> Result<()> {
        match *self {
            Self::Real { tau_s } => {
                InvalidParameter::check("tau_s", tau_s, "a time constant > 0", |t| t > 0.0)?;
            }
            Self::Pair { wn_rad_s, zeta } => {
                InvalidParameter::check("wn_rad_s", wn_rad_s, "a frequency > 0", |w| w > 0.0)?;
                InvalidParameter::check("zeta", zeta, "a damping ratio > 0", |z| z > 0.0)?;
            }
        }
        Ok(())
    }
}

/// A continuous-time model `K Π(τz s + 1)/Π Dₖ(s) · e^(−s delay_s)` (see the module docs).
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct CtModel {
    pub(super) gain: f64,
    pub(super) sections: Vec<Section>,
    pub(super) zeros_tau_s: Vec<f64>,
    pub(super) delay_s: f64,
}

impl CtModel {
    /// A model from its DC gain, denominator sections, zero time constants and input delay.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming a non-finite gain or zero, a bad section parameter
    /// or a negative delay; [`Error::InvalidOrder`] for no section, more than [`MAX_POLES`]
    /// poles, or as many zeros as poles.
    pub fn new(
        gain: f64,
        sections: Vec<Section>,
        zeros_tau_s: Vec<f64>,
        delay_s: f64,
    ) -> Result<Self> {
        InvalidParameter::check("gain", gain, "a finite gain", |_| true)?;
        for s in &sections {
            s.check()?;
        }
        for &z in &zeros_tau_s {
            InvalidParameter::check("zero_tau_s", z, "a finite time constant", |_| true)?;
        }
        InvalidParameter::check("delay_s", delay_s, "a delay >= 0", |d| d >= 0.0)?;
        let n = sections.iter().map(Section::order).sum();
        check_orders(n, zeros_tau_s.len())?;
        Ok(Self {
            gain,
            sections,
            zeros_tau_s,
            delay_s,
        })
    }

    /// The DC gain K.
    pub fn gain(&self) -> f64 {
        self.gain
    }
    /// The denominator sections.
    pub fn sections(&self) -> &[Section] {
        &self.sections
    }
    /// The zeros' time constants `τz` (the zero is at `s = −1/τz`).
    pub fn zeros_tau_s(&self) -> &[f64] {
        &self.zeros_tau_s
    }
    /// The input delay (s).
    pub fn delay_s(&self) -> f64 {
        self.delay_s
    }
    /// The number of poles.
    pub fn n_poles(&self) -> usize {
        self.sections.iter().map(Section::order).sum()
    }

    /// The delay-free part as ipmc-plant's [`ContinuousTf`] (the delay is [`Self::delay_s`]).
    ///
    /// # Errors
    /// As [`ContinuousTf::new`] (coefficients that overflow).
    pub fn to_continuous_tf(&self) -> Result<ContinuousTf> {
        let mut num = vec![self.gain];
        for &z in &self.zeros_tau_s {
            num = poly::mul(&num, &[z, 1.0]);
        }
        let mut den = vec![1.0];
        for s in &self.sections {
            den = poly::mul(&den, &s.den());
        }
        Ok(ContinuousTf::new(num, den)?)
    }

    /// The model sampled every `ts_s` with a zero-order hold (ipmc-plant's
    /// [`ContinuousTf::discretize`]), the delay as whole samples `z^(−delay_s/ts_s)`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `delay_s` when it is not a whole number of samples
    /// (to 1e-6 of one); those of [`ContinuousTf::discretize`].
    pub fn to_discrete(&self, ts_s: f64) -> Result<TransferFunction> {
        let h = self
            .to_continuous_tf()?
            .discretize(ts_s, Discretization::ZeroOrderHold)?;
        let k = self.delay_s / ts_s;
        if (k - k.round()).abs() > 1e-6 || k > 1e6 {
            return Err(InvalidParameter::new(
                "delay_s",
                self.delay_s,
                "a whole number of samples at this ts_s",
            )
            .into());
        }
        if k.round() == 0.0 {
            return Ok(h);
        }
        let mut den = h.den().to_vec();
        den.extend(std::iter::repeat_n(0.0, k.round() as usize));
        Ok(TransferFunction::new(h.num().to_vec(), den, ts_s)?)
    }

    /// The response at times `t_s` (strictly increasing) to `u` held between them, from rest.
    ///
    /// # Errors
    /// [`Error::LengthMismatch`]; [`Error::NonFiniteSample`]; [`Error::NonUniformSampling`]
    /// for times that do not increase; [`Error::Numerical`] if the response overflows.
    pub fn simulate(&self, t_s: &[f64], u: &[f64]) -> Result<Vec<f64>> {
        if t_s.len() != u.len() {
            return Err(Error::LengthMismatch {
                u_len: u.len(),
                y_len: t_s.len(),
            });
        }
        crate::dataset::check_stamped(&[("t_s", t_s), ("u", u)])?;
        let p = Params {
            model: self.clone(),
            offset: 0.0,
            drift: 0.0,
        };
        let mut y = vec![0.0; t_s.len()];
        if t_s.is_empty() || !p.simulate(t_s, u, &mut y) {
            return if t_s.is_empty() {
                Ok(y)
            } else {
                Err(Error::Numerical {
                    what: "the continuous-time simulation (the response overflows)",
                })
            };
        }
        Ok(y)
    }
}

pub(super) fn check_orders(n_poles: usize, n_zeros: usize) -> Result<()> {
    if n_poles == 0 || n_poles > MAX_POLES {
        return Err(Error::InvalidOrder {
            name: "n_poles",
            value: n_poles,
            reason: "expected 1 ..= 8 (ct::MAX_POLES)",
        });
    }
    if n_zeros >= n_poles {
        return Err(Error::InvalidOrder {
            name: "n_zeros",
            value: n_zeros,
            reason: "expected fewer zeros than poles (n_zeros < n_poles: a strictly proper model)",
        });
    }
    Ok(())
}
