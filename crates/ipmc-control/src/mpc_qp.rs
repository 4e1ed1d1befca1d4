//! The MPC's condensed QP solved densely: a primal–dual interior-point method (Mehrotra's
//! predictor–corrector) that exploits the QP's structure, with every buffer allocated once.
//!
//! Variables `x = (v, s, t)`: the block inputs `v` (m), the band slacks `s` (one per
//! constraint point) and the peak `t`. The problem is
//!
//! ```text
//! min ½ Σ pᵥ,ₖ vₖ² + ½ ε Σ sₚ² + qᵀx
//! s.t.  ±vₖ ≤ L                      (2m rows, the input limit)
//!       ±gₚᵀv − sₚ ≤ hiₚ / loₚ         (2 per point, the soft band)
//!       −sₚ ≤ 0                       (1 per point)
//!       ±vₖ − t ≤ rₖ                  (2m rows, the peak)
//! ```
//!
//! in the row order of the clarabel formulation of [`crate::mpc`] (`b` is shared). Each
//! Newton system `(P + AᵀΘA) dx = r` is reduced to `(m + 1) × (m + 1)` by eliminating the
//! slacks (their block of the matrix is diagonal) and factored by Cholesky once per iteration
//! (two solves: predictor and corrector). Termination is a KKT check: primal and dual
//! residuals and the complementarity gap below tolerance — the same check
//! [`DenseQp::kkt_residuals`] offers callers.

/// `max |vᵢ|`, NaN if any `vᵢ` is NaN (plain comparisons, which vectorise; `f64::max` skips
/// NaN and does not).
fn max_abs(v: &[f64]) -> f64 {
    let mut m = 0.0f64;
    let mut nan = false;
    for x in v {
        let a = x.abs();
        nan |= a.is_nan();
        if a > m {
            m = a;
        }
    }
    if nan { f64::NAN } else { m }
}

/// The outcome of [`DenseQp::solve`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum DenseStatus {
    /// The KKT conditions hold to tolerance.
    Solved,
    /// No convergence within the iteration limit, a non-finite value, or a Newton system that
    /// is not positive definite: the caller falls back to another solver.
    Failed,
}

/// Primal residual `max(Ax + z − b)`, dual residual `‖Px + c + Aᵀλ‖∞` and gap `zᵀλ`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Kkt {
    pub primal: f64,
    pub dual: f64,
    pub gap: f64,
}

/// The structured QP and its solver's state (see the module docs).
#[derive(Debug, Clone)]
pub(crate) struct DenseQp {
    m: usize,
    np: usize,
    /// Band rows `gₚ` (np × m, row-major); `g_len[p]`: its non-zero prefix.
    g: Vec<f64>,
    g_len: Vec<usize>,
    /// Quadratic weights of `v` and of each slack.
    pv: Vec<f64>,
    eps_s: f64,
    /// Linear cost (m + np + 1) and right-hand side (4m + 3np), set by the caller.
    pub q: Vec<f64>,
    pub b: Vec<f64>,
    /// Iterates: x, slacks z (Ax + z = b) and multipliers λ.
    pub x: Vec<f64>,
    z: Vec<f64>,
    lam: Vec<f64>,
    // Work buffers.
    rp: Vec<f64>,
    rd: Vec<f64>,
    rc: Vec<f64>,
    w: Vec<f64>,
    rhs: Vec<f64>,
    dx: Vec<f64>,
    dz: Vec<f64>,
    dl: Vec<f64>,
    dz_aff: Vec<f64>,
    dl_aff: Vec<f64>,
    theta: Vec<f64>,
    /// Per point: θa − θb and the slack's pivot S.
    dd: Vec<f64>,
    sp: Vec<f64>,
    /// The reduced (m + 1)² system, Cholesky-factored in place (lower triangle).
    k: Vec<f64>,
    y: Vec<f64>,
    /// Iterations of the last solve.
    pub iterations: usize,
    /// Whether `x` and `λ` hold the last solve's optimum (a warm start for the next).
    pub warm: bool,
    /// Iteration limit ([`MAX_ITER`]; tests lower it to force the fallback).
    pub max_iter: usize,
}

