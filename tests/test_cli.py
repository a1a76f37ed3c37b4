"""The dojo command line, run in-process on real clips."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import ASSETS, DATA

from capture.recording.reader import Recording
from trainer.cli import build_parser, main

CLIP = str(ASSETS / "clips" / "Seq1_1.csv")


@pytest.mark.parametrize(
    "argv",
    [
        [],
        ["demo"],
        ["studio"],
        ["studio", "simulate"],
        ["studio", "inspect"],
        ["studio", "error-model"],
        ["bench"],
        ["bench", "studio"],
    ],
)
def test_every_command_has_help(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args([*argv, "--help"])
    assert exit_info.value.code == 0
    assert "usage: dojo" in capsys.readouterr().out


def test_simulate_then_inspect(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "rec.mcap"
    argv = [
        "studio",
        "simulate",
        "--motion",
        CLIP,
        "--layout",
        "four",
        "--seconds",
        "3",
        "--out",
        str(out),
        "--seed",
        "2",
    ]
    assert main(argv) == 0
    assert "wrote" in capsys.readouterr().out
    rec = Recording(out)
    assert set(rec.sensor_ids) == {"front", "left", "back", "right"}
    assert rec.has_truth and rec.true_sensor_poses is not None
    assert rec.metadata["seed"] == "2" and rec.metadata["layout"] == "four"

    assert main(["studio", "inspect", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    text = json.dumps(summary)
    for sensor in ("front", "left", "back", "right"):
        assert sensor in text
    # Never overwrites what was recorded.
    before = out.read_bytes()
    assert main(argv) == 1
    assert "exists" in capsys.readouterr().err
    assert out.read_bytes() == before


def test_error_model_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["studio", "error-model", "--motion", CLIP, "--layout", "four", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [s["sensor"] for s in report["sensors"]] == ["front", "left", "back", "right"]
    back = next(s for s in report["sensors"] if s["sensor"] == "back")
    assert back["swapped_share"] > 0.8
    assert report["pooled_tracked"]["front"]["torso"]["rms_cm"] < 8.0


def test_bad_inputs_give_one_line_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT hip\n{\n")
    assert (
        main(["studio", "simulate", "--motion", str(bad), "--out", str(tmp_path / "x.mcap")]) == 1
    )
    err = capsys.readouterr().err
    assert "bad.bvh" in err and "Traceback" not in err
    assert main(["studio", "inspect", str(tmp_path / "missing.mcap")]) == 1
    assert "missing.mcap" in capsys.readouterr().err
    assert main(["studio", "error-model", "--motion", CLIP, "--layout", "nine"]) == 1
    assert "unknown layout" in capsys.readouterr().err
    empty = DATA / "precog_fight" / "Seq2_10.csv"
    if not empty.exists():
        pytest.skip("real data not found")
    with pytest.warns(UserWarning):
        argv = ["studio", "simulate", "--motion", str(empty), "--out", str(tmp_path / "e.mcap")]
        assert main(argv) == 1
    assert "no frame with a tracked body" in capsys.readouterr().err


def test_fresh_library_lists_the_bundled_clips_and_content(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = str(tmp_path / "data")
    assert main(["expert", "list", "--json", "--data-dir", data]) == 0
    out = capsys.readouterr().out
    clips = json.loads(out[out.index("[") :])
    titles = " ".join(c["title"] for c in clips)
    assert len(clips) >= 10 and "Front kick" in titles and "Salsa" in titles and "walk" in titles
    assert main(["content", "list", "--json", "--data-dir", data]) == 0
    listing = json.loads(capsys.readouterr().out)
    routine_ids = {r["id"] for r in listing["routines"]}
    assert {"salsa-basic", "styled-walk", "tkd-front-kick", "tkd-side-kick"} <= routine_ids
    assert "tkd-punch-combination" in routine_ids


def test_a_reader_that_goes_away_is_no_traceback() -> None:
    """``dojo score A B | head -0``: the pipe closes before the report is written."""
    import subprocess
    import sys

    clip = str(ASSETS / "clips" / "Seq1_1.csv")
    proc = subprocess.Popen(
        [sys.executable, "-m", "trainer.cli", "score", clip, clip],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=Path(__file__).resolve().parents[1],
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader is gone before the report is printed
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141
    assert "Traceback" not in err and "BrokenPipe" not in err, err


def test_the_command_shows_warnings_as_one_line(tmp_path: Path) -> None:
    """A cut-off recording warns as ``dojo: warning: ...``, not with Python's source line."""
    import subprocess
    import sys

    full = tmp_path / "full.mcap"
    argv = ["studio", "simulate", "--motion", CLIP, "--layout", "four", "--seconds", "1"]
    assert main([*argv, "--out", str(full)]) == 0
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    proc = subprocess.run(
        [sys.executable, "-m", "trainer.cli", "studio", "inspect", str(cut)],
        capture_output=True,
        text=True,
        cwd=Path(__file__).resolve().parents[1],
        timeout=60,
    )
    warned = [line for line in proc.stderr.splitlines() if "warning" in line.lower()]
    assert warned and all(line.startswith("dojo: warning: ") for line in warned), proc.stderr
    assert "Warning:" not in proc.stderr and "Recording(" not in proc.stderr


def test_every_command_s_help_renders() -> None:
    """argparse formats help with %: a help text with a stray percent sign breaks --help."""
    import argparse

    from trainer.cli import build_parser

    def walk(parser: argparse.ArgumentParser) -> int:
        assert parser.format_help()
        count = 1
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                count += sum(walk(p) for p in set(action.choices.values()))
        return count

    assert walk(build_parser()) > 30


def test_motion_takes_a_library_clip_by_name_id_or_clip_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from expert_db.clip_file import is_clip_file
    from trainer.errors import UserError
    from trainer.library import open_library
    from trainer.motion_input import load_motion

    library = tmp_path / "library"
    monkeypatch.setenv("DOJO_DATA_DIR", str(library))
    by_name = load_motion("precog-front-kick-p3")  # a bundled clip, seeded on first use
    with open_library(library) as store:
        clip_id = store.resolve_id("precog-front-kick-p3")
        clip_file = store.path_of(clip_id)
    assert is_clip_file(clip_file)
    by_id = load_motion(clip_id[:8])
    by_file = load_motion(clip_file)
    assert by_name.frame_count == by_id.frame_count == by_file.frame_count > 0
    out = tmp_path / "kick.mcap"
    argv = ["studio", "simulate", "--motion", "precog-front-kick-p3", "--layout", "four"]
    assert main([*argv, "--seconds", "0.5", "--out", str(out)]) == 0
    assert out.is_file()
    capsys.readouterr()
    assert (
        main(["studio", "simulate", "--motion", "no-such-clip", "--out", str(tmp_path / "x.mcap")])
        == 1
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        len(err) == 1 and "'no-such-clip': no such motion file, recording or library clip" in err[0]
    )
    with pytest.raises(UserError, match=r"missing\.bvh: no such motion file"):
        load_motion(tmp_path / "missing.bvh")
    with pytest.raises(UserError, match="carries its own frame rate"):
        load_motion(clip_file, fps=60.0)
