#!/usr/bin/env python3
"""The reference drive v2's ngspice cases: writes each deck into build/, runs
`ngspice -b`, reads its .meas results, checks them and prints a table.

Run through check.sh (it exits non-zero when a check fails). Standard library only.
Every deck includes board.cir (the board: blocks.lib, models.lib); this script only
sets parameters, the MCU's ARM pin and the measurements. `--keep` leaves the decks
and ngspice's output in build/ for reading; `--only GROUP` runs one group.
"""

import argparse
import concurrent.futures
import os
import re
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
BUILD = os.path.join(HERE, "build")

def _ohms(v):
    v = v.strip().lower()
    mult = {"k": 1e3, "m": 1e6}.get(v[-1:], 1)
    return float(v[:-1] if v[-1:] in "km" else v) * mult


# Another rating: RATING_MV=2500 RG_FB=16.2k hardware/spice/check.sh (hardware/README.md)
RATING = int(os.environ.get("RATING_MV", "3000")) / 1000   # V: the strip's rating the resistors are built for
RG_FB = os.environ.get("RG_FB", "19.6k")                    # R2 = R4
G = _ohms(RG_FB) / 10.0e3                                   # R2/R1 = R4/R3 (R1 = R3 = 10.0 kOhm)
FS = 1.5 * G                                                # V: the design's full scale
ILIM_NOM = 15000 * 4.75 / (13.75e3 + 30.9e3)   # OPA548 current limit with R9 = 30.9 kOhm
ILIM_TOL = 0.25         # A, the OPA548's current-limit tolerance (datasheet max)
TRIP = 1.25             # A, the firmware's overcurrent trip (docs/rig-protocol.md)

ROWS = []               # (group, case, quantity, value, unit, limit text, ok)
FAILURES = []


def row(group, case, quantity, value, unit, limit, ok):
    ROWS.append((group, case, quantity, value, unit, limit, ok))
    if not ok:
        FAILURES.append(f"{group} / {case}: {quantity} = {fmt(value, unit)} (limit {limit})")


def fmt(v, unit):
    if v is None:
        return "missing"
    if unit == "ms":
        return f"{v * 1e3:.2f} ms"
    if unit == "mV":
        return f"{v * 1e3:.1f} mV"
    if unit == "V":
        return f"{v:.4f} V"
    if unit == "A":
        return f"{v:.3f} A"
    if unit == "A2s":
        return f"{v:.4f} A^2 s"
    return f"{v:.4g} {unit}".strip()


# ----------------------------------------------------------------- running ngspice

MEAS_RE = re.compile(r"^\s*([a-z_][a-z0-9_]*)\s+=\s+([-+0-9.eE]+)", re.M)
OP_RE = re.compile(r"^v\(o_(\d+)\)\s+=\s+([-+0-9.eE]+)", re.M)


def op_print(n):
    """An operating point, printing v(o_0) .. v(o_n-1) (read back as o0 .. on-1)."""
    return [".control", "op"] + [f"print v(o_{i})" for i in range(n)] + [".endc", ".end"]


def ngspice(name, text, keep):
    """Writes build/NAME.cir, runs it, returns {measure: value}."""
    os.makedirs(BUILD, exist_ok=True)
    path = os.path.join(BUILD, name + ".cir")
    with open(path, "w") as f:
        f.write(text)
    proc = subprocess.run(["ngspice", "-b", path], cwd=HERE, capture_output=True, text=True, timeout=120)
    out = proc.stdout + proc.stderr
    if keep:
        with open(os.path.join(BUILD, name + ".log"), "w") as f:
            f.write(out)
    if "No. of Data Rows" not in out or "Circuit not parsed" in out or "No circuit loaded" in out:
        sys.stderr.write(out[-3000:])
        raise SystemExit(f"ngspice failed on {path}")
    res = {f"o{m.group(1)}": float(m.group(2)) for m in OP_RE.finditer(out)}
    for m in MEAS_RE.finditer(out):
        try:
            res[m.group(1)] = float(m.group(2))
        except ValueError:
            pass
    return res


