"""``--driver azure``: an Azure Kinect DK, or an Orbbec Femto Bolt / Mega through Orbbec's
K4A wrapper, with the Azure Kinect Body Tracking SDK (:mod:`capture.drivers.k4a_binding`).

The depth camera runs in the narrow field of view unbinned mode (640x576) at 30 fps, the
colour camera off. Every capture goes to the body tracker, which works on its own thread
(on the GPU by default); its results are taken as they come. What the conversion does:

- the 32 k4abt joints become our 25 (:mod:`capture.k4abt_joints`): the same joints by
  name, SpineShoulder from SPINE_CHEST (where the clavicles start); the eyes, ears, nose
  and clavicles are dropped;
- confidence levels become tracking states: MEDIUM and HIGH tracked, LOW (predicted, as
  when occluded) inferred, NONE not tracked (NaN);
- positions in mm in the depth camera's space (x right, y down, z ahead) become metres in
  ours (x to the sensor's left, y up, z ahead): a half turn about z, so left and right
  labels keep their meaning;
- among several bodies, the one followed so far, else the one nearest the optical axis;
- ``device_time_ns`` is the body frame's device timestamp (us, the depth exposure's);
- depth images (when the server asks) are the capture's DEPTH16 millimetres, centre-cropped
  to 512x424 with the factory intrinsics' principal point moved along;
- the sync cable: ``sync_role`` ``master`` or ``subordinate`` (with its delay) configures
  the device's wired sync mode, after checking that the jack it needs holds a cable. Start
  the subordinates before the master: they wait for its pulse.
"""

from __future__ import annotations

import ctypes
import math
from typing import Any

import numpy as np
import numpy.typing as npt

from capture.drivers import k4a_binding as k4a
from capture.drivers.base import Capture, DriverError, FreeRunning, Wanted, depth_due
from capture.drivers.shared import followed_frame, to_frame_size
from capture.frames import AZURE_NFOV_CROPPED, DepthFrame, Intrinsics, SensorInfo, SkeletonFrame
from capture.k4abt_joints import K4ABT_OF_JOINT, k4abt_to_ours
from capture.skeleton import INFERRED, NOT_TRACKED, TRACKED

FPS = 30
NFOV_UNBINNED_RANGE_M = (0.5, 3.86)
# Capture and tracker calls never wait: a node's loop polls.
NO_WAIT_MS = 0
# Captures taken per read at most (the SDK queues a few when the node was busy).
CAPTURES_PER_READ = 4
STATE_OF_CONFIDENCE = (NOT_TRACKED, INFERRED, TRACKED, TRACKED)  # NONE, LOW, MEDIUM, HIGH


def skeleton_arrays(
    skeleton: k4a.Skeleton,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8]]:
    """A k4abt skeleton as our ``(25, 3) float32`` metres (NaN where not tracked) and states."""
    raw = np.ctypeslib.as_array(skeleton.joints)  # structured: position, orientation, level
    positions = k4abt_to_ours(raw["position"])
    levels = np.asarray(raw["confidence_level"])[list(K4ABT_OF_JOINT)]
    states = np.array(
        [
            STATE_OF_CONFIDENCE[c] if 0 <= c < len(STATE_OF_CONFIDENCE) else NOT_TRACKED
            for c in levels
        ],
        dtype=np.uint8,
    )
    states[~np.isfinite(positions).all(axis=1)] = NOT_TRACKED
    positions[states == NOT_TRACKED] = np.nan
    return positions.astype(np.float32), states


def intrinsics_from_calibration(calibration: k4a.Calibration) -> Intrinsics:
    """The depth camera's factory intrinsics (pinhole part) for the mode it was read in."""
    camera = calibration.depth_camera_calibration
    cx, cy, fx, fy = (float(v) for v in camera.intrinsics.parameters[:4])
    width, height = int(camera.resolution_width), int(camera.resolution_height)
    if not (fx > 0 and fy > 0 and width > 0 and height > 0 and math.isfinite(cx + cy)):
        raise DriverError(
            f"the device's depth calibration is unusable (fx {fx}, fy {fy}, {width}x{height})"
        )
    return Intrinsics(fx, fy, cx, cy, width, height, *NFOV_UNBINNED_RANGE_M)


