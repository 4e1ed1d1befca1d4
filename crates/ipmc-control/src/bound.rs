//! The hold-time bound: the longest any controller can hold a setpoint under the drive limit.
//!
//! For a discrete plant from rest, a setpoint `r`, a band `±δ`, the limit `|u| ≤ L` and a
//! settling allowance `T_s` during which the output is free, the bound `T*` is the largest `T`
//! for which some input sequence within the limit keeps `|y[k] − r| ≤ δ` (mm) for every sample
//! `T_s ≤ k·ts ≤ T`. No controller — PID, MRAC, MPC, or one not yet invented — can hold
//! longer on that plant, so it says whether a better controller can help at all.
//!
//! [`hold_bound`] computes, for a horizon of K samples, the least peak voltage `v(K)` that keeps
//! the band to sample K — a linear program (minimise `t` subject to `|u| ≤ t` and the band)
//! solved by the pure-Rust interior-point solver [clarabel]. `v(K)` grows with K (an input that
//! holds to K holds to any earlier sample), and `T*` is the last K with `v(K) ≤ L`: found by
//! extrapolation, then regula falsi on `v` — a handful of solves, where a bisection on
//! feasibility alone would need one per bit.
//!
//! # Conditioned at any sample period
//! The program is posed sparsely in state space (`x[k+1] = x[k] + E x[k] + B u[k]` as
//! equalities, the band on `C x`) on the **delta-operator realisation** of the plant
//! (`δ = (z − 1)/ts`, from the exact double-double Taylor shift of its polynomials to
//! `w = z − 1`, states scaled to order one). The `z`-domain controllable canonical form used
//! before makes the output the difference of states `τ/ts` times larger than it (5 000× at
//! 1 ms for τr = 4.8 s): the interior-point method lost the output, reported a numerically
//! failed solve as infeasible, and the search took it for the end of the hold (9.1 s at 5 ms,
//! 1.9 s at 1 ms, "cannot be held" at 0.1 ms, for a true 14.4 s). In `δ` the states are the
//! continuous-time companion form's, whatever `ts`.
//!
//! Why this and not the alternatives: the input-only (Toeplitz, `y = T(h)·u`) program has no
//! ill-conditioned states but is dense — `K²/2` ≈ 10⁸ non-zeros at 1 ms, beyond any interior-
//! point budget here; a time-scaled (coarser) problem is a different plant. The delta basis
//! keeps the sparse program (O(K) non-zeros) and the exact plant. A blocked coarse problem (the
//! same plant, input held over 10 ms blocks, band at block ends) is still used, but only to
//! *guess* where T* is at fine periods; it decides nothing.
//!
//! # Checked, not believed
//! Every horizon the search decides is decided by evidence checked against the plant itself,
//! not by a solver status:
//! - **held**: the solver's input, clamped to `|u| ≤ L`, is simulated by the plant's own
//!   simulator ([`TransferFunction::simulator`], not the program's matrix) and must stay within
//!   `δ` + [`HoldBound::witness_tolerance_mm`] on every held sample (the simulator's error bound,
//!   ~3e-8 mm on the strips; the program is solved for a band tightened by that and by its own
//!   tolerance, so the witness is normally strictly inside);
//! - **not held**: the band rows' multipliers `w` (a dual solution, or a Farkas ray when no
//!   input at all holds) form a [`Certificate`]: any input held in the band has
//!   `max|u| ≥ (r·Σw − δ‖w‖₁)/‖Tᵀw‖₁`, with `Tᵀw` recomputed by the plant's simulator run on `w`
//!   reversed in time and the simulator's error bound taken off; it must exceed L
//!   ([`certified_peak_v`]).
//!
//! If neither check passes (after retries with tighter tolerances and iterative refinement),
//! the answer is [`Error::Solver`] naming the horizon — never a shorter bound. So `T*` comes
//! with a witness that holds to `T*` and a certificate that `T* + ts` cannot be held (none when
//! the longest horizon searched is held: [`HoldBound::held_to_horizon`]). The search only
//! moves on decided sides, so it cannot stop while the witness is below the limit.
//!
//! ```
//! use ipmc_control::{bound::{HoldProblem, hold_bound}, metrics::Band};
//! use ipmc_plant::IpmcModel;
//!
//! // The fully relaxing strip: K = 6 mm/V, τ1 = 0.114 s, β = 1, τr = 4.8 s, at 10 ms.
//! let plant = IpmcModel::default().discretize(0.01)?;
//! let problem = HoldProblem::builder(plant, 5.0)
//!     .band(Band::mm(0.1)?)
//!     .settle_s(0.5)
//!     .build()?;
//! let b = hold_bound(&problem)?;
//! let t = b.bound_s.expect("5 mm can be held");
//! // Exact tracking from t = 0 would reach 3 V at τr(L·K/r − 1) = 12.48 s; pre-biasing the
//! // slow relaxation during the settling window buys more.
//! assert!(t > 12.48 && t < 16.0, "{t}");
//! # Ok::<(), ipmc_control::Error>(())
//! ```

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use ipmc_plant::{DiscreteSystem, Limit, StateSpace, TransferFunction};

