"""The Kinect v2 driver against a fake Kinect for Windows SDK 2.0 runtime compiled here
(``tests/fake_sdk/fake_kinect20.c``: GetDefaultKinectSensor and COM objects whose method
tables follow Kinect.h's vtables), through the project's ctypes binding; and its
conversions on SDK structures built here."""

from __future__ import annotations

import ctypes
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from device_helpers import joints_land_on_the_body, read_for

from capture.drivers import kinect20_binding as k20
from capture.drivers.base import DriverError, Wanted
from capture.drivers.kinect2 import (
    Kinect2Driver,
    body_arrays,
    depth_image,
    depth_is_mirrored,
    intrinsics_from_sdk,
    skeleton_from_bodies,
)
from capture.frames import KINECT_V2_DEPTH, DepthFrame, SkeletonFrame
from capture.skeleton import INFERRED, NOT_TRACKED, TRACKED
from capture.skeleton import Joint as J
from trainer.cli import main


@pytest.fixture
def fake(fake_kinect20_library: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[ctypes.CDLL]:
    monkeypatch.setenv(k20.KINECT20_LIBRARY_ENV, str(fake_kinect20_library))
    monkeypatch.delenv("FAKE_KINECT_AVAILABLE", raising=False)
    monkeypatch.delenv("FAKE_KINECT_BODIES", raising=False)
    lib = ctypes.CDLL(str(fake_kinect20_library))
    lib.fake_calls.restype = ctypes.c_char_p
    lib.fake_reset()
    yield lib


def sdk_joints(
    states: list[int], base: tuple[float, float, float] = (0.1, 0.2, 2.5)
) -> ctypes.Array[k20.Joint]:
    buf = (k20.Joint * 25)()
    for j in range(25):
        buf[j].JointType = j
        buf[j].TrackingState = states[j]
        if states[j]:
            buf[j].Position = k20.CameraSpacePoint(base[0] + 0.01 * j, base[1] - 0.02 * j, base[2])
    return buf


def test_joints_states_and_nan_where_not_tracked() -> None:
    states = [2] * 25
    states[J.HandLeft] = 1
    states[J.FootRight] = 0
    positions, got = body_arrays(sdk_joints(states))
    assert (
        got[J.HandLeft] == INFERRED and got[J.Head] == TRACKED and got[J.FootRight] == NOT_TRACKED
    )
    assert np.isnan(positions[J.FootRight]).all()
    assert positions[J.Head] == pytest.approx([0.13, 0.14, 2.5])


def test_joint_type_decides_the_slot_not_the_position_in_the_buffer() -> None:
    buf = sdk_joints([2] * 25)
    buf[0].JointType, buf[3].JointType = 3, 0  # SpineBase and Head listed the other way
    positions, _ = body_arrays(buf)
    assert positions[J.Head] == pytest.approx([0.1, 0.2, 2.5])


def test_a_body_frame_follows_its_body_then_the_nearest_to_the_axis() -> None:
    near, far = sdk_joints([2] * 25, (0.0, 0.0, 2.0)), sdk_joints([2] * 25, (1.5, 0.0, 2.0))
    frame, followed = skeleton_from_bodies(
        10_000_000, [(11, far), (22, near)], "front", 4, 99, None
    )
    assert followed == 22 and frame.device_time_ns == 1_000_000_000 and frame.body_tracked
    _, followed = skeleton_from_bodies(10_333_333, [(11, far), (22, near)], "front", 5, 99, 11)
    assert followed == 11  # keeps following the body it had
    nobody, none = skeleton_from_bodies(10_666_666, [], "front", 6, 99, 11)
    assert none is None and not nobody.body_tracked


def test_depth_mirroring_is_asked_of_the_mapper_and_undone() -> None:
    fx, cx = 365.0, 256.0

    def sdk_mirrored(x: float, y: float, z: float) -> tuple[float, float]:
        return cx + fx * x / z, 212 - fx * y / z

    def ours(x: float, y: float, z: float) -> tuple[float, float]:
        return cx - fx * x / z, 212 - fx * y / z

    assert depth_is_mirrored(sdk_mirrored, cx) and not depth_is_mirrored(ours, cx)
    flat = np.zeros(512 * 424, np.uint16)
    flat[10 * 512 + 20] = 1234
    assert depth_image(flat, mirrored=True)[10, 491] == 1234
    assert depth_image(flat, mirrored=False)[10, 20] == 1234
    ci = SimpleNamespace(
        FocalLengthX=366.0, FocalLengthY=366.0, PrincipalPointX=250.0, PrincipalPointY=210.0
    )
    assert intrinsics_from_sdk(ci, mirrored=True).cx == 261.0
    zeros = SimpleNamespace(
        FocalLengthX=0.0, FocalLengthY=0.0, PrincipalPointX=0.0, PrincipalPointY=0.0
    )
    assert intrinsics_from_sdk(zeros, mirrored=True) == KINECT_V2_DEPTH


def test_the_runtime_gives_bodies_depth_and_intrinsics_and_everything_is_released(
    fake: ctypes.CDLL,
) -> None:
    driver = Kinect2Driver("front")
    info = driver.open()
    try:
        frames = read_for(driver, 0.5, Wanted(depth=True, depth_fps=15.0))
    finally:
        driver.close()
    # The fake mirrors its image as a real Kinect v2 does: the principal point 257.25 becomes
    # 511 - 257.25 in our column order, once the intrinsics stop reading zero.
    k = info.intrinsics
    assert (k.fx, k.fy, k.cx, k.cy) == (365.5, 365.5, 253.75, 206.75)
    skeletons = [f for f in frames if isinstance(f, SkeletonFrame)]
    depth = [f for f in frames if isinstance(f, DepthFrame)]
    assert len(skeletons) >= 10 and [f.frame_index for f in skeletons] == list(
        range(len(skeletons))
    )
    # RelativeTime: 1 s, then 333,333 ticks of 100 ns per frame.
    assert [f.device_time_ns for f in skeletons[:2]] == [1_000_000_000, 1_033_333_300]
    first = skeletons[0]
    assert first.body_tracked
    assert first.joints_in_sensor[J.Head] == pytest.approx([0.0, 0.7, 2.0])
    assert first.joints_in_sensor[J.ShoulderLeft] == pytest.approx([0.18, 0.45, 2.0])
    assert first.tracking[J.HandLeft] == INFERRED and first.tracking[J.FootRight] == NOT_TRACKED
    assert np.isnan(first.joints_in_sensor[J.FootRight]).all()  # the SDK's 0, 0, 0
    assert skeletons[5].joints_in_sensor[J.SpineBase, 0] == pytest.approx(0.005)
    assert depth[0].is_background and depth[0].frame_index == -1
    assert not any(d.is_background for d in depth[1:]) and len(depth) >= 3
    # The fake's 2 m stripe lies 0.1-0.2 body-widths to the sensor's left at 1 m (x/z in
    # 0.1-0.2): in our columns, left of the principal point.
    row = depth[1].depth_mm[200]
    near = np.flatnonzero(row == 2000)
    assert near.size and (near < k.cx).all()
    u = round(k.cx - k.fx * 0.15)
    assert row[u] == 2000 and row[round(k.cx + k.fx * 0.15)] == 3000
    assert bytes(fake.fake_calls()).decode().split() == [
        "get_default_sensor", "open", "body_open_reader", "depth_open_reader", "close",
    ]  # fmt: skip
    assert fake.fake_live_objects() == 0  # every interface released, the sensor too


def test_two_bodies_the_one_on_the_axis_is_followed(
    fake: ctypes.CDLL, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("FAKE_KINECT_BODIES", "2")
    driver = Kinect2Driver("front")
    driver.open()
    try:
        skeletons = [f for f in read_for(driver, 0.2, Wanted()) if isinstance(f, SkeletonFrame)]
    finally:
        driver.close()
    assert skeletons and all(abs(f.joints_in_sensor[J.SpineBase, 0]) < 0.1 for f in skeletons)
    assert fake.fake_live_objects() == 0


def test_no_sensor_available_or_no_runtime_says_what_is_wrong(
    fake: ctypes.CDLL,
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setenv("FAKE_KINECT_AVAILABLE", "0")
    monkeypatch.setattr(k20.KinectSession.open, "__defaults__", (0.3,))
    with pytest.raises(DriverError, match=r"no Kinect v2 became available within 0.3 s"):
        Kinect2Driver("front").open()
    assert (
        fake.fake_live_objects() == 0 and bytes(fake.fake_calls()).decode().split()[-1] == "close"
    )
    monkeypatch.setenv(k20.KINECT20_LIBRARY_ENV, str(tmp_path / "Kinect20.dll"))
    with pytest.raises(DriverError, match=r"Kinect v2 runtime .* could not be loaded.*SDK 2.0"):
        Kinect2Driver("front").open()
    assert main(["node", "--driver", "kinect2", "--server", "tcp://127.0.0.1:9"]) == 1
    err = capsys.readouterr().err
    assert "Kinect for Windows SDK 2.0" in err and "Traceback" not in err


@pytest.mark.hardware
def test_a_real_kinect_joints_land_on_the_body_in_depth() -> None:
    joints_land_on_the_body(Kinect2Driver("front"), "Kinect v2")
