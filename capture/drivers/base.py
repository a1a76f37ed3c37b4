"""The driver interface a capture node runs, and its errors.

A driver yields :class:`~capture.frames.SkeletonFrame` (and, when asked, depth) frames of
one sensor. Their ``host_time_ns`` is the node's own clock when the node got the frame
from the sensor (the node sends it; the server stamps its own arrival time).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from capture.errors import CaptureError
from capture.frames import DepthFrame, SensorInfo, SkeletonFrame

Capture = SkeletonFrame | DepthFrame


class DriverError(CaptureError, RuntimeError):
    """A driver cannot run: its SDK is missing (the message says what to install), no
    device is attached, or its input is unusable."""


@dataclass(frozen=True)
class Wanted:
    """What the server asked this node for beyond skeletons."""

    depth: bool = False
    depth_fps: float = 15.0


class Driver(Protocol):
    name: str

    def open(self) -> SensorInfo:
        """Open the sensor; :class:`DriverError` with an install hint if it cannot."""
        ...

    def start(self, studio_zero_ns: int, now_ns: int) -> None:
        """(Re)start at the session's time zero, on the node's clock (timelines use it;
        devices free-run and ignore it)."""
        ...

    def next_due_ns(self) -> int | None:
        """When the next frame is due on the node's clock, if the driver knows."""
        ...

    def read(self, now_ns: int, wanted: Wanted) -> list[Capture]:
        """The frames available by ``now_ns`` (never blocks for long)."""
        ...

    @property
    def finished(self) -> bool:
        """True when a timeline has played to its end (devices never finish)."""
        ...

    def close(self) -> None: ...


class FreeRunning:
    """What a device's driver says of time: it free-runs (no session zero to keep, no frame
    due it can tell in advance) and never finishes."""

    def start(self, studio_zero_ns: int, now_ns: int) -> None:
        pass

    def next_due_ns(self) -> int | None:
        return None

    @property
    def finished(self) -> bool:
        return False


def missing_sdk(module: str, install: str) -> DriverError:
    return DriverError(f"the '{module}' package is not installed; {install}")


def depth_due(last_ns: int | None, now_ns: int, fps: float, sensor_fps: float = 30.0) -> bool:
    """Whether a depth frame is due at ``fps``, with half a sensor frame of slack (so 15 fps
    from a 30 fps sensor is every other frame, not every third)."""
    if fps <= 0:
        return False
    return last_ns is None or now_ns - last_ns >= 1e9 / fps - 0.5e9 / sensor_fps