use crate::metrics::Band;
use crate::realization::DeltaRealization;
use crate::sparse::Columns;
use crate::{Error, Result};
use ipmc_plant::InvalidParameter;

/// Longest horizon searched by default (s): beyond it a hold is reported as
/// [`HoldBound::held_to_horizon`].
pub const DEFAULT_MAX_HORIZON_S: f64 = 120.0;

/// A hold-time problem, checked once when built ([`HoldProblem::builder`]).
#[derive(Debug, Clone, PartialEq)]
pub struct HoldProblem {
    plant: TransferFunction,
    r_mm: f64,
    band: Band,
    band_mm: f64,
    settle_s: f64,
    limit: Limit,
    limit_v: f64,
    max_horizon_s: f64,
}

/// The settings of a [`HoldProblem`]: plain setters, checked together by
/// [`HoldProblemBuilder::build`].
#[derive(Debug, Clone, PartialEq)]
pub struct HoldProblemBuilder {
    plant: TransferFunction,
    r_mm: f64,
    band: Band,
    settle_s: f64,
    limit: Limit,
    max_horizon_s: f64,
}

impl HoldProblemBuilder {
    /// The hold band (default [`Band::PAPER`], ±2 % of |r|).
    pub fn band(mut self, band: Band) -> Self {
        self.band = band;
        self
    }

    /// The settling allowance (s): the output is free before it. Default 0.5 s.
    pub fn settle_s(mut self, settle_s: f64) -> Self {
        self.settle_s = settle_s;
        self
    }

    /// The drive limit, symmetric: |u| ≤ L. Default the paper's ±3 V.
    pub fn limit(mut self, limit: Limit) -> Self {
        self.limit = limit;
        self
    }

    /// The longest horizon searched (s). Default [`DEFAULT_MAX_HORIZON_S`].
    pub fn max_horizon_s(mut self, max_horizon_s: f64) -> Self {
        self.max_horizon_s = max_horizon_s;
        self
    }

    /// Checks every setting.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `r_mm` (finite, ≠ 0), `plant` (strictly proper:
    /// its output may not depend on the present input), `settle_s` (finite, ≥ 0), `limit`
    /// (finite and symmetric, ±L) or `max_horizon_s` (finite, > the
    /// settling allowance).
    pub fn build(self) -> Result<HoldProblem> {
        let r_mm = self.r_mm;
        InvalidParameter::check("r_mm", r_mm, "a finite, non-zero setpoint (mm)", |v| {
            v != 0.0
        })?;
        let d = StateSpace::from_tf(&self.plant).d();
        if d != 0.0 {
            return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "plant",
                value: d,
                expected: "a strictly proper plant (zero direct feedthrough D)",
            }));
        }
        let settle_s =
            InvalidParameter::check("settle_s", self.settle_s, "a finite value >= 0 (s)", |v| {
                v >= 0.0
            })?;
        let limit_v = symmetric_limit_v(self.limit)?;
        let max_horizon_s = InvalidParameter::check(
            "max_horizon_s",
            self.max_horizon_s,
            "a finite value > settle_s (s)",
            |v| v > settle_s,
        )?;
        Ok(HoldProblem {
            band_mm: self.band.half_width_mm(r_mm),
            plant: self.plant,
            r_mm,
            band: self.band,
            settle_s,
            limit: self.limit,
            limit_v,
            max_horizon_s,
        })
    }
}

/// L of a limit ±L, finite (the bound's and the MPC's programs need one).
pub(crate) fn symmetric_limit_v(limit: Limit) -> Result<f64> {
    let l = limit.max_v();
    Ok(InvalidParameter::check(
        "limit",
        l,
        "a finite, symmetric limit ±L, L > 0 (V)",
        |v| v > 0.0 && limit.min_v().to_bits() == (-v).to_bits(),
    )?)
}

impl HoldProblem {
    /// The settings of the problem for the plant (strictly proper, the tip in mm per volt)
    /// and the setpoint (mm); defaults: band ±2 % of |r|, settle 0.5 s, limit ±3 V, horizon
    /// [`DEFAULT_MAX_HORIZON_S`].
    pub fn builder(plant: TransferFunction, r_mm: f64) -> HoldProblemBuilder {
        HoldProblemBuilder {
            plant,
            r_mm,
            band: Band::PAPER,
            settle_s: 0.5,
            limit: Limit::default(),
            max_horizon_s: DEFAULT_MAX_HORIZON_S,
        }
    }

    /// The problem with every default ([`HoldProblem::builder`]).
    ///
    /// # Errors
    /// As [`HoldProblemBuilder::build`].
    pub fn new(plant: TransferFunction, r_mm: f64) -> Result<Self> {
        Self::builder(plant, r_mm).build()
    }

