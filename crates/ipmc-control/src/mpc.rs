//! A constrained linear model-predictive controller that spends as little voltage as the band
//! allows — the controller that approaches the hold-time bound ([`crate::bound`]).
//!
//! Each sample, [`Mpc`] predicts the output over [`MpcBuilder::horizon_s`] from its internal
//! model (run in parallel with the plant on the applied input; the difference between the
//! measured and the modelled output is an output disturbance held constant over the horizon,
//! which makes it offset-free), and solves a condensed quadratic program over the input held
//! piecewise constant on [`MpcBuilder::blocks`] blocks (move blocking keeps the QP small):
//!
//! - the input limit is hard, `|u| ≤ L`;
//! - the band `|ŷ − r| ≤ δ` (mm) is soft (an exact L1 penalty on its violation, so it is met
//!   whenever it can be), and only after the settling allowance;
//! - the cost is the peak |u| over the blocks after the settling instant (a relaxing strip's
//!   hold ends when the voltage it needs reaches the limit), with the output's distance from
//!   zero and the input energy as small tie-breakers: so the controller keeps the output at the
//!   band's edge nearer zero (2 % of the band in reserve) and, while the output is still free,
//!   drives the slow relaxation the other way at full voltage — what the bound's optimum does.
//!
//! Its internal model is the plant's delta-operator realisation (as the bound's, see
//! [`crate::bound`]), so the predictions do not cancel large states at fine sample periods.
//! A QP that no solver solves is counted ([`Mpc::solve_counts`]) and the previous input held.
//!
//! The QP is set up once; each sample only its right-hand side changes, so no allocation
//! happens in [`Controller::update`]. By default ([`QpSolver::Dense`]) it is solved by a dense
//! interior-point method warm-started from the previous sample's optimum: the slacks are
//! eliminated, so each Newton system is `(blocks + 1)²` whatever the number of constraint
//! points, and a sample costs ~5 (1 kHz) to ~9 (60 Hz) iterations of ~15 µs on average (~35 for
//! the first, cold sample). Every answer is checked against
//! the QP's KKT conditions; when the check fails, clarabel (sparse interior point, pure Rust,
//! the reference [`QpSolver::Clarabel`]) solves that sample's QP — [`Mpc::stats`] counts
//! which solver answered. The constraint points are capped ([`MpcBuilder::band_points`]), so
//! the QP has the same size (~100 variables, ~300 rows) at 1 ms as at 10 ms: a 1 kHz loop
//! steps in ~0.1–0.2 ms where it took ~27 ms.
//!
//! ```
//! use ipmc_control::Controller;
//! use ipmc_control::{metrics::Band, mpc::Mpc};
//! use ipmc_plant::IpmcModel;
//!
//! let plant = IpmcModel::default().discretize(1.0 / 60.0)?;
//! let mut mpc = Mpc::builder(plant).band(Band::mm(0.1)?).build()?;
//! let u = mpc.update(5.0, 0.0); // r = 5 mm, the tip at rest
//! assert!(u.abs() <= 3.0);
//! # Ok::<(), ipmc_control::Error>(())
//! ```

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use ipmc_plant::{Limit, StateSpace, TransferFunction};

use crate::bound::symmetric_limit_v;
use crate::metrics::Band;
use crate::realization::DeltaRealization;
use crate::sparse::Columns;

use crate::controller::Controller;
use crate::mpc_qp::{DenseQp, DenseStatus};
use crate::{Error, Result};
use ipmc_plant::InvalidParameter;

/// Builder of [`Mpc`]; [`MpcBuilder::build`] validates every setting.
#[derive(Debug, Clone)]
pub struct MpcBuilder {
    plant: TransferFunction,
    horizon_s: f64,
    blocks: usize,
    band: Band,
    settle_s: f64,
    limit: Limit,
    latency_samples: usize,
    slack_weight: f64,
    terminal_weight: f64,
    margin: f64,
    band_points: usize,
    solver: QpSolver,
    /// clarabel's feasibility and gap tolerances (tests tighten them for a sharper reference).
    clarabel_tol: f64,
}

/// Which solver [`Mpc`] uses for its QP each sample ([`MpcBuilder::solver`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum QpSolver {
    /// A dense interior-point method on the condensed QP, its `(blocks + 1)²` Newton systems
    /// reduced from the full KKT system; each answer is checked against the KKT conditions
    /// (primal, dual residual and gap to 1e-9 of the problem's scale), and clarabel solves
    /// the sample's QP whenever the check fails ([`MpcStats::fallbacks`]). The default.
    #[default]
    Dense,
    /// clarabel (sparse interior point) on every sample: the reference path.
    Clarabel,
}

