//! Model reduction in discrete time: balanced truncation, balanced residualisation and the
//! paper's pole-zero cancellation route.
//!
//! - [`hankel_singular_values`]: the Hankel singular values (HSVs) of a stable model, largest
//!   first — how much each state of a balanced realisation contributes to the input-output
//!   behaviour.
//! - [`balanced_truncation`]: the square-root balanced truncation (SLICOT `AB09AD`, `JOB='B'`);
//!   accurate at high frequencies.
//! - [`balanced_residualization`]: singular perturbation of the balanced realisation; it keeps
//!   the DC gain exactly, which suits IPMC models (their static deflection matters most).
//! - [`cancel_and_reduce`]: the paper's recipe — "comparison of poles with zeros,
//!   approximations of equal values" ([`TransferFunction::cancel_pole_zero`]), then
//!   "adjustment of residual terms" (balanced residualisation) if still needed.
//!
//! Each returns a [`Reduction`]: the reduced model, the HSVs of the full model, the H∞ error
//! bound `2 Σ` (discarded HSVs) and the [`ReductionMethod`].
//!
//! ```
//! use ipmc_ident::ipmc_plant::{TransferFunction, model, poly};
//! use ipmc_ident::reduce::{balanced_residualization, cancel_and_reduce, hankel_singular_values};
//!
//! // A slow third-order plant: poles at 0.9998, 0.99 and 0.5.
//! let den = poly::mul(&poly::mul(&[1.0, -0.9998], &[1.0, -0.99]), &[1.0, -0.5]);
//! let g = TransferFunction::new(vec![1e-4, 2e-5, 1e-6], den, 1e-3)?;
//! let hsv = hankel_singular_values(&g)?;
//! assert_eq!(hsv.len(), 3);
//! let r = balanced_residualization(&g, 1)?;
//! assert_eq!(r.model.order(), 1);
//! let (dc, dc_r) = (g.dc_gain().unwrap(), r.model.dc_gain().unwrap());
//! assert!((dc - dc_r).abs() <= 1e-9 * dc.abs()); // residualisation keeps the DC gain
//! assert!(r.error_bound <= 2.0 * (hsv[1] + hsv[2]) * (1.0 + 1e-12));
//!
//! // The paper's eq. (2): the integrator at z = 1 cancels against the zero at 0.99999905.
//! let eq2 = model::paper_model(1e-3)?;
//! let first = cancel_and_reduce(&eq2, 1, 1e-5)?;
//! assert!((first.model.dc_gain().unwrap() - 0.0060).abs() < 1e-6);
//! # Ok::<(), ipmc_ident::Error>(())
//! ```
//!
//! # Method
//!
//! **Realisation.** The coefficients of an IPMC model in `z` hide its poles: with poles within
//! 2.5e-4 of `z = 1`, rounding a companion matrix moves `1 − p` by ~3e-7 relative. So the model
//! is never balanced from its controllable canonical form. Instead the poles come from
//! [`ipmc_plant::poly::roots`] (solved in `w = z − 1`), the numerator is shifted to `w` in
//! double-double arithmetic, and the stable part is realised as a cascade of first-order
//! sections and normal 2×2 blocks for complex pairs, written as `A = I + F` with `F` kept
//! separately: every computation that needs `1 − p` uses `F` and never forms `I − A`.
//!
//! **Gramians.** The discrete Lyapunov equations `A P Aᵀ − P + B Bᵀ = 0` and
//! `Aᵀ Q A − Q + Cᵀ C = 0` are solved by the squared Smith ("doubling") iteration in factored
//! form: with `P = Z Zᵀ`, `Z ← R(Z, A_k Z)` (the triangular factor of a QR decomposition) and
//! `A_k ← A_k²`. Every step adds a positive semidefinite term without cancellation; keeping
//! the factor instead of `P` (as Hammarling's method does) keeps the small Hankel singular
//! values accurate to rounding of the largest. While `A_k` is near `I` it is carried as
//! `F_k = A_k − I` with `F_{k+1} = F_k (2I + F_k)`, so that `1 − ρ` loses no digits. It
//! converges in about `log2(1/(1 − ρ)) + 6` steps for a spectral radius ρ (18 for ρ = 0.99975)
//! and works for any order.
//!
//! **Square-root method.** With `P = Lp Lpᵀ`, `Q = Lq Lqᵀ` and `Lqᵀ Lp = U Σ Vᵀ`, the balancing
//! projections are `T = Lp V Σ^{-1/2}` and `T⁻ = Σ^{-1/2} Uᵀ Lqᵀ`; the HSVs are `diag(Σ)`.
//! States whose HSVs are at the rounding level (≤ n·ε·σ₁: uncontrollable or unobservable) are
//! always removed, so a non-minimal model can come out with fewer states than asked.
//!
//! **Unstable and marginal poles** (`|p| ≥ 1 −` [`MARGINAL_TOLERANCE`], such as the integrator
//! of the paper's eq. (2)) cannot be balanced. The model is split additively, `G = G_s + G_u`:
//! `den = D_u·D_s` from the roots, and `num − d·den = N_s·D_u + N_u·D_s` is solved as a
//! Sylvester (Bézout) linear system in `w = z − 1`. `G_s` (with the direct term `d`) is
//! reduced, `G_u` is added back unchanged; the reduced order counts its poles. Asking for
//! fewer states than there are unstable or marginal poles is [`Error::Unreducible`].
//!
//! # Accuracy
//!
//! Against SLICOT `AB09AD` (through slycot) on the shared `resonant_4th` plant (poles at
//! 0.99975 and 0.99126 ± 0.049j, 0.99127), reduced to order 2: the HSVs agree to 3.6e-10,
//! 2.9e-10, 3.1e-11 and 1.8e-8 relative, the reduced numerator and denominator to 1.3e-9 and
//! 5e-12, the step response to 1.3e-9 of its peak. A 60-digit evaluation of the same
//! square-root method shows that these differences are SLICOT's: this module agrees with it
//! to 3.4e-13 (HSVs) and 1.2e-14 (reduced coefficients). The Lyapunov residuals
//! `‖A P Aᵀ − P + B Bᵀ‖_F / ‖P‖_F` are ~1e-16.

use ipmc_plant::poly::{self, Complex64};
use ipmc_plant::{StateSpace, TransferFunction};
use nalgebra::{DMatrix, DVector, RowDVector, SVD};

use crate::{Error, Result};

/// Poles with `|p| ≥ 1 − MARGINAL_TOLERANCE` count as marginal or unstable: they are kept
/// unchanged rather than balanced. (The integrator of the paper's eq. (2) comes out of its
/// rounded coefficients ~1e-14 from `z = 1`; IPMC relaxation poles at `1 − 2.5e-4` are
/// stable and are balanced.)
pub const MARGINAL_TOLERANCE: f64 = 1e-12;