    /// The band.
    pub fn band(&self) -> Band {
        self.band
    }

    /// The limit.
    pub fn limit(&self) -> Limit {
        self.limit
    }

    /// The setpoint (mm).
    pub fn r_mm(&self) -> f64 {
        self.r_mm
    }

    /// The band half-width (mm).
    pub fn band_mm(&self) -> f64 {
        self.band_mm
    }

    /// The settling allowance (s).
    pub fn settle_s(&self) -> f64 {
        self.settle_s
    }

    /// The limit L (V) of ±L.
    pub fn limit_v(&self) -> f64 {
        self.limit_v
    }

    /// The plant.
    pub fn plant(&self) -> &TransferFunction {
        &self.plant
    }

    /// The longest horizon searched, in seconds.
    pub fn max_horizon_s(&self) -> f64 {
        self.max_horizon_s
    }
}

/// Relative accuracy claimed for the plant's own simulation ([`TransferFunction::simulator`])
/// of a convolution `Σ h[k−j] v[j]`: its error is at most `SIMULATION_REL_TOL·‖h‖₁·max|v|`.
/// The transposed direct form and the delta-operator realisation agree to ~1e-11 of the output
/// on the order-2 strips even at 0.1 ms (the realisation's test), so 1e-9 leaves a factor 100.
/// It sets the tolerance of the witness check and the margin of the certificate.
pub const SIMULATION_REL_TOL: f64 = 1e-9;

/// The evidence that no input within the limit holds the band to sample `samples`: band-row
/// multipliers `w` (a dual ray of the linear program) such that
/// `(r·Σw − δ·‖w‖₁) / ‖Tᵀw‖₁ > L`, with `T` the plant's convolution (Toeplitz) matrix.
///
/// Why it proves infeasibility: for any input held in the band, `Σ w_k y_k ≥ r·Σw − δ‖w‖₁`
/// (each `y_k` is within δ of r) while `Σ w_k y_k = Σ_j (Tᵀw)_j u_j ≤ max|u|·‖Tᵀw‖₁`; so
/// every such input has `max|u|` at least the ratio. The check ([`certified_peak_v`]) computes
/// `Tᵀw` by running the plant's own simulator on `w` reversed in time — not from the linear
/// program's matrix — and takes the simulation's error bound off the ratio.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct Certificate {
    /// The horizon proved infeasible (K* + 1, or the first held sample when nothing can be
    /// held).
    pub samples: usize,
    /// The first held sample: `w[i]` multiplies the band row of sample `first_sample + i`.
    pub first_sample: usize,
    /// The multipliers, one per held sample `first_sample..=samples`.
    pub w: Vec<f64>,
    /// The least peak voltage the certificate proves necessary ([`certified_peak_v`]): more
    /// than the limit.
    pub peak_lower_bound_v: f64,
}

/// The answer of [`hold_bound`]: the bound with its evidence, both checked before it is
/// returned.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct HoldBound {
    /// T* (s): the last instant the output can be kept in the band, `K*·ts`; `None` when the
    /// setpoint cannot be brought into the band by the end of the settling allowance at all.
    pub bound_s: Option<f64>,
    /// K*: the last sample index held (0 with `bound_s = None`).
    pub samples: usize,
    /// True when the hold reached the longest horizon searched (the bound is at least that;
    /// there is no certificate then).
    pub held_to_horizon: bool,
    /// The witness (V), `u[0..K*)`: the least-peak input that holds the band to K*, clamped
    /// to the limit; empty when nothing can be held.
    pub u: Vec<f64>,
    /// Its output y (mm), `y[0..=K*]`, simulated by the plant's own simulator.
    pub y_mm: Vec<f64>,
    /// The witness's peak |u| (V), ≤ the limit.
    pub witness_peak_v: f64,
    /// The witness's worst band excursion over the held samples, `max |y − r| − δ` (mm):
    /// ≤ [`HoldBound::witness_tolerance_mm`] (negative: strictly inside the band).
    pub witness_excursion_mm: f64,
    /// The tolerance the witness was checked to (mm): the simulator's error bound
    /// `SIMULATION_REL_TOL·‖h‖₁·L` ([`SIMULATION_REL_TOL`]).
    pub witness_tolerance_mm: f64,
    /// The proof that K* + 1 cannot be held (`None` with [`HoldBound::held_to_horizon`]).
    pub certificate: Option<Certificate>,
    /// Linear programs solved.
    pub solves: usize,
}

/// The first sample the band applies to.
fn first_held(problem: &HoldProblem, ts: f64) -> usize {
    (problem.settle_s / ts - 1e-9).ceil().max(0.0) as usize
}

