"""Hold-time bounds of the fully relaxing strip at sample periods from 0.1 ms to 50 ms (HiGHS).

The same problem, plant and LP as gen_hold_bound.py (imported from it: the continuous model, its
tf2ss realisation, the ZOH discretisation by scipy.signal.cont2discrete, the scaled sparse
state-space LP and its feasibility test by scipy.optimize.linprog(method="highs")), at every
sample period in TS_CASES, for a few setpoints and bands. Nothing here comes from the Rust code.

K* at each ts is found by an outward search from a guess (the bound in seconds found at the
next coarser ts, divided by ts): probe the guess, step away from it by a doubling step until
the answer changes, then bisect. It is then checked directly: feasible at K*, infeasible at
K* + 1. Where the LP is small enough (K* <= DELTA_MIN_MAX_K) the least holdable band
half-width delta_min(K) is also recorded at K* and K* + 1 (delta_min(K*) <= delta <
delta_min(K* + 1); the distance of delta from either says how close the case is to a tie).

The LP grows with 1/ts: at 1 ms a single HiGHS solve of the r = 5 mm case (14 400 samples)
takes 15-20 s here, and at 0.1 ms one solve of it (144 000 samples) did not finish in 14
minutes. So the fine sample periods carry only the cases whose hold is short (large setpoints),
and 0.1 ms only r = 16 mm (about 11 500 samples).

    python3 crates/ipmc-control/tests/data/gen_hold_bound_ts.py  # ~20-30 min, writes
        # hold_bound_highs_ts.json after every case; --resume keeps the cases already there

Versions used are written into the JSON.
"""
import json
import math
import os
import platform
import sys
import time

import numpy as np
import scipy

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import gen_hold_bound as g  # noqa: E402  (the shared, independent LP)

OUT = os.path.join(HERE, "hold_bound_highs_ts.json")
DELTA_MIN_MAX_K = 8000

# name -> (r_mm, delta_mm)
CASES = {
    "r5_2pct": (5.0, 0.1),
    "r1_1pct": (1.0, 0.01),
    "r1_2pct": (1.0, 0.02),
    "r1_5pct": (1.0, 0.05),
    "r3_2pct": (3.0, 0.06),
    "r8_5pct": (8.0, 0.4),
    "r12_2pct": (12.0, 0.24),
    "r16_2pct": (16.0, 0.32),
    "r20_2pct_unholdable": (20.0, 0.4),
}

ALL = ["r5_2pct", "r1_1pct", "r1_2pct", "r1_5pct", "r3_2pct", "r8_5pct", "r12_2pct",
       "r16_2pct", "r20_2pct_unholdable"]
# Coarse to fine: each ts's guess comes from the previous (coarser) one.
TS_CASES = [
    (0.05, ALL),
    (0.02, ALL),
    (0.01, ALL),
    (0.005, ["r5_2pct", "r1_2pct", "r3_2pct", "r8_5pct", "r12_2pct", "r16_2pct"]),
    (0.002, ["r5_2pct", "r8_5pct", "r12_2pct", "r16_2pct"]),
    (0.001, ["r5_2pct", "r8_5pct", "r16_2pct"]),
    (0.0005, ["r12_2pct", "r16_2pct"]),
    (0.0001, ["r16_2pct"]),
]


METHODS = ("highs", "highs-ipm", "highs-ds")


def feasible(a, b, c, k_hor, ks, r, delta, limit):
    """g.feasible with the same LP; when HiGHS's default method reports neither feasible nor
    infeasible (it does once, at 1 ms, r = 16 mm), the interior-point and then the dual
    simplex method are tried; their status is the answer."""
    n = a.shape[0]
    a_eq, gm = g.build(a, b, c, k_hor, ks)
    ncol = a_eq.shape[1]
    m = gm.shape[0]
    a_ub = g.sp.vstack([gm, -gm]).tocsr()
    b_ub = np.concatenate([np.full(m, r + delta), np.full(m, -(r - delta))])
    bounds = [(-limit, limit)] * k_hor + [(None, None)] * (n * k_hor)
    for method in METHODS:
        res = g.linprog(np.zeros(ncol), A_ub=a_ub, b_ub=b_ub, A_eq=a_eq,
                        b_eq=np.zeros(a_eq.shape[0]), bounds=bounds, method=method)
        if res.status == 0:
            return True, res.x[:k_hor].copy()
        if res.status == 2:
            return False, None
        print("  HiGHS (%s): status %d at K=%d; next method" % (method, res.status, k_hor),
              file=sys.stderr, flush=True)
    raise RuntimeError("HiGHS: no method decided K=%d" % k_hor)


def search(a, b, c, ks, r, delta, guess):
    """(K*, u at K*, solves) by an outward search from `guess`, then bisection."""
    solves = 0

    def feas(k):
        nonlocal solves
        solves += 1
        return feasible(a, b, c, k, ks, r, delta, g.LIMIT_V)

    ok, u = feas(ks)
    if not ok:
        return None, None, solves
    lo, u_lo, hi = ks, u, None
    k = max(guess, ks + 1)
    ok, u = feas(k)
    step = max(1, round(0.002 / g.TS_S))
    if ok:
        lo, u_lo = k, u
        while hi is None:
            k = lo + step
            if k > g.K_MAX:
                raise RuntimeError("still feasible at K=%d" % lo)
            ok, u = feas(k)
            if ok:
                lo, u_lo = k, u
                step *= 2
            else:
                hi = k
    else:
        hi = k
        while True:
            k = max(ks, hi - step)
            if k == ks:
                break  # lo = ks is feasible
            ok, u = feas(k)
            if ok:
                lo, u_lo = k, u
                break
            hi = k
            step *= 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        ok, u = feas(mid)
        if ok:
            lo, u_lo = mid, u
        else:
            hi = mid
    return lo, u_lo, solves


