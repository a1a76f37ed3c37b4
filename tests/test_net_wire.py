"""The network wire format: every message round-trips; anything malformed is a WireError."""

from __future__ import annotations

import contextlib
import logging
import struct

import numpy as np
import pytest

from capture.frames import KINECT_V2_DEPTH, DepthFrame, SensorInfo, SkeletonFrame
from capture.net.log_limit import BAD_LOG_PER_S, BadMessageLog
from capture.net.wire import (
    ENVELOPE,
    MAGIC,
    WIRE_VERSION,
    Body,
    Bye,
    Heartbeat,
    Hello,
    MessageType,
    Ping,
    PointCloudFrame,
    Pong,
    Refused,
    Streams,
    Welcome,
    WireError,
    decode_message,
    encode_message,
)


def skeleton(index: int = 7, body: bool = True) -> SkeletonFrame:
    rng = np.random.default_rng(index)
    joints = rng.normal(0, 1, (25, 3)).astype(np.float32)
    tracking = rng.integers(0, 3, 25).astype(np.uint8) if body else np.zeros(25, np.uint8)
    joints[tracking == 0] = np.nan
    return SkeletonFrame("front", index, 123_456_789 + index, 42 + index, body, joints, tracking)


def depth() -> DepthFrame:
    image = np.random.default_rng(1).integers(0, 4500, (424, 512)).astype(np.uint16)
    return DepthFrame("front", 3, 1000, 2000, image)


BODIES: list[Body] = [
    Hello(2**63 + 5, "sim:front", SensorInfo("front", KINECT_V2_DEPTH, 30.0)),
    # A depth-only sensor on the sync cable, 160 us after its master.
    Hello(7, "orbbec", SensorInfo("front", KINECT_V2_DEPTH, 30.0, False, "subordinate", 160)),
    Welcome(99, -5_000_000_000, -123, 3, 250, 15.0),
    Heartbeat(10, 2, 1, 1),
    Ping(2**64 - 1, 17),
    Pong(17, 123, -456),
    Streams(3, 12.5),
    Bye("the driver's input ended"),
    Refused("sensor 'front' is already connected from 10.0.0.2"),
    PointCloudFrame("front", 4, 5, 6, np.arange(30, dtype=np.float32).reshape(10, 3)),
]


@pytest.mark.parametrize("body", BODIES, ids=lambda b: type(b).__name__)
def test_control_messages_round_trip(body: Body) -> None:
    m = decode_message(encode_message("front", -77, 2**32 + 3, body))
    assert m.sender == "front" and m.send_time_ns == -77 and m.seq == 3  # seq wraps at 2**32
    if isinstance(body, PointCloudFrame):
        assert isinstance(m.body, PointCloudFrame)
        assert np.array_equal(m.body.points_in_sensor, body.points_in_sensor)
        assert (m.body.frame_index, m.body.device_time_ns) == (4, 5)
    else:
        assert m.body == body


def test_frames_round_trip_bit_for_bit() -> None:
    frame = skeleton()
    m = decode_message(encode_message("front", 1, 1, frame))
    assert m.kind == MessageType.SKELETON and isinstance(m.body, SkeletonFrame)
    assert np.array_equal(m.body.joints_in_sensor, frame.joints_in_sensor, equal_nan=True)
    assert np.array_equal(m.body.tracking, frame.tracking)
    assert (m.body.frame_index, m.body.device_time_ns, m.body.host_time_ns) == (7, 123456796, 49)
    d = decode_message(encode_message("front", 1, 2, depth())).body
    assert isinstance(d, DepthFrame) and np.array_equal(d.depth_mm, depth().depth_mm)


def test_every_truncation_is_a_wire_error() -> None:
    for body in [skeleton(), *BODIES]:
        data = encode_message("front", 1, 1, body)
        for cut in range(len(data)):
            with pytest.raises(WireError):
                decode_message(data[:cut])


def test_random_bytes_are_wire_errors_only() -> None:
    rng = np.random.default_rng(0)
    good = encode_message("front", 1, 1, skeleton())
    for _ in range(300):
        noise = rng.integers(0, 256, int(rng.integers(0, 400))).astype(np.uint8).tobytes()
        for data in (noise, MAGIC + noise, good[: ENVELOPE.size + 5] + noise):
            with contextlib.suppress(WireError):
                decode_message(data)
        flipped = bytearray(good)
        flipped[int(rng.integers(0, len(good)))] ^= 0xFF
        with contextlib.suppress(WireError):
            decode_message(bytes(flipped))


