#!/usr/bin/env bash
# Wall time of `exohal eval` on a 7-minute recording (the paper's protocol,
# then standing, every frame rendered and recorded), median of N runs, with
# and without plots. Target: under 2 s. Also prints the recording's size and
# how long recording took (rendering and JPEG encoding included).
#
#   bench/eval.sh [RUNS=3]
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-3}
cargo build --release --quiet
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
start=$(date +%s.%N)
target/release/exohal run --profile sim --duration 420 --record "$dir/run.mcap" --json "$dir/run.json" >/dev/null
end=$(date +%s.%N)
python3 -c "
import json, os, sys
s = json.load(open(sys.argv[1]))
print(f'recording: {s[\"duration_s\"]:.0f} s of run, {os.path.getsize(sys.argv[2])/1e6:.0f} MB, {s[\"recording\"][\"frames\"]} frames, recorded in {float(sys.argv[4]) - float(sys.argv[3]):.1f} s wall (JPEG encoding {s[\"wall\"][\"recorder_jpeg_s\"]:.1f} s of it)')
" "$dir/run.json" "$dir/run.mcap" "$start" "$end"
for plots in "" "--plots $dir/plots"; do
  times=()
  for i in $(seq "$runs"); do
    t0=$(date +%s.%N)
    # shellcheck disable=SC2086
    target/release/exohal eval "$dir/run.mcap" $plots >/dev/null
    t1=$(date +%s.%N)
    times+=("$(python3 -c "print(float('$t1') - float('$t0'))")")
  done
  printf '%s\n' "${times[@]}" | python3 -c "
import sys, statistics
t = [float(l) for l in sys.stdin if l.strip()]
print(f'eval{\" with plots\" if sys.argv[1] else \"\"}: {statistics.median(t)*1e3:.0f} ms (median of {len(t)})')
" "$plots"
done
