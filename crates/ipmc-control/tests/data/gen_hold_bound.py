"""Open-loop hold-time bound of the fully relaxing strip, by sparse LP feasibility (HiGHS).

The bound no controller can beat: the largest T such that *some* input sequence with
|u[k]| <= L keeps |alpha*y[k] - r| <= delta (mm) at every sample k with T_s <= k*ts <= T, the
output free during the settling allowance T_s. Feasibility is monotone in T, so the script
bisects on the integer sample count K, to the exact sample (ts = 10 ms).

Plant: G(s) = K/(tau1 s + 1) * (tau_r s + 1 - beta)/(tau_r s + 1), K = 0.006 m/V, tau1 = 0.114 s,
beta = 1, tau_r = 4.8 s (the crate's defaults), realised by scipy.signal.tf2ss and discretised
by scipy.signal.cont2discrete(method="zoh") at ts = 10 ms. Sample convention: x[0] = 0,
y[k] = C x[k], x[k+1] = A x[k] + B u[k] (D = 0), so y[k] depends on u[0..k-1].

LP at horizon K (sparse, state space): variables u[0..K-1] in [-L, L] and x[1..K] free;
equalities x[k+1] - A x[k] - B u[k] = 0 (x[0] = 0); band rows r - delta <= alpha C x[k] <= r + delta
for k_s <= k <= K, k_s = ceil(T_s/ts - 1e-9); zero objective; scipy.optimize.linprog(method=
"highs"). Scaling for HiGHS's 1e-7 tolerances: the band rows are in mm (C multiplied by
alpha = 1000) and the LP's state is s*x with s = alpha*max|C|, so that alpha*C/s has entries of
order 1 and the LP's first state is y in mm (A unchanged, B multiplied by s). Each case also
records delta_min(K), the least band half-width holdable to sample K (min e subject to
|alpha C x[k] - r| <= e on the same samples), at K* and K* + 1: delta_min(K*) <= delta <
delta_min(K* + 1), with margins far above the solver's tolerance, is what makes K* exact. The
input returned at K* is re-simulated in float64 (the unscaled A, B, C in metres) and its
largest band excursion is stored.

    python3 crates/ipmc-control/tests/data/gen_hold_bound.py  # ~15 s, writes hold_bound_highs.json
    python3 crates/ipmc-control/tests/data/gen_hold_bound.py --dense-check  # ~3.5 min: also
        # re-solves K* and K*+1 of every case with the dense Toeplitz (Markov-parameter) LP

The committed file was written with --dense-check (both formulations agree on every case).

Made with scipy 1.17.1 (HiGHS 1.12.0, as bundled with scipy), numpy 2.4.6, Python 3.11.7;
the versions that ran are written into the JSON.
"""
import argparse
import json
import math
import os
import platform
import sys

import numpy as np
import scipy
import scipy.sparse as sp
from scipy.optimize import linprog
from scipy.signal import cont2discrete, lfilter, ss2tf, tf2ss

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = "hold_bound_highs.json"

GAIN_M_PER_V = 0.006
TAU1_S = 0.114
BETA = 1.0
TAU_R_S = 4.8
TS_S = 0.01
ALPHA = 1000.0
LIMIT_V = 3.0
SETTLE_S = 0.5
K_MAX = 100_000  # doubling cap (1000 s); a fully relaxing strip never gets near it

CASES = [
    # name, r_mm, delta_mm
    ("r5_delta0.0001", 5.0, 0.0001),
    ("r5_2pct", 5.0, 0.1),
    ("r5_5pct", 5.0, 0.25),
    ("r3_2pct", 3.0, 0.06),
    ("r8_2pct", 8.0, 0.16),
    ("r20_2pct_unholdable", 20.0, 0.4),
]

