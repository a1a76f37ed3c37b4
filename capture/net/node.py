"""The program on each sensor PC: read one sensor, send its frames to the server.

:class:`NodeLink` is the node's end of the connection (a DEALER socket, CURVE when keys are
given). :class:`CaptureNode` runs the loop: say HELLO until the server WELCOMEs it (the
session's time zero and the streams wanted), then send every skeleton frame as it comes
from the driver, depth frames or point clouds when asked, a heartbeat four times a
second, and a PONG for every PING. It never waits on the server: a send that cannot go at
once is dropped and counted (a live sensor cannot wait either), and after
:data:`SERVER_SILENT_S` without a word from the server it goes back to saying HELLO, so it
rejoins a restarted server by itself.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from collections.abc import Callable
from urllib.parse import urlsplit

import numpy as np
import numpy.typing as npt
import zmq
from zmq.utils.monitor import recv_monitor_message

from capture.calibration.pointcloud import foreground_mask
from capture.camera import depth_to_points
from capture.drivers.base import Driver, Wanted
from capture.errors import CaptureError
from capture.frames import DepthFrame, Intrinsics, SensorInfo, SkeletonFrame
from capture.net.log_limit import BadMessageLog
from capture.net.wire import (
    STREAM_DEPTH,
    STREAM_POINTS,
    Body,
    Bye,
    Heartbeat,
    Hello,
    Message,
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

log = logging.getLogger(__name__)

Clock = Callable[[], int]

HELLO_INTERVAL_S = 1.0
# Without a ping or any message from the server for this long, the node says hello again.
SERVER_SILENT_S = 3.0
# Report "no answer" this often while the server does not answer.
NO_ANSWER_REPORT_S = 5.0
# Messages queued for the server before sends are dropped: one second of frames.
SEND_HIGH_WATER = 30
RECONNECT_MS = 200
RECONNECT_MAX_MS = 2000
# Point clouds for the live view: every 3rd pixel each way of the foreground (at most
# ~24,000 points of a 512x424 image).
POINT_STRIDE = 3
LONGEST_WAIT_S = 0.05


def depth_points(
    depth_mm: npt.NDArray[np.uint16],
    intrinsics: Intrinsics,
    background_mm: npt.NDArray[np.uint16] | None,
    stride: int = POINT_STRIDE,
) -> npt.NDArray[np.float32]:
    """A depth image's points in camera space: the foreground if a background is known."""
    keep = depth_mm > 0 if background_mm is None else foreground_mask(depth_mm, background_mm)
    sub = np.zeros_like(keep)
    sub[::stride, ::stride] = True
    return depth_to_points(np.where(keep & sub, depth_mm, 0).astype(np.uint16), intrinsics)


class NodeError(CaptureError, ValueError):
    """A server endpoint this node cannot use; the text says why."""


def server_host_port(endpoint: str) -> tuple[str, int]:
    """The host and port of ``tcp://HOST:PORT`` (a port of 1 to 65535); :class:`NodeError`
    for anything else."""
    expected = f"expected tcp://HOST:PORT with PORT 1-65535, got {endpoint!r}"
    try:
        parts = urlsplit(endpoint)
        port = parts.port
    except ValueError:
        raise NodeError(expected) from None
    if parts.scheme != "tcp" or not parts.hostname or port is None or not 1 <= port <= 65535:
        raise NodeError(expected)
    if parts.path or parts.query or parts.fragment:
        raise NodeError(expected)
    return parts.hostname, port


def check_server_endpoint(endpoint: str) -> str:
    """The endpoint, once it is ``tcp://HOST:PORT`` and its host is known to resolve
    (ZeroMQ retries an unknown host in silence, forever); :class:`NodeError` else."""
    host, port = server_host_port(endpoint)
    try:
        socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (OSError, UnicodeError) as exc:
        raise NodeError(f"server {endpoint!r}: cannot find host {host!r} ({exc})") from exc
    return endpoint


