#!/usr/bin/env python3
"""Peer benchmark: the open-loop hold-time bound by sparse LP bisection with HiGHS (scipy).

Not used by the library or its tests; see benches/peers/README.md.

The job: the largest sample K such that some input |u[k]| <= 3 V keeps the fully relaxing
strip's output within r +/- delta (mm) on every sample k_s..=K (k_s = ceil(0.5 s / ts - 1e-9)),
for r = 5 mm, delta = 0.1 mm (+/-2 %). Plant G(s) = K/(tau1 s + 1) * tau_r s/(tau_r s + 1),
K = 0.006 m/V, tau1 = 0.114 s, tau_r = 4.8 s, alpha = 1000 mm/m, tf2ss + cont2discrete
(zoh) at ts = 10 ms; x[0] = 0, y[k] = C x[k], x[k+1] = A x[k] + B u[k]. The LP and the search
are those of crates/ipmc-control/tests/data/gen_hold_bound.py (which writes the reference
hold_bound_highs.json): variables u[0..K-1], x[1..K]; sparse dynamics equalities; band rows in
mm; LP state scaled by alpha*max|C|; zero objective; scipy.optimize.linprog(method="highs");
doubling from k_s for a bracket, then bisection on the integer K (16 LP solves here).

Timing: time.perf_counter around the whole search (every LP's assembly and HiGHS solve, from
the discrete A, B, C to K*); the discretisation is done once beforehand and not timed. One
untimed run, then the best of 3 (--repeats) timed runs.

Usage:
  python3 benches/peers/hold_bound_peer.py    # one JSON object on stdout, a summary on stderr
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

from peer_common import cpu_model

import numpy as np
import scipy
import scipy.sparse as sp
from scipy.optimize import linprog
from scipy.signal import cont2discrete, tf2ss

GAIN_M_PER_V, TAU1_S, BETA, TAU_R_S = 0.006, 0.114, 1.0, 4.8
TS_S, ALPHA, LIMIT_V, SETTLE_S = 0.01, 1000.0, 3.0, 0.5
R_MM, DELTA_MM = 5.0, 0.1
EXPECTED_K = 1441  # hold_bound_highs.json, case r5_2pct


def highs_version() -> str:
    try:
        from scipy.optimize._highspy import _core

        return "%d.%d.%d" % (_core.HIGHS_VERSION_MAJOR, _core.HIGHS_VERSION_MINOR,
                             _core.HIGHS_VERSION_PATCH)
    except Exception:  # private module; the version is for the record only
        return "unknown"


def discrete_plant():
    num = [GAIN_M_PER_V * TAU_R_S, GAIN_M_PER_V * (1.0 - BETA)]
    den = np.polymul([TAU1_S, 1.0], [TAU_R_S, 1.0])
    ad, bd, cd, _, _ = cont2discrete(tf2ss(num, den), TS_S, method="zoh")
    s = ALPHA * float(np.max(np.abs(cd)))
    return ad, bd[:, 0] * s, cd[0] * ALPHA / s


def feasible(a, b, c, k_hor, ks, r, delta, limit) -> bool:
    n = a.shape[0]
    nu = k_hor
    ncol = nu + n * k_hor
    xcol = lambda k: nu + n * (k - 1)
    rows, cols, vals = [], [], []
    for k in range(k_hor):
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
    m = k_hor - ks + 1
    g = sp.csr_matrix((vals, (rows, cols)), shape=(m, ncol))
    res = linprog(np.zeros(ncol), A_ub=sp.vstack([g, -g]).tocsr(),
                  b_ub=np.concatenate([np.full(m, r + delta), np.full(m, -(r - delta))]),
                  A_eq=a_eq, b_eq=np.zeros(n * k_hor),
                  bounds=[(-limit, limit)] * k_hor + [(None, None)] * (n * k_hor),
                  method="highs")
    if res.status not in (0, 2):
        raise RuntimeError("HiGHS: status %d (%s) at K=%d" % (res.status, res.message, k_hor))
    return res.status == 0


def search(a, b, c):
    """(K* or None, LP solves): doubling from k_s, then bisection."""
    ks = int(math.ceil(SETTLE_S / TS_S - 1e-9))
    solves = 1
    if not feasible(a, b, c, ks, ks, R_MM, DELTA_MM, LIMIT_V):
        return None, solves
    lo, hi, step = ks, None, max(ks, 1)
    while hi is None:
        solves += 1
        if feasible(a, b, c, lo + step, ks, R_MM, DELTA_MM, LIMIT_V):
            lo, step = lo + step, step * 2
        else:
            hi = lo + step
    while hi - lo > 1:
        mid = (lo + hi) // 2
        solves += 1
        if feasible(a, b, c, mid, ks, R_MM, DELTA_MM, LIMIT_V):
            lo = mid
        else:
            hi = mid
    return lo, solves


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="timed runs, best reported (3)")
    ap.add_argument("--warmup", type=int, default=1, help="untimed runs first (1)")
    args = ap.parse_args()

    a, b, c = discrete_plant()
    for _ in range(args.warmup):
        search(a, b, c)
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        k_star, solves = search(a, b, c)
        times.append(time.perf_counter() - t0)
    best = min(times)
    out = {
        "peer": "scipy_highs_sparse_bisection",
        "case": "r5_2pct",
        "r_mm": R_MM, "delta_mm": DELTA_MM, "settle_s": SETTLE_S, "limit_v": LIMIT_V,
        "ts_s": TS_S,
        "bound_samples": k_star,
        "bound_s": None if k_star is None else round(k_star * TS_S, 10),
        "lp_solves": solves,
        "best_s": best,
        "times_s": times,
        "repeats": args.repeats,
        "cpu_model": cpu_model(),
        "nproc": os.cpu_count(),
        "scipy": scipy.__version__,
        "highs": highs_version(),
        "numpy": np.__version__,
        "python_version": platform.python_version(),
    }
    print(json.dumps(out))
    print("hold bound r = 5 mm +/-2 %%: K* = %s (%s s), %d LPs, best of %d: %.3f s  "
          "[scipy %s, HiGHS %s, %s]"
          % (k_star, out["bound_s"], solves, args.repeats, best, scipy.__version__,
             out["highs"], out["cpu_model"]), file=sys.stderr)
    if k_star != EXPECTED_K:
        print("WARNING: K* = %s, the reference file has %d" % (k_star, EXPECTED_K),
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