def run_all(jobs, keep):
    """Runs [(name, text)] two at a time (the machine's two cores); results in order."""
    with concurrent.futures.ThreadPoolExecutor(max_workers=JOBS) as ex:
        return list(ex.map(lambda j: ngspice(j[0], j[1], keep), jobs))


JOBS = 2


def deck(title, params, arm, analysis, meas, ic="", extra=""):
    lines = [f"* {title}", "* written by hardware/spice/cases.py; the board is board.cir", ".include board.cir"]
    params = dict(params)
    params.setdefault("rg_fb", RG_FB)
    for k, v in params.items():
        lines.append(f".param {k}={v}")
    lines += ["* the MCU's ARM pin", arm]
    if ic:
        lines.append(ic)
    if extra:
        lines.append(extra)
    lines.append(analysis)
    lines += meas
    lines.append(".end")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------- the ARM pin

def arm_pin(levels, drive):
    """The MCU's pin: `levels` [(t, volts)] is what it would drive, `drive` [(t, 0/1)] whether it
    drives (1) or is high-Z (0). Piecewise-constant; each change takes 1 us."""
    def pwl(points):
        out, last = [], None
        for t, v in points:
            if last is None:
                out.append((0.0, v))
            elif v != last:
                out.append((t, last))
                out.append((t + 1e-6, v))
            last = v
        return " ".join(f"{t:.9g} {v:g}" for t, v in out)
    return "\n".join([
        f"Varm arm_src 0 PWL({pwl(levels)})",
        f"Vdrv arm_ctl 0 PWL({pwl(drive)})",
        "Spin arm_src arm_drv arm_ctl 0 SWPIN",
        ".model SWPIN SW(VT=0.5 VH=0.01 RON=0.1 ROFF=1e12)",
    ])


def toggling(t0, t1, end_high):
    """Low until t0, then an edge every 1 ms (500 Hz); the last edge is the first at or
    after t1 that leaves the pin high (end_high) or low. Returns (levels, first, last)."""
    levels, t, v = [(0.0, 0)], t0, 0
    while True:
        v = 5 - v
        levels.append((t, v))
        if t >= t1 - 1e-9 and (v == 5) == end_high:
            return levels, t0, t
        t += 1e-3


# ----------------------------------------------------------------- case groups

DAC_SETTINGS = [("code 0", dict(code=0)), ("code 2048", dict(code=2048)),
                ("code 4095", dict(code=4095)), ("shutdown", dict(code=2048, dac_shdn=1))]


def disarmed(keep):
    """The stage must stay off: the MCU unpowered, in reset, ARM stuck high or low."""
    states = [
        # name, params, levels, drive
        ("MCU unpowered (5 V off, +-6 V on)", dict(v5=0), [(0, 0)], [(0, 0)]),
        ("MCU in reset (power-up, pin high-Z)", dict(ramp=1, t5on="0.5m"), [(0, 0)], [(0, 0)]),
        # the ATmega328P holds its pins high-Z for 65 ms after any reset (lfuse 0xFF: SUT 11)
        # (from high-Z, pulled up, to driven: a step up from the pull-up's ~2.5 V, or one falling edge)
        ("ARM stuck high (power-up, driven high from 70 ms)", dict(ramp=1, t5on="0.5m"), [(0, 5)], [(0, 0), (70e-3, 1)]),
        ("ARM stuck low (power-up, driven low from 70 ms: one edge)", dict(ramp=1, t5on="0.5m"), [(0, 0)], [(0, 0), (70e-3, 1)]),
    ]
    meas = [".meas tran vs_max MAX v(v_strip)", ".meas tran vs_min MIN v(v_strip)",
            ".meas tran es_max MAX v(es_rel)", ".meas tran k1_max MAX v(k1_pos)",
            ".meas tran vo_max MAX v(vout_stage)", ".meas tran vo_min MIN v(vout_stage)"]
    jobs = []
    for si, (sname, sp, levels, drive) in enumerate(states):
        for di, (dname, dp) in enumerate(DAC_SETTINGS):
            p = dict(sp)
            p.update(dp)
            # the strip left charged to 3 V: K1's NC contacts hold its terminals together
            jobs.append((f"disarmed_{si}_{di}", deck(f"disarmed: {sname}, DAC {dname}", p, arm_pin(levels, drive),
                                                     ".tran 50u 90m", meas, ic=".ic v(xstrip.c)=3")))
    results = iter(run_all(jobs, keep))
    for si, (sname, sp, levels, drive) in enumerate(states):
        es_max, k1_max = -9.0, -9.0
        for di, (dname, dp) in enumerate(DAC_SETTINGS):
            r = next(results)
            vs = max(abs(r.get("vs_max", 1)), abs(r.get("vs_min", 1)))
            row("disarmed", f"{sname}, DAC {dname}", "max |V_strip| (strip charged to 3 V)", vs, "mV", "< 50 mV", vs < 0.050)
            es_max, k1_max = max(es_max, r.get("es_max", 9)), max(k1_max, r.get("k1_max", 9))
        row("disarmed", f"{sname}, any DAC setting", "max E/S above V-", es_max, "V", "< 0.8 V (OPA548 disabled)", es_max < 0.8)
        row("disarmed", f"{sname}, any DAC setting", "max K1 armature travel", k1_max, "", "< 0.95 (NO never closes)", k1_max < 0.95)