/// What [`Mpc`]'s QPs took so far ([`Mpc::stats`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct MpcStats {
    /// QPs posed (one per [`Controller::update`]).
    pub solves: u64,
    /// Solved by the dense interior-point path and KKT-checked ([`QpSolver::Dense`]).
    pub dense: u64,
    /// Solved by clarabel: every QP under [`QpSolver::Clarabel`], else the dense path's
    /// fallbacks.
    pub clarabel: u64,
    /// Of those, the dense path's fallbacks (its KKT check failed).
    pub fallbacks: u64,
    /// Solved by neither: the previous input was held.
    pub failures: u64,
    /// Interior-point iterations of the dense path, summed.
    pub dense_iterations: u64,
    /// The most iterations one dense solve took (a sample's worst case: each costs a few µs).
    pub dense_iterations_max: u64,
}

impl MpcBuilder {
    /// Fraction of the band kept in reserve, in [0, 1): the controller aims inside
    /// `±(1 − margin)·δ`. Default 0.02 — enough for the solver's tolerance and the points
    /// between constraint samples; a noisy or late measurement (a camera) needs more.
    pub fn margin(mut self, margin: f64) -> Self {
        self.margin = margin;
        self
    }

    /// Prediction horizon (s). Default 4 s: it spans the settling allowance and most of a
    /// relaxation time constant of the paper-scale strip (shorter horizons pre-bias less).
    pub fn horizon_s(mut self, horizon_s: f64) -> Self {
        self.horizon_s = horizon_s;
        self
    }

    /// Number of input blocks over the horizon (move blocking): the first half one sample
    /// each, the rest evenly over the remaining horizon. Default 20.
    pub fn blocks(mut self, blocks: usize) -> Self {
        self.blocks = blocks;
        self
    }

    /// The hold band; its half-width δ (mm) is taken at the first reference seen. Default
    /// [`Band::PAPER`], ±2 % of that reference.
    pub fn band(mut self, band: Band) -> Self {
        self.band = band;
        self
    }

    /// Settling allowance (s) from the first update: the band is not enforced before it.
    /// Default 0.5 s.
    pub fn settle_s(mut self, settle_s: f64) -> Self {
        self.settle_s = settle_s;
        self
    }

    /// The drive limit, symmetric and finite: |u| ≤ L. Default the paper's ±3 V.
    pub fn limit(mut self, limit: Limit) -> Self {
        self.limit = limit;
        self
    }

    /// Samples by which measurements arrive late (e.g. 1 for a camera frame): the model
    /// output the measurement is compared with is taken that many samples back. Default 0.
    pub fn latency_samples(mut self, samples: usize) -> Self {
        self.latency_samples = samples;
        self
    }

    /// Weight of the band's violation (per mm) against the input energy. Default 1e4: the
    /// band wins whenever it can be kept.
    pub fn slack_weight(mut self, weight: f64) -> Self {
        self.slack_weight = weight;
        self
    }

    /// How much more the last block's input energy counts than the first's (the weights rise
    /// linearly between). Default 20: the voltage at the end of the horizon is what ends a hold.
    pub fn terminal_weight(mut self, weight: f64) -> Self {
        self.terminal_weight = weight;
        self
    }

    /// Constraint points (where the predicted output is held in the band) beyond the fine
    /// blocks: at most this many plus the horizon's last sample, spread evenly and at least 6
    /// samples apart. Default 64: every 6th sample at the camera's 60 Hz and at 10 ms, as
    /// before; at finer sample periods the points spread (at 1 ms one every 63 ms instead of
    /// 665 points), which keeps the QP the same size at every sample period.
    pub fn band_points(mut self, points: usize) -> Self {
        self.band_points = points;
        self
    }

    /// The QP solver. Default [`QpSolver::Dense`] (the fast path, clarabel as its checked
    /// fallback); [`QpSolver::Clarabel`] is the reference.
    pub fn solver(mut self, solver: QpSolver) -> Self {
        self.solver = solver;
        self
    }

    /// Builds the controller and its QP.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `horizon_s` (finite, > 0, at least one sample per
    /// block), `blocks` (≥ 1), `settle_s` (≥ 0), `limit` (finite, symmetric),
    /// `margin` (in [0, 1)), `slack_weight` or `terminal_weight` (> 0), `band_points`
    /// (≥ 1), or `plant` (not strictly proper);
    /// [`Error::Solver`] if the QP cannot be set up.
    pub fn build(self) -> Result<Mpc> {
        let ts = self.plant.ts_s();
        InvalidParameter::check("horizon_s", self.horizon_s, "a finite value > 0 (s)", |v| {
            v > 0.0
        })?;
        let n_steps = (self.horizon_s / ts).round() as usize;
        InvalidParameter::check(
            "blocks",
            self.blocks as f64,
            "at least 1 and at most the horizon's samples",
            |b| b >= 1.0 && b as usize <= n_steps,
        )?;
        InvalidParameter::check("settle_s", self.settle_s, "a finite value >= 0 (s)", |v| {
            v >= 0.0
        })?;
        symmetric_limit_v(self.limit)?;
        InvalidParameter::check(
            "slack_weight",
            self.slack_weight,
            "a finite value > 0",
            |v| v > 0.0,
        )?;
        InvalidParameter::check("margin", self.margin, "a value in [0, 1)", |v| {
            (0.0..1.0).contains(&v)
        })?;
        InvalidParameter::check(
            "terminal_weight",
            self.terminal_weight,
            "a finite value > 0",
            |v| v > 0.0,
        )?;
        InvalidParameter::check(
            "band_points",
            self.band_points as f64,
            "at least 1 constraint point",
            |v| v >= 1.0,
        )?;
        let ss = StateSpace::from_tf(&self.plant);
        if ss.d() != 0.0 {
            return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "plant",
                value: ss.d(),
                expected: "a strictly proper plant",
            }));
        }
        let real = DeltaRealization::from_tf(&self.plant, n_steps)?;
        Mpc::new(self, real, n_steps)
    }
}

