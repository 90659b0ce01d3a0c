#!/usr/bin/env bash
# The candle ResNet-18 (its fast CPU path on every ISA variant this CPU
# has, AVX-512F and AVX2+FMA, and candle's stock conv2d) against
# PyTorch (eager and frozen TorchScript) and ONNX Runtime, on the same
# full-width weights and inputs, batch 1, f32, at 400x400 and 224x224, on
# every core, in one run. Each runtime times in its own process (so that its
# peak memory is its own), ROUNDS times in turn (the machine's speed drifts;
# each runtime's figure is the median over rounds of its per-round median).
# Then end to end: `exohal classify` over a folder of 400x400 PNG files
# against ONNX Runtime plus Pillow in Python on the same files.
#
#   bench/classifier.sh [RUNS] [ROUNDS]
#
# Prints, per runtime and size: ms (the median), the fastest run, GFLOP/s
# and percent of the machine's measured FMA peak (at the median), the
# ratio to ONNX Runtime (of the medians), peak resident memory.
# Needs python3 with torch, torchvision, onnx, onnxruntime, safetensors,
# numpy and pillow (EXOHAL_PYTHON picks the interpreter).
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${1:-20}"
rounds="${2:-3}"
python="${EXOHAL_PYTHON:-python3}"
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT

"$python" bench/classifier_peers.py prepare "$dir"
cargo build --quiet --release --bin exohal
cargo bench --quiet -p exohal-candle --bench resnet --no-run 2>/dev/null
candle() {
    EXOHAL_BENCH_ONLY="$1" EXOHAL_BENCH_ISA="${2:-auto}" EXOHAL_BENCH_DIR="$dir" \
        EXOHAL_BENCH_RUNS="$runs" cargo bench --quiet -p exohal-candle --bench resnet
}
# The fast engine's ISA variants this CPU runs (classifier.isa keys).
isas=()
grep -qw avx512f /proc/cpuinfo && isas+=(avx512f)
grep -qw avx2 /proc/cpuinfo && grep -qw fma /proc/cpuinfo && isas+=(avx2)
echo "CPU: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | xargs); fast engine variants: ${isas[*]:-none}" >&2
candle peak > "$dir/peak.jsonl"
exohal=target/release/exohal
"$exohal" dataset synth --out "$dir/png" --per-class 20 --seed 5 --size 400 >/dev/null
for round in $(seq "$rounds"); do
    echo "== round $round of $rounds" >&2
    for isa in "${isas[@]}"; do
        candle fast "$isa" >> "$dir/rows.jsonl"
    done
    candle stock >> "$dir/rows.jsonl"
    for runtime in pytorch-eager pytorch-torchscript onnxruntime; do
        "$python" bench/classifier_peers.py time "$dir" "$runtime" --runs "$runs" >> "$dir/rows.jsonl"
    done
    for isa in "${isas[@]}"; do
        "$exohal" classify --classifier candle --set "classifier.weights=$dir/model.safetensors" \
            --set "classifier.isa=$isa" --images "$dir/png" --json > "$dir/classify.json"
        "$python" -c 'import json, sys; d = json.load(open(sys.argv[1])); print(json.dumps({"runtime": "exohal classify (fast, " + d["engine"]["isa"] + ")", "images": d["timing"]["images"], "ms_per_image": d["timing"]["ms_per_image"]}))' \
            "$dir/classify.json" >> "$dir/e2e.jsonl"
    done
    "$python" bench/classifier_peers.py e2e "$dir" "$dir/png" --runs 3 >> "$dir/e2e.jsonl"
done

"$python" - "$dir" <<'EOF'
import json, pathlib, statistics, sys
dir = pathlib.Path(sys.argv[1])
load = lambda name: [json.loads(l) for l in (dir / name).read_text().splitlines() if l.startswith("{")]
peaks = {r["isa"]: r["gflops"] for r in load("peak.jsonl")}
# A runtime's share of the peak of its own ISA; the peers' (which pick
# their own kernels) and the stock path's, of the CPU's widest.
widest = max(peaks.values())
flops = {int(k): v for k, v in json.loads((dir / "flops.json").read_text()).items()}
rows = {}
for r in load("rows.jsonl"):
    rows.setdefault((r["runtime"], r["size"]), []).append(r)
print("machine: FMA peak " + ", ".join(f"{isa} {g:.0f} GFLOP/s" for isa, g in peaks.items() if g > 0)
      + f" on {load('peak.jsonl')[0]['threads']} threads (measured); "
      f"ResNet-18 is {flops[400] / 1e9:.2f} GFLOP at 400x400, {flops[224] / 1e9:.2f} at 224x224")
ms = {k: statistics.median(r["ms"] for r in v) for k, v in rows.items()}
print(f"{'size':<8} {'runtime':<28} {'ms':>8} {'best ms':>8} {'GFLOP/s':>8} {'% peak':>7} {'vs ORT':>7} {'peak MiB':>9} {'logit diff':>10}")
for size in (400, 224):
    ort = ms[("onnxruntime", size)]
    for (runtime, s), m in sorted(ms.items(), key=lambda kv: kv[1]):
        if s != size:
            continue
        gflops = flops[size] / m / 1e6
        mib = max(r["peak_mib"] for r in rows[(runtime, s)])
        best = min(r["min_ms"] for r in rows[(runtime, s)])
        diff = max(r["max_logit_diff_vs_pytorch"] for r in rows[(runtime, s)])
        peak = peaks.get(rows[(runtime, s)][0].get("isa"), widest)
        print(f"{size}x{size:<4} {runtime:<28} {m:8.1f} {best:8.1f} {gflops:8.0f} {100 * gflops / peak:6.0f}% "
              f"{m / ort:6.2f}x {mib:9.0f} {diff:10.1e}")
e2e = {}
for r in load("e2e.jsonl"):
    e2e.setdefault(r["runtime"], []).append(r["ms_per_image"])
ort = statistics.median(e2e["onnxruntime+pillow"])
print(f"end to end, {load('e2e.jsonl')[0]['images']} PNG files of 400x400 (decode, fit, normalise, infer):")
for runtime, v in e2e.items():
    m = statistics.median(v)
    print(f"  {runtime:<32} {m:8.1f} ms per image  {m / ort:5.2f}x")
EOF
