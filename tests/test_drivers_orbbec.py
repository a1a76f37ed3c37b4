"""The Orbbec Femto driver's conversion of SDK data, on SDK-shaped data built here
(frames with ``get_data``, ``get_width``, ``get_height``, ``get_depth_scale``,
``get_timestamp_us``, as ``pyorbbecsdk``'s ``DepthFrame``)."""

from __future__ import annotations

import importlib.util
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from capture.drivers.base import DriverError, Wanted
from capture.drivers.orbbec import (
    OrbbecDriver,
    depth_mm_from_sdk,
    intrinsics_from_sdk,
)
from capture.drivers.shared import to_frame_size
from capture.frames import DepthFrame, SkeletonFrame
from trainer.cli import main

SDK_K = SimpleNamespace(fx=504.2, fy=504.3, cx=321.7, cy=331.9, width=640, height=576)


class SdkDepthFrame:
    def __init__(self, image: np.ndarray, scale: float, timestamp_us: int) -> None:
        self._data = image.astype("<u2").tobytes()
        self._h, self._w = image.shape
        self._scale, self._ts = scale, timestamp_us

    def get_data(self) -> bytes:
        return self._data

    def get_width(self) -> int:
        return self._w

    def get_height(self) -> int:
        return self._h

    def get_depth_scale(self) -> float:
        return self._scale

    def get_timestamp_us(self) -> int:
        return self._ts


def test_depth_units_and_crop_keep_the_geometry() -> None:
    raw = np.full((576, 640), 4000, np.uint16)
    mm = depth_mm_from_sdk(SdkDepthFrame(raw, 0.5, 1).get_data(), 640, 576, 0.5)
    assert mm.shape == (576, 640) and int(mm[0, 0]) == 2000
    k = intrinsics_from_sdk(SDK_K)
    # A point's pixel, before and after the crop: the same point of the same surface.
    x, y, z = -0.3, 0.2, 2.0
    u, v = round(k.cx - k.fx * x / z), round(k.cy - k.fy * y / z)
    mm[v, u] = 1234
    image, kk = to_frame_size(mm, k)
    assert image.shape == (424, 512) and (kk.width, kk.height) == (512, 424)
    u2, v2 = round(kk.cx - kk.fx * x / z), round(kk.cy - kk.fy * y / z)
    assert int(image[v2, u2]) == 1234
    small, ks = to_frame_size(
        np.ones((288, 320), np.uint16),
        intrinsics_from_sdk(SimpleNamespace(fx=250, fy=250, cx=160, cy=144, width=320, height=288)),
    )
    assert small.shape == (424, 512) and int(small.sum()) == 288 * 320 and ks.cx == 160 + 96
    with pytest.raises(DriverError, match="expected 640x576"):
        depth_mm_from_sdk(b"\0\0" * 10, 640, 576, 1.0)


class FakePipeline:
    def __init__(self, timestamps: list[int]) -> None:
        self._ts = list(timestamps)

    def wait_for_frames(self, timeout_ms: int) -> Any:
        if not self._ts:
            return None
        frame = SdkDepthFrame(np.full((576, 640), 1500, np.uint16), 1.0, self._ts.pop(0))
        return SimpleNamespace(get_depth_frame=lambda: frame)

    def stop(self) -> None:
        pass


def test_driver_sends_bodiless_skeletons_and_depth_when_asked() -> None:
    driver = OrbbecDriver("side")
    driver._pipeline = FakePipeline([1000, 1000, 34_333, 67_666])
    driver._sdk_intrinsics = intrinsics_from_sdk(SDK_K)
    got = [
        f for t in range(4) for f in driver.read(t * 34_000_000, Wanted(depth=True, depth_fps=30))
    ]
    skel = [f for f in got if isinstance(f, SkeletonFrame)]
    depth = [f for f in got if isinstance(f, DepthFrame)]
    assert [f.device_time_ns for f in skel] == [1_000_000, 34_333_000, 67_666_000]  # repeat dropped
    assert not any(f.body_tracked for f in skel) and np.isnan(skel[0].joints_in_sensor).all()
    assert depth[0].is_background and depth[1].depth_mm.shape == (424, 512)
    assert int(depth[1].depth_mm[200, 200]) == 1500


@pytest.mark.skipif(importlib.util.find_spec("pyorbbecsdk") is not None, reason="SDK installed")
def test_without_the_sdk_the_error_says_to_install_with_no_deps(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(DriverError, match="pip install --no-deps pyorbbecsdk2"):
        OrbbecDriver("side").open()
    assert main(["node", "--driver", "orbbec", "--server", "tcp://127.0.0.1:9"]) == 1
    assert "pyorbbecsdk2" in capsys.readouterr().err


@pytest.mark.hardware
def test_a_real_femto_streams_depth() -> None:
    pytest.importorskip("pyorbbecsdk")
    driver = OrbbecDriver("side")
    try:
        info = driver.open()
    except DriverError as exc:
        pytest.skip(f"no Orbbec device: {exc}")
    try:
        import time

        deadline = time.monotonic() + 5
        depth: list[DepthFrame] = []
        while time.monotonic() < deadline and len(depth) < 3:
            depth += [
                f
                for f in driver.read(time.monotonic_ns(), Wanted(True, 30))
                if isinstance(f, DepthFrame)
            ]
        assert len(depth) == 3 and info.intrinsics.width == 512
        assert (depth[-1].depth_mm > 0).mean() > 0.2  # the room returns depth
    finally:
        driver.close()
