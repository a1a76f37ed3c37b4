"""``--driver kinect2``: a Kinect v2 through the Kinect for Windows SDK 2.0 (Windows), over the
project's own binding of its runtime (:mod:`capture.drivers.kinect20_binding`).

The SDK's body frames are already in our joint order, states and camera space: joints
in ``JointType`` order (the project's :class:`~capture.skeleton.Joint`), tracking states
0/1/2 (not tracked, inferred, tracked), ``CameraSpacePoint`` metres with x to the sensor's
left, y up, z forward (``docs/conventions.md``). What the conversion does:

- picks one of the six body slots: the tracked body seen before (by ``TrackingId``),
  else the one nearest the optical axis (the student stands at the studio's centre);
- sets not-tracked joints (which the SDK reports at some position, often 0) to NaN, and
  any joint the SDK gives a non-finite position to not tracked;
- turns the body frame's ``RelativeTime`` (100 ns ticks of the sensor's clock) into
  ``device_time_ns``, and a depth frame's likewise;
- returns the depth image in our column order: the SDK's depth frames are mirrored
  (columns grow to the sensor's left) on the units it has been checked on; the driver asks
  the SDK's coordinate mapper which way a point to the sensor's left lands and flips the
  columns (and the principal point) when they are.

The first depth frame after the server asks for depth is the empty-room background:
calibration starts with the room empty (``docs/network.md``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from capture.drivers.base import Capture, DriverError, FreeRunning, Wanted, depth_due
from capture.drivers.kinect20_binding import KinectSession
from capture.drivers.shared import followed_frame
from capture.frames import (
    DEPTH_HEIGHT,
    DEPTH_WIDTH,
    KINECT_V2_DEPTH,
    DepthFrame,
    Intrinsics,
    SensorInfo,
    SkeletonFrame,
)
from capture.skeleton import JOINT_COUNT

TIMESPAN_NS = 100  # the SDK's RelativeTime unit
# A probe point 0.5 m to the sensor's left, 2 m ahead: where it lands tells the mirroring.
MIRROR_PROBE = (0.5, 0.0, 2.0)
# How long open() waits for the depth camera's intrinsics (zero until the sensor streams).
INTRINSICS_WITHIN_S = 2.0


def body_arrays(joints: Sequence[Any]) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8]]:
    """A body's 25 SDK ``Joint`` structures as ``(25, 3) float32`` (NaN where not tracked)
    and states; each lands in the slot its ``JointType`` names."""
    positions = np.full((JOINT_COUNT, 3), np.nan, dtype=np.float32)
    states = np.zeros(JOINT_COUNT, dtype=np.uint8)
    for joint in joints:
        j = int(joint.JointType)
        if not 0 <= j < JOINT_COUNT:
            continue
        state = int(joint.TrackingState)
        p = joint.Position
        xyz = (float(p.x), float(p.y), float(p.z))
        if state not in (1, 2) or not all(math.isfinite(v) for v in xyz):
            continue
        positions[j], states[j] = xyz, state
    return positions, states


def skeleton_from_bodies(
    ticks: int,
    bodies: Sequence[tuple[int, Sequence[Any]]],
    sensor_id: str,
    frame_index: int,
    host_time_ns: int,
    previous_id: int | None,
) -> tuple[SkeletonFrame, int | None]:
    """A body frame (its RelativeTime ticks and tracked ``(TrackingId, joints)``) as our
    frame, and the tracking id followed."""
    arrays = [(body_id, *body_arrays(joints)) for body_id, joints in bodies]
    device_ns = ticks * TIMESPAN_NS
    return followed_frame(sensor_id, frame_index, device_ns, host_time_ns, arrays, previous_id)


def depth_image(flat: npt.ArrayLike, mirrored: bool) -> npt.NDArray[np.uint16]:
    """The SDK's flat depth buffer as ``(424, 512) uint16`` mm in our column order."""
    image = np.asarray(flat, dtype=np.uint16).reshape(DEPTH_HEIGHT, DEPTH_WIDTH)
    return np.ascontiguousarray(image[:, ::-1] if mirrored else image)


def depth_is_mirrored(
    map_to_depth: Callable[[float, float, float], tuple[float, float]], cx: float
) -> bool:
    """Our projection puts a point at the sensor's left (x > 0) left of the principal point
    (``u = cx - fx x / z``); a mirrored image puts it right."""
    u, _v = map_to_depth(*MIRROR_PROBE)
    if not math.isfinite(u):
        raise DriverError("the Kinect's coordinate mapper gave no depth pixel for a probe point")
    return u > cx


def intrinsics_from_sdk(ci: Any, mirrored: bool) -> Intrinsics:
    """The SDK's ``CameraIntrinsics`` in our column order; they read zero until the sensor
    has streamed, and then one unit's intrinsics stand in."""
    fx, fy = float(ci.FocalLengthX), float(ci.FocalLengthY)
    if not (fx > 0 and fy > 0):
        return KINECT_V2_DEPTH
    cx, cy = float(ci.PrincipalPointX), float(ci.PrincipalPointY)
    return Intrinsics(fx, fy, DEPTH_WIDTH - 1 - cx if mirrored else cx, cy)


class Kinect2Driver(FreeRunning):
    """A Kinect v2 on this PC (the SDK supports one per PC)."""

    def __init__(self, sensor_id: str) -> None:
        self.sensor_id = sensor_id
        self.name = "kinect2"
        self._session: KinectSession | None = None
        self._mirrored = True
        self._index = 0
        self._tracking_id: int | None = None
        self._last_body: SkeletonFrame | None = None
        self._background_sent = False
        self._last_depth_ns: int | None = None
        self.info = SensorInfo(sensor_id, KINECT_V2_DEPTH)

    def open(self) -> SensorInfo:
        session = KinectSession()
        session.open()
        self._session = session
        try:
            self._mirrored = depth_is_mirrored(session.camera_point_to_depth, DEPTH_WIDTH / 2)
            intrinsics = session.depth_intrinsics()
            end = time.monotonic() + INTRINSICS_WITHIN_S
            while intrinsics.FocalLengthX <= 0 and time.monotonic() < end:
                time.sleep(0.05)
                intrinsics = session.depth_intrinsics()
        except DriverError:
            self.close()
            raise
        self.info = SensorInfo(self.sensor_id, intrinsics_from_sdk(intrinsics, self._mirrored))
        return self.info

    def read(self, now_ns: int, wanted: Wanted) -> list[Capture]:
        session = self._session
        out: list[Capture] = []
        if session is None:
            return out
        latest = session.latest_bodies()
        if latest is not None:
            frame, self._tracking_id = skeleton_from_bodies(
                *latest, self.sensor_id, self._index, now_ns, self._tracking_id
            )
            self._index += 1
            self._last_body = frame
            out.append(frame)
        if not wanted.depth:
            self._background_sent = False
            return out
        if self._last_body is None or not depth_due(self._last_depth_ns, now_ns, wanted.depth_fps):
            return out
        depth = session.latest_depth()
        if depth is None:
            return out
        ticks, data = depth
        self._last_depth_ns = now_ns
        background = not self._background_sent
        self._background_sent = True
        out.append(
            DepthFrame(
                self.sensor_id,
                -1 if background else self._last_body.frame_index,
                ticks * TIMESPAN_NS - (1 if background else 0),
                now_ns,
                depth_image(np.ctypeslib.as_array(data), self._mirrored),
                is_background=background,
            )
        )
        return out

    def close(self) -> None:
        if self._session is not None:
            self._session.close()
            self._session = None
