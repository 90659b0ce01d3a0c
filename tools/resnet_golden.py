#!/usr/bin/env python3
"""Golden outputs of a torchvision-compatible ResNet-18 for the candle
classifier's test.

Builds a ResNet-18 with a fixed seed and non-trivial batch-norm statistics
(torchvision's own `resnet18` at full width, or the same topology and
state_dict key names at a reduced width), puts it in eval mode, and saves:

  model.safetensors   its state_dict (safetensors.torch.save_file)
  model.pth           the same, as torch.save(model.state_dict()) writes it
  model.toml          the metadata the candle plugin reads beside the weights
  images/NN.png       input images at the network's input size
  golden.json         PyTorch's logits and softmax probabilities per image

Needs torch and torchvision (and safetensors, numpy, pillow) from PyPI; CI
never runs it, the small fixtures in tests/data/resnet are committed. Run by
hand, `--check-full` also checks that the reduced network's code is
torchvision's: at width 64 its keys and outputs equal torchvision.models.
resnet18's, at 400x400.

    python3 tools/resnet_golden.py --out plugins/candle/tests/data/resnet --width 4 --size 64
    python3 tools/resnet_golden.py --out /tmp/full --width 64 --size 400 --check-full
"""

import argparse
import json
import pathlib

import numpy as np
import torch
import torchvision
from PIL import Image
from safetensors.torch import save_file
from torch import nn
from torchvision.models.resnet import BasicBlock, conv1x1

MEAN = [0.485, 0.456, 0.406]
STD = [0.229, 0.224, 0.225]


