"""``--driver kinect2``: a Kinect v2 through ``pykinect2`` (Windows, Kinect for Windows SDK 2.0).

The SDK's body frames are already in our joint order, states and camera space: joints
in ``JointType`` order (the project's :class:`~capture.skeleton.Joint`), tracking states
0/1/2 (not tracked, inferred, tracked), ``CameraSpacePoint`` metres with x to the sensor's
left, y up, z forward (``docs/conventions.md``). What the conversion does:

- picks one of the six body slots: the tracked body seen before (by ``tracking_id``),
  else the one nearest the optical axis (the student stands at the studio's centre);
- sets not-tracked joints (which the SDK reports at some position, often 0) to NaN, and
  any joint the SDK gives a non-finite position to not tracked;
- turns the body frame's ``RelativeTime`` (100 ns ticks of the sensor's clock) into
  ``device_time_ns``;
- returns the depth image in our column order: the SDK's depth frames are mirrored
  (columns grow to the sensor's left) on the units it has been checked on; the driver asks
  the SDK's coordinate mapper which way a point to the sensor's left lands and flips the
  columns (and the principal point) when they are.

``pykinect2`` exposes no timestamp for depth frames; a depth frame takes the device time
of the latest body frame (both come from the same exposure on the Kinect v2). The first
depth frame after the server asks for depth is the empty-room background: calibration
starts with the room empty (``docs/network.md``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from capture.drivers.base import Capture, DriverError, Wanted, depth_due, missing_sdk
from capture.drivers.shared import choose_body, no_body
from capture.frames import (
    DEPTH_HEIGHT,
    DEPTH_WIDTH,
    KINECT_V2_DEPTH,
    DepthFrame,
    Intrinsics,
    SensorInfo,
    SkeletonFrame,
)
from capture.skeleton import JOINT_COUNT, NOT_TRACKED
from capture.skeleton import Joint as J

INSTALL_HINT = (
    "on the sensor PC (Windows, with the Kinect for Windows SDK 2.0 installed): "
    "pip install pykinect2 comtypes"
)
TIMESPAN_NS = 100  # the SDK's RelativeTime unit
# A probe point 0.5 m to the sensor's left, 2 m ahead: where it lands tells the mirroring.
MIRROR_PROBE = (0.5, 0.0, 2.0)


class SdkJoint(Protocol):
    """What the SDK's ``_Joint`` gives: ``JointType``, ``Position.x/y/z``, ``TrackingState``."""

    JointType: int
    TrackingState: int
    Position: Any


def body_arrays(
    joints: Sequence[SdkJoint] | Any,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8]]:
    """A body's 25 SDK joints as ``(25, 3) float32`` (NaN where not tracked) and states."""
    positions = np.full((JOINT_COUNT, 3), np.nan, dtype=np.float32)
    states = np.zeros(JOINT_COUNT, dtype=np.uint8)
    for i in range(JOINT_COUNT):
        joint = joints[i]
        j = int(getattr(joint, "JointType", i))
        if not 0 <= j < JOINT_COUNT:
            continue
        state = int(joint.TrackingState)
        p = joint.Position
        xyz = (float(p.x), float(p.y), float(p.z))
        if state not in (1, 2) or not all(math.isfinite(v) for v in xyz):
            continue
        positions[j], states[j] = xyz, state
    return positions, states


def pick_body(bodies: Sequence[Any], previous_id: int | None) -> Any | None:
    """The body to follow: the one followed so far, else the tracked one nearest the axis."""
    tracked = [b for b in bodies if b is not None and getattr(b, "is_tracked", False)]

    def spine_base(b: Any) -> tuple[float, float, float]:
        p = b.joints[int(J.SpineBase)].Position
        return float(p.x), float(p.y), float(p.z)

    k = choose_body([(int(b.tracking_id), spine_base(b)) for b in tracked], previous_id)
    return None if k is None else tracked[k]


