"""``--driver orbbec``: an Orbbec Femto (Bolt / Mega) through ``pyorbbecsdk2`` (depth only).

``pyorbbecsdk2`` bundles the Orbbec SDK and imports as ``pyorbbecsdk``; install it with
``--no-deps`` (its metadata pins numpy<2, which this project does not use). The Femto has
no body tracker of its own in this SDK (``SensorInfo.tracks_bodies`` is False, and the node
says so when it starts; ``--driver azure`` runs a Femto Bolt or Mega with body tracking
through Orbbec's K4A wrapper), so the node sends, per depth frame, a skeleton frame without a
body (the frame's timing still reaches the server: clocks, liveness) and, when asked, the
depth image.

Conversion from the SDK's data:

- the depth stream is the narrow field of view unbinned mode (640x576, Y16) at 30 fps;
  values are multiplied by the frame's depth scale to millimetres;
- the image is centre-cropped to the 512x424 frame every source yields (the project's
  depth frames are Kinect v2 sized), the principal point moved with the crop: the
  field of view narrows to about 54 x 46 degrees, pixels keep their exact metric meaning;
- the SDK's camera space is OpenCV's (x right, y down), ours is x left, y up: the image
  itself is the same, and a point's camera coordinates come from our intrinsics as
  ``u = cx - fx x / z``;
- ``device_time_ns`` is the frame's device timestamp (microseconds) times 1000.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from capture.drivers.base import Capture, DriverError, FreeRunning, Wanted, depth_due, missing_sdk
from capture.drivers.shared import no_body, to_frame_size
from capture.frames import (
    DepthFrame,
    Intrinsics,
    SensorInfo,
)

INSTALL_HINT = "pip install --no-deps pyorbbecsdk2 (it bundles the Orbbec SDK)"
NFOV_UNBINNED = (640, 576)
FPS = 30
FEMTO_RANGE_M = (0.5, 3.86)  # NFOV unbinned operating range
WAIT_MS = 1


def depth_mm_from_sdk(data: Any, width: int, height: int, scale: float) -> npt.NDArray[np.uint16]:
    """A Y16 depth frame's bytes as ``(height, width) uint16`` millimetres."""
    raw = np.frombuffer(
        bytes(data) if not isinstance(data, np.ndarray) else data.tobytes(), dtype="<u2"
    )
    if raw.size != width * height:
        raise DriverError(f"Orbbec depth frame has {raw.size} pixels, expected {width}x{height}")
    depth = raw.reshape(height, width).astype(np.float64) * float(scale)
    return np.clip(np.rint(depth), 0, 65535).astype(np.uint16)


def intrinsics_from_sdk(k: Any) -> Intrinsics:
    """The SDK's ``OBCameraIntrinsic`` (``fx, fy, cx, cy, width, height``)."""
    return Intrinsics(
        float(k.fx),
        float(k.fy),
        float(k.cx),
        float(k.cy),
        int(k.width),
        int(k.height),
        *FEMTO_RANGE_M,
    )


def _import_sdk() -> Any:
    try:
        import pyorbbecsdk
    except ImportError as exc:
        raise missing_sdk("pyorbbecsdk2", INSTALL_HINT) from exc
    return pyorbbecsdk


def sdk_status() -> tuple[str, int | None]:
    """What ``dojo doctor`` reports: the SDK's version and how many devices it sees (None
    when it cannot say); :class:`DriverError` when the package is missing."""
    ob = _import_sdk()
    version = getattr(ob, "__version__", "unknown version")
    try:
        return f"pyorbbecsdk {version}", int(ob.Context().query_devices().get_count())
    except ob.OBError as exc:
        return f"pyorbbecsdk {version} ({exc})", None


class OrbbecDriver(FreeRunning):
    """An Orbbec Femto on this PC (``device_index`` among those attached)."""

    def __init__(self, sensor_id: str, device_index: int = 0) -> None:
        self.sensor_id = sensor_id
        self.device_index = device_index
        self.name = "orbbec"
        self._pipeline: Any = None
        self._sdk_intrinsics: Intrinsics | None = None
        self.info = SensorInfo(
            sensor_id, Intrinsics(500.0, 500.0, 255.5, 211.5), tracks_bodies=False
        )
        self._index = 0
        self._last_device_ns: int | None = None
        self._background_sent = False
        self._last_depth_ns: int | None = None

    def open(self) -> SensorInfo:
        ob = _import_sdk()
        try:
            devices = ob.Context().query_devices()
            if devices.get_count() <= self.device_index:
                raise DriverError(
                    f"no Orbbec device {self.device_index}: {devices.get_count()} attached"
                )
            pipeline = ob.Pipeline(devices.get_device_by_index(self.device_index))
            profiles = pipeline.get_stream_profile_list(ob.OBSensorType.DEPTH_SENSOR)
            try:
                profile = profiles.get_video_stream_profile(*NFOV_UNBINNED, ob.OBFormat.Y16, FPS)
            except ob.OBError:
                profile = profiles.get_default_video_stream_profile()
            config = ob.Config()
            config.enable_stream(profile)
            pipeline.start(config)
            sdk_k = intrinsics_from_sdk(pipeline.get_camera_param().depth_intrinsic)
        except ob.OBError as exc:
            raise DriverError(f"the Orbbec SDK could not open the camera ({exc})") from exc
        self._pipeline = pipeline
        self._sdk_intrinsics = sdk_k
        blank = np.zeros((sdk_k.height, sdk_k.width), dtype=np.uint16)
        self.info = SensorInfo(
            self.sensor_id, to_frame_size(blank, sdk_k)[1], float(FPS), tracks_bodies=False
        )
        return self.info

    def read(self, now_ns: int, wanted: Wanted) -> list[Capture]:
        out: list[Capture] = []
        if self._pipeline is None or self._sdk_intrinsics is None:
            return out
        frames = self._pipeline.wait_for_frames(WAIT_MS)
        depth = None if frames is None else frames.get_depth_frame()
        if depth is None:
            return out
        device_ns = int(depth.get_timestamp_us()) * 1000
        if self._last_device_ns is not None and device_ns <= self._last_device_ns:
            return out  # the same frame again
        self._last_device_ns = device_ns
        index = self._index
        self._index += 1
        out.append(no_body(self.sensor_id, index, device_ns, now_ns))
        if not wanted.depth:
            self._background_sent = False
            return out
        if not depth_due(self._last_depth_ns, now_ns, wanted.depth_fps, FPS):
            return out
        self._last_depth_ns = now_ns
        mm = depth_mm_from_sdk(
            depth.get_data(), depth.get_width(), depth.get_height(), depth.get_depth_scale()
        )
        image, _k = to_frame_size(mm, self._sdk_intrinsics)
        background = not self._background_sent
        self._background_sent = True
        out.append(
            DepthFrame(
                self.sensor_id,
                -1 if background else index,
                device_ns - (1 if background else 0),
                now_ns,
                image,
                is_background=background,
            )
        )
        return out

    def close(self) -> None:
        if self._pipeline is not None:
            self._pipeline.stop()
            self._pipeline = None
