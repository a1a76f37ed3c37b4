"""The wire format between capture nodes and the server (version 1; ``docs/network.md``).

Every message is one ZeroMQ frame: a fixed little-endian envelope, the sender's id, then a
payload whose layout the message type fixes. Skeleton and depth payloads are the
recording's own ``dojo.SkeletonFrame`` / ``dojo.DepthFrame`` layouts (``docs/recording.md``),
each with its own version field, so a frame on the wire and a frame in a file are the same
bytes. Decoding checks the magic, the version, the type, every length and the skeleton's
invariants, and raises :class:`WireError` naming what was wrong: the server drops such a
message with one log line and goes on.

Pure: bytes in, dataclasses out; no sockets here.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import Final

import numpy as np
import numpy.typing as npt

from capture.errors import CaptureError
from capture.frames import DepthFrame, Intrinsics, SensorInfo, SkeletonFrame
from capture.recording.format import decode_depth, decode_skeleton, encode_depth, encode_skeleton
from capture.skeleton import NOT_TRACKED

MAGIC: Final = b"DJNW"
WIRE_VERSION: Final = 2  # 2: the hello says what the sensor can do (HELLO_CAPABILITIES)
# magic, version, message type, flags (reserved, 0), sender's send time (its own clock, ns),
# sequence number (per sender session, wraps at 2**32), sender id length
ENVELOPE: Final = struct.Struct("<4sHBBqIH")
MAX_ID_BYTES: Final = 64
# Largest message a server accepts: a raw 512x424 depth frame is 434 KB; anything near this
# size is not ours (ZMQ_MAXMSGSIZE drops it before it is even read).
MAX_MESSAGE_BYTES: Final = 2 * 1024 * 1024
# A point cloud sent for the live view is capped (about 3x what voxel sampling keeps).
MAX_POINTS: Final = 50_000

# session id, driver name length (the name follows), then the sensor's description
HELLO_HEAD: Final = struct.Struct("<QH")
# fx, fy, cx, cy, width, height, min range, max range, nominal fps (as dojo.StudioSensors)
SENSOR_INFO: Final = struct.Struct("<ddddIIddd")
# server session id, server's time zero of the studio session (server clock), the
# server's estimate of (server clock - node clock), stream flags, heartbeat interval (ms),
# depth frames per second asked for
WELCOME: Final = struct.Struct("<QqqBHf")
# skeleton frames sent, frames dropped by the node, depth frames sent, active stream flags
HEARTBEAT: Final = struct.Struct("<IIIB")
# server session id, ping id
PING: Final = struct.Struct("<QI")
# ping id, the ping's send time (server clock, echoed), the node's receive time (node clock)
PONG: Final = struct.Struct("<Iqq")
# frame index, device time, node capture time (node clock), point count; float32 xyz follow
POINTS_HEAD: Final = struct.Struct("<qqqI")
# stream flags, depth frames per second
STREAMS: Final = struct.Struct("<Bf")
# After the sensor's description (since wire version 2): capability flags (bit 0: no body
# tracker), the sync cable's role (SYNC_ROLES) and a subordinate's delay (us).
HELLO_CAPABILITIES: Final = struct.Struct("<BBI")
NO_BODY_TRACKER: Final = 0x01
SYNC_ROLES: Final = ("standalone", "master", "subordinate")
TEXT_HEAD: Final = struct.Struct("<H")  # a text body (BYE, REFUSED): its length

STREAM_DEPTH: Final = 0x1
STREAM_POINTS: Final = 0x2
KNOWN_STREAM_FLAGS: Final = STREAM_DEPTH | STREAM_POINTS
# What a server may ask of a node: depth images at most at a depth sensor's own rate, and
# a heartbeat between 20 a second and one each 10 s.
MAX_DEPTH_FPS: Final = 90.0
MIN_HEARTBEAT_MS: Final = 50
MAX_HEARTBEAT_MS: Final = 10_000
# The server's own id in the envelopes it sends.
SERVER_ID: Final = "server"


class MessageType(IntEnum):
    HELLO = 1  # node -> server: who I am, my sensor
    WELCOME = 2  # server -> node: accepted; the session's time zero and streams
    HEARTBEAT = 3  # node -> server: alive, with counters
    PING = 4  # server -> node: clock exchange, first half
    PONG = 5  # node -> server: clock exchange, second half
    SKELETON = 6  # node -> server: one body-tracker frame
    DEPTH = 7  # node -> server: one depth image (when asked)
    POINTS = 8  # node -> server: one point cloud (when asked)
    STREAMS = 9  # server -> node: which extra streams to send
    BYE = 10  # node -> server: stopping cleanly
    REFUSED = 11  # server -> node: this connection may not speak for its sensor; why


class WireError(CaptureError, ValueError):
    """A message that does not follow the wire format; the text says what was wrong."""


@dataclass(frozen=True)
class Hello:
    session_id: int
    driver: str
    sensor: SensorInfo


@dataclass(frozen=True)
class Welcome:
    server_session: int
    session_zero_ns: int  # server clock
    offset_ns: int  # server clock - node clock, as the server estimates it
    streams: int
    heartbeat_ms: int
    depth_fps: float


@dataclass(frozen=True)
class Heartbeat:
    frames_sent: int
    frames_dropped: int
    depth_sent: int
    streams: int


@dataclass(frozen=True)
class Ping:
    server_session: int
    ping_id: int


@dataclass(frozen=True)
class Pong:
    ping_id: int
    ping_sent_ns: int  # server clock (t0)
    received_ns: int  # node clock (t1); the pong's own send time is t2


@dataclass(frozen=True)
class PointCloudFrame:
    """Points of one depth frame, ``(N, 3) float32`` metres in the sensor's camera space."""

    sensor_id: str
    frame_index: int
    device_time_ns: int
    host_time_ns: int
    points_in_sensor: npt.NDArray[np.float32]