/// Relative tolerances of the KKT check: primal (mm, V) to 1e-9 of the largest |b| and 1,
/// dual to 1e-9 of the largest cost, the gap to 1e-9 of the objective and 1.
const TOL: f64 = 1e-9;
const MAX_ITER: usize = 60;

/// How far a warm start's slacks (V, mm) and multipliers are pushed off zero: the slacks
/// barely (the last optimum's active set is kept), the multipliers to at least one (a cost
/// scale of the QP). Tried 1e-5 … 1e-1 and 1e-3 … 10 on 17 s closed loops on the relaxing
/// strip: ~9 iterations a sample at 60 Hz and ~5 at 1 kHz, against ~35 from a cold start.
const WARM_PUSH_Z: f64 = 1e-4;
const WARM_PUSH_LAMBDA: f64 = 1.0;

impl DenseQp {
    /// A QP with `m` blocks and the band rows `g` (np × m, row-major), quadratic weights `pv`
    /// on the blocks and `eps_s` on the slacks. `q` and `b` start at zero.
    pub(crate) fn new(m: usize, g: Vec<f64>, pv: Vec<f64>, eps_s: f64) -> Self {
        let np = g.len() / m;
        let g_len = g
            .chunks_exact(m)
            .map(|row| row.iter().rposition(|&v| v != 0.0).map_or(0, |i| i + 1))
            .collect();
        let nv = m + np + 1;
        let rows = 4 * m + 3 * np;
        Self {
            m,
            np,
            g,
            g_len,
            pv,
            eps_s,
            q: vec![0.0; nv],
            b: vec![0.0; rows],
            x: vec![0.0; nv],
            z: vec![1.0; rows],
            lam: vec![1.0; rows],
            rp: vec![0.0; rows],
            rd: vec![0.0; nv],
            rc: vec![0.0; rows],
            w: vec![0.0; rows],
            rhs: vec![0.0; nv],
            dx: vec![0.0; nv],
            dz: vec![0.0; rows],
            dl: vec![0.0; rows],
            dz_aff: vec![0.0; rows],
            dl_aff: vec![0.0; rows],
            theta: vec![0.0; rows],
            dd: vec![0.0; np],
            sp: vec![0.0; np],
            k: vec![0.0; (m + 1) * (m + 1)],
            y: vec![0.0; m + 1],
            iterations: 0,
            warm: false,
            max_iter: MAX_ITER,
        }
    }

    /// Number of variables (m + np + 1) and of rows (4m + 3np).
    pub(crate) fn dims(&self) -> (usize, usize) {
        (self.m + self.np + 1, 4 * self.m + 3 * self.np)
    }

    fn row(&self, p: usize) -> &[f64] {
        let m = self.m;
        &self.g[p * m..p * m + self.g_len[p]]
    }

    /// `out = A x`.
    fn a_mul(&self, x: &[f64], out: &mut [f64]) {
        let (m, np) = (self.m, self.np);
        let t = x[m + np];
        let peak = 2 * m + 3 * np;
        for k in 0..m {
            out[2 * k] = x[k];
            out[2 * k + 1] = -x[k];
            out[peak + 2 * k] = x[k] - t;
            out[peak + 2 * k + 1] = -x[k] - t;
        }
        for p in 0..np {
            let gv: f64 = self.row(p).iter().zip(x).map(|(g, v)| g * v).sum();
            let s = x[m + p];
            out[2 * m + 2 * p] = gv - s;
            out[2 * m + 2 * p + 1] = -gv - s;
            out[2 * m + 2 * np + p] = -s;
        }
    }

    /// `out = Aᵀ y`.
    fn at_mul(&self, y: &[f64], out: &mut [f64]) {
        let (m, np) = (self.m, self.np);
        let peak = 2 * m + 3 * np;
        let mut t = 0.0;
        for k in 0..m {
            out[k] = y[2 * k] - y[2 * k + 1] + y[peak + 2 * k] - y[peak + 2 * k + 1];
            t -= y[peak + 2 * k] + y[peak + 2 * k + 1];
        }
        for p in 0..np {
            let (ya, yb) = (y[2 * m + 2 * p], y[2 * m + 2 * p + 1]);
            let d = ya - yb;
            let len = self.g_len[p];
            for (o, g) in out[..len].iter_mut().zip(&self.g[p * m..p * m + len]) {
                *o += g * d;
            }
            out[m + p] = -ya - yb - y[2 * m + 2 * np + p];
        }
        out[m + np] = t;
    }