/// `y[0..=u.len()]` (mm) of `u` through the plant's own simulator.
fn simulate_mm(problem: &HoldProblem, u: &[f64]) -> Vec<f64> {
    let mut sim = problem.plant.simulator();
    let mut y = Vec::with_capacity(u.len() + 1);
    for &v in u {
        y.push(DiscreteSystem::output(&sim));
        DiscreteSystem::step(&mut sim, v);
    }
    y.push(DiscreteSystem::output(&sim));
    y
}

/// `‖h‖₁` over the first `k` Markov parameters (mm per V), from the plant's simulator.
fn impulse_l1_mm(problem: &HoldProblem, k: usize) -> f64 {
    let mut sim = problem.plant.simulator();
    DiscreteSystem::step(&mut sim, 1.0);
    let mut sum = 0.0;
    for _ in 0..k {
        sum += DiscreteSystem::output(&sim).abs();
        DiscreteSystem::step(&mut sim, 0.0);
    }
    sum
}

/// The worst band excursion `max |y_mm[k] − r| − δ` over the held samples `first..=K`
/// (`−δ` … if none).
fn excursion_mm(problem: &HoldProblem, y_mm: &[f64], first: usize) -> f64 {
    y_mm.iter()
        .skip(first)
        .map(|y| (y - problem.r_mm).abs() - problem.band_mm)
        .fold(-problem.band_mm, f64::max)
}

/// Checks `certificate` against `problem` from scratch and returns the least peak voltage it
/// proves necessary to hold the band to `certificate.samples` (compare with the limit).
///
/// `Tᵀw` is the plant's response to `w` reversed in time (`(Tᵀw)_j = Σ_k h[k−j] w_k`), run
/// through the plant's own simulator; the ratio is taken conservatively: the numerator
/// lowered by the rounding of its sums, the denominator raised by the simulator's error
/// bound ([`SIMULATION_REL_TOL`]). Returns 0 when the certificate proves nothing (wrong
/// length, a first sample before 1, a non-positive numerator).
pub fn certified_peak_v(problem: &HoldProblem, certificate: &Certificate) -> f64 {
    let k = certificate.samples;
    let first = certificate.first_sample;
    let w = &certificate.w;
    if first == 0 || first > k || w.len() != k + 1 - first || w.iter().any(|v| !v.is_finite()) {
        return 0.0;
    }
    // Reversed in time: v[i] = w at sample K − i (zero before the first held sample).
    let mut sim = problem.plant.simulator();
    let mut den = 0.0;
    for i in 0..=k {
        // g_j for j = K − i is the output before the i-th input (strictly proper plant).
        if i >= 1 {
            den += DiscreteSystem::output(&sim).abs();
        }
        let sample = k - i;
        let v = if sample >= first {
            w[sample - first]
        } else {
            0.0
        };
        DiscreteSystem::step(&mut sim, v);
    }
    let w_l1: f64 = w.iter().map(|v| v.abs()).sum();
    let w_sum: f64 = w.iter().sum();
    let (r, delta) = (problem.r_mm, problem.band_mm);
    let n = (k + 1) as f64;
    let num = r * w_sum - delta * w_l1 - 4.0 * n * f64::EPSILON * (r.abs() + delta) * w_l1;
    let den = den * (1.0 + 4.0 * n * f64::EPSILON)
        + SIMULATION_REL_TOL * w_l1 * impulse_l1_mm(problem, k);
    if num.is_nan() || num <= 0.0 {
        0.0
    } else if den > 0.0 {
        num / den
    } else {
        f64::INFINITY
    }
}

/// An input that holds the band, its simulated output, peak and worst excursion.
struct Witness {
    u: Vec<f64>,
    y_mm: Vec<f64>,
    peak: f64,
    excursion: f64,
}

/// What one horizon's linear program established.
enum Verdict {
    /// Held, with the witness.
    Held(Witness),
    /// Not held, with the certificate.
    NotHeld(Certificate),
}

/// One horizon's answer: the verdict and the least peak voltage the solver found (for the
/// search's interpolation; infinite when no input at all holds the band).
struct Step {
    verdict: Verdict,
    v: f64,
}

/// The hold problem at one horizon after another: the realisation, and the check of every
/// answer.
struct Oracle<'a> {
    problem: &'a HoldProblem,
    real: DeltaRealization,
    first: usize,
    tolerance_mm: f64,
    solves: usize,
}

/// Solver settings tried in turn at a horizon until its answer is certified.
const ATTEMPTS: [Attempt; 3] = [
    // Fast: iterative refinement of the KKT solves off (it is half the time of a solve at
    // 1 ms, and the answer is checked anyway).
    Attempt {
        tol: 1e-8,
        shrink: 1.0,
        refine: false,
    },
    Attempt {
        tol: 1e-10,
        shrink: 1.0,
        refine: true,
    },
    Attempt {
        tol: 1e-10,
        shrink: 2.0,
        refine: true,
    },
];

