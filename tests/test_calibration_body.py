"""Calibration from the body: a simulated studio's sensors found from half a minute of a
real salsa take, no wand; time offsets of seconds found too; bad input named."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from capture.calibration.body import BodyFrames, body_frames, calibrate_from_body, solve_from_body
from capture.errors import CalibrationError
from capture.frames import SkeletonFrame
from capture.geometry import invert_pose
from capture.layout import load_layout
from capture.rigid import pose_difference
from capture.sim.studio import SimulatedStudio, SimulationConfig
from trainer.cli import main
from trainer.motion_input import load_motion
from trainer.paths import DEMO_CLIP, DEMO_CLIP_FPS


@pytest.fixture(scope="module")
def studio() -> SimulatedStudio:
    clip = load_motion(str(DEMO_CLIP), DEMO_CLIP_FPS)
    config = SimulationConfig(seconds=32.0, seed=2, tpose_seconds=2.0)
    return SimulatedStudio(clip, load_layout("four"), config)


def frames_of(studio: SimulatedStudio) -> dict[str, BodyFrames]:
    return body_frames(f for f in studio.frames(("skeleton",)) if isinstance(f, SkeletonFrame))


def test_poses_and_time_offsets_from_the_body(studio: SimulatedStudio) -> None:
    truth = studio.true_world_from_sensor
    latency = {sid: run.clock.latency_s for sid, run in studio.runs.items()}
    solved = solve_from_body(frames_of(studio), "front")
    for sid, s in solved.items():
        true_rel = invert_pose(truth["front"]) @ truth[sid]
        rot, trans = pose_difference(s.ref_from_sensor, true_rel)
        # Regression bounds, looser than the goals dojo eval calibration --from-body reports.
        assert rot < 1.5 and trans < 60.0, (sid, rot, trans)
        assert abs(s.time_offset_ms - 1e3 * (latency[sid] - latency["front"])) < 10.0, sid
    assert solved["back"].swapped_share > 0.5  # the back sensor sees the back: labels crossed


def test_a_file_started_seconds_late_is_found(studio: SimulatedStudio) -> None:
    frames = frames_of(studio)
    late = frames["left"]
    frames["left"] = replace(late, host_ns=late.host_ns + 1_300_000_000)
    solved = solve_from_body(frames, "front")
    latency = {sid: run.clock.latency_s for sid, run in studio.runs.items()}
    true_ms = 1300.0 + 1e3 * (latency["left"] - latency["front"])
    assert abs(solved["left"].time_offset_ms - true_ms) < 10.0


def test_the_calibration_file_and_the_verdicts(
    studio: SimulatedStudio, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from capture.recording.writer import RecordingWriter

    rec = tmp_path / "body.mcap"
    with RecordingWriter(
        rec, studio.sensors(), true_sensor_poses=studio.true_world_from_sensor
    ) as w:
        for f in studio.frames(("skeleton",)):
            w.write(f)
    out = tmp_path / "cal.toml"
    assert main(["calibrate", "--from-body", str(rec), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "verdict (from the body)" in text and out.is_file()
    outcome = calibrate_from_body(frames_of(studio), "front")
    assert {s.verdict for s in outcome.sensors} == {"good"}
    assert 0.8 < outcome.sensor_height_m < 1.6


def test_a_sensor_that_never_sees_a_body_is_named(studio: SimulatedStudio) -> None:
    frames = frames_of(studio)
    blind = frames["right"]
    frames["right"] = replace(blind, states=np.zeros_like(blind.states))
    with pytest.raises(CalibrationError, match="sensor right never tracked a body"):
        solve_from_body(frames, "front")