/// The most doubling steps of the Lyapunov solver: more than twice the ~47 that a spectral
/// radius of `1 −` [`MARGINAL_TOLERANCE`] needs.
const MAX_DOUBLINGS: usize = 128;

/// How a [`Reduction`] was computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub enum ReductionMethod {
    /// Square-root balanced truncation ([`balanced_truncation`]).
    BalancedTruncation,
    /// Balanced singular perturbation approximation ([`balanced_residualization`]).
    BalancedResidualization,
    /// Pole-zero cancellation, then balanced residualisation if the order is still too high
    /// ([`cancel_and_reduce`]).
    CancelThenResidualize,
    /// The modes of lowest natural frequency, DC gain matched
    /// ([`crate::modal::modal_reduction`]).
    Modal,
}

/// A reduced model and what is known about its error.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Reduction {
    /// The reduced model, at the sample period of the full one. Its order is the one asked
    /// for, or lower when the full model is not minimal (or, for
    /// [`ReductionMethod::CancelThenResidualize`], when cancellation alone got below it).
    #[cfg_attr(feature = "serde", serde(skip))]
    pub model: TransferFunction,
    /// The Hankel singular values of the full model, largest first, one per state. Each
    /// unstable or marginal pole counts as `f64::INFINITY` (MATLAB's `hsvd` convention), so
    /// these come first. For [`ReductionMethod::CancelThenResidualize`], the full model is the
    /// one left after cancellation.
    pub hankel_singular_values: Vec<f64>,
    /// The H∞ bound `2 Σ` (discarded Hankel singular values): `|G(e^{jω}) − G_r(e^{jω})|` never
    /// exceeds it, for truncation and residualisation alike. Zero when nothing was discarded.
    /// For [`ReductionMethod::CancelThenResidualize`] it bounds the residualisation step only:
    /// the cancellation itself is not bounded (removing eq. (2)'s integrator changes the DC
    /// gain from infinite to finite). NaN for [`ReductionMethod::Modal`], which has no
    /// a-priori bound.
    pub error_bound: f64,
    /// How the model was reduced.
    pub method: ReductionMethod,
}

/// The Hankel singular values of a stable model, largest first (one per state; an empty list
/// for a static gain).
///
/// # Errors
/// [`Error::Unreducible`] naming the poles on or outside the unit circle (the Gramians do
/// not exist); [`Error::Numerical`] if the Lyapunov solver fails or overflows;
/// [`Error::Plant`] if the poles cannot be computed.
pub fn hankel_singular_values(tf: &TransferFunction) -> Result<Vec<f64>> {
    let split = Split::new(tf)?;
    if !split.unstable_poles.is_empty() {
        return Err(Error::Unreducible {
            reason: format!(
                "Hankel singular values need a stable model, but {} of its poles lie on or \
                 outside the unit circle: {}",
                split.unstable_poles.len(),
                format_poles(&split.unstable_poles)
            ),
        });
    }
    match &split.stable {
        Some(r) => Ok(Balanced::new(r)?.hsv),
        None => Ok(Vec::new()),
    }
}

/// Square-root balanced truncation to `order` states: keeps the `order` largest Hankel
/// singular values (counting each unstable or marginal pole, which is kept, as one).
///
/// Exact at `z → ∞` (the direct term is unchanged); good at high frequencies, while the DC
/// gain moves by up to the error bound (use [`balanced_residualization`] to keep it).
///
/// # Errors
/// [`Error::InvalidOrder`] unless `1 ≤ order < tf.order()`; [`Error::Unreducible`] when
/// `order` is below the number of unstable or marginal poles; [`Error::Numerical`];
/// [`Error::Plant`] if the poles cannot be computed.
pub fn balanced_truncation(tf: &TransferFunction, order: usize) -> Result<Reduction> {
    reduce(tf, order, ReductionMethod::BalancedTruncation)
}

/// Balanced residualisation (singular perturbation approximation) to `order` states.
///
/// The discarded balanced states `x₂` are set to their steady state,
/// `x₂ = (I − A₂₂)⁻¹ (A₂₁ x₁ + B₂ u)`, which gives
/// `A_r = A₁₁ + A₁₂ (I − A₂₂)⁻¹ A₂₁`, `B_r = B₁ + A₁₂ (I − A₂₂)⁻¹ B₂`,
/// `C_r = C₁ + C₂ (I − A₂₂)⁻¹ A₂₁`, `D_r = D + C₂ (I − A₂₂)⁻¹ B₂`. The DC gain is preserved
/// exactly (to rounding); the reduced model generally has a direct term even when the full
/// one is strictly proper. Unstable or marginal poles are kept as in [`balanced_truncation`].
///
/// # Errors
/// As [`balanced_truncation`].
pub fn balanced_residualization(tf: &TransferFunction, order: usize) -> Result<Reduction> {
    reduce(tf, order, ReductionMethod::BalancedResidualization)
}

/// The paper's reduction: cancel every pole-zero pair closer than `tolerance` in the z-plane
/// ([`TransferFunction::cancel_pole_zero`]), then, if the model still has more than `order`
/// states, reduce it by [`balanced_residualization`].
///
/// For the paper's eq. (2) with `tolerance = 1e-5`, the integrator cancels against the zero
/// at 0.99999905 and the result is `5.25005e-5/(z − 0.99125)`, DC gain ≈ 0.0060.
///
/// # Errors
/// [`Error::InvalidOrder`] unless `1 ≤ order < tf.order()`; [`Error::InvalidParameter`]
/// unless `tolerance` is finite and ≥ 0; then as [`balanced_residualization`].
pub fn cancel_and_reduce(tf: &TransferFunction, order: usize, tolerance: f64) -> Result<Reduction> {
    check_order(tf, order)?;
    if !(tolerance.is_finite() && tolerance >= 0.0) {
        return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "tolerance",
            value: tolerance,
            expected: "a finite distance >= 0 in the z-plane",
        }));
    }
    let cancelled = tf.cancel_pole_zero(tolerance)?;
    let split = Split::new(&cancelled)?;
    if cancelled.order() <= order {
        // Cancellation was enough: return it as is, not re-rounded through a realisation.
        return Ok(Reduction {
            hankel_singular_values: split.hankel_singular_values()?,
            model: cancelled,
            error_bound: 0.0,
            method: ReductionMethod::CancelThenResidualize,
        });
    }
    let mut reduction = split.reduce(order, ReductionMethod::BalancedResidualization)?;
    reduction.method = ReductionMethod::CancelThenResidualize;
    Ok(reduction)
}

/// Validates `order`, splits the model and reduces it.
fn reduce(tf: &TransferFunction, order: usize, method: ReductionMethod) -> Result<Reduction> {
    check_order(tf, order)?;
    Split::new(tf)?.reduce(order, method)
}