/// One set of solver settings ([`ATTEMPTS`]).
#[derive(Debug, Clone, Copy)]
struct Attempt {
    /// Clarabel's feasibility and gap tolerances.
    tol: f64,
    /// The band is tightened by this many witness tolerances for the witness's solve.
    shrink: f64,
    /// Iterative refinement of the KKT solves.
    refine: bool,
}

impl Oracle<'_> {
    /// Decides horizon `k`, certified either way.
    fn decide(&mut self, k: usize) -> Result<Step> {
        let limit = self.problem.limit_v;
        let mut last = String::new();
        let scale = self.problem.r_mm.abs() + self.problem.band_mm;
        // The band of the witness's solve is tightened by the witness tolerance and the
        // solver's own (relative to the band rows' right-hand side), and by what a previous
        // attempt's input was found to overshoot in simulation.
        let mut overshoot = 0.0;
        for attempt in ATTEMPTS {
            let (tol, shrink) = (attempt.tol, attempt.shrink);
            self.solves += 1;
            let tighten = shrink * self.tolerance_mm + 4.0 * tol * scale + 2.0 * overshoot;
            let band = (self.problem.band_mm - tighten).max(0.5 * self.problem.band_mm);
            let lp = min_peak(&self.real, self.problem, self.first, k, band, attempt)?;
            let v = lp.peak;
            if let Some(u) = lp.u {
                let peak = u.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                // A peak above the limit by no more than the solver's tolerance is clamped:
                // the simulated output then says whether it still holds.
                if peak <= limit * (1.0 + 10.0 * tol) {
                    let u: Vec<f64> = u.iter().map(|v| v.clamp(-limit, limit)).collect();
                    let y_mm = simulate_mm(self.problem, &u);
                    let excursion = excursion_mm(self.problem, &y_mm, self.first);
                    if excursion <= self.tolerance_mm {
                        let peak = u.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                        return Ok(Step {
                            verdict: Verdict::Held(Witness {
                                u,
                                y_mm,
                                peak,
                                excursion,
                            }),
                            v,
                        });
                    }
                    overshoot += excursion.max(0.0);
                    last = format!(
                        "the solver's input (peak {peak} V) leaves the band by {excursion:e} mm in simulation"
                    );
                }
            }
            if let Some(w) = lp.w {
                let mut cert = Certificate {
                    samples: k,
                    first_sample: self.first,
                    w,
                    peak_lower_bound_v: 0.0,
                };
                let bound = certified_peak_v(self.problem, &cert);
                if bound > limit {
                    cert.peak_lower_bound_v = bound;
                    return Ok(Step {
                        verdict: Verdict::NotHeld(cert),
                        v,
                    });
                }
                if last.is_empty() {
                    last = format!(
                        "least peak {v} V, but the dual proves only {bound} V against the limit {limit} V"
                    );
                }
            }
        }
        Err(Error::Solver {
            reason: format!(
                "horizon {k} samples could not be certified either way ({last}): the least peak voltage is within the solver's tolerance of the limit"
            ),
        })
    }
}

/// One side of a horizon: held (with `H`) or not held (with `N`).
enum Side<H, N> {
    Held(H),
    NotHeld(N),
}

/// The search's outcome: the last held horizon and its evidence, and the first not held one
/// (`None` when the longest horizon is held).
struct Bracket<H, N> {
    lo: usize,
    held: H,
    hi: Option<(usize, N)>,
}