def sensitivity(keep):
    """Worst case of |V_out| over the tolerances: each tolerance's sign from a one-at-a-time
    run, then the vertex of those signs. Returns {(code, set): (value, params)}."""
    sets = {
        "ref +-0.2 %, R +-0.1 %": dict(ref3_err=0.002, r1e=0.001, r2e=0.001, r3e=0.001, r4e=0.001, rmte=0.001, rmbe=0.001),
        "+ OPA548 VOS +-10 mV, IOS +-50 nA, IB 500 nA, DAC gain +-1 %":
            dict(ref3_err=0.002, r1e=0.001, r2e=0.001, r3e=0.001, r4e=0.001, rmte=0.001, rmbe=0.001,
                 vos548=0.010, ios548=50e-9, dac_gerr=0.01),
        "lab 15..35 C: ref +-0.25 %, R +-0.125 %, + OPA548 and DAC as above":
            dict(ref3_err=0.0025, r1e=0.00125, r2e=0.00125, r3e=0.00125, r4e=0.00125, rmte=0.00125, rmbe=0.00125,
                 vos548=0.010, ios548=50e-9, dac_gerr=0.01),
    }
    names = sorted({k for s in sets.values() for k in s})
    # pass 1: nominal and each tolerance at + its extreme (the largest of the sets), both codes
    inst, lines = [], []
    step = {k: max(s.get(k, 0) for s in sets.values()) for k in names}
    for code in (0, 4095):
        for k in [None] + names:
            inst.append((code, k))
    for i, (code, k) in enumerate(inst):
        extra = f" {k}={step[k]:g}" if k else ""
        lines.append(f"XC{i} v5 p6v n6v 0 p3_{i} vd_{i} vm_{i} o_{i} STAGE params: code={code} ib548=500n rg_fb={RG_FB}{extra}")
        lines.append(f"RL{i} o_{i} 0 22")
    text = "\n".join(["* sensitivity of V_out to each tolerance (stage enabled, 22 Ohm load)", ".include blocks.lib",
                      "Vv5 v5 0 5", "Vp6 p6v 0 6.04", "Vn6 n6v 0 -6.04"] + lines + op_print(len(inst))) + "\n"
    r = ngspice("sensitivity", text, keep)
    base = {code: r[f"o{inst.index((code, None))}"] for code in (0, 4095)}
    sign = {}
    for code in (0, 4095):
        want = 1 if code == 4095 else -1   # push V_out away from 0
        for k in names:
            d = r[f"o{inst.index((code, k))}"] - base[code]
            sign[(code, k)] = (1 if d * want > 0 else -1) if abs(d) > 1e-9 else 1
    # pass 2: the worst vertex of each set, and its neighbours (each sign flipped: a check
    # that the vertex is a local maximum of |V_out|)
    inst2, lines = [], []
    for sname, s in sets.items():
        for code in (0, 4095):
            vert = {k: sign[(code, k)] * v for k, v in s.items()}
            inst2.append((sname, code, None, vert))
            if sname.startswith("+ OPA548"):
                # the same vertex with the gain of the first contract (G = 1.98): for the record
                gv = dict(vert)
                gv["rg_fb"] = f"{19.8e3 * RATING / 3.0:.4g}"
                inst2.append((sname, code, "G=1.98", gv))
            for k in s:
                nb = dict(vert)
                nb[k] = -nb[k]
                inst2.append((sname, code, k, nb))
    for i, (_, code, _, p) in enumerate(inst2):
        p = dict(p)
        p.setdefault("rg_fb", RG_FB)
        ps = " ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in p.items())
        lines.append(f"XC{i} v5 p6v n6v 0 p3_{i} vd_{i} vm_{i} o_{i} STAGE params: code={code} ib548=500n {ps}")
        lines.append(f"RL{i} o_{i} 0 22")
    text = "\n".join(["* the worst vertices and their neighbours", ".include blocks.lib",
                      "Vv5 v5 0 5", "Vp6 p6v 0 6.04", "Vn6 n6v 0 -6.04"] + lines + op_print(len(inst2))) + "\n"
    r2 = ngspice("vertices", text, keep)
    worst = {}
    for i, (sname, code, k, p) in enumerate(inst2):
        if k is None:
            v = abs(r2[f"o{i}"])
            nbs = [abs(r2[f"o{j}"]) for j, x in enumerate(inst2)
                   if x[0] == sname and x[1] == code and x[2] not in (None, "G=1.98")]
            worst[(code, sname)] = (v, p, max(nbs) <= v + 1e-4)   # 0.1 mV: solver noise where a part has no effect
        elif k == "G=1.98":
            worst[(code, f"G = {1.98 * RATING / 3:.3g} (the first contract), " + sname[2:])] = (abs(r2[f"o{i}"]), p, None)
    return worst, base


