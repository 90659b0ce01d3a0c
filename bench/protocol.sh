#!/usr/bin/env bash
# Wall time of the paper's whole protocol (about 5.5 minutes of walking) in
# virtual time with the stub classifier: `exohal run --profile sim`, release
# build, median of N runs. Target: under 5 s.
#
#   bench/protocol.sh [RUNS=5] [--render]   (--render: every frame rendered
#                                            at 400x400, as a pixel-reading
#                                            classifier would need)
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-5}
extra=()
[ "${2:-}" = "--render" ] && extra=(--set camera.render=true)
cargo build --release --quiet
json=$(mktemp)
times=()
for i in $(seq "$runs"); do
  rm -f "$json"
  target/release/exohal run --profile sim "${extra[@]}" --json "$json" >/dev/null
  times+=("$(python3 -c "import json,sys; w=json.load(open(sys.argv[1])); print(w['wall']['wall_time_s'], w['duration_s'], w['wall']['cpu_time_s'])" "$json")")
done
printf '%s\n' "${times[@]}" | python3 -c "
import sys, statistics
rows = [tuple(map(float, l.split())) for l in sys.stdin if l.strip()]
wall = statistics.median(r[0] for r in rows)
print(f'protocol: {rows[0][1]:.1f} s of walking in {wall*1e3:.1f} ms wall (median of {len(rows)}), {rows[0][1]/wall:.0f}x real time, CPU {statistics.median(r[2] for r in rows):.2f} s')
"
rm -f "$json"
