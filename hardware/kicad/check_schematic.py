#!/usr/bin/env python3
"""Checks the reference drive v2's schematic against itself, the BOM, the pin map and
the SPICE netlist. Standard library only; exits non-zero with a message per problem.

  1. the file: balanced s-expressions, (kicad_sch (version 20211123) ...), every
     symbol's lib_id present in lib_symbols, unique references, symbol_instances
     agreeing with the symbols (KiCad 6 reads the references from there);
  2. connectivity: nets from labels at pin ends (and wires, end points only); every
     pin is on a net or carries a no-connect flag, never both; no point carries two
     different labels; no net reaches only one pin (except the host link, below);
  3. hardware/bom.csv: the same references, each with the schematic's value, and
     qty = the number of references in the row;
  4. the pin map table of hardware/README.md: each Uno pin's net is the label on the
     Uno symbol's pin of that name (a "-" net: a no-connect flag), and every labelled
     pin of the Uno symbol is in the table;
  5. hardware/spice/blocks.lib and board.cir: each element that stands for a part of
     the schematic (R1, D9a/D9b -> D9, MQ1 -> Q1, XU9 -> U9, RF1 -> F1 ...) joins the
     same nets (two-terminal parts: the same set; subcircuits: a subset);
  6. the .kicad_sch and .kicad_sym are what gen_schematic.py writes (up to date).

    python3 hardware/kicad/check_schematic.py [--sch FILE] [--bom FILE] [--readme FILE] [--spice DIR]
"""

import argparse
import csv
import os
import re
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
HW = os.path.dirname(HERE)

ERRORS = []


def err(msg):
    ERRORS.append(msg)


# ---------------------------------------------------------------- s-expressions

def tokenize(text):
    """Yields (token, line): '(' , ')', atoms, and strings as ('"', value)."""
    i, n, line = 0, len(text), 1
    while i < n:
        c = text[i]
        if c == "\n":
            line += 1
            i += 1
        elif c in " \t\r":
            i += 1
        elif c in "()":
            yield c, line
            i += 1
        elif c == '"':
            j, buf = i + 1, []
            while j < n and text[j] != '"':
                if text[j] == "\\" and j + 1 < n:
                    buf.append(text[j + 1])
                    j += 2
                    continue
                if text[j] == "\n":
                    line += 1
                buf.append(text[j])
                j += 1
            if j >= n:
                raise ValueError(f"line {line}: unterminated string")
            yield ('"', "".join(buf)), line
            i = j + 1
        else:
            j = i
            while j < n and text[j] not in ' \t\r\n()"':
                j += 1
            yield text[i:j], line
            i = j


class Str(str):
    """A quoted string atom (so that (name "x") and (name x) can be told apart)."""


def parse(text):
    stack, root, depth_line = [[]], None, []
    for tok, line in tokenize(text):
        if tok == "(":
            stack.append([])
            depth_line.append(line)
        elif tok == ")":
            if len(stack) == 1:
                raise ValueError(f"line {line}: unbalanced ')'")
            done = stack.pop()
            depth_line.pop()
            stack[-1].append(done)
        elif isinstance(tok, tuple):
            stack[-1].append(Str(tok[1]))
        else:
            stack[-1].append(tok)
    if len(stack) != 1:
        raise ValueError(f"unbalanced '(': {len(stack) - 1} left open (the outermost opened on line {depth_line[0]})")
    top = stack[0]
    if len(top) != 1 or not isinstance(top[0], list):
        raise ValueError(f"expected one top-level expression, found {len(top)}")
    root = top[0]
    return root


def children(node, head):
    return [c for c in node if isinstance(c, list) and c and c[0] == head]


def child(node, head):
    c = children(node, head)
    return c[0] if c else None


def prop(node, name):
    for p in children(node, "property"):
        if len(p) > 2 and p[1] == name:
            return p[2]
    return None


def key(x, y):
    return (round(float(x) * 100), round(float(y) * 100))     # 0.01 mm


# ---------------------------------------------------------------- the schematic

def load_schematic(path):
    text = open(path, encoding="utf-8").read()
    try:
        root = parse(text)
    except ValueError as e:
        err(f"{path}: s-expressions: {e}")
        return None
    if root[0] != "kicad_sch":
        err(f"{path}: the top-level expression is ({root[0]} ...), not (kicad_sch ...)")
        return None
    ver = child(root, "version")
    if ver is None or ver[1] != "20211123":
        err(f"{path}: version {ver[1] if ver else 'missing'}, expected 20211123 (KiCad 6)")
    return root


