//! Models of the IPMC strip: the paper's eq. (2) ([`paper_model`]) and a grey-box family
//! ([`IpmcModel`]) in which holding a position needs an ever-growing voltage.
//!
//! # Units
//! The tip is in millimetres everywhere in the toolkit: controllers, bounds, loops and their
//! traces take and report mm, and no controller takes a scale. The paper's eq. (2) is printed
//! in metres (static gain ≈ 0.006 per volt) and its loop multiplies the output by α = 1000
//! ([`PAPER_ALPHA`]) "to scale it to the same order of magnitude as the amplitude of the input
//! voltage", i.e. to millimetres (6 mm/V). Here α is folded into the model instead:
//! [`paper_model_mm`] is eq. (2) in mm/V, and [`TransferFunction::scaled`] folds any
//! other plant's unit into mm. [`paper_model`] keeps the printed coefficients (metres), for
//! identification against them. The grey-box family is in mm by default (`gain` = 6 mm/V).

use std::f64::consts::PI;

use crate::InvalidParameter;
use crate::Result;
use crate::c2d::{ContinuousTf, Discretization};
use crate::error::check_ts;
use crate::tf::TransferFunction;

/// Numerator of the paper's reduced model, eq. (2): `5.25005e-5 z − 5.250045e-5`.
pub const PAPER_EQ2_NUM: [f64; 2] = [5.25005e-5, -5.250045e-5];

/// Denominator of the paper's eq. (2): `z² − 1.99125 z + 0.99125`.
pub const PAPER_EQ2_DEN: [f64; 3] = [1.0, -1.99125, 0.99125];

/// The output scaling α of the paper's loop ("multiplied by a suitable factor α = 1000",
/// §4.1): plant units (metres) to millimetres.
pub const PAPER_ALPHA: f64 = 1000.0;

/// **Assumption.** The sample period of eq. (2). The paper does not state it; 1 ms is our
/// default (and that of the shared reference vectors). Settable everywhere it is used.
pub const DEFAULT_TS_S: f64 = 1e-3;

/// The paper's reduced IPMC model, eq. (2), labelled with sample period `ts_s`.
///
/// What the coefficients imply (at any sample period; only the time axis scales with `ts_s`):
/// poles at `z = 1` and `z = 0.99125`, a zero at `z = 0.99999905`, i.e. an integrator almost
/// cancelled by the zero. Without the integrator the model is `5.25005e-5/(z − 0.99125)`,
/// static gain `5.25005e-5/0.00875 ≈ 0.0060` per volt (6 mm/V after α, [`paper_model_mm`]). The residual integrator
/// makes the step response creep up by `5.25e-5·(1 − 0.99999905)/0.00875 ≈ 5.7e-9` per sample
/// forever, so [`TransferFunction::dc_gain`] is `None`. Under this model holding a constant
/// output needs a slowly *decreasing* voltage: it cannot reproduce the saturation the paper
/// reports (see [`IpmcModel`] for a family that can).
///
/// ```
/// let h = ipmc_plant::model::paper_model(ipmc_plant::model::DEFAULT_TS_S)?;
/// let zeros = h.zeros()?;
/// approx::assert_relative_eq!(zeros[0].re, 0.99999904762, max_relative = 1e-10);
/// # Ok::<(), ipmc_plant::Error>(())
/// ```
///
/// # Errors
/// [`crate::Error::InvalidSamplePeriod`] unless `ts_s` is finite and > 0.
pub fn paper_model(ts_s: f64) -> Result<TransferFunction> {
    TransferFunction::new(PAPER_EQ2_NUM.to_vec(), PAPER_EQ2_DEN.to_vec(), ts_s)
}

/// The paper's eq. (2) with its loop's α = 1000 folded in: the tip in millimetres per volt,
/// the plant every controller, bound and loop of the toolkit takes (see the module's units).
///
/// ```
/// use ipmc_plant::model::{paper_model, paper_model_mm, DEFAULT_TS_S, PAPER_ALPHA};
/// let mm = paper_model_mm(DEFAULT_TS_S)?;
/// let m = paper_model(DEFAULT_TS_S)?;
/// approx::assert_relative_eq!(mm.num()[0], PAPER_ALPHA * m.num()[0]);
/// assert_eq!(mm.den(), m.den());
/// # Ok::<(), ipmc_plant::Error>(())
/// ```
///
/// # Errors
/// [`crate::Error::InvalidSamplePeriod`] unless `ts_s` is finite and > 0.
pub fn paper_model_mm(ts_s: f64) -> Result<TransferFunction> {
    paper_model(ts_s)?.scaled(PAPER_ALPHA)
}

