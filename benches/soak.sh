#!/usr/bin/env bash
# benches/soak.sh MINUTES [OUT_DIR]: the closed loop for MINUTES, as a lab
# runs it: the bridge (`run`, shaker rig, MCAP, zenoh) and the rig emulator
# as two processes, the rig's frames as CAN over zenoh on loopback. Every
# 10 s it samples each process's RSS, open fds and threads, and the MCAP's
# size; the recording's own /loop/stats give overruns and drops over time.
#
# It passes when, after the first minute: the bridge's RSS grows by at most
# 1 MiB, its fds and threads stay flat, no record was dropped, overruns stay
# within the skip policy (under 1 % of ticks, the rig never faulted), and the
# MCAP opens in the PyPI reader with a summary that counts every tick.
# Writes soak.json and soak-rss.svg into OUT_DIR (default
# benches/results/soak-<MINUTES>min). SOAK_CI=1 (CI, beside a busy core)
# reports overruns without judging them. The recording splits into parts
# every 5 min (the launch default), which bounds the writer's chunk index;
# SOAK_PART_S=S sets the part length (CI uses short parts to check them).
set -euo pipefail
cd "$(dirname "$0")/.."
minutes=${1:?usage: benches/soak.sh MINUTES [OUT_DIR]}
out=${2:-benches/results/soak-${minutes}min}
mkdir -p "$out"
bin=target/release/roller-hil
[ -x "$bin" ] || cargo build --release --quiet
python3 -c "import mcap" 2>/dev/null || python3 -m pip install --quiet --disable-pip-version-check mcap
work=$(mktemp -d)
trap 'kill $emu $run 2>/dev/null || true; rm -rf "$work"' EXIT
port=$((42000 + RANDOM % 2000))
secs=$(python3 -c "print(int(float('$minutes') * 60))")

cat > "$work/soak.toml" <<TOML
[session]
scenario = "travel"
mount = "rubber"
seed = 1
duration = $secs

[loop]
rate_hz = 1000
overrun_policy = "skip"

[can]
interface = "zenoh:can0"
send = ["RIG_SETPOINT_1", "RIG_SETPOINT_2", "RIG_SETPOINT_3", "RIG_SETPOINT_4", "BRIDGE_STATUS"]

[zenoh]
mode = "peer"
listen = ["tcp/127.0.0.1:$port"]
rig_id = "soak"

[shaker_rig]
file = "$PWD/tests/data/shaker-vm.toml"
auto_start = true

[outputs]
status = "$work/status.json"
mcap = "$work/soak.mcap"
mcap_part_s = ${SOAK_PART_S:-300}
TOML

# The terrain repeats after the scenario's track; the loop runs on regardless.
"$bin" rig-emulator -q "$work/soak.toml" --duration $((secs + 30)) --status "$work/emulator.json" 2>"$work/emulator.log" &
emu=$!
"$bin" run -q "$work/soak.toml" 2>"$work/run.log" &
run=$!

sample() { # pid -> rss_kib fds threads
  local s=/proc/$1/status
  [ -r "$s" ] || { echo "- - -"; return; }
  echo "$(awk '/^VmRSS:/{print $2}' "$s") $(ls /proc/"$1"/fd 2>/dev/null | wc -l) $(awk '/^Threads:/{print $2}' "$s")"
}
: > "$work/samples.txt"
t0=$(date +%s)
while kill -0 $run 2>/dev/null; do
  now=$(( $(date +%s) - t0 ))
  size=$( (stat -c %s "$work"/soak*.mcap 2>/dev/null || true) | awk '{n += $1} END {printf "%d\n", n}')   # all parts
  echo "$now $(sample $run) $(sample $emu) $size" >> "$work/samples.txt"
  sleep 10
done
set +e
wait $run; run_rc=$?
kill -INT $emu 2>/dev/null; wait $emu
set -e
cp "$work/samples.txt" "$out/" 2>/dev/null || true   # the status document is inside soak.json

python3 - "$work" "$out" "$minutes" "$run_rc" <<'PY'
import json, sys
from mcap.reader import make_reader
work, out, minutes, run_rc = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4])
rows = []
for line in open(f"{work}/samples.txt"):
    f = line.split()
    if "-" in f[1:4]:
        continue
    rows.append({"t_s": int(f[0]), "bridge_rss_kib": int(f[1]), "bridge_fds": int(f[2]), "bridge_threads": int(f[3]),
                 "emulator_rss_kib": None if f[4] == "-" else int(f[4]), "mcap_bytes": int(float(f[7]))})
late = [r for r in rows if r["t_s"] >= 60] or rows[-1:]
status = json.load(open(f"{work}/status.json"))
# The recording's parts (soak.mcap, soak.001.mcap, ...), as the bridge
# listed them; each must open alone with its own summary.
import os
parts = [os.path.join(work, os.path.basename(p)) for p in status.get("mcap_parts") or ["soak.mcap"]]
topics, messages, chunks = {}, 0, 0
for part in parts:
    with open(part, "rb") as fh:
        summary = make_reader(fh).get_summary()
    for c, n in summary.statistics.channel_message_counts.items():
        t = summary.channels[c].topic
        topics[t] = topics.get(t, 0) + n
    messages += summary.statistics.message_count
    chunks += len(summary.chunk_indexes)
