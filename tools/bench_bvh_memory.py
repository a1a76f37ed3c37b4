"""Peak memory of importing a long BVH take, against the file's size.

    python3 tools/bench_bvh_memory.py --out DIR [--repeat 70] [--runs 3]

Writes DIR/long.bvh: the bundled CMU salsa take (2,242 frames) repeated ``--repeat``
times (70: 156,940 frames, 202 MB, 22 minutes at 120 fps), then runs, each in a fresh
process and a fresh library under DIR, ``dojo expert import`` of it and the reading alone
(``expert_db.importer.load_source``). Prints each run's peak resident memory, its ratio to
the file's size, and the time; then the medians. The bare interpreter with the same
imports is measured in the same run, as the floor under both.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TAKE = ROOT / "assets" / "clips" / "61_01_scaled.bvh"
MB = 1024 * 1024

# Each child prints its own peak resident set (ru_maxrss, KiB on Linux) as its last line.
PEAK = "import resource; print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)"
CHILDREN = {
    "interpreter and imports only": (
        "import expert_db.importer, trainer.cli, trainer.commands.expert\n" + PEAK
    ),
    "read (load_source)": (
        "import sys\nfrom expert_db.importer import load_source\n"
        "load_source(sys.argv[1], fps=60.0)\n" + PEAK
    ),
    "dojo expert import": (
        "import sys\nfrom trainer.cli import main\n"
        "assert main(['expert', 'import', sys.argv[1], '--title', 'long', '--style', 'dance',"
        " '--fps', '60', '--data-dir', sys.argv[2]]) == 0\n" + PEAK
    ),
}


def write_long_take(path: Path, repeat: int) -> None:
    lines = TAKE.read_text().splitlines()
    at = lines.index("MOTION")
    head, frames = lines[:at], lines[at + 3 :]
    block = "\n".join(frames) + "\n"
    with path.open("w") as f:
        f.write("\n".join(head) + f"\nMOTION\nFrames: {len(frames) * repeat}\n")
        f.write("Frame Time: 0.008333\n")
        for _ in range(repeat):
            f.write(block)


def run_child(code: str, take: Path, library: Path) -> tuple[int, float]:
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", code, str(take), str(library)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"bench_bvh_memory: a child failed:\n{done.stderr}")
    return int(done.stdout.strip().splitlines()[-1]), seconds


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="folder for the long take and libraries")
    parser.add_argument("--repeat", type=int, default=70, help="copies of the take (70)")
    parser.add_argument("--runs", type=int, default=3, help="runs of each child (3)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    take = out / "long.bvh"
    write_long_take(take, args.repeat)
    size = take.stat().st_size
    print(f"{take}: {size / MB:.1f} MiB")
    medians: dict[str, tuple[float, float]] = {}
    for name, code in CHILDREN.items():
        peaks: list[float] = []
        times: list[float] = []
        for i in range(args.runs):
            peak, seconds = run_child(code, take, out / f"library-{name[:4]}-{i}")
            peaks.append(peak)
            times.append(seconds)
            print(f"  {name}: {peak / MB:.0f} MiB ({peak / size:.2f}x the file), {seconds:.1f} s")
        medians[name] = (statistics.median(peaks), statistics.median(times))
    print("\n| step | peak resident memory | x the file | time |")
    print("| --- | --- | --- | --- |")
    for name, (median_peak, median_s) in medians.items():
        print(
            f"| {name} | {median_peak / MB:.0f} MiB | {median_peak / size:.2f} | {median_s:.1f} s |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