DEFINITION = (
    "bound_s = K*·ts, where K* is the largest sample index K for which some input sequence "
    "u[0..K-1] with |u[k]| <= limit_v keeps |alpha·y[k] - r_mm| <= delta_mm for every sample "
    "k_s <= k <= K (inclusive), k_s = ceil(settle_s/ts - 1e-9); y[k] = C x[k], x[0] = 0, "
    "x[k+1] = A x[k] + B u[k] (the discrete plant below), so y[k] depends on u[0..k-1] only. "
    "Samples 0..k_s-1 are free. If the problem is infeasible already at K = k_s, bound_s and "
    "bound_samples are null. Feasibility is decided by HiGHS (scipy.optimize.linprog, "
    "method='highs', zero objective) on the sparse state-space LP; K* is found by doubling "
    "from k_s then bisection, and checked directly: feasible at K*, infeasible at K*+1."
)


def highs_version():
    try:
        from scipy.optimize._highspy import _core

        return "%d.%d.%d" % (_core.HIGHS_VERSION_MAJOR, _core.HIGHS_VERSION_MINOR,
                             _core.HIGHS_VERSION_PATCH)
    except Exception:  # private module; the version is for the record only
        return "unknown (bundled with scipy %s)" % scipy.__version__


def plant():
    """Continuous TF, its tf2ss realisation and the ZOH discretisation (metres per volt)."""
    num = [GAIN_M_PER_V * TAU_R_S, GAIN_M_PER_V * (1.0 - BETA)]  # K (tau_r s + 1 - beta)
    den = np.polymul([TAU1_S, 1.0], [TAU_R_S, 1.0])  # (tau1 s + 1)(tau_r s + 1)
    a, b, c, d = tf2ss(num, den)
    ad, bd, cd, dd, _ = cont2discrete((a, b, c, d), TS_S, method="zoh")
    assert np.all(dd == 0.0), dd
    dnum, dden = ss2tf(ad, bd, cd, dd)
    return {
        "num": [float(v) for v in num],
        "den": [float(v) for v in den],
        "A_c": a, "B_c": b, "C_c": c,
        "A": ad, "B": bd, "C": cd, "D": dd,
        "dnum": np.atleast_1d(np.squeeze(dnum)), "dden": np.asarray(dden, dtype=float),
    }


def lp_scaled(p):
    """(A, B_lp, C_lp): the LP's state is s*x, s = alpha*max|C|, so y_mm = C_lp (s x)."""
    s = ALPHA * float(np.max(np.abs(p["C"])))
    return p["A"], p["B"][:, 0] * s, p["C"][0] * ALPHA / s, s


def first_constrained(settle_s, ts):
    return int(math.ceil(settle_s / ts - 1e-9))


def build(a, b, c, k_hor, ks):
    """Sparse equality block and band-row block of the horizon-K LP.

    Column order: u[0..K-1], then x[1], ..., x[K] (n each). Returns (A_eq, G) with
    A_eq z = 0 the dynamics and G z = alpha*y[k] for k = ks..K.
    """
    n = a.shape[0]
    nu = k_hor
    ncol = nu + n * k_hor
    xcol = lambda k: nu + n * (k - 1)  # first column of x[k], k >= 1
    rows, cols, vals = [], [], []
    for k in range(k_hor):  # row block k: x[k+1] - A x[k] - B u[k] = 0
        r0 = n * k
        for i in range(n):
            rows.append(r0 + i); cols.append(xcol(k + 1) + i); vals.append(1.0)
            if b[i] != 0.0:
                rows.append(r0 + i); cols.append(k); vals.append(-b[i])
            if k >= 1:
                for j in range(n):
                    if a[i, j] != 0.0:
                        rows.append(r0 + i); cols.append(xcol(k) + j); vals.append(-a[i, j])
    a_eq = sp.csr_matrix((vals, (rows, cols)), shape=(n * k_hor, ncol))
    rows, cols, vals = [], [], []
    for m, k in enumerate(range(ks, k_hor + 1)):
        for j in range(n):
            if c[j] != 0.0:
                rows.append(m); cols.append(xcol(k) + j); vals.append(c[j])
    g = sp.csr_matrix((vals, (rows, cols)), shape=(k_hor - ks + 1, ncol))
    return a_eq, g


