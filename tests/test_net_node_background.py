"""A node sends its empty-room frame at the start of every depth stream, until it gets out."""

from __future__ import annotations

import numpy as np

from capture.drivers.base import Wanted
from capture.frames import KINECT_V2_DEPTH, DepthFrame, SensorInfo
from capture.net.node import CaptureNode
from capture.net.wire import STREAM_DEPTH, Streams

EMPTY_ROOM = DepthFrame("front", 0, 0, 0, np.full((424, 512), 3000, np.uint16), True)


class OnceDriver:
    """Gives the background on its first read only, as a sensor's driver does."""

    name = "test"

    def __init__(self) -> None:
        self.reads = 0

    def open(self) -> SensorInfo:
        return SensorInfo("front", KINECT_V2_DEPTH)

    def start(self, studio_zero_ns: int, now_ns: int) -> None:
        pass

    def read(self, now_ns: int, wanted: Wanted) -> list[DepthFrame]:
        self.reads += 1
        return [EMPTY_ROOM] if self.reads == 1 else []


class FlakyLink:
    """Refuses the first ``refuse`` sends (a full queue), then takes everything."""

    node_id = "front"

    def __init__(self, refuse: int) -> None:
        self.refuse = refuse
        self.sent: list[object] = []

    def send(self, message: object) -> bool:
        if self.refuse > 0:
            self.refuse -= 1
            return False
        self.sent.append(message)
        return True


def _backgrounds(link: FlakyLink) -> int:
    return sum(isinstance(m, DepthFrame) and m.is_background for m in link.sent)


def test_a_background_refused_once_goes_out_on_the_next_round() -> None:
    link = FlakyLink(refuse=1)
    node = CaptureNode(link, OnceDriver())  # type: ignore[arg-type]
    node._set_streams(Streams(STREAM_DEPTH, 20.0))
    node._send_frames(0)
    assert _backgrounds(link) == 0  # the queue was full
    node._send_frames(1)
    node._send_frames(2)
    assert _backgrounds(link) == 1  # sent once, not again while the stream runs


def test_a_new_depth_stream_gets_the_background_again() -> None:
    link = FlakyLink(refuse=0)
    node = CaptureNode(link, OnceDriver())  # type: ignore[arg-type]
    node._set_streams(Streams(STREAM_DEPTH, 20.0))
    node._send_frames(0)
    node._set_streams(Streams(0, 20.0))
    node._send_frames(1)
    assert _backgrounds(link) == 1
    node._set_streams(Streams(STREAM_DEPTH, 20.0))  # a calibration starts recording
    node._send_frames(2)
    assert _backgrounds(link) == 2
