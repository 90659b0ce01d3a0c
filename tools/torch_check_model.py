#!/usr/bin/env python3
"""PyTorch's answers for a model `exohal train` saved, for the candle
plugin's test of the shipped model.

Loads MODEL.safetensors into the torchvision ResNet-18 topology of
tools/resnet_golden.py at the width its metadata (MODEL.toml) gives, with
`load_state_dict(strict=True)`: every tensor torchvision's state_dict has,
under its name and shape, and nothing else. Then it fits each picture of
--images to the input size (centred square crop, PIL bilinear), saves the
fitted pictures and PyTorch's probabilities for them:

  OUT/images/NN.png   the fitted pictures (at the input size, so the Rust
                      side reads the very same pixels)
  OUT/golden.json     the model's path, torch versions, probabilities

Needs torch, torchvision, safetensors, numpy and pillow; CI never runs it,
the outputs are committed.

    python3 tools/torch_check_model.py --model models/sim-terrain-resnet18.safetensors \
        --images data/terrain-samples --out plugins/candle/tests/data/shipped
"""

import argparse
import json
import pathlib
import tomllib

import numpy as np
import torch
import torchvision
from PIL import Image
from safetensors.torch import load_file

from resnet_golden import ResNet18


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True, type=pathlib.Path)
    p.add_argument("--images", required=True, type=pathlib.Path)
    p.add_argument("--out", required=True, type=pathlib.Path)
    p.add_argument("--count", type=int, default=12)
    args = p.parse_args()

    meta = tomllib.loads(args.model.with_suffix(".toml").read_text())
    width, size = meta["width"], meta["input_size"]
    mean = torch.tensor(meta["mean"]).view(3, 1, 1)
    std = torch.tensor(meta["std"]).view(3, 1, 1)
    model = ResNet18(width, len(meta["classes"]))
    state = load_file(str(args.model))
    missing, unexpected = model.load_state_dict(state, strict=True)
    assert not missing and not unexpected
    model.eval()

    files = sorted(f for f in args.images.rglob("*") if f.suffix.lower() in (".png", ".jpg", ".jpeg"))
    # Evenly spread over the folder (its sub-folders are the classes), so
    # that every class is among them.
    count = min(args.count, len(files))
    files = [files[k * len(files) // count] for k in range(count)]
    (args.out / "images").mkdir(parents=True, exist_ok=True)
    outputs = []
    for n, f in enumerate(files):
        img = Image.open(f).convert("RGB")
        side = min(img.size)
        left, top = (img.width - side) // 2, (img.height - side) // 2
        img = img.crop((left, top, left + side, top + side)).resize((size, size), Image.BILINEAR)
        name = f"images/{n:02}.png"
        img.save(args.out / name)
        x = torch.from_numpy(np.asarray(img, dtype=np.float32) / 255.0).permute(2, 0, 1)
        x = ((x - mean) / std).unsqueeze(0)
        with torch.no_grad():
            logits = model(x)[0].double()
        outputs.append({
            "image": name,
            "source": str(f),
            "logits": logits.tolist(),
            "probabilities": torch.softmax(logits, 0).tolist(),
        })
    golden = {
        "torch": torch.__version__,
        "torchvision": torchvision.__version__,
        "model": str(args.model),
        "width": width,
        "input_size": size,
        "outputs": outputs,
    }
    (args.out / "golden.json").write_text(json.dumps(golden, indent=1) + "\n")
    print(f"{len(outputs)} pictures; strict load of {len(state)} tensors into ResNet-18 width {width}")


if __name__ == "__main__":
    main()