def feasible(a, b, c, k_hor, ks, r, delta, limit):
    """(feasible?, u or None): HiGHS on the zero-objective LP."""
    n = a.shape[0]
    a_eq, g = build(a, b, c, k_hor, ks)
    ncol = a_eq.shape[1]
    m = g.shape[0]
    a_ub = sp.vstack([g, -g]).tocsr()
    b_ub = np.concatenate([np.full(m, r + delta), np.full(m, -(r - delta))])
    bounds = [(-limit, limit)] * k_hor + [(None, None)] * (n * k_hor)
    res = linprog(np.zeros(ncol), A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=np.zeros(a_eq.shape[0]),
                  bounds=bounds, method="highs")
    if res.status == 0:
        return True, res.x[:k_hor].copy()
    if res.status == 2:
        return False, None
    raise RuntimeError("HiGHS: status %d (%s) at K=%d" % (res.status, res.message, k_hor))


def delta_min(a, b, c, k_hor, ks, r, limit):
    """The least e such that |alpha*y[k] - r| <= e for k = ks..K is achievable (min e)."""
    n = a.shape[0]
    a_eq, g = build(a, b, c, k_hor, ks)
    ncol = a_eq.shape[1]
    m = g.shape[0]
    e_col = sp.csr_matrix(-np.ones((m, 1)))
    a_ub = sp.vstack([sp.hstack([g, e_col]), sp.hstack([-g, e_col])]).tocsr()
    b_ub = np.concatenate([np.full(m, r), np.full(m, -r)])
    a_eq = sp.hstack([a_eq, sp.csr_matrix((a_eq.shape[0], 1))]).tocsr()
    cost = np.zeros(ncol + 1)
    cost[-1] = 1.0
    bounds = [(-limit, limit)] * k_hor + [(None, None)] * (n * k_hor) + [(0.0, None)]
    res = linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=np.zeros(a_eq.shape[0]),
                  bounds=bounds, method="highs")
    if res.status != 0:
        raise RuntimeError("HiGHS: status %d (%s) in delta_min at K=%d"
                           % (res.status, res.message, k_hor))
    return float(res.fun)


def bisect(a, b, c, ks, r, delta, limit):
    """(K*, u at K*, LP solves): doubling from k_s for a bracket, then bisection."""
    solves = 1
    ok, u = feasible(a, b, c, ks, ks, r, delta, limit)
    if not ok:
        return None, None, solves
    lo, u_lo = ks, u
    hi = None
    step = max(ks, 1)
    while hi is None:
        k = lo + step
        if k > K_MAX:
            raise RuntimeError("still feasible at K=%d" % lo)
        ok, u = feasible(a, b, c, k, ks, r, delta, limit)
        solves += 1
        if ok:
            lo, u_lo = k, u
            step *= 2
        else:
            hi = k
    while hi - lo > 1:
        mid = (lo + hi) // 2
        ok, u = feasible(a, b, c, mid, ks, r, delta, limit)
        solves += 1
        if ok:
            lo, u_lo = mid, u
        else:
            hi = mid
    return lo, u_lo, solves


def simulate_mm(p, u):
    """alpha*y[k], k = 0..len(u), in float64 from the unscaled discrete plant."""
    a, b, c = p["A"], p["B"][:, 0], p["C"][0]
    x = np.zeros(a.shape[0])
    y = [ALPHA * float(c @ x)]
    for v in u:
        x = a @ x + b * v
        y.append(ALPHA * float(c @ x))
    return np.array(y)


