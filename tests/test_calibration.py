"""Calibration end to end through the command line: simulate the wand, calibrate, check."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import ASSETS

from capture.calibration.file import load_calibration
from capture.calibration.solve import verdict
from trainer.cli import main

CLIP = str(ASSETS / "clips" / "Seq1_1.csv")


def test_calibrate_recovers_the_true_poses(
    wand_recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "calibration.toml"
    capsys.readouterr()
    assert main(["calibrate", str(wand_recording), "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    rows = {r["sensor"]: r for r in report["sensors"]}
    assert set(rows) == {"front", "left", "back", "right"}
    for row in rows.values():
        # A short wand phase (6 s, ~120 samples): looser than the 300-sample figures.
        assert row["truth_rotation_deg"] < 0.5 and row["truth_translation_mm"] < 10.0
        assert row["samples"] >= 60 and row["residual_mm"] < 10.0
    assert 1.0 < report["reference_height_m"] < 1.25  # the front sensor stands at ~1.1 m
    cal = load_calibration(out, known_sensors=["front", "left", "back", "right"])
    assert cal.reference_sensor == "front" and cal.recording == "wand.mcap"
    # The saved front sensor sits on the +z axis, 2.5 m out, looking toward the origin.
    front = cal.world_from_sensor("front")
    assert abs(front[0, 3]) < 0.01 and 2.3 < front[2, 3] < 2.7 and front[2, 2] < -0.9


def test_existing_file_kept_without_force(
    wand_recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "calibration.toml"
    out.write_text("my old calibration")
    assert main(["calibrate", str(wand_recording), "--out", str(out)]) == 1
    assert "--force" in capsys.readouterr().err
    assert out.read_text() == "my old calibration"


def test_recording_without_depth_is_refused_and_nothing_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = tmp_path / "skeletons.mcap"
    assert (
        main(
            [
                "studio",
                "simulate",
                "--motion",
                CLIP,
                "--layout",
                "four",
                "--seconds",
                "1",
                "--out",
                str(rec),
            ]
        )
        == 0
    )
    out = tmp_path / "calibration.toml"
    assert main(["calibrate", str(rec), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "no depth frames" in err and "sensor front" in err
    assert not out.exists()


def test_verdict_thresholds() -> None:
    assert verdict(3.0, 280) == "good"
    assert verdict(6.0, 280) == "check"
    assert verdict(3.0, 150) == "check"
    assert verdict(12.0, 280) == "redo"
    assert verdict(3.0, 50) == "redo"
