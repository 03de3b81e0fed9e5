#!/usr/bin/env python3
"""Instructions per tick of `roller-hil simulate`, counted by callgrind.

On this host the wall time of one tick moves by 10-40 % from hour to hour
(other guests share the cores), which hides a 2 % change. An instruction
count does not move: the same binary and inputs give the same count on
every run. It is not a time (a division or a cache miss counts as one), so
it judges changes to the same code, and `cargo bench --bench tick` stays
the measurement of speed.

For each scenario this runs `simulate` over DURATION seconds (travel /
rubber, compact-28 / rubber, seed 1) under `valgrind --tool=callgrind` and
splits the count between the model thread (`step_batches`: step_tick and
the hand-off) and the CSV thread (`write_batches`: the text), per tick.

Usage: python3 benches/instructions.py [--bin target/release/roller-hil]
       [--duration 5] [--out benches/results/instructions.json]
Needs valgrind (apt-get install valgrind) and a release build with debug
info (the release profile has `debug = 1`).
"""

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENARIOS = ["travel", "compact-28"]
# The two threads' entry points in src/cli/simulate.rs, in order of
# preference. A function the compiler inlined is not in the profile: where
# `step_batches` is inlined into its thread, the model thread is counted
# from `Simulator::step_tick`: the step without the hand-off, 0.3 % less
# on travel (26 913 instructions per tick at e4648ff against 26 997 from
# step_batches at 994901e, whose model and simulate code are the same).
PARTS = {"model_thread": ["step_batches", "step_tick"], "csv_thread": ["write_batches"]}


def inclusive_counts(profile):
    """{function name: inclusive instruction count} from callgrind_annotate."""
    text = subprocess.run(
        ["callgrind_annotate", "--inclusive=yes", "--threshold=100", profile],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    counts = {}
    for line in text.splitlines():
        m = re.match(r"\s*([\d,]+)\s+\([^)]*\)\s+(\S+)", line)
        if m:
            name = m.group(2).split(":")[-1]
            counts[name] = max(counts.get(name, 0), int(m.group(1).replace(",", "")))
    return counts


def measure(binary, scenario, duration_s, tmp):
    profile = os.path.join(tmp, f"{scenario}.callgrind")
    csv = os.path.join(tmp, f"{scenario}.csv")
    cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={profile}", binary, "simulate", "--quiet",
           "--scenario", scenario, "--duration", str(duration_s), "--out", csv]
    run = subprocess.run(cmd, capture_output=True, text=True)
    if run.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed:\n{run.stderr[-2000:]}")
    with open(csv, encoding="utf-8") as f:
        ticks = sum(1 for _ in f) - 1
    counts = inclusive_counts(profile)
    total = counts.get("PROGRAM", 0)
    row = {"scenario": scenario, "mount": "rubber", "duration_s": duration_s, "ticks": ticks}
    for key, names in PARTS.items():
        fn, match = next(((fn, m) for fn in names if (m := [v for k, v in counts.items() if k.endswith(fn)])), (None, []))
        if not match:
            sys.exit(f"none of {names} is in the profile of {scenario}: is the binary built with debug info?")
        row[f"{key}_instructions_per_tick"] = round(max(match) / ticks)
        row[f"{key}_counted_from"] = fn
    m = re.search(r"I\s+refs:\s+([\d,]+)", run.stderr)
    if m:
        total = int(m.group(1).replace(",", ""))
    row["process_instructions"] = total
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "roller-hil"))
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--out", default=os.path.join(ROOT, "benches", "results", "instructions.json"))
    args = ap.parse_args()
    # The commit of the checkout the binary was built in, not necessarily this one.
    where = os.path.dirname(os.path.abspath(args.bin))
    commit = subprocess.run(["git", "-C", where, "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for sc in SCENARIOS:
            row = measure(args.bin, sc, args.duration, tmp)
            print(f"{sc:>10} rubber: model thread {row['model_thread_instructions_per_tick']} instr/tick, "
                  f"CSV thread {row['csv_thread_instructions_per_tick']} instr/tick")
            rows.append(row)
    out = {"bench": "instructions", "tool": "valgrind --tool=callgrind", "commit": commit.stdout.strip(),
           "runs": rows}
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