/// `1 ≤ order < tf.order()`.
fn check_order(tf: &TransferFunction, order: usize) -> Result<()> {
    if order == 0 {
        return Err(Error::InvalidOrder {
            name: "reduced order",
            value: order,
            reason: "must be at least 1",
        });
    }
    if order >= tf.order() {
        return Err(Error::InvalidOrder {
            name: "reduced order",
            value: order,
            reason: "must be less than the order of the model",
        });
    }
    Ok(())
}

/// `p₁, p₂, …` with enough digits to tell a pole at 1 from one at 0.99999.
fn format_poles(poles: &[Complex64]) -> String {
    let one = |p: &Complex64| {
        if p.im == 0.0 {
            format!("{:.12}", p.re)
        } else {
            format!("{:.12}{:+.12}j", p.re, p.im)
        }
    };
    poles.iter().map(one).collect::<Vec<_>>().join(", ")
}

/// A strictly proper stable part realised as `x[n+1] = (I + F) x[n] + B u[n]`, `y = C x`.
#[derive(Debug, Clone)]
struct Realisation {
    /// `A − I`, stored exactly (its diagonal holds `p − 1`).
    f: DMatrix<f64>,
    b: DVector<f64>,
    c: RowDVector<f64>,
}

/// `G = d + G_s + G_u`: the stable strictly proper part realised, the direct term, and the
/// unstable/marginal part as a strictly proper transfer function.
#[derive(Debug, Clone)]
struct Split {
    stable: Option<Realisation>,
    d: f64,
    unstable: Option<TransferFunction>,
    unstable_poles: Vec<Complex64>,
    ts_s: f64,
}

impl Split {
    fn new(tf: &TransferFunction) -> Result<Self> {
        let n = tf.order();
        let den = tf.den();
        let num = tf.num_padded();
        let d = num[0];
        // The strictly proper numerator num − d·den, exact in double-double, shifted to w.
        let (hi, lo): (Vec<f64>, Vec<f64>) = (1..=n)
            .map(|k| {
                let (p, pe) = two_prod(d, den[k]);
                let (s, se) = two_sum(num[k], -p);
                (s, se - pe)
            })
            .unzip();
        let numerator_w = poly::taylor_shift(&hi, &lo, 1.0);
        if !numerator_w.iter().all(|v| v.is_finite()) {
            return Err(Error::Numerical {
                what: "numerator in w = z - 1 (overflow)",
            });
        }
        let (unstable_poles, stable_poles): (Vec<Complex64>, Vec<Complex64>) = tf
            .poles()?
            .into_iter()
            .partition(|p| p.norm() >= 1.0 - MARGINAL_TOLERANCE);
        let to_w = |p: &Complex64| Complex64::new(p.re - 1.0, p.im);
        let stable_w: Vec<Complex64> = stable_poles.iter().map(to_w).collect();
        let unstable_w: Vec<Complex64> = unstable_poles.iter().map(to_w).collect();
        let (ns, nu) = (stable_w.len(), unstable_w.len());
        let (stable_num, unstable_num) = if nu == 0 {
            (numerator_w, Vec::new())
        } else if ns == 0 {
            (Vec::new(), numerator_w)
        } else {
            bezout(
                &numerator_w,
                &poly::from_roots(&stable_w),
                &poly::from_roots(&unstable_w),
            )?
        };
        let stable = if ns == 0 {
            None
        } else {
            Some(cascade(&stable_w, &stable_num)?)
        };
        let unstable = if nu == 0 {
            None
        } else {
            let num_z = poly::taylor_shift(&unstable_num, &[], -1.0);
            Some(TransferFunction::new(
                num_z,
                poly::from_roots(&unstable_poles),
                tf.ts_s(),
            )?)
        };
        Ok(Self {
            stable,
            d,
            unstable,
            unstable_poles,
            ts_s: tf.ts_s(),
        })
    }

    /// The HSVs of the stable part, after one `f64::INFINITY` per unstable or marginal pole.
    fn hankel_singular_values(&self) -> Result<Vec<f64>> {
        let mut hsv = vec![f64::INFINITY; self.unstable_poles.len()];
        if let Some(r) = &self.stable {
            hsv.extend(Balanced::new(r)?.hsv);
        }
        Ok(hsv)
    }

    /// Reduces to `order` states in all (`1 ≤ order <` the full order).
    fn reduce(&self, order: usize, method: ReductionMethod) -> Result<Reduction> {
        let nu = self.unstable_poles.len();
        if order < nu {
            return Err(Error::Unreducible {
                reason: format!(
                    "{nu} poles lie on or outside the unit circle ({}) and are kept unchanged, \
                     so the reduced order must be at least {nu}, not {order}",
                    format_poles(&self.unstable_poles)
                ),
            });
        }
        let mut hsv = vec![f64::INFINITY; nu];
        let (stable_model, error_bound) = match &self.stable {
            None => (
                TransferFunction::new(vec![self.d], vec![1.0], self.ts_s)?,
                0.0,
            ),
            Some(r) => {
                let balanced = Balanced::new(r)?;
                let (model, bound) = balanced.reduce(r, self.d, order - nu, method, self.ts_s)?;
                hsv.extend_from_slice(&balanced.hsv);
                (model, bound)
            }
        };
        let model = match &self.unstable {
            Some(gu) => stable_model.parallel(gu)?,
            None => stable_model,
        };
        Ok(Reduction {
            model,
            hankel_singular_values: hsv,
            error_bound,
            method,
        })
    }
}

/// Solves `s = N_s·D_u + N_u·D_s` for `deg N_s < deg D_s`, `deg N_u < deg D_u` (unique for
/// coprime `D_s`, `D_u`): the Sylvester matrix of the two denominators, solved with full
/// pivoting. All polynomials in descending powers; `s` has `deg D_s + deg D_u` coefficients.
fn bezout(s: &[f64], ds: &[f64], du: &[f64]) -> Result<(Vec<f64>, Vec<f64>)> {
    let (ns, nu) = (ds.len() - 1, du.len() - 1);
    let n = ns + nu;
    let mut m = DMatrix::<f64>::zeros(n, n);
    for j in 0..ns {
        for (i, &c) in du.iter().enumerate() {
            m[(j + i, j)] = c;
        }
    }
    for j in 0..nu {
        for (i, &c) in ds.iter().enumerate() {
            m[(j + i, ns + j)] = c;
        }
    }
    let x = m
        .full_piv_lu()
        .solve(&DVector::from_column_slice(s))
        .filter(|x| x.iter().all(|v| v.is_finite()))
        .ok_or(Error::Numerical {
            what: "stable/unstable decomposition",
        })?;
    Ok((x.as_slice()[..ns].to_vec(), x.as_slice()[ns..].to_vec()))
}