@dataclass(frozen=True)
class Streams:
    flags: int
    depth_fps: float

    @property
    def depth(self) -> bool:
        return bool(self.flags & STREAM_DEPTH)

    @property
    def points(self) -> bool:
        return bool(self.flags & STREAM_POINTS)


@dataclass(frozen=True)
class Bye:
    reason: str


@dataclass(frozen=True)
class Refused:
    reason: str


Body = (
    Hello
    | Welcome
    | Heartbeat
    | Ping
    | Pong
    | SkeletonFrame
    | DepthFrame
    | PointCloudFrame
    | Streams
    | Bye
    | Refused
)


@dataclass(frozen=True)
class Message:
    kind: MessageType
    sender: str
    send_time_ns: int
    seq: int
    body: Body


# --- encoding ------------------------------------------------------------------------------


def _envelope(kind: MessageType, sender: str, send_time_ns: int, seq: int) -> bytes:
    raw = sender.encode("utf-8")
    if not 0 < len(raw) <= MAX_ID_BYTES:
        raise ValueError(f"a sender id must be 1 to {MAX_ID_BYTES} bytes, got {sender!r}")
    return (
        ENVELOPE.pack(MAGIC, WIRE_VERSION, int(kind), 0, send_time_ns, seq & 0xFFFFFFFF, len(raw))
        + raw
    )


def _text(value: str) -> bytes:
    raw = value.encode("utf-8")
    return TEXT_HEAD.pack(len(raw)) + raw


def encode_body(body: Body) -> tuple[MessageType, bytes]:
    """The message type and payload bytes of a body."""
    if isinstance(body, SkeletonFrame):
        return MessageType.SKELETON, encode_skeleton(body)
    if isinstance(body, DepthFrame):
        return MessageType.DEPTH, encode_depth(body)
    if isinstance(body, PointCloudFrame):
        points = np.ascontiguousarray(body.points_in_sensor, dtype="<f4").reshape(-1, 3)
        head = POINTS_HEAD.pack(
            body.frame_index, body.device_time_ns, body.host_time_ns, points.shape[0]
        )
        return MessageType.POINTS, head + points.tobytes()
    if isinstance(body, Hello):
        k = body.sensor.intrinsics
        driver = body.driver.encode("utf-8")
        return MessageType.HELLO, (
            HELLO_HEAD.pack(body.session_id, len(driver))
            + driver
            + SENSOR_INFO.pack(
                k.fx,
                k.fy,
                k.cx,
                k.cy,
                k.width,
                k.height,
                k.min_range_m,
                k.max_range_m,
                body.sensor.nominal_fps,
            )
            + HELLO_CAPABILITIES.pack(
                0 if body.sensor.tracks_bodies else NO_BODY_TRACKER,
                SYNC_ROLES.index(body.sensor.sync_role),
                body.sensor.sync_delay_us,
            )
        )
    if isinstance(body, Welcome):
        return MessageType.WELCOME, WELCOME.pack(
            body.server_session,
            body.session_zero_ns,
            body.offset_ns,
            body.streams,
            body.heartbeat_ms,
            body.depth_fps,
        )
    if isinstance(body, Heartbeat):
        return MessageType.HEARTBEAT, HEARTBEAT.pack(
            body.frames_sent & 0xFFFFFFFF,
            body.frames_dropped & 0xFFFFFFFF,
            body.depth_sent & 0xFFFFFFFF,
            body.streams,
        )
    if isinstance(body, Ping):
        return MessageType.PING, PING.pack(body.server_session, body.ping_id & 0xFFFFFFFF)
    if isinstance(body, Pong):
        return MessageType.PONG, PONG.pack(
            body.ping_id & 0xFFFFFFFF, body.ping_sent_ns, body.received_ns
        )
    if isinstance(body, Streams):
        return MessageType.STREAMS, STREAMS.pack(body.flags, body.depth_fps)
    if isinstance(body, Bye):
        return MessageType.BYE, _text(body.reason)
    if isinstance(body, Refused):
        return MessageType.REFUSED, _text(body.reason)
    raise TypeError(f"not a message body: {type(body).__name__}")


