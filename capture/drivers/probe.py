"""What a sensor PC can run: which device drivers load, which SDKs they found, which devices
are attached, and a short capture from each (``dojo doctor``)."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from capture.drivers.base import DriverError, Wanted
from capture.frames import DepthFrame, SkeletonFrame

# A capture check passes at this share of the sensor's nominal rate or more.
MIN_RATE_SHARE = 0.66

INSTALL = {
    "azure": {
        "win32": "the Azure Kinect Sensor SDK 1.4.1 and Body Tracking SDK 1.1.2 MSIs from "
        "Microsoft (for a Femto Bolt / Mega: Orbbec's K4A wrapper instead of the Sensor SDK)",
        "linux": "apt install libk4a1.4 libk4abt1.1 (Microsoft's package feed, Ubuntu 18.04/"
        "20.04; for a Femto Bolt / Mega: Orbbec's K4A wrapper instead of libk4a)",
    },
    "kinect2": {
        "win32": "the Kinect for Windows SDK 2.0 (KinectSDK-v2.0_1409-Setup.exe)",
        "linux": "Windows only: the Kinect for Windows SDK 2.0 has no Linux build",
    },
    "orbbec": {
        "win32": "pip install --no-deps pyorbbecsdk2",
        "linux": "pip install --no-deps pyorbbecsdk2 (and Orbbec's udev rules)",
    },
}


def install_line(driver: str) -> str:
    lines = INSTALL[driver]
    return lines.get(sys.platform, lines["linux"])


@dataclass(frozen=True)
class DriverCheck:
    """One driver on this PC: whether its SDK loads (and from where), and its devices."""

    driver: str
    loads: bool
    found: str  # the library or package found, or why none
    devices: int | None = None  # None: the SDK cannot count them
    install: str = ""


@dataclass(frozen=True)
class CaptureCheck:
    """A short capture from one device."""

    driver: str
    device: int
    seconds: float
    skeleton_frames: int = 0
    body_frames: int = 0
    depth_frames: int = 0
    depth_valid_share: float = 0.0  # of the last depth frame's pixels, those with a depth
    fps: float = 0.0
    nominal_fps: float = 30.0
    tracks_bodies: bool = True
    error: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """Frames come at the sensor's rate from a driver that tracks bodies."""
        return (
            not self.error and self.tracks_bodies and self.fps >= MIN_RATE_SHARE * self.nominal_fps
        )


def _azure() -> DriverCheck:
    from capture.drivers import k4a_binding as k4a

    try:
        lib = k4a.load_k4a()
        bt = k4a.load_k4abt()
    except DriverError as exc:
        return DriverCheck("azure", False, str(exc), install=install_line("azure"))
    count = int(lib.dll.k4a_device_get_installed_count())
    return DriverCheck("azure", True, f"{lib.path}; body tracking {bt.path}", count)


def _kinect2() -> DriverCheck:
    from capture.drivers import kinect20_binding as k20

    try:
        dll = k20.load_runtime()
    except DriverError as exc:
        return DriverCheck("kinect2", False, str(exc), install=install_line("kinect2"))
    # The runtime's default sensor exists with nothing plugged in: only opening tells.
    return DriverCheck("kinect2", True, f"the Kinect v2 runtime ({dll._name})", None)


def _orbbec() -> DriverCheck:
    from capture.drivers.orbbec import sdk_status

    try:
        found, count = sdk_status()
    except DriverError:
        missing = "the pyorbbecsdk2 package is not installed"
        return DriverCheck("orbbec", False, missing, install=install_line("orbbec"))
    return DriverCheck("orbbec", True, found, count)


DRIVER_CHECKS: dict[str, Callable[[], DriverCheck]] = {
    "azure": _azure,
    "kinect2": _kinect2,
    "orbbec": _orbbec,
}


def check_drivers() -> list[DriverCheck]:
    return [check() for check in DRIVER_CHECKS.values()]


def test_capture(driver: Any, name: str, device: int, seconds: float) -> CaptureCheck:
    """Open ``driver``, read its frames (depth asked for) for ``seconds``, and close it."""
    try:
        info = driver.open()
    except DriverError as exc:
        return CaptureCheck(name, device, seconds, error=str(exc))
    skeletons: list[SkeletonFrame] = []
    depth: list[DepthFrame] = []
    wanted = Wanted(depth=True, depth_fps=5.0)
    start = time.monotonic()
    try:
        driver.start(time.monotonic_ns(), time.monotonic_ns())
        while time.monotonic() - start < seconds:
            for f in driver.read(time.monotonic_ns(), wanted):
                if isinstance(f, SkeletonFrame):
                    skeletons.append(f)
                elif isinstance(f, DepthFrame):
                    depth.append(f)
            time.sleep(0.002)
    except DriverError as exc:
        return CaptureCheck(name, device, seconds, len(skeletons), error=str(exc))
    finally:
        driver.close()
    span_s = (
        (skeletons[-1].device_time_ns - skeletons[0].device_time_ns) / 1e9
        if len(skeletons) > 1
        else 0.0
    )
    fps = (len(skeletons) - 1) / span_s if span_s > 0 else 0.0
    valid = float(np.mean(depth[-1].depth_mm > 0)) if depth else 0.0
    bodies = sum(f.body_tracked for f in skeletons)
    notes = []
    if not info.tracks_bodies:
        notes.append("this driver has no body tracker: the sensor can calibrate, not track")
    elif skeletons and bodies == 0:
        notes.append("no body seen: stand in front of the sensor to check the tracking")
    return CaptureCheck(
        name, device, seconds, len(skeletons), bodies, len(depth), valid, fps,
        info.nominal_fps, info.tracks_bodies, "", notes,
    )  # fmt: skip