    /// `out = P x + q`.
    fn grad(&self, x: &[f64], out: &mut [f64]) {
        let m = self.m;
        for (k, o) in out.iter_mut().enumerate() {
            let quad = if k < m {
                self.pv[k] * x[k]
            } else if k < m + self.np {
                self.eps_s * x[k]
            } else {
                0.0
            };
            *o = quad + self.q[k];
        }
    }

    /// The objective `½ xᵀPx + qᵀx` at `x`.
    pub(crate) fn objective(&self, x: &[f64]) -> f64 {
        let m = self.m;
        let mut f = 0.0;
        for (k, (&xk, &qk)) in x.iter().zip(&self.q).enumerate() {
            let p = if k < m {
                self.pv[k]
            } else if k < m + self.np {
                self.eps_s
            } else {
                0.0
            };
            f += 0.5 * p * xk * xk + qk * xk;
        }
        f
    }

    /// The largest violation `max(Ax − b, 0)` of `x`.
    #[cfg(test)]
    pub(crate) fn violation(&mut self, x: &[f64]) -> f64 {
        let mut ax = std::mem::take(&mut self.rc);
        self.a_mul(x, &mut ax);
        let worst = ax
            .iter()
            .zip(&self.b)
            .map(|(a, b)| a - b)
            .fold(0.0f64, f64::max);
        self.rc = ax;
        worst
    }

    /// The KKT residuals of the current iterate (see [`Kkt`]).
    pub(crate) fn kkt_residuals(&mut self) -> Kkt {
        self.residuals();
        Kkt {
            primal: max_abs(&self.rp),
            dual: max_abs(&self.rd),
            gap: self.z.iter().zip(&self.lam).map(|(z, l)| z * l).sum(),
        }
    }

    /// `rp = Ax + z − b`, `rd = Px + q + Aᵀλ`.
    fn residuals(&mut self) {
        let mut rp = std::mem::take(&mut self.rp);
        let mut rd = std::mem::take(&mut self.rd);
        let mut tmp = std::mem::take(&mut self.dx);
        self.a_mul(&self.x, &mut rp);
        for ((r, z), b) in rp.iter_mut().zip(&self.z).zip(&self.b) {
            *r += z - b;
        }
        self.grad(&self.x, &mut rd);
        self.at_mul(&self.lam, &mut tmp);
        for (r, t) in rd.iter_mut().zip(&tmp) {
            *r += t;
        }
        self.rp = rp;
        self.rd = rd;
        self.dx = tmp;
    }