/// A block of the cascade realisation, in `w = z − 1`.
#[derive(Debug, Clone, Copy)]
enum Block {
    /// A real pole `1 + w`.
    Real(f64),
    /// A complex pair `1 + σ ± jω`, ω > 0.
    Pair(f64, f64),
}

impl Block {
    /// The monic factor of the denominator in `w`.
    fn factor(self) -> Vec<f64> {
        match self {
            Block::Real(w) => vec![1.0, -w],
            Block::Pair(s, o) => vec![1.0, -2.0 * s, s * s + o * o],
        }
    }
}

/// The cascade realisation of `num(w) / Π (w − w_i)` (`deg num < n`), with `A = I + F`.
///
/// Block k is `[w_k]` for a real pole and the normal block `[[σ, ω], [−ω, σ]]` for a complex
/// pair; block 1 is driven by `u`, block k + 1 by a state of block k whose transfer is
/// `π_k / f_k(w)` (`π = 1`, or ω for a pair), scaled by `f_k(0)/π_k` so that every section
/// passes DC with unit gain (states of comparable size). The output weights come from the
/// Newton-like expansion `num = Σ_k ρ_k Π_{i>k} f_i` with `deg ρ_k < deg f_k`, obtained by
/// repeated division by the last factor.
fn cascade(poles_w: &[Complex64], num: &[f64]) -> Result<Realisation> {
    let blocks: Vec<Block> = poles_w
        .iter()
        .filter(|p| p.im >= 0.0)
        .map(|p| {
            if p.im == 0.0 {
                Block::Real(p.re)
            } else {
                Block::Pair(p.re, p.im)
            }
        })
        .collect();
    let n = poles_w.len();
    let size = |b: &Block| match b {
        Block::Real(_) => 1,
        Block::Pair(..) => 2,
    };
    if blocks.iter().map(size).sum::<usize>() != n {
        // The roots come exactly conjugate-symmetric from `poly::roots`; anything else is a
        // failure of the root finder.
        return Err(Error::Numerical {
            what: "cascade realisation (unpaired complex pole)",
        });
    }
    let mut remainders = vec![Vec::new(); blocks.len()];
    let mut t = num.to_vec();
    for (k, block) in blocks.iter().enumerate().rev() {
        let (q, r) = divmod_monic(&t, &block.factor());
        remainders[k] = r;
        t = q;
    }
    let mut f = DMatrix::<f64>::zeros(n, n);
    let mut b = DVector::<f64>::zeros(n);
    let mut c = RowDVector::<f64>::zeros(n);
    // `gain`: Π_{i<k} f_i(0), the DC-normalising gains accumulated along the cascade.
    let (mut offset, mut gain) = (0, 1.0);
    let mut pass: Option<(usize, f64)> = None;
    for (block, rho) in blocks.iter().zip(&remainders) {
        let input = match *block {
            Block::Real(w) => {
                f[(offset, offset)] = w;
                c[offset] = rho[0] / gain;
                offset
            }
            Block::Pair(s, o) => {
                f[(offset, offset)] = s;
                f[(offset, offset + 1)] = o;
                f[(offset + 1, offset)] = -o;
                f[(offset + 1, offset + 1)] = s;
                // ρ = α w + β = gain·(c₂ (w − σ) + c₁ ω).
                let (alpha, beta) = (rho[0], rho[1]);
                c[offset + 1] = alpha / gain;
                c[offset] = (beta + alpha * s) / (o * gain);
                offset + 1
            }
        };
        match pass {
            None => b[input] = 1.0,
            Some((from, scale)) => f[(input, from)] = scale,
        }
        let f0 = poly::eval(&block.factor(), 0.0);
        let pi = match *block {
            Block::Real(_) => 1.0,
            Block::Pair(_, o) => o,
        };
        pass = Some((offset, f0 / pi));
        gain *= f0;
        offset += size(block);
    }
    let all_finite = f
        .iter()
        .chain(b.iter())
        .chain(c.iter())
        .all(|v| v.is_finite());
    if !all_finite {
        return Err(Error::Numerical {
            what: "cascade realisation",
        });
    }
    Ok(Realisation { f, b, c })
}

/// Quotient and remainder (padded to `deg f` coefficients) of `t / f` for monic `f`.
fn divmod_monic(t: &[f64], f: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let m = f.len() - 1;
    if t.len() <= m {
        return (Vec::new(), poly::pad_to(t, m));
    }
    let mut work = t.to_vec();
    let steps = t.len() - m;
    for i in 0..steps {
        let q = work[i];
        for j in 1..=m {
            work[i + j] -= q * f[j];
        }
    }
    let rem = work[steps..].to_vec();
    work.truncate(steps);
    (work, rem)
}

/// Factors `Lp`, `Lq` (n×n) of the Gramians, `P = Lp Lpᵀ`, `Q = Lq Lqᵀ`, of
/// `(I + F, B, C)`, by the factored doubling iteration (see the module documentation).
fn gramian_factors(r: &Realisation) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    let n = r.f.nrows();
    let fail = || Error::Numerical {
        what: "discrete Lyapunov equation (doubling iteration)",
    };
    let mut zp = DMatrix::<f64>::zeros(n, n);
    zp.set_column(0, &r.b);
    let mut zq = DMatrix::<f64>::zeros(n, n);
    zq.set_column(0, &r.c.transpose());
    let identity = DMatrix::<f64>::identity(n, n);
    // `A_k − I` while A_k is near I; A_k itself once it has decayed (then `I + F_k` would
    // carry an absolute rounding error that no longer shrinks).
    let mut fk = r.f.clone();
    let mut ak: Option<DMatrix<f64>> = None;
    for _ in 0..MAX_DOUBLINGS {
        let (azp, azq) = match &ak {
            None => (&zp + &fk * &zp, &zq + fk.tr_mul(&zq)),
            Some(a) => {
                // The rest of the series is A_k P_∞ A_kᵀ: below rounding of the factor.
                if a.norm() <= f64::EPSILON {
                    return Ok((zp, zq));
                }
                (a * &zp, a.tr_mul(&zq))
            }
        };
        zp = compress(&zp, &azp).ok_or_else(fail)?;
        zq = compress(&zq, &azq).ok_or_else(fail)?;
        match &mut ak {
            None => {
                let a = &identity + &fk;
                if a.norm() < 0.5 {
                    ak = Some(&a * &a);
                } else {
                    fk = &fk * (&fk + 2.0 * &identity);
                }
            }
            Some(a) => *a = &*a * &*a,
        }
        let finite = match &ak {
            None => fk.iter().all(|v| v.is_finite()),
            Some(a) => a.iter().all(|v| v.is_finite()),
        };
        if !finite {
            return Err(fail());
        }
    }
    Err(fail())
}