/// The constrained MPC (see the module docs). Built by [`Mpc::builder`].
pub struct Mpc {
    config: MpcBuilder,
    /// The internal model: the delta-operator realisation (conditioned at any sample period).
    real: DeltaRealization,
    ts_s: f64,
    n_steps: usize,
    /// Predicted outputs at the constraint points: y = F x + G v (rows: points).
    free: Vec<Vec<f64>>,
    /// Step index (from the first update) of each constraint point, relative to now.
    points: Vec<usize>,
    solver: DefaultSolver<f64>,
    /// Whether clarabel's linear cost lags `q` (the dense path's sign flips).
    clarabel_q_stale: bool,
    dense: DenseQp,
    rhs: Vec<f64>,
    block_start: Vec<usize>,
    q: Vec<f64>,
    q_sign: f64,
    /// Internal model state and its recent outputs (for the latency).
    x: Vec<f64>,
    x_next: Vec<f64>,
    y_history: Vec<f64>,
    head: usize,
    step: usize,
    last_u: f64,
    band_mm: Option<f64>,
    stats: MpcStats,
}

impl std::fmt::Debug for Mpc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mpc")
            .field("horizon_steps", &self.n_steps)
            .field("blocks", &self.config.blocks)
            .field("step", &self.step)
            .finish()
    }
}

/// Constraint points beyond the fine blocks: every `POINT_STRIDE`-th step of the horizon (and
/// its last). Enough to keep a slow output in its band between points; a third of the rows of
/// one per step.
const POINT_STRIDE: usize = 6;

/// Bound of a band row that is not enforced (mm): beyond any displacement of a strip.
const FREE_BOUND_MM: f64 = 1e3;

/// Default fraction of the band kept in reserve ([`MpcBuilder::margin`]).
const BAND_MARGIN: f64 = 0.02;

/// Weight (per mm, per constraint point) of the output's distance from zero: breaks the tie
/// inside the band toward the edge that needs less voltage, far below the peak's weight.
const OUTPUT_WEIGHT: f64 = 1e-4;

/// Weight of the input energy against the peak: a tie-breaker that makes the QP strictly
/// convex in the inputs without pulling them off the least-peak solution.
const ENERGY_WEIGHT: f64 = 1e-3;

/// Quadratic weight of each band slack (per mm²): keeps the QP strictly convex in them.
const SLACK_QUADRATIC: f64 = 1e-2;

/// How the horizon's samples share the input blocks: the first half one sample each (the
/// input applied next, and the moment of a switch, need the resolution), the rest sharing the
/// remaining horizon evenly.
#[derive(Debug, Clone, Copy)]
struct BlockLayout {
    blocks: usize,
    fine: usize,
    coarse: usize,
    rest: usize,
}

impl BlockLayout {
    fn new(blocks: usize, n_steps: usize) -> Self {
        let fine = (blocks / 2).min(n_steps.saturating_sub(blocks - blocks / 2));
        Self {
            blocks,
            fine,
            coarse: blocks - fine,
            rest: n_steps - fine,
        }
    }

    /// The block sample `i` of the horizon belongs to.
    fn block_of(&self, i: usize) -> usize {
        if i < self.fine {
            i
        } else {
            (self.fine + (i - self.fine) * self.coarse / self.rest.max(1)).min(self.blocks - 1)
        }
    }
}

/// The steps the band is checked at: every sample while the fine blocks act (else the
/// controller could keep deferring the correction to samples it never reaches), then every
/// [`POINT_STRIDE`]-th or sparser, so that there are about `band_points` of them, and the last.
fn constraint_points(layout: &BlockLayout, n_steps: usize, band_points: usize) -> Vec<usize> {
    let mut points: Vec<usize> = (1..=(layout.fine + 1).min(n_steps)).collect();
    let next = points.last().copied().unwrap_or(0) + POINT_STRIDE;
    let stride = POINT_STRIDE.max((n_steps + 1).saturating_sub(next).div_ceil(band_points));
    points.extend((next..=n_steps).step_by(stride));
    if points.last() != Some(&n_steps) {
        points.push(n_steps);
    }
    points
}