/// Finds the last K in `start..=k_max` that `eval` holds, `start` being held (`v_start` its
/// least peak). `eval(k)` returns the least peak found at k (for interpolation) and the side.
/// v(K) grows with K; from `guess` (a horizon and the slope dv/dK) or else from `start` with a
/// first step of `step`, the search extrapolates v to the limit until the answer changes, then
/// closes the bracket by regula falsi on v (nearly linear in K for a relaxing strip), bisecting
/// whenever a side is kept twice (the Illinois rule's purpose). Only a decided side moves the
/// bracket, so the search cannot stop while the held side stays below the limit.
#[allow(clippy::too_many_arguments)]
fn search<H, N>(
    start: usize,
    v_start: f64,
    held_start: H,
    k_max: usize,
    limit: f64,
    guess: Option<(usize, f64)>,
    mut step: usize,
    mut eval: impl FnMut(usize) -> Result<(f64, Side<H, N>)>,
) -> Result<Bracket<H, N>> {
    let (mut lo, mut v_lo, mut held) = (start, v_start, held_start);
    let mut hi: Option<(usize, f64, N)> = None;
    let mut slope = guess.map_or(f64::NAN, |g| g.1);
    let mut next = guess.map(|g| g.0.clamp(start + 1, k_max.max(start + 1)));
    // Extrapolation until the answer changes.
    while hi.is_none() && lo < k_max {
        let k = next.take().unwrap_or(lo + step).clamp(lo + 1, k_max);
        let (v, side) = eval(k)?;
        match side {
            Side::Held(h) => {
                let seen = (v - v_lo) / (k - lo) as f64;
                if seen.is_finite() && seen > 0.0 && (slope.is_nan() || slope <= 0.0) {
                    slope = seen;
                }
                lo = k;
                v_lo = v;
                held = h;
                let jump = if slope > 0.0 && v.is_finite() {
                    ((limit - v) / slope).ceil().max(1.0) as usize
                } else {
                    2 * step
                };
                // Growing by at most ×4 per try: the slope of the initial transient
                // underestimates the later one less than an overshoot to a long horizon costs.
                step = jump.min(4 * step).max(1);
            }
            Side::NotHeld(n) => {
                hi = Some((k, v, n));
            }
        }
        // A guess that lands above the bound: step down from it by the slope, doubling.
        let mut down = 1usize;
        while let Some((k_hi, v_hi, _)) = &hi {
            if *k_hi - lo <= 1 || guess.is_none() || lo != start {
                break;
            }
            let back = if slope > 0.0 && v_hi.is_finite() {
                (((v_hi - limit) / slope).ceil().max(1.0) as usize).saturating_mul(down)
            } else {
                (k_hi - lo) / 2
            };
            let k = k_hi.saturating_sub(back.max(1)).max(lo + 1);
            let (v, side) = eval(k)?;
            match side {
                Side::Held(h) => {
                    lo = k;
                    v_lo = v;
                    held = h;
                }
                Side::NotHeld(n) => hi = Some((k, v, n)),
            }
            down *= 2;
        }
    }
    let Some((mut k_hi, mut v_hi, mut n_hi)) = hi else {
        return Ok(Bracket { lo, held, hi: None });
    };
    let mut kept = 0i32; // +: lo kept repeatedly, −: hi kept repeatedly
    while k_hi - lo > 1 {
        let frac = if v_hi.is_finite() && v_hi > v_lo && v_lo.is_finite() {
            ((limit - v_lo) / (v_hi - v_lo)).clamp(0.0, 1.0)
        } else {
            0.5
        };
        let mut k = lo + (frac * (k_hi - lo) as f64).round() as usize;
        if kept.abs() >= 2 {
            k = lo + (k_hi - lo) / 2;
            kept = 0;
        }
        let k = k.clamp(lo + 1, k_hi - 1);
        let (v, side) = eval(k)?;
        match side {
            Side::Held(h) => {
                lo = k;
                v_lo = v;
                held = h;
                kept = if kept < 0 { -1 } else { kept - 1 };
            }
            Side::NotHeld(n) => {
                k_hi = k;
                v_hi = v;
                n_hi = n;
                kept = if kept > 0 { 1 } else { kept + 1 };
            }
        }
    }
    Ok(Bracket {
        lo,
        held,
        hi: Some((k_hi, n_hi)),
    })
}

/// Sample periods below this get a first, uncertified estimate of K* from the same plant
/// driven by an input held over blocks of `COARSE_PERIOD_S` (and the band checked at block
/// ends only): ~1 500 variables instead of 14 400 at 1 ms.
const COARSE_PERIOD_S: f64 = 0.01;

/// An estimate of K* and of dv/dK near it (per fine sample) from the blocked problem, or
/// `None` when it gives none (the search then starts from the first held sample).
fn coarse_estimate(
    problem: &HoldProblem,
    real: &DeltaRealization,
    first: usize,
    k_max: usize,
) -> Result<Option<(usize, f64)>> {
    let ts = problem.plant.ts_s();
    let m = (COARSE_PERIOD_S / ts).round() as usize;
    if m < 2 {
        return Ok(None);
    }
    let coarse = real.blocked(m);
    let first_c = first.div_ceil(m).max(1);
    let k_max_c = k_max / m;
    if k_max_c <= first_c {
        return Ok(None);
    }
    let attempt = Attempt {
        tol: 1e-7,
        shrink: 0.0,
        refine: false,
    };
    let peak = |k: usize| -> Result<f64> {
        let lp = min_peak(&coarse, problem, first_c, k, problem.band_mm, attempt)?;
        Ok(if lp.u.is_some() { lp.peak } else { f64::NAN })
    };
    let limit = problem.limit_v;
    let v0 = peak(first_c)?;
    if v0.is_nan() || v0 > limit {
        return Ok(None);
    }
    let mut values = std::collections::BTreeMap::new();
    values.insert(first_c, v0);
    let step = ((1.0 / (ts * m as f64)).round() as usize).max(1);
    let bracket = search(first_c, v0, (), k_max_c, limit, None, step, |k| {
        let v = peak(k)?;
        if v.is_nan() {
            return Err(Error::Solver {
                reason: "coarse estimate".into(),
            });
        }
        values.insert(k, v);
        Ok((
            v,
            if v <= limit {
                Side::Held(())
            } else {
                Side::NotHeld(())
            },
        ))
    });
    let Ok(Bracket {
        lo,
        hi: Some((hi, ())),
        ..
    }) = bracket
    else {
        return Ok(None);
    };
    let (v_lo, v_hi) = (values[&lo], values[&hi]);
    if !(v_hi.is_finite() && v_hi > v_lo) {
        return Ok(None);
    }
    let slope = (v_hi - v_lo) / m as f64;
    let k = (lo as f64 + (limit - v_lo) / (v_hi - v_lo)) * m as f64;
    Ok(Some((k.floor() as usize, slope)))
}

