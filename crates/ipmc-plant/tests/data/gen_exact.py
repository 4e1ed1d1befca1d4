"""Exact-arithmetic ground truth for the reference tests (run once; output committed).

The python-control traces in lti_cases.json are themselves floating-point simulations; for a
plant with poles within 2.5e-4 of z = 1 their rounding error reaches 1.6e-7 of the peak. This
script simulates the same difference equations in exact rational arithmetic (Python's
fractions), the input samples taken as the exact binary values of the float64 inputs, and
computes the Tustin discretisation of c2d.json's continuous plant exactly, then rounds once.

    python3 crates/ipmc-plant/tests/data/gen_exact.py  # ~3 minutes, writes exact_responses.json
"""
import json
import math
import os
from fractions import Fraction as F

HERE = os.path.dirname(os.path.abspath(__file__))
N = 3000


def simulate(b, a, u):
    b = [F(x) for x in b]
    a = [F(x) for x in a]
    n = len(a) - 1
    b = [F(0)] * (n + 1 - len(b)) + b
    y = []
    for k in range(len(u)):
        acc = F(0)
        for i in range(n + 1):
            if k - i >= 0:
                acc += b[i] * u[k - i]
        for i in range(1, n + 1):
            if k - i >= 0:
                acc -= a[i] * y[k - i]
        y.append(acc / a[0])
    return [float(v) for v in y]


def chirp(n, ts):
    t_end = (n - 1) * ts
    return [math.sin(2 * math.pi * (0.1 * (k * ts) + 0.5 * (5.0 - 0.1) / t_end * (k * ts) ** 2))
            for k in range(n)]


def polymul(p, q):
    out = [F(0)] * (len(p) + len(q) - 1)
    for i, x in enumerate(p):
        for j, y in enumerate(q):
            out[i + j] += x * y
    return out


def tustin(num, den, ts):
    n = len(den) - 1
    c = F(2) / F(ts)

    def sub(p):
        p = [F(0)] * (n + 1 - len(p)) + [F(x) for x in p]
        out = [F(0)] * (n + 1)
        for k, pk in enumerate(p):
            term = [pk * c ** (n - k)]
            for _ in range(n - k):
                term = polymul(term, [F(1), F(-1)])
            for _ in range(k):
                term = polymul(term, [F(1), F(1)])
            out = [o + t for o, t in zip(out, term)]
        return out

    nu, de = sub(num), sub(den)
    lead = de[0]
    return [float(x / lead) for x in nu], [float(x / lead) for x in de]


def main():
    cases = json.load(open(os.path.join(HERE, "lti_cases.json")))["cases"]
    out = {"note": __doc__.strip().splitlines()[0], "cases": {}}
    for c in cases:
        u = [F(x) for x in chirp(N, c["ts_s"])]
        out["cases"][c["name"]] = {
            "step_response": simulate(c["num"], c["den"], [F(1)] * N),
            "chirp_response": simulate(c["num"], c["den"], u),
        }
    c2d = json.load(open(os.path.join(HERE, "c2d.json")))
    num, den = tustin(c2d["continuous_num"], c2d["continuous_den"], c2d["ts_s"])
    out["bilinear"] = {"num": num, "den": den}
    with open(os.path.join(HERE, "exact_responses.json"), "w") as f:
        json.dump(out, f)


if __name__ == "__main__":
    main()
