#!/usr/bin/env python3
"""The peers of bench/classifier.sh: PyTorch eager and ONNX Runtime timing
the same full-width ResNet-18 (torchvision's resnet18, 3 classes, seeded,
batch-norm statistics measured on pictures) on the same input, at batch 1,
f32, on every core. Writes the weights (safetensors, for candle) and the
ONNX export into DIR, and prints one JSON line per runtime and size.

    python3 bench/classifier_peers.py DIR [--runs N]
"""

import argparse
import json
import os
import pathlib
import sys
import time
import warnings

import numpy as np
import onnxruntime as ort
import torch
import torchvision
from safetensors.torch import save_file

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "tools"))
from resnet_golden import randomise_batch_norm  # noqa: E402


def median_ms(run, runs):
    for _ in range(3):
        run()
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        run()
        times.append((time.perf_counter() - t) * 1e3)
    return float(np.median(times))


def main():
    # torch.onnx's legacy exporter says it is legacy; it is the one that
    # exports this network without onnxscript.
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    p = argparse.ArgumentParser()
    p.add_argument("dir", type=pathlib.Path)
    p.add_argument("--runs", type=int, default=20)
    args = p.parse_args()
    args.dir.mkdir(parents=True, exist_ok=True)
    threads = os.cpu_count()
    torch.set_num_threads(threads)
    torch.manual_seed(1)
    model = torchvision.models.resnet18(weights=None, num_classes=3)
    randomise_batch_norm(model, torch.Generator().manual_seed(1), 224)
    model.eval()
    save_file({k: v.contiguous() for k, v in model.state_dict().items()}, str(args.dir / "model.safetensors"))
    onnx_path = args.dir / "model.onnx"
    torch.onnx.export(model, torch.zeros(1, 3, 224, 224), str(onnx_path), input_names=["x"],
                      output_names=["logits"], dynamic_axes={"x": {2: "h", 3: "w"}}, dynamo=False)
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    session = ort.InferenceSession(str(onnx_path), options, providers=["CPUExecutionProvider"])
    for size in (400, 224):
        x = torch.randn(1, 3, size, size, generator=torch.Generator().manual_seed(size))
        np.save(args.dir / f"input-{size}.npy", x.numpy())
        with torch.no_grad():
            eager = median_ms(lambda: model(x), args.runs)
            reference = model(x).numpy()
        xn = x.numpy()
        onnx = median_ms(lambda: session.run(None, {"x": xn}), args.runs)
        diff = float(np.abs(session.run(None, {"x": xn})[0] - reference).max())
        for runtime, ms in (("pytorch-eager", eager), ("onnxruntime", onnx)):
            print(json.dumps({"runtime": runtime, "size": size, "ms": ms, "threads": threads,
                              "max_logit_diff_vs_pytorch": 0.0 if runtime == "pytorch-eager" else diff}))
        np.save(args.dir / f"logits-{size}.npy", reference)


if __name__ == "__main__":
    main()
