#!/usr/bin/env python3
"""roller-hil against the independent NumPy peer, side by side (issue 13).

Both run travel / rubber on the same terrain file (seed 1) over the same
simulated span and write the same CSV columns. The figure is CPU seconds
(user + system of the child process, from getrusage), which a second busy
core disturbs less than wall time. roller-hil runs REPEATS times and its
fastest run counts; the peer runs once (it takes ~20 CPU-s per 15 s).
The agreement of the two seat histories over 5 s .. end is printed too, so
a fast but wrong run cannot pass for a speed-up.

Usage: python3 benches/peer_ratio.py [--bin target/release/roller-hil]
       [--duration 15] [--repeats 5] [--out benches/results/peer_ratio.json]
Needs numpy and scipy for the peer (pip install numpy scipy).
"""

import argparse
import csv
import json
import math
import os
import resource
import subprocess
import sys
import tempfile


def cpu_of(cmd):
    """Runs cmd; returns the CPU seconds its process used."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run(cmd, capture_output=True, text=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr}")
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def seat(path):
    with open(path) as f:
        rows = csv.reader(f)
        head = next(rows)
        t, s = head.index("t_s"), head.index("seat_accel_m_s2")
        return [(float(r[t]), float(r[s])) for r in rows]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="target/release/roller-hil")
    ap.add_argument("--duration", type=float, default=15.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default="benches/results/peer_ratio.json")
    a = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="peer-ratio-")
    terrain = os.path.join(tmp, "terrain.csv")
    d = str(a.duration)
    subprocess.run([a.bin, "simulate", "--quiet", "--scenario", "travel", "--seed", "1", "--duration", d,
                    "--export-terrain", terrain, "--out", os.devnull], check=True)
    ours_csv, peer_csv = os.path.join(tmp, "ours.csv"), os.path.join(tmp, "peer.csv")
    ours = min(cpu_of([a.bin, "simulate", "--quiet", "--scenario", "travel", "--mount", "rubber", "--duration", d,
                       "--terrain-file", terrain, "--out", ours_csv]) for _ in range(a.repeats))
    peer = cpu_of([sys.executable, "benches/peer/roller_peer.py", "--terrain-file", terrain, "--mount", "rubber",
                   "--duration", d, "--out", peer_csv])
    x, y = seat(ours_csv), seat(peer_csv)
    pairs = [(p[1], q[1]) for p, q in zip(x, y) if p[0] >= 5.0]
    nrms = math.sqrt(sum((p - q) ** 2 for p, q in pairs) / sum(q * q for _, q in pairs))
    doc = {
        "what": "travel/rubber on the seed-1 terrain file, simulate (CSV written) vs benches/peer/roller_peer.py",
        "simulated_s": a.duration,
        "roller_hil_cpu_s": ours,
        "roller_hil_repeats": a.repeats,
        "peer_cpu_s": peer,
        "ratio": peer / ours,
        "seat_nrms_difference_5s_to_end": nrms,
    }
    with open(a.out, "w") as f:
        json.dump(doc, f, indent=2)
        f.write("\n")
    print(f"roller-hil {ours:.3f} CPU-s, peer {peer:.2f} CPU-s for {a.duration:g} s simulated: "
          f"{peer / ours:.0f}x; seat histories agree to {nrms:.1e} (normalised RMS, 5 s .. end)")


if __name__ == "__main__":
    main()
