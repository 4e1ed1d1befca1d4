"""Exact roots of polynomials whose roots cluster next to z = 1 (run once; output committed).

Each polynomial is expanded from its intended roots in float64 (as a user's model would be
stored); the *stored* coefficients are then solved at 60 significant digits with mpmath, so the
test checks the roots of exactly the coefficients it passes in.

    pip install mpmath && python3 crates/ipmc-plant/tests/data/gen_clustered_roots.py
"""
import json
import os

import mpmath
import numpy as np

mpmath.mp.dps = 60
HERE = os.path.dirname(os.path.abspath(__file__))
CASES = {
    "triple_cluster": [0.9999, 0.99995, 0.99999, 0.3],
    "pair_and_complex": [0.99975, 0.9999, complex(0.9995, 0.0004), complex(0.9995, -0.0004)],
    "near_zero_and_near_one": [1e-5, 2e-5, 0.99998, 0.99999],
}


def main():
    out = {}
    for name, roots in CASES.items():
        coeffs = [float(c.real) for c in np.poly(roots)]
        exact = mpmath.polyroots([mpmath.mpf(c) for c in coeffs], maxsteps=500, extraprec=400)
        exact = sorted((complex(r) for r in exact), key=lambda z: (z.real, z.imag))
        out[name] = {"coeffs": coeffs, "roots": [[z.real, z.imag] for z in exact]}
    with open(os.path.join(HERE, "clustered_roots.json"), "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
