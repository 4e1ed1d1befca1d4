#!/usr/bin/env python3
"""Peer benchmark: output-error identification with numpy/scipy on the crate's reference data.

Not used by the library or its tests; see benches/peers/README.md.

Model: y[n] = B(q^-1)/F(q^-1) u[n] with B = b1 q^-1 + ... + b_n q^-n and
F = 1 + f1 q^-1 + ... + f_n q^-n (nb = nf = order, nk = 1), the convention of
the shared reference files ``crates/ipmc-ident/tests/data/*.json``.

Cases (columns ``t_s,u,y``):
  * ``oe_prbs7``         500 samples, ts 1 s, order 2
  * ``ipmc_sweep_step``  20000 samples, ts 1 ms, order 4

Methods, each timed as a whole fit from the loaded ``u``, ``y`` arrays:
  * ``arx``: ``numpy.linalg.lstsq`` on plain lagged regressors (rows from the
    maximum lag), the reference files' ``arx_numpy_lstsq``;
  * ``scipy_lm_from_arx``: ARX, then ``scipy.optimize.least_squares(method='lm')``
    on the simulation residual ``y - lfilter([0, *b], [1, *f], u)`` (zero initial
    state, finite-difference Jacobian, scipy defaults), the reference files'
    ``oe_scipy_lm_from_arx``;
  * ``sm_then_scipy_lm``: ARX, 10 Steiglitz-McBride iterations in the difference
    basis, then the same scipy LM.

Fit: NRMSE fit of the simulation from zero initial state,
100 * (1 - ||y - yhat|| / ||y - mean(y)||), percent.

Timing: ``time.perf_counter`` wall time. Each method runs once untimed (that run
gives the reported model and fit); if it took less than ``--slow`` seconds, it
is then run ``--runs`` more times and the median is reported, otherwise the
single run's time is. Loading the CSV and computing the fit are not timed.

Usage:
  python3 benches/peers/ident_peer.py            # markdown table on stdout
  python3 benches/peers/ident_peer.py --json     # one JSON object on stdout
                                                 # (table goes to stderr)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from math import comb
from pathlib import Path

from peer_common import cpu_model

import numpy as np
import scipy
from scipy.optimize import least_squares
from scipy.signal import lfilter

DATA_DIR = Path(__file__).resolve().parents[2] / "crates" / "ipmc-ident" / "tests" / "data"

CASES = [
    # (name, order)
    ("oe_prbs7", 2),
    ("ipmc_sweep_step", 4),
]

METHODS = ["arx", "scipy_lm_from_arx", "sm_then_scipy_lm"]

# Reference-file entry reproduced by each method, and the tolerance on the fit
# (percentage points) within which it counts as reproduced.
REFERENCE_ENTRIES = {"arx": "arx_numpy_lstsq", "scipy_lm_from_arx": "oe_scipy_lm_from_arx"}
FIT_TOLERANCE = 1e-3

SM_ITERATIONS = 10


# ---------------------------------------------------------------- helpers


def load_case(data_dir: Path, name: str):
    path = data_dir / f"{name}.csv"
    with open(path, encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    cols = {c: i for i, c in enumerate(header)}
    data = np.loadtxt(path, delimiter=",", skiprows=1, dtype=np.float64)
    u = np.ascontiguousarray(data[:, cols["u"]])
    y = np.ascontiguousarray(data[:, cols["y"]])
    with open(data_dir / f"{name}.json", encoding="utf-8") as fh:
        ref = json.load(fh)
    return u, y, ref


def simulate(b, f, u):
    """B/F from zero initial state, nk = 1: lfilter([0, *b], [1, *f], u)."""
    return lfilter(np.r_[0.0, b], np.r_[1.0, f], u)


def is_stable(f) -> bool:
    return bool(np.all(np.abs(np.roots(np.r_[1.0, f])) < 1.0))


def fit_percent(y, yhat) -> float:
    if not np.all(np.isfinite(yhat)):
        return float("-inf")
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / np.linalg.norm(y - y.mean())))


# ---------------------------------------------------------------- ARX (plain lags)


def arx_lstsq(u, y, order):
    """ARX, nb = nf = order, nk = 1, by numpy.linalg.lstsq on lagged regressors.

    y[n] = -f1 y[n-1] - ... - f_n y[n-order] + b1 u[n-1] + ... + b_n u[n-order],
    rows n = order .. N-1.
    """
    n, s = len(y), order
    cols = [-y[s - k:n - k] for k in range(1, order + 1)]
    cols += [u[s - k:n - k] for k in range(1, order + 1)]
    theta = np.linalg.lstsq(np.column_stack(cols), y[s:], rcond=None)[0]
    return theta[order:].copy(), theta[:order].copy()  # b, f


# ---------------------------------------------------------------- scipy LM


def scipy_lm(u, y, b0, f0):
    """least_squares(method='lm') on y - lfilter([0, *b], [1, *f], u), x = [b, f]."""
    order = len(b0)
    calls = [0]

    def residual(p):
        calls[0] += 1
        return y - lfilter(np.r_[0.0, p[:order]], np.r_[1.0, p[order:]], u)

    r = least_squares(residual, np.r_[b0, f0], method="lm")
    r.residual_calls = calls[0]  # nfev as scipy counts it, plus the Jacobian's calls
    return r.x[:order].copy(), r.x[order:].copy(), r


# ---------------------------------------------------------------- Steiglitz-McBride


def difference_columns(x, lag, count):
    """[nabla^j x[n - lag] for j < count] over all n, zero before the record."""
    d = np.zeros_like(x)
    d[lag:] = x[:len(x) - lag]
    out = []
    for j in range(count):
        out.append(d.copy())
        if j + 1 < count:
            d[1:] = d[1:] - d[:-1]  # nabla d[n] = d[n] - d[n-1]; d[-1] = 0
    return out


def binomial_matrix(order):
    """T with theta_lag = T theta_diff: nabla^j x[m] = sum_i (-1)^i C(j, i) x[m-i]."""
    t = np.zeros((order, order))
    for j in range(order):
        for i in range(j + 1):
            t[i, j] = (-1) ** i * comb(j, i)
    return t


def regress_difference_basis(target, yreg, ureg, order, t):
    """ARX regression of target[n] in the difference basis, columns scaled to unit norm.

    Regressors -nabla^j yreg[n-1] (j < order) and nabla^j ureg[n-1] (j < order),
    rows n = order .. N-1; the solution is mapped back to lag coefficients by T.
    """
    s = order
    cols = [-c for c in difference_columns(yreg, 1, order)]
    cols += difference_columns(ureg, 1, order)
    a = np.column_stack(cols)[s:]
    scale = np.linalg.norm(a, axis=0)
    scale[scale == 0.0] = 1.0
    theta_d = np.linalg.lstsq(a / scale, target[s:], rcond=None)[0] / scale
    return t @ theta_d[order:], t @ theta_d[:order]  # b, f


def stabilised(f):
    """F with roots on/outside the unit circle reflected inside, so 1/F can filter."""
    roots = np.roots(np.r_[1.0, f])
    if np.all(np.abs(roots) < 1.0):
        return f
    outside = np.abs(roots) >= 1.0
    roots[outside] = 1.0 / np.conj(roots[outside])
    roots[np.abs(roots) >= 1.0] *= 1.0 - 1e-6
    return np.real(np.poly(roots))[1:]


def steiglitz_mcbride(u, y, b, f, iterations=SM_ITERATIONS):
    """Filter u, y through 1/F, re-solve ARX (difference basis), `iterations` times.

    Keeps the stable iterate (the start included) with the lowest simulated MSE.
    """
    order = len(f)
    t = binomial_matrix(order)

    def cost(bb, ff):
        if not is_stable(ff):
            return float("inf")
        e = y - simulate(bb, ff, u)
        return float(e @ e)

    best = (b, f, cost(b, f))
    for _ in range(iterations):
        den = np.r_[1.0, stabilised(f)]
        uf = lfilter([1.0], den, u)
        yf = lfilter([1.0], den, y)
        b, f = regress_difference_basis(yf, yf, uf, order, t)
        c = cost(b, f)
        if c < best[2]:
            best = (b, f, c)
    return best[0], best[1]


# ---------------------------------------------------------------- methods


def method_arx(u, y, order):
    b, f = arx_lstsq(u, y, order)
    return b, f, {}


def method_scipy_lm_from_arx(u, y, order):
    b, f = arx_lstsq(u, y, order)
    b, f, r = scipy_lm(u, y, b, f)
    return b, f, {"nfev": r.nfev, "calls": r.residual_calls, "status": r.status}


def method_sm_then_scipy_lm(u, y, order):
    b, f = arx_lstsq(u, y, order)
    b_sm, f_sm = steiglitz_mcbride(u, y, b, f)
    b, f, r = scipy_lm(u, y, b_sm, f_sm)
    return b, f, {"nfev": r.nfev, "calls": r.residual_calls, "status": r.status,
                  "sm_fit": fit_percent(y, simulate(b_sm, f_sm, u))}


METHOD_FUNCS = {
    "arx": method_arx,
    "scipy_lm_from_arx": method_scipy_lm_from_arx,
    "sm_then_scipy_lm": method_sm_then_scipy_lm,
}


def timed(fn, runs: int, slow: float):
    t0 = time.perf_counter()
    result = fn()
    first = time.perf_counter() - t0
    if first >= slow or runs <= 0:
        return result, first, 1
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return result, statistics.median(times), runs


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true",
                   help="print one JSON object on stdout (table goes to stderr)")
    p.add_argument("--runs", type=int, default=5,
                   help="timed runs after the untimed first run (default 5; median reported)")
    p.add_argument("--slow", type=float, default=2.0,
                   help="a method whose first run takes at least this many seconds is "
                        "timed by that run alone (default 2)")
    p.add_argument("--data-dir", type=Path, default=DATA_DIR,
                   help="directory holding the <case>.csv / <case>.json files")
    args = p.parse_args()

    # numpy.linalg.lstsq uses LAPACK (and so BLAS threads); recorded, not changed.
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                "OPENBLAS_CORETYPE"):
        print(f"{var}={os.environ.get(var, '(unset)')}", file=sys.stderr)

    results: dict = {}
    notes: list[str] = []
    mismatches = 0
    for name, order in CASES:
        u, y, ref = load_case(args.data_dir, name)
        results[name] = {}
        for method in METHODS:
            fn = METHOD_FUNCS[method]
            (b, f, extra), seconds, runs = timed(lambda fn=fn: fn(u, y, order),
                                                 args.runs, args.slow)
            fit = fit_percent(y, simulate(b, f, u))
            results[name][method] = {"fit_percent": fit, "seconds": seconds,
                                     "runs": runs, "stable": is_stable(f), **extra}

            entry = REFERENCE_ENTRIES.get(method)
            if entry is not None and entry in ref:
                ref_fit = ref[entry]["fit_percent"]
                diff = fit - ref_fit
                ok = abs(diff) <= FIT_TOLERANCE
                mismatches += not ok
                nfev = ""
                if "function_evaluations" in ref[entry] and "nfev" in extra:
                    nfev = (f"; scipy nfev {extra['nfev']} (reference file: "
                            f"{ref[entry]['function_evaluations']}), "
                            f"{extra['calls']} residual calls with the Jacobian's")
                notes.append(
                    f"- {name} {method}: fit {fit:.6f} % vs reference `{entry}` "
                    f"{ref_fit:.6f} %, difference {diff:+.1e} "
                    f"({'agrees' if ok else 'DOES NOT AGREE'} to {FIT_TOLERANCE:g}){nfev}"
                )
            if method == "sm_then_scipy_lm":
                notes.append(
                    f"- {name} {method}: fit after {SM_ITERATIONS} SM iterations "
                    f"{extra['sm_fit']:.6f} %, scipy LM then {fit:.6f} % "
                    f"(scipy nfev {extra['nfev']}, {extra['calls']} residual calls, "
                    f"status {extra['status']})"
                )
        for key in ("truth", "oe_sippy_opt"):
            if key in ref and "fit_percent" in ref[key]:
                secs = ref[key].get("seconds")
                extra_s = f", {secs:.3f} s on the machine that made the file" if secs else ""
                notes.append(f"- {name}: reference `{key}` fit {ref[key]['fit_percent']:.6f} %"
                             f"{extra_s}")

    lines = [
        f"numpy {np.__version__}, scipy {scipy.__version__}, "
        f"Python {platform.python_version()}, CPU: {cpu_model()}, nproc: {os.cpu_count()}",
        f"seconds: median of {args.runs} timed runs after one untimed run "
        f"(single run if it took >= {args.slow:g} s); whole fit from the loaded arrays, "
        f"ARX start included",
        "",
        "| case | method | fit % | seconds |",
        "|---|---|---:|---:|",
    ]
    for name, _ in CASES:
        for method in METHODS:
            r = results[name][method]
            mark = "" if r["stable"] else " (unstable)"
            runs = "" if r["runs"] == args.runs else f" ({r['runs']} run)"
            lines.append(f"| {name} | {method} | {r['fit_percent']:.4f}{mark} | "
                         f"{r['seconds']:.6f}{runs} |")
    lines += ["", *notes]
    if mismatches:
        lines.append(f"WARNING: {mismatches} fit(s) do not reproduce the reference files "
                     f"to {FIT_TOLERANCE:g} percentage points")
    table = "\n".join(lines)

    if args.json:
        print(table, file=sys.stderr)
        out = {
            name: {m: {"fit_percent": results[name][m]["fit_percent"],
                       "seconds": results[name][m]["seconds"]} for m in METHODS}
            for name, _ in CASES
        }
        out["numpy"] = np.__version__
        out["scipy"] = scipy.__version__
        print(json.dumps(out))
    else:
        print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
