//! Model-reference adaptive control (MRAC) of an IPMC strip: [`Mrac`], built by
//! [`MracBuilder`], adapting by an [`AdaptationLaw`].
//!
//! Tsiakmakis et al. (2023) hold the strip's tip with "MRAC control presented in a previous
//! study" whose four adaptation gains γ1…γ4 are set by the Taguchi method; the companion paper
//! is not available, so this module implements a standard discrete MRAC with exactly four
//! adjustable parameters and documents every choice.
//!
//! # Structure
//! With `ym = y` the measured tip in mm (the paper's α = 1000, metres to millimetres, folded
//! into the plant: [`ipmc_plant::model::paper_model_mm`]), the control law is
//!
//! ```text
//! u[n] = θ1 r[n] + θ2 ym[n] + θ3 ym[n−1] + θ4 u[n−1]        φ[n] = (r[n], ym[n], ym[n−1], u[n−1])
//! ```
//!
//! For a second-order plant (mm/V) `B/A = (b1 z + b2)/(z² + a1 z + a2)` with a stable zero
//! `z0 = −b2/b1` (eq. (2): `z0 = 0.99999905`), the *model-matching* parameters
//!
//! ```text
//! θ1* = km/b1,  θ2* = (a1 − am1)/b1,  θ3* = (a2 − am2)/b1,  θ4* = z0
//! ```
//!
//! cancel the plant zero with the controller pole `θ4` and place the remaining closed-loop
//! poles at the reference model's: the loop *is* the reference model (checked to 1e-9 mm on
//! eq. (2)). [`Mrac::update`] takes the tip `y` in mm, the unit of the setpoint.
//!
//! # Reference model
//! `M(z) = km z / (z² + am1 z + am2)`: the poles of `ωn²/(s² + 2ζωn s + ωn²)` mapped by
//! `z = e^{s·ts}`, relative degree 1 like the plant, `km = 1 + am1 + am2` (unit DC gain).
//! Defaults: ωn = [`DEFAULT_NATURAL_FREQUENCY_RAD_S`] = 20 rad/s, ζ = [`DEFAULT_DAMPING`] = 1
//! (critically damped), a 2 % settling time of `5.83/ωn ≈ 0.29 s`. Why that slow: the IPMC's
//! fast mode has τ1 ≈ 0.114 s, and following `M` takes a drive of about
//! `(τ1 ẏm + ym)/K`; for a 5 mm step at K = 6 mm/V that peaks at ≈ 1.0 V with ωn = 20 rad/s
//! but beyond the ±3 V limit from ωn ≈ 80 rad/s on (3.7 V at 100 rad/s, tested): a faster
//! model saturates the drive at once and the loop no longer follows the model whatever θ does.
//!
//! # The two adaptation laws
//! Both use the model error `e = ym − y_ref` and the sensitivities `φ^f = M(z)·φ` (the
//! regressors filtered by the reference model's unit-DC-gain dynamics). At the matching point
//! `∂ym/∂θ_i = ρ·φ_i^f` with `ρ = b1/km > 0` (≈ 134 for eq. (2) at 1 ms). **Sign
//! convention:** with a positive loop gain from the drive to `y` (checked when building; a strip that
//! bends the other way is measured with its sign flipped),
//! *decreasing* θ along `e·φ^f` descends `e²/2`; ρ itself is absorbed into γ.
//! - [`AdaptationLaw::MitRule`], the classic gradient law of MRAC and our stand-in for the
//!   paper's: `θ_i ← θ_i − ts·γ_i·e·φ_i^f`. Cheap, but its effective rate grows with γ *and*
//!   with the square of the signal levels: on eq. (2) a 1 mm step overshoots to 25 mm at
//!   γ = 1 and diverges at γ = 1e6; on the relaxing strip's 5 mm step γ = 0.01 already
//!   overshoots into saturation within 1.6 s.
//! - [`AdaptationLaw::Normalized`] (beyond the paper): Monopoli's augmented error
//!   `ε = e + ρ̂·(θᵀφ^f − M·u_applied)` (ρ̂ = ρ of the nominal plant) turns the error dynamics
//!   into the static `ε = ρ̂·(θ − θ*)ᵀφ^f` when the nominal is right, and the step is
//!   normalised by the gain it actually has:
//!   `θ_i ← θ_i − ts·γ_i·ε·φ_i^f / (1 + ts·ρ̂·Σ_j γ_j (φ_j^f)²)`.
//!   Each step then shrinks `(θ − θ*)ᵀ Γ⁻¹ (θ − θ*)` for *any* γ ≥ 0 (as γ → ∞ it becomes a
//!   projection step). The textbook `θ ← θ − ts·Γ·e·φ^f/(1 + φ^fᵀφ^f)` is not enough here:
//!   with `ρ ≈ 134` it diverged on eq. (2) from γ ≈ 100 (|ym| → 1e307 at γ = 1e6), and the
//!   plain `e` with our normalisation still asked for 500 V at γ = 10 under a square wave.
//!   Tested bounded at γ = 1e6 with the nominal gain right, 2× too high or 2× too low.
//!
//! At 1 ms `ym[n]` and `ym[n−1]` are nearly collinear, so adaptation mostly moves θ1, θ4 and
//! the sum θ2 + θ3 (the integral-like direction); the difference θ2 − θ3 is excited only by the
//! sample-to-sample change of ym and barely moves in a minute. That is why the start θ matters,
//! and why gains tuned at one `ts_s` do not carry over to another (θ1 ∝ ts).
//!
//! # Projection
//! After every update each θ_i is clamped to `[min_i, max_i]` (the orthogonal projection onto a
//! box, which keeps the normalised law's decrease property when θ* lies inside). Defaults:
//! θ1…θ3 within ±[`DEFAULT_THETA_BOUND`] = ±1000 V per mm (1000 V/mm is already
//! ~1700× the proportional gain eq. (2) needs and makes a 3 µm error drive the full 3 V),
//! θ4 within [`DEFAULT_THETA4_BOUNDS`] = [−1, 1] (the controller's own pole stays in the unit
//! disc; θ4* = z0 ≈ 1 for an IPMC).
//!
//! # Initial parameters
//! θ starts at the model-matching θ* of a *nominal* plant ([`MracBuilder::nominal_plant`],
//! default: eq. (2) in mm labelled with `ts_s`, meaningful at the assumed 1 ms): with γ = 0 the loop
//! on eq. (2) is exactly the reference model, and adaptation only has to correct a mismatch.
//! [`MracBuilder::initial_theta`] overrides it.
//!
//! # Saturation
//! The controller returns the *unclamped* command (the loop clamps it), but its `u[n−1]`
//! regressor, and the `M·u` of the augmented error, use the *applied* voltage: it clamps its
//! own command with the [`Limit`] it is given ([`MracBuilder::limit`], default the
//! paper's ±3 V). A law fed the unclamped `u` winds up under saturation (with θ4 ≈ 1 the
//! `θ4 u[n−1]` term is an integrator and would grow without bound while the strip sees 3 V).
//! Taking the limit at build time rather than through a separate "applied" call keeps
//! [`Controller::update`] the only call a generic loop has to make. While the previous command
//! was clipped, adaptation is frozen by default ([`MracBuilder::freeze_when_saturated`]): the
//! error then says nothing about θ.
//!
//! # Bad samples
//! A non-finite measurement (NaN or ±∞) or reference holds the previous command,
//! does not adapt, feeds the last valid value to the filters, and is counted
//! ([`Mrac::nan_measurements`], [`Mrac::invalid_references`]). `update` never returns NaN or ∞
//! and never allocates; absurd but finite inputs that would overflow skip the adaptation step
//! (or restart the overflowing filter) rather than poison θ.
//!
//! ```
//! use ipmc_control::Controller;
//! use ipmc_control::mrac::{AdaptationLaw, Mrac};
//! use ipmc_plant::{DiscreteSystem, Limit, model};
//!
//! let ts_s = 1e-3;
//! let mut mrac = Mrac::builder(ts_s)
//!     .gammas([0.01; 4])
//!     .law(AdaptationLaw::Normalized)
//!     .build()?;
//! let mut plant = model::paper_model_mm(ts_s)?.simulator();
//! let sat = Limit::default(); // the same ±3 V the controller was given
//! for _ in 0..2000 {
//!     let y_mm = plant.output();
//!     let u_v = mrac.update(1.0, y_mm); // hold 1 mm
//!     plant.step(sat.apply(u_v));
//! }
//! assert!((plant.output() - 1.0).abs() < 0.01);
//! assert_eq!(mrac.parameters().len(), 4);
//! # Ok::<(), ipmc_control::Error>(())
//! ```