def armed(keep):
    """ARM toggling at 500 Hz: |V_out| <= the rating at the DAC's extremes and in shutdown,
    nominal and at the worst tolerance corners."""
    worst, base = sensitivity(keep)
    meas = [".meas tran vo_max MAX v(vout_stage) FROM=8m TO=22m", ".meas tran vo_min MIN v(vout_stage) FROM=8m TO=22m",
            ".meas tran vs_max MAX v(v_strip) FROM=8m TO=22m", ".meas tran vs_min MIN v(v_strip) FROM=8m TO=22m",
            ".meas tran k1_at FIND v(k1_pos) AT=8m", ".meas tran es_min MIN v(es_rel) FROM=8m TO=22m"]
    levels, _, _ = toggling(1e-3, 40e-3, True)
    arm = arm_pin(levels, [(0, 1)])
    runs = [("code 0", dict(code=0)), ("code 4095", dict(code=4095)), ("shutdown", dict(code=2048, dac_shdn=1)),
            ("code 2048 (0 V word)", dict(code=2048))]
    first = "ref +-0.2 %, R +-0.1 %"
    for code, label in ((0, "code 0"), (4095, "code 4095")):
        v, p, _ = worst[(code, first)]
        q = dict(code=code, ib548="500n")
        q.update(p)
        runs.append((f"{label}, worst corner ({first})", q))
    results = {}
    rs = run_all([(f"armed_{i}", deck(f"armed: {name}", p, arm, ".tran 20u 22m", meas, ic=".ic v(xstrip.c)=0"))
                  for i, (name, p) in enumerate(runs)], keep)
    for (name, p), r in zip(runs, rs):
        vo = max(abs(r.get("vo_max", 9)), abs(r.get("vo_min", 9)))
        results[name] = vo
        driving = r.get("k1_at", 0) > 0.95 and r.get("es_min", 0) > 2.4
        row("armed", name, "max |V_out|", vo, "V", f"<= {RATING:.3f} V, stage on", vo <= RATING and driving)
    for (code, sname), (v, p, local) in worst.items():
        if local is None:
            row("worst case (DC, 22 Ohm)", f"code {code}: {sname}", "|V_out| at the worst vertex", v, "V",
                "for the record: why G is 1.96 here", True)
            continue
        row("worst case (DC, 22 Ohm)", f"code {code}: {sname}", "|V_out| at the worst vertex", v, "V",
            f"<= {RATING:.3f} V (vertex a local max)", v <= RATING and local)
    return results, worst


