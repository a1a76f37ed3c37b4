"""The Kinect v2 driver's conversion of SDK data, on SDK-shaped data built here.

The joint buffers are ctypes structures laid out as the SDK's ``_Joint`` (``JointType``,
``CameraSpacePoint Position``, ``TrackingState``); body frames carry ``bodies`` and
``relative_time`` as ``pykinect2.PyKinectRuntime.KinectBodyFrameData`` does.
"""

from __future__ import annotations

import ctypes
import importlib.util
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from capture.drivers.base import DriverError, Wanted
from capture.drivers.kinect2 import (
    Kinect2Driver,
    body_arrays,
    depth_image,
    depth_is_mirrored,
    intrinsics_from_sdk,
    pick_body,
    skeleton_from_body_frame,
)
from capture.frames import KINECT_V2_DEPTH, DepthFrame, SkeletonFrame
from capture.skeleton import Joint as J
from trainer.cli import main


class CameraSpacePoint(ctypes.Structure):
    _fields_ = [("x", ctypes.c_float), ("y", ctypes.c_float), ("z", ctypes.c_float)]


class SdkJoint(ctypes.Structure):
    _fields_ = [
        ("JointType", ctypes.c_int),
        ("Position", CameraSpacePoint),
        ("TrackingState", ctypes.c_int),
    ]


@dataclass
class Body:  # what pykinect2's KinectBody holds
    is_tracked: bool
    tracking_id: int
    joints: Any


def sdk_joints(states: list[int], base: tuple[float, float, float] = (0.1, 0.2, 2.5)) -> Any:
    buf = (SdkJoint * 25)()
    for j in range(25):
        buf[j].JointType = j
        buf[j].TrackingState = states[j]
        if states[j]:
            buf[j].Position = CameraSpacePoint(base[0] + 0.01 * j, base[1] - 0.02 * j, base[2])
    return buf


def test_joints_states_and_nan_where_not_tracked() -> None:
    states = [2] * 25
    states[J.HandTipLeft], states[J.FootRight] = 0, 1
    joints, tracking = body_arrays(sdk_joints(states))
    assert joints.dtype == np.float32 and tracking.dtype == np.uint8
    assert np.isnan(joints[J.HandTipLeft]).all() and tracking[J.HandTipLeft] == 0
    assert tracking[J.FootRight] == 1
    assert joints[J.Head] == pytest.approx([0.13, 0.14, 2.5], abs=1e-6)


def test_joint_type_decides_the_slot_not_the_position_in_the_buffer() -> None:
    buf = sdk_joints([2] * 25)
    head = (buf[J.Head].Position.x, buf[J.Head].Position.y)
    buf[J.Head].JointType, buf[J.Neck].JointType = int(J.Neck), int(J.Head)  # swapped buffer
    joints, _ = body_arrays(buf)
    assert tuple(joints[J.Neck, :2]) == pytest.approx(head)


def test_body_pick_follows_the_same_body_then_the_nearest_to_the_axis() -> None:
    far = Body(True, 11, sdk_joints([2] * 25, base=(1.2, 0.0, 2.5)))
    near = Body(True, 22, sdk_joints([2] * 25, base=(0.05, 0.0, 2.5)))
    slots = [Body(False, 0, None), far, Body(False, 0, None), near, Body(False, 0, None), None]
    assert pick_body(slots, None) is near
    assert pick_body(slots, 11) is far  # keeps following the body it had
    assert pick_body([Body(False, 0, None)] * 6, 22) is None


def test_body_frame_to_skeleton_frame() -> None:
    body = Body(True, 5, sdk_joints([2] * 25))
    data = SimpleNamespace(bodies=[body, Body(False, 0, None)], relative_time=123_456)
    frame, followed = skeleton_from_body_frame(data, "front", 3, 99, None)
    assert followed == 5 and frame.body_tracked and frame.device_time_ns == 12_345_600
    empty, none = skeleton_from_body_frame(
        SimpleNamespace(bodies=[Body(False, 0, None)] * 6, relative_time=1), "front", 4, 100, 5
    )
    assert none is None and not empty.body_tracked
    assert np.isnan(empty.joints_in_sensor).all() and not empty.tracking.any()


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


class FakeRuntime:
    """PyKinectRuntime's polling surface: new-frame flags and last frames."""

    def __init__(self) -> None:
        self.body_ticks = 0
        self.new_depth = False

    def has_new_body_frame(self) -> bool:
        return True

    def get_last_body_frame(self) -> Any:
        self.body_ticks += 333_333
        return SimpleNamespace(
            bodies=[Body(True, 1, sdk_joints([2] * 25))], relative_time=self.body_ticks
        )

    def has_new_depth_frame(self) -> bool:
        return True

    def get_last_depth_frame(self) -> np.ndarray:
        return np.full(512 * 424, 2000, np.uint16)

    def close(self) -> None:
        pass


def test_driver_reads_bodies_and_depth_with_the_background_first() -> None:
    driver = Kinect2Driver("front")
    driver._runtime = FakeRuntime()
    got = [
        f for t in range(4) for f in driver.read(t * 33_000_000, Wanted(depth=True, depth_fps=30))
    ]
    skel = [f for f in got if isinstance(f, SkeletonFrame)]
    depth = [f for f in got if isinstance(f, DepthFrame)]
    assert [f.frame_index for f in skel] == [0, 1, 2, 3]
    assert np.all(np.diff([f.device_time_ns for f in skel]) > 0)
    assert depth[0].is_background and not any(d.is_background for d in depth[1:])
    assert depth[1].device_time_ns == skel[1].device_time_ns  # a body frame's time


@pytest.mark.skipif(
    importlib.util.find_spec("pykinect2") is not None, reason="pykinect2 is installed"
)
def test_without_pykinect2_the_error_says_what_to_install(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(DriverError, match="pip install pykinect2"):
        Kinect2Driver("front").open()
    assert main(["node", "--driver", "kinect2", "--server", "tcp://127.0.0.1:9"]) == 2
    assert "pykinect2" in capsys.readouterr().err


@pytest.mark.hardware
def test_a_real_kinect_joints_land_on_the_body_in_depth() -> None:
    pytest.importorskip("pykinect2")
    driver = Kinect2Driver("front")
    try:
        info = driver.open()
    except DriverError as exc:
        pytest.skip(f"no Kinect v2: {exc}")
    try:
        import time

        deadline = time.monotonic() + 10
        body: SkeletonFrame | None = None
        image: DepthFrame | None = None
        while time.monotonic() < deadline and (
            body is None or image is None or image.is_background
        ):
            for f in driver.read(time.monotonic_ns(), Wanted(depth=True, depth_fps=30)):
                if isinstance(f, SkeletonFrame) and f.body_tracked:
                    body = f
                elif isinstance(f, DepthFrame):
                    image = f
            time.sleep(0.01)
        if body is None or image is None:
            pytest.skip("nobody stood in front of the Kinect")
        x, y, z = body.joints_in_sensor[J.SpineMid]
        k = info.intrinsics
        u, v = round(k.cx - k.fx * x / z), round(k.cy - k.fy * y / z)
        assert abs(image.depth_mm[v, u] / 1000 - z) < 0.15  # our projection hits the body
    finally:
        driver.close()