/// The n×n lower-triangular `Z'` with `Z' Z'ᵀ = Z Zᵀ + Y Yᵀ`: the transposed R factor of
/// `[Z, Y]ᵀ`. `None` on a non-finite result.
fn compress(z: &DMatrix<f64>, y: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = z.nrows();
    let stacked = DMatrix::from_fn(
        2 * n,
        n,
        |i, j| if i < n { z[(j, i)] } else { y[(j, i - n)] },
    );
    if !stacked.iter().all(|v| v.is_finite()) {
        return None;
    }
    let r = stacked.qr().r().transpose();
    r.iter().all(|v| v.is_finite()).then_some(r)
}

/// The balancing projections of a realisation, restricted to its numerically minimal part.
#[derive(Debug, Clone)]
struct Balanced {
    /// All Hankel singular values, largest first.
    hsv: Vec<f64>,
    /// `T` (n×m) and `T⁻` (m×n), `T⁻ T = I`, for the m non-negligible HSVs.
    t: DMatrix<f64>,
    ti: DMatrix<f64>,
}

impl Balanced {
    fn new(r: &Realisation) -> Result<Self> {
        let n = r.f.nrows();
        let (lp, lq) = gramian_factors(r)?;
        let product = lq.tr_mul(&lp);
        if !product.iter().all(|v| v.is_finite()) {
            // Also keeps NaN away from the SVD, whose sorting would panic on it.
            return Err(Error::Numerical {
                what: "Hankel singular values (overflow)",
            });
        }
        let svd = SVD::try_new(product, true, true, f64::EPSILON, 10_000 * n.max(1)).ok_or(
            Error::Numerical {
                what: "singular value decomposition (Hankel singular values)",
            },
        )?;
        let hsv: Vec<f64> = svd.singular_values.iter().copied().collect();
        let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
            return Err(Error::Numerical {
                what: "singular value decomposition (Hankel singular values)",
            });
        };
        if hsv.iter().any(|s| !s.is_finite()) {
            return Err(Error::Numerical {
                what: "Hankel singular values",
            });
        }
        let largest = hsv.first().copied().unwrap_or(0.0);
        let negligible = n as f64 * f64::EPSILON * largest;
        let m = hsv.iter().take_while(|&&s| s > negligible).count();
        let scale = DVector::from_iterator(m, hsv[..m].iter().map(|s| 1.0 / s.sqrt()));
        let mut t = &lp * v_t.rows(0, m).transpose();
        for (j, s) in scale.iter().enumerate() {
            t.column_mut(j).scale_mut(*s);
        }
        let mut ti = u.columns(0, m).transpose() * lq.transpose();
        for (i, s) in scale.iter().enumerate() {
            ti.row_mut(i).scale_mut(*s);
        }
        Ok(Self { hsv, t, ti })
    }

    /// The reduced model with `order` balanced states (fewer if the realisation has fewer
    /// non-negligible HSVs) and the error bound `2 Σ` (discarded HSVs).
    fn reduce(
        &self,
        r: &Realisation,
        d: f64,
        order: usize,
        method: ReductionMethod,
        ts_s: f64,
    ) -> Result<(TransferFunction, f64)> {
        let m = self.t.ncols();
        let k = order.min(m);
        let error_bound = 2.0 * self.hsv[k..].iter().sum::<f64>();
        // The balanced realisation of the minimal part; `F` keeps 1 − p accurate.
        let fb = &self.ti * &r.f * &self.t;
        let bb = &self.ti * &r.b;
        let cb = &r.c * &self.t;
        let (fr, br, cr, dr) = if k == m || method == ReductionMethod::BalancedTruncation {
            (
                fb.view((0, 0), (k, k)).into_owned(),
                bb.rows(0, k).into_owned(),
                cb.columns(0, k).into_owned(),
                d,
            )
        } else {
            // x₂ at steady state: x₂ = (I − A₂₂)⁻¹ (A₂₁ x₁ + B₂ u) = −F₂₂⁻¹ (F₂₁ x₁ + B₂ u).
            let rest = m - k;
            let f12 = fb.view((0, k), (k, rest));
            let f21 = fb.view((k, 0), (rest, k));
            let f22 = fb.view((k, k), (rest, rest)).into_owned();
            let rhs = DMatrix::from_fn(
                rest,
                k + 1,
                |i, j| {
                    if j < k { f21[(i, j)] } else { bb[k + i] }
                },
            );
            let x = f22.lu().solve(&rhs).ok_or(Error::Numerical {
                what: "balanced residualisation (singular A22 − I)",
            })?;
            let (xf, xb) = (x.columns(0, k), x.column(k));
            let c2 = cb.columns(k, rest);
            (
                fb.view((0, 0), (k, k)) - f12 * xf,
                bb.rows(0, k) - f12 * xb,
                cb.columns(0, k) - c2 * xf,
                d - (c2 * xb)[0],
            )
        };
        let all_finite = fr
            .iter()
            .chain(br.iter())
            .chain(cr.iter())
            .chain(std::iter::once(&dr))
            .all(|v| v.is_finite());
        if !all_finite || !error_bound.is_finite() {
            return Err(Error::Numerical {
                what: "reduced realisation",
            });
        }
        let model = if k == 0 {
            TransferFunction::new(vec![dr], vec![1.0], ts_s)?
        } else {
            let a = DMatrix::<f64>::identity(k, k) + fr;
            StateSpace::new(a, br, cr, dr, ts_s)?.to_tf()?
        };
        Ok((model, error_bound))
    }
}

/// Knuth's error-free sum: `a + b = s + e` exactly.
fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}