ticks = status.get("ticks") or status.get("loop", {}).get("ticks")
loop = status
overruns = loop.get("overruns", 0)
dropped = loop.get("dropped_records", 0)
rss_growth_kib = late[-1]["bridge_rss_kib"] - late[0]["bridge_rss_kib"]
checks = {
    "bridge RSS growth after the first minute <= 1 MiB": rss_growth_kib <= 1024,
    "bridge fds flat after the first minute": len({r["bridge_fds"] for r in late}) == 1,
    "bridge threads flat after the first minute": len({r["bridge_threads"] for r in late}) == 1,
    "no dropped records": dropped == 0 and status.get("recorder", {}).get("dropped", 0) == 0,
    "overruns under 1 % of ticks, rig never faulted": run_rc == 0 and ticks and overruns < 0.01 * ticks,
    "MCAP parts' summaries count every tick": ticks and topics.get("/seat/accel") == ticks,
}
# SOAK_CI=1 (CI beside a busy core): overruns are reported, not judged;
# the rig must still never fault.
# RSS is judged there for a gross leak only (4 MiB a minute): CI's 30 s
# parts each free and make a writer and its zstd context, which moves RSS
# by about 1 MB between two samples (+1156 KiB in one CI run), so two
# minutes cannot judge a 1 MiB bound.
if os.environ.get("SOAK_CI"):
    span_min = max((late[-1]["t_s"] - late[0]["t_s"]) / 60, 1 / 6)
    checks = {("rig never faulted (overruns reported only)" if k.startswith("overruns") else k):
              (run_rc == 0 if k.startswith("overruns") else v) for k, v in checks.items()}
    checks.pop("bridge RSS growth after the first minute <= 1 MiB")
    checks["bridge RSS growth under 4 MiB/min (CI)"] = rss_growth_kib <= 4096 * span_min
result = {
    "minutes": minutes, "samples": len(rows), "run_exit_code": run_rc, "ticks": ticks, "overruns": overruns,
    "dropped_records": dropped, "bridge_rss_kib_first_minute_end": late[0]["bridge_rss_kib"],
    "bridge_rss_kib_end": late[-1]["bridge_rss_kib"], "bridge_rss_growth_kib": rss_growth_kib,
    "bridge_fds": sorted({r["bridge_fds"] for r in late}), "bridge_threads": sorted({r["bridge_threads"] for r in late}),
    "emulator_rss_kib_range": [min(r["emulator_rss_kib"] or 0 for r in late), max(r["emulator_rss_kib"] or 0 for r in late)],
    "mcap_bytes": rows[-1]["mcap_bytes"] if rows else 0, "mcap_messages": messages,
    "mcap_seat_messages": topics.get("/seat/accel"), "mcap_chunks": chunks, "mcap_parts": len(parts),
    "status": status, "checks": checks, "pass": all(checks.values()),
    "series": rows,
}
json.dump(result, open(f"{out}/soak.json", "w"), indent=1)
# RSS over time, as a plain SVG polyline (no plotting package needed).
W, H, pad = 720, 300, 50
ts = [r["t_s"] for r in rows] or [0]
rs = [r["bridge_rss_kib"] / 1024 for r in rows] or [0]
lo, hi = min(rs), max(max(rs), min(rs) + 1)
x = lambda t: pad + (W - 2 * pad) * t / max(ts[-1], 1)
y = lambda v: H - pad - (H - 2 * pad) * (v - lo) / (hi - lo)
pts = " ".join(f"{x(t):.1f},{y(v):.1f}" for t, v in zip(ts, rs))
svg = f"""<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif" font-size="12">
<rect width="{W}" height="{H}" fill="white"/>
<text x="{W/2}" y="20" text-anchor="middle">bridge RSS over a {minutes:g}-min soak (MiB)</text>
<line x1="{pad}" y1="{H-pad}" x2="{W-pad}" y2="{H-pad}" stroke="black"/><line x1="{pad}" y1="{pad}" x2="{pad}" y2="{H-pad}" stroke="black"/>
<text x="{pad}" y="{H-pad+16}">0 s</text><text x="{W-pad}" y="{H-pad+16}" text-anchor="end">{ts[-1]} s</text>
<text x="{pad-4}" y="{y(lo)}" text-anchor="end">{lo:.1f}</text><text x="{pad-4}" y="{y(hi)}" text-anchor="end">{hi:.1f}</text>
<polyline fill="none" stroke="#1f77b4" stroke-width="1.5" points="{pts}"/>
</svg>"""
open(f"{out}/soak-rss.svg", "w").write(svg)
for k, v in checks.items():
    print(("PASS " if v else "FAIL ") + k)
print(json.dumps({k: result[k] for k in ["minutes", "ticks", "overruns", "dropped_records", "bridge_rss_growth_kib", "bridge_fds", "bridge_threads", "mcap_bytes", "mcap_messages", "mcap_chunks", "mcap_parts"]}))
sys.exit(0 if result["pass"] else 1)
PY
