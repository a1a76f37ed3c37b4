"""Wall time of the README's two commands from a fresh clone, as a new user runs them.

    python3 tools/bench_commands.py --out DIR [--runs 3]

Each run clones this checkout's HEAD into DIR/run-N/main (with ``shared`` beside it linked
to this checkout's ``../shared``, where the tests find the recordings, as CI has), then
times three steps there: the install (``make .venv/.installed``: a new venv from the lock,
with pip's cache off so every package is downloaded as on a new machine), ``make demo``
after it and ``make test`` after it. Prints each run and the medians as a BENCHMARKS.md
table. DIR must be new or empty.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STEPS = (
    ("install", ["make", ".venv/.installed"]),
    ("make demo", ["make", "demo"]),
    ("make test", ["make", "test"]),
)


def timed(argv: list[str], cwd: Path, log: Path) -> float:
    env = {**os.environ, "PIP_NO_CACHE_DIR": "1"}
    start = time.perf_counter()
    with log.open("w") as out:
        done = subprocess.run(argv, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"bench_commands: {' '.join(argv)} failed in {cwd}; see {log}")
    return seconds


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, type=Path, help="a new or empty folder")
    parser.add_argument("--runs", type=int, default=3, help="fresh clones to time (default 3)")
    args = parser.parse_args()
    out: Path = args.out
    if out.exists() and any(out.iterdir()):
        print(f"bench_commands: error: {out} is not empty", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    times: dict[str, list[float]] = {name: [] for name, _ in STEPS}
    for run in range(1, args.runs + 1):
        clone = out / f"run-{run}" / "main"
        subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        if (ROOT.parent / "shared").is_dir():
            (clone.parent / "shared").symlink_to(ROOT.parent / "shared")
        for name, argv in STEPS:
            seconds = timed(argv, clone, out / f"run-{run}-{name.replace(' ', '-')}.log")
            times[name].append(seconds)
            print(f"run {run}: {name:10s} {seconds:7.1f} s", flush=True)
    print(f"\n| step (commit {commit}, {args.runs} fresh clones) | median | runs |")
    print("| --- | --- | --- |")
    for name, values in times.items():
        runs = ", ".join(f"{v:.0f}" for v in values)
        print(f"| {name} | {statistics.median(values):.0f} s | {runs} s |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
