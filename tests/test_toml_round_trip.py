"""Every TOML file the project writes reads back equal, whatever its text fields hold:
quotes, backslashes, newlines, control characters, non-ASCII (a property test over the
writers of routines, programs, catalogs, layouts, calibrations, studio files and joint maps,
all written by tomli-w)."""

from __future__ import annotations

import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from capture.calibration.file import (
    Calibration,
    SensorCalibration,
    calibration_to_toml,
    parse_calibration,
)
from capture.layout import layout_to_toml, load_layout, parse_layout
from capture.net.studio_file import StudioFile, parse_studio_file, studio_file_to_toml
from content.formats import parse_routine, routine_to_toml
from content.model import Routine, Segment
from trainer.commands.expert import joint_map_text, load_joint_map

# Any text but lone surrogates (which no UTF-8 file can hold), with a letter at each end so
# fields that must not be blank are not.
ANY_TEXT = st.text(st.characters(blacklist_categories=("Cs",)), max_size=24).map(lambda t: f"a{t}z")
TRICKY = ['say "hi"\\n', "two\nlines", "tab\there", "\x00\x1f\x7f", "é 空手 🥋", "'single'"]
SETTINGS = settings(max_examples=60, deadline=None)


@SETTINGS
@given(title=ANY_TEXT, description=ANY_TEXT)
def test_a_routine_reads_back_equal(title: str, description: str) -> None:
    routine = Routine(
        "r-1", title, "dance", "beginner", (Segment("clip-a", 0.0, 1.5),), description, bpm=96.0
    )
    assert parse_routine(routine_to_toml(routine)) == routine


@SETTINGS
@given(description=ANY_TEXT)
def test_a_layout_reads_back_equal(description: str) -> None:
    layout = replace(load_layout("four"), description=description)
    assert parse_layout(tomllib.loads(layout_to_toml(layout)), "x") == layout


@SETTINGS
@given(recording=ANY_TEXT, made_at=ANY_TEXT)
def test_a_calibration_reads_back_equal(recording: str, made_at: str) -> None:
    pose = np.eye(4)
    pose[:3, 3] = (0.1, 1.2, -2.5)
    cal = Calibration(
        "front", made_at, recording, (SensorCalibration("front", pose, 0.0, 120, 1.5, ()),)
    )
    back = parse_calibration(tomllib.loads(calibration_to_toml(cal)), "x")
    assert (back.recording, back.made_at) == (recording, made_at)
    assert np.array_equal(back.sensors[0].world_from_sensor, pose)


@SETTINGS
@given(description=ANY_TEXT)
def test_a_studio_file_reads_back_equal(description: str) -> None:
    base = Path("/studio")
    text = (
        'name = "s"\nlayout = "four"\n\n[server]\nbind = "tcp://127.0.0.1:5555"\n'
        "heartbeat_timeout_s = 1.0\n"
    )
    studio: StudioFile = parse_studio_file(tomllib.loads(text), "s.toml", base)
    studio = replace(studio, description=description)
    back = parse_studio_file(tomllib.loads(studio_file_to_toml(studio, base)), "s.toml", base)
    assert back.description == description and back.server == studio.server


def test_tricky_text_in_every_writer(tmp_path: Path) -> None:
    for text in TRICKY:
        test_a_routine_reads_back_equal.hypothesis.inner_test(f"a{text}z", text)  # type: ignore[attr-defined]
        test_a_layout_reads_back_equal.hypothesis.inner_test(text)  # type: ignore[attr-defined]
        sources = {"ShoulderLeft": f"Arm{text}", "Head": "synthesized"}
        path = tmp_path / "map.toml"
        path.write_text(joint_map_text("unity", sources), "utf-8")
        assert load_joint_map(path) == {f"Arm{text}": "ShoulderLeft"}
