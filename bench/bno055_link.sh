#!/usr/bin/env bash
# One BNO055 sample over the UART, ours against Adafruit's CircuitPython
# driver (the peer), both reading the same 34-byte block (GYR_DATA to
# CALIB_STAT) from `exohal emulate bno055` on a pseudo-terminal, whose
# replies take their 115200-baud byte time.
#
#   bench/bno055_link.sh [READS]
#
# Needs python3 with adafruit-circuitpython-bno055 and pyserial for the
# peer (EXOHAL_PYTHON picks another interpreter).
set -euo pipefail
cd "$(dirname "$0")/.."
reads="${1:-500}"
python="${EXOHAL_PYTHON:-python3}"

cargo build --release --quiet
echo "== exohal (Rust driver, in-process emulator on a pseudo-terminal)"
cargo bench --quiet -p exohal-bno055 --bench link

echo "== Adafruit CircuitPython driver on exohal emulate bno055"
out=$(mktemp)
./target/release/exohal emulate bno055 >"$out" 2>/dev/null &
emulator=$!
trap 'kill $emulator 2>/dev/null; rm -f "$out"' EXIT
for _ in $(seq 50); do [ -s "$out" ] && break; sleep 0.1; done
port=$(head -1 "$out")
"$python" - "$port" "$reads" <<'PY'
import statistics, sys, time
import adafruit_bno055, serial
sensor = adafruit_bno055.BNO055_UART(serial.Serial(sys.argv[1], 115200, timeout=0.2))
n = int(sys.argv[2])
lat = []
for _ in range(n):
    t = time.perf_counter()
    sensor._read_register(0x14, 34)
    lat.append((time.perf_counter() - t) * 1e3)
    time.sleep(0.002)
lat.sort()
print(f"{n} reads: mean {statistics.mean(lat):.2f} ms, p50 {lat[n // 2]:.2f} ms, "
      f"p99 {lat[int(n * 0.99) - 1]:.2f} ms, max {lat[-1]:.2f} ms")
PY