/// The error-free product: `a·b = p + e` exactly (barring overflow).
fn two_prod(a: f64, b: f64) -> (f64, f64) {
    let p = a * b;
    (p, a.mul_add(b, -p))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use ipmc_plant::model::paper_model;
    use serde_json::Value;

    fn tf(num: &[f64], den: &[f64]) -> TransferFunction {
        TransferFunction::new(num.to_vec(), den.to_vec(), 1e-3).unwrap()
    }

    fn read_json(path: &str) -> Value {
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    }

    fn floats(v: &Value) -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    }

    /// The shared `resonant_4th` plant (ZOH at 1 ms) and its SLICOT reduction to order 2.
    fn resonant_4th() -> (TransferFunction, Value) {
        let cases = read_json(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../ipmc-plant/tests/data/lti_cases.json"
        ));
        let case = cases["cases"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["name"] == "resonant_4th")
            .unwrap()
            .clone();
        let g = TransferFunction::new(
            floats(&case["num"]),
            floats(&case["den"]),
            case["ts_s"].as_f64().unwrap(),
        )
        .unwrap();
        let reference = read_json(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/data/reduction.json"
        ));
        (g, reference)
    }

    /// Hz from 1e-4 Hz to Nyquist, log-spaced, for a 1 ms model.
    fn grid() -> Vec<f64> {
        (0..=600)
            .map(|k| 1e-4 * (500.0f64 / 1e-4).powf(k as f64 / 600.0))
            .collect()
    }

    /// Removing one state makes the bound tight (`2σ_n` is reached, at `z = ±1`): compare
    /// with a rounding margin.
    fn within_bound(g: &TransferFunction, r: &Reduction) -> bool {
        max_error(g, &r.model) <= r.error_bound * (1.0 + 1e-9)
    }

    fn max_error(g: &TransferFunction, r: &TransferFunction) -> f64 {
        let f = grid();
        let (a, b) = (g.freq_response(&f).unwrap(), r.freq_response(&f).unwrap());
        a.iter()
            .zip(&b)
            .map(|(x, y)| (x - y).norm())
            .fold(0.0, f64::max)
    }

    /// ‖A X Aᵀ − X + W‖_F / ‖X‖_F.
    fn residual(a: &DMatrix<f64>, x: &DMatrix<f64>, w: &DMatrix<f64>) -> f64 {
        (a * x * a.transpose() - x + w).norm() / x.norm()
    }

    fn lyapunov_residuals(g: &TransferFunction) -> (f64, f64) {
        let split = Split::new(g).unwrap();
        let r = split.stable.unwrap();
        let (lp, lq) = gramian_factors(&r).unwrap();
        let n = r.f.nrows();
        let a = DMatrix::identity(n, n) + &r.f;
        let (p, q) = (&lp * lp.transpose(), &lq * lq.transpose());
        let bb = &r.b * r.b.transpose();
        let cc = r.c.transpose() * &r.c;
        (residual(&a, &p, &bb), residual(&a.transpose(), &q, &cc))
    }

    #[test]
    fn first_order_hsv_in_closed_form() {
        // b/(z − a): P = 1/(1 − a²), Q = b²/(1 − a²) for B = 1, C = b: σ = |b|/(1 − a²).
        for (b, a) in [(2.0, 0.5), (-0.3, -0.7), (1e-4, 0.9998), (5e-8, 1.0 - 1e-9)] {
            let hsv = hankel_singular_values(&tf(&[b], &[1.0, -a])).unwrap();
            assert_eq!(hsv.len(), 1);
            let expected = b.abs() / ((1.0 - a) * (1.0 + a));
            assert_relative_eq!(hsv[0], expected, max_relative = 1e-13);
        }
        // FIR (z − 0.5)/z², a double pole at 0: the Hankel matrix is [[1, −½], [−½, 0]],
        // with singular values (√2 ± 1)/2.
        let hsv = hankel_singular_values(&tf(&[1.0, -0.5], &[1.0, 0.0, 0.0])).unwrap();
        assert_relative_eq!(hsv[0], (2f64.sqrt() + 1.0) / 2.0, max_relative = 1e-14);
        assert_relative_eq!(hsv[1], (2f64.sqrt() - 1.0) / 2.0, max_relative = 1e-14);
        // A static gain has no states.
        assert!(
            hankel_singular_values(&tf(&[3.0], &[1.0]))
                .unwrap()
                .is_empty()
        );
    }

    #[test]
    fn lyapunov_residuals_are_at_rounding_level() {
        let (g, _) = resonant_4th();
        let (rp, rq) = lyapunov_residuals(&g);
        assert!(rp <= 1e-13 && rq <= 1e-13, "{rp:e} {rq:e}");
        // Twelfth order, poles from 1 − 1e-6 to −0.9, with complex pairs.
        let poles = [
            Complex64::new(1.0 - 1e-6, 0.0),
            Complex64::new(0.9998, 0.0),
            Complex64::new(0.999, 0.01),
            Complex64::new(0.999, -0.01),
            Complex64::new(0.99, 0.0),
            Complex64::new(0.95, 0.2),
            Complex64::new(0.95, -0.2),
            Complex64::new(0.5, 0.0),
            Complex64::new(0.0, 0.0),
            Complex64::new(-0.3, 0.6),
            Complex64::new(-0.3, -0.6),
            Complex64::new(-0.9, 0.0),
        ];
        let zeros = [-0.5, 0.2, 0.97, 0.9999, 0.99999].map(|z| Complex64::new(z, 0.0));
        let g12 = tf(
            &poly::scale(&poly::from_roots(&zeros), 1e-3),
            &poly::from_roots(&poles),
        );
        let (rp, rq) = lyapunov_residuals(&g12);
        assert!(rp <= 1e-10 && rq <= 1e-10, "{rp:e} {rq:e}");
    }

    #[test]
    fn cascade_realises_the_transfer_function() {
        let (g, _) = resonant_4th();
        let split = Split::new(&g).unwrap();
        let r = split.stable.unwrap();
        let a = DMatrix::identity(4, 4) + &r.f;
        let ss = StateSpace::new(a, r.b.clone(), r.c.clone(), split.d, g.ts_s()).unwrap();
        let f = [0.0, 0.01, 1.0, 8.0, 100.0, 499.0];
        for (x, y) in ss
            .freq_response(&f)
            .unwrap()
            .iter()
            .zip(g.freq_response(&f).unwrap())
        {
            assert!((x - y).norm() <= 1e-7 * y.norm(), "{x} vs {y}");
        }
        // The DC gain from F (no I − A formed) is the exact one of the coefficients.
        let exact = poly::eval(g.num(), 1.0) / poly::eval(g.den(), 1.0);
        let x = r.f.clone().lu().solve(&r.b).unwrap();
        assert_relative_eq!(-(r.c * x)[0], exact, max_relative = 1e-6);
    }

    #[test]
    fn matches_slicot_balanced_truncation() {
        let (g, reference) = resonant_4th();
        let bt = &reference["reduced"]["discrete_balanced_truncation"];
        let r = balanced_truncation(&g, 2).unwrap();
        assert_eq!(r.method, ReductionMethod::BalancedTruncation);
        // Reached: HSVs 3.6e-10, 2.9e-10, 3.1e-11, 1.8e-8 relative; numerator 1.3e-9,
        // denominator 5e-12, DC gain 1e-9, step response 1.3e-9 of its peak. These are
        // SLICOT's errors: see `sixty_digit_reference`.
        let hsv_ref = floats(&bt["hankel_singular_values"]);
        for (h, e) in r.hankel_singular_values.iter().zip(&hsv_ref) {
            assert_relative_eq!(*h, *e, max_relative = 5e-8);
        }
        assert_relative_eq!(
            r.error_bound,
            2.0 * (hsv_ref[2] + hsv_ref[3]),
            max_relative = 1e-7
        );
        assert_eq!(r.model.order(), 2);
        for (x, y) in r.model.num().iter().zip(floats(&bt["num"])) {
            assert_relative_eq!(*x, y, max_relative = 1e-8);
        }
        for (x, y) in r.model.den().iter().zip(floats(&bt["den"])) {
            assert_relative_eq!(*x, y, max_relative = 1e-10);
        }
        assert_relative_eq!(
            r.model.dc_gain().unwrap(),
            bt["dc_gain"].as_f64().unwrap(),
            max_relative = 1e-8
        );
        let y_ref = floats(&bt["step_response_first_3000"]);
        let peak = y_ref.iter().fold(0.0, |m: f64, y| m.max(y.abs()));
        let y = r.model.step_response(y_ref.len());
        let worst = y
            .iter()
            .zip(&y_ref)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst <= 1e-8 * peak, "step response off by {worst:e}");
    }

    #[test]
    fn sixty_digit_reference() {
        // The same square-root method (Kronecker Lyapunov solve, Cholesky, SVD) evaluated in
        // 60-digit arithmetic (mpmath) from the exact binary coefficients of `resonant_4th`.
        let hsv = [
            5.291_387_149_826_374,
            2.698_299_069_951_032,
            1.823_216_925_432_357_1,
            1.416_308_918_389_718_1,
        ];
        let num = [-0.018_343_542_228_052_84, 0.021_725_657_796_111_465];
        let den = [1.0, -1.980_063_047_464_363_2, 0.980_707_323_525_574_7];
        let (g, _) = resonant_4th();
        let r = balanced_truncation(&g, 2).unwrap();
        // Reached: HSVs 2e-15 (σ₁) to 3.4e-13 (σ₄), numerator 1.2e-14, denominator 2e-16.
        for (h, e) in r.hankel_singular_values.iter().zip(hsv) {
            assert_relative_eq!(*h, e, max_relative = 1e-12);
        }
        for (x, y) in r.model.num().iter().zip(num) {
            assert_relative_eq!(*x, y, max_relative = 1e-12);
        }
        for (x, y) in r.model.den().iter().zip(den) {
            assert_relative_eq!(*x, y, max_relative = 1e-14);
        }
    }

    #[test]
    fn error_bound_holds_on_a_frequency_grid() {
        let (g, _) = resonant_4th();
        let hsv = hankel_singular_values(&g).unwrap();
        for order in 1..4 {
            for r in [
                balanced_truncation(&g, order).unwrap(),
                balanced_residualization(&g, order).unwrap(),
            ] {
                assert_relative_eq!(
                    r.error_bound,
                    2.0 * hsv[order..].iter().sum::<f64>(),
                    max_relative = 1e-12
                );
                let e = max_error(&g, &r.model);
                assert!(
                    within_bound(&g, &r),
                    "order {order}: {e} > {}",
                    r.error_bound
                );
                // No model of this order does better than σ_{order+1} (grid: 1 % slack).
                assert!(e >= 0.99 * hsv[order], "order {order}: {e} < σ");
            }
        }
    }

    #[test]
    fn residualization_preserves_the_dc_gain() {
        let (g, _) = resonant_4th();
        let relaxing = ipmc_plant::IpmcModel::builder()
            .beta(0.5)
            .resonance(8.0, 0.15)
            .build()
            .unwrap()
            .discretize(1e-3)
            .unwrap();
        for plant in [g, relaxing] {
            let dc = plant.dc_gain().unwrap();
            for order in 1..plant.order() {
                let r = balanced_residualization(&plant, order).unwrap();
                assert_eq!(r.method, ReductionMethod::BalancedResidualization);
                assert_eq!(r.model.order(), order);
                assert_relative_eq!(r.model.dc_gain().unwrap(), dc, max_relative = 1e-9);
                assert!(within_bound(&plant, &r));
            }
        }
    }

    #[test]
    fn paper_eq2_keeps_its_integrator() {
        let g = paper_model(1e-3).unwrap();
        let err = hankel_singular_values(&g).unwrap_err();
        assert!(
            matches!(&err, Error::Unreducible { reason } if reason.contains("1.0000000000")),
            "{err}"
        );
        // Partial fractions: G = c/(z − 1) + e/(z − a), a = 0.99125, with the residues
        // c = num(1)/(1 − a) and e = num(a)/(a − 1); the stable part's DC gain is e/(1 − a).
        let a = 0.99125;
        let residue = poly::eval(g.num(), 1.0) / (1.0 - a);
        let e = poly::eval(g.num(), a) / (a - 1.0);
        let stable_dc = e / (1.0 - a);
        let bt = balanced_truncation(&g, 1).unwrap();
        assert_eq!(bt.model.order(), 1);
        assert_relative_eq!(bt.model.den()[1], -1.0, max_relative = 1e-12);
        assert_relative_eq!(bt.model.num()[0], residue, max_relative = 1e-6);
        assert_eq!(bt.hankel_singular_values.len(), 2);
        assert!(bt.hankel_singular_values[0].is_infinite());
        // The stable part e/(z − a) has σ = |e|/(1 − a²).
        let sigma = e.abs() / (1.0 - a * a);
        assert_relative_eq!(bt.hankel_singular_values[1], sigma, max_relative = 1e-9);
        assert_relative_eq!(bt.error_bound, 2.0 * sigma, max_relative = 1e-9);
        // Residualised, the discarded lag becomes its static gain ≈ 0.0060.
        let sp = balanced_residualization(&g, 1).unwrap();
        assert_eq!(sp.model.order(), 1);
        assert_relative_eq!(sp.model.num()[0], stable_dc, max_relative = 1e-9);
        assert_relative_eq!(stable_dc, 0.0060, max_relative = 1e-4);
        let back = sp.model.num()[0] + sp.model.num()[1]; // num(1) = the integrator's residue
        assert_relative_eq!(back, residue, max_relative = 1e-4);
    }

    #[test]
    fn paper_eq2_cancels_to_first_order() {
        let g = paper_model(1e-3).unwrap();
        let r = cancel_and_reduce(&g, 1, 1e-5).unwrap();
        assert_eq!(r.method, ReductionMethod::CancelThenResidualize);
        assert_eq!(r.model.order(), 1);
        assert_relative_eq!(r.model.num()[0], 5.25005e-5, max_relative = 1e-12);
        assert_relative_eq!(r.model.den()[1], -0.99125, max_relative = 1e-12);
        assert_relative_eq!(
            r.model.dc_gain().unwrap(),
            5.25005e-5 / 0.00875,
            max_relative = 1e-9
        );
        assert_relative_eq!(r.error_bound, 0.0);
        let sigma = 5.25005e-5 / (1.0 - 0.99125f64.powi(2));
        assert_relative_eq!(r.hankel_singular_values[0], sigma, max_relative = 1e-9);
        // Too small a tolerance cancels nothing: the integrator is kept, the lag residualised.
        let kept = cancel_and_reduce(&g, 1, 1e-9).unwrap();
        assert_relative_eq!(kept.model.den()[1], -1.0, max_relative = 1e-12);
    }

    #[test]
    fn cancel_then_residualize_a_fourth_order_model() {
        let (g, _) = resonant_4th();
        // The zero at 0.99983 sits 8.3e-5 from the pole at 0.99975.
        let r = cancel_and_reduce(&g, 2, 1e-4).unwrap();
        assert_eq!(r.model.order(), 2);
        assert_eq!(r.hankel_singular_values.len(), 3);
        // Nothing cancels at 1e-9: the same as plain residualisation, but of the model that
        // `cancel_pole_zero` rebuilt from its roots. Re-rounding the coefficients of this
        // plant moves its DC gain by ~3e-7 relative, hence the tolerance.
        let plain = balanced_residualization(&g, 2).unwrap();
        let same = cancel_and_reduce(&g, 2, 1e-9).unwrap();
        assert_eq!(same.hankel_singular_values.len(), 4);
        for (x, y) in same.model.num().iter().zip(plain.model.num()) {
            assert_relative_eq!(*x, *y, max_relative = 2e-6);
        }
        for (x, y) in same.model.den().iter().zip(plain.model.den()) {
            assert_relative_eq!(*x, *y, max_relative = 1e-7);
        }
    }

    #[test]
    fn unstable_part_is_split_off_and_kept() {
        // Poles 1.2, 0.9, 0.5; zeros −0.4, 0.3.
        let den = poly::from_roots(&[1.2, 0.9, 0.5].map(|p| Complex64::new(p, 0.0)));
        let num = poly::mul(&[2.0, 0.8], &[1.0, -0.3]);
        let g = tf(&num, &den);
        let split = Split::new(&g).unwrap();
        let gu = split.unstable.clone().unwrap();
        assert_eq!(gu.order(), 1);
        // G = G_s + G_u exactly: compare on the unit circle.
        let r = split.stable.clone().unwrap();
        let a = DMatrix::identity(2, 2) + &r.f;
        let gs = StateSpace::new(a, r.b, r.c, split.d, 1e-3)
            .unwrap()
            .to_tf()
            .unwrap();
        let sum = gs.parallel(&gu).unwrap();
        let f = [0.0, 10.0, 100.0, 400.0];
        for (x, y) in sum
            .freq_response(&f)
            .unwrap()
            .iter()
            .zip(g.freq_response(&f).unwrap())
        {
            assert!((x - y).norm() <= 1e-12 * y.norm());
        }
        let r = balanced_residualization(&g, 2).unwrap();
        let poles = r.model.poles().unwrap();
        assert!(poles.iter().any(|p| (p.re - 1.2).abs() < 1e-12));
        assert_relative_eq!(
            r.model.dc_gain().unwrap(),
            g.dc_gain().unwrap(),
            max_relative = 1e-9
        );
        // Order 1 keeps only the unstable pole.
        let r1 = balanced_truncation(&g, 1).unwrap();
        assert_relative_eq!(r1.model.den()[1], -1.2, max_relative = 1e-12);
        assert_eq!(r1.hankel_singular_values.len(), 3);
    }

    #[test]
    fn too_many_unstable_poles_is_unreducible() {
        let den = poly::from_roots(&[1.1, 1.0, 0.5].map(|p| Complex64::new(p, 0.0)));
        let g = tf(&[1.0, 0.1], &den);
        let err = balanced_truncation(&g, 1).unwrap_err();
        match err {
            Error::Unreducible { reason } => {
                assert!(reason.contains("1.100000000000"), "{reason}");
                assert!(reason.contains("at least 2"), "{reason}");
            }
            other => panic!("{other}"),
        }
        assert!(balanced_truncation(&g, 2).is_ok());
    }

    #[test]
    fn non_minimal_states_are_removed() {
        // (z − 0.5)/((z − 0.5)(z − 0.8)) is 1/(z − 0.8).
        let g = tf(&[1.0, -0.5], &[1.0, -1.3, 0.4]);
        let hsv = hankel_singular_values(&g).unwrap();
        assert_relative_eq!(hsv[0], 1.0 / (1.0 - 0.64), max_relative = 1e-12);
        assert!(hsv[1] <= 1e-14 * hsv[0]);
        let r = balanced_truncation(&g, 1).unwrap();
        assert_relative_eq!(r.model.den()[1], -0.8, max_relative = 1e-12);
        assert_relative_eq!(r.model.num()[0], 1.0, max_relative = 1e-12);
    }

    #[test]
    fn complex_poles_and_direct_term() {
        // A biproper model with a resonant pair: D = 0.5 survives truncation.
        let den = poly::mul(&[1.0, -1.6, 0.89], &[1.0, -0.3]);
        let g = tf(&[0.5, 0.1, -0.2, 0.05], &den);
        let r = balanced_truncation(&g, 2).unwrap();
        assert_relative_eq!(r.model.num()[0], 0.5, max_relative = 1e-12);
        assert!(within_bound(&g, &r));
        let s = balanced_residualization(&g, 1).unwrap();
        assert_relative_eq!(
            s.model.dc_gain().unwrap(),
            g.dc_gain().unwrap(),
            max_relative = 1e-12
        );
    }

    #[test]
    fn error_cases() {
        let (g, _) = resonant_4th();
        for order in [0, 4, 7] {
            for result in [
                balanced_truncation(&g, order),
                balanced_residualization(&g, order),
                cancel_and_reduce(&g, order, 1e-6),
            ] {
                assert!(
                    matches!(result, Err(Error::InvalidOrder { name: "reduced order", value, .. }) if value == order)
                );
            }
        }
        for tol in [-1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                cancel_and_reduce(&g, 2, tol),
                Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                    name: "tolerance",
                    ..
                }))
            ));
        }
        // Gramians that overflow.
        let huge = tf(&[1e307, 0.0], &[1.0, -1.499, 0.4995]);
        assert!(matches!(
            balanced_truncation(&huge, 1),
            Err(Error::Numerical { .. })
        ));
        assert!(matches!(
            hankel_singular_values(&huge),
            Err(Error::Numerical { .. })
        ));
        // Extreme but finite coefficients give a result or an error, never a panic.
        for scale in [1e-300, 1e-150, 1e150, 1e250, 1e300, f64::MAX] {
            for den in [[1.0, -1.499, 0.4995], [1.0, -1.99, 0.9901], [1.0, 0.0, 0.0]] {
                let g = tf(&[scale, -0.5 * scale], &den);
                let _ = hankel_singular_values(&g);
                let _ = balanced_truncation(&g, 1);
                let _ = balanced_residualization(&g, 1);
                let _ = cancel_and_reduce(&g, 1, 1e-3);
            }
        }
    }
}