def test_wrong_version_names_the_sender_and_both_versions() -> None:
    data = bytearray(encode_message("left", 1, 1, Heartbeat(1, 0, 0, 0)))
    struct.pack_into("<H", data, 4, WIRE_VERSION + 1)
    with pytest.raises(WireError, match=r"wire version 3 from 'left'.*speaks version 2"):
        decode_message(bytes(data))


def test_unknown_type_bad_magic_and_bad_layout_versions() -> None:
    data = bytearray(encode_message("left", 1, 1, Heartbeat(1, 0, 0, 0)))
    data[6] = 200
    with pytest.raises(WireError, match="unknown message type 200"):
        decode_message(bytes(data))
    with pytest.raises(WireError, match="magic"):
        decode_message(b"XXXX" + bytes(data[4:]))
    frame = bytearray(encode_message("left", 1, 1, skeleton()))
    payload_start = ENVELOPE.size + len("left")
    struct.pack_into("<H", frame, payload_start, 9)  # the skeleton layout's own version
    with pytest.raises(WireError, match="layout version 9"):
        decode_message(bytes(frame))


def test_skeleton_invariants_are_checked() -> None:
    bad_state = skeleton()
    bad_state.tracking[0] = 5
    with pytest.raises(WireError, match="tracking states"):
        decode_message(encode_message("front", 1, 1, bad_state))
    nan_tracked = skeleton()
    nan_tracked.tracking[:] = 2
    with pytest.raises(WireError, match="NaN exactly where not tracked"):
        decode_message(encode_message("front", 1, 1, nan_tracked))
    no_body = skeleton(body=True)
    ghost = SkeletonFrame("front", 1, 1, 1, False, no_body.joints_in_sensor, no_body.tracking)
    with pytest.raises(WireError, match="without a body"):
        decode_message(encode_message("front", 1, 1, ghost))


def test_stream_flags_and_hello_values_are_checked() -> None:
    data = bytearray(encode_message("front", 1, 1, Streams(1, 10.0)))
    data[ENVELOPE.size + len("front")] = 0x80
    with pytest.raises(WireError, match="unknown flags"):
        decode_message(bytes(data))
    bad = Hello(1, "x", SensorInfo("front", KINECT_V2_DEPTH, -30.0))
    with pytest.raises(WireError, match="finite and positive"):
        decode_message(encode_message("front", 1, 1, bad))


@pytest.mark.parametrize("fps", [float("nan"), float("inf"), 0.0, -5.0, 1e9])
def test_a_node_takes_only_a_depth_rate_a_sensor_can_give(fps: float) -> None:
    # A server (or anyone speaking as one) asking for NaN or a billion frames a second.
    for body in (Streams(1, fps), Welcome(1, 0, 0, 1, 250, fps)):
        with pytest.raises(WireError, match=r"depth frames/s must be a number in \(0, 90\]"):
            decode_message(encode_message("server", 1, 1, body))


@pytest.mark.parametrize("heartbeat_ms", [0, 10, 60_000])
def test_a_node_takes_only_a_sane_heartbeat(heartbeat_ms: int) -> None:
    with pytest.raises(WireError, match="heartbeat every"):
        decode_message(encode_message("server", 1, 1, Welcome(1, 0, 0, 0, heartbeat_ms, 15.0)))


def test_the_nodes_log_of_bad_messages_is_limited(caplog: pytest.LogCaptureFixture) -> None:
    clock = [0]
    limited = BadMessageLog(logging.getLogger("test.limit"), lambda: clock[0])
    with caplog.at_level(logging.WARNING, logger="test.limit"):
        for _ in range(1000):  # a flood within one second
            limited("the server", "streams: depth frames/s must be ...")
        clock[0] = 1_500_000_000
        limited("the server", "one more, a second later")
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == BAD_LOG_PER_S + 2
    assert f"the server: {1000 - BAD_LOG_PER_S} more bad messages were not logged" in lines
