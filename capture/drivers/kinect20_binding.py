"""The project's own ctypes binding of the Kinect for Windows SDK 2.0 runtime (``Kinect20.dll``):
``GetDefaultKinectSensor`` and the COM interfaces the ``kinect2`` driver calls, by their slots
in Kinect.h's C-style vtables (IUnknown's QueryInterface, AddRef and Release are 0-2).

It replaces ``pykinect2``, which cannot run on 64-bit Python 3.8+ with numpy 2 (its
``PyKinectV2.py`` asserts a 32-bit ``tagSTATSTG`` size, calls ``time.clock()`` and uses
``numpy.object``). The structures are the SDK's: ``Joint`` (20 bytes: JointType,
CameraSpacePoint in metres, TrackingState), ``CameraSpacePoint`` and ``DepthSpacePoint``
(12 and 8 bytes), ``CameraIntrinsics`` (28 bytes); a body frame holds ``BODY_COUNT`` (6)
bodies; times are ``TIMESPAN`` (100 ns ticks). Every interface a call returns holds a
reference the caller releases; :class:`ComObject` does so once.

The library is ``Kinect20.dll`` (installed with the SDK or its runtime), or the path in
``DOJO_KINECT20_LIBRARY``.
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Callable
from typing import Any

from capture.drivers.base import DriverError

KINECT20_LIBRARY_ENV = "DOJO_KINECT20_LIBRARY"
INSTALL_HINT = (
    "install the Kinect for Windows SDK 2.0 (or its runtime) on this Windows PC, or name "
    f"Kinect20.dll in {KINECT20_LIBRARY_ENV}"
)
S_OK = 0
E_PENDING = -0x7FFFFFF6  # 0x8000000A: no new frame since the last
BODY_COUNT = 6
JOINT_COUNT_V2 = 25
DEPTH_PIXELS = 512 * 424

# Vtable slots (Kinect.h, SDK 2.0 v2.0_1409).
RELEASE = 2
SENSOR_OPEN, SENSOR_CLOSE, SENSOR_IS_AVAILABLE = 6, 7, 9
SENSOR_DEPTH_SOURCE, SENSOR_BODY_SOURCE, SENSOR_MAPPER = 11, 12, 18
BODY_SOURCE_OPEN_READER, DEPTH_SOURCE_OPEN_READER = 8, 7
READER_ACQUIRE_LATEST = 6
BODY_FRAME_REFRESH, BODY_FRAME_RELATIVE_TIME = 3, 5
BODY_GET_JOINTS, BODY_TRACKING_ID, BODY_IS_TRACKED = 3, 14, 15
DEPTH_FRAME_COPY, DEPTH_FRAME_RELATIVE_TIME = 3, 6
MAPPER_CAMERA_POINTS_TO_DEPTH, MAPPER_DEPTH_INTRINSICS = 10, 19

# COM methods are __stdcall on 32-bit Windows; on x64 there is one convention, and the
# tests' fake runtime on Linux uses the C one.
FUNCTYPE: Callable[..., Any] = (
    ctypes.WINFUNCTYPE if sys.platform == "win32" else ctypes.CFUNCTYPE  # type: ignore[attr-defined]
)


class CameraSpacePoint(ctypes.Structure):
    _fields_ = [("x", ctypes.c_float), ("y", ctypes.c_float), ("z", ctypes.c_float)]


class DepthSpacePoint(ctypes.Structure):
    _fields_ = [("x", ctypes.c_float), ("y", ctypes.c_float)]


class Joint(ctypes.Structure):
    _fields_ = [
        ("JointType", ctypes.c_int32),
        ("Position", CameraSpacePoint),
        ("TrackingState", ctypes.c_int32),
    ]


class CameraIntrinsics(ctypes.Structure):
    _fields_ = [
        ("FocalLengthX", ctypes.c_float),
        ("FocalLengthY", ctypes.c_float),
        ("PrincipalPointX", ctypes.c_float),
        ("PrincipalPointY", ctypes.c_float),
        ("RadialDistortionSecondOrder", ctypes.c_float),
        ("RadialDistortionFourthOrder", ctypes.c_float),
        ("RadialDistortionSixthOrder", ctypes.c_float),
    ]


def hresult_text(value: int) -> str:
    return f"0x{value & 0xFFFFFFFF:08X}"


class ComObject:
    """A COM interface pointer: its methods called by vtable slot, released once."""

    def __init__(self, pointer: ctypes.c_void_p, name: str) -> None:
        if not pointer:
            raise DriverError(f"the Kinect runtime returned no {name}")
        self.pointer = pointer
        self.name = name

    def call(self, slot: int, *args: tuple[Any, Any]) -> int:
        """Call method ``slot`` with ``(ctypes type, value)`` arguments; its HRESULT."""
        vtable = ctypes.cast(self.pointer, ctypes.POINTER(ctypes.POINTER(ctypes.c_void_p)))[0]
        prototype = FUNCTYPE(ctypes.c_int32, ctypes.c_void_p, *(kind for kind, _ in args))
        method = prototype(vtable[slot])
        return int(method(self.pointer, *(value for _, value in args)))

    def checked(self, slot: int, what: str, *args: tuple[Any, Any]) -> None:
        result = self.call(slot, *args)
        if result != S_OK:
            raise DriverError(f"the Kinect runtime could not {what} ({hresult_text(result)})")

    def child(self, slot: int, name: str, *args: tuple[Any, Any]) -> ComObject:
        """A method that returns an interface as its last argument."""
        out = ctypes.c_void_p()
        self.checked(
            slot, f"give its {name}", *args, (ctypes.POINTER(ctypes.c_void_p), ctypes.byref(out))
        )
        return ComObject(out, name)

    def release(self) -> None:
        if self.pointer:
            vtable = ctypes.cast(self.pointer, ctypes.POINTER(ctypes.POINTER(ctypes.c_void_p)))[0]
            FUNCTYPE(ctypes.c_uint32, ctypes.c_void_p)(vtable[RELEASE])(self.pointer)
            self.pointer = ctypes.c_void_p()


def load_runtime() -> Any:
    """``Kinect20.dll`` (or the fake the tests name), with GetDefaultKinectSensor typed."""
    path = os.environ.get(KINECT20_LIBRARY_ENV) or "Kinect20.dll"
    try:
        dll = ctypes.WinDLL(path) if sys.platform == "win32" else ctypes.CDLL(path)  # type: ignore[attr-defined]
    except OSError as exc:
        raise DriverError(
            f"the Kinect v2 runtime ({path}) could not be loaded ({exc}); {INSTALL_HINT}"
        ) from None
    try:
        get_default = dll.GetDefaultKinectSensor
    except AttributeError:
        raise DriverError(f"{path} has no GetDefaultKinectSensor(); {INSTALL_HINT}") from None
    get_default.restype = ctypes.c_int32
    get_default.argtypes = [ctypes.POINTER(ctypes.c_void_p)]
    return dll


class KinectSession:
    """The default Kinect v2 opened, with a body reader, a depth reader and the coordinate
    mapper; :meth:`close` releases every interface and closes the sensor."""

    def __init__(self) -> None:
        self._objects: list[ComObject] = []
        self._sensor: ComObject | None = None
        self._bodies = (ctypes.c_void_p * BODY_COUNT)()

    def open(self, available_within_s: float = 3.0) -> None:
        import time

        dll = load_runtime()
        pointer = ctypes.c_void_p()
        result = int(dll.GetDefaultKinectSensor(ctypes.byref(pointer)))
        if result != S_OK:
            raise DriverError(f"the Kinect runtime gave no sensor ({hresult_text(result)})")
        self._sensor = ComObject(pointer, "sensor")
        try:
            self._sensor.checked(SENSOR_OPEN, "open the sensor")
            # The default sensor opens whether or not one is plugged in; a real one becomes
            # available about a second after it starts.
            available = ctypes.c_uint8(0)
            end = time.monotonic() + available_within_s
            while True:
                self._sensor.checked(
                    SENSOR_IS_AVAILABLE, "say whether it is available",
                    (ctypes.POINTER(ctypes.c_uint8), ctypes.byref(available)),
                )  # fmt: skip
                if available.value or time.monotonic() > end:
                    break
                time.sleep(0.05)
            if not available.value:
                raise DriverError(
                    f"no Kinect v2 became available within {available_within_s:g} s: is it "
                    "plugged in, powered and on a USB 3 port?"
                )
            body_source = self._keep(self._sensor.child(SENSOR_BODY_SOURCE, "body source"))
            self._body_reader = self._keep(
                body_source.child(BODY_SOURCE_OPEN_READER, "body reader")
            )
            depth_source = self._keep(self._sensor.child(SENSOR_DEPTH_SOURCE, "depth source"))
            self._depth_reader = self._keep(
                depth_source.child(DEPTH_SOURCE_OPEN_READER, "depth reader")
            )
            self._mapper = self._keep(self._sensor.child(SENSOR_MAPPER, "coordinate mapper"))
        except DriverError:
            self.close()
            raise

    def _keep(self, obj: ComObject) -> ComObject:
        self._objects.append(obj)
        return obj

    def _latest(self, reader: ComObject, name: str) -> ComObject | None:
        out = ctypes.c_void_p()
        result = reader.call(
            READER_ACQUIRE_LATEST, (ctypes.POINTER(ctypes.c_void_p), ctypes.byref(out))
        )
        if result == E_PENDING:
            return None
        if result != S_OK:
            raise DriverError(
                f"the Kinect runtime could not give a {name} ({hresult_text(result)})"
            )
        return ComObject(out, name)

    def latest_bodies(self) -> tuple[int, list[tuple[int, Any]]] | None:
        """The newest body frame, if any since the last: its RelativeTime (100 ns ticks)
        and its tracked bodies as ``(TrackingId, Joint[25])``."""
        frame = self._latest(self._body_reader, "body frame")
        if frame is None:
            return None
        try:
            ticks = ctypes.c_int64()
            frame.checked(
                BODY_FRAME_RELATIVE_TIME, "give a body frame's time",
                (ctypes.POINTER(ctypes.c_int64), ctypes.byref(ticks)),
            )  # fmt: skip
            # The array's empty slots get new bodies (ours to release); filled ones are
            # refreshed in place.
            frame.checked(
                BODY_FRAME_REFRESH, "give a frame's bodies",
                (ctypes.c_uint32, BODY_COUNT), (ctypes.POINTER(ctypes.c_void_p), self._bodies),
            )  # fmt: skip
        finally:
            frame.release()
        bodies = []
        for pointer in self._bodies:
            body = ComObject(ctypes.c_void_p(pointer), "body")
            tracked, body_id = ctypes.c_uint8(), ctypes.c_uint64()
            body.checked(
                BODY_IS_TRACKED,
                "say whether a body is tracked",
                (ctypes.POINTER(ctypes.c_uint8), ctypes.byref(tracked)),
            )
            if not tracked.value:
                continue
            joints = (Joint * JOINT_COUNT_V2)()
            body.checked(
                BODY_TRACKING_ID,
                "give a body's id",
                (ctypes.POINTER(ctypes.c_uint64), ctypes.byref(body_id)),
            )
            body.checked(
                BODY_GET_JOINTS,
                "give a body's joints",
                (ctypes.c_uint32, JOINT_COUNT_V2),
                (ctypes.POINTER(Joint), joints),
            )
            bodies.append((int(body_id.value), joints))
        return int(ticks.value), bodies

    def latest_depth(self) -> tuple[int, Any] | None:
        """The newest depth frame, if any since the last: its RelativeTime and its 512x424
        millimetres (a ctypes uint16 array)."""
        frame = self._latest(self._depth_reader, "depth frame")
        if frame is None:
            return None
        try:
            ticks = ctypes.c_int64()
            data = (ctypes.c_uint16 * DEPTH_PIXELS)()
            frame.checked(
                DEPTH_FRAME_COPY, "copy a depth frame",
                (ctypes.c_uint32, DEPTH_PIXELS), (ctypes.POINTER(ctypes.c_uint16), data),
            )  # fmt: skip
            frame.checked(
                DEPTH_FRAME_RELATIVE_TIME, "give a depth frame's time",
                (ctypes.POINTER(ctypes.c_int64), ctypes.byref(ticks)),
            )  # fmt: skip
        finally:
            frame.release()
        return int(ticks.value), data

    def camera_point_to_depth(self, x: float, y: float, z: float) -> tuple[float, float]:
        """Where a camera-space point lands in the depth image (the array form, with one
        point: the single-point form takes its struct by value)."""
        point, pixel = CameraSpacePoint(x, y, z), DepthSpacePoint()
        self._mapper.checked(
            MAPPER_CAMERA_POINTS_TO_DEPTH, "map a point into the depth image",
            (ctypes.c_uint32, 1), (ctypes.POINTER(CameraSpacePoint), ctypes.byref(point)),
            (ctypes.c_uint32, 1), (ctypes.POINTER(DepthSpacePoint), ctypes.byref(pixel)),
        )  # fmt: skip
        return float(pixel.x), float(pixel.y)

    def depth_intrinsics(self) -> CameraIntrinsics:
        k = CameraIntrinsics()
        self._mapper.checked(
            MAPPER_DEPTH_INTRINSICS, "give the depth camera's intrinsics",
            (ctypes.POINTER(CameraIntrinsics), ctypes.byref(k)),
        )  # fmt: skip
        return k

    def close(self) -> None:
        for pointer in self._bodies:
            if pointer:
                ComObject(ctypes.c_void_p(pointer), "body").release()
        self._bodies = (ctypes.c_void_p * BODY_COUNT)()
        for obj in reversed(self._objects):
            obj.release()
        self._objects = []
        if self._sensor is not None:
            self._sensor.call(SENSOR_CLOSE)
            self._sensor.release()
            self._sensor = None
