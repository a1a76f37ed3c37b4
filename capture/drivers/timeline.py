"""Playing one sensor's recorded or simulated frames in real time against a time zero.

Every node of a simulated (or replayed) studio plays the same timeline: frame ``i`` is due
at ``zero + host_time[i]`` on the node's clock, where ``zero`` is the session's time zero
the server announced (converted to the node's clock). Separate processes then reproduce
the studio's timing between sensors, and a node that joins late, or comes back after a
restart, plays from where the session is instead of from the start. With ``loop`` the
timeline repeats, its frame indices and device times carried on so they keep increasing.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from capture.drivers.base import Capture, Wanted
from capture.frames import DepthFrame, SensorInfo, SkeletonFrame

DepthImage = npt.NDArray[np.uint16]
# A frame due this long ago is skipped rather than sent late (the node was held up: a
# frozen process, a slow depth render); a live sensor would have dropped it too.
LATE_SKIP_NS = 100_000_000


class TimelinePlayer:
    """One sensor's frames, due at ``zero + host_time``; see the module docstring."""

    def __init__(
        self,
        frames: Sequence[SkeletonFrame],
        nominal_fps: float,
        loop: bool = False,
        depth_for: Callable[[int], DepthImage | None] | None = None,
        background: Callable[[], DepthImage | None] | None = None,
    ) -> None:
        if not frames:
            raise ValueError("a timeline needs at least one frame")
        self.frames = list(frames)
        self.host_ns = np.array([f.host_time_ns for f in frames], dtype=np.int64)
        if np.any(np.diff(self.host_ns) < 0) or self.host_ns[0] < 0:
            raise ValueError("timeline host times must start at or after zero and not decrease")
        self.period_ns = round(1e9 / nominal_fps)
        self.span_ns = int(self.host_ns[-1]) + self.period_ns  # one pass of a loop
        self.index_span = max(f.frame_index for f in frames) + 1
        self.loop = loop
        self._depth_for = depth_for
        self._background = background
        self._zero: int | None = None
        self._pos = 0
        self._pass = 0
        self._finished = False
        self._background_sent = False
        self._last_depth_due: int | None = None
        self.skipped = 0

    @property
    def finished(self) -> bool:
        return self._finished

    def start(self, zero_ns: int, now_ns: int) -> None:
        """Play from ``now_ns`` (frames due before it, less LATE_SKIP_NS, are not played)."""
        self._zero = zero_ns
        elapsed = now_ns - zero_ns - LATE_SKIP_NS
        self._pass = max(0, elapsed // self.span_ns) if self.loop else 0
        within = elapsed - self._pass * self.span_ns
        self._pos = int(np.searchsorted(self.host_ns, within, side="left"))
        self._finished = False
        self._background_sent = False
        self._last_depth_due = None
        if self._pos >= len(self.frames):
            self._next_pass()

    def _next_pass(self) -> None:
        if self.loop:
            self._pass += 1
            self._pos = 0
        else:
            self._finished = True

    def _due(self) -> int:
        assert self._zero is not None
        return self._zero + self._pass * self.span_ns + int(self.host_ns[self._pos])

    def next_due_ns(self) -> int | None:
        if self._zero is None or self._finished:
            return None
        return self._due()

    def _shifted(self, f: SkeletonFrame, due: int) -> SkeletonFrame:
        k = self._pass
        return SkeletonFrame(
            f.sensor_id,
            f.frame_index + k * self.index_span,
            f.device_time_ns + k * self.span_ns,
            due,
            f.body_tracked,
            f.joints_in_sensor,
            f.tracking,
        )

    def read(self, now_ns: int, wanted: Wanted) -> list[Capture]:
        out: list[Capture] = []
        if self._zero is None:
            return out
        if not wanted.depth:
            self._background_sent = False  # asked again later: the background comes first
        elif not self._background_sent and self._background is not None:
            self._background_sent = True
            image = self._background()
            if image is not None:
                first = self.frames[0]
                out.append(
                    DepthFrame(first.sensor_id, -1, first.device_time_ns - 1, now_ns, image, True)
                )
        while not self._finished and self._due() <= now_ns:
            due = self._due()
            if now_ns - due > LATE_SKIP_NS:
                self.skipped += 1
            else:
                frame = self._shifted(self.frames[self._pos], due)
                out.append(frame)
                if wanted.depth and self._depth_wanted(due, wanted.depth_fps):
                    image = None if self._depth_for is None else self._depth_for(self._pos)
                    if image is not None:
                        self._last_depth_due = due
                        out.append(
                            DepthFrame(
                                frame.sensor_id, frame.frame_index, frame.device_time_ns, due, image
                            )
                        )
            self._pos += 1
            if self._pos >= len(self.frames):
                self._next_pass()
        return out

    def _depth_wanted(self, due: int, fps: float) -> bool:
        if self._last_depth_due is None or fps <= 0:
            return fps > 0
        # Half a frame of slack, so 15 fps from a 30 fps sensor is every other frame.
        return due - self._last_depth_due >= 1e9 / fps - self.period_ns / 2


class PlayedDriver:
    """A driver that plays a known timeline (the simulated studio, a recording): the
    :class:`~capture.drivers.base.Driver` calls go to its :class:`TimelinePlayer`.
    Subclasses set ``info`` and ``player``."""

    info: SensorInfo
    player: TimelinePlayer

    def open(self) -> SensorInfo:
        return self.info

    def start(self, studio_zero_ns: int, now_ns: int) -> None:
        self.player.start(studio_zero_ns, now_ns)

    def next_due_ns(self) -> int | None:
        return self.player.next_due_ns()

    def read(self, now_ns: int, wanted: Wanted) -> list[Capture]:
        return self.player.read(now_ns, wanted)

    @property
    def finished(self) -> bool:
        return self.player.finished

    def close(self) -> None:
        pass