/// Computes the hold-time bound of `problem` (see the module docs): every horizon the search
/// decides is certified — held by a witness simulated through the plant, or not held by a
/// [`Certificate`] checked against the plant ([`certified_peak_v`]).
///
/// # Errors
/// [`Error::Solver`] if a horizon can be neither certified held nor certified not held (the
/// solver failed, or the least peak voltage is within its tolerance of the limit); it names
/// the horizon and what was found. Never a shorter bound.
pub fn hold_bound(problem: &HoldProblem) -> Result<HoldBound> {
    let ts = problem.plant.ts_s();
    let k_s = first_held(problem, ts);
    let k_max = ((problem.max_horizon_s / ts) + 1e-9).floor() as usize;
    // k_s = 0 constrains y[0] = 0 itself: the first held sample is 1 at the earliest.
    let start = k_s.max(1);
    let real = DeltaRealization::from_tf(&problem.plant, k_max)?;
    let tolerance_mm =
        SIMULATION_REL_TOL * impulse_l1_mm(problem, k_max.min(1 << 22)) * problem.limit_v;
    let mut oracle = Oracle {
        problem,
        real,
        first: start,
        tolerance_mm,
        solves: 0,
    };
    let limit = problem.limit_v;
    let first = oracle.decide(start)?;
    let (v_start, witness) = match first.verdict {
        Verdict::NotHeld(cert) => {
            return Ok(HoldBound {
                bound_s: None,
                samples: 0,
                held_to_horizon: false,
                u: Vec::new(),
                y_mm: Vec::new(),
                witness_peak_v: 0.0,
                witness_excursion_mm: 0.0,
                witness_tolerance_mm: tolerance_mm,
                certificate: Some(cert),
                solves: oracle.solves,
            });
        }
        Verdict::Held(w) => (first.v, w),
    };
    let guess = coarse_estimate(problem, &oracle.real, start, k_max)?;
    let step = ((1.0 / ts).round() as usize).max(1);
    let bracket = search(start, v_start, witness, k_max, limit, guess, step, |k| {
        let s = oracle.decide(k)?;
        Ok((
            s.v,
            match s.verdict {
                Verdict::Held(w) => Side::Held(w),
                Verdict::NotHeld(c) => Side::NotHeld(c),
            },
        ))
    })?;
    let Witness {
        u,
        y_mm,
        peak,
        excursion,
    } = bracket.held;
    Ok(HoldBound {
        bound_s: Some(bracket.lo as f64 * ts),
        samples: bracket.lo,
        held_to_horizon: bracket.hi.is_none(),
        u,
        y_mm,
        witness_peak_v: peak,
        witness_excursion_mm: excursion,
        witness_tolerance_mm: tolerance_mm,
        certificate: bracket.hi.map(|(_, c)| c),
        solves: oracle.solves,
    })
}

/// A horizon's linear program, solved: the least peak found, the input (when solved) and the
/// band rows' multipliers (a dual solution or a Farkas ray), `w_k = z⁻_k − z⁺_k`.
struct LpAnswer {
    peak: f64,
    u: Option<Vec<f64>>,
    w: Option<Vec<f64>>,
}