/// A lightly damped bending resonance `ωn² / (s² + 2ζωn s + ωn²)` (unit DC gain).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Resonance {
    /// Natural frequency in Hz, > 0.
    pub frequency_hz: f64,
    /// Damping ratio ζ, > 0.
    pub damping: f64,
}

/// **Assumption.** Default gain of [`IpmcModel`]: 6 mm/V, the static gain eq. (2) implies
/// once its near-cancelled integrator is removed (0.006 m/V, times α = 1000).
pub const DEFAULT_GAIN_MM_PER_V: f64 = 6.0;

/// **Assumption.** Default fast time constant τ1 of [`IpmcModel`], in seconds: the
/// `1/(τ1 s + 1)` lag of the shared `resonant_4th` reference plant.
pub const DEFAULT_TAU1_S: f64 = 0.114;

/// **Assumption.** Default back-relaxation fraction β of [`IpmcModel`]: 1, a fully relaxing
/// strip, whose output under a constant voltage returns to zero.
pub const DEFAULT_BETA: f64 = 1.0;

/// **Assumption.** Default relaxation time constant τr of [`IpmcModel`], in seconds. With a
/// fully relaxing strip, holding `r` needs `u(t) ≈ (r/K)(1 + t/τr)`; for r = 5 mm and
/// K = 6 mm/V, τr = 4.8 s reaches 3 V at ≈ 12.5 s and ≈ 18 V at 100 s, the orders of the
/// paper's 12.3 s hold (Fig. 9) and its voltage "up to 20 V" (Fig. 13).
pub const DEFAULT_TAU_R_S: f64 = 4.8;

/// A grey-box IPMC model in continuous time, discretised at any sample period:
///
/// `G(s) = K/(τ1 s + 1) · (τr s + 1 − β)/(τr s + 1) · [ωn²/(s² + 2ζωn s + ωn²)]`
///
/// - `K` ([`gain`](IpmcModelBuilder::gain)): the fast gain, output units per volt (mm/V by
///   default, the toolkit's unit for the tip);
/// - `τ1`: the fast (electro-mechanical) time constant;
/// - `β ∈ [0, 1]`, `τr`: back-relaxation — after a voltage step the strip bends by `K·u`,
///   then relaxes back by the fraction β with time constant τr (static gain `K(1 − β)`);
/// - an optional bending resonance.
///
/// With β > 0, holding a position needs an ever-growing voltage: the phenomenon the paper
/// studies under the ±3 V limit.
///
/// ```
/// use ipmc_plant::model::IpmcModel;
/// let strip = IpmcModel::builder().beta(0.5).tau_r_s(4.0).build()?;
/// let h = strip.discretize(1e-3)?;
/// approx::assert_relative_eq!(h.dc_gain().unwrap(), 3.0, max_relative = 1e-9); // mm/V
/// # Ok::<(), ipmc_plant::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IpmcModel {
    gain: f64,
    tau1_s: f64,
    beta: f64,
    tau_r_s: f64,
    resonance: Option<Resonance>,
}

impl Default for IpmcModel {
    fn default() -> Self {
        Self {
            gain: DEFAULT_GAIN_MM_PER_V,
            tau1_s: DEFAULT_TAU1_S,
            beta: DEFAULT_BETA,
            tau_r_s: DEFAULT_TAU_R_S,
            resonance: None,
        }
    }
}

/// Builder of [`IpmcModel`]; [`build`](Self::build) validates.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct IpmcModelBuilder {
    model: IpmcModel,
}