def main():
    started = time.time()
    out = {
        "note": __doc__.strip().splitlines()[0],
        "definition": g.DEFINITION,
        "generator": "crates/ipmc-control/tests/data/gen_hold_bound_ts.py",
        "command": "python3 crates/ipmc-control/tests/data/gen_hold_bound_ts.py [--resume]",
        "versions": {"scipy": scipy.__version__, "highs": g.highs_version(),
                     "numpy": np.__version__, "python": platform.python_version()},
        "plant": {
            "description": "G(s) = K/(tau1 s + 1) * (tau_r s + 1 - beta)/(tau_r s + 1), output "
                           "in metres per volt; y_mm = alpha*y; ZOH-discretised at each ts_s by "
                           "scipy.signal.cont2discrete of scipy.signal.tf2ss (see "
                           "gen_hold_bound.py)",
            "gain_m_per_v": g.GAIN_M_PER_V, "tau1_s": g.TAU1_S, "beta": g.BETA,
            "tau_r_s": g.TAU_R_S, "alpha": g.ALPHA,
        },
        "settings": {"limit_v": g.LIMIT_V, "settle_s": g.SETTLE_S,
                     "solver": "scipy.optimize.linprog(method='highs'), default options, "
                               "zero objective, the scaled sparse LP of gen_hold_bound.py",
                     "delta_min_recorded_up_to_samples": DELTA_MIN_MAX_K},
        "cases": [],
    }
    previous = {}
    done = {}
    if "--resume" in sys.argv and os.path.exists(OUT):
        with open(OUT, encoding="utf-8") as f:
            for case in json.load(f)["cases"]:
                done[(case["ts_s"], case["name"])] = case
    for ts, names in TS_CASES:
        g.TS_S = ts
        p = g.plant()
        a, b, c, _ = g.lp_scaled(p)
        ks = g.first_constrained(g.SETTLE_S, ts)
        for name in names:
            r, delta = CASES[name]
            if (ts, name) in done:  # --resume: a case of an interrupted run, kept as it was
                case = done[(ts, name)]
                out["cases"].append(case)
                if case["bound_s"] is not None:
                    previous[name] = case["bound_s"]
                continue
            t0 = time.time()
            guess = round(previous.get(name, 1.0) / ts)
            kstar, u, solves = search(a, b, c, ks, r, delta, guess)
            case = {"name": name, "ts_s": ts, "r_mm": r, "delta_mm": delta,
                    "settle_s": g.SETTLE_S, "limit_v": g.LIMIT_V,
                    "first_constrained_sample": ks, "lp_solves": solves,
                    "discrete_num": [float(v) for v in p["dnum"]],
                    "discrete_den": [float(v) for v in p["dden"]]}
            if kstar is None:
                case.update({"bound_s": None, "bound_samples": None})
                line = "ts=%g %-20s null" % (ts, name)
            else:
                ok_k, u_k = feasible(a, b, c, kstar, ks, r, delta, g.LIMIT_V)
                ok_k1, _ = feasible(a, b, c, kstar + 1, ks, r, delta, g.LIMIT_V)
                assert ok_k and not ok_k1, (ts, name, kstar)
                y = g.simulate_mm(p, u_k)
                exc = float(np.max(np.abs(y[ks:] - r)) - delta)
                case.update({"bound_s": round(kstar * ts, 10), "bound_samples": kstar,
                             "feasible_at_K*": ok_k, "infeasible_at_K*+1": not ok_k1,
                             "u_at_K*_max_abs_v": float(np.max(np.abs(u_k))),
                             "u_at_K*_band_excursion_mm": exc})
                if kstar <= DELTA_MIN_MAX_K:
                    dm_k = g.delta_min(a, b, c, kstar, ks, r, g.LIMIT_V)
                    dm_k1 = g.delta_min(a, b, c, kstar + 1, ks, r, g.LIMIT_V)
                    case.update({"delta_min_at_K*_mm": dm_k, "delta_min_at_K*+1_mm": dm_k1})
                previous[name] = kstar * ts
                line = "ts=%g %-20s K*=%d bound=%.4f s excursion=%.2g mm" % (
                    ts, name, kstar, kstar * ts, exc)
            case["seconds"] = time.time() - t0
            out["cases"].append(case)
            print(line + "  (%d LPs, %.1f s)" % (solves, time.time() - t0), file=sys.stderr,
                  flush=True)
            # Written after every case, so a long run leaves its results so far.
            out["total_seconds"] = time.time() - started
            with open(OUT + ".tmp", "w", encoding="utf-8") as f:
                json.dump(out, f, indent=1)
                f.write("\n")
            os.replace(OUT + ".tmp", OUT)
    print("wrote %s (%.0f s)" % (OUT, time.time() - started), file=sys.stderr)


if __name__ == "__main__":
    main()