def dense_feasible(p, k_hor, ks, r, delta, limit):
    """Cross-check: the dense Toeplitz LP, y_mm[k] = sum_j h[k-j] u[j], h[i] = alpha C A^(i-1) B."""
    a, b, c = p["A"], p["B"][:, 0], p["C"][0]
    h = np.zeros(k_hor + 1)
    v = b.copy()
    for i in range(1, k_hor + 1):
        h[i] = ALPHA * float(c @ v)
        v = a @ v
    ks_rows = np.arange(ks, k_hor + 1)
    t = np.zeros((len(ks_rows), k_hor))
    for m, k in enumerate(ks_rows):
        t[m, :k] = h[k:0:-1]
    a_ub = np.vstack([t, -t])
    b_ub = np.concatenate([np.full(len(ks_rows), r + delta), np.full(len(ks_rows), -(r - delta))])
    res = linprog(np.zeros(k_hor), A_ub=a_ub, b_ub=b_ub, bounds=[(-limit, limit)] * k_hor,
                  method="highs")
    if res.status not in (0, 2):
        raise RuntimeError("HiGHS dense: status %d (%s)" % (res.status, res.message))
    return res.status == 0


def main():
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--dense-check", action="store_true",
                    help="re-solve K* and K*+1 with the dense Toeplitz LP (slower)")
    ap.add_argument("--out", default=os.path.join(HERE, OUT))
    args = ap.parse_args()

    p = plant()
    a, b_lp, c_lp, s = lp_scaled(p)
    ks = first_constrained(SETTLE_S, TS_S)
    out = {
        "note": __doc__.strip().splitlines()[0],
        "definition": DEFINITION,
        "generator": "crates/ipmc-control/tests/data/gen_hold_bound.py",
        "command": "python3 crates/ipmc-control/tests/data/gen_hold_bound.py"
                   + (" --dense-check" if args.dense_check else ""),
        "versions": {"scipy": scipy.__version__, "highs": highs_version(),
                     "numpy": np.__version__, "python": platform.python_version()},
        "plant": {
            "description": "G(s) = K/(tau1 s + 1) * (tau_r s + 1 - beta)/(tau_r s + 1), output y in "
                           "metres per volt; y_mm = alpha*y",
            "gain_m_per_v": GAIN_M_PER_V, "tau1_s": TAU1_S, "beta": BETA, "tau_r_s": TAU_R_S,
            "continuous_num": p["num"], "continuous_den": p["den"],
            "continuous_realisation": "scipy.signal.tf2ss(continuous_num, continuous_den)",
            "A_c": p["A_c"].tolist(), "B_c": p["B_c"].tolist(), "C_c": p["C_c"].tolist(),
            "discretisation": "scipy.signal.cont2discrete((A_c, B_c, C_c, 0), ts_s, method='zoh')",
            "ts_s": TS_S,
            "A": p["A"].tolist(), "B": p["B"].tolist(), "C": p["C"].tolist(),
            "D": p["D"].tolist(),
            "discrete_num": [float(v) for v in p["dnum"]],
            "discrete_den": [float(v) for v in p["dden"]],
            "discrete_tf": "scipy.signal.ss2tf(A, B, C, D), descending powers of z",
            "alpha": ALPHA,
        },
        "settings": {
            "limit_v": LIMIT_V, "settle_s": SETTLE_S, "first_constrained_sample": ks,
            "ts_s": TS_S, "alpha": ALPHA,
            "solver": "scipy.optimize.linprog(method='highs'), default options, zero objective",
            "lp": "variables u[0..K-1] in [-limit_v, limit_v], x[1..K] free; equalities "
                  "x[k+1] = A x[k] + B u[k], x[0] = 0; rows r - delta <= alpha C x[k] <= r + delta, "
                  "k = k_s..K",
            "lp_scaling": "band rows in mm; LP state = s*x with s = alpha*max|C| = %r, i.e. "
                          "B_lp = s*B, C_lp = alpha*C/s" % s,
            "search": "feasible at k_s? else null; doubling K = k_s + k_s*(1, 2, 4, ...) until "
                      "infeasible, then bisection on the integer K",
            "delta_min": "least band half-width (mm) holdable on samples k_s..K: min e s.t. "
                         "|alpha C x[k] - r| <= e, same dynamics and input limit",
        },
        "cases": [],
    }
    # The float64 simulation must match the discrete TF (lfilter) to rounding.
    probe = np.sin(np.arange(300) * 0.05) * LIMIT_V
    y_ss = simulate_mm(p, probe)[:-1]
    y_tf = ALPHA * lfilter(p["dnum"], p["dden"], probe)
    assert np.max(np.abs(y_ss - y_tf)) < 1e-9 * max(1.0, np.max(np.abs(y_ss))), \
        np.max(np.abs(y_ss - y_tf))

    for name, r, delta in CASES:
        kstar, u, solves = bisect(a, b_lp, c_lp, ks, r, delta, LIMIT_V)
        case = {"name": name, "r_mm": r, "delta_mm": delta, "settle_s": SETTLE_S,
                "limit_v": LIMIT_V, "first_constrained_sample": ks, "lp_solves": solves}
        if kstar is None:
            dm = delta_min(a, b_lp, c_lp, ks, ks, r, LIMIT_V)
            case.update({"bound_s": None, "bound_samples": None,
                         "feasible_at_first_constrained_sample": False,
                         "delta_min_at_first_constrained_sample_mm": dm})
            assert dm > delta
            line = "%-22s r=%g delta=%g: null (delta_min(k_s)=%.6g mm)" % (name, r, delta, dm)
        else:
            ok_k, u_k = feasible(a, b_lp, c_lp, kstar, ks, r, delta, LIMIT_V)
            ok_k1, _ = feasible(a, b_lp, c_lp, kstar + 1, ks, r, delta, LIMIT_V)
            assert ok_k and not ok_k1
            dm_k = delta_min(a, b_lp, c_lp, kstar, ks, r, LIMIT_V)
            dm_k1 = delta_min(a, b_lp, c_lp, kstar + 1, ks, r, LIMIT_V)
            assert dm_k <= delta < dm_k1, (dm_k, delta, dm_k1)
            y = simulate_mm(p, u_k)
            exc = float(np.max(np.abs(y[ks:] - r)) - delta)
            case.update({
                "bound_s": round(kstar * TS_S, 10), "bound_samples": kstar,
                "feasible_at_K*": ok_k, "infeasible_at_K*+1": not ok_k1,
                "delta_min_at_K*_mm": dm_k, "delta_min_at_K*+1_mm": dm_k1,
                "margin_at_K*_mm": delta - dm_k, "shortfall_at_K*+1_mm": dm_k1 - delta,
                "u_at_K*_v": [float(v) for v in u_k],
                "u_at_K*_note": "HiGHS's input for the horizon-K* LP (zero objective: one feasible "
                                "vertex, not unique); u[0..K*-1], applied at samples 0..K*-1",
                "u_at_K*_max_abs_v": float(np.max(np.abs(u_k))),
                "u_at_K*_band_excursion_mm": exc,
                "u_at_K*_band_excursion_note": "max over k = k_s..K* of |alpha y[k] - r| - delta_mm, "
                                               "y re-simulated in float64 from the unscaled A, B, C; "
                                               "<= 0 means inside the band",
                "y_at_K*_mm": float(y[kstar]),
            })
            line = ("%-22s r=%g delta=%g: K*=%d bound=%.2f s  delta_min(K*)=%.9g "
                    "delta_min(K*+1)=%.9g  excursion=%.3g mm  (%d LPs)"
                    % (name, r, delta, kstar, kstar * TS_S, dm_k, dm_k1, exc, solves))
            if args.dense_check:
                d_k = dense_feasible(p, kstar, ks, r, delta, LIMIT_V)
                d_k1 = dense_feasible(p, kstar + 1, ks, r, delta, LIMIT_V)
                case["dense_toeplitz_check"] = {"feasible_at_K*": d_k,
                                                "feasible_at_K*+1": d_k1}
                line += "  dense: K* %s, K*+1 %s" % (d_k, d_k1)
        out["cases"].append(case)
        print(line, file=sys.stderr)
    with open(args.out, "w", encoding="utf-8") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    print("wrote %s" % args.out, file=sys.stderr)


if __name__ == "__main__":
    main()
