#!/usr/bin/env bash
# Runs one scenario with all three cab-mount types and writes one CSV each,
# plus the terrain profile they shared, into OUTDIR.
#   launch/study.sh [SCENARIO] [OUTDIR] [SEED]
set -euo pipefail
scenario=${1:-travel}
out=${2:-out/$scenario}
seed=${3:-1}
cd "$(dirname "$0")/.."
mkdir -p "$out"
cargo build --release --quiet
bin=target/release/roller-hil
for mount in rubber hydraulic pneumatic; do
  "$bin" simulate --scenario "$scenario" --mount "$mount" --seed "$seed" \
    --out "$out/$mount.csv" --export-terrain "$out/terrain.csv" &
done
wait
"$bin" modes --scenario "$scenario" --mount rubber
echo "wrote $out/{rubber,hydraulic,pneumatic}.csv and $out/terrain.csv"
