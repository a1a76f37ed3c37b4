"""Timeline drivers (sim, replay): frames due at zero + host time, late joins, loops, depth."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from capture.clip import MotionClip
from capture.drivers.base import DriverError, Wanted
from capture.drivers.replay import ReplayDriver
from capture.drivers.timeline import LATE_SKIP_NS, TimelinePlayer
from capture.frames import KINECT_V2_DEPTH, DepthFrame, SensorInfo, SkeletonFrame
from capture.layout import load_layout
from capture.recording.writer import RecordingWriter
from capture.sim.driver import SimDriver
from capture.sim.studio import SimulatedStudio, SimulationConfig

ZERO = 5_000_000_000
PERIOD = 33_333_333


def frames(n: int = 10) -> list[SkeletonFrame]:
    joints = np.full((25, 3), np.nan, np.float32)
    return [
        SkeletonFrame("a", i, 1_000 + i * PERIOD, i * PERIOD, False, joints, np.zeros(25, np.uint8))
        for i in range(n)
    ]


def image(i: int) -> np.ndarray:
    return np.full((424, 512), 1000 + i, np.uint16)


def test_frames_come_when_due_on_the_session_clock() -> None:
    p = TimelinePlayer(frames(), 30.0, depth_for=image)
    assert p.read(ZERO, Wanted()) == []  # not started
    p.start(ZERO, ZERO)
    assert p.next_due_ns() == ZERO
    got = p.read(ZERO + 2 * PERIOD, Wanted())
    assert [f.frame_index for f in got] == [0, 1, 2]
    assert [f.host_time_ns for f in got] == [ZERO, ZERO + PERIOD, ZERO + 2 * PERIOD]
    assert p.next_due_ns() == ZERO + 3 * PERIOD
    rest = p.read(ZERO + 10**10, Wanted())
    assert rest == [] and p.skipped == 7 and p.finished  # far too late: skipped, not burst


def test_late_join_plays_from_the_session_time() -> None:
    p = TimelinePlayer(frames(), 30.0)
    now = ZERO + 5 * PERIOD + LATE_SKIP_NS
    p.start(ZERO, now)
    got = p.read(now, Wanted())  # frames up to LATE_SKIP_NS old still go; none before
    assert [f.frame_index for f in got] == list(range(5, 5 + LATE_SKIP_NS // PERIOD + 1))


def test_loop_keeps_indices_and_device_times_increasing() -> None:
    p = TimelinePlayer(frames(4), 30.0, loop=True)
    p.start(ZERO, ZERO)
    got: list[SkeletonFrame] = []
    t = ZERO
    while len(got) < 12:
        got += [f for f in p.read(t, Wanted()) if isinstance(f, SkeletonFrame)]
        t += PERIOD // 2
    assert [f.frame_index for f in got] == list(range(12))
    assert np.all(np.diff([f.device_time_ns for f in got]) > 0)
    assert np.all(np.diff([f.host_time_ns for f in got]) > 0) and not p.finished


def test_depth_at_the_asked_rate_with_the_background_first() -> None:
    p = TimelinePlayer(frames(), 30.0, depth_for=image, background=lambda: image(-1))
    p.start(ZERO, ZERO)
    got = [f for k in range(10) for f in p.read(ZERO + k * PERIOD, Wanted(True, 15.0))]
    depth = [f for f in got if isinstance(f, DepthFrame)]
    assert depth[0].is_background and int(depth[0].depth_mm[0, 0]) == 999
    assert [d.frame_index for d in depth[1:]] == [0, 2, 4, 6, 8]  # every other frame
    assert all(int(d.depth_mm[0, 0]) == 1000 + d.frame_index for d in depth[1:])


def test_sim_driver_plays_its_sensor_of_the_studio(precog_kicks: MotionClip) -> None:
    studio = SimulatedStudio(
        precog_kicks, load_layout("four"), SimulationConfig(seconds=0.5, seed=1)
    )
    driver = SimDriver(studio, "2")
    assert driver.sensor_id == "back" and driver.open().sensor_id == "back"
    expected = [f for f in studio.frames(kinds=("skeleton",)) if f.sensor_id == "back"]
    driver.start(0, 0)
    got = driver.read(10**10 // 10, Wanted(depth=True, depth_fps=30.0))  # the first 0.1 s
    skel = [f for f in got if isinstance(f, SkeletonFrame)]
    assert [f.device_time_ns for f in skel] == [f.device_time_ns for f in expected[: len(skel)]]
    depth = [f for f in got if isinstance(f, DepthFrame)]
    assert depth[0].is_background and depth[0].depth_mm.shape == (424, 512)
    assert len(depth) == len(skel) + 1
    with pytest.raises(DriverError, match="sensors 0-3"):
        SimDriver(studio, "9")


def test_replay_driver_plays_one_sensor_of_a_file(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    sensors = [SensorInfo(s, KINECT_V2_DEPTH) for s in ("a", "b")]
    written: list[SkeletonFrame | DepthFrame] = []
    with RecordingWriter(path, sensors) as writer:
        for sid in ("a", "b"):
            writer.write(DepthFrame(sid, -1, 0, 0, image(-1), True))
        for f in frames(12):
            for sid in ("a", "b"):
                skel = replace(f, sensor_id=sid, host_time_ns=f.host_time_ns + 40_000_000)
                written.append(skel)
                if f.frame_index % 3 == 0:  # depth on every third frame only
                    written.append(
                        DepthFrame(sid, f.frame_index, f.device_time_ns, 0, image(f.frame_index))
                    )
        for frame in sorted(written, key=lambda f: f.host_time_ns):
            writer.write(frame)
    driver = ReplayDriver(path, "b", loop=True)
    driver.start(0, 0)
    got = [
        f
        for t in range(0, 2 * driver.player.span_ns, PERIOD // 3)
        for f in driver.read(t, Wanted(depth=True, depth_fps=30.0))
    ]
    skel = [f for f in got if isinstance(f, SkeletonFrame)]
    depth = [f for f in got if isinstance(f, DepthFrame)]
    assert len(skel) == 24 and {f.sensor_id for f in got} == {"b"}  # two passes
    assert skel[0].host_time_ns == 0  # host times count from the recording's first frame
    assert np.all(np.diff([f.frame_index for f in skel]) > 0)
    assert depth[0].is_background and int(depth[0].depth_mm[0, 0]) == 999
    assert [d.frame_index for d in depth[1:]] == [0, 3, 6, 9, 12, 15, 18, 21]
    assert all(int(d.depth_mm[0, 0]) == 1000 + d.frame_index % 12 for d in depth[1:])
    with pytest.raises(DriverError, match="pick one with --id"):
        ReplayDriver(path, None)
    with pytest.raises(DriverError, match="no sensor 'kitchen'"):
        ReplayDriver(path, "kitchen")
