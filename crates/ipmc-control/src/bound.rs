//! The hold-time bound: the longest any controller can hold a setpoint under the drive limit.
//!
//! For a discrete plant from rest, a setpoint `r`, a band `±δ`, the limit `|u| ≤ L` and a
//! settling allowance `T_s` during which the output is free, the bound `T*` is the largest `T`
//! for which some input sequence within the limit keeps `|α·y[k] − r| ≤ δ` for every sample
//! `T_s ≤ k·ts ≤ T`. No controller — PID, MRAC, MPC, or one not yet invented — can hold
//! longer on that plant, so it says whether a better controller can help at all.
//!
//! [`hold_bound`] computes, for a horizon of K samples, the least peak voltage `v(K)` that keeps
//! the band to sample K — a linear program posed sparsely in state space
//! (`x[k+1] = A x[k] + B u[k]` as equalities, `|u| ≤ t`, the band on `C x`, minimise `t`),
//! solved by the pure-Rust interior-point solver [clarabel]. `v(K)` grows with K (an input that
//! holds to K holds to any earlier sample), and `T*` is the last K with `v(K) ≤ L`: found by
//! doubling, then regula falsi on `v` — a handful of solves, where a bisection on feasibility
//! alone would need one per bit. It returns `T*` with an optimal input (the least-peak one) and
//! its output, or `None` when the setpoint cannot be brought into the band at all.
//!
//! ```
//! use ipmc_control::bound::{HoldProblem, hold_bound};
//! use ipmc_plant::IpmcModel;
//!
//! // The fully relaxing strip: K = 6 mm/V, τ1 = 0.114 s, β = 1, τr = 4.8 s, at 10 ms.
//! let plant = IpmcModel::default().discretize(0.01)?;
//! let problem = HoldProblem::new(plant, 5.0)?.with_band_mm(0.1)?.with_settle_s(0.5)?;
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
use ipmc_plant::{PAPER_ALPHA, StateSpace, TransferFunction};

use crate::error::check;
use crate::{Error, Result};

/// Longest horizon searched by default (s): beyond it a hold is reported as
/// [`HoldBound::held_to_horizon`].
pub const DEFAULT_MAX_HORIZON_S: f64 = 120.0;

/// A hold-time problem, checked when built and when each setting is changed.
#[derive(Debug, Clone, PartialEq)]
pub struct HoldProblem {
    plant: TransferFunction,
    r_mm: f64,
    band_mm: f64,
    settle_s: f64,
    limit_v: f64,
    alpha: f64,
    max_horizon_s: f64,
}

