#!/usr/bin/env python3
"""Gait phase on real hip angles: exohal's estimator against a plain adaptive
oscillator, on the treadmill and stop-go walks of the PyPI package
`ao-compensation-model` 0.1.6 (MIT licence; TUM).

Each of its files has the hip angle (`Hip_x`, rad) sampled unevenly at 75-95
Hz, a target phase from gait events (`target_cos`, `target_sin`,
`target_omega`) and the output of a plain adaptive oscillator recorded with
it (`GP_AO`, rad). For each file this script runs `exohal phase --input` on
the hip angle and scores both phases the same way:

    the circular RMS of (phase - target) after removing its constant
    offset (the circular mean), over the rows after the first 20 % of the
    file where target_omega > 0.5, in % of the gait cycle.

It finds the package where pip installed it, or fetches it
(`pip download --no-deps ao-compensation-model==0.1.6`) into --cache.
Only subject H's files are scored unless --subjects says otherwise: subject
J's are kept for evaluation, and nobody tunes on them.

    bench/phase_real.py [--exohal target/release/exohal] [--json] [-- ARGS]

ARGS after `--` go to `exohal phase` (e.g. `-- --psi paper`). Standard
library only.
"""

import argparse
import csv
import importlib.util
import json
import math
import os
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

PACKAGE = "ao-compensation-model"
VERSION = "0.1.6"
FILES = {
    "H": ["H_3km", "H_4km", "H_5km", "H_LG_stopgo"],
    "J": ["J_4km", "J_5km", "J_4km_stopgo", "J_LG_stopgo"],
}
ROOT = Path(__file__).resolve().parent.parent


def dataset_dir(cache: Path) -> Path:
    """The package's dataset/training folder: where pip installed it, else
    from the wheel in `cache` (downloaded when absent)."""
    spec = importlib.util.find_spec("ao_compensation_model")
    if spec is not None and spec.submodule_search_locations:
        for location in spec.submodule_search_locations:
            folder = Path(location) / "dataset" / "training"
            if folder.is_dir():
                return folder
    cache.mkdir(parents=True, exist_ok=True)
    wheels = sorted(cache.glob(f"ao_compensation_model-{VERSION}-*.whl"))
    if not wheels:
        subprocess.run(
            [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps",
             f"{PACKAGE}=={VERSION}", "-d", str(cache)],
            check=True,
        )
        wheels = sorted(cache.glob(f"ao_compensation_model-{VERSION}-*.whl"))
    if not wheels:
        raise SystemExit(f"no wheel of {PACKAGE} {VERSION} in {cache}")
    folder = cache / f"ao_compensation_model-{VERSION}"
    if not (folder / "ao_compensation_model").is_dir():
        with zipfile.ZipFile(wheels[0]) as wheel:
            wheel.extractall(folder)
    return folder / "ao_compensation_model" / "dataset" / "training"


def read_rows(path: Path):
    """(t_s, hip_rad, gp_ao_rad, target_rad, target_omega) per row; the
    clock time of day in `Time` becomes seconds from the first row (across
    midnight too)."""
    rows = []
    day = 0.0
    last = None
    with path.open(newline="") as f:
        for row in csv.DictReader(f, delimiter=";"):
            h, m, s = row["Time"].split(":")
            clock = int(h) * 3600 + int(m) * 60 + float(s)
            if last is not None and clock + day < last - 43200:
                day += 86400.0
            t = clock + day
            last = t
            rows.append((
                t,
                float(row["Hip_x"]),
                float(row["GP_AO"]),
                math.atan2(float(row["target_sin"]), float(row["target_cos"])),
                float(row["target_omega"]),
            ))
    t0 = rows[0][0]
    return [(t - t0, *rest) for (t, *rest) in rows]


def wrap(x: float) -> float:
    """Into (-pi, pi]."""
    return math.atan2(math.sin(x), math.cos(x))


def score(phases, targets, scored) -> float:
    """Circular RMS of phase - target, after removing its circular mean, over
    the `scored` rows, in % of the cycle."""
    errors = [wrap(p - t) for p, t, keep in zip(phases, targets, scored) if keep]
    if not errors:
        return float("nan")
    offset = math.atan2(sum(math.sin(e) for e in errors), sum(math.cos(e) for e in errors))
    rms = math.sqrt(sum(wrap(e - offset) ** 2 for e in errors) / len(errors))
    return 100.0 * rms / (2.0 * math.pi)


def run_exohal(exohal: str, rows, extra) -> dict:
    """exohal phase on the hip angle: φ and the step starts by time."""
    with tempfile.TemporaryDirectory() as tmp:
        source = Path(tmp) / "hip.csv"
        with source.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["t_s", "hip_deg"])
            for t, hip, *_ in rows:
                w.writerow([f"{t:.6f}", repr(math.degrees(hip))])
        done = subprocess.run(
            [exohal, "phase", "--input", str(source), *extra],
            check=True, capture_output=True, text=True,
        )
    out = {}
    reader = csv.DictReader(done.stdout.splitlines())
    for r in reader:
        out[r["t_s"]] = (float(r["phase_rad"]), r["step_start"] == "1", float(r["phase1_rad"]))
    return out


def evaluate(exohal: str, path: Path, extra) -> dict:
    rows = read_rows(path)
    by_time = run_exohal(exohal, rows, extra)
    start = len(rows) // 5
    phases, phase1s, ao, targets, scored, steps = [], [], [], [], [], 0
    for i, (t, _hip, gp_ao, target, omega) in enumerate(rows):
        key = f"{t:.6f}"
        if key not in by_time:
            continue  # a row exohal skipped (time not increasing)
        phase, step, phase1 = by_time[key]
        phases.append(phase)
        phase1s.append(phase1)
        ao.append(gp_ao)
        targets.append(target)
        scored.append(i >= start and omega > 0.5)
        steps += step
    return {
        "rows": len(rows),
        "scored": sum(scored),
        "steps": steps,
        "exohal": score(phases, targets, scored),
        "exohal_phase1": score(phase1s, targets, scored),
        "plain_ao": score(ao, targets, scored),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--exohal", default=str(ROOT / "target" / "release" / "exohal"),
                    help="the exohal binary (default: target/release/exohal)")
    ap.add_argument("--cache", default=os.environ.get("EXOHAL_DATA_CACHE", str(Path(tempfile.gettempdir()) / "exohal-phase-real")),
                    help="where to download and unpack the package when pip has not installed it")
    ap.add_argument("--subjects", default="H", help="comma list of subjects (H; J is held out)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    ap.add_argument("extra", nargs="*", help="arguments for exohal phase, after --")
    args = ap.parse_args()
    folder = dataset_dir(Path(args.cache))
    results = {}
    for subject in args.subjects.split(","):
        for name in FILES[subject.strip()]:
            path = folder / f"training_data_{name}_target.csv"
            results[name] = evaluate(args.exohal, path, args.extra)
    if args.json:
        print(json.dumps({"package": f"{PACKAGE}=={VERSION}", "files": results}, indent=1))
        return
    print(f"phase error, % of the cycle (circular RMS after the constant offset; rows after the first 20 %, target_omega > 0.5); {PACKAGE} {VERSION}")
    print("| file | exohal | plain AO | exohal / AO | exohal phi1 alone | step starts |")
    print("|---|---|---|---|---|---|")
    for name, r in results.items():
        print(f"| {name} | {r['exohal']:.2f} | {r['plain_ao']:.2f} | {r['exohal'] / r['plain_ao']:.2f} | {r['exohal_phase1']:.2f} | {r['steps']} |")


if __name__ == "__main__":
    main()
