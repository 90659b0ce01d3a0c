#!/usr/bin/env bash
# Tick jitter of exohal's real-time runner against a plain C loop of absolute
# clock_nanosleep deadlines, on the same machine, in one run (alternating, so
# both see the same background). Prints the p50/p99/max wake-up lateness of
# each and the ratio of the p99s.
#
#   bench/realtime_jitter.sh [RATE_HZ=1000] [SECONDS=10] [ROUNDS=2]
set -euo pipefail
cd "$(dirname "$0")/.."
rate=${1:-1000}; seconds=${2:-10}; rounds=${3:-2}
cargo build --release --quiet
cc -O2 -o target/release/c_loop bench/c_loop.c
json=$(mktemp)
c_p99=(); x_p99=()
for round in $(seq "$rounds"); do
  read -r c50 c99 cmax < <(target/release/c_loop "$rate" "$seconds" fifo)
  rm -f "$json"
  target/release/exohal run --profile sim --realtime --set run.rate_hz="$rate" --duration "$seconds" --json "$json" >/dev/null
  read -r x50 x99 xmax misses < <(python3 -c "import json,sys; w=json.load(open(sys.argv[1]))['wall']; print(w['jitter_p50_us'], w['jitter_p99_us'], w['jitter_max_us'], w['deadline_misses'])" "$json")
  printf 'round %d at %s Hz: C loop p50 %6.1f  p99 %7.1f  max %7.1f us | exohal p50 %6.1f  p99 %7.1f  max %7.1f us, %s deadline misses\n' \
    "$round" "$rate" "$c50" "$c99" "$cmax" "$x50" "$x99" "$xmax" "$misses"
  c_p99+=("$c99"); x_p99+=("$x99")
done
python3 - "${c_p99[*]}" "${x_p99[*]}" <<'PY'
import sys, statistics
c = [float(v) for v in sys.argv[1].split()]
x = [float(v) for v in sys.argv[2].split()]
print(f"median p99: C loop {statistics.median(c):.1f} us, exohal {statistics.median(x):.1f} us, ratio {statistics.median(x) / statistics.median(c):.2f} (target <= 1.5)")
PY
rm -f "$json"
