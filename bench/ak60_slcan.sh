#!/usr/bin/env bash
# One legacy-MIT command and its reply over an slcan adapter, ours against
# python-can's slcan interface (the peer), both talking to an emulated
# AK60-6 behind an emulated LAWICEL adapter on a pseudo-terminal
# (`exohal emulate ak60 --mode mit` for the peer, the same server
# in-process for ours).
#
#   bench/ak60_slcan.sh [ROUNDS]
#
# Needs python3 with python-can and pyserial for the peer (EXOHAL_PYTHON
# picks another interpreter).
set -euo pipefail
cd "$(dirname "$0")/.."
rounds="${1:-1000}"
python="${EXOHAL_PYTHON:-python3}"

cargo build --release --quiet
echo "== exohal (SlcanLink, in-process emulated drive on a pseudo-terminal)"
EXOHAL_BENCH_ROUNDS="$rounds" cargo bench --quiet -p exohal-ak60 --bench slcan

echo "== python-can slcan interface on exohal emulate ak60 --mode mit"
out=$(mktemp)
./target/release/exohal emulate ak60 --id 1 --mode mit >"$out" 2>/dev/null &
emulator=$!
trap 'kill $emulator 2>/dev/null; rm -f "$out"' EXIT
for _ in $(seq 50); do [ -s "$out" ] && break; sleep 0.1; done
port=$(head -1 "$out")
enter=$(./target/release/exohal ak60 encode --mode mit --id 1 special=enter)
exit_=$(./target/release/exohal ak60 encode --mode mit --id 1 special=exit)
command=$(./target/release/exohal ak60 encode --mode mit --id 1 velocity_rad_s=0.5 kd=0.5)
"$python" - "$port" "$rounds" "$enter" "$command" "$exit_" <<'PY'
import statistics, sys, time
import can
port, n = sys.argv[1], int(sys.argv[2])
def frame(text):
    ident, data = text.split("#")
    return can.Message(arbitration_id=int(ident, 16), is_extended_id=len(ident) == 8,
                       data=bytes.fromhex(data))
enter, command, exit_ = (frame(t) for t in sys.argv[3:6])
bus = can.interface.Bus(interface="slcan", channel=port, bitrate=1000000)
bus.send(enter)
while bus.recv(0.05) is not None:
    pass
lat = []
for _ in range(n):
    t = time.perf_counter()
    bus.send(command)
    while True:
        m = bus.recv(0.1)
        assert m is not None, "no reply within 100 ms"
        if not m.is_extended_id and len(m.data) >= 6 and m.data[0] == 1:
            break
    lat.append((time.perf_counter() - t) * 1e3)
    time.sleep(0.001)
bus.send(exit_)
bus.shutdown()
lat.sort()
print(f"{n} command/reply round trips: mean {statistics.mean(lat):.3f} ms, p50 {lat[n // 2]:.3f} ms, "
      f"p99 {lat[int(n * 0.99) - 1]:.3f} ms, max {lat[-1]:.3f} ms")
PY