use ipmc_plant::{Limit, TransferFunction};

use crate::controller::Controller;
use crate::{Error, Result};
use ipmc_plant::InvalidParameter;

/// **Assumption.** Default natural frequency ωn of the reference model, rad/s: with ζ = 1 a
/// 2 % settling time of ≈ 0.29 s, about 2.5 τ1 of the strip's fast mode, which keeps a 5 mm
/// step within the ±3 V drive (≈ 1.0 V peak on eq. (2)).
pub const DEFAULT_NATURAL_FREQUENCY_RAD_S: f64 = 20.0;

/// **Assumption.** Default damping ratio ζ of the reference model: critically damped, no
/// overshoot (an overshoot would ask the relaxing strip for extra voltage it needs later).
pub const DEFAULT_DAMPING: f64 = 1.0;

/// **Assumption.** Default adaptation gains γ1…γ4 (the paper's Taguchi-tuned values are not
/// published). At 1 ms with the default reference model, under either law, they halve the
/// model error of a 2× gain mismatch within a minute of a ±1 mm square wave (rms 0.102 →
/// 0.048 mm) and keep the relaxing strip within 0.35 µm of 5 mm until the drive saturates;
/// ten times more already upsets the MIT rule on the strip's 5 mm step (see the module docs).
pub const DEFAULT_GAMMAS: [f64; 4] = [1e-3; 4];

/// **Assumption.** Default projection bound of θ1, θ2, θ3: ±1000 V per unit of the scaled
/// measurement (V/mm with α = 1000).
pub const DEFAULT_THETA_BOUND: f64 = 1e3;

/// **Assumption.** Default projection bounds of θ4, the controller's own pole: the closed
/// unit interval `[−1, 1]`.
pub const DEFAULT_THETA4_BOUNDS: (f64, f64) = (-1.0, 1.0);

/// How θ is adapted (see the [module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AdaptationLaw {
    /// The MIT rule `θ_i ← θ_i − ts·γ_i·e·φ_i^f`: the classic gradient, stable for small γ.
    #[default]
    MitRule,
    /// Normalised gradient on the augmented error: bounded for any γ ≥ 0.
    Normalized,
}

const GAMMA_NAMES: [&str; 4] = ["gamma1", "gamma2", "gamma3", "gamma4"];
const THETA_NAMES: [&str; 4] = ["theta1", "theta2", "theta3", "theta4"];
const THETA_MIN_NAMES: [&str; 4] = ["theta1_min", "theta2_min", "theta3_min", "theta4_min"];
const THETA_MAX_NAMES: [&str; 4] = ["theta1_max", "theta2_max", "theta3_max", "theta4_max"];

/// Builder of [`Mrac`]: start from [`Mrac::builder`], set what differs from the defaults, then
/// [`build`](Self::build), which validates every value.
#[derive(Debug, Clone, PartialEq)]
pub struct MracBuilder {
    ts_s: f64,
    gammas: [f64; 4],
    law: AdaptationLaw,
    natural_frequency_rad_s: f64,
    damping: f64,
    nominal_plant: Option<TransferFunction>,
    initial_theta: Option<[f64; 4]>,
    theta_bounds: [(f64, f64); 4],
    limit: Limit,
    freeze_when_saturated: bool,
}

impl MracBuilder {
    /// The adaptation gains γ1…γ4, each finite and ≥ 0 (default [`DEFAULT_GAMMAS`]); γ = 0
    /// freezes that parameter.
    pub fn gammas(mut self, gammas: [f64; 4]) -> Self {
        self.gammas = gammas;
        self
    }

    /// The adaptation law (default [`AdaptationLaw::MitRule`]).
    pub fn law(mut self, law: AdaptationLaw) -> Self {
        self.law = law;
        self
    }

    /// The reference model's natural frequency in rad/s (> 0) and damping ratio (> 0);
    /// defaults [`DEFAULT_NATURAL_FREQUENCY_RAD_S`], [`DEFAULT_DAMPING`].
    pub fn reference_model(mut self, natural_frequency_rad_s: f64, damping: f64) -> Self {
        self.natural_frequency_rad_s = natural_frequency_rad_s;
        self.damping = damping;
        self
    }

    /// The nominal plant (mm/V), from which the initial θ (the
    /// model-matching θ*) and the augmented error's gain ρ̂ are computed. It must be second
    /// order, relative degree 1, at the controller's sample period, minimum phase, with
    /// `b1 > 0`. Default: the paper's eq. (2) in mm ([`ipmc_plant::model::paper_model_mm`]) labelled
    /// with `ts_s`.
    pub fn nominal_plant(mut self, plant: TransferFunction) -> Self {
        self.nominal_plant = Some(plant);
        self
    }