def encode_message(sender: str, send_time_ns: int, seq: int, body: Body) -> bytes:
    kind, payload = encode_body(body)
    return _envelope(kind, sender, send_time_ns, seq) + payload


# --- decoding ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Envelope:
    kind: int
    sender: str
    send_time_ns: int
    seq: int
    payload: memoryview


def read_envelope(data: bytes) -> Envelope:
    """The envelope only: enough to name the sender of a message whose payload is bad."""
    if len(data) < ENVELOPE.size:
        raise WireError(
            f"message is {len(data)} bytes, shorter than the {ENVELOPE.size}-byte envelope"
        )
    magic, version, kind, _flags, send_ns, seq, id_len = ENVELOPE.unpack_from(data, 0)
    if magic != MAGIC:
        raise WireError(f"not a dojo network message (magic {magic!r})")
    if not 0 < id_len <= MAX_ID_BYTES or ENVELOPE.size + id_len > len(data):
        raise WireError(f"sender id of {id_len} bytes does not fit the message")
    try:
        sender = data[ENVELOPE.size : ENVELOPE.size + id_len].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise WireError("sender id is not UTF-8") from exc
    if version != WIRE_VERSION:
        raise WireError(
            f"wire version {version} from {sender!r}; this program speaks version {WIRE_VERSION}"
        )
    return Envelope(kind, sender, send_ns, seq, memoryview(data)[ENVELOPE.size + id_len :])


def peek_sender(data: bytes) -> str | None:
    """The sender id of anything with our magic, whatever else is wrong with it (to name the
    node in the line that reports a bad message)."""
    if len(data) < ENVELOPE.size or data[:4] != MAGIC:
        return None
    (id_len,) = struct.unpack_from("<H", data, ENVELOPE.size - 2)
    raw = data[ENVELOPE.size : ENVELOPE.size + id_len]
    if not 0 < id_len <= MAX_ID_BYTES or len(raw) != id_len:
        return None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return None


def _exact(payload: memoryview, layout: struct.Struct, what: str) -> tuple[object, ...]:
    if len(payload) != layout.size:
        raise WireError(f"{what} payload is {len(payload)} bytes, its layout says {layout.size}")
    return layout.unpack_from(payload, 0)


def _check_skeleton(frame: SkeletonFrame) -> SkeletonFrame:
    """The frame invariants every source keeps (``tests/source_contract.py``)."""
    t = frame.tracking
    if not np.isin(t, (0, 1, 2)).all():
        raise WireError(f"skeleton frame {frame.frame_index}: tracking states {np.unique(t)}")
    missing = t == NOT_TRACKED
    j = frame.joints_in_sensor
    if not np.isnan(j[missing]).all() or not np.isfinite(j[~missing]).all():
        raise WireError(
            f"skeleton frame {frame.frame_index}: joints must be NaN exactly where not tracked"
        )
    if not frame.body_tracked and not missing.all():
        raise WireError(f"skeleton frame {frame.frame_index}: joints tracked without a body")
    return frame


def _check_depth_fps(value: object, what: str) -> None:
    """A depth rate a node can be asked for: finite, above 0, at most a sensor's rate."""
    if not isinstance(value, float) or not 0.0 < value <= MAX_DEPTH_FPS:
        raise WireError(
            f"{what}: depth frames/s must be a number in (0, {MAX_DEPTH_FPS:g}], got {value!r}"
        )


def _read_text(payload: memoryview, what: str) -> str:
    if len(payload) < TEXT_HEAD.size:
        raise WireError(f"{what} payload is shorter than its header")
    (length,) = TEXT_HEAD.unpack_from(payload, 0)
    if len(payload) != TEXT_HEAD.size + length:
        raise WireError(f"{what} payload length does not match its text")
    return bytes(payload[TEXT_HEAD.size :]).decode("utf-8")


