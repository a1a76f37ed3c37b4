"""The project's own ctypes binding of the Azure Kinect Sensor SDK (``k4a``, 1.4) and the
Azure Kinect Body Tracking SDK (``k4abt``, 1.1): the documented C functions and struct
layouts the ``azure`` driver uses, nothing more.

The layouts follow ``k4atypes.h`` and ``k4abttypes.h``: ``k4a_device_configuration_t``
(36 bytes), ``k4a_calibration_t`` (1,032 bytes: two 128-byte camera calibrations, a 4x4
table of 48-byte extrinsics, two enums), ``k4abt_joint_t`` (32 bytes: position in mm,
orientation as w, x, y, z, confidence level), ``k4abt_skeleton_t`` (32 joints) and
``k4abt_tracker_configuration_t`` (passed by value; 1.1 added ``model_path``). Handles are
opaque pointers. Orbbec's K4A wrapper for the Femto Bolt and Mega exports the same API
under the same library names, so the same binding drives those cameras.

The libraries are found, in order: the paths in ``DOJO_K4A_LIBRARY`` /
``DOJO_K4ABT_LIBRARY``; the SDKs' usual install folders (Windows); the system's library
search (``libk4a.so.1.4``, ``k4a.dll``, ...). Nothing is loaded until a driver opens.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from capture.drivers.base import DriverError

K4A_LIBRARY_ENV = "DOJO_K4A_LIBRARY"
K4ABT_LIBRARY_ENV = "DOJO_K4ABT_LIBRARY"
K4A_INSTALL = (
    "install the Azure Kinect Sensor SDK 1.4 (Windows: the MSI from Microsoft; Ubuntu: "
    "apt install libk4a1.4), or for an Orbbec Femto Bolt / Mega, Orbbec's K4A wrapper; "
    f"or name the library in {K4A_LIBRARY_ENV}"
)
K4ABT_INSTALL = (
    "install the Azure Kinect Body Tracking SDK 1.1 (Windows: the MSI; Ubuntu: apt install "
    f"libk4abt1.1), which needs an NVIDIA GPU for its default mode; or name it in "
    f"{K4ABT_LIBRARY_ENV}"
)

# k4a_result_t, k4a_wait_result_t, k4a_buffer_result_t
RESULT_SUCCEEDED = 0
WAIT_SUCCEEDED, WAIT_FAILED, WAIT_TIMEOUT = 0, 1, 2
BUFFER_SUCCEEDED, BUFFER_TOO_SMALL = 0, 2
# k4a_depth_mode_t, k4a_color_resolution_t, k4a_image_format_t, k4a_fps_t
DEPTH_MODE_NFOV_UNBINNED = 2
COLOR_RESOLUTION_OFF = 0
IMAGE_FORMAT_COLOR_MJPG = 0
IMAGE_FORMAT_DEPTH16 = 4
FPS_30 = 2
# k4a_wired_sync_mode_t
SYNC_MODES = {"standalone": 0, "master": 1, "subordinate": 2}
# k4abt_sensor_orientation_t, k4abt_tracker_processing_mode_t
SENSOR_ORIENTATION_DEFAULT = 0
PROCESSING_MODES = {"gpu": 0, "cpu": 1, "cuda": 2, "tensorrt": 3, "directml": 4}
JOINT_COUNT_K4ABT = 32
# k4abt_joint_confidence_level_t
CONFIDENCE_NONE, CONFIDENCE_LOW, CONFIDENCE_MEDIUM, CONFIDENCE_HIGH = 0, 1, 2, 3

Handle = ctypes.c_void_p


class DeviceConfiguration(ctypes.Structure):
    _fields_ = [
        ("color_format", ctypes.c_int),
        ("color_resolution", ctypes.c_int),
        ("depth_mode", ctypes.c_int),
        ("camera_fps", ctypes.c_int),
        ("synchronized_images_only", ctypes.c_bool),
        ("depth_delay_off_color_usec", ctypes.c_int32),
        ("wired_sync_mode", ctypes.c_int),
        ("subordinate_delay_off_master_usec", ctypes.c_uint32),
        ("disable_streaming_indicator", ctypes.c_bool),
    ]


class CalibrationExtrinsics(ctypes.Structure):
    _fields_ = [("rotation", ctypes.c_float * 9), ("translation", ctypes.c_float * 3)]


class CalibrationIntrinsics(ctypes.Structure):
    # parameters: cx, cy, fx, fy, k1-k6, codx, cody, p2, p1, metric_radius
    _fields_ = [
        ("type", ctypes.c_int),
        ("parameter_count", ctypes.c_uint),
        ("parameters", ctypes.c_float * 15),
    ]


class CalibrationCamera(ctypes.Structure):
    _fields_ = [
        ("extrinsics", CalibrationExtrinsics),
        ("intrinsics", CalibrationIntrinsics),
        ("resolution_width", ctypes.c_int),
        ("resolution_height", ctypes.c_int),
        ("metric_radius", ctypes.c_float),
    ]


class Calibration(ctypes.Structure):
    _fields_ = [
        ("depth_camera_calibration", CalibrationCamera),
        ("color_camera_calibration", CalibrationCamera),
        ("extrinsics", (CalibrationExtrinsics * 4) * 4),
        ("depth_mode", ctypes.c_int),
        ("color_resolution", ctypes.c_int),
    ]


class Joint(ctypes.Structure):
    _fields_ = [
        ("position", ctypes.c_float * 3),  # mm, the depth camera's x right, y down, z ahead
        ("orientation", ctypes.c_float * 4),  # w, x, y, z
        ("confidence_level", ctypes.c_int),
    ]


class Skeleton(ctypes.Structure):
    _fields_ = [("joints", Joint * JOINT_COUNT_K4ABT)]


class TrackerConfiguration(ctypes.Structure):
    _fields_ = [
        ("sensor_orientation", ctypes.c_int),
        ("processing_mode", ctypes.c_int),
        ("gpu_device_id", ctypes.c_int32),
        ("model_path", ctypes.c_char_p),
    ]


# (name, result type, argument types) of what the driver calls.
K4A_FUNCTIONS: tuple[tuple[str, Any, Sequence[Any]], ...] = (
    ("k4a_device_get_installed_count", ctypes.c_uint32, ()),
    ("k4a_device_open", ctypes.c_int, (ctypes.c_uint32, ctypes.POINTER(Handle))),
    ("k4a_device_close", None, (Handle,)),
    (
        "k4a_device_get_serialnum",
        ctypes.c_int,
        (Handle, ctypes.c_char_p, ctypes.POINTER(ctypes.c_size_t)),
    ),
    (
        "k4a_device_get_sync_jack",
        ctypes.c_int,
        (Handle, ctypes.POINTER(ctypes.c_bool), ctypes.POINTER(ctypes.c_bool)),
    ),
    (
        "k4a_device_get_calibration",
        ctypes.c_int,
        (Handle, ctypes.c_int, ctypes.c_int, ctypes.POINTER(Calibration)),
    ),
    ("k4a_device_start_cameras", ctypes.c_int, (Handle, ctypes.POINTER(DeviceConfiguration))),
    ("k4a_device_stop_cameras", None, (Handle,)),
    ("k4a_device_get_capture", ctypes.c_int, (Handle, ctypes.POINTER(Handle), ctypes.c_int32)),
    ("k4a_capture_get_depth_image", Handle, (Handle,)),
    ("k4a_capture_release", None, (Handle,)),
    ("k4a_image_get_buffer", ctypes.POINTER(ctypes.c_uint8), (Handle,)),
    ("k4a_image_get_size", ctypes.c_size_t, (Handle,)),
    ("k4a_image_get_format", ctypes.c_int, (Handle,)),
    ("k4a_image_get_width_pixels", ctypes.c_int, (Handle,)),
    ("k4a_image_get_height_pixels", ctypes.c_int, (Handle,)),
    ("k4a_image_get_stride_bytes", ctypes.c_int, (Handle,)),
    ("k4a_image_get_device_timestamp_usec", ctypes.c_uint64, (Handle,)),
    ("k4a_image_release", None, (Handle,)),
)
K4ABT_FUNCTIONS: tuple[tuple[str, Any, Sequence[Any]], ...] = (
    (
        "k4abt_tracker_create",
        ctypes.c_int,
        (ctypes.POINTER(Calibration), TrackerConfiguration, ctypes.POINTER(Handle)),
    ),
    ("k4abt_tracker_shutdown", None, (Handle,)),
    ("k4abt_tracker_destroy", None, (Handle,)),
    ("k4abt_tracker_enqueue_capture", ctypes.c_int, (Handle, Handle, ctypes.c_int32)),
    ("k4abt_tracker_pop_result", ctypes.c_int, (Handle, ctypes.POINTER(Handle), ctypes.c_int32)),
    ("k4abt_frame_get_num_bodies", ctypes.c_uint32, (Handle,)),
    (
        "k4abt_frame_get_body_skeleton",
        ctypes.c_int,
        (Handle, ctypes.c_uint32, ctypes.POINTER(Skeleton)),
    ),
    ("k4abt_frame_get_body_id", ctypes.c_uint32, (Handle, ctypes.c_uint32)),
    ("k4abt_frame_get_device_timestamp_usec", ctypes.c_uint64, (Handle,)),
    ("k4abt_frame_release", None, (Handle,)),
)

_BIN = r"sdk\windows-desktop\amd64\release\bin"
_WINDOWS_FOLDERS = {
    "k4a": (rf"C:\Program Files\Azure Kinect SDK v1.4.1\{_BIN}",),
    "k4abt": (rf"C:\Program Files\Azure Kinect Body Tracking SDK\{_BIN}",),
}
_SONAMES = {"k4a": ("libk4a.so.1.4", "libk4a.so"), "k4abt": ("libk4abt.so.1.1", "libk4abt.so")}


def library_candidates(name: str, env: str) -> list[str]:
    """Where ``name`` (``k4a`` or ``k4abt``) is looked for, in order."""
    found: list[str] = []
    if os.environ.get(env):
        return [os.environ[env]]
    if sys.platform == "win32":
        found += [str(Path(folder) / f"{name}.dll") for folder in _WINDOWS_FOLDERS[name]]
        found.append(f"{name}.dll")
    else:
        found += list(_SONAMES[name])
    system = ctypes.util.find_library(name)
    if system and system not in found:
        found.append(system)
    return found


@dataclass(frozen=True)
class Library:
    """A loaded SDK library, its functions typed, and the file it came from."""

    dll: Any
    path: str


def load_library(
    name: str, env: str, functions: Sequence[tuple[str, Any, Sequence[Any]]], install: str
) -> Library:
    """Load ``name`` and type its ``functions``; :class:`DriverError` naming what to
    install (and what was tried) when it cannot be found or lacks a function."""
    tried = library_candidates(name, env)
    errors = []
    for path in tried:
        if sys.platform == "win32" and Path(path).parent.is_dir():
            os.add_dll_directory(str(Path(path).parent))  # its own dependencies sit beside it
        try:
            dll = ctypes.CDLL(path)
        except OSError as exc:
            errors.append(f"{path}: {exc}")
            continue
        for fname, restype, argtypes in functions:
            try:
                fn = getattr(dll, fname)
            except AttributeError:
                raise DriverError(
                    f"{path} has no {fname}(): not the {name} SDK this program was written "
                    f"against; {install}"
                ) from None
            fn.restype = restype
            fn.argtypes = list(argtypes)
        return Library(dll, path)
    raise DriverError(f"the {name} library was not found (tried {', '.join(tried)}); {install}")


def load_k4a() -> Library:
    return load_library("k4a", K4A_LIBRARY_ENV, K4A_FUNCTIONS, K4A_INSTALL)


def load_k4abt() -> Library:
    return load_library("k4abt", K4ABT_LIBRARY_ENV, K4ABT_FUNCTIONS, K4ABT_INSTALL)