    /// The initial parameters (default: the model-matching θ* of the nominal plant). Each must
    /// be finite and within its projection bounds.
    pub fn initial_theta(mut self, theta: [f64; 4]) -> Self {
        self.initial_theta = Some(theta);
        self
    }

    /// The projection bounds `(min_i, max_i)` of each θ_i, finite with `min_i <= max_i`
    /// (`min_i == max_i` pins the parameter). Defaults: ±[`DEFAULT_THETA_BOUND`] for θ1…θ3,
    /// [`DEFAULT_THETA4_BOUNDS`] for θ4.
    pub fn theta_bounds(mut self, bounds: [(f64, f64); 4]) -> Self {
        self.theta_bounds = bounds;
        self
    }

    /// The drive limit the loop applies (default the paper's ±3 V); the controller clamps its
    /// own command with it for its `u[n−1]` regressor. Use [`Limit::none`] for an
    /// unlimited drive.
    pub fn limit(mut self, limit: Limit) -> Self {
        self.limit = limit;
        self
    }

    /// Whether adaptation stops while the previous command was clipped by the saturation
    /// (default `true`).
    pub fn freeze_when_saturated(mut self, freeze: bool) -> Self {
        self.freeze_when_saturated = freeze;
        self
    }

    /// Validates everything and builds the controller, at rest.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the first bad value: `ts_s` not positive (or so
    /// small that the reference model is not representable), a `gamma1`…`gamma4` that is
    /// negative or not finite, `natural_frequency_rad_s` or
    /// `damping` not positive, a bound `thetaN_min`/`thetaN_max` not finite or inverted, an
    /// initial `thetaN` not finite or outside its bounds, and for the nominal plant
    /// `nominal_plant_ts_s`, `nominal_plant_order`, `nominal_plant_relative_degree`,
    /// `nominal_plant_b1` (sign) or `nominal_plant_zero` (outside the unit circle).
    /// [`Error::Plant`] if the default nominal plant cannot be built.
    pub fn build(self) -> Result<Mrac> {
        let ts_s =
            InvalidParameter::check("ts_s", self.ts_s, "a sample period > 0 s", |t| t > 0.0)?;
        for (&g, name) in self.gammas.iter().zip(GAMMA_NAMES) {
            InvalidParameter::check(name, g, "an adaptation gain >= 0", |g| g >= 0.0)?;
        }
        let wn = InvalidParameter::check(
            "natural_frequency_rad_s",
            self.natural_frequency_rad_s,
            "a natural frequency > 0 rad/s",
            |w| w > 0.0,
        )?;
        let zeta =
            InvalidParameter::check("damping", self.damping, "a damping ratio > 0", |z| z > 0.0)?;
        for (i, &(lo, hi)) in self.theta_bounds.iter().enumerate() {
            InvalidParameter::check(THETA_MIN_NAMES[i], lo, "a finite lower bound", |_| true)?;
            InvalidParameter::check(
                THETA_MAX_NAMES[i],
                hi,
                "a finite upper bound >= the lower bound",
                |h| h >= lo,
            )?;
        }
        let model = ModelFilter::new(wn, zeta, ts_s)?;
        let plant = match self.nominal_plant {
            Some(p) => p,
            None => ipmc_plant::model::paper_model_mm(ts_s)?,
        };
        let (nominal_theta, rho) = matching_theta(&plant, ts_s, &model)?;
        let theta0 = self.initial_theta.unwrap_or(nominal_theta);
        for (i, &t) in theta0.iter().enumerate() {
            let (lo, hi) = self.theta_bounds[i];
            InvalidParameter::check(
                THETA_NAMES[i],
                t,
                "an initial parameter within its projection bounds",
                |t| (lo..=hi).contains(&t),
            )?;
        }
        let reference_model =
            TransferFunction::new(vec![model.km, 0.0], vec![1.0, model.a1, model.a2], ts_s)?;
        Ok(Mrac {
            reference_model,
            ts_s,
            gammas: self.gammas,
            law: self.law,
            natural_frequency_rad_s: wn,
            damping: zeta,
            nominal_plant: plant,
            nominal_theta,
            theta0,
            bounds: self.theta_bounds,
            limit: self.limit,
            freeze_when_saturated: self.freeze_when_saturated,
            model,
            rho,
            state: State::at_rest(theta0),
        })
    }
}

/// The model-matching θ* of `plant` (mm/V), and ρ = b1/km.
fn matching_theta(
    plant: &TransferFunction,
    ts_s: f64,
    model: &ModelFilter,
) -> Result<([f64; 4], f64)> {
    if (plant.ts_s() - ts_s).abs() > 1e-9 * ts_s {
        return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "nominal_plant_ts_s",
            value: plant.ts_s(),
            expected: "the controller's sample period ts_s",
        }));
    }
    if plant.order() != 2 {
        return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "nominal_plant_order",
            value: plant.order() as f64,
            expected: "a second-order plant",
        }));
    }
    let (num, den) = (plant.num(), plant.den());
    if num.len() != 2 {
        return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "nominal_plant_relative_degree",
            value: plant.relative_degree() as f64,
            expected: "relative degree 1 (a numerator b1 z + b2 with b1 != 0)",
        }));
    }
    let b1 = num[0];
    if b1.is_nan() || b1 <= 0.0 {
        return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "nominal_plant_b1",
            value: num[0],
            expected: "a positive leading numerator coefficient (the tip moves with the drive)",
        }));
    }
    let z0 = -num[1] / num[0];
    if z0.is_nan() || z0.abs() >= 1.0 {
        return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "nominal_plant_zero",
            value: z0,
            expected: "a zero strictly inside the unit circle (a minimum-phase plant)",
        }));
    }
    let theta = [
        model.km / b1,
        (den[1] - model.a1) / b1,
        (den[2] - model.a2) / b1,
        z0,
    ];
    let rho = b1 / model.km;
    if theta.iter().all(|t| t.is_finite()) && rho.is_finite() {
        Ok((theta, rho))
    } else {
        Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "ts_s",
            value: ts_s,
            expected: "a sample period at which the model-matching gains are finite",
        }))
    }
}

/// The reference model `km z/(z² + a1 z + a2)` in transposed direct form II; the same
/// coefficients filter the reference, the four regressors and the applied drive.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ModelFilter {
    km: f64,
    a1: f64,
    a2: f64,
}

