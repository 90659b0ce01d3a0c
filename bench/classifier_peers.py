#!/usr/bin/env python3
"""The peers of bench/classifier.sh: PyTorch (eager, and frozen TorchScript)
and ONNX Runtime timing the same full-width ResNet-18 (torchvision's
resnet18, 3 classes, seeded, batch-norm statistics measured on pictures) on
the same input, at batch 1, f32, on every core.

    python3 bench/classifier_peers.py prepare DIR
        writes DIR/model.safetensors (for candle), DIR/model.onnx, the
        inputs DIR/input-{400,224}.npy, PyTorch's logits for them, and
        DIR/flops.json (multiply-adds per size, counted by hooks on every
        convolution and linear layer)
    python3 bench/classifier_peers.py time DIR RUNTIME [--runs N]
        RUNTIME is pytorch-eager, pytorch-torchscript or onnxruntime; one
        JSON line per size with the median latency and this process's peak
        resident memory (ru_maxrss), so run each runtime in its own process
    python3 bench/classifier_peers.py layers DIR SIZE [--runs N]
        ONNX Runtime's profiler over N runs at SIZE: one JSON line, the mean
        ms per run of each stage as exohal's fast engine reports them
        (conv1: the stem and its max pool; layerX.Y: a basic block; head:
        the average pool and the linear layer)
    python3 bench/classifier_peers.py e2e DIR IMAGES [--runs N]
        ONNX Runtime plus Pillow over every PNG in IMAGES (decode, centre
        crop and resize to 400x400 when needed, normalise, inference): one
        JSON line with the milliseconds per image
"""

import argparse
import json
import os
import pathlib
import resource
import sys
import time
import warnings

import numpy as np
import torch
import torchvision

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "tools"))

SIZES = (400, 224)
MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)


def peak_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def median_ms(run, runs):
    for _ in range(3):
        run()
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        run()
        times.append((time.perf_counter() - t) * 1e3)
    return float(np.median(times)), float(np.min(times))


def model_from(dir):
    from safetensors.torch import load_file

    model = torchvision.models.resnet18(weights=None, num_classes=3)
    model.load_state_dict(load_file(str(dir / "model.safetensors")))
    return model.eval()


def prepare(dir):
    from resnet_golden import randomise_batch_norm
    from safetensors.torch import save_file

    # torch.onnx's legacy exporter says it is legacy; it is the one that
    # exports this network without onnxscript.
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    dir.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(1)
    model = torchvision.models.resnet18(weights=None, num_classes=3)
    randomise_batch_norm(model, torch.Generator().manual_seed(1), 224)
    model.eval()
    save_file({k: v.contiguous() for k, v in model.state_dict().items()}, str(dir / "model.safetensors"))
    torch.onnx.export(model, torch.zeros(1, 3, 224, 224), str(dir / "model.onnx"), input_names=["x"],
                      output_names=["logits"], dynamic_axes={"x": {2: "h", 3: "w"}}, dynamo=False)
    flops = {}
    for size in SIZES:
        macs = [0]

        def count(module, inputs, output):
            if isinstance(module, torch.nn.Conv2d):
                k = module.kernel_size[0] * module.kernel_size[1]
                macs[0] += output.numel() * module.in_channels // module.groups * k
            elif isinstance(module, torch.nn.Linear):
                macs[0] += module.in_features * module.out_features

        hooks = [m.register_forward_hook(count) for m in model.modules()]
        x = torch.randn(1, 3, size, size, generator=torch.Generator().manual_seed(size))
        np.save(dir / f"input-{size}.npy", x.numpy())
        with torch.no_grad():
            np.save(dir / f"logits-{size}.npy", model(x).numpy())
        for h in hooks:
            h.remove()
        flops[str(size)] = 2 * macs[0]
    (dir / "flops.json").write_text(json.dumps(flops))