class NodeLink:
    """The node's socket: connects to ``endpoint``; CURVE when both key arguments are given.

    ``keys`` is the node's ``(public, secret)`` pair and ``server_key`` the server's public
    key, all Z85.
    """

    def __init__(
        self,
        endpoint: str,
        node_id: str,
        *,
        keys: tuple[bytes, bytes] | None = None,
        server_key: bytes | None = None,
        clock: Clock | None = None,
    ) -> None:
        if (keys is None) != (server_key is None):
            raise ValueError("CURVE needs both the node's key pair and the server's public key")
        self.node_id = node_id
        self.endpoint = check_server_endpoint(endpoint)
        self._clock: Clock = clock or time.monotonic_ns
        self._bad_log = BadMessageLog(log, self._clock)
        self._seq = 0
        self.context: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
        sock = self.context.socket(zmq.DEALER)
        sock.linger = 0
        sock.setsockopt(zmq.IMMEDIATE, 1)  # never queue for a connection not yet made
        sock.setsockopt(zmq.SNDHWM, SEND_HIGH_WATER)
        sock.setsockopt(zmq.RECONNECT_IVL, RECONNECT_MS)
        sock.setsockopt(zmq.RECONNECT_IVL_MAX, RECONNECT_MAX_MS)
        sock.setsockopt(zmq.HEARTBEAT_IVL, 1000)
        sock.setsockopt(zmq.HEARTBEAT_TIMEOUT, 3000)
        if keys is not None and server_key is not None:
            sock.curve_publickey, sock.curve_secretkey = keys
            sock.curve_serverkey = server_key
        self._monitor = sock.get_monitor_socket(
            zmq.EVENT_HANDSHAKE_FAILED_AUTH
            | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
            | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL
            | zmq.EVENT_HANDSHAKE_SUCCEEDED
            | zmq.EVENT_DISCONNECTED
        )
        sock.connect(endpoint)
        self.socket = sock
        self.auth_failed = False
        self.connected = False
        self.sent = 0
        self.dropped = 0

    def send(self, body: Body) -> bool:
        self._seq += 1
        data = encode_message(self.node_id, self._clock(), self._seq, body)
        try:
            self.socket.send(data, zmq.NOBLOCK)
        except zmq.Again:
            self.dropped += 1
            return False
        self.sent += 1
        return True

    def receive(self, timeout_s: float) -> list[tuple[int, Message]]:
        """Messages from the server, each with the node-clock time it was read."""
        out: list[tuple[int, Message]] = []
        if self.socket.poll(max(0, round(timeout_s * 1000)), zmq.POLLIN):
            while True:
                try:
                    data = self.socket.recv(zmq.NOBLOCK)
                except zmq.Again:
                    break
                now = self._clock()
                try:
                    out.append((now, decode_message(data)))
                except WireError as exc:
                    self._bad_log("the server", str(exc))
        self._read_monitor()
        return out

    def _read_monitor(self) -> None:
        while self._monitor.poll(0):
            event = recv_monitor_message(self._monitor)["event"]
            if event == zmq.EVENT_HANDSHAKE_SUCCEEDED:
                self.connected, self.auth_failed = True, False
            elif event == zmq.EVENT_DISCONNECTED:
                self.connected = False
            else:
                self.connected = False
                if not self.auth_failed:
                    self.auth_failed = True
                    log.error(
                        "the server at %s refused this node (CURVE handshake failed): is this "
                        "node's public key in the studio file, and is --server-key the server's?",
                        self.endpoint,
                    )

    def close(self) -> None:
        self.socket.disable_monitor()
        self._monitor.close(linger=0)
        self.socket.close(linger=0)
        self.context.term()