impl ModelFilter {
    /// The poles of `ωn²/(s² + 2ζωn s + ωn²)` mapped by `z = e^{s ts}`; `km = A(1)` computed
    /// without cancellation (`expm1`), so the DC gain is one to rounding even for `ωn ts ≪ 1`.
    fn new(wn: f64, zeta: f64, ts_s: f64) -> Result<Self> {
        let sigma_t = zeta * wn * ts_s;
        let (a1, a2, km) = if zeta < 1.0 {
            let wd_t = wn * (1.0 - zeta * zeta).sqrt() * ts_s;
            let r = (-sigma_t).exp();
            let km = (-sigma_t).exp_m1().powi(2) + 4.0 * r * (0.5 * wd_t).sin().powi(2);
            (-2.0 * r * wd_t.cos(), r * r, km)
        } else {
            let d_t = wn * (zeta * zeta - 1.0).sqrt() * ts_s;
            let (s1, s2) = (-sigma_t + d_t, -sigma_t - d_t);
            (
                -(s1.exp() + s2.exp()),
                (s1 + s2).exp(),
                s1.exp_m1() * s2.exp_m1(),
            )
        };
        if km.is_normal() && km > 0.0 && a1.is_finite() && a2.is_finite() {
            Ok(Self { km, a1, a2 })
        } else {
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "ts_s",
                value: ts_s,
                expected: "a sample period at which the reference model is representable \
                           (natural_frequency_rad_s * ts_s neither negligible nor huge)",
            }))
        }
    }

    /// Feeds `x[n]` to a filter whose current output `y[n] = s[0]` has been read. A filter
    /// that overflows (absurd but finite inputs) restarts from rest instead of carrying ∞/NaN.
    #[inline]
    fn advance(&self, s: &mut [f64; 2], x: f64) {
        let y = s[0];
        let next = [s[1] + self.km * x - self.a1 * y, -self.a2 * y];
        *s = if next.iter().all(|v| v.is_finite()) {
            next
        } else {
            [0.0; 2]
        };
    }
}

/// Everything `update` changes.
#[derive(Debug, Clone, Copy, PartialEq)]
struct State {
    theta: [f64; 4],
    /// The reference model: its output is `y_ref[n]`.
    reference: [f64; 2],
    /// `M·φ_i`: the outputs are the sensitivities `φ^f[n]`.
    sensitivity: [[f64; 2]; 4],
    /// `M·u_applied`, for the augmented error.
    drive: [f64; 2],
    r_prev: f64,
    ym_prev: f64,
    u_prev: f64,
    u_prev_applied: f64,
    y_ref: f64,
    error: f64,
    nan_measurements: u64,
    invalid_references: u64,
}

impl State {
    fn at_rest(theta: [f64; 4]) -> Self {
        Self {
            theta,
            reference: [0.0; 2],
            sensitivity: [[0.0; 2]; 4],
            drive: [0.0; 2],
            r_prev: 0.0,
            ym_prev: 0.0,
            u_prev: 0.0,
            u_prev_applied: 0.0,
            y_ref: 0.0,
            error: 0.0,
            nan_measurements: 0,
            invalid_references: 0,
        }
    }
}

/// A discrete MRAC with four adaptive parameters θ1…θ4 (see the [module docs](self)).
///
/// Implements [`Controller`]: `update(r, y)` takes the setpoint and the tip (mm), and returns the unclamped command in volts;
/// [`parameters`](Controller::parameters) is θ (length 4), the values used for the command
/// just returned.
#[derive(Debug, Clone, PartialEq)]
pub struct Mrac {
    ts_s: f64,
    gammas: [f64; 4],
    law: AdaptationLaw,
    natural_frequency_rad_s: f64,
    damping: f64,
    nominal_plant: TransferFunction,
    nominal_theta: [f64; 4],
    theta0: [f64; 4],
    bounds: [(f64, f64); 4],
    limit: Limit,
    freeze_when_saturated: bool,
    model: ModelFilter,
    reference_model: TransferFunction,
    rho: f64,
    state: State,
}

impl Mrac {
    /// A builder at sample period `ts_s` with every other setting at its default.
    pub fn builder(ts_s: f64) -> MracBuilder {
        MracBuilder {
            ts_s,
            gammas: DEFAULT_GAMMAS,
            law: AdaptationLaw::default(),
            natural_frequency_rad_s: DEFAULT_NATURAL_FREQUENCY_RAD_S,
            damping: DEFAULT_DAMPING,
            nominal_plant: None,
            initial_theta: None,
            theta_bounds: [
                (-DEFAULT_THETA_BOUND, DEFAULT_THETA_BOUND),
                (-DEFAULT_THETA_BOUND, DEFAULT_THETA_BOUND),
                (-DEFAULT_THETA_BOUND, DEFAULT_THETA_BOUND),
                DEFAULT_THETA4_BOUNDS,
            ],
            limit: Limit::default(),
            freeze_when_saturated: true,
        }
    }

    /// The current parameters θ1…θ4.
    pub fn theta(&self) -> [f64; 4] {
        self.state.theta
    }

    /// The parameters [`reset`](Controller::reset) returns to.
    pub fn initial_theta(&self) -> [f64; 4] {
        self.theta0
    }

    /// The model-matching θ* of the nominal plant (the default initial θ).
    pub fn nominal_theta(&self) -> [f64; 4] {
        self.nominal_theta
    }

    /// The nominal plant (mm/V).
    pub fn nominal_plant(&self) -> &TransferFunction {
        &self.nominal_plant
    }

    /// The projection bounds `(min_i, max_i)`.
    pub fn theta_bounds(&self) -> [(f64, f64); 4] {
        self.bounds
    }

    /// The adaptation gains γ1…γ4.
    pub fn gammas(&self) -> [f64; 4] {
        self.gammas
    }

    /// The adaptation law.
    pub fn law(&self) -> AdaptationLaw {
        self.law
    }

    /// The sample period in seconds.
    pub fn ts_s(&self) -> f64 {
        self.ts_s
    }

    /// The reference model's natural frequency in rad/s.
    pub fn natural_frequency_rad_s(&self) -> f64 {
        self.natural_frequency_rad_s
    }

    /// The reference model's damping ratio.
    pub fn damping(&self) -> f64 {
        self.damping
    }

    /// The drive limit the controller assumes for its regressor.
    pub fn limit(&self) -> Limit {
        self.limit
    }

    /// Whether adaptation stops while the previous command was clipped.
    pub fn freeze_when_saturated(&self) -> bool {
        self.freeze_when_saturated
    }

    /// The reference model `M(z) = km z/(z² + am1 z + am2)` (unit DC gain) at `ts_s`.
    pub fn reference_model(&self) -> &TransferFunction {
        &self.reference_model
    }

    /// The reference model's output `y_ref[n]` at the last update (scaled units).
    pub fn reference_output(&self) -> f64 {
        self.state.y_ref
    }

    /// The model error `e[n] = α·y[n] − y_ref[n]` at the last update (scaled units).
    pub fn model_error(&self) -> f64 {
        self.state.error
    }

