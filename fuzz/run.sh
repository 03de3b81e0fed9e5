#!/usr/bin/env bash
# fuzz/run.sh SECONDS [TARGET...]: runs every fuzz target (or the ones named)
# for SECONDS each and prints executions and crashes per target. Needs the
# nightly toolchain and cargo-fuzz (`cargo install cargo-fuzz`). JOBS=N runs
# N targets at a time (default 1). RUNS=N stops a target after N executions
# (SECONDS stays its cap): `RUNS=1000000 fuzz/run.sh 3600` is the campaign
# the issue asks for. Exit status 1 if any target crashed,
# hung, leaked or allocated past the limit; its input is kept under
# fuzz/artifacts/<target>/ and should become a regression test.
#
# Limits: -malloc_limit_mb=256 makes one oversized allocation (an unchecked
# length field) a failure, -rss_limit_mb=1024 and -timeout=10 catch growth
# and hangs. -max_len bounds inputs where whole files made runs slow (a
# 200 KB MCAP ran 50-300 times a second): mutations stay in the part of a
# file where parsing happens, and 16 KB still holds several chunks.
set -uo pipefail
cd "$(dirname "$0")"
secs=${1:?usage: fuzz/run.sh SECONDS [TARGET...]}
shift
targets=("$@")
[ ${#targets[@]} -gt 0 ] || mapfile -t targets < <(sed -n 's/^name = "\(.*\)"$/\1/p' Cargo.toml | grep -v '^roller-hil-fuzz$')
jobs=${JOBS:-1}

cargo +nightly fuzz build -O >build.log 2>&1 || { tail -n 40 build.log; echo "fuzz build failed" >&2; exit 1; }

# Seeds: the real files each parser reads, so the fuzzer starts from valid input.
seeds() {
  local d=seeds/$1
  rm -rf "$d"; mkdir -p "$d"
  case $1 in
    dbc) cp ../dbc/*.dbc "$d/" ;;
    candump_line) head -c 4000 ../tests/data/rig-session.log > "$d/short.log" ;;
    mcap_*) cp ../tests/data/tiny-run.mcap "$d/"; head -c 16000 ../tests/data/rig-session.mcap > "$d/rig-cut.mcap"
            if python3 -c "import mcap" 2>/dev/null; then python3 small_mcap.py "$d"
            else echo "fuzz/run.sh: no PyPI mcap, so no small MCAP seeds for $1" >&2; fi ;;
    csv_record) head -n 50 ../tests/data/measured-floor.csv > "$d/floor.csv" ;;
    terrain_csv) printf 'x_m,z_left_m,z_right_m\n0,0,0\n0.1,0.001,-0.002\n0.2,0.003,0.001\n' > "$d/road.csv" ;;
    crg) printf '$CT\nroad\n$\n$ROAD_CRG\nreference_line_start_u = 0\nreference_line_end_u = 1\nreference_line_increment = 0.5\nlong_section_v_right = -1\nlong_section_v_left = 1\nlong_section_v_increment = 1\n$\n$KD_Definition\n#:LRFI\nD:reference line u,m\nD:long section 1,m\nD:long section 2,m\nD:long section 3,m\n$\n0 0 0 0\n0.5 0.01 0.02 0.01\n1 0 0 0\n' > "$d/road.crg" ;;
    toml_launch) cp ../launch/*.toml "$d/" ;;
    toml_rig) cp ../rig/xs120.toml "$d/" ;;
    toml_scenario) cp ../rig/scenarios/*.toml "$d/" ;;
    toml_terrain) cp ../rig/terrain.toml "$d/" ;;
    toml_shaker) cp ../rig/shaker-*.toml ../tests/data/shaker-*.toml "$d/" ;;
    toml_other) cp ../launch/paper-calibration*.toml ../rig/paper_results.toml "$d/"; ls ../rig/*tolerances*.toml >/dev/null 2>&1 && cp ../rig/*tolerances*.toml "$d/" ;;
    zenoh_payload) printf '{"seq":1,"t_s":0.001,"value":-1.5}' > "$d/json"; printf 'arm' > "$d/cmd"; printf '{"command":"start"}' > "$d/cmd.json" ;;
    *) printf '\0' > "$d/empty" ;;
  esac
}

# Inputs at most this long, per target (libFuzzer's default is the largest seed).
max_len() {
  case $1 in
    mcap_*) echo 16384 ;;
    dbc|toml_*|crg|csv_record|terrain_csv) echo 8192 ;;
    *) echo 4096 ;;
  esac
}

one() {
  local t=$1
  seeds "$t"
  mkdir -p "corpus/$t" "artifacts/$t"
  touch "logs/$t.start"   # crashes are the artifacts this run writes, not older ones
  cargo +nightly fuzz run -O "$t" "corpus/$t" "seeds/$t" -- \
    -max_total_time="$secs" ${RUNS:+-runs="$RUNS"} -max_len="$(max_len "$t")" \
    -timeout=10 -rss_limit_mb=1024 -malloc_limit_mb=256 \
    -print_final_stats=1 -close_fd_mask=3 >"logs/$t.log" 2>&1
  local rc=$?
  local execs
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "logs/$t.log" | tail -n 1)
  local crashes
  crashes=$(find "artifacts/$t" -type f -newer "logs/$t.start" | wc -l)
  printf '%-16s %12s executions  %s crash(es)%s\n' "$t" "${execs:-?}" "$crashes" "$([ $rc -ne 0 ] && echo "  (exit $rc: see fuzz/logs/$t.log)")"
  [ $rc -eq 0 ] && [ "$crashes" -eq 0 ]
}

mkdir -p logs
fail=0
running=0
for t in "${targets[@]}"; do
  one "$t" &
  running=$((running + 1))
  if [ $running -ge "$jobs" ]; then
    wait -n || fail=1
    running=$((running - 1))
  fi
done
while [ $running -gt 0 ]; do
  wait -n || fail=1
  running=$((running - 1))
done
exit $fail