/// The predicted outputs at `points`: the forced response per block (rows: points, columns:
/// blocks) and the free response per state (rows: points), from the Markov parameters
/// `h_j = C A^{j−1} B` and `C A^j` (mm), with `A = I + E` of the delta-operator realisation
/// (no cancellation of large states at fine periods).
fn predictions(
    real: &DeltaRealization,
    layout: &BlockLayout,
    points: &[usize],
    n_steps: usize,
) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let n = real.n;
    let (e, c) = (&real.e, &real.c);
    let mut markov = vec![0.0; n_steps + 1];
    let mut free_rows = vec![vec![0.0; n]; n_steps + 1];
    let mut ab = real.b.clone();
    let mut tmp = vec![0.0; n];
    let mut ca = c.clone();
    for j in 1..=n_steps {
        markov[j] = real.output(&ab);
        real.step(&mut ab, &mut tmp, 0.0);
        // ca ← ca (I + E).
        for (q, t) in tmp.iter_mut().enumerate() {
            *t = (0..n).map(|i| ca[i] * e[i * n + q]).sum::<f64>();
        }
        for (v, t) in ca.iter_mut().zip(&tmp) {
            *v += t;
        }
        free_rows[j] = ca.clone();
    }
    let mut forced = Vec::with_capacity(points.len());
    let mut free = Vec::with_capacity(points.len());
    for &j in points {
        // y_j = Σ_{i<j} h_{j−i} u_i, with u_i = v_{block(i)}.
        let mut row = vec![0.0; layout.blocks];
        for i in 0..j {
            row[layout.block_of(i)] += markov[j - i];
        }
        forced.push(row);
        free.push(free_rows[j].clone());
    }
    (forced, free)
}

/// The condensed QP. Variables: v (blocks), slack s (points), peak t. Cost
/// `w_t·t + ½ vᵀ W v + w_s Σ s + ½ ε Σ s²`: the peak |v| over the horizon first (the voltage a
/// hold will need), the energy as a small tie-breaker. Rows: ±v ≤ L (2m), ±(G v) − s ≤ … (2
/// per point), −s ≤ 0 (np), ±v − t ≤ 0 (2m).
struct QpMatrices {
    p_mat: CscMatrix<f64>,
    /// The energy weights of the blocks (P's diagonal over v).
    pv: Vec<f64>,
    q: Vec<f64>,
    a_mat: CscMatrix<f64>,
    rhs: Vec<f64>,
}

impl QpMatrices {
    fn new(config: &MpcBuilder, layout: &BlockLayout, forced: &[Vec<f64>], n_steps: usize) -> Self {
        let m = layout.blocks;
        let np = forced.len();
        let nv = m + np + 1;
        let mut p_mat = Columns::new(nv, nv, nv);
        let mut pv = Vec::with_capacity(m);
        for k in 0..m {
            let len = (0..n_steps).filter(|&i| layout.block_of(i) == k).count() as f64;
            let w = 1.0 + (config.terminal_weight - 1.0) * k as f64 / (m.max(2) - 1) as f64;
            pv.push(ENERGY_WEIGHT * w * len);
            p_mat.push(k, ENERGY_WEIGHT * w * len);
            p_mat.end_column();
        }
        for k in 0..np {
            p_mat.push(m + k, SLACK_QUADRATIC);
            p_mat.end_column();
        }
        p_mat.end_column(); // t: no quadratic term
        let mut q = vec![0.0; nv];
        for qk in q.iter_mut().skip(m).take(np) {
            *qk = config.slack_weight;
        }
        q[nv - 1] = 1.0;
        // Prefer the output nearer zero within the band (it needs less voltage to keep): a
        // small linear cost on the predicted outputs, signed by the setpoint at run time.
        for (k, qk) in q.iter_mut().take(m).enumerate() {
            *qk = OUTPUT_WEIGHT * forced.iter().map(|row| row[k]).sum::<f64>();
        }
        let rows = 2 * m + 3 * np + 2 * m;
        let peak_row = 2 * m + 3 * np;
        let mut a_mat = Columns::new(rows, nv, 0);
        for k in 0..m {
            a_mat.push_pair(2 * k, 1.0);
            for (pi, row) in forced.iter().enumerate() {
                if row[k] != 0.0 {
                    a_mat.push_pair(2 * m + 2 * pi, row[k]);
                }
            }
            a_mat.push_pair(peak_row + 2 * k, 1.0);
            a_mat.end_column();
        }
        for pi in 0..np {
            a_mat.push(2 * m + 2 * pi, -1.0);
            a_mat.push(2 * m + 2 * pi + 1, -1.0);
            a_mat.push(2 * m + 2 * np + pi, -1.0);
            a_mat.end_column();
        }
        for k in 0..2 * m {
            a_mat.push(peak_row + k, -1.0);
        }
        a_mat.end_column();
        let mut rhs = vec![0.0; rows];
        for k in 0..m {
            rhs[2 * k] = config.limit.max_v();
            rhs[2 * k + 1] = config.limit.max_v();
        }
        for pi in 0..np {
            rhs[2 * m + 2 * pi] = FREE_BOUND_MM;
            rhs[2 * m + 2 * pi + 1] = FREE_BOUND_MM;
        }
        Self {
            p_mat: p_mat.build(),
            pv,
            q,
            a_mat: a_mat.build(),
            rhs,
        }
    }
}

