#!/usr/bin/env python3
"""Peer benchmark: scipy.signal.lfilter on the same SISO models the Rust crate simulates.

Not used by the library or its tests; see benches/peers/README.md.

Models (coefficients in descending powers of z, as scipy's ``b``, ``a``):
  * order 2, "paper"
  * order 4, "resonant_4th"

Input: a deterministic PRBS-like +/-1 sequence drawn from
``numpy.random.default_rng(1)`` (each sample is -1.0 or +1.0 with probability
1/2), float64.

Timing: ``timeit.Timer(...).repeat(repeat=R, number=1)`` after W warm-up calls
(defaults R=20, W=3); the best and the median are reported, in ns per sample.
The plain-Python loop (order 2 only, for scale) runs on fewer samples and with
fewer repeats, because it is much slower (~25x here).

Usage:
  python3 benches/peers/lfilter_peer.py            # markdown table on stdout
  python3 benches/peers/lfilter_peer.py --json     # one JSON object on stdout
                                                   # (table goes to stderr)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import timeit

from peer_common import cpu_model

import numpy as np
import scipy
from scipy.signal import lfilter

MODELS = {
    "paper": {
        "order": 2,
        "b": [0.0, 5.25005e-5, -5.250045e-5],
        "a": [1.0, -1.99125, 0.99125],
    },
    "resonant_4th": {
        "order": 4,
        "b": [
            0.0,
            3.304260902581291e-05,
            9.832874649617906e-05,
            -9.869443071730544e-05,
            -3.2644084544175556e-05,
        ],
        "a": [
            1.0,
            -3.973542810374769,
            5.9232947253736175,
            -3.9259384585264208,
            0.9761865490009488,
        ],
    },
}

INPUT_DESCRIPTION = (
    "PRBS-like +/-1 float64, numpy.random.default_rng(1): "
    "u = where(rng.random(n) < 0.5, -1.0, 1.0)"
)


def make_input(n: int) -> np.ndarray:
    rng = np.random.default_rng(1)
    return np.where(rng.random(n) < 0.5, -1.0, 1.0)


def python_loop_order2(b, a, u):
    """Direct-form difference equation, plain Python, order 2 (a[0] == 1).

    y[k] = b0 u[k] + b1 u[k-1] + b2 u[k-2] - a1 y[k-1] - a2 y[k-2],
    zero initial conditions.
    """
    b0, b1, b2 = b
    _, a1, a2 = a
    u1 = u2 = 0.0
    y1 = y2 = 0.0
    y = [0.0] * len(u)
    for k, uk in enumerate(u):
        yk = b0 * uk + b1 * u1 + b2 * u2 - a1 * y1 - a2 * y2
        y[k] = yk
        u2, u1 = u1, uk
        y2, y1 = y1, yk
    return y


def bench(fn, n_samples: int, repeats: int, warmup: int) -> dict:
    for _ in range(warmup):
        fn()
    times = timeit.Timer(fn).repeat(repeat=repeats, number=1)
    per_sample = [t / n_samples * 1e9 for t in times]
    return {
        "best": min(per_sample),
        "median": statistics.median(per_sample),
        "repeats": repeats,
        "warmup": warmup,
        "samples": n_samples,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true",
                   help="print one JSON object on stdout (table goes to stderr)")
    p.add_argument("--samples", type=int, default=1_000_000,
                   help="lfilter input length (default 10^6)")
    p.add_argument("--loop-samples", type=int, default=100_000,
                   help="plain-Python loop input length (default 10^5)")
    p.add_argument("--repeats", type=int, default=20, help="timed runs for lfilter")
    p.add_argument("--warmup", type=int, default=3, help="warm-up runs for lfilter")
    p.add_argument("--loop-repeats", type=int, default=5,
                   help="timed runs for the Python loop (default 5)")
    p.add_argument("--loop-warmup", type=int, default=1,
                   help="warm-up runs for the Python loop (default 1)")
    args = p.parse_args()

    # lfilter does not use BLAS; these are recorded, not changed.
    for var in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"):
        print(f"{var}={os.environ.get(var, '(unset)')}", file=sys.stderr)

    u = make_input(args.samples)
    results = {}
    for name, m in MODELS.items():
        b = np.asarray(m["b"], dtype=np.float64)
        a = np.asarray(m["a"], dtype=np.float64)
        y = lfilter(b, a, u)
        if not np.all(np.isfinite(y)):
            print(f"error: {name}: lfilter output not finite", file=sys.stderr)
            return 1
        results[name] = bench(lambda b=b, a=a: lfilter(b, a, u),
                              args.samples, args.repeats, args.warmup)

    # Plain Python loop, order 2, on a prefix of the same input.
    paper = MODELS["paper"]
    u_list = u[: args.loop_samples].tolist()
    y_loop = np.asarray(python_loop_order2(paper["b"], paper["a"], u_list))
    y_ref = lfilter(paper["b"], paper["a"], u[: args.loop_samples])
    if not np.allclose(y_loop, y_ref, rtol=1e-9, atol=1e-12):
        err = float(np.max(np.abs(y_loop - y_ref)))
        print(f"error: Python loop disagrees with lfilter (max abs err {err:g})",
              file=sys.stderr)
        return 1
    loop = bench(lambda: python_loop_order2(paper["b"], paper["a"], u_list),
                 args.loop_samples, args.loop_repeats, args.loop_warmup)

    rows = [
        ("lfilter", "paper", 2, results["paper"]),
        ("lfilter", "resonant_4th", 4, results["resonant_4th"]),
        ("python loop", "paper", 2, loop),
    ]
    lines = [
        f"input: {INPUT_DESCRIPTION}",
        f"numpy {np.__version__}, scipy {scipy.__version__}, "
        f"Python {platform.python_version()}, CPU: {cpu_model()}, "
        f"nproc: {os.cpu_count()}",
        "",
        "| method | model | order | samples | runs (warm-up) | best ns/sample | median ns/sample |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for method, model, order, r in rows:
        lines.append(
            f"| {method} | {model} | {order} | {r['samples']} | "
            f"{r['repeats']} ({r['warmup']}) | {r['best']:.3f} | {r['median']:.3f} |"
        )
    table = "\n".join(lines)

    if args.json:
        print(table, file=sys.stderr)
        print(json.dumps({
            "lfilter_order2_ns_per_sample": results["paper"]["median"],
            "lfilter_order4_ns_per_sample": results["resonant_4th"]["median"],
            "python_loop_order2_ns_per_sample": loop["median"],
            "numpy": np.__version__,
            "scipy": scipy.__version__,
        }))
    else:
        print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
