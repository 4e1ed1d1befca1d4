#!/usr/bin/env python3
"""Peer benchmark: a plain OpenCV full-frame Canny tip tracker on the crate's synthetic scenes.

Not used by the library or its tests; see benches/peers/README.md.

The peer is the kind of pipeline a lab would write with OpenCV, run on every
frame, on the full frame (no region of interest, no prediction), told only which
way the strip points (``outward`` in the scene's ``scene.json``: the unit vector
from the clamp toward the free end; without the file, hanging down, (0, 1)):

  plain (the headline):
    1. ``cv2.GaussianBlur(frame, (5, 5), 0)``
    2. ``cv2.Canny(blurred, 30, 90)`` on the full frame (integer-pixel edges)
    3. edge pixels within 2 px of the image border are dropped; each edge pixel is
       projected on the outward direction, and the most outward projection is
       the tip's (the free end is the strip's most outward edge; the clamp, behind
       it, needs no masking)
    4. tip = that projection along the outward direction, and across it the mean
       of the edge pixels within 2 px behind the most outward one (the "centre
       of the edge region", the paper's thickness correction). For a hanging
       strip this is: tip y = the lowest edge row, tip x = the mean x of the edge
       pixels in the 3 lowest edge rows. Blur kernel and thresholds are the same
       for every scene: a plain lab pipeline, not tuned per scene.

  subpixel (optional, what a careful user might add; labelled as such):
    only for a strip along an image axis (the frame is turned so the strip
    hangs, and inverted for a bright strip, inside the timed step);
    steps 1-3 as above for a coarse tip, then, on the blurred frame,
    an intensity-weighted centroid across the strip (weight = local background
    minus grey level, clipped at 0, in a +/-7 px window) on each of the rows 4
    to 12 above the coarse tip; a least-squares line x = a + b*y through those
    centroids is the centreline; the end is the half-contrast crossing of the
    grey level sampled (bilinear, 0.25 px steps) along that line, half-way
    between the strip's level 5-10 px inside the end and the background 4-8 px
    beyond it. Tip = the centreline point at the crossing.

Inputs: a scene written by ``ipmc render`` (``frames/frame_*.png``, 8-bit
grey, ``truth.csv``: frame,t_s,tip_x_px,tip_y_px,lateral_mm,occluded, and
``scene.json``, of which ``outward`` and ``polarity`` are read).
Pixel convention: the centre of column c is x = c, of row r is y = r.

Timing: all frames are decoded into memory first (decoding is not timed);
``cv2.setNumThreads(1)``; each frame's processing (blur, Canny and the tip
step, i.e. everything from the decoded array to (x, y)) is timed with
``time.perf_counter``; 3 passes over all frames (``--passes``), and the pass
with the lowest median is reported (its median and p95 ms/frame).

Accuracy: tip x / y RMS and max errors against truth.csv, on the frames the
truth marks as not occluded and where the tracker returned a tip.

``--ours CSV`` (repeatable) scores a tip CSV written by ``ipmc track``
(frame,t_s,tip_x_px,tip_y_px,displacement_mm,status; rows with status ``ok``)
against the same truth.csv, so one tool gives the side-by-side accuracy.

Usage:
  python3 benches/peers/tracking_peer.py [--scene DIR] [--variant plain|subpixel|both]
                                         [--ours tip.csv ...]
  stdout: one JSON object per line (one per variant, then one per --ours CSV);
  stderr: the human summary.
"""

from __future__ import annotations

import argparse
import csv
import glob
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

from peer_common import cpu_model

import cv2
import numpy as np

BLUR_KSIZE = (5, 5)
CANNY_LOW = 30
CANNY_HIGH = 90
BORDER_PX = 2
# Edge pixels within this far behind the most outward one make the tip's "edge region";
# for a hanging strip, the tip row and the 2 above it.
TIP_BAND_PX = 2.0

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
IPMC_BIN = os.path.join(REPO_ROOT, "target", "release", "ipmc")


# ---------------------------------------------------------------- trackers

HANGING = (0.0, 1.0)


def _coarse(frame: np.ndarray, outward=HANGING):
    """Blur + Canny + most-outward-edge tip. Returns (x, y, blurred) or None."""
    blurred = cv2.GaussianBlur(frame, BLUR_KSIZE, 0)
    edges = cv2.Canny(blurred, CANNY_LOW, CANNY_HIGH)
    h, w = edges.shape
    inner = edges[BORDER_PX:h - BORDER_PX, BORDER_PX:w - BORDER_PX]
    ys, xs = np.nonzero(inner)
    if xs.size == 0:
        return None
    xs = xs.astype(np.float64) + BORDER_PX
    ys = ys.astype(np.float64) + BORDER_PX
    ox, oy = outward
    nx, ny = -oy, ox                        # across the strip
    along = xs * ox + ys * oy
    tip_along = float(along.max())
    # 1e-6: a direction like (6e-17, 1) must pick whole rows.
    band = along >= tip_along - TIP_BAND_PX - 1e-6
    across = float((xs[band] * nx + ys[band] * ny).mean())
    return (tip_along * ox + across * nx, tip_along * oy + across * ny, blurred)