impl IpmcModelBuilder {
    /// The fast gain `K`, output units per volt (default [`DEFAULT_GAIN_MM_PER_V`], mm/V).
    pub fn gain(mut self, gain: f64) -> Self {
        self.model.gain = gain;
        self
    }
    /// The fast time constant τ1 in seconds, > 0 (default [`DEFAULT_TAU1_S`]); it keeps the
    /// model strictly proper, as the [`crate::DiscreteSystem`] plant contract requires.
    pub fn tau1_s(mut self, tau1_s: f64) -> Self {
        self.model.tau1_s = tau1_s;
        self
    }
    /// The relaxed fraction β in [0, 1] (default [`DEFAULT_BETA`]); 0 means no relaxation.
    pub fn beta(mut self, beta: f64) -> Self {
        self.model.beta = beta;
        self
    }
    /// The relaxation time constant τr in seconds, > 0 (default [`DEFAULT_TAU_R_S`]).
    pub fn tau_r_s(mut self, tau_r_s: f64) -> Self {
        self.model.tau_r_s = tau_r_s;
        self
    }
    /// Adds a bending resonance at `frequency_hz` with damping ratio `damping`.
    pub fn resonance(mut self, frequency_hz: f64, damping: f64) -> Self {
        self.model.resonance = Some(Resonance {
            frequency_hz,
            damping,
        });
        self
    }
    /// Checks every parameter.
    ///
    /// # Errors
    /// [`crate::Error::InvalidParameter`] naming the first bad one: a non-finite gain,
    /// τ1 ≤ 0, β outside [0, 1], τr ≤ 0, a resonance frequency or damping ≤ 0.
    pub fn build(self) -> Result<IpmcModel> {
        let m = self.model;
        InvalidParameter::check("gain", m.gain, "a finite gain", |_| true)?;
        InvalidParameter::check("tau1_s", m.tau1_s, "a time constant > 0", |t| t > 0.0)?;
        InvalidParameter::check("beta", m.beta, "a fraction in [0, 1]", |b| {
            (0.0..=1.0).contains(&b)
        })?;
        InvalidParameter::check("tau_r_s", m.tau_r_s, "a time constant > 0", |t| t > 0.0)?;
        if let Some(r) = m.resonance {
            InvalidParameter::check("resonance_hz", r.frequency_hz, "a frequency > 0", |f| {
                f > 0.0
            })?;
            InvalidParameter::check("damping", r.damping, "a damping ratio > 0", |z| z > 0.0)?;
        }
        Ok(m)
    }
}

impl IpmcModel {
    /// A builder starting from the defaults (the fully relaxing strip, no resonance).
    pub fn builder() -> IpmcModelBuilder {
        IpmcModelBuilder::default()
    }

    /// The fast gain `K`, output units per volt.
    pub fn gain(&self) -> f64 {
        self.gain
    }
    /// The fast time constant τ1 in seconds.
    pub fn tau1_s(&self) -> f64 {
        self.tau1_s
    }
    /// The relaxed fraction β.
    pub fn beta(&self) -> f64 {
        self.beta
    }
    /// The relaxation time constant τr in seconds.
    pub fn tau_r_s(&self) -> f64 {
        self.tau_r_s
    }
    /// The bending resonance, if any.
    pub fn resonance(&self) -> Option<Resonance> {
        self.resonance
    }

    /// The static gain `K(1 − β)` (zero for a fully relaxing strip).
    pub fn static_gain(&self) -> f64 {
        self.gain * (1.0 - self.beta)
    }

    /// The continuous-time transfer function `G(s)`.
    pub fn continuous(&self) -> ContinuousTf {
        let mut num = vec![self.gain];
        let mut den = vec![self.tau1_s, 1.0];
        num = crate::poly::mul(&num, &[self.tau_r_s, 1.0 - self.beta]);
        den = crate::poly::mul(&den, &[self.tau_r_s, 1.0]);
        if let Some(r) = self.resonance {
            let wn = 2.0 * PI * r.frequency_hz;
            num = crate::poly::scale(&num, wn * wn);
            den = crate::poly::mul(&den, &[1.0, 2.0 * r.damping * wn, wn * wn]);
        }
        // Validated parameters give a finite, strictly proper model with a non-zero leading
        // denominator coefficient (τ1·τr > 0).
        ContinuousTf::from_validated(num, den)
    }

    /// `G(j 2π f)` at each frequency in Hz: the continuous model's response (over an
    /// empirical frequency response's grid, say). A sampled recording through a zero-order
    /// hold sees [`Self::discretize`]'s response instead, which differs by about the
    /// half-sample delay `e^{−jπ f ts}` well below Nyquist.
    ///
    /// # Errors
    /// [`crate::Error::InvalidParameter`] for a negative or non-finite frequency.
    pub fn freq_response(&self, freqs_hz: &[f64]) -> Result<Vec<crate::Complex64>> {
        self.continuous().freq_response(freqs_hz)
    }

    /// The model discretised by zero-order hold at `ts_s` (a DAC drives the strip).
    ///
    /// # Errors
    /// [`crate::Error::InvalidSamplePeriod`]; [`crate::Error::Numerical`] if the matrix
    /// exponential fails.
    pub fn discretize(&self, ts_s: f64) -> Result<TransferFunction> {
        check_ts(ts_s)?;
        self.continuous()
            .discretize(ts_s, Discretization::ZeroOrderHold)
    }
}