/// clarabel set up on `qp`, feasibility and gap tolerances `tol`.
fn clarabel_solver(qp: &QpMatrices, tol: f64) -> Result<DefaultSolver<f64>> {
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .max_iter(50)
        // 1e-6 (V, mm): far below the band's reserve; looser than the default saves
        // interior-point iterations every sample.
        .tol_feas(tol)
        .tol_gap_abs(tol)
        .tol_gap_rel(tol)
        .build()
        .map_err(|e| Error::Solver {
            reason: e.to_string(),
        })?;
    let cones = [SupportedConeT::NonnegativeConeT(qp.rhs.len())];
    DefaultSolver::new(&qp.p_mat, &qp.q, &qp.a_mat, &qp.rhs, &cones, settings).map_err(|e| {
        Error::Solver {
            reason: format!("MPC setup: {e}"),
        }
    })
}

impl Mpc {
    /// A builder for `plant` (its sample period is the controller's).
    pub fn builder(plant: TransferFunction) -> MpcBuilder {
        MpcBuilder {
            plant,
            horizon_s: 4.0,
            blocks: 20,
            band: Band::PAPER,
            settle_s: 0.5,
            limit: Limit::default(),
            latency_samples: 0,
            slack_weight: 1e4,
            terminal_weight: 20.0,
            margin: BAND_MARGIN,
            band_points: 64,
            solver: QpSolver::Dense,
            clarabel_tol: 1e-6,
        }
    }

    fn new(config: MpcBuilder, real: DeltaRealization, n_steps: usize) -> Result<Self> {
        let n = real.n;
        let m = config.blocks;
        let layout = BlockLayout::new(m, n_steps);
        let block_start: Vec<usize> = (0..m)
            .map(|k| (0..n_steps).find(|&i| layout.block_of(i) == k).unwrap_or(0))
            .collect();
        let points = constraint_points(&layout, n_steps, config.band_points);
        let (forced, free) = predictions(&real, &layout, &points, n_steps);
        let qp = QpMatrices::new(&config, &layout, &forced, n_steps);
        let solver = clarabel_solver(&qp, config.clarabel_tol)?;
        let mut dense = DenseQp::new(m, forced.concat(), qp.pv, SLACK_QUADRATIC);
        dense.q.copy_from_slice(&qp.q);
        let latency = config.latency_samples;
        let band_mm = config.band.absolute_mm();
        let ts_s = config.plant.ts_s();
        Ok(Self {
            config,
            ts_s,
            real,
            n_steps,
            free,
            points,
            solver,
            clarabel_q_stale: false,
            dense,
            rhs: qp.rhs,
            block_start,
            q: qp.q,
            q_sign: 1.0,
            x: vec![0.0; n],
            x_next: vec![0.0; n],
            y_history: vec![0.0; latency + 1],
            head: 0,
            step: 0,
            last_u: 0.0,
            band_mm,
            stats: MpcStats::default(),
        })
    }

    /// The plant the controller predicts with.
    pub fn plant(&self) -> &TransferFunction {
        &self.config.plant
    }

    /// The prediction horizon (s).
    pub fn horizon_s(&self) -> f64 {
        self.config.horizon_s
    }

    /// The input blocks over the horizon.
    pub fn blocks(&self) -> usize {
        self.config.blocks
    }

    /// The hold band.
    pub fn band(&self) -> Band {
        self.config.band
    }

    /// The settling allowance (s).
    pub fn settle_s(&self) -> f64 {
        self.config.settle_s
    }

    /// The drive limit.
    pub fn limit(&self) -> Limit {
        self.config.limit
    }

    /// Samples by which measurements arrive late.
    pub fn latency_samples(&self) -> usize {
        self.config.latency_samples
    }

    /// The weight of a band violation.
    pub fn slack_weight(&self) -> f64 {
        self.config.slack_weight
    }

    /// The weight of the last block's energy relative to the first's.
    pub fn terminal_weight(&self) -> f64 {
        self.config.terminal_weight
    }

    /// The fraction of the band kept in reserve.
    pub fn margin(&self) -> f64 {
        self.config.margin
    }

    /// The cap on the constraint points.
    pub fn band_points(&self) -> usize {
        self.config.band_points
    }

    /// The QP solver.
    pub fn solver(&self) -> QpSolver {
        self.config.solver
    }

    /// QPs solved so far, and how many of them failed (the previous input was held then).
    pub fn solve_counts(&self) -> (u64, u64) {
        (self.stats.solves, self.stats.failures)
    }

