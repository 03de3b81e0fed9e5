#!/usr/bin/env bash
# Records the fixtures tests/fixtures.rs reads, with the tool itself:
#   tests/data/rig-session.mcap   a rig session (0.5 s running, 0.25 s fade-out), CAN over zenoh (bridge + rig emulator)
#   tests/data/rig-session.log    the bridge's candump -L log of the same session
#   tests/data/measured-floor.csv 2 s of cab-floor accelerations (t_s, floor1..4_accel_m_s2)
#   tests/data/tiny-run.mcap      20 ticks without a rig (the fuzz targets' MCAP seed)
# and their digests in tests/data/golden/fixtures.json. Run it only for a
# deliberate change of format or model, and say so in the commit: the tests
# exist so that last month's recordings keep reading.
set -euo pipefail
cd "$(dirname "$0")/.."
CARGO_PROFILE_RELEASE_DEBUG=0 cargo build --release --quiet   # as .ci/run builds
bin=target/release/roller-hil
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
port=$((41000 + RANDOM % 2000))

# The fixture launch plus its recorders (the launch file itself has none, so
# a replay of it writes nothing into tests/data).
sed -e "s|\"shaker-fixture.toml\"|\"$PWD/tests/data/shaker-fixture.toml\"|" \
    -e "s|\"../../dbc/roller_hil.dbc\"|\"$PWD/dbc/roller_hil.dbc\"|" \
    -e "s|^send = \\(.*\\)|send = \\1\ncandump_log = \"$tmp/rig-session.log\"|" \
    tests/data/rig-session.toml > "$tmp/launch.toml"
printf '\n[outputs]\nmcap = "%s/rig-session.mcap"\nstatus = "%s/status.json"\n' "$tmp" "$tmp" >> "$tmp/launch.toml"

# The emulator listens and the bridge connects, so the bridge finds the rig
# at once (a peer connecting to a port not yet open retries only after a second).
"$bin" rig-emulator -q "$tmp/launch.toml" --duration 6 --zenoh-listen "tcp/127.0.0.1:$port" --zenoh-connect "tcp/127.0.0.1:$((port + 1))" &
emu=$!
sleep 1.5   # the rig is up and beating before the bridge starts
"$bin" run -q "$tmp/launch.toml" --zenoh-connect "tcp/127.0.0.1:$port"
kill -INT "$emu" 2>/dev/null || true
wait "$emu" || true

# A 20-tick recording without a rig: the fuzz targets' MCAP seed.
printf '[session]\nscenario = "travel"\nmount = "rubber"\nseed = 1\nduration = 0.02\n[outputs]\nmcap = "%s/tiny-run.mcap"\n' "$tmp" > "$tmp/tiny.toml"
"$bin" run -q "$tmp/tiny.toml"
cp "$tmp/tiny-run.mcap" tests/data/

"$bin" simulate --duration 2 --mount hydraulic --seed 3 --out "$tmp/sim.csv"
python3 - "$tmp/sim.csv" tests/data/measured-floor.csv <<'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
cols = ["t_s"] + [f"floor{k}_accel_m_s2" for k in range(1, 5)]
with open(sys.argv[2], "w", newline="") as f:
    w = csv.writer(f, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([r[c] for c in cols])
PY
cp "$tmp/rig-session.mcap" "$tmp/rig-session.log" tests/data/
# Digests by independent readers: the PyPI mcap reader's message count per
# topic, the log's line count, the CSV's row count.
python3 - <<'PY'
import json
from mcap.reader import make_reader
topics = {}
for _, channel, _ in make_reader(open("tests/data/rig-session.mcap", "rb")).iter_messages():
    topics[channel.topic] = topics.get(channel.topic, 0) + 1
golden = {
    "rig-session.mcap": dict(sorted(topics.items())),
    "rig-session.log": sum(1 for _ in open("tests/data/rig-session.log")),
    "measured-floor.csv": sum(1 for _ in open("tests/data/measured-floor.csv")) - 1,
}
json.dump(golden, open("tests/data/golden/fixtures.json", "w"), indent=1)
print(json.dumps(golden))
PY
ls -l tests/data/rig-session.mcap tests/data/rig-session.log tests/data/measured-floor.csv