class ResNet18(nn.Module):
    """torchvision's ResNet-18 with every width scaled from 64 to `width`:
    the same modules under the same names."""

    def __init__(self, width: int, classes: int):
        super().__init__()
        self.inplanes = width
        self.conv1 = nn.Conv2d(3, width, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.layer1 = self._make_layer(width, 1)
        self.layer2 = self._make_layer(2 * width, 2)
        self.layer3 = self._make_layer(4 * width, 2)
        self.layer4 = self._make_layer(8 * width, 2)
        self.avgpool = nn.AdaptiveAvgPool2d((1, 1))
        self.fc = nn.Linear(8 * width, classes)

    def _make_layer(self, planes: int, stride: int) -> nn.Sequential:
        downsample = None
        if stride != 1 or self.inplanes != planes:
            downsample = nn.Sequential(conv1x1(self.inplanes, planes, stride), nn.BatchNorm2d(planes))
        layers = [BasicBlock(self.inplanes, planes, stride, downsample)]
        self.inplanes = planes
        layers.append(BasicBlock(planes, planes))
        return nn.Sequential(*layers)

    def forward(self, x):
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return self.fc(torch.flatten(self.avgpool(x), 1))


def randomise_batch_norm(model: nn.Module, generator: torch.Generator, size: int) -> None:
    """Affine parameters far from the identity, and running statistics
    measured on a batch of pictures (then perturbed), so that the network's
    answer depends on its input and a wrong fold or epsilon shows."""
    for m in model.modules():
        if isinstance(m, nn.BatchNorm2d):
            n = m.num_features
            m.weight.data.copy_(torch.rand(n, generator=generator) + 0.5)
            m.bias.data.copy_(torch.randn(n, generator=generator) * 0.1)
            m.momentum = None  # cumulative average over the calibration batch
    rng = np.random.default_rng(int(torch.randint(0, 2**31, (1,), generator=generator)))
    batch = torch.cat([to_input(rgb) for rgb in images(16, size, rng)])
    model.train()
    with torch.no_grad():
        model(batch)
    for m in model.modules():
        if isinstance(m, nn.BatchNorm2d):
            n = m.num_features
            m.running_mean.add_(torch.randn(n, generator=generator) * 0.05)
            m.running_var.mul_(torch.rand(n, generator=generator) * 0.4 + 0.8)
            m.num_batches_tracked.fill_(1000)
    model.eval()


def images(count: int, size: int, rng: np.random.Generator) -> list:
    """Pictures with structure (stripes like stairs, gradients) and noise."""
    out = []
    y, x = np.mgrid[0:size, 0:size] / size
    for k in range(count):
        k = k % 6
        bands = np.sin((y * (2 + 5 * k) + (0.8 - 0.5 * k) * x) * np.pi * 2)
        tint = rng.uniform(-0.35, 0.35, 3)
        rgb = np.stack([0.5 + t + 0.45 * bands * c + 0.3 * (x - y) * (k - 1.5)
                        for c, t in zip((1.0, -0.7, 0.5 * k - 0.5), tint)], axis=-1)
        rgb += rng.normal(0, 0.08, rgb.shape)
        out.append(np.clip(rgb * 255, 0, 255).astype(np.uint8))
    return out


def to_input(rgb: np.ndarray) -> torch.Tensor:
    x = torch.from_numpy(rgb.astype(np.float32) / 255.0).permute(2, 0, 1)
    mean = torch.tensor(MEAN).view(3, 1, 1)
    std = torch.tensor(STD).view(3, 1, 1)
    return ((x - mean) / std).unsqueeze(0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, type=pathlib.Path)
    p.add_argument("--width", type=int, default=4)
    p.add_argument("--size", type=int, default=64)
    p.add_argument("--classes", type=int, default=3)
    p.add_argument("--images", type=int, default=4)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--check-full", action="store_true")
    args = p.parse_args()

    torch.manual_seed(args.seed)
    generator = torch.Generator().manual_seed(args.seed)
    model = ResNet18(args.width, args.classes)
    randomise_batch_norm(model, generator, args.size)
    # A freshly initialised network answers nearly the same for every
    # input; a larger classifier head makes the golden outputs differ from
    # image to image (and a wrong layer show).
    with torch.no_grad():
        model.fc.weight.mul_(4.0)
    model.eval()

    if args.check_full:
        reference = torchvision.models.resnet18(weights=None, num_classes=args.classes).eval()
        full = ResNet18(64, args.classes)
        assert list(full.state_dict().keys()) == list(reference.state_dict().keys()), "key names differ"
        randomise_batch_norm(full, torch.Generator().manual_seed(1), 400)
        reference.load_state_dict(full.state_dict())
        full.eval()
        x = torch.randn(1, 3, 400, 400)
        with torch.no_grad():
            diff = (full(x) - reference(x)).abs().max().item()
        assert diff == 0.0, f"outputs differ by {diff}"
        print("the reduced network's code is torchvision's at width 64 (keys and outputs equal)")

    out = args.out
    (out / "images").mkdir(parents=True, exist_ok=True)
    state = {k: v.contiguous() for k, v in model.state_dict().items()}
    save_file(state, str(out / "model.safetensors"))
    torch.save(model.state_dict(), out / "model.pth")
    (out / "model.toml").write_text(
        "# Written by tools/resnet_golden.py: what the candle plugin needs beside the weights.\n"
        f'classes = ["IS", "LG", "DS"]\ninput_size = {args.size}\nwidth = {args.width}\n'
        f"mean = {MEAN}\nstd = {STD}\n"
    )
    rng = np.random.default_rng(args.seed)
    golden = []
    for k, rgb in enumerate(images(args.images, args.size, rng)):
        name = f"{k:02}.png"
        Image.fromarray(rgb).save(out / "images" / name)
        with torch.no_grad():
            logits = model(to_input(rgb))[0].double()
        golden.append({
            "image": f"images/{name}",
            "logits": logits.tolist(),
            "probabilities": torch.softmax(logits, 0).tolist(),
        })
    (out / "golden.json").write_text(json.dumps({
        "torch": torch.__version__,
        "torchvision": torchvision.__version__,
        "width": args.width,
        "input_size": args.size,
        "seed": args.seed,
        "outputs": golden,
    }, indent=1) + "\n")
    print(f"wrote {out}: width {args.width}, {args.size}x{args.size}, {len(golden)} images")


if __name__ == "__main__":
    main()
