#!/usr/bin/env python3
"""Picks data/terrain-samples from a recording of the simulated camera.

Reads `/camera` (foxglove.CompressedImage, JPEG) and `/camera/truth`
(exohal.FrameTruth) with Python's mcap reader, keeps the frames whose true
terrain is the same for a margin before and after them (no change of
terrain in or near view), and writes, per class, PER frames evenly spaced
over those, unchanged, as OUT/IS/is-0.jpg ... in the folder-per-class
layout `exohal classify` and the `images` camera read. The rule picks the
frames, not their classification.

    cargo run --release -- run --profile sim --record /tmp/sim.mcap
    python3 tools/terrain_samples.py --recording /tmp/sim.mcap --out data/terrain-samples

Needs the `mcap` package (what CI installs for the interop tests).
"""

import argparse
import base64
import json
import pathlib

from mcap.reader import make_reader

CLASSES = ("IS", "LG", "DS")
TRUTH_NAMES = {
    "IS": "IS",
    "LG": "LG",
    "DS": "DS",
    "InclineStairs": "IS",
    "LevelGround": "LG",
    "DeclineStairs": "DS",
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--recording", required=True, type=pathlib.Path)
    p.add_argument("--out", required=True, type=pathlib.Path)
    p.add_argument("--per-class", type=int, default=4)
    p.add_argument("--margin", type=int, default=30, help="frames of the same terrain on each side (30 = 1 s)")
    args = p.parse_args()

    frames = {}  # t_ns -> JPEG bytes
    truth = {}  # t_ns -> class
    with args.recording.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=["/camera", "/camera/truth"]):
            doc = json.loads(message.data)
            if channel.topic == "/camera":
                if doc["format"] != "jpeg":
                    raise SystemExit(f"{args.recording}: /camera frame in {doc['format']!r}, expected jpeg")
                t = doc["timestamp"]["sec"] * 1_000_000_000 + doc["timestamp"]["nsec"]
                frames[t] = base64.b64decode(doc["data"])
            else:
                truth[doc["t_ns"]] = TRUTH_NAMES[doc["terrain"]]
    times = sorted(t for t in frames if t in truth)
    if not times:
        raise SystemExit(f"{args.recording}: no /camera frame has a /camera/truth (record a sim run)")
    labels = [truth[t] for t in times]
    m = args.margin
    steady = {c: [] for c in CLASSES}
    for i in range(m, len(times) - m):
        if all(label == labels[i] for label in labels[i - m : i + m + 1]):
            steady[labels[i]].append(times[i])
    for c in CLASSES:
        pool = steady[c]
        if len(pool) < args.per_class:
            raise SystemExit(f"{args.recording}: only {len(pool)} steady {c} frames, need {args.per_class}")
        folder = args.out / c
        folder.mkdir(parents=True, exist_ok=True)
        for old in folder.glob("*.jpg"):
            old.unlink()
        for k in range(args.per_class):
            t = pool[(2 * k + 1) * len(pool) // (2 * args.per_class)]
            (folder / f"{c.lower()}-{k}.jpg").write_bytes(frames[t])
            print(f"{c}/{c.lower()}-{k}.jpg  t = {t / 1e9:.3f} s")


if __name__ == "__main__":
    main()
