#!/usr/bin/env python3
"""How chaotic is each scenario? (MODEL.md §12)

For each scenario and mount, on one shared terrain file (seed 1, exported by
`simulate --export-terrain`, then replayed with `--terrain-file`):

A perturbation of size eps adds eps * u to every elevation of the profile,
with u uniform on [-1, 1] per grid point and track (Python's random, seeded
per member). A uniform lift would not do: Bekker travel is invariant under
lifting the whole road (the machine just rides eps lower), so it tests only
round-off.

1. Early-window agreement: the run against itself with the profile
   perturbed by EPS_FLOOR (1e-9 m). Normalised RMS difference
   rms(a - b) / rms(a) of the seat, pitch and roll histories per 5 s window.
   This is the floor any two faithful implementations can reach.
2. Perturbation ensemble: MEMBERS runs, member 0 on the shared profile and
   member k > 0 with it perturbed by 1e-6 m (seed k); the spread (sample sd / mean) of the weighted RMS
   over 5-55 s, from `roller-hil analyze --json DIR`.

Usage: python3 benches/chaos.py [--bin target/release/roller-hil]
       [--scenarios travel,compact-28] [--members 7] [--out benches/results/chaos.md]
Needs only the Python standard library.
"""

import argparse
import csv
import json
import math
import os
import random
import subprocess
import sys
import tempfile

SIGNALS = ["seat_accel_m_s2", "cab_pitch_accel_rad_s2", "cab_roll_accel_rad_s2"]
SHORT = ["seat", "pitch", "roll"]
MOUNTS = ["rubber", "hydraulic", "pneumatic"]
EPS_FLOOR = 1e-9
EPS_ENSEMBLE = 1e-6
WINDOWS = [(5, 10), (10, 15), (15, 20), (20, 25), (25, 35), (35, 55)]


def run(cmd):
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr}")
    return r.stdout


def perturbed(src, dst, eps, seed):
    """Copies a terrain CSV with eps * uniform(-1, 1) added to every elevation."""
    rng = random.Random(seed)
    with open(src) as f, open(dst, "w", newline="") as g:
        rows = csv.reader(f)
        w = csv.writer(g)
        w.writerow(next(rows))
        for s, left, right in rows:
            w.writerow([s, repr(float(left) + eps * rng.uniform(-1, 1)), repr(float(right) + eps * rng.uniform(-1, 1))])


def columns(path):
    with open(path) as f:
        r = csv.reader(f)
        head = next(r)
        idx = [head.index(s) for s in ["t_s"] + SIGNALS]
        out = [[] for _ in idx]
        for row in r:
            for c, i in zip(out, idx):
                c.append(float(row[i]))
    return out


def nrms(a, b, t, lo, hi):
    num = den = 0.0
    for x, y, tt in zip(a, b, t):
        if lo <= tt < hi:
            num += (x - y) ** 2
            den += x * x
    return math.sqrt(num / den) if den > 0 else float("nan")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="target/release/roller-hil")
    ap.add_argument("--scenarios", default="travel,compact-28")
    ap.add_argument("--members", type=int, default=7)
    ap.add_argument("--out", default="benches/results/chaos.md")
    a = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="chaos-")
    md = ["# Chaos in the ride model (benches/chaos.py)", ""]
    md.append(f"One terrain file (seed 1) per scenario. Per window: normalised RMS difference rms(a - b)/rms(a) between the run "
              f"and the run on the profile perturbed by {EPS_FLOOR:g} m (uniform noise per grid point). a_w spread: sample sd / mean "
              f"of the weighted RMS over 5-55 s of {a.members} runs, {a.members - 1} of them perturbed by {EPS_ENSEMBLE:g} m. "
              "Hop ticks: drum halves 1 and 2 out of 55000 (unperturbed run).")
    md.append("")
    head = "| scenario | mount | signal | " + " | ".join(f"{lo}-{hi} s" for lo, hi in WINDOWS) + " | a_w spread | hop ticks |"
    md += [head, "|" + "---|" * (len(WINDOWS) + 5)]
    for sc in a.scenarios.split(","):
        terrain = os.path.join(tmp, f"{sc}-terrain.csv")
        run([a.bin, "simulate", "--quiet", "--scenario", sc, "--seed", "1", "--duration", "1", "--export-terrain", terrain, "--out", os.devnull])
        for mount in MOUNTS:
            runs = []
            ens = os.path.join(tmp, f"{sc}-{mount}")
            os.makedirs(ens, exist_ok=True)
            hops = []
            for k in range(a.members):
                tf = os.path.join(tmp, f"t-{k}.csv")
                perturbed(terrain, tf, EPS_ENSEMBLE if k else 0.0, k)
                out = os.path.join(ens, f"member{k}.csv")
                err = subprocess.run([a.bin, "simulate", "--scenario", sc, "--mount", mount, "--terrain-file", tf, "--terrain-wrap", "--out", out],
                                     capture_output=True, text=True)
                if err.returncode != 0:
                    sys.exit(err.stderr)
                if k == 0:
                    hops = err.stderr.strip().rsplit("drum-hop ticks", 1)[-1].strip()
            base = columns(os.path.join(ens, "member0.csv"))
            tf = os.path.join(tmp, "t-floor.csv")
            perturbed(terrain, tf, EPS_FLOOR, 1000)
            floor_csv = os.path.join(tmp, "floor.csv")
            run([a.bin, "simulate", "--quiet", "--scenario", sc, "--mount", mount, "--terrain-file", tf, "--terrain-wrap", "--out", floor_csv])
            other = columns(floor_csv)
            stats = json.loads(run([a.bin, "analyze", "--json", ens]))
            for i, (sig, short) in enumerate(zip(SIGNALS, SHORT)):
                cells = [f"{nrms(base[i + 1], other[i + 1], base[0], lo, hi):.1e}" for lo, hi in WINDOWS]
                aw = stats["signals"][sig]["weighted_rms"]
                spread = f"{100 * aw['sd'] / aw['mean']:.1f} %"
                md.append(f"| {sc} | {mount} | {short} | " + " | ".join(cells) + f" | {spread} | {hops if i == 0 else ''} |")
            print(f"{sc}/{mount} done", file=sys.stderr)
    md.append("")
    with open(a.out, "w") as f:
        f.write("\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()
