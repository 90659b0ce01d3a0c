#!/usr/bin/env bash
# Peak resident memory and wall time of reading a recording back, against
# its length: `exohal replay --check`, `exohal eval` and a `replay`-profile
# run on recordings of 20 s, 5.5 min (the paper's protocol) and 60 min (the
# protocol walked eleven times), every frame rendered and recorded. The
# recordings are made once into DIR and kept for the next run (the 60 min
# one is about 1.4 GB and takes minutes to make).
#
#   bench/recording_memory.sh [DIR] [EXOHAL] [PEER_EXOHAL]
#
# EXOHAL defaults to target/release/exohal (built if missing); PEER_EXOHAL,
# if given, is measured on the same files in the same run (an older build,
# say) for comparison.
set -euo pipefail
cd "$(dirname "$0")/.."
dir=${1:-/tmp/exohal-recordings}
exohal=${2:-target/release/exohal}
peer=${3:-}
if [ "$exohal" = target/release/exohal ] && [ ! -x "$exohal" ]; then
  cargo build --release --quiet
fi
mkdir -p "$dir"

# The 60-minute course: the paper's path, eleven laps.
python3 - "$dir/long.toml" <<'PY'
import sys
text = open("profiles/sim.toml").read()
lap = [{"kind": "level", "length_m": 16.0}]
def flights(kind):
    out = []
    for flight in range(8):
        if flight:
            out.append({"kind": "level", "length_m": 1.5})
        out.append({"kind": kind, "steps": 11, "rise_m": 0.18, "tread_m": 0.26})
    return out
lap += flights("stairs-up") + [{"kind": "level", "length_m": 150.0}] + flights("stairs-down")
lap += [{"kind": "level", "length_m": 16.0}]
def item(s):
    return "{ " + ", ".join(f'{k} = {v!r}'.replace("'", '"') for k, v in s.items()) + " }"
segments = ",\n  ".join(item(s) for s in lap * 11)
text = text.replace('path = "paper"', f"segments = [\n  {segments},\n]")
open(sys.argv[1], "w").write(text)
PY

make() { # NAME PROFILE [ARGS...]
  local name=$1 profile=$2
  shift 2
  if [ ! -f "$dir/$name.mcap" ]; then
    echo "recording $name ..." >&2
    "$exohal" run --profile "$profile" "$@" --record "$dir/$name.mcap" >/dev/null
  fi
}
make 20s sim --duration 20
make 5.5min sim
make 60min "$dir/long.toml" --duration 3600

measure() { # BINARY LABEL FILE ARGS...
  python3 - "$@" <<'PY'
import os, subprocess, sys, time
binary, label, path, *args = sys.argv[1:]
argv = [binary] + [a.replace("FILE", path) for a in args]
t0 = time.monotonic()
child = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
_, status, usage = os.wait4(child.pid, 0)
wall = time.monotonic() - t0
size = os.path.getsize(path) / 1e6
ok = "" if os.waitstatus_to_exitcode(status) == 0 else "  (FAILED)"
print(f"| {label} | {os.path.basename(path)} ({size:.0f} MB) | {usage.ru_maxrss / 1024:.0f} MiB | {wall:.2f} s |{ok}")
PY
}

echo "| binary, command | recording | peak RSS | wall |"
echo "|---|---|---|---|"
for bin in "$exohal" $peer; do
  for name in 20s 5.5min 60min; do
    file="$dir/$name.mcap"
    measure "$bin" "$bin replay --check" "$file" replay FILE --check
    measure "$bin" "$bin eval" "$file" eval FILE
    measure "$bin" "$bin run --profile replay" "$file" run --profile replay --set "replay.file=FILE"
  done
done