/// The least peak voltage max|u| with which a band of half-width `band_mm` can be held on
/// samples `first..=k` (1 ≤ first ≤ k), posed on the delta-operator realisation `real`.
fn min_peak(
    real: &DeltaRealization,
    p: &HoldProblem,
    first: usize,
    k: usize,
    band_mm: f64,
    attempt: Attempt,
) -> Result<LpAnswer> {
    let tol = attempt.tol;
    let n = real.n;
    let (e, b, c) = (&real.e, &real.b, &real.c);
    // Variables: u[0..k), x[1..=k] (n each), then the peak t. Rows: k·n equalities
    // x[j+1] − (I + E) x[j] − B u[j] = 0, then ±u[j] − t ≤ 0, then two band rows per held
    // sample. Minimise t.
    let n_held = k + 1 - first;
    let n_var = k + k * n + 1;
    let n_eq = k * n;
    let n_box = 2 * k;
    let n_band = 2 * n_held;
    let m = n_eq + n_box + n_band;
    let band_row = |j: usize| (j >= first).then(|| n_eq + n_box + 2 * (j - first));
    let nnz = k * (n + 2) + k * n * (n + 3) + n_box;
    let mut a_mat = Columns::new(m, n_var, nnz);
    for j in 0..k {
        for (r, &br) in b.iter().enumerate() {
            if br != 0.0 {
                a_mat.push(j * n + r, -br);
            }
        }
        a_mat.push_pair(n_eq + 2 * j, 1.0);
        a_mat.end_column();
    }
    for j in 1..=k {
        for q in 0..n {
            a_mat.push((j - 1) * n + q, 1.0);
            if j < k {
                for r in 0..n {
                    let a_rq = e[r * n + q] + if r == q { 1.0 } else { 0.0 };
                    if a_rq != 0.0 {
                        a_mat.push(j * n + r, -a_rq);
                    }
                }
            }
            if let Some(row) = band_row(j)
                && c[q] != 0.0
            {
                a_mat.push_pair(row, c[q]);
            }
            a_mat.end_column();
        }
    }
    for j in 0..n_box {
        a_mat.push(n_eq + j, -1.0);
    }
    a_mat.end_column();
    let a_mat = a_mat.build();
    let mut rhs = vec![0.0; m];
    for i in 0..n_held {
        rhs[n_eq + n_box + 2 * i] = p.r_mm + band_mm;
        rhs[n_eq + n_box + 2 * i + 1] = -(p.r_mm - band_mm);
    }
    let p_mat = CscMatrix::<f64>::zeros((n_var, n_var));
    let mut q = vec![0.0; n_var];
    q[n_var - 1] = 1.0;
    let cones = [
        SupportedConeT::ZeroConeT(n_eq),
        SupportedConeT::NonnegativeConeT(n_box + n_band),
    ];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(200)
        .tol_feas(tol)
        .tol_gap_abs(tol)
        .tol_gap_rel(tol)
        .tol_infeas_abs(tol)
        .tol_infeas_rel(tol)
        .iterative_refinement_enable(attempt.refine)
        .build()
        .map_err(|e| Error::Solver {
            reason: e.to_string(),
        })?;
    let mut solver =
        DefaultSolver::new(&p_mat, &q, &a_mat, &rhs, &cones, settings).map_err(|e| {
            Error::Solver {
                reason: format!("horizon {k} samples: {e}"),
            }
        })?;
    solver.solve();
    let z = &solver.solution.z;
    let w = || -> Vec<f64> {
        (0..n_held)
            .map(|i| z[n_eq + n_box + 2 * i + 1] - z[n_eq + n_box + 2 * i])
            .collect()
    };
    Ok(match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            let x = &solver.solution.x;
            LpAnswer {
                peak: x[n_var - 1],
                u: Some(x[..k].to_vec()),
                w: Some(w()),
            }
        }
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => LpAnswer {
            peak: f64::INFINITY,
            u: None,
            w: Some(w()),
        },
        // Anything else (iteration limit, numerical trouble): no evidence either way, but the
        // iterate's multipliers may still certify; the caller decides.
        _ => LpAnswer {
            peak: f64::NAN,
            u: None,
            w: Some(w()),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipmc_plant::IpmcModel;

    #[test]
    fn settings_are_checked() {
        let plant = IpmcModel::default().discretize(0.01).unwrap();
        let p = HoldProblem::builder(plant.clone(), 5.0);
        let named = |b: HoldProblemBuilder| match b.build() {
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter { name, .. })) => name,
            other => panic!("{other:?}"),
        };
        assert_eq!(named(p.clone().settle_s(f64::NAN)), "settle_s");
        assert_eq!(named(p.clone().limit(Limit::none())), "limit");
        assert_eq!(
            named(p.clone().limit(Limit::new(-1.0, 3.0).unwrap())),
            "limit"
        );
        assert_eq!(named(p.clone().max_horizon_s(0.1)), "max_horizon_s");
        assert!(HoldProblem::new(plant, 0.0).is_err());
        let improper = TransferFunction::new(vec![1.0, 0.5], vec![1.0, -0.5], 0.01).unwrap();
        assert!(matches!(
            HoldProblem::new(improper, 5.0),
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "plant",
                ..
            }))
        ));
    }

    #[test]
    fn an_unreachable_setpoint_has_no_hold() {
        // 3 V × 6 mm/V = 18 mm at most: 20 mm cannot be reached.
        let plant = IpmcModel::default().discretize(0.01).unwrap();
        let p = HoldProblem::new(plant, 20.0).unwrap();
        let b = hold_bound(&p).unwrap();
        assert_eq!((b.bound_s, b.samples), (None, 0));
        assert!(b.u.is_empty());
    }

    #[test]
    fn a_non_relaxing_plant_holds_to_the_horizon() {
        let plant = IpmcModel::builder()
            .beta(0.0)
            .build()
            .unwrap()
            .discretize(0.05)
            .unwrap();
        let p = HoldProblem::builder(plant, 5.0)
            .max_horizon_s(20.0)
            .build()
            .unwrap();
        let b = hold_bound(&p).unwrap();
        assert!(b.held_to_horizon);
        approx::assert_abs_diff_eq!(b.bound_s.unwrap(), 20.0, epsilon = 1e-9);
    }
}