def timing(keep):
    """ARM stops: the time from the last edge until |V_strip| < 50 mV (strip charged to 3 V and
    driven at full scale); the enable time (toggling starts -> E/S on and K1 closed)."""
    meas = [".meas tran t_es_on WHEN v(es_rel)=2.4 RISE=1", ".meas tran t_no WHEN v(k1_pos)=0.95 RISE=1",
            ".meas tran t_es_off WHEN v(es_rel)=0.8 FALL=LAST", ".meas tran t_no_open WHEN v(k1_pos)=0.95 FALL=LAST",
            ".meas tran t_nc WHEN v(k1_pos)=0.05 FALL=LAST", ".meas tran t_vs WHEN v(v_strip)=0.05 FALL=LAST",
            ".meas tran vs_end FIND v(v_strip) AT=39m", ".meas tran vs_drv FIND v(v_strip) AT=20m",
            ".meas tran es_hold MIN v(es_rel) FROM=6m TO=20.9m"]
    corners = [("nominal", {}), ("Q1/Q2 V_th 0.8 V, 5.25 V", dict(vth=0.8, v5=5.25)),
               ("Q1/Q2 V_th 1.5 V, 4.75 V", dict(vth=1.5, v5=4.75)),
               ("slow relay (operate 4 ms, release 4 ms)", dict(top="3.4m", trel="3.8m")),
               ("slow relay and V_th 0.8 V", dict(top="3.4m", trel="3.8m", vth=0.8, v5=5.25))]
    out, jobs, info = {}, [], []
    for ci, (cname, cp) in enumerate(corners):
        for end_high in (True, False):
            levels, first, last = toggling(1e-3, 21e-3, end_high)
            p = dict(code=4095)
            p.update(cp)
            name = f"{cname}, ARM stops {'high' if end_high else 'low'}"
            jobs.append((f"timing_{ci}_{int(end_high)}", deck(f"timing: {name}", p, arm_pin(levels, [(0, 1)]),
                                                              ".tran 20u 40m", meas, ic=".ic v(xstrip.c)=3")))
            info.append((cname, end_high, first, last, name))
    for (cname, end_high, first, last, name), r in zip(info, run_all(jobs, keep)):
            t_on = max(r.get("t_es_on", 1), r.get("t_no", 1)) - first
            t_es = r.get("t_es_off", 1) - last
            t_open = r.get("t_no_open", 1) - last
            t_vs = r.get("t_vs", 1) - last
            out[name] = (t_on, t_es, t_open, t_vs)
            row("timing", name, "on: toggling starts -> E/S on and K1 closed", t_on, "ms", "<= 8 ms", t_on <= 8e-3)
            if end_high:
                row("timing", name, "E/S while toggling (min, above V-)", r.get("es_hold"), "V", ">= 2.4 V (never drops out)",
                    r.get("es_hold", 0) >= 2.4)
            row("timing", name, "off: last edge -> E/S off (stage high-Z)", t_es, "ms",
                "before K1's NO opens", t_es < t_open)
            row("timing", name, "off: last edge -> |V_strip| < 50 mV", t_vs, "ms",
                # V_th 0.8 V: the hold that survives a missed tick at V_th 1.5 V is ~1.5x longer here
                "reported (datasheet-max relay)" if "slow" in cname else "<= 7 ms (typical relay, V_th 0.8 V)"
                if "0.8" in cname else "<= 5 ms (typical relay)",
                (t_vs <= (7e-3 if "0.8" in cname else 5e-3) or "slow" in cname) and abs(r.get("vs_end", 1)) < 0.05 and r.get("vs_drv", 0) > 0.7 * FS)
    return out


