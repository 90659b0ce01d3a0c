#!/usr/bin/env bash
# The candle ResNet-18 against PyTorch (eager) and ONNX Runtime on the same
# full-width weights and inputs, batch 1, f32, at 400x400 and 224x224, on
# every core, in one run; prints each runtime's median latency and its
# ratio to ONNX Runtime.
#
#   bench/classifier.sh [RUNS]
#
# Needs python3 with torch, torchvision, onnx, onnxruntime, safetensors and
# numpy (EXOHAL_PYTHON picks the interpreter).
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${1:-20}"
python="${EXOHAL_PYTHON:-python3}"
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT

echo "== PyTorch eager and ONNX Runtime ($("$python" -c 'import torch, onnxruntime; print("torch", torch.__version__, "onnxruntime", onnxruntime.__version__)'))"
"$python" bench/classifier_peers.py "$dir" --runs "$runs" | tee "$dir/peers.jsonl"
echo "== candle (exohal-candle)"
EXOHAL_BENCH_DIR="$dir" EXOHAL_BENCH_RUNS="$runs" cargo bench --quiet -p exohal-candle --bench resnet | tee "$dir/candle.jsonl"
echo "== ratios to ONNX Runtime (latency; 1.0 means as fast)"
cat "$dir/peers.jsonl" "$dir/candle.jsonl" | "$python" -c '
import json, sys
rows = [json.loads(l) for l in sys.stdin if l.startswith("{")]
ort = {r["size"]: r["ms"] for r in rows if r["runtime"] == "onnxruntime"}
for r in sorted(rows, key=lambda r: (-r["size"], r["ms"])):
    size, name, ms, diff = r["size"], r["runtime"], r["ms"], r["max_logit_diff_vs_pytorch"]
    print(f"{size:>4}x{size:<4} {name:<14} {ms:8.1f} ms  {ms / ort[size]:5.2f}x  (max logit diff vs PyTorch {diff:.1e})")
'