def time_runtime(dir, runtime, runs):
    threads = os.cpu_count()
    torch.set_num_threads(threads)
    if runtime == "onnxruntime":
        import onnxruntime as ort

        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        session = ort.InferenceSession(str(dir / "model.onnx"), options, providers=["CPUExecutionProvider"])
        forward = lambda x: session.run(None, {"x": x})[0]  # noqa: E731
        version = ort.__version__
    else:
        model = model_from(dir)
        if runtime == "pytorch-torchscript":
            if not hasattr(torch.jit, "script"):
                # PyTorch 2.16 dropped TorchScript from torch.jit.
                print(f"SKIPPED pytorch-torchscript: torch {torch.__version__} has no torch.jit.script",
                      file=sys.stderr)
                return
            with torch.no_grad():
                model = torch.jit.freeze(torch.jit.script(model))
                model = torch.jit.optimize_for_inference(model)
        elif runtime != "pytorch-eager":
            raise SystemExit(f"unknown runtime {runtime!r}")

        def forward(x):
            with torch.no_grad():
                return model(torch.from_numpy(x)).numpy()

        version = torch.__version__
    for size in SIZES:
        x = np.load(dir / f"input-{size}.npy")
        reference = np.load(dir / f"logits-{size}.npy")
        ms, min_ms = median_ms(lambda: forward(x), runs)
        diff = float(np.abs(forward(x) - reference).max())
        print(json.dumps({"runtime": runtime, "version": version, "size": size, "ms": ms, "min_ms": min_ms,
                          "threads": threads, "peak_mib": peak_mib(), "max_logit_diff_vs_pytorch": diff}),
              flush=True)


def e2e(dir, images, runs):
    import onnxruntime as ort
    from PIL import Image

    options = ort.SessionOptions()
    options.intra_op_num_threads = os.cpu_count()
    session = ort.InferenceSession(str(dir / "model.onnx"), options, providers=["CPUExecutionProvider"])
    files = sorted(images.rglob("*.png"))

    def one(path):
        img = Image.open(path).convert("RGB")
        w, h = img.size
        side = min(w, h)
        if (w, h) != (400, 400):
            left, top = (w - side) // 2, (h - side) // 2
            img = img.crop((left, top, left + side, top + side)).resize((400, 400), Image.BILINEAR)
        x = (np.asarray(img, dtype=np.float32) / 255.0 - MEAN) / STD
        x = np.ascontiguousarray(x.transpose(2, 0, 1)[None])
        return session.run(None, {"x": x})[0]

    one(files[0])
    best = None
    for _ in range(runs):
        t = time.perf_counter()
        for f in files:
            one(f)
        per_image = (time.perf_counter() - t) * 1e3 / len(files)
        best = per_image if best is None else min(best, per_image)
    print(json.dumps({"runtime": "onnxruntime+pillow", "images": len(files), "ms_per_image": best,
                      "peak_mib": peak_mib()}), flush=True)


def layers(dir, size, runs):
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = os.cpu_count()
    options.enable_profiling = True
    options.profile_file_prefix = str(dir / f"ort-profile-{size}")
    session = ort.InferenceSession(str(dir / "model.onnx"), options, providers=["CPUExecutionProvider"])
    x = np.load(dir / f"input-{size}.npy")
    for _ in range(3):
        session.run(None, {"x": x})
    session.end_profiling()
    session = ort.InferenceSession(str(dir / "model.onnx"), options, providers=["CPUExecutionProvider"])
    for _ in range(3):
        session.run(None, {"x": x})
    for _ in range(runs):
        session.run(None, {"x": x})
    trace = json.loads(pathlib.Path(session.end_profiling()).read_text())
    stages = {}
    for event in trace:
        if event.get("cat") != "Node" or not event["name"].endswith("_kernel_time"):
            continue
        # Node names follow the module path: /layer1/layer1.0/conv1/Conv,
        # /conv1/Conv, /maxpool/MaxPool, /fc/Gemm.
        parts = event["name"].strip("/").split("/")
        if parts[0].startswith("layer") and len(parts) > 1:
            stage = parts[1]
        elif parts[0] in ("conv1", "maxpool", "relu", "bn1") or parts[0].startswith("Conv"):
            stage = "conv1"
        else:
            stage = "head"
        stages[stage] = stages.get(stage, 0.0) + event["dur"] / 1e3
    # The warm-up runs of the second session are in the trace too.
    print(json.dumps({"runtime": "onnxruntime", "size": size,
                      "ms": {k: v / (runs + 3) for k, v in stages.items()}}), flush=True)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("command", choices=["prepare", "time", "e2e", "layers"])
    p.add_argument("dir", type=pathlib.Path)
    p.add_argument("what", nargs="?")
    p.add_argument("--runs", type=int, default=20)
    args = p.parse_args()
    if args.command == "prepare":
        prepare(args.dir)
    elif args.command == "time":
        time_runtime(args.dir, args.what, args.runs)
    elif args.command == "layers":
        layers(args.dir, int(args.what), args.runs)
    else:
        e2e(args.dir, pathlib.Path(args.what), args.runs)


if __name__ == "__main__":
    main()
