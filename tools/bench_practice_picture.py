"""One practice picture with and without its context line and coming-move inset, drawn
alternately in one process (medians of --draws each): what those parts cost the live loop.

    python3 tools/bench_practice_picture.py [--draws 300] [--size 1280x720]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from capture.poses import standing_pose, t_pose_joints
from trainer.ui import screens
from trainer.ui._pygame import pygame
from trainer.ui.snapshots import LIMBS, PracticeSnapshot


def snapshot(full: bool) -> PracticeSnapshot:
    extra: dict[str, object] = {}
    if full:
        extra = dict(
            context="Part 1 of 3: front kick, right leg - rep 1 of 3 - half speed",
            next_joints=t_pose_joints(1.8),
            next_name="front kick, right leg",
            next_in_s=2.4,
        )
    return PracticeSnapshot(
        "Taegeuk Il Jang", 12.0, 48.0, standing_pose(1.8), t_pose_joints(1.65),
        dict.fromkeys(LIMBS, 95.0), 88.0, 240.0, False, False, 1.0, **extra,  # type: ignore[arg-type]
    )  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=300, help="draws of each picture (300)")
    parser.add_argument("--size", default="1280x720", help="window size WxH (1280x720)")
    args = parser.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    pygame.init()
    surface = pygame.Surface((w, h))
    plain, full = snapshot(False), snapshot(True)
    times: dict[bool, list[float]] = {False: [], True: []}
    for i in range(args.draws):
        for which in (False, True) if i % 2 else (True, False):
            start = time.perf_counter()
            screens.draw(surface, full if which else plain)
            times[which].append(time.perf_counter() - start)
    without, with_parts = statistics.median(times[False]), statistics.median(times[True])
    print(
        f"practice picture at {w}x{h}: {1e3 * without:.2f} ms without the context line and "
        f"the coming move, {1e3 * with_parts:.2f} ms with them (medians of {args.draws})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