def track_plain(frame: np.ndarray, outward=HANGING, polarity="dark_strip"):
    r = _coarse(frame, outward)
    if r is None:
        return None
    return r[0], r[1]


def _bilinear(img: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    h, w = img.shape
    xs = np.clip(xs, 0.0, w - 1.001)
    ys = np.clip(ys, 0.0, h - 1.001)
    x0 = np.floor(xs).astype(np.intp)
    y0 = np.floor(ys).astype(np.intp)
    fx = xs - x0
    fy = ys - y0
    a = img[y0, x0]
    b = img[y0, x0 + 1]
    c = img[y0 + 1, x0]
    d = img[y0 + 1, x0 + 1]
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy


_HALF_WIN = 7
_ROW_OFFSETS = np.arange(4, 13)          # rows above the coarse tip for centroids
_S = np.arange(-12.0, 10.0 + 1e-9, 0.25)  # samples along the centreline


def _axis_turn(outward):
    """The quarter turn that makes a strip along an image axis hang down: a function from
    the frame to the turned frame, and one mapping a point back; None if the strip is not
    within 1 degree of an image axis."""
    ox, oy = outward
    tol = np.sin(np.radians(1.0))
    if abs(ox) < tol and oy > 0:
        return (lambda f: f), (lambda x, y, shape: (x, y))
    if abs(ox) < tol and oy < 0:
        return (lambda f: np.ascontiguousarray(f[::-1, ::-1]),
                lambda x, y, shape: (shape[1] - 1 - x, shape[0] - 1 - y))
    if abs(oy) < tol and ox > 0:
        return (lambda f: np.ascontiguousarray(f.T),
                lambda x, y, shape: (y, x))
    if abs(oy) < tol and ox < 0:
        return (lambda f: np.ascontiguousarray(f[:, ::-1].T),
                lambda x, y, shape: (shape[1] - 1 - y, x))
    return None


def track_subpixel(frame: np.ndarray, outward=HANGING, polarity="dark_strip"):
    turn = _axis_turn(outward)
    if turn is None:
        return None
    to_hanging, back = turn
    g = to_hanging(frame)
    if polarity == "bright_strip":
        g = 255 - g
    r = _subpixel_hanging(g)
    if r is None:
        return None
    return back(r[0], r[1], frame.shape)


def _subpixel_hanging(frame: np.ndarray):
    r = _coarse(frame)
    if r is None:
        return None
    x0, y0, blurred = r
    img = blurred.astype(np.float32)
    h, w = img.shape
    xc = int(round(x0))
    if xc - _HALF_WIN < 0 or xc + _HALF_WIN >= w:
        return x0, y0
    cy, cx = [], []
    x_guess = float(xc)
    for off in _ROW_OFFSETS:
        yr = int(y0) - int(off)
        if yr < 0:
            break
        lo = int(round(x_guess)) - _HALF_WIN
        hi = lo + 2 * _HALF_WIN + 1
        if lo < 0 or hi > w:
            break
        row = img[yr, lo:hi]
        bg = float(np.median(np.concatenate((row[:3], row[-3:]))))
        wts = np.clip(bg - row, 0.0, None)
        s = float(wts.sum())
        if s <= 0.0:
            continue
        xcen = lo + float((wts * np.arange(hi - lo)).sum()) / s
        cy.append(float(yr))
        cx.append(xcen)
        x_guess = xcen
    if len(cy) < 3:
        return x0, y0
    b, a = np.polyfit(np.asarray(cy), np.asarray(cx), 1)  # x = a + b*y
    norm = float(np.hypot(b, 1.0))
    dx, dy = b / norm, 1.0 / norm                          # unit, pointing down
    px, py = a + b * y0, y0
    prof = _bilinear(img, px + _S * dx, py + _S * dy)
    inside = prof[(_S >= -10.0) & (_S <= -5.0)].mean()
    beyond = prof[(_S >= 4.0) & (_S <= 8.0)].mean()
    half = 0.5 * (inside + beyond)
    # first crossing going outward from the inside window
    start = int(np.searchsorted(_S, -5.0))
    above = np.flatnonzero(prof[start:] >= half)
    if above.size == 0:
        return x0, y0
    k = start + int(above[0])
    if k == 0:
        return x0, y0
    v0, v1 = prof[k - 1], prof[k]
    t = 0.0 if v1 == v0 else (half - v0) / (v1 - v0)
    s_end = _S[k - 1] + t * (_S[k] - _S[k - 1])
    return float(px + s_end * dx), float(py + s_end * dy)


TRACKERS = {"plain": track_plain, "subpixel": track_subpixel}
DESCRIPTIONS = {
    "plain": "OpenCV plain: GaussianBlur 5x5 -> Canny 30/90 full frame -> "
             "most outward edge along scene.json's outward direction, across it the "
             "mean of the edge pixels within 2 px behind (hanging: lowest edge row, "
             "x = mean of edge x in the 3 lowest edge rows)",
    "subpixel": "OpenCV + sub-pixel (careful user; strips along an image axis): plain "
                "coarse tip -> weighted centroid across the strip on rows 4-12 behind "
                "-> line fit -> half-contrast crossing along the centreline",
}


def load_scene(scene: str):
    """(outward, polarity) from scene.json; hanging and dark without one."""
    path = os.path.join(scene, "scene.json")
    if not os.path.exists(path):
        return HANGING, "dark_strip"
    with open(path, encoding="utf-8") as f:
        d = json.load(f)
    ox, oy = (float(v) for v in d["outward"])
    norm = float(np.hypot(ox, oy))
    return (ox / norm, oy / norm), d.get("polarity", "dark_strip")


# ---------------------------------------------------------------- scoring

def load_truth(path: str) -> dict:
    truth = {}
    with open(path, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            truth[int(row["frame"])] = (
                float(row["tip_x_px"]), float(row["tip_y_px"]),
                row.get("occluded", "0").strip() not in ("0", "", "false"),
            )
    return truth


def score(tips: dict, truth: dict) -> dict:
    """tips: frame -> (x, y) for frames where a tip was found."""
    dx, dy = [], []
    eligible = [k for k, v in truth.items() if not v[2]]
    for k in eligible:
        if k in tips:
            tx, ty, _ = truth[k]
            dx.append(tips[k][0] - tx)
            dy.append(tips[k][1] - ty)
    dx = np.asarray(dx)
    dy = np.asarray(dy)
    n = int(dx.size)
    if n == 0:
        return {"frames": 0, "frames_truth": len(eligible), "frames_missing": len(eligible)}
    return {
        "frames": n,
        "frames_truth": len(eligible),
        "frames_missing": len(eligible) - n,
        "rms_x_px": float(np.sqrt(np.mean(dx ** 2))),
        "rms_y_px": float(np.sqrt(np.mean(dy ** 2))),
        "mean_x_px": float(dx.mean()),
        "mean_y_px": float(dy.mean()),
        "max_abs_x_px": float(np.max(np.abs(dx))),
        "max_abs_y_px": float(np.max(np.abs(dy))),
        "max_err_px": float(np.max(np.hypot(dx, dy))),
    }


def load_ours(path: str, truth: dict) -> dict:
    """Our CSV's `frame` is the index in the frame source (0, 1, 2, ... over the delivered
    frames); truth.csv numbers frames as the camera did (gaps at dropped frames). The k-th
    delivered frame is the k-th truth row."""
    numbers = sorted(truth)
    tips = {}
    with open(path, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            if row["status"].strip() == "ok":
                k = int(row["frame"])
                if k < len(numbers):
                    tips[numbers[k]] = (float(row["tip_x_px"]), float(row["tip_y_px"]))
    return tips


# ---------------------------------------------------------------- running

def render_scene(tmp: str) -> str:
    out = os.path.join(tmp, "scene")
    cmd = [IPMC_BIN, "render", "--out", out, "--seconds", "10"]
    print("rendering: " + " ".join(cmd), file=sys.stderr)
    subprocess.run(cmd, check=True, stdout=sys.stderr)
    return out


def load_frames(scene: str):
    paths = sorted(glob.glob(os.path.join(scene, "frames", "frame_*.png")))
    frames = []
    for p in paths:
        img = cv2.imread(p, cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise RuntimeError(f"cannot decode {p}")
        num = int(os.path.splitext(os.path.basename(p))[0].split("_")[-1])
        frames.append((num, np.ascontiguousarray(img)))
    return frames


def run_variant(fn, frames, passes: int, outward=HANGING, polarity="dark_strip"):
    best = None
    tips = {}
    for p in range(passes):
        times = []
        pass_tips = {}
        for num, img in frames:
            t0 = time.perf_counter()
            r = fn(img, outward, polarity)
            t1 = time.perf_counter()
            times.append((t1 - t0) * 1e3)
            if r is not None:
                pass_tips[num] = r
        med = statistics.median(times)
        p95 = float(np.percentile(times, 95))
        if p == 0:
            tips = pass_tips
        if best is None or med < best[0]:
            best = (med, p95, p)
    return tips, {"median_ms_per_frame": best[0], "p95_ms_per_frame": best[1],
                  "passes": passes, "best_pass": best[2]}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", help="scene directory written by `ipmc render` "
                   "(default: render a 10 s scene into a temporary directory)")
    p.add_argument("--variant", choices=("plain", "subpixel", "both"), default="both",
                   help="which OpenCV variant(s) to run (default both; plain is the headline)")
    p.add_argument("--passes", type=int, default=3,
                   help="timed passes over all frames; the best median is kept (default 3)")
    p.add_argument("--ours", action="append", default=[], metavar="CSV",
                   help="also score a tip CSV from `ipmc track` against truth.csv (repeatable)")
    p.add_argument("--no-opencv", action="store_true",
                   help="only score the --ours CSVs; do not run the OpenCV trackers")
    args = p.parse_args()

    tmp = None
    scene = args.scene
    if scene is None:
        if not os.path.exists(IPMC_BIN):
            print("error: no --scene given and target/release/ipmc not found; build it with\n"
                  "  cargo build --release -p ipmc-cli\n"
                  "or render a scene yourself:\n"
                  "  ./target/release/ipmc render --out /tmp/ipmc-peer-scene --seconds 10",
                  file=sys.stderr)
            return 2
        tmp = tempfile.mkdtemp(prefix="ipmc-peer-")
        scene = render_scene(tmp)

    try:
        truth = load_truth(os.path.join(scene, "truth.csv"))
        outward, polarity = load_scene(scene)
        common = {
            "outward": list(outward),
            "polarity": polarity,
            "scene": os.path.abspath(scene) if tmp is None else "(rendered: ipmc render --seconds 10)",
            "cpu_model": cpu_model(),
            "nproc": os.cpu_count(),
            "opencv_version": cv2.__version__,
            "numpy_version": np.__version__,
            "python_version": platform.python_version(),
        }
        print(f"CPU: {common['cpu_model']}, nproc {common['nproc']}; OpenCV "
              f"{cv2.__version__}, numpy {np.__version__}, Python "
              f"{platform.python_version()}; scene {scene}", file=sys.stderr)
        lines = [
            "",
            "| tracker | frames (missing) | RMS x px | RMS y px | max err px | median ms/frame | p95 ms/frame |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        out = []

        if not args.no_opencv:
            cv2.setNumThreads(1)
            frames = load_frames(scene)
            if not frames:
                print(f"error: no frames in {scene}/frames", file=sys.stderr)
                return 1
            variants = ["plain", "subpixel"] if args.variant == "both" else [args.variant]
            for v in variants:
                if v == "subpixel" and _axis_turn(outward) is None:
                    print("note: the subpixel variant only handles strips along an image "
                          "axis; skipped", file=sys.stderr)
                    continue
                tips, timing = run_variant(TRACKERS[v], frames, args.passes, outward, polarity)
                s = score(tips, truth)
                rec = {"peer": "opencv", "variant": v, "pipeline": DESCRIPTIONS[v],
                       "threads": cv2.getNumThreads(), **s, **timing, **common}
                out.append(rec)
                lines.append(
                    f"| OpenCV {v} | {s['frames']} ({s['frames_missing']}) | "
                    f"{s.get('rms_x_px', float('nan')):.3f} | {s.get('rms_y_px', float('nan')):.3f} | "
                    f"{s.get('max_err_px', float('nan')):.3f} | "
                    f"{timing['median_ms_per_frame']:.3f} | {timing['p95_ms_per_frame']:.3f} |")

        for path in args.ours:
            s = score(load_ours(path, truth), truth)
            rec = {"peer": "ipmc", "variant": os.path.basename(path), "csv": os.path.abspath(path),
                   **s, **common}
            out.append(rec)
            lines.append(
                f"| ipmc ({os.path.basename(path)}) | {s['frames']} ({s['frames_missing']}) | "
                f"{s.get('rms_x_px', float('nan')):.3f} | {s.get('rms_y_px', float('nan')):.3f} | "
                f"{s.get('max_err_px', float('nan')):.3f} | (see `ipmc track --json`) | |")

        print("\n".join(lines), file=sys.stderr)
        for rec in out:
            print(json.dumps(rec))
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
