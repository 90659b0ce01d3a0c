#!/usr/bin/env bash
# Where the time goes, stage by stage, against ONNX Runtime's own
# profiler, in one run: the stem (with its max pool), each basic block and
# the head of a full-width ResNet-18, batch 1, f32, both sizes, on every
# core, for the fast engine on each ISA variant this CPU has and for ONNX
# Runtime (its kernel times per node, summed by the module each node
# belongs to).
#
#   bench/classifier_layers.sh [RUNS]
#
# Needs what bench/classifier.sh needs (EXOHAL_PYTHON picks the
# interpreter).
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${1:-20}"
python="${EXOHAL_PYTHON:-python3}"
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT

"$python" bench/classifier_peers.py prepare "$dir"
cargo bench --quiet -p exohal-candle --bench resnet --no-run 2>/dev/null
isas=()
grep -qw avx512f /proc/cpuinfo && isas+=(avx512f)
grep -qw avx2 /proc/cpuinfo && grep -qw fma /proc/cpuinfo && isas+=(avx2)
for isa in "${isas[@]}"; do
    EXOHAL_BENCH_ONLY=fast EXOHAL_BENCH_ISA="$isa" EXOHAL_BENCH_LAYERS=1 EXOHAL_BENCH_DIR="$dir" \
        EXOHAL_BENCH_RUNS="$runs" cargo bench --quiet -p exohal-candle --bench resnet \
        2> "$dir/layers-$isa.txt" >/dev/null
done
for size in 400 224; do
    "$python" bench/classifier_peers.py layers "$dir" "$size" --runs "$runs" >> "$dir/ort.jsonl"
done

"$python" - "$dir" "${isas[@]}" <<'PY'
import json, pathlib, re, sys
dir = pathlib.Path(sys.argv[1])
isas = sys.argv[2:]
ort = {r["size"]: r["ms"] for r in map(json.loads, (dir / "ort.jsonl").read_text().splitlines())}
ours = {}
for isa in isas:
    for line in (dir / f"layers-{isa}.txt").read_text().splitlines():
        m = re.match(r"(\d+) (\S+)\s+([\d.]+) ms", line)
        if m:
            size, stage, ms = int(m[1]), m[2], float(m[3])
            # The max pool runs fused into the stem.
            stage = "conv1" if stage == "maxpool" else stage
            key = (isa, size, stage)
            ours[key] = ours.get(key, 0.0) + ms
for size in (400, 224):
    stages = ["conv1"] + [f"layer{s}.{b}" for s in range(1, 5) for b in range(2)] + ["head"]
    head = f"{'stage':<10} {'ONNX Runtime':>13}" + "".join(f" {isa:>9} {'vs ORT':>7}" for isa in isas)
    print(f"{size}x{size}, ms per run (the mean of the runs)\n{head}")
    totals = [0.0] * (1 + len(isas))
    for stage in stages:
        o = ort[size].get(stage, 0.0)
        row = f"{stage:<10} {o:13.2f}"
        totals[0] += o
        for i, isa in enumerate(isas):
            t = ours.get((isa, size, stage), 0.0)
            totals[i + 1] += t
            row += f" {t:9.2f} {t / o if o else 0:6.2f}x"
        print(row)
    print(f"{'total':<10} {totals[0]:13.2f}" + "".join(f" {t:9.2f} {t / totals[0]:6.2f}x" for t in totals[1:]))
PY