    /// How many samples had a non-finite measurement (NaN, ±∞, or ±∞ once scaled by α)
    /// since the last reset: each held the previous command without adapting.
    pub fn nan_measurements(&self) -> u64 {
        self.state.nan_measurements
    }

    /// How many samples had a non-finite reference since the last reset (handled as
    /// [`nan_measurements`](Self::nan_measurements)).
    pub fn invalid_references(&self) -> u64 {
        self.state.invalid_references
    }

    /// One adaptation step from the model error `e` and sensitivities `phi_f`.
    fn adapt(&mut self, e: f64, phi_f: &[f64; 4]) {
        let g = &self.gammas;
        let st = &mut self.state;
        let (err, scale) = match self.law {
            AdaptationLaw::MitRule => (e, self.ts_s),
            AdaptationLaw::Normalized => {
                let theta_phi: f64 = st.theta.iter().zip(phi_f).map(|(t, p)| t * p).sum();
                let augmented = e + self.rho * (theta_phi - st.drive[0]);
                let q: f64 = g.iter().zip(phi_f).map(|(g, p)| g * p * p).sum();
                (augmented, self.ts_s / (1.0 + self.ts_s * self.rho * q))
            }
        };
        let mut next = st.theta;
        for ((t, &gi), &p) in next.iter_mut().zip(g).zip(phi_f) {
            *t -= scale * gi * err * p;
        }
        // An overflow (absurd but finite inputs) skips the step rather than poison θ.
        if next.iter().all(|t| t.is_finite()) {
            for ((t, n), &(lo, hi)) in st.theta.iter_mut().zip(next).zip(&self.bounds) {
                *t = n.clamp(lo, hi);
            }
        }
    }
}

impl Controller for Mrac {
    /// The command `u[n]` (volts, unclamped) for setpoint `r` (mm) and tip `y` (mm). Adapts θ first, then applies the law with the new θ.
    fn update(&mut self, r: f64, y: f64) -> f64 {
        let st = &mut self.state;
        let mut valid = true;
        let r = if r.is_finite() {
            r
        } else {
            st.invalid_references += 1;
            valid = false;
            st.r_prev
        };
        let ym = if y.is_finite() {
            y
        } else {
            st.nan_measurements += 1;
            valid = false;
            st.ym_prev
        };
        let y_ref = st.reference[0];
        let e = ym - y_ref;
        let phi_f = st.sensitivity.map(|s| s[0]);
        let clipped = st.u_prev > self.limit.max_v() || st.u_prev < self.limit.min_v();
        if valid && !(self.freeze_when_saturated && clipped) {
            self.adapt(e, &phi_f);
        }
        let st = &mut self.state;
        let phi = [r, ym, st.ym_prev, st.u_prev_applied];
        let u = if valid {
            let u: f64 = st.theta.iter().zip(&phi).map(|(t, p)| t * p).sum();
            if u.is_finite() { u } else { st.u_prev }
        } else {
            st.u_prev
        };
        let u_applied = self.limit.apply(u);
        let m = &self.model;
        m.advance(&mut st.reference, r);
        for (s, &p) in st.sensitivity.iter_mut().zip(&phi) {
            m.advance(s, p);
        }
        m.advance(&mut st.drive, u_applied);
        st.r_prev = r;
        st.ym_prev = ym;
        st.u_prev = u;
        st.u_prev_applied = u_applied;
        st.y_ref = y_ref;
        st.error = e;
        u
    }

    /// Back to rest: θ to its initial value, every filter and history to zero, the counters
    /// to zero.
    fn reset(&mut self) {
        self.state = State::at_rest(self.theta0);
    }