    /// Which solver answered the QPs so far, fallbacks and failures ([`MpcStats`]).
    pub fn stats(&self) -> MpcStats {
        self.stats
    }

    /// Number of QP variables (blocks, slacks, peak) and inequality rows.
    pub fn qp_size(&self) -> (usize, usize) {
        self.dense.dims()
    }

    /// The QP by clarabel on the current `rhs` and `q`: its first input, or `None`.
    fn solve_clarabel(&mut self) -> Option<f64> {
        if self.clarabel_q_stale {
            if self.solver.update_q(&self.q).is_err() {
                return None;
            }
            self.clarabel_q_stale = false;
        }
        self.solver.update_b(&self.rhs).ok()?;
        self.solver.solve();
        match self.solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => Some(self.solver.solution.x[0]),
            _ => None,
        }
    }

    /// The QP by the dense path: its first input, or `None` if its KKT check failed.
    fn solve_dense(&mut self) -> Option<f64> {
        self.dense.b.copy_from_slice(&self.rhs);
        let status = self.dense.solve();
        self.stats.dense_iterations += self.dense.iterations as u64;
        self.stats.dense_iterations_max = self
            .stats
            .dense_iterations_max
            .max(self.dense.iterations as u64);
        match status {
            DenseStatus::Solved => Some(self.dense.x[0]),
            DenseStatus::Failed => None,
        }
    }

    /// Prediction horizon in samples.
    pub fn horizon_steps(&self) -> usize {
        self.n_steps
    }

    fn model_output_mm(&self) -> f64 {
        self.real.output(&self.x)
    }
}

impl Controller for Mpc {
    /// `r` and `y` in mm.
    fn update(&mut self, r: f64, y: f64) -> f64 {
        let ts = self.ts_s;
        let band = self.config.band;
        let delta = *self
            .band_mm
            .get_or_insert_with(|| band.half_width_mm(r.abs().max(1e-9)));
        // Output disturbance: measurement minus the model output it corresponds to.
        let y_model_now = self.model_output_mm();
        self.y_history[self.head] = y_model_now;
        let lag = self.y_history.len();
        let compared = self.y_history[(self.head + 1) % lag];
        self.head = (self.head + 1) % lag;
        let d = if y.is_finite() { y - compared } else { 0.0 };
        let m = self.config.blocks;
        let np = self.points.len();
        for (pi, &j) in self.points.iter().enumerate() {
            let t_j = (self.step + j) as f64 * ts;
            let free: f64 = self.free[pi]
                .iter()
                .zip(&self.x)
                .map(|(f, x)| f * x)
                .sum::<f64>()
                + d;
            // Before the settling instant the output is free.
            // Kept a little inside the band: the prediction is only checked at the points and
            // the solver's answer is exact to its tolerance, so riding the edge itself would
            // step out of it between points.
            let inner = (1.0 - self.config.margin) * delta;
            // An inactive row's bound is large but moderate: huge values (1e6) spoil the
            // interior-point scaling and with it the accuracy of the active rows.
            let (hi, lo) = if t_j + 1e-9 >= self.config.settle_s {
                (r + inner - free, -(r - inner - free))
            } else {
                (FREE_BOUND_MM, FREE_BOUND_MM)
            };
            self.rhs[2 * m + 2 * pi] = hi;
            self.rhs[2 * m + 2 * pi + 1] = lo;
        }
        // The peak counts only blocks after the settling instant: before it the output is free
        // and the input may pre-bias the slow relaxation at full voltage.
        let peak_row = 2 * m + 3 * np;
        for (k, &start) in self.block_start.iter().enumerate() {
            let t_b = (self.step + start) as f64 * ts;
            // |v| ≤ L anyway: a bound of L frees the row.
            let relax = if t_b + 1e-9 >= self.config.settle_s {
                0.0
            } else {
                self.config.limit.max_v()
            };
            self.rhs[peak_row + 2 * k] = relax;
            self.rhs[peak_row + 2 * k + 1] = relax;
        }
        let sign = if r < 0.0 { -1.0 } else { 1.0 };
        if (sign > 0.0) != (self.q_sign > 0.0) {
            for qk in self.q.iter_mut().take(m) {
                *qk = -*qk;
            }
            self.dense.q[..m].copy_from_slice(&self.q[..m]);
            self.q_sign = sign;
            self.clarabel_q_stale = true;
        }
        debug_assert_eq!(self.rhs.len(), 4 * m + 3 * np);
        self.stats.solves += 1;
        let mut answer = None;
        if self.config.solver == QpSolver::Dense {
            answer = self.solve_dense();
            if answer.is_some() {
                self.stats.dense += 1;
            } else {
                self.stats.fallbacks += 1;
            }
        }
        if answer.is_none() {
            answer = self.solve_clarabel();
            if answer.is_some() {
                self.stats.clarabel += 1;
            }
        }
        let u = match answer {
            Some(v) => v.clamp(-self.config.limit.max_v(), self.config.limit.max_v()),
            None => {
                self.stats.failures += 1;
                self.last_u
            }
        };
        // Advance the internal model with the applied input.
        self.real.step(&mut self.x, &mut self.x_next, u);
        self.step += 1;
        self.last_u = u;
        u
    }