    /// Forms and factors the reduced Newton matrix for `θ = λ/z`. False if it is not
    /// (numerically) positive definite.
    fn factor(&mut self) -> bool {
        let (m, np) = (self.m, self.np);
        let n1 = m + 1;
        for ((t, l), z) in self.theta.iter_mut().zip(&self.lam).zip(&self.z) {
            *t = l / z;
        }
        let th = &self.theta;
        let peak = 2 * m + 3 * np;
        self.k.iter_mut().for_each(|v| *v = 0.0);
        let mut ktt = 0.0;
        for k in 0..m {
            let (pa, pb) = (th[peak + 2 * k], th[peak + 2 * k + 1]);
            self.k[k * n1 + k] = self.pv[k] + th[2 * k] + th[2 * k + 1] + pa + pb;
            self.k[m * n1 + k] = -(pa - pb);
            ktt += pa + pb;
        }
        self.k[m * n1 + m] = ktt;
        for p in 0..np {
            let (ta, tb, tc) = (
                th[2 * m + 2 * p],
                th[2 * m + 2 * p + 1],
                th[2 * m + 2 * np + p],
            );
            let s = self.eps_s + ta + tb + tc;
            let d = ta - tb;
            self.dd[p] = d;
            self.sp[p] = s;
            let c = ta + tb - d * d / s;
            let len = self.g_len[p];
            let g = &self.g[p * m..p * m + len];
            for i in 0..len {
                let ci = c * g[i];
                let row = &mut self.k[i * n1..i * n1 + i + 1];
                for (kv, gj) in row.iter_mut().zip(&g[..=i]) {
                    *kv += ci * gj;
                }
            }
        }
        // Cholesky, lower triangle in place.
        for j in 0..n1 {
            let mut d = self.k[j * n1 + j];
            for l in 0..j {
                d -= self.k[j * n1 + l] * self.k[j * n1 + l];
            }
            if !(d > 0.0 && d.is_finite()) {
                return false;
            }
            let d = d.sqrt();
            self.k[j * n1 + j] = d;
            for i in j + 1..n1 {
                let mut v = self.k[i * n1 + j];
                for l in 0..j {
                    v -= self.k[i * n1 + l] * self.k[j * n1 + l];
                }
                self.k[i * n1 + j] = v / d;
            }
        }
        true
    }

    /// Solves the factored Newton system `(P + AᵀΘA) dx = rhs` (the `rhs` buffer) into `dx`.
    fn newton_solve(&mut self) {
        let (m, np) = (self.m, self.np);
        let n1 = m + 1;
        // Reduced right-hand side: r_v + Σ dd g r_s / S, r_t.
        for i in 0..m {
            self.y[i] = self.rhs[i];
        }
        self.y[m] = self.rhs[m + np];
        for p in 0..np {
            let f = self.dd[p] * self.rhs[m + p] / self.sp[p];
            let len = self.g_len[p];
            for (yi, g) in self.y[..len].iter_mut().zip(&self.g[p * m..p * m + len]) {
                *yi += f * g;
            }
        }
        // L Lᵀ y = r.
        for i in 0..n1 {
            let mut v = self.y[i];
            for l in 0..i {
                v -= self.k[i * n1 + l] * self.y[l];
            }
            self.y[i] = v / self.k[i * n1 + i];
        }
        for i in (0..n1).rev() {
            let mut v = self.y[i];
            for l in i + 1..n1 {
                v -= self.k[l * n1 + i] * self.y[l];
            }
            self.y[i] = v / self.k[i * n1 + i];
        }
        self.dx[..m].copy_from_slice(&self.y[..m]);
        self.dx[m + np] = self.y[m];
        for p in 0..np {
            let gv: f64 = self.row(p).iter().zip(&self.y).map(|(g, v)| g * v).sum();
            self.dx[m + p] = (self.rhs[m + p] + self.dd[p] * gv) / self.sp[p];
        }
    }

    /// One Newton direction for the complementarity residual `rc` (buffer): fills dx, dz, dl.
    fn direction(&mut self) {
        // w = (λ rp − rc)/z; rhs = −rd − Aᵀw.
        for i in 0..self.w.len() {
            self.w[i] = (self.lam[i] * self.rp[i] - self.rc[i]) / self.z[i];
        }
        let mut rhs = std::mem::take(&mut self.rhs);
        self.at_mul(&self.w, &mut rhs);
        for (r, d) in rhs.iter_mut().zip(&self.rd) {
            *r = -*r - d;
        }
        self.rhs = rhs;
        self.newton_solve();
        // dz = −rp − A dx; dλ = Θ A dx + w.
        let mut adx = std::mem::take(&mut self.dz);
        self.a_mul(&self.dx, &mut adx);
        for ((((a, dl), th), w), rp) in adx
            .iter_mut()
            .zip(&mut self.dl)
            .zip(&self.theta)
            .zip(&self.w)
            .zip(&self.rp)
        {
            *dl = th * *a + w;
            *a = -rp - *a;
        }
        self.dz = adx;
    }

