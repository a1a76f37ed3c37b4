"""``--driver replay:FILE``: one sensor of a recording, played live on a node.

Like the simulated driver, frames are due at the session's time zero plus their host time
in the recording (counted from the recording's first frame, so every node replaying one
file keeps the sensors' timing). Depth frames are read from the file as they fall due,
when the server asks for them; the recording's empty-room frame goes first.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

from capture.drivers.base import DriverError
from capture.drivers.timeline import DepthImage, PlayedDriver, TimelinePlayer
from capture.frames import DepthFrame, SensorInfo, SkeletonFrame
from capture.recording.format import RecordingError
from capture.recording.reader import Recording


class ReplayDriver(PlayedDriver):
    """One sensor of an MCAP recording as a node driver."""

    def __init__(
        self, path: str | os.PathLike[str], sensor_id: str | None, loop: bool = False
    ) -> None:
        try:
            self.recording = Recording(path)
        except RecordingError as exc:
            raise DriverError(str(exc)) from exc
        ids = self.recording.sensor_ids
        if sensor_id is None:
            if len(ids) != 1:
                raise DriverError(f"{path} holds sensors {list(ids)}; pick one with --id")
            sensor_id = ids[0]
        if sensor_id not in ids:
            raise DriverError(f"{path} has no sensor {sensor_id!r}; it has {list(ids)}")
        self.sensor_id = sensor_id
        self.name = f"replay:{os.fspath(path)}"
        first = next(
            (f for f in self.recording.frames(kinds={"skeleton"}) if isinstance(f, SkeletonFrame)),
            None,
        )
        if first is None:
            raise DriverError(f"{path} has no skeleton frames to replay")
        self._origin_ns = first.host_time_ns  # the recording's first frame, every sensor
        frames = [
            SkeletonFrame(
                f.sensor_id,
                f.frame_index,
                f.device_time_ns,
                f.host_time_ns - self._origin_ns,
                f.body_tracked,
                f.joints_in_sensor,
                f.tracking,
            )
            for f in self.recording.frames(kinds={"skeleton"}, sensor_ids=[sensor_id])
            if isinstance(f, SkeletonFrame)
        ]
        if not frames:
            raise DriverError(f"{path}: sensor {sensor_id!r} has no skeleton frames")
        self.info = next(s for s in self.recording.sensors if s.sensor_id == sensor_id)
        self._indices = [f.frame_index for f in frames]
        self._depth_iter: Iterator[DepthFrame] | None = None
        self._depth_next: DepthFrame | None = None
        self._last_asked: int | None = None
        self.player = TimelinePlayer(
            frames, self.info.nominal_fps, loop, self._depth, self._background
        )

    def _depth_frames(self) -> Iterator[DepthFrame]:
        for f in self.recording.frames(kinds={"depth"}, sensor_ids=[self.sensor_id]):
            if isinstance(f, DepthFrame) and not f.is_background:
                yield f

    def _depth(self, position: int) -> DepthImage | None:
        """The recorded depth image of skeleton frame ``position``, if there is one."""
        index = self._indices[position]
        if self._last_asked is not None and index < self._last_asked:
            self._depth_iter = None  # the timeline went back (a loop): read from the start
        self._last_asked = index
        if self._depth_iter is None:
            self._depth_iter = self._depth_frames()
            self._depth_next = next(self._depth_iter, None)
        while self._depth_next is not None and self._depth_next.frame_index < index:
            self._depth_next = next(self._depth_iter, None)
        if self._depth_next is not None and self._depth_next.frame_index == index:
            return self._depth_next.depth_mm
        return None

    def _background(self) -> DepthImage | None:
        frame = self.recording.background_frames().get(self.sensor_id)
        return None if frame is None else frame.depth_mm


class FramesDriver(PlayedDriver):
    """Skeleton frames already in memory (a body-tracking file read by the caller) as a node
    driver: each due at the session's time zero plus its ``host_time_ns`` (from 0)."""

    def __init__(
        self, info: SensorInfo, frames: list[SkeletonFrame], name: str, loop: bool = False
    ) -> None:
        if not frames:
            raise DriverError(f"{name}: no frames to replay")
        self.sensor_id = info.sensor_id
        self.name = name
        self.info = info
        self.player = TimelinePlayer(frames, info.nominal_fps, loop)