def toggling_gap(t0, t1, tgap, missed):
    """Like toggling(), but `missed` ticks from tgap on bring no edge (a 1 + missed ms gap)."""
    levels, t, v = [(0.0, 0)], t0, 0
    while t <= t1 + 1e-9:
        if not (tgap - 1e-9 <= t < tgap + missed * 1e-3 - 1e-9):
            v = 5 - v
            levels.append((t, v))
        t += 1e-3
    return levels


def missed(keep):
    """Late or missed ticks while driving full scale (code 0 and 4095): one missed edge (a
    2 ms gap) and two (3 ms): |V_strip| must stay <= the rating, and whether E/S or K1 dropped."""
    meas = [".meas tran vs_max MAX v(v_strip) FROM=6m TO=30m", ".meas tran vs_min MIN v(v_strip) FROM=6m TO=30m",
            ".meas tran vo_max MAX v(vout_stage) FROM=6m TO=30m", ".meas tran vo_min MIN v(vout_stage) FROM=6m TO=30m",
            ".meas tran es_min MIN v(es_rel) FROM=8m TO=30m", ".meas tran k1_min MIN v(k1_pos) FROM=8m TO=30m"]
    corners = [("nominal", {}), ("V_th 0.8 V, 5.25 V", dict(vth=0.8, v5=5.25)), ("V_th 1.5 V, 4.75 V", dict(vth=1.5, v5=4.75))]
    runs = []
    for n in (1, 2):
        for cname, cp in corners:
            for code in (0, 4095):
                p = dict(code=code)
                p.update(cp)
                runs.append((n, f"{n} missed tick{'s' if n > 1 else ''} ({n + 1} ms gap), {cname}, code {code}", p))
    jobs = [(f"missed_{i}", deck(f"missed: {name}", p, arm_pin(toggling_gap(1e-3, 30e-3, 15e-3, n), [(0, 1)]),
                                 ".tran 2u 30m", meas, ic=".ic v(xstrip.c)=0"))
            for i, (n, name, p) in enumerate(runs)]
    for (n, name, p), r in zip(runs, run_all(jobs, keep)):
        vs = max(abs(r.get("vs_max", 9)), abs(r.get("vs_min", 9)))
        es, k1 = r.get("es_min", 0), r.get("k1_min", 0)
        row("missed tick", name, "max |V_strip|", vs, "V", f"<= {RATING:.3f} V", vs <= RATING)
        dropped = ("E/S dropped" if es < 2.4 else "E/S held") + (", K1 opened" if k1 < 0.95 else ", K1 held")
        row("missed tick", name, "min E/S above V-; " + dropped, es, "V",
            ">= 2.4 V (no drop)" if n == 1 else "reported", es >= 2.4 and k1 >= 0.95 if n == 1 else True)


