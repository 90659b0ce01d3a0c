#!/usr/bin/env python3
"""The decision stage on real per-frame outputs of a CNN terrain classifier:
exohal's rules against Zhang et al.'s HMM decision fusion and the last frame
alone, on the development data in tests/data/terrain-scores-zhang2019/
(Zhang et al., IEEE TNSRE 2019, MIT licence; its README).

For each of its 30 sequences this script runs `exohal vote --input FILE
--json OUT` once per exohal rule (`--set assist.decision=RULE`), and scores
every rule the same way, on the same step starts (every 1.1 s for the left
leg, half a period later for the right, as `exohal vote` places them):

    a decision's truth is the truth of the last frame at or before it; a
    transition decision is one whose truth differs from the truth at the same
    leg's previous decision, a steady one any other after the leg's first;
    per-class precision is Eq. (11)'s TP / (TP + FP).

The peers are written here, independently of exohal:
  * `paper (Python)`: Eq. (10) (confidences of the frame's class summed per
    class since the leg's previous step start; the largest sum wins; a tie
    keeps the previous class, else LG, IS, DS) -- its decisions must equal
    `exohal vote --set assist.decision=paper`'s, and the script says so;
  * `HMM (Zhang 2019)`: their fusion on the data's five classes, mapped to
    three (the issue's text; online, the state in force at frame i is the
    state of frame i-1);
  * `last frame`: the class of the latest frame.

    bench/vote_real.py [--exohal target/release/exohal] [--data DIR] [--json]
                       [--set KEY=VALUE]...   (for the filter's runs)

Standard library only.
"""

import argparse
import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FRAME_RATE = 15.5
STEP_PERIOD = 1.1
FIVE = ["LG", "US", "DS", "UR", "DR"]
TO_THREE = {"LG": "LG", "US": "IS", "DS": "DS", "UR": "LG", "DR": "LG"}
THREE = ["IS", "LG", "DS"]
PREFERENCE = ["LG", "IS", "DS"]
A = [
    (0.80, 0.05, 0.05, 0.05, 0.05),
    (0.15, 0.80, 0.01, 0.03, 0.01),
    (0.15, 0.01, 0.80, 0.01, 0.03),
    (0.15, 0.03, 0.01, 0.80, 0.01),
    (0.15, 0.01, 0.03, 0.01, 0.80),
]


def load(path):
    frames = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            p5 = [float(row["p_" + c]) for c in FIVE]
            p3 = {"IS": p5[1], "LG": p5[0] + p5[3] + p5[4], "DS": p5[2]}
            frames.append((int(row["frame"]) / FRAME_RATE, p5, p3, TO_THREE[row["label"]]))
    return frames


def step_starts(frames):
    """(leg, t) in time order, as `exohal vote` places them."""
    t0, last = frames[0][0], frames[-1][0]
    steps = []
    for leg, offset in (("left", 0.0), ("right", 0.5)):
        k = 1
        while round((k + offset) * STEP_PERIOD * 1e9) <= round((last - t0) * 1e9):
            steps.append((t0 + (k + offset) * STEP_PERIOD, leg))
            k += 1
    steps.sort(key=lambda s: (round((s[0] - t0) * 1e9), s[1] != "left"))
    return [(leg, t) for t, leg in steps]


def argmax3(p):
    # The first of IS, LG, DS among equals, as exohal's ScoreFrame does.
    best = "IS"
    for c in THREE[1:]:
        if p[c] > p[best]:
            best = c
    return best


def frames_until(frames, t):
    """Index one past the last frame at or before t (exohal's ns rounding)."""
    t0 = frames[0][0]
    limit = round((t - t0) * 1e9)
    n = 0
    while n < len(frames) and round((frames[n][0] - t0) * 1e9) <= limit:
        n += 1
    return n


def paper(frames, steps):
    sums = {"left": dict.fromkeys(THREE, 0.0), "right": dict.fromkeys(THREE, 0.0)}
    decided = {"left": "LG", "right": "LG"}
    seen, out = 0, []
    for leg, t in steps:
        n = frames_until(frames, t)
        for i in range(seen, n):
            c = argmax3(frames[i][2])
            # exohal holds a confidence as f32 and sums it as f64.
            conf = struct_f32(frames[i][2][c])
            for s in sums.values():
                s[c] += conf
        seen = n
        s = sums[leg]
        best = max(s.values())
        if s[decided[leg]] == best:
            d = decided[leg]
        else:
            d = next(c for c in PREFERENCE if s[c] == best)
        decided[leg] = d
        sums[leg] = dict.fromkeys(THREE, 0.0)
        out.append(d)
    return out


def struct_f32(x):
    import struct

    return struct.unpack("f", struct.pack("f", x))[0]


def hmm_in_force(frames):
    """Per frame, the HMM state in force once it has arrived (three classes)."""
    probs = [list(f[1]) for f in frames]
    in_force = []
    for i in range(len(frames)):
        if i >= 5:
            pre = [sum(probs[j][k] for j in range(i - 5, i)) / 5 for k in range(5)]
            ap = [sum(A[j][k] * probs[i][k] for k in range(5)) for j in range(5)]
            m = max(range(5), key=lambda j: pre[j] * ap[j])
            q = [pre[m] * A[m][k] * probs[i][k] for k in range(5)]
            total = sum(q)
            if total > 0:
                probs[i] = [x / total for x in q]
            in_force.append(TO_THREE[FIVE[m]])
        elif i > 0:
            in_force.append(TO_THREE[FIVE[max(range(5), key=lambda k: probs[i - 1][k])]])
        else:
            in_force.append("LG")
    return in_force