impl HoldProblem {
    /// The plant (strictly proper, output in plant units scaled to mm by α) and the setpoint
    /// (mm); defaults: band ±2 % of |r|, settle 0.5 s, limit 3 V, α = 1000 (the paper's),
    /// horizon [`DEFAULT_MAX_HORIZON_S`].
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `r_mm` (finite, ≠ 0) or `plant` (strictly proper:
    /// its output may not depend on the present input).
    pub fn new(plant: TransferFunction, r_mm: f64) -> Result<Self> {
        check("r_mm", r_mm, "a finite, non-zero setpoint (mm)", |v| {
            v != 0.0
        })?;
        let d = StateSpace::from_tf(&plant).d();
        if d != 0.0 {
            return Err(Error::InvalidParameter {
                name: "plant",
                value: d,
                expected: "a strictly proper plant (zero direct feedthrough D)",
            });
        }
        Ok(Self {
            plant,
            r_mm,
            band_mm: 0.02 * r_mm.abs(),
            settle_s: 0.5,
            limit_v: 3.0,
            alpha: PAPER_ALPHA,
            max_horizon_s: DEFAULT_MAX_HORIZON_S,
        })
    }

    /// The band half-width δ (mm).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `band_mm` unless finite and > 0.
    pub fn with_band_mm(mut self, band_mm: f64) -> Result<Self> {
        self.band_mm = check("band_mm", band_mm, "a finite value > 0 (mm)", |v| v > 0.0)?;
        Ok(self)
    }

    /// The band as a percentage of |r|.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `band_percent` unless finite and > 0.
    pub fn with_band_percent(self, percent: f64) -> Result<Self> {
        check("band_percent", percent, "a finite value > 0 (%)", |v| {
            v > 0.0
        })?;
        let r = self.r_mm.abs();
        self.with_band_mm(percent / 100.0 * r)
    }

    /// The settling allowance (s): the output is free before it.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `settle_s` unless finite and ≥ 0.
    pub fn with_settle_s(mut self, settle_s: f64) -> Result<Self> {
        self.settle_s = check("settle_s", settle_s, "a finite value >= 0 (s)", |v| {
            v >= 0.0
        })?;
        Ok(self)
    }

    /// The drive limit L (V): |u| ≤ L.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `limit_v` unless finite and > 0.
    pub fn with_limit_v(mut self, limit_v: f64) -> Result<Self> {
        self.limit_v = check("limit_v", limit_v, "a finite value > 0 (V)", |v| v > 0.0)?;
        Ok(self)
    }

    /// The output scaling α (plant units → mm).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `alpha` unless finite and ≠ 0.
    pub fn with_alpha(mut self, alpha: f64) -> Result<Self> {
        self.alpha = check("alpha", alpha, "a finite, non-zero scale", |v| v != 0.0)?;
        Ok(self)
    }

    /// The longest horizon searched (s).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `max_horizon_s` unless finite and > the settling
    /// allowance.
    pub fn with_max_horizon_s(mut self, max_horizon_s: f64) -> Result<Self> {
        let settle = self.settle_s;
        self.max_horizon_s = check(
            "max_horizon_s",
            max_horizon_s,
            "a finite value > settle_s (s)",
            |v| v > settle,
        )?;
        Ok(self)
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

    /// The limit (V).
    pub fn limit_v(&self) -> f64 {
        self.limit_v
    }

    /// The plant.
    pub fn plant(&self) -> &TransferFunction {
        &self.plant
    }
}

/// The answer of [`hold_bound`].
#[derive(Debug, Clone, PartialEq)]
pub struct HoldBound {
    /// T* (s): the last instant the output can be kept in the band, `K*·ts`; `None` when the
    /// setpoint cannot be brought into the band by the end of the settling allowance at all.
    pub bound_s: Option<f64>,
    /// K*: the last sample index held (0 with `bound_s = None`).
    pub samples: usize,
    /// True when the hold reached the longest horizon searched (the bound is at least that).
    pub held_to_horizon: bool,
    /// An optimal input (V), `u[0..K*)`; empty when nothing can be held.
    pub u: Vec<f64>,
    /// Its output α·y (mm), `y[0..=K*]`.
    pub y_mm: Vec<f64>,
    /// Linear programs solved.
    pub solves: usize,
}

/// The first sample the band applies to.
fn first_held(problem: &HoldProblem, ts: f64) -> usize {
    (problem.settle_s / ts - 1e-9).ceil().max(0.0) as usize
}

/// Computes the hold-time bound of `problem` (see the module docs).
///
/// # Errors
/// [`Error::Solver`] if the solver reports neither a solution nor infeasibility (numerical
/// trouble); it names the horizon and the status.
pub fn hold_bound(problem: &HoldProblem) -> Result<HoldBound> {
    let ts = problem.plant.ts_s();
    let ss = StateSpace::from_tf(&problem.plant);
    let k_s = first_held(problem, ts);
    let k_max = ((problem.max_horizon_s / ts) + 1e-9).floor() as usize;
    let mut solves = 0;
    let limit = problem.limit_v;
    let mut peak = |k: usize| -> Result<(f64, Vec<f64>)> {
        solves += 1;
        min_peak(&ss, problem, k_s, k)
    };
    // k_s = 0 constrains y[0] = 0 itself: the first held sample is 1 at the earliest.
    let start = k_s.max(1);
    let (v_start, u_start) = peak(start)?;
    if v_start > limit {
        return Ok(HoldBound {
            bound_s: None,
            samples: 0,
            held_to_horizon: false,
            u: Vec::new(),
            y_mm: Vec::new(),
            solves,
        });
    }
    // v(K), the least peak voltage that holds to sample K, grows with K; T* is the last K
    // with v(K) ≤ L. Bracket it by doubling, then close the bracket by regula falsi on v
    // (nearly linear in K for a relaxing strip, so a handful of solves), bisecting whenever
    // a side is kept twice (the Illinois rule's purpose).
    let (mut lo, mut v_lo, mut best_u) = (start, v_start, u_start);
    let mut step = ((1.0 / ts).round() as usize).max(1);
    let mut hi: Option<(usize, f64)> = None;
    while hi.is_none() {
        let k = (lo + step).min(k_max);
        if k <= lo {
            break;
        }
        let (v, u) = peak(k)?;
        if v <= limit {
            // Extrapolate the next try from the slope seen so far (at least doubling).
            let slope = (v - v_lo) / (k - lo) as f64;
            lo = k;
            v_lo = v;
            best_u = u;
            let guess = if slope > 0.0 {
                ((limit - v) / slope * 1.2).ceil() as usize
            } else {
                2 * step
            };
            // Growing by at most ×4: the slope of the initial transient underestimates the
            // later one less than an overshoot to a long horizon costs.
            step = guess.clamp(step, 4 * step).max(1);
        } else {
            hi = Some((k, v));
        }
    }
    let held_to_horizon = hi.is_none();
    if let Some((mut k_hi, mut v_hi)) = hi {
        let mut kept = 0i32; // +: lo kept repeatedly, −: hi kept repeatedly
        while k_hi - lo > 1 {
            let frac = ((limit - v_lo) / (v_hi - v_lo)).clamp(0.0, 1.0);
            let mut k = lo + (frac * (k_hi - lo) as f64).round() as usize;
            if kept.abs() >= 2 {
                k = lo + (k_hi - lo) / 2;
                kept = 0;
            }
            let k = k.clamp(lo + 1, k_hi - 1);
            let (v, u) = peak(k)?;
            if v <= limit {
                lo = k;
                v_lo = v;
                best_u = u;
                kept = if kept < 0 { -1 } else { kept - 1 };
            } else {
                k_hi = k;
                v_hi = v;
                kept = if kept > 0 { 1 } else { kept + 1 };
            }
        }
    }
    let mut sim = problem.plant.simulator();
    let mut y_mm = Vec::with_capacity(lo + 1);
    for &u in &best_u {
        y_mm.push(problem.alpha * ipmc_plant::DiscreteSystem::output(&sim));
        ipmc_plant::DiscreteSystem::step(&mut sim, u);
    }
    y_mm.push(problem.alpha * ipmc_plant::DiscreteSystem::output(&sim));
    Ok(HoldBound {
        bound_s: Some(lo as f64 * ts),
        samples: lo,
        held_to_horizon,
        u: best_u,
        y_mm,
        solves,
    })
}

/// The least peak voltage max|u| with which the band can be held on samples `k_s..=k`
/// (k ≥ 1), and an input `u[0..k)` achieving it; `f64::INFINITY` when no input at all can
/// (e.g. a band that cannot be reached by `k_s` through the plant's delay).
fn min_peak(ss: &StateSpace, p: &HoldProblem, k_s: usize, k: usize) -> Result<(f64, Vec<f64>)> {
    let n = ss.order();
    let (a, b, c) = (ss.a(), ss.b(), ss.c());
    // Variables: u[0..k), x[1..=k] (n each), then the peak t. Rows: k·n equalities, then
    // ±u[j] − t ≤ 0, then two band rows per held sample. Minimise t.
    let held: Vec<usize> = (k_s.max(1)..=k).collect();
    let n_var = k + k * n + 1;
    let n_eq = k * n;
    let n_box = 2 * k;
    let n_band = 2 * held.len();
    let m = n_eq + n_box + n_band;
    let band_row = |j: usize| held.binary_search(&j).ok().map(|i| n_eq + n_box + 2 * i);
    let alpha = p.alpha;
    let mut colptr = Vec::with_capacity(n_var + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    // u[j]: −B in equality block j; ±1 in its bound rows.
    for j in 0..k {
        for r in 0..n {
            if b[r] != 0.0 {
                rowval.push(j * n + r);
                nzval.push(-b[r]);
            }
        }
        rowval.push(n_eq + 2 * j);
        nzval.push(1.0);
        rowval.push(n_eq + 2 * j + 1);
        nzval.push(-1.0);
        colptr.push(rowval.len());
    }
    // x[j] component q (j = 1..=k): +1 in block j−1 row q; −A[r][q] in block j; ±α·C[q] in the
    // band rows of sample j.
    for j in 1..=k {
        for q in 0..n {
            rowval.push((j - 1) * n + q);
            nzval.push(1.0);
            if j < k {
                for r in 0..n {
                    if a[(r, q)] != 0.0 {
                        rowval.push(j * n + r);
                        nzval.push(-a[(r, q)]);
                    }
                }
            }
            if let Some(row) = band_row(j)
                && c[q] != 0.0
            {
                rowval.push(row);
                nzval.push(alpha * c[q]);
                rowval.push(row + 1);
                nzval.push(-alpha * c[q]);
            }
            colptr.push(rowval.len());
        }
    }
    // t: −1 in every bound row.
    for j in 0..n_box {
        rowval.push(n_eq + j);
        nzval.push(-1.0);
    }
    colptr.push(rowval.len());
    let a_mat = CscMatrix::new(m, n_var, colptr, rowval, nzval);
    let mut rhs = vec![0.0; m];
    for i in 0..held.len() {
        rhs[n_eq + n_box + 2 * i] = p.r_mm + p.band_mm;
        rhs[n_eq + n_box + 2 * i + 1] = -(p.r_mm - p.band_mm);
    }
    let p_mat = CscMatrix::<f64>::zeros((n_var, n_var));
    let mut q = vec![0.0; n_var];
    q[n_var - 1] = 1.0;
    let cones = [
        SupportedConeT::ZeroConeT(n_eq),
        SupportedConeT::NonnegativeConeT(n_box + n_band),
    ];
    // Feasibility to 1e-7 of the band (mm) and the limit (V): far finer than any δ worth asking
    // for, and looser than clarabel's 1e-8 default, which costs iterations near the boundary.
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(100)
        .tol_feas(1e-7)
        .tol_gap_abs(1e-7)
        .tol_gap_rel(1e-7)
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
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            let x = &solver.solution.x;
            Ok((x[n_var - 1], x[..k].to_vec()))
        }
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            Ok((f64::INFINITY, Vec::new()))
        }
        status => Err(Error::Solver {
            reason: format!("horizon {k} samples: {status:?}"),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipmc_plant::IpmcModel;

    #[test]
    fn settings_are_checked() {
        let plant = IpmcModel::default().discretize(0.01).unwrap();
        let p = HoldProblem::new(plant.clone(), 5.0).unwrap();
        assert!(matches!(
            p.clone().with_band_mm(0.0),
            Err(Error::InvalidParameter {
                name: "band_mm",
                ..
            })
        ));
        assert!(p.clone().with_band_percent(-1.0).is_err());
        assert!(p.clone().with_settle_s(f64::NAN).is_err());
        assert!(p.clone().with_limit_v(0.0).is_err());
        assert!(p.clone().with_max_horizon_s(0.1).is_err());
        assert!(HoldProblem::new(plant, 0.0).is_err());
        let improper = TransferFunction::new(vec![1.0, 0.5], vec![1.0, -0.5], 0.01).unwrap();
        assert!(matches!(
            HoldProblem::new(improper, 5.0),
            Err(Error::InvalidParameter { name: "plant", .. })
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
        let p = HoldProblem::new(plant, 5.0)
            .unwrap()
            .with_max_horizon_s(20.0)
            .unwrap();
        let b = hold_bound(&p).unwrap();
        assert!(b.held_to_horizon);
        approx::assert_abs_diff_eq!(b.bound_s.unwrap(), 20.0, epsilon = 1e-9);
    }
}