def lib_pins(root):
    """{lib name: {unit: [(number, name, x, y)]}} (unit 0: common to all units)."""
    libs = {}
    ls = child(root, "lib_symbols")
    if ls is None:
        err("no lib_symbols section")
        return libs
    for sym in children(ls, "symbol"):
        name = sym[1]
        base = name.split(":", 1)[-1]
        units = {}
        for sub in children(sym, "symbol"):
            m = re.fullmatch(re.escape(base) + r"_(\d+)_(\d+)", sub[1])
            if not m:
                err(f"lib symbol {name}: unit {sub[1]} is not named {base}_<unit>_<style>")
                continue
            u = int(m.group(1))
            for p in children(sub, "pin"):
                at = child(p, "at")
                units.setdefault(u, []).append((child(p, "number")[1], child(p, "name")[1], float(at[1]), float(at[2])))
        libs[name] = units
    return libs


def place(x, y, at, mirror):
    """A library point (Y up) to the schematic (Y down) for a symbol at (X, Y, rotation)."""
    X, Y, rot = float(at[1]), float(at[2]), int(float(at[3])) if len(at) > 3 else 0
    if mirror == "x":
        y = -y
    elif mirror == "y":
        x = -x
    for _ in range((rot // 90) % 4):
        x, y = -y, x          # counter-clockwise on screen, as KiCad rotates
    return X + x, Y - y


def check_schematic(root):
    libs = lib_pins(root)
    symbols = []          # (ref, value, lib_id, unit, [(number, name, key)])
    refs_units = {}
    for s in children(root, "symbol"):
        lib_id = child(s, "lib_id")[1]
        ref, value = prop(s, "Reference"), prop(s, "Value")
        unit = int(child(s, "unit")[1]) if child(s, "unit") else 1
        if lib_id not in libs:
            err(f"{ref}: lib_id {lib_id} is not in lib_symbols")
            continue
        if (ref, unit) in refs_units:
            err(f"reference {ref} (unit {unit}) is used twice")
        refs_units[(ref, unit)] = s
        mir = child(s, "mirror")
        pins = []
        for u in (0, unit):
            for num, name, x, y in libs[lib_id].get(u, []):
                px, py = place(x, y, child(s, "at"), mir[1] if mir else None)
                pins.append((num, name, key(px, py)))
        symbols.append((ref, value, lib_id, unit, pins, child(s, "uuid")[1]))
    # symbol_instances: what KiCad 6 takes the references from
    inst = {}
    si = child(root, "symbol_instances")
    for p in (children(si, "path") if si else []):
        inst[p[1].strip("/").split("/")[-1]] = (child(p, "reference")[1], child(p, "value")[1])
    for ref, value, lib_id, unit, pins, u in symbols:
        if u not in inst:
            err(f"{ref}: no symbol_instances entry for its uuid {u}")
        elif inst[u] != (ref, value):
            err(f"{ref}: symbol_instances says {inst[u][0]} = {inst[u][1]}, the symbol says {ref} = {value}")

    # connectivity
    parent = {}

    def find(a):
        parent.setdefault(a, a)
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    def union(a, b):
        parent[find(a)] = find(b)

    for w in children(root, "wire"):
        pts = [key(xy[1], xy[2]) for xy in children(child(w, "pts"), "xy")]
        for a, b in zip(pts, pts[1:]):
            union(a, b)
    labels = {}
    for kind in ("label", "global_label", "hierarchical_label"):
        for lab in children(root, kind):
            at = child(lab, "at")
            labels.setdefault(key(at[1], at[2]), set()).add(lab[1])
    nocon = {key(child(n, "at")[1], child(n, "at")[2]) for n in children(root, "no_connect")}
    for k in list(labels) + list(nocon):
        find(k)
    for ref, value, lib_id, unit, pins, _ in symbols:
        for num, name, k in pins:
            find(k)
    group_names = {}
    for k, names in labels.items():
        group_names.setdefault(find(k), set()).update(names)
    for g, names in group_names.items():
        if len(names) > 1:
            err(f"labels {sorted(names)} are on one connection: a short")
    nets = {}             # net -> [(ref, pin)]
    pin_net = {}          # (ref, pin number) -> net or None
    named = {}            # group -> net name
    for g, names in group_names.items():
        named[g] = sorted(names)[0]
    anon = {}
    for ref, value, lib_id, unit, pins, _ in symbols:
        for num, name, k in pins:
            g = find(k)
            net = named.get(g)
            if net is None:
                anon.setdefault(g, []).append((ref, num))
            if k in nocon and net is not None:
                err(f"{ref} pin {num} ({name}) has a no-connect flag and the net {net}")
            pin_net[(ref, num)] = net
            if net is not None:
                nets.setdefault(net, []).append((ref, num))
    for g, members in anon.items():
        if len(members) == 1 and g not in {find(k) for k in nocon}:
            ref, num = members[0]
            err(f"{ref} pin {num} is connected to nothing (no label, no no-connect flag)")
        elif len(members) > 1:
            err(f"pins {members} are joined without a net label")
    return symbols, nets, pin_net


# ---------------------------------------------------------------- BOM

def check_bom(path, symbols):
    sch = {}
    for ref, value, *_ in symbols:
        sch[ref] = value
    bom = {}
    with open(path, newline="", encoding="utf-8") as f:
        rd = csv.DictReader(f)
        want = ["reference", "qty", "value", "tolerance", "package", "manufacturer", "part_number",
                "alternate_part_number", "function"]
        if rd.fieldnames != want:
            err(f"{path}: columns {rd.fieldnames}, expected {want}")
        for i, row in enumerate(rd, start=2):
            refs = row["reference"].split()
            if not refs:
                err(f"{path} line {i}: no reference")
            try:
                qty = int(row["qty"])
            except ValueError:
                qty = -1
            if qty != len(refs):
                err(f"{path} line {i}: qty {row['qty']} but {len(refs)} references ({row['reference']})")
            for col in ("value", "manufacturer", "part_number", "alternate_part_number", "function", "package"):
                if not row[col].strip():
                    err(f"{path} line {i} ({row['reference']}): empty {col}")
            for r in refs:
                if r in bom:
                    err(f"{path} line {i}: {r} is listed twice")
                bom[r] = row["value"]
    for r in sorted(set(sch) - set(bom)):
        err(f"{r} ({sch[r]}) is in the schematic but not in {os.path.basename(path)}")
    for r in sorted(set(bom) - set(sch)):
        err(f"{r} ({bom[r]}) is in {os.path.basename(path)} but not in the schematic")
    for r in sorted(set(bom) & set(sch)):
        if bom[r] != sch[r]:
            err(f"{r}: value {sch[r]!r} in the schematic, {bom[r]!r} in {os.path.basename(path)}")
    return len(bom)


# ---------------------------------------------------------------- pin map

def expand_pins(cell):
    """'D0' -> [D0]; 'A0..A5' -> [A0 .. A5]; 'D0 / D1' -> [D0, D1]."""
    out = []
    for part in re.split(r"\s*/\s*|\s*,\s*", cell.strip().strip("`")):
        m = re.fullmatch(r"([A-Z]+)(\d+)\s*\.\.\s*\1?(\d+)", part)
        if m:
            out += [f"{m.group(1)}{i}" for i in range(int(m.group(2)), int(m.group(3)) + 1)]
        elif part:
            out.append(part)
    return out


def read_pin_map(path):
    """The table under the heading that contains 'Pin map': [(uno pins, net or None)]."""
    lines = open(path, encoding="utf-8").read().splitlines()
    start = next((i for i, l in enumerate(lines) if l.startswith("#") and "pin map" in l.lower()), None)
    if start is None:
        err(f"{path}: no heading with 'Pin map'")
        return []
    rows, header = [], None
    for l in lines[start + 1:]:
        if l.startswith("#"):
            break
        if not l.strip().startswith("|"):
            if header is not None and rows:
                break
            continue
        cells = [c.strip() for c in l.strip().strip("|").split("|")]
        if header is None:
            header = [c.lower() for c in cells]
            continue
        if set(l.replace("|", "").strip()) <= set("-: "):
            continue
        rows.append(dict(zip(header, cells)))
    if header is None or "uno pin" not in header or "net" not in header:
        err(f"{path}: the pin map table needs 'Uno pin' and 'net' columns (found {header})")
        return []
    out = []
    for r in rows:
        net = r["net"].strip().strip("`")
        out.append((expand_pins(r["uno pin"]), None if net in ("", "-", "—", "–") else net, r))
    return out


def check_pin_map(path, symbols, pin_net):
    uno = [s for s in symbols if "Arduino_Uno" in s[2]]
    if len(uno) != 1:
        err(f"expected one Arduino Uno symbol (lib_id *Arduino_Uno*), found {len(uno)}")
        return 0
    ref, _, _, _, pins, _ = uno[0]
    by_name = {name: num for num, name, _ in pins}
    # GND1..GND3 answer to GND
    for name in list(by_name):
        m = re.fullmatch(r"(GND)\d", name)
        if m:
            by_name.setdefault("GND", by_name[name])
    table = read_pin_map(path)
    seen = set()
    for pins_, net, row in table:
        for p in pins_:
            nums = [n for nm, n in ((nm, n) for nm, n in by_name.items()) if nm == p or
                    (p == "GND" and re.fullmatch(r"GND\d", nm))]
            if not nums:
                err(f"pin map: the Uno symbol {ref} has no pin {p}")
                continue
            for n in set(nums):
                seen.add(n)
                got = pin_net.get((ref, n))
                if net is None and got is not None:
                    err(f"pin map: {p} is 'not connected' but {ref} pin {p} is on net {got}")
                elif net is not None and got != net:
                    err(f"pin map: {p} should be on net {net}, the schematic has {got or 'no label'} on {ref} pin {p}")
    for num, name, _ in pins:
        if pin_net.get((ref, num)) is not None and num not in seen:
            err(f"{ref} pin {name} is on net {pin_net[(ref, num)]} but not in the pin map of {os.path.basename(path)}")
    return len(table)


# ---------------------------------------------------------------- SPICE

ALIAS = {"0": "GND", "V5": "+5V", "P6V": "+6V", "N6V": "-6V", "P3V0": "+3V0", "P4V096": "+4V096",
         "ARM": "ARM_J", "ARM_DRV": "ARM"}


def spice_elements(paths, model_paths):
    """[(name, [nodes], kind, rest)] from the board's decks (the subcircuit names also from the
    models); kind 'x' for subcircuit instances."""
    subckts, lines = set(), []
    for p in model_paths:
        for l in open(p, encoding="utf-8"):
            t = l.split()
            if t and t[0].lower() == ".subckt":
                subckts.add(t[1].lower())
    for p in paths:
        raw = open(p, encoding="utf-8").read().splitlines()
        joined = []
        for l in raw:
            if l.startswith("+") and joined:
                joined[-1] += " " + l[1:]
            else:
                joined.append(l)
        lines += joined
    for l in lines:
        t = l.split()
        if t and t[0].lower() == ".subckt":
            subckts.add(t[1].lower())
    out = []
    for l in lines:
        t = l.split()
        if not t or t[0][0] in "*." or t[0][0].lower() not in "rcdlmxv":
            continue
        name, kind = t[0], t[0][0].lower()
        if kind in "rcdlv":
            out.append((name, t[1:3], kind, " ".join(t[3:])))
        elif kind == "m":
            out.append((name, t[1:4], kind, ""))
        else:
            nodes = []
            for tok in t[1:]:
                if tok.lower() in subckts or tok.lower().startswith("params:") or "=" in tok:
                    break
                nodes.append(tok)
            out.append((name, nodes, "x", ""))
    return out


def ref_of(name, refs):
    cands = [name, name[1:]]
    cands += [c[:-1] for c in cands if c and c[-1] in "abAB"]
    return next((c.upper() for c in cands if c.upper() in refs), None)


def check_spice(spice_dir, symbols, pin_net):
    paths = [os.path.join(spice_dir, f) for f in ("blocks.lib", "board.cir")]
    if not all(os.path.exists(p) for p in paths):
        err(f"{spice_dir}: blocks.lib and board.cir not found")
        return 0
    elems = spice_elements(paths, [os.path.join(spice_dir, "models.lib")])
    # zero-volt sources join their nodes (current probes)
    same = {}

    def canon(n):
        n = n.upper()
        while n in same:
            n = same[n]
        return ALIAS.get(n, n)

    for name, nodes, kind, rest in elems:
        if kind == "v" and re.fullmatch(r"(DC\s+)?0", rest.strip(), re.I):
            same[nodes[0].upper()] = nodes[1].upper()
    sch_nets = {}
    for (ref, num), net in pin_net.items():
        if net is not None:
            sch_nets.setdefault(ref, set()).add(net)
    refs = {s[0] for s in symbols}
    got = {}
    for name, nodes, kind, rest in elems:
        if kind == "v":
            continue
        ref = ref_of(name, refs)
        if ref is None:
            continue
        got.setdefault(ref, [set(), kind])
        got[ref][0].update(canon(n) for n in nodes)
    # a node that only one part's elements use is inside that part's model (a TVS's two halves)
    users = {}
    for name, nodes, kind, rest in elems:
        for n in nodes:
            users.setdefault(canon(n), set()).add(ref_of(name, refs) or name)
    for ref, (nets, kind) in sorted(got.items()):
        nets = {n for n in nets if users.get(n) != {ref}}
        have = sch_nets.get(ref, set())
        if kind in "rcdl" and nets != have:
            err(f"SPICE vs schematic: {ref} joins {sorted(nets)} in the decks, {sorted(have)} in the schematic")
        elif kind in "xm" and not nets <= have:
            err(f"SPICE vs schematic: {ref} joins {sorted(nets - have)} in the decks, which its schematic pins do not")
    return len(got)


# ---------------------------------------------------------------- main
# The firmware's pin defines and the net each must drive (firmware/src/main.c).
FIRMWARE_PINS = {
    "ADC_CS": "ADC_CS",
    "ADC_CLK": "ADC_CLK",
    "ADC_DIN": "ADC_DIN",
    "ADC_DOUT": "ADC_DOUT",
    "ARM_PIN": "ARM",
    "DAC_CS": "DAC_CS",
}
# The hardware SPI's pins (fixed by the ATmega328P) and their nets.
SPI_PINS = {"PB3": "DAC_SDI", "PB5": "DAC_SCK"}


def check_firmware_pins(main_c, readme):
    """The firmware's pins (its `#define NAME Pxn`) are the README pin map's ports for their nets."""
    if not os.path.exists(main_c):
        err(f"{main_c}: missing (the firmware whose pins the pin map must match)")
        return 0
    text = open(main_c, encoding="utf-8").read()
    port_of = {}
    for pins_, net, row in read_pin_map(readme):
        if net:
            port_of[net] = row.get("port", "").split()[0] if row.get("port") else ""
    want = dict(SPI_PINS)
    for name, net in FIRMWARE_PINS.items():
        m = re.search(r"#define\s+" + name + r"\s+(P[BCD][0-7])\b", text)
        if not m:
            err(f"{main_c}: no `#define {name} P..` (the firmware's pin for net {net})")
            continue
        want[m.group(1)] = net
    n = 0
    for port, net in sorted(want.items()):
        got = port_of.get(net)
        if got != port:
            err(f"net {net}: the firmware drives it on {port}, the pin map says {got or 'nothing'}")
        n += 1
    return n


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sch", default=os.path.join(HERE, "ipmc-drive.kicad_sch"))
    ap.add_argument("--bom", default=os.path.join(HW, "bom.csv"))
    ap.add_argument("--readme", default=os.path.join(HW, "README.md"))
    ap.add_argument("--spice", default=os.path.join(HW, "spice"))
    a = ap.parse_args()
    pro = os.path.splitext(a.sch)[0] + ".kicad_pro"
    if not os.path.exists(pro):
        err(f"{pro}: missing (KiCad 6 opens a schematic through its project)")
    root = load_schematic(a.sch)
    if root is None:
        for e in ERRORS:
            print("check_schematic: " + e, file=sys.stderr)
        return 1
    symbols, nets, pin_net = check_schematic(root)
    allowed_single = set()
    for pins_, net, row in read_pin_map(a.readme):
        if net and "host link" in row.get("signal", "").lower():
            allowed_single.add(net)
    for net, members in sorted(nets.items()):
        if len(members) == 1 and net not in allowed_single:
            err(f"net {net} reaches only {members[0][0]} pin {members[0][1]} (a misspelt label?)")
    n_bom = check_bom(a.bom, symbols)
    n_map = check_pin_map(a.readme, symbols, pin_net)
    n_sp = check_spice(a.spice, symbols, pin_net)
    n_fw = check_firmware_pins(os.path.join(HW, "..", "firmware", "src", "main.c"), a.readme)
    # 6. the files are what the generator writes from its netlist (not edited by hand, not stale)
    gen = os.path.join(os.path.dirname(os.path.abspath(a.sch)), "gen_schematic.py")
    if os.path.exists(gen):
        sys.path.insert(0, os.path.dirname(gen))
        import gen_schematic
        sch_text, lib_text = gen_schematic.build()
        for path, want in ((a.sch, sch_text), (os.path.splitext(a.sch)[0] + ".kicad_sym", lib_text)):
            have = open(path, encoding="utf-8").read() if os.path.exists(path) else None
            if have != want:
                err(f"{os.path.basename(path)} differs from what gen_schematic.py writes: run it (and commit both)")
    if ERRORS:
        for e in ERRORS:
            print("check_schematic: " + e, file=sys.stderr)
        print(f"check_schematic: {len(ERRORS)} problem(s)", file=sys.stderr)
        return 1
    print(f"check_schematic: ok: {os.path.relpath(a.sch)}: {len(symbols)} symbols, {len(nets)} nets; "
          f"{n_bom} BOM references; {n_map} pin-map rows; {n_sp} parts matched in the SPICE decks; "
          f"{n_fw} firmware pins match the pin map")
    return 0


if __name__ == "__main__":
    sys.exit(main())