def skeleton_from_body_frame(
    body_frame: Any, sensor_id: str, frame_index: int, host_time_ns: int, previous_id: int | None
) -> tuple[SkeletonFrame, int | None]:
    """A ``KinectBodyFrameData`` (``.bodies``, ``.relative_time``) as our frame, and the
    tracking id followed."""
    body = pick_body(list(body_frame.bodies), previous_id)
    device_ns = int(body_frame.relative_time) * TIMESPAN_NS
    if body is None:
        return no_body(sensor_id, frame_index, device_ns, host_time_ns), None
    joints, states = body_arrays(body.joints)
    tracked = bool((states != NOT_TRACKED).any())
    frame = SkeletonFrame(sensor_id, frame_index, device_ns, host_time_ns, tracked, joints, states)
    return frame, int(body.tracking_id)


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


def _import_sdk() -> tuple[Any, Any]:
    try:
        from pykinect2 import PyKinectRuntime, PyKinectV2
    except ImportError as exc:
        raise missing_sdk("pykinect2", INSTALL_HINT) from exc
    except (OSError, AttributeError) as exc:  # no kinect20.dll, or not Windows (no windll)
        raise DriverError(
            f"pykinect2 cannot load the Kinect SDK 2.0 here ({exc}); {INSTALL_HINT}"
        ) from exc
    return PyKinectRuntime, PyKinectV2


class Kinect2Driver:
    """A Kinect v2 on this PC (the SDK supports one per PC)."""

    def __init__(self, sensor_id: str) -> None:
        self.sensor_id = sensor_id
        self.name = "kinect2"
        self._runtime: Any = None
        self._sdk: Any = None
        self._mirrored = True
        self._index = 0
        self._tracking_id: int | None = None
        self._last_body: SkeletonFrame | None = None
        self._background_sent = False
        self._last_depth_ns: int | None = None
        self.info = SensorInfo(sensor_id, KINECT_V2_DEPTH)

    def open(self) -> SensorInfo:
        runtime_mod, sdk = _import_sdk()
        try:
            self._runtime = runtime_mod.PyKinectRuntime(
                sdk.FrameSourceTypes_Body | sdk.FrameSourceTypes_Depth
            )
        except OSError as exc:
            raise DriverError(
                f"no Kinect v2 could be opened ({exc}); is it plugged in and powered?"
            ) from exc
        self._sdk = sdk
        mapper = self._runtime._mapper

        def to_depth(x: float, y: float, z: float) -> tuple[float, float]:
            p = mapper.MapCameraPointToDepthSpace(sdk._CameraSpacePoint(x, y, z))
            return float(p.x), float(p.y)

        self._mirrored = depth_is_mirrored(to_depth, DEPTH_WIDTH / 2)
        self.info = SensorInfo(
            self.sensor_id, intrinsics_from_sdk(mapper.GetDepthCameraIntrinsics(), self._mirrored)
        )
        return self.info

    def start(self, studio_zero_ns: int, now_ns: int) -> None:
        pass  # the device free-runs

    def next_due_ns(self) -> int | None:
        return None

    @property
    def finished(self) -> bool:
        return False

    def read(self, now_ns: int, wanted: Wanted) -> list[Capture]:
        rt = self._runtime
        out: list[Capture] = []
        if rt is None:
            return out
        if rt.has_new_body_frame():
            frame, self._tracking_id = skeleton_from_body_frame(
                rt.get_last_body_frame(), self.sensor_id, self._index, now_ns, self._tracking_id
            )
            self._index += 1
            self._last_body = frame
            out.append(frame)
        if not wanted.depth:
            self._background_sent = False
            return out
        if (
            depth_due(self._last_depth_ns, now_ns, wanted.depth_fps)
            and rt.has_new_depth_frame()
            and self._last_body is not None
        ):
            image = depth_image(rt.get_last_depth_frame(), self._mirrored)
            body = self._last_body
            self._last_depth_ns = now_ns
            out.append(
                DepthFrame(
                    self.sensor_id,
                    -1 if not self._background_sent else body.frame_index,
                    body.device_time_ns - (0 if self._background_sent else 1),
                    now_ns,
                    image,
                    is_background=not self._background_sent,
                )
            )
            self._background_sent = True
        return out

    def close(self) -> None:
        if self._runtime is not None:
            self._runtime.close()
            self._runtime = None
