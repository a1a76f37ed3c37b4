"""One contract, every sensor source: the simulated studio and a replay of its recording."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from source_contract import check_source_contract

from capture.clip import MotionClip
from capture.frames import SkeletonFrame
from capture.layout import load_layout
from capture.recording.replay import ReplaySource
from capture.recording.writer import RecordingWriter
from capture.sim.studio import SimulatedStudio, SimulationConfig
from capture.source import SensorSource

# Short, with every kind of frame: background, wand-phase depth, body depth, skeletons.
CONFIG = SimulationConfig(
    seconds=2.0,
    seed=3,
    depth="calibration",
    wand=True,
    wand_seconds=0.3,
    calibration_pose_seconds=0.3,
)


@pytest.fixture(scope="module")
def studio(precog_kicks: MotionClip) -> SimulatedStudio:
    return SimulatedStudio(precog_kicks, load_layout("four"), CONFIG)


@pytest.fixture(scope="module")
def recording(studio: SimulatedStudio, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("contract") / "rec.mcap"
    with RecordingWriter(
        path, studio.sensors(), true_sensor_poses=studio.true_world_from_sensor
    ) as writer:
        for truth in studio.truth():
            writer.write_truth(truth)
        for frame in studio.frames():
            writer.write(frame)
    return path


@pytest.fixture(params=["simulated", "replay"])
def source(
    request: pytest.FixtureRequest, studio: SimulatedStudio, recording: Path
) -> SensorSource:
    return studio if request.param == "simulated" else ReplaySource(recording)


def test_source_contract(source: SensorSource) -> None:
    check_source_contract(source)


def test_replay_yields_exactly_what_the_simulator_yielded(
    studio: SimulatedStudio, recording: Path
) -> None:
    original = list(studio.frames())
    replayed = list(ReplaySource(recording).frames())
    assert len(original) == len(replayed)
    assert sum(not isinstance(f, SkeletonFrame) for f in original) > 4  # depth was included
    for a, b in zip(original, replayed, strict=True):
        assert type(a) is type(b) and a.sensor_id == b.sensor_id
        assert (a.frame_index, a.device_time_ns, a.host_time_ns) == (
            b.frame_index,
            b.device_time_ns,
            b.host_time_ns,
        )
        if isinstance(a, SkeletonFrame) and isinstance(b, SkeletonFrame):
            assert np.array_equal(a.joints_in_sensor, b.joints_in_sensor, equal_nan=True)
            assert np.array_equal(a.tracking, b.tracking)
        else:
            assert np.array_equal(a.depth_mm, b.depth_mm)  # type: ignore[union-attr]