def current(keep):
    """The current limit: a 3 Ohm strip on a 0 -> full-scale step, and a short."""
    meas = [".meas tran i_pk MAX v(i_strip) FROM=8m TO=14m", ".meas tran ish_pk MAX v(i_shunt) FROM=8m TO=14m",
            ".meas tran i_avg AVG v(i_strip) FROM=8.2m TO=10.2m",
            ".meas tran q0 FIND v(i2t) AT=8m", ".meas tran q1 FIND v(i2t) AT=10m",
            ".meas tran k1_at FIND v(k1_pos) AT=7.9m"]
    levels, _, _ = toggling(1e-3, 20e-3, True)
    arm = arm_pin(levels, [(0, 1)])
    runs = [("3 Ohm + 20 mF strip, 0 -> full scale", dict(rs=3, rp="1e9"), "step"),
            ("short, I_LIM nominal", dict(rs="1m", rp="1m"), "short"),
            ("short, I_LIM -250 mA (datasheet min)", dict(rs="1m", rp="1m", ilim_err=-ILIM_TOL), "short_min"),
            ("short, I_LIM +250 mA (datasheet max)", dict(rs="1m", rp="1m", ilim_err=ILIM_TOL), "short_max")]
    res, jobs = {}, []
    for i, (name, p, kind) in enumerate(runs):
        q = dict(code=2048, code2=4095, tstep="8m")
        q.update(p)
        jobs.append((f"current_{i}", deck(f"current: {name}", q, arm, ".tran 5u 14m", meas, ic=".ic v(xstrip.c)=0")))
    for (name, p, kind), r in zip(runs, run_all(jobs, keep)):
        ipk, iavg, i2t = r.get("i_pk"), r.get("i_avg"), r.get("q1", 0) - r.get("q0", 0)
        res[kind] = (ipk, iavg, i2t)
        if kind == "step":
            want = FS / 3.27      # the strip's 3 Ohm + shunt, fuse, contacts
            # the strip's current (through R21, as CH0 sees it); C34's charging current is not in it
            ipk = r.get("ish_pk")
            row("current", name, "peak strip current (R21; no limit reached)", ipk, "A",
                f"{want:.2f} A +-10 %, < I_LIM min {ILIM_NOM - ILIM_TOL:.2f} A",
                abs(ipk - want) < 0.1 * want and ipk < ILIM_NOM - ILIM_TOL)
        else:
            lim = ILIM_NOM + (-ILIM_TOL if kind == "short_min" else ILIM_TOL if kind == "short_max" else 0)
            row("current", name, "current in the short (2 ms mean)", iavg, "A",
                f"{lim:.2f} A +-5 %, > trip {TRIP} A", abs(iavg - lim) < 0.05 * lim and iavg > TRIP)
            row("current", name, "fuse F1: i^2 t over the 2 ms trip time", i2t, "A2s",
                "< 0.1 A^2 s; I <= 1.5 x 1.6 A (IEC 60127-2 T: holds 1 h)", i2t < 0.1 and ipk <= 2.4)
    return res


def sense(keep):
    """CH0 (current) and CH1 (read-back) scales, two points each, and their range."""
    text = "\n".join([
        "* the sense channels alone, driven by ideal sources",
        ".include blocks.lib",
        "Vv5 v5 0 5", "Vp6 p6v 0 6.04", "Vn6 n6v 0 -6.04",
        "* the shunt (R21 0.1 Ohm) with a test current into strip- (1 A per volt of Vi)",
        "Vi vi 0 DC 0", "Gsh 0 sn vi 0 1", "R21 sn 0 0.1",
        "Vsp sp 0 DC 0", "Vdac vd 0 DC 1.5", "Vlas lz 0 DC 2.5",
        "XSENSE v5 p6v n6v sp sn vd lz ch0 ch1 ch2 ch3 p4 SENSE",
        ".control",
        "dc Vi -5 5 0.004",
        "meas dc ch0_p05 FIND v(ch0) AT=0.5", "meas dc ch0_m1 FIND v(ch0) AT=-1.0",
        "meas dc ch0_p2048 FIND v(ch0) AT=2.048", "meas dc ch0_m2048 FIND v(ch0) AT=-2.048",
        "meas dc ch0_max MAX v(ch0)", "meas dc ch0_min MIN v(ch0)",
        "dc Vsp -6 6 0.004",
        "meas dc ch1_p15 FIND v(ch1) AT=1.5", "meas dc ch1_m15 FIND v(ch1) AT=-1.5",
        "meas dc ch1_p4096 FIND v(ch1) AT=4.096", "meas dc ch1_m4096 FIND v(ch1) AT=-4.096",
        "meas dc ch1_max MAX v(ch1)", "meas dc ch1_min MIN v(ch1)",
        "dc Vlas -0.01 5.01 0.01",
        "meas dc ch2_0 FIND v(ch2) AT=0", "meas dc ch2_5 FIND v(ch2) AT=5",
        "dc Vdac -0.01 3.01 0.01",
        "meas dc ch3_1 FIND v(ch3) AT=1", "meas dc ch3_3 FIND v(ch3) AT=3",
        ".endc", ".end"]) + "\n"
    r = ngspice("sense", text, keep)
    chk = [("CH0 current", "V at +0.5 A", r.get("ch0_p05"), 2.048 + 0.5), ("CH0 current", "V at -1.0 A", r.get("ch0_m1"), 2.048 - 1.0),
           ("CH1 read-back", "V at +1.5 V", r.get("ch1_p15"), 2.048 + 0.75), ("CH1 read-back", "V at -1.5 V", r.get("ch1_m15"), 2.048 - 0.75),
           ("CH2 laser", "V at 5 V", r.get("ch2_5"), 0.8192 * 5), ("CH2 laser", "V at 0 V", r.get("ch2_0"), 0.0),
           ("CH3 dac_monitor", "V at V_dac 1 V", r.get("ch3_1"), 1.0), ("CH3 dac_monitor", "V at V_dac 3 V", r.get("ch3_3"), 3.0)]
    for ch, q, v, want in chk:
        row("sense", ch, q, v, "V", f"{want:.4f} V +- 2 mV", v is not None and abs(v - want) <= 0.002)
    for ch, lo, hi, q in [("CH0 current", "ch0_m2048", "ch0_p2048", "at -2.048 / +2.048 A"),
                          ("CH1 read-back", "ch1_m4096", "ch1_p4096", "at -4.096 / +4.096 V")]:
        a, b = r.get(lo), r.get(hi)
        row("sense", ch, f"V {q} (low end)", a, "V", "0 .. 4.096 V (+- 2 mV)", a is not None and -0.002 <= a <= 4.098)
        row("sense", ch, f"V {q} (high end)", b, "V", "0 .. 4.096 V (+- 2 mV)", b is not None and -0.002 <= b <= 4.098)
    for ch, k, q in [("CH0 current", "ch0", "-5 .. +5 A"), ("CH1 read-back", "ch1", "-6 .. +6 V")]:
        a, b = r.get(k + "_min"), r.get(k + "_max")
        row("sense", ch, f"clamped range over {q}", (a, b), "range", "within -0.6 .. 5.6 V (MCP3208 abs. max at VDD 5 V)",
            a is not None and b is not None and a > -0.6 and b < 5.6)
    return r