    /// Largest step in (0, 1] keeping z + α dz and λ + α dλ non-negative.
    fn max_step(z: &[f64], dz: &[f64], l: &[f64], dl: &[f64]) -> f64 {
        let mut a = 1.0f64;
        // Divides only where the step must shrink (`v + a·d < 0` ⇔ `−v/d < a` for d < 0).
        for (((z, dz), l), dl) in z.iter().zip(dz).zip(l).zip(dl) {
            if z + a * dz < 0.0 {
                a = -z / dz;
            }
            if l + a * dl < 0.0 {
                a = -l / dl;
            }
        }
        a
    }

    /// Solves the QP for the current `q` and `b`: warm from the last optimum if [`Self::warm`]
    /// (its slacks and multipliers pushed off zero, [`WARM_PUSH_Z`], [`WARM_PUSH_LAMBDA`]),
    /// else cold from
    /// `x = 0`, `z = max(b, 1)`, `λ = 1`. On [`DenseStatus::Solved`] the solution is in `x`.
    pub(crate) fn solve(&mut self) -> DenseStatus {
        let rows = self.b.len();
        // Start: z = max(b − Ax, 1), λ = 1 (an infeasible start is fine); warm, from the last
        // optimum pushed off the boundary.
        let mut ax = std::mem::take(&mut self.rc);
        if !self.warm {
            self.x.iter_mut().for_each(|v| *v = 0.0);
        }
        self.a_mul(&self.x, &mut ax);
        let (z_min, warm) = if self.warm {
            (WARM_PUSH_Z, true)
        } else {
            (1.0, false)
        };
        for (((z, l), b), a) in self.z.iter_mut().zip(&mut self.lam).zip(&self.b).zip(&ax) {
            *z = (b - a).max(z_min);
            *l = if warm { l.max(WARM_PUSH_LAMBDA) } else { 1.0 };
        }
        self.rc = ax;
        self.warm = false;
        let b_scale = 1.0 + max_abs(&self.b);
        // (A tighter dual tolerance on the blocks alone, 1e-9 absolute, stalls in ~0.1 % of
        // the samples: rounding of the 1e4-weighted slacks' multipliers.)
        let c_scale = 1.0 + max_abs(&self.q);
        self.iterations = 0;
        for it in 0..self.max_iter {
            let kkt = self.kkt_residuals();
            let obj = self.objective(&self.x);
            if !(kkt.primal.is_finite()
                && kkt.dual.is_finite()
                && kkt.gap.is_finite()
                && obj.is_finite())
            {
                return DenseStatus::Failed;
            }
            if kkt.primal <= TOL * b_scale
                && kkt.dual <= TOL * c_scale
                && kkt.gap <= TOL * (1.0 + obj.abs())
            {
                self.iterations = it;
                self.warm = true;
                return DenseStatus::Solved;
            }
            if !self.factor() {
                return DenseStatus::Failed;
            }
            let mu = kkt.gap / rows as f64;
            // Predictor.
            for i in 0..rows {
                self.rc[i] = self.z[i] * self.lam[i];
            }
            self.direction();
            let a_aff = Self::max_step(&self.z, &self.dz, &self.lam, &self.dl);
            let mut mu_aff = 0.0;
            for i in 0..rows {
                mu_aff += (self.z[i] + a_aff * self.dz[i]) * (self.lam[i] + a_aff * self.dl[i]);
            }
            mu_aff /= rows as f64;
            let sigma = (mu_aff / mu).clamp(0.0, 1.0).powi(3);
            std::mem::swap(&mut self.dz_aff, &mut self.dz);
            std::mem::swap(&mut self.dl_aff, &mut self.dl);
            // Corrector.
            for i in 0..rows {
                self.rc[i] = self.z[i] * self.lam[i] + self.dz_aff[i] * self.dl_aff[i] - sigma * mu;
            }
            self.direction();
            let a = (0.99 * Self::max_step(&self.z, &self.dz, &self.lam, &self.dl)).min(1.0);
            for (x, d) in self.x.iter_mut().zip(&self.dx) {
                *x += a * d;
            }
            for i in 0..rows {
                self.z[i] += a * self.dz[i];
                self.lam[i] += a * self.dl[i];
            }
        }
        self.iterations = self.max_iter;
        DenseStatus::Failed
    }
}
