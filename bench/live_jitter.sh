#!/usr/bin/env bash
# The control loop's tick jitter while it is served live, in one run: real
# time at 100 Hz and at 1 kHz, each with the live server and no client,
# with Foxglove's JavaScript client (tests/live/watch.mjs) subscribed to
# every channel, camera included, and with that client stalled (it stops
# reading after a second: the server drops what it cannot send it);
# alternating, so all see the same background, ROUNDS times each. Prints
# each run's p50/p99/max lateness, deadline misses and what the server sent
# and dropped, then per rate the medians and the spread of p99 over the
# runs without a client (the noise the runs with one are compared to).
#
#   bench/live_jitter.sh [SECONDS=10] [ROUNDS=3]
#
# Needs Node.js and `npm ci` in tests/live. EXOHAL_BIN picks the binary
# (default target/release/exohal, built here).
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-10}; rounds=${2:-3}
if [ -z "${EXOHAL_BIN:-}" ]; then
  cargo build --release --quiet --bin exohal
  EXOHAL_BIN=target/release/exohal
fi
[ -d tests/live/node_modules ] || (cd tests/live && npm ci --no-audit --no-fund --loglevel=error)
results=$(mktemp)
trap 'rm -f "$results"' EXIT
one() { # rate, client (no, yes, stall), round
  local rate=$1 client=$2 round=$3 json err
  json=$(mktemp); err=$(mktemp)
  rm -f "$json"
  "$EXOHAL_BIN" run --profile sim --realtime --set run.rate_hz="$rate" --duration "$seconds" \
    --live 127.0.0.1:0 --json "$json" >/dev/null 2>"$err" &
  local run=$!
  local url=""
  for _ in $(seq 200); do
    url=$(grep -o 'ws://[0-9.:]*' "$err" | head -1 || true)
    [ -n "$url" ] && break
    sleep 0.05
  done
  local seen="-"
  if [ "$client" != no ]; then
    seen=$(cd tests/live && node watch.mjs "$url" "$((seconds - 1))" "$client")
  fi
  wait "$run"
  python3 - "$json" "$rate" "$client" "$round" "$seen" >>"$results" <<'PY'
import json, sys
path, rate, client, round_, seen = sys.argv[1:]
report = json.load(open(path))
w, live = report["wall"], report["live"]
print(json.dumps({"rate": int(rate), "client": client, "round": int(round_),
                  "p50": w["jitter_p50_us"], "p99": w["jitter_p99_us"], "max": w["jitter_max_us"],
                  "misses": w["deadline_misses"], "sent": live["messages"], "dropped": live["dropped"],
                  "clients": live["clients"], "seen": seen}))
PY
  rm -f "$json" "$err"
}
for rate in 100 1000; do
  for round in $(seq "$rounds"); do
    one "$rate" no "$round"
    one "$rate" yes "$round"
    one "$rate" stall "$round"
  done
done
python3 - "$results" <<'PY'
import json, statistics, sys
runs = [json.loads(l) for l in open(sys.argv[1])]
names = {"no": "no client", "yes": "client subscribed to everything", "stall": "that client, stalled"}
for r in runs:
    who = names[r["client"]]
    print(f'{r["rate"]:>5} Hz round {r["round"]}, {who:<32}: p50 {r["p50"]:6.1f}  p99 {r["p99"]:7.1f}  max {r["max"]:8.1f} us, '
          f'{r["misses"]} misses; live sent {r["sent"]}, dropped {r["dropped"]}, client saw {r["seen"]}')
print()
for rate in (100, 1000):
    of = lambda mode: [r for r in runs if r["rate"] == rate and r["client"] == mode]
    base = of("no")
    med = lambda rs, k: statistics.median(r[k] for r in rs)
    spread = max(r["p99"] for r in base) - min(r["p99"] for r in base)
    line = f'{rate:>5} Hz median: no client p50 {med(base, "p50"):.1f} p99 {med(base, "p99"):.1f} max {med(base, "max"):.1f} us'
    for mode in ("yes", "stall"):
        rs = of(mode)
        line += (f' | {names[mode]} p50 {med(rs, "p50"):.1f} p99 {med(rs, "p99"):.1f} max {med(rs, "max"):.1f} us'
                 f' (p99 {med(rs, "p99") - med(base, "p99"):+.1f}), dropped {med(rs, "dropped"):.0f}')
    print(line + f' | p99 spread without a client {spread:.1f} us')
PY