# ----------------------------------------------------------------- main

def table():
    w = [max(len(r[0]) for r in ROWS), max(len(r[1]) for r in ROWS), max(len(r[2]) for r in ROWS)]
    w = [min(x, 60) for x in w]
    print(f"{'group':<{w[0]}}  {'case':<{w[1]}}  {'quantity':<{w[2]}}  {'measured':>14}  limit")
    for g, c, q, v, u, lim, ok in ROWS:
        if u == "range":
            vs = f"{v[0]:.3f}..{v[1]:.3f} V" if v[0] is not None else "missing"
        else:
            vs = fmt(v, u)
        print(f"{g:<{w[0]}}  {c:<{w[1]}}  {q:<{w[2]}}  {vs:>14}  {lim}  {'ok' if ok else 'FAIL'}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--keep", action="store_true", help="keep the decks' ngspice output in build/")
    ap.add_argument("--only", choices=["disarmed", "armed", "timing", "missed", "current", "sense"])
    a = ap.parse_args()
    t0 = time.time()
    print(f"rating {RATING * 1000:.0f} mV, R2 = R4 = {RG_FB} (G = {G:.4g}, full scale {FS * 1000:.0f} mV)")
    groups = [("disarmed", disarmed), ("armed", armed), ("timing", timing), ("missed", missed), ("current", current), ("sense", sense)]
    for name, fn in groups:
        if a.only in (None, name):
            fn(a.keep)
    table()
    print(f"\n{len(ROWS)} checks in {time.time() - t0:.1f} s (ngspice decks in {os.path.relpath(BUILD)})")
    if FAILURES:
        print("\nFAILED:")
        for f in FAILURES:
            print("  " + f)
        print(f"{len(ROWS) - len([r for r in ROWS if not r[6]])} passed, {len([r for r in ROWS if not r[6]])} failed")
        return 1
    print(f"{len(ROWS)} passed, 0 failed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