    /// θ1…θ4.
    fn parameters(&self) -> &[f64] {
        &self.state.theta
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use ipmc_plant::{DiscreteSystem, IpmcModel, PAPER_ALPHA, model};
    use proptest::prelude::*;

    const TS_S: f64 = 1e-3;

    /// What a closed-loop run records.
    #[derive(Debug, Default)]
    struct Run {
        /// α·y, mm.
        ym: Vec<f64>,
        /// The command, V (unclamped).
        u: Vec<f64>,
        /// The applied voltage, V.
        u_applied: Vec<f64>,
        /// ym − y_ref, mm.
        e_model: Vec<f64>,
        theta_max_abs: [f64; 4],
    }

    /// The loop of the paper: y = plant.output(); u = ctrl.update(r, y); plant.step(sat(u)).
    fn simulate(
        ctrl: &mut Mrac,
        plant: &TransferFunction,
        sat: Limit,
        r: impl Fn(usize) -> f64,
        n: usize,
    ) -> Run {
        let mut p = plant.simulator();
        let mut run = Run::default();
        for k in 0..n {
            let y = p.output();
            let u = ctrl.update(r(k), y);
            let ua = sat.apply(u);
            p.step(ua);
            run.ym.push(y);
            run.u.push(u);
            run.u_applied.push(ua);
            run.e_model.push(ctrl.model_error());
            for (m, t) in run.theta_max_abs.iter_mut().zip(ctrl.theta()) {
                *m = m.max(t.abs());
            }
        }
        run
    }

    fn rms(x: &[f64]) -> f64 {
        (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt()
    }

    fn max_abs(x: &[f64]) -> f64 {
        x.iter().fold(0.0, |a, v| a.max(v.abs()))
    }

    /// Eq. (2) with its numerator scaled: a nominal plant whose gain is `scale` × the truth.
    fn eq2_with_gain(scale: f64) -> TransferFunction {
        let [b1, b2] = model::PAPER_EQ2_NUM;
        TransferFunction::new(
            vec![PAPER_ALPHA * b1 * scale, PAPER_ALPHA * b2 * scale],
            model::PAPER_EQ2_DEN.to_vec(),
            TS_S,
        )
        .unwrap()
    }

    fn relaxing_strip() -> TransferFunction {
        IpmcModel::builder()
            .beta(1.0)
            .tau_r_s(4.8)
            .build()
            .unwrap()
            .discretize(TS_S)
            .unwrap()
    }

    fn square_1mm(k: usize) -> f64 {
        if (k / 1000).is_multiple_of(2) {
            1.0
        } else {
            -1.0
        }
    }

    #[test]
    fn with_zero_gammas_it_is_the_fixed_linear_law() {
        let theta = [0.5, -0.2, 0.1, 0.3];
        let build = |sat| {
            Mrac::builder(TS_S)
                .gammas([0.0; 4])
                .initial_theta(theta)
                .limit(sat)
                .build()
                .unwrap()
        };
        // (r, y) in mm.
        let samples = [(1.0, 0.0), (1.0, 1.0), (2.0, 2.0), (0.5, -1.0)];
        let mut c = build(Limit::none());
        let got: Vec<f64> = samples.iter().map(|&(r, y)| c.update(r, y)).collect();
        // u0 = 0.5·1; u1 = 0.5·1 − 0.2·1 + 0.1·0 + 0.3·0.5; u2 = 0.5·2 − 0.2·2 + 0.1·1 + 0.3·0.45;
        // u3 = 0.5·0.5 + 0.2·1 + 0.1·2 + 0.3·0.835.
        for (g, w) in got.iter().zip([0.5, 0.45, 0.835, 0.9005]) {
            assert_relative_eq!(*g, w, max_relative = 1e-12);
        }
        for (t, w) in c.parameters().iter().zip(theta) {
            assert_relative_eq!(*t, w);
        }
        // With a ±0.6 V limit the command is returned unclamped but the u[n−1] regressor is
        // the applied 0.6 V: u3 = 0.65 + 0.3·0.6.
        let mut c = build(Limit::symmetric(0.6).unwrap());
        let got: Vec<f64> = samples.iter().map(|&(r, y)| c.update(r, y)).collect();
        for (g, w) in got.iter().zip([0.5, 0.45, 0.835, 0.83]) {
            assert_relative_eq!(*g, w, max_relative = 1e-12);
        }
    }

    #[test]
    fn nominal_theta_is_the_model_matching_solution() {
        let c = Mrac::builder(TS_S).build().unwrap();
        let m = c.reference_model().clone();
        let (km, am1, am2) = (m.num()[0], m.den()[1], m.den()[2]);
        let b1 = PAPER_ALPHA * model::PAPER_EQ2_NUM[0]; // mm/V
        let want = [
            km / b1,
            (model::PAPER_EQ2_DEN[1] - am1) / b1,
            (model::PAPER_EQ2_DEN[2] - am2) / b1,
            -model::PAPER_EQ2_NUM[1] / model::PAPER_EQ2_NUM[0],
        ];
        for (t, w) in c.nominal_theta().iter().zip(want) {
            assert_relative_eq!(*t, w, max_relative = 1e-12);
        }
        // θ* ≈ (0.00747, −0.5877, 0.5802, 0.99999905), ρ = b1/km ≈ 134 (b1 in mm/V).
        assert_relative_eq!(c.nominal_theta()[1], -0.5877, max_relative = 1e-3);
        assert_relative_eq!(c.rho, 133.9, max_relative = 1e-3);
        // With γ = 0 the loop on eq. (2) *is* the reference model.
        let mut c = Mrac::builder(TS_S).gammas([0.0; 4]).build().unwrap();
        let run = simulate(
            &mut c,
            &model::paper_model_mm(TS_S).unwrap(),
            Limit::default(),
            square_1mm,
            5000,
        );
        assert!(max_abs(&run.e_model) < 1e-9, "{}", max_abs(&run.e_model));
    }

    #[test]
    fn reference_model_has_unit_gain_and_settles_in_0_29_s() {
        let c = Mrac::builder(TS_S).build().unwrap();
        let m = c.reference_model().clone();
        assert_relative_eq!(m.dc_gain().unwrap(), 1.0, epsilon = 1e-12);
        let step = m.step_response(2000);
        assert!(
            step.iter().all(|&v| v <= 1.0 + 1e-12),
            "critically damped: no overshoot"
        );
        let last_outside = step.iter().rposition(|v| (v - 1.0).abs() > 0.02).unwrap();
        let settling_s = (last_outside + 1) as f64 * TS_S;
        assert!((0.28..=0.30).contains(&settling_s), "{settling_s}");
        // Under- and over-damped models keep unit gain; ζ → 1 is continuous across branches.
        for zeta in [0.3, 0.999_999, 1.000_001, 3.0] {
            let m = Mrac::builder(TS_S)
                .reference_model(20.0, zeta)
                .build()
                .unwrap()
                .reference_model()
                .clone();
            assert_relative_eq!(m.dc_gain().unwrap(), 1.0, epsilon = 1e-9);
        }
        let near = |zeta| {
            Mrac::builder(TS_S)
                .reference_model(20.0, zeta)
                .build()
                .unwrap()
                .reference_model()
                .clone()
        };
        let (lo, hi) = (near(1.0 - 1e-9), near(1.0 + 1e-9));
        for (a, b) in lo.den().iter().zip(hi.den()) {
            assert_relative_eq!(*a, *b, epsilon = 1e-9);
        }
    }

    #[test]
    fn a_faster_reference_model_saturates_the_drive() {
        // A 5 mm step on eq. (2), no limit, γ = 0: the command the loop asks for.
        let peak = |wn| {
            let mut c = Mrac::builder(TS_S)
                .gammas([0.0; 4])
                .reference_model(wn, 1.0)
                .limit(Limit::none())
                .build()
                .unwrap();
            let run = simulate(
                &mut c,
                &model::paper_model_mm(TS_S).unwrap(),
                Limit::none(),
                |_| 5.0,
                3000,
            );
            max_abs(&run.u)
        };
        let (default_peak, fast_peak) = (peak(DEFAULT_NATURAL_FREQUENCY_RAD_S), peak(100.0));
        assert!((0.9..1.1).contains(&default_peak), "{default_peak}"); // ≈ 1.01 V
        assert!(peak(80.0) > 3.0); // ≈ 3.03 V
        assert!(fast_peak > 3.5, "{fast_peak}"); // ≈ 3.73 V
    }

    #[test]
    fn tracks_a_1_mm_step_on_eq2() {
        let eq2 = model::paper_model_mm(TS_S).unwrap();
        for law in [AdaptationLaw::MitRule, AdaptationLaw::Normalized] {
            for gamma in [DEFAULT_GAMMAS[0], 1e-2] {
                // The nominal right, and twice or half the true gain.
                for scale in [1.0, 2.0, 0.5] {
                    let mut c = Mrac::builder(TS_S)
                        .gammas([gamma; 4])
                        .law(law)
                        .nominal_plant(eq2_with_gain(scale))
                        .limit(Limit::none())
                        .build()
                        .unwrap();
                    let run = simulate(&mut c, &eq2, Limit::none(), |_| 1.0, 20_000);
                    let e_last: Vec<f64> = run.ym[15_000..].iter().map(|y| 1.0 - y).collect();
                    // Observed ≤ 3e-5 mm; the transient peaks at ≤ 1.05 mm.
                    assert!(max_abs(&e_last) < 0.02, "{law:?} {gamma} {scale}");
                    assert!(max_abs(&run.ym) < 1.1, "{law:?} {gamma} {scale}");
                    let bound = c.nominal_theta().map(|t| 2.0 * t.abs().max(0.5));
                    for (m, b) in run.theta_max_abs.iter().zip(bound) {
                        assert!(m < &b, "{law:?} {gamma} {scale}: {:?}", run.theta_max_abs);
                    }
                }
            }
        }
    }

    #[test]
    fn adaptation_reduces_the_model_error_of_a_mismatched_start() {
        // The nominal says the strip is twice as sensitive as it is: θ0 = θ*/2. A ±1 mm square
        // wave at 0.5 Hz for 60 s; rms model error over the last 4 s.
        let eq2 = model::paper_model_mm(TS_S).unwrap();
        let last_rms = |law, gamma| {
            let mut c = Mrac::builder(TS_S)
                .gammas([gamma; 4])
                .law(law)
                .nominal_plant(eq2_with_gain(2.0))
                .limit(Limit::none())
                .build()
                .unwrap();
            let run = simulate(&mut c, &eq2, Limit::none(), square_1mm, 60_000);
            rms(&run.e_model[56_000..])
        };
        let fixed = last_rms(AdaptationLaw::MitRule, 0.0); // ≈ 0.102 mm
        for law in [AdaptationLaw::MitRule, AdaptationLaw::Normalized] {
            let adapted = last_rms(law, DEFAULT_GAMMAS[0]); // ≈ 0.048 mm
            assert!(adapted < 0.6 * fixed, "{law:?}: {adapted} vs {fixed}");
        }
    }

    #[test]
    fn the_relaxing_strip_drives_the_command_into_saturation() {
        let strip = relaxing_strip();
        for law in [AdaptationLaw::MitRule, AdaptationLaw::Normalized] {
            let mut c = Mrac::builder(TS_S).law(law).build().unwrap();
            let run = simulate(&mut c, &strip, Limit::default(), |_| 5.0, 30_000);
            let hit = run
                .u_applied
                .iter()
                .position(|&u| u >= 3.0)
                .expect("the drive reaches 3 V within 30 s");
            // Observed: 3 V at 12.47 s; the tip within 0.35 µm of 5 mm from 1 s until then.
            assert!((12_000..13_000).contains(&hit), "{law:?}: {hit}");
            let before = &run.ym[1000..hit];
            assert!(before.iter().all(|y| (y - 5.0).abs() < 0.05), "{law:?}");
            // The command grew the whole time (u ≈ (5/6)(1 + t/4.8) V) ...
            assert!(run.u[1000] < 1.3 && run.u[hit - 1] > 2.9);
            // ... and once clamped the tip relaxes back (≈ 0.13 mm at 30 s).
            assert!(run.ym[29_999] < 1.0, "{law:?}: {}", run.ym[29_999]);
            assert!(
                max_abs(&run.u) < 3.2,
                "no wind-up: the command stays near the limit"
            );
        }
    }

    #[test]
    fn the_normalized_law_stays_bounded_where_the_mit_rule_diverges() {
        let eq2 = model::paper_model_mm(TS_S).unwrap();
        let run = |law, scale| {
            let mut c = Mrac::builder(TS_S)
                .gammas([1e6; 4])
                .law(law)
                .nominal_plant(eq2_with_gain(scale))
                .limit(Limit::none())
                .build()
                .unwrap();
            let run = simulate(&mut c, &eq2, Limit::none(), |_| 1.0, 20_000);
            (run, c)
        };
        // MIT: θ is driven onto the projection bounds and the tip runs away (to ∞ here).
        let (mit, c) = run(AdaptationLaw::MitRule, 1.0);
        assert!(mit.ym.iter().any(|y| !y.is_finite() || y.abs() > 1e3));
        assert!(
            mit.theta_max_abs[..3]
                .iter()
                .any(|&t| t >= DEFAULT_THETA_BOUND)
        );
        assert!(
            mit.u.iter().all(|u| u.is_finite()),
            "the command itself stays finite"
        );
        // The tip passes 1e300 mm; the absurd measurements skip adaptation, not poison θ.
        assert!(mit.ym.iter().any(|y| y.abs() > 1e300));
        assert!(
            c.theta().iter().all(|t| t.is_finite()),
            "θ survives the overflowing measurements"
        );
        // Normalised: bounded and tracking, with the nominal right or off by 2× either way.
        for scale in [1.0, 2.0, 0.5] {
            let (norm, c) = run(AdaptationLaw::Normalized, scale);
            assert!(max_abs(&norm.ym) < 1.2, "{scale}: {}", max_abs(&norm.ym)); // ≤ 1.124
            assert!((1.0 - norm.ym[19_999]).abs() < 0.02, "{scale}");
            assert!(
                c.theta().iter().all(|t| t.abs() < 2.0),
                "{scale}: {:?}",
                c.theta()
            );
        }
    }

    #[test]
    fn a_nan_measurement_holds_the_command_and_is_counted() {
        let mut c = Mrac::builder(TS_S).gammas([0.1; 4]).build().unwrap();
        let mut u = 0.0;
        for k in 0..50 {
            u = c.update(1.0, 0.1 * k as f64);
        }
        let theta = c.theta();
        for (k, bad) in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY]
            .into_iter()
            .enumerate()
        {
            assert_relative_eq!(c.update(1.0, bad), u);
            assert_eq!(c.nan_measurements(), k as u64 + 1);
            for (t, w) in c.theta().iter().zip(theta) {
                assert_relative_eq!(*t, w);
            }
        }
        assert_relative_eq!(c.update(f64::NAN, 5.0), u);
        assert_eq!(c.invalid_references(), 1);
        assert_eq!(c.nan_measurements(), 3);
        // Valid samples resume the law.
        let next = c.update(1.0, 5.0);
        assert!(next.is_finite() && (next - u).abs() > 0.0);
        c.reset();
        assert_eq!(c.nan_measurements(), 0);
        assert_eq!(c.invalid_references(), 0);
    }

    #[test]
    fn reset_restores_the_initial_state() {
        let strip = relaxing_strip();
        let mut c = Mrac::builder(TS_S).gammas([0.01; 4]).build().unwrap();
        let first = simulate(&mut c, &strip, Limit::default(), |_| 5.0, 3000);
        assert!(
            c.theta()
                .iter()
                .zip(c.initial_theta())
                .any(|(a, b)| (a - b).abs() > 0.0),
            "θ adapted"
        );
        c.reset();
        for (t, w) in c.theta().iter().zip(c.initial_theta()) {
            assert_relative_eq!(*t, w);
        }
        let second = simulate(&mut c, &strip, Limit::default(), |_| 5.0, 3000);
        for (a, b) in first.u.iter().zip(&second.u) {
            assert_relative_eq!(*a, *b);
        }
    }

    #[test]
    fn adaptation_freezes_while_the_drive_is_clipped() {
        let strip = relaxing_strip();
        let theta_at = |freeze: bool, n| {
            let mut c = Mrac::builder(TS_S)
                .freeze_when_saturated(freeze)
                .build()
                .unwrap();
            simulate(&mut c, &strip, Limit::default(), |_| 5.0, n);
            c.theta()
        };
        // Saturated from ≈ 12.5 s on.
        let (a, b) = (theta_at(true, 14_000), theta_at(true, 20_000));
        for (x, y) in a.iter().zip(b) {
            assert_relative_eq!(*x, y);
        }
        let (a, b) = (theta_at(false, 14_000), theta_at(false, 20_000));
        assert!(a.iter().zip(b).any(|(x, y)| (x - y).abs() > 1e-9));
    }

    /// The `name` of the `InvalidParameter` a builder fails with.
    fn rejected(b: MracBuilder) -> &'static str {
        match b.build() {
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter { name, .. })) => name,
            other => panic!("expected InvalidParameter, got {other:?}"),
        }
    }

    #[test]
    fn every_bad_setting_is_a_typed_error() {
        let b = || Mrac::builder(TS_S);
        for ts in [0.0, -1e-3, f64::NAN, f64::INFINITY] {
            assert_eq!(rejected(Mrac::builder(ts)), "ts_s");
        }
        // A sample period at which the reference model underflows.
        assert_eq!(rejected(Mrac::builder(1e-300)), "ts_s");
        for (i, name) in GAMMA_NAMES.iter().enumerate() {
            for g in [-1e-3, f64::NAN, f64::INFINITY] {
                let mut gammas = [0.0; 4];
                gammas[i] = g;
                assert_eq!(rejected(b().gammas(gammas)), *name);
            }
        }
        for (wn, zeta, name) in [
            (0.0, 1.0, "natural_frequency_rad_s"),
            (f64::NAN, 1.0, "natural_frequency_rad_s"),
            (20.0, 0.0, "damping"),
            (20.0, -1.0, "damping"),
            (20.0, f64::INFINITY, "damping"),
            (20.0, 1e200, "ts_s"),
        ] {
            assert_eq!(rejected(b().reference_model(wn, zeta)), name);
        }
        let mut bounds = [(-1.0, 1.0); 4];
        bounds[2] = (f64::NAN, 1.0);
        assert_eq!(rejected(b().theta_bounds(bounds)), "theta3_min");
        bounds[2] = (1.0, -1.0);
        assert_eq!(rejected(b().theta_bounds(bounds)), "theta3_max");
        bounds[2] = (-1.0, f64::INFINITY);
        assert_eq!(rejected(b().theta_bounds(bounds)), "theta3_max");
        assert_eq!(rejected(b().initial_theta([0.0, 0.0, 0.0, 2.0])), "theta4");
        assert_eq!(
            rejected(b().initial_theta([f64::NAN, 0.0, 0.0, 0.0])),
            "theta1"
        );
        // θ2* ≈ −0.59 lies outside a ±0.5 box.
        assert_eq!(rejected(b().theta_bounds([(-0.5, 0.5); 4])), "theta2");
        let tf = |num: Vec<f64>, den: Vec<f64>, ts| TransferFunction::new(num, den, ts).unwrap();
        for (plant, name) in [
            (tf(vec![1e-4], vec![1.0, -0.9], TS_S), "nominal_plant_order"),
            (
                tf(vec![1e-4], vec![1.0, -1.9, 0.9], TS_S),
                "nominal_plant_relative_degree",
            ),
            (model::paper_model_mm(2e-3).unwrap(), "nominal_plant_ts_s"),
            (eq2_with_gain(-1.0), "nominal_plant_b1"),
            (
                tf(vec![1e-4, -2e-4], vec![1.0, -1.9, 0.9], TS_S),
                "nominal_plant_zero",
            ),
        ] {
            assert_eq!(rejected(b().nominal_plant(plant)), name);
        }
        // The error names the value.
        let err = b().gammas([0.1, -2.0, 0.1, 0.1]).build().unwrap_err();
        assert!(err.to_string().contains("gamma2 = -2"), "{err}");
    }

    #[test]
    fn accessors_report_the_configuration() {
        let c = Mrac::builder(TS_S)
            .gammas([1.0, 2.0, 3.0, 4.0])
            .law(AdaptationLaw::Normalized)
            .reference_model(15.0, 0.8)
            .freeze_when_saturated(false)
            .build()
            .unwrap();
        assert_relative_eq!(c.ts_s(), TS_S);
        assert_relative_eq!(c.gammas()[3], 4.0);
        assert_eq!(c.law(), AdaptationLaw::Normalized);
        assert_relative_eq!(c.natural_frequency_rad_s(), 15.0);
        assert_relative_eq!(c.damping(), 0.8);
        assert!(!c.freeze_when_saturated());
        assert_eq!(c.limit(), Limit::default());
        assert_eq!(c.nominal_plant(), &model::paper_model_mm(TS_S).unwrap());
        assert_eq!(c.theta_bounds()[3], DEFAULT_THETA4_BOUNDS);
        assert_eq!(c.parameters().len(), 4);
        assert_eq!(AdaptationLaw::default(), AdaptationLaw::MitRule);
    }

    fn gamma() -> impl Strategy<Value = f64> {
        prop_oneof![Just(0.0), 0.0..1.0, 0.0..1e12]
    }

    fn measurement() -> impl Strategy<Value = f64> {
        // Plausible tips (±10 mm), and any finite value at all.
        prop_oneof![-0.01..0.01, prop::num::f64::NORMAL, Just(0.0)]
    }

    proptest! {
        #[test]
        fn outputs_are_finite_and_theta_stays_in_its_bounds(
            gammas in prop::array::uniform4(gamma()),
            normalized in any::<bool>(),
            limited in any::<bool>(),
            samples in prop::collection::vec((-10.0..10.0, measurement()), 1..300),
        ) {
            let law = if normalized { AdaptationLaw::Normalized } else { AdaptationLaw::MitRule };
            let sat = if limited { Limit::default() } else { Limit::none() };
            let mut c = Mrac::builder(TS_S)
                .gammas(gammas)
                .law(law)
                .limit(sat)
                .build()
                .unwrap();
            let bounds = c.theta_bounds();
            for (r, y) in samples {
                let u = c.update(r, y);
                prop_assert!(u.is_finite());
                for (t, (lo, hi)) in c.parameters().iter().zip(bounds) {
                    prop_assert!(t.is_finite() && (lo..=hi).contains(t), "{t} not in [{lo}, {hi}]");
                }
            }
        }
    }
}
