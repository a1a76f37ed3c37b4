"""What the device drivers' tests share: reading a driver for a while, and the hardware
check that a real sensor's joints land on the body in its own depth image."""

from __future__ import annotations

import time
from typing import Any

import pytest

from capture.drivers.base import DriverError, Wanted
from capture.frames import DepthFrame, SensorInfo, SkeletonFrame
from capture.skeleton import Joint as J


def read_for(driver: Any, seconds: float, wanted: Wanted) -> list[object]:
    """Every frame ``driver`` gives in ``seconds`` of polling."""
    frames: list[object] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        frames += driver.read(time.monotonic_ns(), wanted)
        time.sleep(0.005)
    return frames


def joints_land_on_the_body(driver: Any, sensor: str, seconds: float = 15.0) -> None:
    """A real sensor: a tracked body's SpineMid, projected with the driver's intrinsics,
    lands on a depth pixel at its own distance (skips without the ``sensor`` or when
    nobody stood in front of it). The driver is opened and closed here."""
    try:
        info = driver.open()
    except DriverError as exc:
        pytest.skip(f"no {sensor} here: {exc}")
    try:
        _lands(driver, info, seconds)
    finally:
        driver.close()


def _lands(driver: Any, info: SensorInfo, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    body: SkeletonFrame | None = None
    image: DepthFrame | None = None
    while time.monotonic() < deadline and (body is None or image is None or image.is_background):
        for f in driver.read(time.monotonic_ns(), Wanted(depth=True, depth_fps=30)):
            if isinstance(f, SkeletonFrame) and f.body_tracked:
                body = f
            elif isinstance(f, DepthFrame):
                image = f
        time.sleep(0.005)
    if body is None or image is None:
        pytest.skip("nobody stood in front of the sensor")
    x, y, z = body.joints_in_sensor[J.SpineMid]
    k = info.intrinsics
    u, v = round(k.cx - k.fx * x / z), round(k.cy - k.fy * y / z)
    assert abs(image.depth_mm[v, u] / 1000 - z) < 0.15  # our projection hits the body