def by_frame(frames, steps, per_frame):
    return [per_frame[frames_until(frames, t) - 1] if frames_until(frames, t) else "LG" for _, t in steps]


def truths(frames, steps):
    return [frames[frames_until(frames, t) - 1][3] if frames_until(frames, t) else None for _, t in steps]


class Score:
    def __init__(self):
        self.steady = [0, 0]
        self.transition = [0, 0]
        self.confusion = {t: dict.fromkeys(THREE, 0) for t in THREE}

    def add(self, steps, decided, truth):
        previous = {}
        for (leg, _), d, t in zip(steps, decided, truth):
            if t is None:
                continue
            self.confusion[t][d] += 1
            before = previous.get(leg)
            previous[leg] = t
            if before is None:
                continue
            kind = self.transition if before != t else self.steady
            kind[0] += d == t
            kind[1] += 1

    def figures(self):
        def share(r):
            return 100.0 * r[0] / r[1] if r[1] else float("nan")

        precision = {}
        for d in THREE:
            predicted = sum(self.confusion[t][d] for t in THREE)
            precision[d] = 100.0 * self.confusion[d][d] / predicted if predicted else float("nan")
        return {
            "steady_pct": share(self.steady),
            "steady": self.steady[1],
            "transition_pct": share(self.transition),
            "transitions": self.transition[1],
            "precision_pct": precision,
        }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--exohal", default=None, help="the exohal binary (default: target/release/exohal, else target/debug/exohal)")
    parser.add_argument("--data", default=str(ROOT / "tests/data/terrain-scores-zhang2019"))
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="passed to exohal vote for the filter's runs (e.g. vote.filter.lead_ms=450)")
    args = parser.parse_args()
    exohal = args.exohal
    if exohal is None:
        for build in ("release", "debug"):
            candidate = ROOT / "target" / build / "exohal"
            if candidate.exists():
                exohal = str(candidate)
                break
        else:
            sys.exit("no target/release/exohal or target/debug/exohal: cargo build --release first, or --exohal PATH")
    files = sorted(Path(args.data).glob("*.csv"))
    if not files:
        sys.exit(f"no *.csv in {args.data}")
    rules = ["filter", "paper"]
    scores = {name: Score() for name in ["exohal filter (default)", "exohal paper", "paper (Python)", "HMM (Zhang 2019)", "last frame"]}
    mismatches = 0
    with tempfile.TemporaryDirectory() as tmp:
        for path in files:
            frames = load(path)
            steps = step_starts(frames)
            truth = truths(frames, steps)
            decided = {}
            for rule in rules:
                out = Path(tmp) / f"{rule}.json"
                extra = [a for kv in args.set for a in ("--set", kv)] if rule == "filter" else []
                subprocess.run(
                    [exohal, "vote", "--input", str(path), "--set", f"assist.decision={rule}", *extra, "--json", str(out)],
                    check=True,
                    stdout=subprocess.DEVNULL,
                )
                report = json.loads(out.read_text())
                got = [(d["leg"], d["decided"]) for d in report["decisions"]]
                if [leg for leg, _ in got] != [leg for leg, _ in steps]:
                    sys.exit(f"{path.name}: exohal vote placed its step starts differently")
                decided[rule] = [d for _, d in got]
            python_paper = paper(frames, steps)
            mismatches += sum(a != b for a, b in zip(python_paper, decided["paper"]))
            scores["exohal filter (default)"].add(steps, decided["filter"], truth)
            scores["exohal paper"].add(steps, decided["paper"], truth)
            scores["paper (Python)"].add(steps, python_paper, truth)
            scores["HMM (Zhang 2019)"].add(steps, by_frame(frames, steps, hmm_in_force(frames)), truth)
            scores["last frame"].add(steps, by_frame(frames, steps, [argmax3(f[2]) for f in frames]), truth)
    figures = {name: s.figures() for name, s in scores.items()}
    if args.json:
        print(json.dumps({"files": len(files), "paper_mismatches": mismatches, "rules": figures}, indent=2))
    else:
        first = figures["exohal filter (default)"]
        print(f"{len(files)} sequences, {first['steady']} steady and {first['transitions']} transition decisions")
        print(f"{'rule':<26} {'steady':>7} {'transitions':>11}   precision IS / LG / DS")
        for name, f in figures.items():
            p = f["precision_pct"]
            print(f"{name:<26} {f['steady_pct']:6.2f} % {f['transition_pct']:9.2f} %   {p['IS']:5.1f} / {p['LG']:5.1f} / {p['DS']:5.1f} %")
        print(f"exohal's paper rule against Eq. (10) written here: {mismatches} decisions differ")
    if mismatches:
        sys.exit(1)


if __name__ == "__main__":
    main()
