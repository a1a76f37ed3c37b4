"""Every screen of the training window as PNG, for docs/ui.md: a real simulated session.

    .venv/bin/python tools/ui_screens.py OUT [--window 1280x720] [--data-dir DIR]

Runs ``dojo train`` headless on the bundled kick combination (calibration, T-pose,
countdown, practice with its moves, results, progress, saved by ``--frames-dir``), a
paused front kick seen from the side, and draws the routine menu the way ``dojo train``
without ``--routine`` shows it. The first run in a data folder calibrates the simulated
studio (about a minute).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from content.loader import BUNDLED_CONTENT, load_folders
from trainer.arg_types import window_size
from trainer.cli import main
from trainer.ui.snapshots import MenuSnapshot


def _menu(out: Path, size: tuple[int, int]) -> None:
    from trainer.ui.window import Window

    routines = sorted(load_folders([BUNDLED_CONTENT]).routines, key=lambda r: (r.style, r.title))
    items = tuple(f"{r.title}  ({r.style}, {r.duration_s:.0f} s)" for r in routines)
    with Window(size, headless=True) as window:
        window.draw(MenuSnapshot("Choose a routine", items, 2, "Ana"))
        window.save_png(out / "menu.png")


def _paused_side_view(out: Path, size: tuple[int, int]) -> None:
    """A practice frame of the front kick from the side, paused by a raised hand."""
    from trainer.ui.bench import sample_practice
    from trainer.ui.window import Window

    snap = dataclasses.replace(
        sample_practice(45),
        routine_title="Front kick (ap chagi), both legs",
        context="Part 1 of 5: front right kick - rep 2 of 3 - half speed",
        paused=True,
        paused_by="gesture",
        gesture_progress=0.6,
        view="side",
        beat=3,
        bpm=30.0,
        missing_sensors=(),
    )
    with Window(size, headless=True) as window:
        window.draw(snap)
        window.save_png(out / "practice-paused.png")


def run(out: Path, size: tuple[int, int], data_dir: Path) -> None:
    window = f"{size[0]}x{size[1]}"
    for routine in ("tkd-kick-combination", "tkd-side-kick"):
        args = ["train", "--student", "Ana", "--routine", routine, "--headless", "--fast"]
        args += ["--window", window, "--data-dir", str(data_dir)]
        args += ["--frames-dir", str(out / routine)]
        if main(args) != 0:
            raise SystemExit(f"dojo train --routine {routine} failed")
    _menu(out, size)
    _paused_side_view(out, size)
    print(f"screens in {out}")


def cli() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="a folder for the PNG files")
    parser.add_argument("--window", type=window_size, default=(1280, 720), metavar="WxH")
    parser.add_argument("--data-dir", type=Path, help="the data folder (default OUT/data)")
    args = parser.parse_args()
    run(args.out, args.window, args.data_dir or args.out / "data")


if __name__ == "__main__":
    cli()