class CaptureNode:
    """One sensor's node: a driver and a link; :meth:`run` until stopped or finished."""

    def __init__(
        self,
        link: NodeLink,
        driver: Driver,
        clock: Clock | None = None,
        info: SensorInfo | None = None,
    ) -> None:
        self.link = link
        self.driver = driver
        self._clock: Clock = clock or time.monotonic_ns
        self.session_id = int.from_bytes(os.urandom(8), "little")
        self.server_session: int | None = None
        self._zero_ns: int | None = None
        self._streams = Streams(0, 15.0)
        self._heartbeat_ns = 250_000_000
        self._last_server_ns: int | None = None
        self._background: npt.NDArray[np.uint16] | None = None
        # The empty-room frame is sent once per depth stream, whenever that starts: a
        # calibration needs it, and the driver gives it only once, at its start.
        self._background_frame: DepthFrame | None = None
        self._background_sent = False
        self.frames_sent = 0
        self.frames_dropped = 0
        self.depth_sent = 0
        self.times_welcomed = 0
        self.refusal: str | None = None  # the server's last word on why it refused this node
        self._next_refusal_log = 0
        self.info = driver.open() if info is None else info

    @property
    def welcomed(self) -> bool:
        return self.server_session is not None

    def run(self, stop: threading.Event | None = None, duration_s: float | None = None) -> str:
        """Serve until ``stop`` is set, ``duration_s`` passes or the driver finishes; says
        BYE and returns why it ended."""
        stop = stop or threading.Event()
        start = self._clock()
        hello = Hello(self.session_id, self.driver.name, self.info)
        next_hello = start
        next_heartbeat = start
        next_report = start + round(NO_ANSWER_REPORT_S * 1e9)
        reason = "stopped"
        log.info("node %s: %s -> %s", self.link.node_id, self.driver.name, self.link.endpoint)
        while not stop.is_set():
            now = self._clock()
            if duration_s is not None and now - start >= duration_s * 1e9:
                reason = "time is up"
                break
            due = [next_heartbeat, next_hello if not self.welcomed else now + 10**9]
            frame_due = self.driver.next_due_ns() if self.welcomed else None
            if frame_due is not None:
                due.append(frame_due)
            wait_s = min(max(min(due) - now, 0) / 1e9, LONGEST_WAIT_S)
            for received_ns, message in self.link.receive(wait_s):
                self._on_message(message, received_ns)
            now = self._clock()
            if self.welcomed:
                assert self._last_server_ns is not None
                if now - self._last_server_ns > SERVER_SILENT_S * 1e9:
                    log.warning(
                        "node %s: lost the server (silent %.0f s); saying hello again",
                        self.link.node_id,
                        SERVER_SILENT_S,
                    )
                    self.server_session = None
                    next_hello = now
                else:
                    self._send_frames(now)
                    if self.driver.finished:
                        reason = "the driver's input ended"
                        break
            elif now >= next_hello:
                self.link.send(hello)
                next_hello = now + round(HELLO_INTERVAL_S * 1e9)
                if now >= next_report and self.refusal is None:  # a refusal says its own
                    next_report = now + round(NO_ANSWER_REPORT_S * 1e9)
                    log.warning(
                        "node %s: no answer from the server at %s yet (is it running, and does "
                        "its studio file list this node%s?)",
                        self.link.node_id,
                        self.link.endpoint,
                        " and its key" if self.link.auth_failed else "",
                    )
            if now >= next_heartbeat:
                next_heartbeat = now + self._heartbeat_ns
                if self.welcomed:
                    self.link.send(
                        Heartbeat(
                            self.frames_sent,
                            self.frames_dropped,
                            self.depth_sent,
                            self._streams.flags,
                        )
                    )
        self.link.send(Bye(reason))
        return reason

    def _on_message(self, m: Message, received_ns: int) -> None:
        body = m.body
        if isinstance(body, Welcome):
            was_welcomed = self.welcomed
            self._last_server_ns = received_ns
            restart = body.server_session != self.server_session or self._zero_ns != (
                body.session_zero_ns - body.offset_ns
            )
            self.server_session = body.server_session
            self._heartbeat_ns = max(body.heartbeat_ms, 50) * 1_000_000
            self._set_streams(Streams(body.streams, body.depth_fps))
            if not was_welcomed:
                self.times_welcomed += 1
                self.refusal = None
            if restart:
                self._zero_ns = body.session_zero_ns - body.offset_ns
                self.driver.start(self._zero_ns, self._clock())
                log.info("node %s: welcomed; streaming", self.link.node_id)
        elif isinstance(body, Ping):
            if body.server_session != self.server_session:
                self.server_session = None  # a server we have not met: hello first
                return
            self._last_server_ns = received_ns
            self.link.send(Pong(body.ping_id, m.send_time_ns, received_ns))
        elif isinstance(body, Streams):
            self._last_server_ns = received_ns
            self._set_streams(body)
        elif isinstance(body, Refused):
            # Another connection speaks for this sensor (or this one reconnected): hello
            # again, which the server takes once that one is gone.
            self.server_session = None
            self.refusal = body.reason
            if received_ns >= self._next_refusal_log:
                self._next_refusal_log = received_ns + round(NO_ANSWER_REPORT_S * 1e9)
                log.warning(
                    "node %s: the server refused this connection: %s",
                    self.link.node_id,
                    body.reason,
                )
        else:
            log.warning("node %s: ignored a %s message", self.link.node_id, m.kind.name.lower())

    def _set_streams(self, streams: Streams) -> None:
        if streams.flags & STREAM_DEPTH and not self._streams.flags & STREAM_DEPTH:
            self._background_sent = False  # a new depth stream: its background first
        if streams != self._streams:
            log.info(
                "node %s: streams now depth=%s points=%s",
                self.link.node_id,
                streams.depth,
                streams.points,
            )
        self._streams = streams

    def _send_frames(self, now: int) -> None:
        s = self._streams
        wanted = Wanted(depth=bool(s.flags & (STREAM_DEPTH | STREAM_POINTS)), depth_fps=s.depth_fps)
        background = self._background_frame
        if s.flags & STREAM_DEPTH and background is not None and not self._background_sent:
            self._background_sent = self.link.send(background)
            self.depth_sent += int(self._background_sent)
        for capture in self.driver.read(now, wanted):
            if isinstance(capture, SkeletonFrame):
                if self.link.send(capture):
                    self.frames_sent += 1
                else:
                    self.frames_dropped += 1
                continue
            assert isinstance(capture, DepthFrame)
            if capture.is_background:
                self._background = capture.depth_mm
                self._background_frame = capture
                self._background_sent = False
            if s.flags & STREAM_DEPTH and self.link.send(capture):
                self.depth_sent += 1
                if capture.is_background:
                    self._background_sent = True
            if s.flags & STREAM_POINTS and not capture.is_background:
                points = depth_points(capture.depth_mm, self.info.intrinsics, self._background)
                self.link.send(
                    PointCloudFrame(
                        capture.sensor_id,
                        capture.frame_index,
                        capture.device_time_ns,
                        capture.host_time_ns,
                        points,
                    )
                )