    fn reset(&mut self) {
        self.x.iter_mut().for_each(|v| *v = 0.0);
        self.y_history.iter_mut().for_each(|v| *v = 0.0);
        self.head = 0;
        self.step = 0;
        self.last_u = 0.0;
        self.band_mm = self.config.band.absolute_mm();
        self.dense.warm = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipmc_plant::IpmcModel;

    fn plant() -> TransferFunction {
        IpmcModel::default().discretize(1.0 / 60.0).unwrap()
    }

    #[test]
    fn settings_are_checked() {
        let bad = |b: MpcBuilder| b.build().is_err();
        assert!(bad(Mpc::builder(plant()).horizon_s(0.0)));
        assert!(bad(Mpc::builder(plant()).horizon_s(-1.0)));
        assert!(bad(Mpc::builder(plant()).blocks(0)));
        assert!(bad(Mpc::builder(plant()).limit(Limit::none())));
        assert!(bad(
            Mpc::builder(plant()).limit(Limit::new(0.0, 3.0).unwrap())
        ));
        assert!(bad(Mpc::builder(plant()).settle_s(-0.1)));
        assert!(matches!(
            Mpc::builder(plant()).horizon_s(0.0).build(),
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "horizon_s",
                ..
            }))
        ));
    }

    /// A band given in percent is checked where it is made, never replaced: the CLI's
    /// `--band -1` or NaN used to become a 1e-6 mm band.
    #[test]
    fn a_band_in_percent_is_checked() {
        for bad in [-1.0, 0.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                Band::percent(bad),
                Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                    name: "band_percent",
                    ..
                }))
            ));
        }
        // Relative to the first reference seen, whatever its sign.
        let mut mpc = Mpc::builder(plant())
            .band(Band::percent(2.0).unwrap())
            .build()
            .unwrap();
        mpc.update(-5.0, 0.0);
        assert_eq!(mpc.band_mm, Some(0.1));
    }

    /// Runs `steps` samples of the closed loop on `plant` at `r` mm ±0.1 mm and, after each,
    /// solves the same QP by clarabel (tightened to 1e-10): the dense path answered every
    /// sample, its answer meets the KKT conditions, violates no row (limits included) and has
    /// clarabel's objective. Returns the worst |Δu| of the first input (V) and the number of
    /// samples whose input was at the ±3 V limit.
    fn dense_matches_clarabel(plant: TransferFunction, r: f64, steps: usize) -> (f64, usize) {
        let mut builder = Mpc::builder(plant.clone()).band(Band::mm(0.1).unwrap());
        builder.clarabel_tol = 1e-10;
        let mut mpc = builder.build().unwrap();
        let mut sim = plant.simulator();
        let mut worst_du = 0.0f64;
        let mut at_limit = 0;
        for k in 0..steps {
            let y = ipmc_plant::DiscreteSystem::output(&sim);
            let u = mpc.update(r, y);
            if u.abs() >= 3.0 - 1e-6 {
                at_limit += 1;
            }
            ipmc_plant::DiscreteSystem::step(&mut sim, u);
            assert_eq!(
                mpc.stats().dense,
                k as u64 + 1,
                "sample {k}: {:?}",
                mpc.stats()
            );
            // The dense answer: KKT conditions to tolerance, no row violated.
            let kkt = mpc.dense.kkt_residuals();
            let x_dense = mpc.dense.x.clone();
            let f_dense = mpc.dense.objective(&x_dense);
            assert!(kkt.primal <= 1e-9 * (1.0 + FREE_BOUND_MM), "{k}: {kkt:?}");
            assert!(kkt.dual <= 1e-9 * (1.0 + 1e4), "{k}: {kkt:?}");
            assert!(kkt.gap <= 1e-9 * (1.0 + f_dense.abs()), "{k}: {kkt:?}");
            assert!(mpc.dense.violation(&x_dense) <= 1e-6, "{k}");
            assert!(
                x_dense[..mpc.config.blocks]
                    .iter()
                    .all(|v| v.abs() <= 3.0 + 1e-6)
            );
            // The reference on the same QP.
            let u_ref = mpc.solve_clarabel().expect("clarabel solves");
            let x_ref = mpc.solver.solution.x.clone();
            let f_ref = mpc.dense.objective(&x_ref);
            assert!(mpc.dense.violation(&x_ref) <= 1e-4, "{k}");
            // The same optimum to clarabel's tolerance, and never worse than clarabel's by more
            // than 1e-7 (seen: 8e-9).
            let scale = 1.0 + f_ref.abs();
            assert!(
                f_dense - f_ref <= 1e-7 * scale && f_ref - f_dense <= 1e-5 * scale,
                "sample {k}: dense {f_dense}, clarabel {f_ref}"
            );
            worst_du = worst_du.max((u - u_ref.clamp(-3.0, 3.0)).abs());
        }
        (worst_du, at_limit)
    }

    /// 15 s at the camera rate: the pre-bias at the limit, the hold, and its end (the limit
    /// reached, the band given up).
    #[test]
    fn the_dense_path_solves_the_qp_clarabel_solves_at_60_hz() {
        let (du, at_limit) = dense_matches_clarabel(plant(), 5.0, 900);
        assert!(du <= 2e-4, "{du}");
        assert!(at_limit >= 10, "{at_limit}");
    }

    /// 1.5 s at 1 kHz: the pre-bias at the limit and the start of the hold.
    #[test]
    fn the_dense_path_solves_the_qp_clarabel_solves_at_1_khz() {
        let plant = IpmcModel::default().discretize(1e-3).unwrap();
        let (du, at_limit) = dense_matches_clarabel(plant, 5.0, 1500);
        assert!(du <= 2e-4, "{du}");
        assert!(at_limit >= 10, "{at_limit}");
    }

    /// A negative setpoint (the output cost's sign flipped) and one beyond the limit's reach
    /// (3 V × 6 mm/V < 20 mm: the input at the limit, the band's slacks active throughout).
    #[test]
    fn the_dense_path_matches_clarabel_below_zero_and_beyond_reach() {
        let (du, _) = dense_matches_clarabel(plant(), -5.0, 300);
        assert!(du <= 2e-4, "{du}");
        let (du, at_limit) = dense_matches_clarabel(plant(), 20.0, 300);
        assert!(du <= 2e-4, "{du}");
        assert!(at_limit >= 290, "{at_limit}");
    }

    /// The default layout is the previous one at 60 Hz and 10 ms (49 / 65 points beyond the
    /// fine blocks' 11), and the QP keeps that size at 1 kHz.
    #[test]
    fn the_qp_keeps_its_size_at_fine_sample_periods() {
        let size = |ts: f64| {
            Mpc::builder(IpmcModel::default().discretize(ts).unwrap())
                .build()
                .unwrap()
                .qp_size()
        };
        assert_eq!(size(1.0 / 60.0), (20 + 50 + 1, 80 + 3 * 50));
        assert_eq!(size(0.01), (20 + 76 + 1, 80 + 3 * 76));
        let (nv, _) = size(1e-3);
        assert!(nv <= 20 + 11 + 66 + 1, "{nv}");
        assert!(matches!(
            Mpc::builder(plant()).band_points(0).build(),
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "band_points",
                ..
            }))
        ));
    }

    /// When the dense path's KKT check fails (here: one iteration allowed), clarabel answers
    /// that sample, and the counts say so.
    #[test]
    fn a_failed_dense_solve_falls_back_to_clarabel() {
        let mut mpc = Mpc::builder(plant()).build().unwrap();
        let mut reference = Mpc::builder(plant())
            .solver(QpSolver::Clarabel)
            .build()
            .unwrap();
        mpc.dense.max_iter = 1;
        for k in 0..40 {
            let y = k as f64 * 0.1;
            let (u, u_ref) = (mpc.update(5.0, y), reference.update(5.0, y));
            assert!((u - u_ref).abs() <= 1e-12, "{k}: {u} vs {u_ref}");
        }
        let stats = mpc.stats();
        assert_eq!(
            (stats.solves, stats.dense, stats.clarabel, stats.fallbacks),
            (40, 0, 40, 40)
        );
        assert_eq!(stats.failures, 0);
        let stats = reference.stats();
        assert_eq!((stats.dense, stats.clarabel, stats.fallbacks), (0, 40, 0));
    }

    /// A non-finite reference fails both solvers: counted, the previous input held.
    #[test]
    fn a_non_finite_reference_holds_the_previous_input() {
        let mut mpc = Mpc::builder(plant())
            .band(Band::mm(0.1).unwrap())
            .build()
            .unwrap();
        let u = mpc.update(5.0, 0.0);
        assert_eq!(mpc.update(f64::NAN, 0.0).to_bits(), u.to_bits());
        let stats = mpc.stats();
        assert_eq!((stats.solves, stats.dense, stats.failures), (2, 1, 1));
        // And the next finite sample is solved again (cold).
        mpc.update(5.0, 0.0);
        assert_eq!(mpc.stats().dense, 2);
    }

    #[test]
    fn commands_stay_in_the_limit() {
        let mut mpc = Mpc::builder(plant()).build().unwrap();
        for k in 0..30 {
            let u = mpc.update(5.0, k as f64 * 0.1);
            assert!(u.abs() <= 3.0 + 1e-12, "{u}");
        }
        assert_eq!(mpc.solve_counts().1, 0);
    }
}