def _decode_body(kind: MessageType, sender: str, payload: memoryview) -> Body:
    if kind == MessageType.SKELETON:
        return _check_skeleton(decode_skeleton(bytes(payload), sender))
    if kind == MessageType.DEPTH:
        return decode_depth(bytes(payload), sender)
    if kind == MessageType.POINTS:
        if len(payload) < POINTS_HEAD.size:
            raise WireError(f"points payload is {len(payload)} bytes, shorter than its header")
        index, device_ns, host_ns, count = POINTS_HEAD.unpack_from(payload, 0)
        if count > MAX_POINTS or len(payload) != POINTS_HEAD.size + 12 * count:
            raise WireError(f"points payload of {len(payload)} bytes does not hold {count} points")
        points = np.frombuffer(payload, "<f4", count * 3, POINTS_HEAD.size).reshape(count, 3)
        return PointCloudFrame(sender, index, device_ns, host_ns, points.astype(np.float32))
    if kind == MessageType.HELLO:
        if len(payload) < HELLO_HEAD.size:
            raise WireError("hello payload is shorter than its header")
        session, name_len = HELLO_HEAD.unpack_from(payload, 0)
        info_at = HELLO_HEAD.size + name_len
        if len(payload) != info_at + SENSOR_INFO.size + HELLO_CAPABILITIES.size:
            raise WireError(f"hello payload is {len(payload)} bytes, its layout says otherwise")
        driver = bytes(payload[HELLO_HEAD.size : info_at]).decode("utf-8")
        fx, fy, cx, cy, w, h, lo, hi, fps = SENSOR_INFO.unpack_from(payload, info_at)
        values = np.array([fx, fy, cx, cy, lo, hi, fps])
        if not np.isfinite(values).all() or min(fx, fy, fps, w, h) <= 0:
            raise WireError("hello: the sensor's intrinsics and rate must be finite and positive")
        flags, role, delay_us = HELLO_CAPABILITIES.unpack_from(payload, info_at + SENSOR_INFO.size)
        if flags & ~NO_BODY_TRACKER or role >= len(SYNC_ROLES):
            raise WireError(f"hello: unknown capability flags {flags:#x} or sync role {role}")
        k = Intrinsics(fx, fy, cx, cy, w, h, lo, hi)
        tracks = not flags & NO_BODY_TRACKER
        return Hello(
            session, driver, SensorInfo(sender, k, fps, tracks, SYNC_ROLES[role], delay_us)
        )
    if kind == MessageType.WELCOME:
        session, zero, offset, flags, hb, fps = _exact(payload, WELCOME, "welcome")
        _check_depth_fps(fps, "welcome")
        if not MIN_HEARTBEAT_MS <= hb <= MAX_HEARTBEAT_MS:  # type: ignore[operator]
            raise WireError(
                f"welcome: heartbeat every {hb} ms; expected {MIN_HEARTBEAT_MS}-{MAX_HEARTBEAT_MS}"
            )
        return Welcome(session, zero, offset, flags, hb, fps)  # type: ignore[arg-type]
    if kind == MessageType.HEARTBEAT:
        sent, dropped, depth, flags = _exact(payload, HEARTBEAT, "heartbeat")
        return Heartbeat(sent, dropped, depth, flags)  # type: ignore[arg-type]
    if kind == MessageType.PING:
        session, ping_id = _exact(payload, PING, "ping")
        return Ping(session, ping_id)  # type: ignore[arg-type]
    if kind == MessageType.PONG:
        ping_id, t0, t1 = _exact(payload, PONG, "pong")
        return Pong(ping_id, t0, t1)  # type: ignore[arg-type]
    if kind == MessageType.STREAMS:
        flags, fps = _exact(payload, STREAMS, "streams")
        _check_depth_fps(fps, "streams")
        if int(flags) & ~KNOWN_STREAM_FLAGS:  # type: ignore[call-overload]
            raise WireError(f"streams: unknown flags {flags:#x}")
        return Streams(flags, fps)  # type: ignore[arg-type]
    if kind == MessageType.BYE:
        return Bye(_read_text(payload, "bye"))
    if kind == MessageType.REFUSED:
        return Refused(_read_text(payload, "refused"))
    raise WireError(f"unknown message type {int(kind)}")  # pragma: no cover - checked by caller


def decode_message(data: bytes) -> Message:
    """A whole message; :class:`WireError` (with the sender named when it can be read)."""
    env = read_envelope(data)
    try:
        kind = MessageType(env.kind)
    except ValueError as exc:
        raise WireError(f"unknown message type {env.kind}") from exc
    try:
        body = _decode_body(kind, env.sender, env.payload)
    except WireError:
        raise
    except (ValueError, struct.error, UnicodeDecodeError) as exc:
        # Layout errors of the recording codecs, array shape errors, bad text.
        raise WireError(f"{kind.name.lower()} payload: {exc}") from exc
    return Message(kind, env.sender, env.send_time_ns, env.seq, body)