def depth_mm(lib: Any, image: Any) -> npt.NDArray[np.uint16]:
    """A DEPTH16 ``k4a_image_t`` as a ``(height, width) uint16`` copy (mm)."""
    fmt = int(lib.k4a_image_get_format(image))
    width, height = (
        int(lib.k4a_image_get_width_pixels(image)),
        int(lib.k4a_image_get_height_pixels(image)),
    )
    stride, size = int(lib.k4a_image_get_stride_bytes(image)), int(lib.k4a_image_get_size(image))
    if fmt != k4a.IMAGE_FORMAT_DEPTH16 or width <= 0 or height <= 0 or stride < 2 * width:
        raise DriverError(
            f"the capture's depth image is format {fmt}, {width}x{height}, stride {stride}; "
            "expected DEPTH16"
        )
    if size < stride * height:
        raise DriverError(f"the depth image holds {size} bytes, fewer than {stride}x{height}")
    buffer = ctypes.string_at(lib.k4a_image_get_buffer(image), stride * height)
    rows = np.frombuffer(buffer, dtype="<u2").reshape(height, stride // 2)
    return np.ascontiguousarray(rows[:, :width])


class AzureKinectDriver(FreeRunning):
    """An Azure Kinect (or K4A-compatible Femto) on this PC, ``device_index`` among those
    attached, its body tracker in ``processing_mode`` (k4abt's: gpu, cpu, cuda, tensorrt,
    directml)."""

    def __init__(
        self,
        sensor_id: str,
        device_index: int = 0,
        sync_role: str = "standalone",
        sync_delay_us: int = 0,
        processing_mode: str = "gpu",
    ) -> None:
        if sync_role not in k4a.SYNC_MODES:
            raise DriverError(
                f"sync role {sync_role!r}: expected one of {', '.join(k4a.SYNC_MODES)}"
            )
        if processing_mode not in k4a.PROCESSING_MODES:
            raise DriverError(
                f"processing mode {processing_mode!r}: expected one of "
                f"{', '.join(k4a.PROCESSING_MODES)}"
            )
        if sync_delay_us < 0 or (sync_delay_us and sync_role != "subordinate"):
            raise DriverError("a sync delay is for a subordinate, and never negative")
        self.sensor_id = sensor_id
        self.device_index = device_index
        self.sync_role = sync_role
        self.sync_delay_us = sync_delay_us
        self.processing_mode = processing_mode
        self.name = "azure"
        self.serial = ""
        self._k4a: Any = None
        self._k4abt: Any = None
        self._device: Any = None
        self._tracker: Any = None
        self._cameras_on = False
        self._sdk_intrinsics: Intrinsics | None = None
        self._index = 0
        self._body_id: int | None = None
        self._background_sent = False
        self._last_depth_ns: int | None = None
        self.captures_dropped = 0  # captures the tracker had no room for
        self.info = SensorInfo(sensor_id, AZURE_NFOV_CROPPED)

    def open(self) -> SensorInfo:
        lib = k4a.load_k4a()
        bt = k4a.load_k4abt()
        self._k4a, self._k4abt = lib.dll, bt.dll
        try:
            self._open_device()
            self._start()
        except DriverError:
            self.close()
            raise
        assert self._sdk_intrinsics is not None
        blank = np.zeros((self._sdk_intrinsics.height, self._sdk_intrinsics.width), np.uint16)
        self.info = SensorInfo(
            self.sensor_id,
            to_frame_size(blank, self._sdk_intrinsics)[1],
            float(FPS),
            sync_role=self.sync_role,
            sync_delay_us=self.sync_delay_us,
        )
        return self.info

    def _open_device(self) -> None:
        sdk = self._k4a
        count = int(sdk.k4a_device_get_installed_count())
        if count <= self.device_index:
            raise DriverError(
                f"no Azure Kinect device {self.device_index}: {count} attached (is it powered "
                "and on a USB 3 port?)"
            )
        device = k4a.Handle()
        if sdk.k4a_device_open(self.device_index, ctypes.byref(device)) != k4a.RESULT_SUCCEEDED:
            raise DriverError(
                f"Azure Kinect device {self.device_index} could not be opened (in use?)"
            )
        self._device = device
        size = ctypes.c_size_t(64)
        serial = ctypes.create_string_buffer(size.value)
        if sdk.k4a_device_get_serialnum(device, serial, ctypes.byref(size)) == k4a.BUFFER_SUCCEEDED:
            self.serial = serial.value.decode("ascii", "replace")
        if self.sync_role != "standalone":
            jack_in, jack_out = ctypes.c_bool(), ctypes.c_bool()
            if sdk.k4a_device_get_sync_jack(device, ctypes.byref(jack_in), ctypes.byref(jack_out)):
                raise DriverError("the device could not report its sync jacks")
            needed, plugged = (
                ("sync out", jack_out.value)
                if self.sync_role == "master"
                else ("sync in", jack_in.value)
            )
            if not plugged:
                raise DriverError(
                    f"--sync {self.sync_role} needs a cable in the {needed} jack of device "
                    f"{self.device_index} ({self.serial or 'no serial'}); none is connected"
                )

    def _start(self) -> None:
        sdk, device = self._k4a, self._device
        calibration = k4a.Calibration()
        status = sdk.k4a_device_get_calibration(
            device,
            k4a.DEPTH_MODE_NFOV_UNBINNED,
            k4a.COLOR_RESOLUTION_OFF,
            ctypes.byref(calibration),
        )
        if status != k4a.RESULT_SUCCEEDED:
            raise DriverError("the device's factory calibration could not be read")
        self._sdk_intrinsics = intrinsics_from_calibration(calibration)
        config = k4a.DeviceConfiguration(
            color_format=k4a.IMAGE_FORMAT_COLOR_MJPG,
            color_resolution=k4a.COLOR_RESOLUTION_OFF,
            depth_mode=k4a.DEPTH_MODE_NFOV_UNBINNED,
            camera_fps=k4a.FPS_30,
            synchronized_images_only=False,
            depth_delay_off_color_usec=0,
            wired_sync_mode=k4a.SYNC_MODES[self.sync_role],
            subordinate_delay_off_master_usec=self.sync_delay_us,
            disable_streaming_indicator=False,
        )
        if sdk.k4a_device_start_cameras(device, ctypes.byref(config)) != k4a.RESULT_SUCCEEDED:
            raise DriverError(
                f"the depth camera of device {self.device_index} would not start "
                f"(sync {self.sync_role}; a subordinate needs its master's pulse)"
            )
        self._cameras_on = True
        tracker = k4a.Handle()
        tracker_config = k4a.TrackerConfiguration(
            k4a.SENSOR_ORIENTATION_DEFAULT, k4a.PROCESSING_MODES[self.processing_mode], 0, None
        )
        status = self._k4abt.k4abt_tracker_create(
            ctypes.byref(calibration), tracker_config, ctypes.byref(tracker)
        )
        if status != k4a.RESULT_SUCCEEDED:
            raise DriverError(
                f"the body tracker would not start in {self.processing_mode} mode (the default "
                "needs an NVIDIA GPU with CUDA; try --processing cpu, or directml on Windows)"
            )
        self._tracker = tracker

    def read(self, now_ns: int, wanted: Wanted) -> list[Capture]:
        out: list[Capture] = []
        if self._tracker is None:
            return out
        for _ in range(CAPTURES_PER_READ):
            capture = k4a.Handle()
            status = self._k4a.k4a_device_get_capture(
                self._device, ctypes.byref(capture), NO_WAIT_MS
            )
            if status == k4a.WAIT_FAILED:
                raise DriverError(
                    f"Azure Kinect device {self.device_index} stopped delivering captures"
                )
            if status != k4a.WAIT_SUCCEEDED:
                break
            try:
                out.extend(self._take_capture(capture, now_ns, wanted))
            finally:
                self._k4a.k4a_capture_release(capture)
        if not wanted.depth:
            self._background_sent = False
        out.extend(self._body_frames(now_ns))
        return out

    def _take_capture(self, capture: Any, now_ns: int, wanted: Wanted) -> list[Capture]:
        """Hand one capture to the tracker; its depth image when one is due."""
        queued = self._k4abt.k4abt_tracker_enqueue_capture(self._tracker, capture, NO_WAIT_MS)
        if queued == k4a.WAIT_FAILED:
            raise DriverError("the body tracker refused a capture")
        if queued == k4a.WAIT_TIMEOUT:
            self.captures_dropped += 1  # the tracker is behind: this instant goes untracked
        if wanted.depth and depth_due(self._last_depth_ns, now_ns, wanted.depth_fps, FPS):
            frame = self._depth_frame(capture, now_ns)
            if frame is not None:
                return [frame]
        return []

    def _body_frames(self, now_ns: int) -> list[SkeletonFrame]:
        bt = self._k4abt
        frames: list[SkeletonFrame] = []
        while True:
            result = k4a.Handle()
            status = bt.k4abt_tracker_pop_result(self._tracker, ctypes.byref(result), NO_WAIT_MS)
            if status == k4a.WAIT_TIMEOUT:
                return frames
            if status != k4a.WAIT_SUCCEEDED:
                raise DriverError("the body tracker failed to give a result")
            try:
                frames.append(self._skeleton_frame(result, now_ns))
            finally:
                bt.k4abt_frame_release(result)

    def _skeleton_frame(self, result: Any, now_ns: int) -> SkeletonFrame:
        bt = self._k4abt
        device_ns = int(bt.k4abt_frame_get_device_timestamp_usec(result)) * 1000
        index = self._index
        self._index += 1
        bodies = []
        for k in range(int(bt.k4abt_frame_get_num_bodies(result))):
            skeleton = k4a.Skeleton()
            if bt.k4abt_frame_get_body_skeleton(result, k, ctypes.byref(skeleton)):
                raise DriverError(f"the body tracker could not give body {k} of a frame")
            joints, states = skeleton_arrays(skeleton)
            bodies.append((int(bt.k4abt_frame_get_body_id(result, k)), joints, states))
        frame, self._body_id = followed_frame(
            self.sensor_id, index, device_ns, now_ns, bodies, self._body_id
        )
        return frame

    def _depth_frame(self, capture: Any, now_ns: int) -> DepthFrame | None:
        sdk = self._k4a
        image = sdk.k4a_capture_get_depth_image(capture)
        if not image:
            return None  # a capture without depth (the camera dropped it)
        try:
            mm = depth_mm(sdk, image)
            device_ns = int(sdk.k4a_image_get_device_timestamp_usec(image)) * 1000
        finally:
            sdk.k4a_image_release(image)
        assert self._sdk_intrinsics is not None
        cropped, _ = to_frame_size(mm, self._sdk_intrinsics)
        self._last_depth_ns = now_ns
        background = not self._background_sent
        self._background_sent = True
        return DepthFrame(
            self.sensor_id,
            -1 if background else self._index,
            device_ns - (1 if background else 0),
            now_ns,
            cropped,
            is_background=background,
        )

    def close(self) -> None:
        if self._tracker is not None:
            self._k4abt.k4abt_tracker_shutdown(self._tracker)
            self._k4abt.k4abt_tracker_destroy(self._tracker)
            self._tracker = None
        if self._cameras_on:
            self._k4a.k4a_device_stop_cameras(self._device)
            self._cameras_on = False
        if self._device is not None:
            self._k4a.k4a_device_close(self._device)
            self._device = None
