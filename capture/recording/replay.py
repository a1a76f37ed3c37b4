"""Replay a recording as a live studio: the same :class:`~capture.source.SensorSource`.

Frames come back exactly as recorded (the recorded host and device times included), so
sync, reconstruction and scoring run unchanged on a replay. By default they come as fast
as they can be read; with ``realtime=True`` they are paced by their host times, using an
injected clock and sleep so that tests run without waiting.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Collection, Iterator

from capture.frames import DepthFrame, SensorFrame, SensorInfo
from capture.recording.format import FRAME_KINDS
from capture.recording.reader import Recording

NS_PER_S = 1_000_000_000

Clock = Callable[[], int]  # monotonic time in nanoseconds
Sleep = Callable[[float], None]  # waits the given number of seconds


class ReplaySource:
    """A :class:`~capture.source.SensorSource` over a recording.

    ``kinds`` picks skeleton and/or depth frames (background depth frames included);
    ``sensor_ids`` a subset of sensors. With ``realtime=True`` each frame is yielded no
    earlier than ``(host_time - first host_time) / speed`` after the first one, measured on
    ``clock`` (default :func:`time.monotonic_ns`), waiting with ``sleep`` (default
    :func:`time.sleep`). Background frames are setup data: they are yielded at once and do
    not set the time base, so a long pause between the empty-room capture and the session
    is not replayed. Each call of :meth:`frames` replays from the start.
    """

    def __init__(
        self,
        recording: Recording | str | os.PathLike[str],
        *,
        kinds: Collection[str] = FRAME_KINDS,
        sensor_ids: Collection[str] | None = None,
        realtime: bool = False,
        speed: float = 1.0,
        clock: Clock | None = None,
        sleep: Sleep | None = None,
    ) -> None:
        self.recording = recording if isinstance(recording, Recording) else Recording(recording)
        unknown = set(kinds) - FRAME_KINDS
        if unknown:
            raise ValueError(f"unknown frame kinds {sorted(unknown)}; use {sorted(FRAME_KINDS)}")
        if not speed > 0:
            raise ValueError(f"speed must be positive, got {speed}")
        self._kinds = frozenset(kinds)
        known = set(self.recording.sensor_ids)
        if sensor_ids is not None and not set(sensor_ids) <= known:
            raise ValueError(
                f"sensors {sorted(set(sensor_ids) - known)} are not in {self.recording.path}; "
                f"it has {sorted(known)}"
            )
        self._sensor_ids = None if sensor_ids is None else frozenset(sensor_ids)
        self._realtime = realtime
        self._speed = speed
        self._clock: Clock = clock or time.monotonic_ns
        self._sleep: Sleep = sleep or time.sleep

    def sensors(self) -> tuple[SensorInfo, ...]:
        return tuple(
            s
            for s in self.recording.sensors
            if self._sensor_ids is None or s.sensor_id in self._sensor_ids
        )

    def frames(self) -> Iterator[SensorFrame]:
        start_wall_ns: int | None = None
        start_host_ns = 0
        for frame in self.recording.frames(self._kinds, self._sensor_ids):
            if self._realtime and not (isinstance(frame, DepthFrame) and frame.is_background):
                if start_wall_ns is None:
                    start_wall_ns, start_host_ns = self._clock(), frame.host_time_ns
                else:
                    due_ns = start_wall_ns + (frame.host_time_ns - start_host_ns) / self._speed
                    wait_ns = due_ns - self._clock()
                    if wait_ns > 0:
                        self._sleep(wait_ns / NS_PER_S)
            yield frame
