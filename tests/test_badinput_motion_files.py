"""Every command that reads a motion file, on every bad file of a suite: one line on
stderr naming the file, no traceback, exit status 1, and nothing imported (issue 19, item 7).

The suite holds files that are not motion files at all, broken ones, and well-formed ones
that cannot be a person's motion (a root at 1e30 or 1e300, a skeleton 4 cm tall).
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

import pytest
from conftest import DATA

from trainer.cli import main
from trainer.library import open_store

ROOT = Path(__file__).resolve().parents[1]
CMU = ROOT / "assets" / "clips" / "61_01_scaled.bvh"
PRECOG = DATA / "precog_fight" / "Seq1_1.csv"
KINECT = next(iter(sorted(DATA.glob("**/KinectReader_joints.csv"))), DATA / "missing.csv")


def _bvh(folder: Path, name: str, head: list[str], frames: list[str]) -> Path:
    path = folder / name
    motion = ["MOTION", f"Frames: {len(frames)}", "Frame Time: 0.016667"]
    path.write_text("\n".join([*head, *motion, *frames]) + "\n")
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("bad")
    lines = CMU.read_text().splitlines()
    m = lines.index("MOTION")
    head, frames = lines[:m], lines[m + 3 : m + 3 + 120]

    def root_at(value: str) -> list[str]:
        return [" ".join([value, *line.split()[1:]]) for line in frames]

    def small(match: re.Match[str]) -> str:
        return "OFFSET " + " ".join(f"{float(v) * 0.03:.6f}" for v in match.groups())

    tiny_head = [re.sub(r"OFFSET (\S+) (\S+) (\S+)", small, line) for line in head]
    out = {
        "ok": _bvh(folder, "ok.bvh", head, frames),
        "empty": folder / "empty.bvh",
        "binary": folder / "binary.bvh",
        "text": folder / "notes.txt",
        "cut in the hierarchy": folder / "cut.bvh",
        "a NaN value": _bvh(folder, "nan.bvh", head, [frames[0].replace(" ", " nan ", 1)]),
        "root at 1e30": _bvh(folder, "far.bvh", head, root_at("1e30")),
        "root at 1e300": _bvh(folder, "overflow.bvh", head, root_at("1e300")),
        "4 cm tall": _bvh(folder, "tiny.bvh", tiny_head, frames),
    }
    out["empty"].write_bytes(b"")
    out["binary"].write_bytes(bytes(range(256)) * 8)
    out["text"].write_text("front kicks, take 2\n")
    out["cut in the hierarchy"].write_text("\n".join(head[: len(head) // 2]) + "\n")
    if PRECOG.is_file():
        precog = PRECOG.read_text().splitlines()
        names = precog[0].split(";")
        short = ";".join(names[:5] + names[6:])
        out["PRECOG without a joint"] = folder / "precog.csv"
        out["PRECOG without a joint"].write_text("\n".join([short, *precog[1:20]]) + "\n")
    if KINECT.is_file():
        rows = KINECT.read_text().splitlines()[:20]
        out["Kinect without a column"] = folder / "kinect.csv"
        cut = [",".join(r.rstrip(",").split(",")[:-4]) for r in rows]
        out["Kinect without a column"].write_text("\n".join(cut) + "\n")
    return out


@pytest.fixture(scope="module")
def library(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("library") / "data"
    with open_store(argparse.Namespace(data_dir=str(folder))):
        pass  # seeded now, so that no command says so on stderr
    return folder


COMMANDS = {
    "score": lambda f, ok, out, d: ["score", str(f), str(ok), "--data-dir", str(d)],
    "studio simulate": lambda f, ok, out, d: [
        "studio", "simulate", "--motion", str(f), "--seconds", "1", "--out", str(out / "s.mcap")
    ],
    "studio error-model": lambda f, ok, out, d: [
        "studio", "error-model", "--motion", str(f), "--seconds", "1"
    ],
    "expert import": lambda f, ok, out, d: [
        "expert", "import", str(f), "--title", "T", "--style", "dance", "--data-dir", str(d)
    ],
}  # fmt: skip
BAD = [
    "empty",
    "binary",
    "text",
    "cut in the hierarchy",
    "a NaN value",
    "root at 1e30",
    "root at 1e300",
    "4 cm tall",
    "PRECOG without a joint",
    "Kinect without a column",
]


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_command_says_one_line_for_every_bad_motion_file(
    command: str, files: dict[str, Path], library: Path, tmp_path: Path, capsys: Any
) -> None:
    clips_before = sorted(p.name for p in (library / "clips").iterdir())
    said: dict[str, str] = {}
    for name in BAD:
        if name not in files:
            continue  # the real data is not beside this clone
        path = files[name]
        argv = COMMANDS[command](path, files["ok"], tmp_path, library)
        code = main(argv)
        err = capsys.readouterr().err
        lines = [line for line in err.splitlines() if line.strip()]
        assert code == 1, f"{name}: exit {code}, stderr {err!r}"
        assert "Traceback" not in err, f"{name}: {err}"
        errors = [line for line in lines if ": error: " in line]
        assert len(errors) == 1 and lines[-1] == errors[0], f"{name}: {lines}"
        assert str(path) in errors[0] or path.name in errors[0], f"{name}: {errors[0]}"
        said[name] = errors[0]
    assert sorted(p.name for p in (library / "clips").iterdir()) == clips_before
    # The implausible ones say why, in the terms of the file.
    assert "beyond any capture volume" in said["root at 1e30"]
    assert "beyond any capture volume" in said["root at 1e300"]
    assert "tall along its bones" in said["4 cm tall"] and "unit" in said["4 cm tall"]
    if "PRECOG without a joint" in said:
        assert "missing: ['ElbowLeft']" in said["PRECOG without a joint"]
    if "Kinect without a column" in said:
        assert "line 1" in said["Kinect without a column"]


def test_the_good_file_of_the_suite_is_read(files: dict[str, Path], library: Path) -> None:
    argv = ["score", str(files["ok"]), str(files["ok"]), "--data-dir", str(library)]
    assert main(argv) == 0
