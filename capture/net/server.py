"""The server side of the studio network: :class:`NetworkStudio`, a live sensor source.

One ROUTER socket, bound where the studio file says, receives from every node; a thread
of its own reads it, so a slow consumer never delays a heartbeat and every frame is
stamped the moment it arrives. The thread

- answers HELLOs with a WELCOME (the session's time zero, the streams wanted), checks that
  each message comes from a node of the studio file (and, with CURVE, under the name its
  key belongs to), and drops with one log line any message that is malformed, of another
  wire version, stale, or out of order;
- tracks liveness: a node silent for the heartbeat timeout is *missing* (reported, and
  fusing goes on without it) until it speaks again; a node that says BYE has *left*;
- pings every node twice a second and estimates its clock offset
  (:mod:`capture.net.clock`); one-way latencies and stale frames follow from it;
- never blocks on a node: sends are non-blocking, and a node that stops reading only
  loses the messages meant for it (reported as "not reading");
- keeps every sensor's frame indices and device times increasing across node restarts.

Frames come out in arrival order with ``host_time_ns`` the arrival time on the server's
monotonic clock, zero at the session's start: the receiving host's time, as every source
gives it (``docs/conventions.md``). See ``docs/network.md`` for the API.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import TracebackType

import numpy as np
import zmq

from capture.errors import CaptureError
from capture.frames import DepthFrame, SensorFrame, SensorInfo, SkeletonFrame
from capture.net.clock import ClockOffsetEstimator
from capture.net.keys import (
    ZAP_DOMAIN,
    KeyFileError,
    ZapHandler,
    load_public_key,
    load_secret_pair,
)
from capture.net.log_limit import BadMessageLog
from capture.net.studio_file import StudioFile, check_bind, load_studio_file
from capture.net.wire import (
    MAX_DEPTH_FPS,
    MAX_MESSAGE_BYTES,
    SERVER_ID,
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
    peek_sender,
)

log = logging.getLogger(__name__)

Clock = Callable[[], int]

PING_INTERVAL_S = 0.5
HEARTBEAT_INTERVAL_MS = 250  # what nodes are asked for (four beats per default timeout)
LOOP_TIMEOUT_MS = 10  # the thread wakes at least this often for its housekeeping
# A frame whose one-way latency (arrival minus send, on one clock) exceeds this was queued
# somewhere (a node that froze and resumed): sync must not be fed a burst of old frames.
STALE_AFTER_S = 0.5
# Frames held for a consumer that does not poll: about 17 s of 8 sensors at 30 fps.
MAX_QUEUED_FRAMES = 4096
MAX_QUEUED_DEPTH = 64  # depth images are 434 KB each raw
# Messages queued to one node before sends to it are dropped (it is not reading).
SEND_HIGH_WATER = 100
RECEIVE_HIGH_WATER = 20_000
# Depth frames per second asked of a node by default (calibration needs ~20 for the wand).
DEFAULT_DEPTH_FPS = 15.0
# After the last node of the studio has said hello, the session starts this much later.
START_LEAD_S = 0.2
# ZeroMQ's own heartbeats drop a dead TCP connection (a pulled cable) within seconds.
ZMTP_HEARTBEAT_MS = 1000
ZMTP_HEARTBEAT_TIMEOUT_MS = 3000
EVENTS_KEPT = 500
# A node is "not reading" from a dropped send until this long passes without another.
NOT_READING_FOR_NS = 5_000_000_000
# A refused second connection under a node's id is told why at most this often.
REFUSAL_EVERY_NS = 1_000_000_000

WAITING, ALIVE, MISSING, LEFT = "waiting", "alive", "missing", "left"


class NetworkError(CaptureError, RuntimeError):
    """The server cannot run (its socket, its keys) or its thread stopped on an error."""


@dataclass(frozen=True)
class Received:
    """A frame with the times the network adds, on the session clock (ns).

    ``sent_ns``: when the node sent it; ``captured_ns``: when the node got it from its
    sensor (both through the node's clock offset; ``None`` before an estimate). For
    skeleton and depth frames the arrival time is ``frame.host_time_ns``.
    """

    frame: SkeletonFrame | DepthFrame | PointCloudFrame
    sent_ns: int | None
    captured_ns: int | None


@dataclass(frozen=True)
class NodeStatus:
    sensor_id: str
    state: str  # waiting (never seen), alive, missing (silent), left (said bye)
    driver: str = ""
    address: str = ""
    last_seen_s: float | None = None  # seconds since its last message
    skeleton_frames: int = 0
    body_frames: int = 0  # skeleton frames holding a body
    tracks_bodies: bool = True  # its driver has a body tracker (its hello says)
    depth_frames: int = 0
    point_clouds: int = 0
    dropped_bad: int = 0
    dropped_stale: int = 0
    dropped_out_of_order: int = 0
    node_dropped: int = 0  # frames the node itself could not send (its heartbeat says)
    clock_offset_ms: float | None = None
    round_trip_ms: float | None = None
    latency_ms: float | None = None  # median one-way latency of its recent frames
    sessions: int = 0  # node processes seen (restarts + 1)
    not_reading: bool = False
    send_drops: int = 0

    @property
    def alive(self) -> bool:
        return self.state == ALIVE


@dataclass(frozen=True)
class StudioStatus:
    nodes: tuple[NodeStatus, ...]
    refused: tuple[str, ...]
    started: bool
    session_s: float

    @property
    def alive(self) -> tuple[str, ...]:
        return tuple(n.sensor_id for n in self.nodes if n.alive)

    @property
    def missing(self) -> tuple[str, ...]:
        return tuple(n.sensor_id for n in self.nodes if not n.alive)

    @property
    def without_skeletons(self) -> tuple[str, ...]:
        """Alive nodes that have sent no skeleton with a body: a driver without a body
        tracker, or a sensor that has not seen anyone yet."""
        return tuple(n.sensor_id for n in self.nodes if n.alive and n.body_frames == 0)

    def node(self, sensor_id: str) -> NodeStatus:
        for n in self.nodes:
            if n.sensor_id == sensor_id:
                return n
        raise KeyError(sensor_id)

    def to_text(self) -> str:
        lines = [
            f"{'sensor':12s}{'state':>9s}{'frames':>8s}{'latency':>10s}{'offset':>12s}"
            f"{'dropped':>9s}  driver"
        ]
        for n in self.nodes:
            lat = "-" if n.latency_ms is None else f"{n.latency_ms:.2f}ms"
            off = "-" if n.clock_offset_ms is None else f"{n.clock_offset_ms:.2f}ms"
            dropped = n.dropped_bad + n.dropped_stale + n.dropped_out_of_order
            flag = "  (not reading)" if n.not_reading else ""
            lines.append(
                f"{n.sensor_id:12s}{n.state:>9s}{n.skeleton_frames:8d}{lat:>10s}{off:>12s}"
                f"{dropped:9d}  {n.driver}{flag}"
            )
        if self.missing:
            lines.append(f"missing: {', '.join(self.missing)}")
        for n in self.nodes:
            if n.alive and not n.tracks_bodies:
                lines.append(
                    f"no body tracker: {n.sensor_id} (driver {n.driver}) sends no skeletons"
                )
            elif n.alive and n.body_frames == 0:
                lines.append(f"no body seen yet by: {n.sensor_id}")
        for r in self.refused:
            lines.append(f"refused: {r}")
        return "\n".join(lines)


@dataclass
class _Peer:
    """What the server knows of one node of the studio (guarded by the studio's lock)."""

    node_id: str
    info: SensorInfo
    state: str = WAITING
    routing_id: bytes | None = None
    address: str = ""
    driver: str = ""
    session_id: int | None = None
    sessions: int = 0
    welcomed_session: int | None = None  # node session the current WELCOME went to
    clock: ClockOffsetEstimator = field(default_factory=ClockOffsetEstimator)
    last_seen_mono: int | None = None
    next_ping_mono: int = 0
    ping_id: int = 0
    pending_pings: set[int] = field(default_factory=set)
    skeleton_frames: int = 0
    body_frames: int = 0  # skeleton frames holding a body
    depth_frames: int = 0
    point_clouds: int = 0
    dropped_bad: int = 0
    dropped_stale: int = 0
    dropped_out_of_order: int = 0
    node_dropped: int = 0
    latencies_ns: deque[int] = field(default_factory=lambda: deque(maxlen=90))
    # Continuity across node sessions (a restarted device may restart its clock).
    device_shift_ns: int = 0
    index_shift: int = 0
    needs_continuity: bool = False
    last_device_out: int | None = None
    last_index_out: int | None = None
    last_host_out: int | None = None
    not_reading: bool = False  # a send to it was dropped in the last NOT_READING_FOR_NS
    last_send_drop_mono: int = 0
    send_drops: int = 0
    stale_burst: int = 0


def _tcp_endpoint(bind: str) -> str:
    """Port 0 asks for a free port (ZeroMQ spells it ``*``)."""
    return bind[:-2] + ":*" if bind.endswith(":0") else bind


class NetworkStudio:
    """The studio's nodes as one :class:`~capture.source.SensorSource` (a context manager).

    ``studio``: a :class:`StudioFile` or its path. ``bind`` overrides the file's endpoint
    (``tcp://127.0.0.1:0`` for a free port; the bound one is :attr:`endpoint`).
    ``wait_for_nodes_s``: the session (time zero, and the WELCOME that lets nodes stream)
    starts once every node has said hello, or after this long; 0 starts at once.
    """

    def __init__(
        self,
        studio: StudioFile | str | os.PathLike[str],
        *,
        bind: str | None = None,
        wait_for_nodes_s: float = 0.0,
        heartbeat_timeout_s: float | None = None,
        clock: Clock | None = None,
    ) -> None:
        if not (math.isfinite(wait_for_nodes_s) and wait_for_nodes_s >= 0):
            raise ValueError(f"wait_for_nodes_s must be 0 or more, got {wait_for_nodes_s!r}")
        if heartbeat_timeout_s is not None and not (
            math.isfinite(heartbeat_timeout_s) and heartbeat_timeout_s > 0
        ):
            raise ValueError(f"heartbeat_timeout_s must be above 0, got {heartbeat_timeout_s!r}")
        self.studio = studio if isinstance(studio, StudioFile) else load_studio_file(Path(studio))
        cfg = self.studio.server
        self._bind = _tcp_endpoint(
            check_bind(bind, self.studio.secure, "bind") if bind is not None else cfg.bind
        )
        self.heartbeat_timeout_ns = round((heartbeat_timeout_s or cfg.heartbeat_timeout_s) * 1e9)
        self.wait_for_nodes_ns = round(wait_for_nodes_s * 1e9)
        self._clock: Clock = clock or time.monotonic_ns
        layout = self.studio.layout
        self._peers = {
            n: _Peer(n, SensorInfo(n, layout.intrinsics, layout.nominal_fps))
            for n in self.studio.node_ids
        }
        self._server_session = int.from_bytes(os.urandom(8), "little")
        self._lock = threading.Lock()
        self._ready = threading.Condition(self._lock)
        self._out: deque[Received] = deque()
        self._depth_queued = 0
        self._overflow = 0
        self._events: deque[tuple[int, str]] = deque(maxlen=EVENTS_KEPT)  # (monotonic, text)
        self._refused: dict[str, str] = {}
        self._latest_points: dict[str, PointCloudFrame] = {}
        self._streams: dict[str, Streams] = {n: Streams(0, DEFAULT_DEPTH_FPS) for n in self._peers}
        self._commands: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self._routes: dict[bytes, tuple[str, str]] = {}  # routing id -> (user id, address)
        self._refusal_sent: dict[bytes, int] = {}  # routing id -> when it was last told
        self._bad_log = BadMessageLog(log, self._clock)
        self._start_mono = 0
        self._zero_mono: int | None = None
        self._last_arrival_ns = -1
        self._seq = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._context: zmq.Context[zmq.Socket[bytes]] | None = None
        self._router: zmq.Socket[bytes] | None = None
        self._zap: ZapHandler | None = None
        self.endpoint = ""

    # ----- lifecycle -----
    def __enter__(self) -> NetworkStudio:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def start(self) -> None:
        """Bind and start the receiving thread (idempotent)."""
        if self._thread is not None:
            return
        context: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
        self._context = context
        try:
            if self.studio.secure:
                assert self.studio.server.secret_key_file is not None
                public, secret = load_secret_pair(self.studio.server.secret_key_file)
                accepted = {
                    load_public_key(n.public_key): n.node_id
                    for n in self.studio.nodes
                    if n.public_key is not None
                }
                self._zap = ZapHandler(context, accepted, self._on_refused)
            router = context.socket(zmq.ROUTER)
            self._router = router
            router.linger = 0
            router.setsockopt(zmq.ROUTER_MANDATORY, 1)
            router.setsockopt(zmq.SNDHWM, SEND_HIGH_WATER)
            router.setsockopt(zmq.RCVHWM, RECEIVE_HIGH_WATER)
            router.setsockopt(zmq.MAXMSGSIZE, MAX_MESSAGE_BYTES)
            router.setsockopt(zmq.HEARTBEAT_IVL, ZMTP_HEARTBEAT_MS)
            router.setsockopt(zmq.HEARTBEAT_TIMEOUT, ZMTP_HEARTBEAT_TIMEOUT_MS)
            if self._zap is not None:
                router.curve_server = True
                router.curve_publickey = public
                router.curve_secretkey = secret
                router.zap_domain = ZAP_DOMAIN
            router.bind(self._bind)
            self.endpoint = router.getsockopt_string(zmq.LAST_ENDPOINT)
        except zmq.ZMQError as exc:
            self._close_sockets()
            raise NetworkError(f"cannot listen on {self._bind}: {exc}") from exc
        except KeyFileError:
            self._close_sockets()
            raise
        self._start_mono = self._clock()
        if self.wait_for_nodes_ns <= 0:
            self._zero_mono = self._start_mono
        self._event(
            f"listening on {self.endpoint} "
            + (
                "(CURVE)"
                if self._zap
                else "(no keys: any process on this machine can join as any sensor of the "
                "studio; 'dojo studio keys' makes keys)"
            )
        )
        self._thread = threading.Thread(target=self._run, name="dojo-network-server", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._close_sockets()
        with self._ready:
            self._ready.notify_all()

    def _close_sockets(self) -> None:
        if self._router is not None:
            self._router.close(linger=0)
            self._router = None
        if self._zap is not None:
            self._zap.close()
            self._zap = None
        if self._context is not None:
            self._context.term()
            self._context = None

    @property
    def closed(self) -> bool:
        return self._stop.is_set()

    @property
    def started(self) -> bool:
        """True once the session's time zero is set (nodes are welcomed and stream)."""
        return self._zero_mono is not None

    # ----- the source interface -----
    def sensors(self) -> tuple[SensorInfo, ...]:
        with self._lock:
            return tuple(p.info for p in self._peers.values())

    def cable_group(self) -> tuple[str, ...]:
        """The connected sensors on one sync cable: its master and every subordinate, when
        exactly one connected node says it is a master (else none: the software sync)."""
        with self._lock:
            on = [p for p in self._peers.values() if p.state == ALIVE]
            masters = [p.node_id for p in on if p.info.sync_role == "master"]
            if len(masters) != 1:
                return ()
            subs = [p.node_id for p in on if p.info.sync_role == "subordinate"]
        return (masters[0], *subs)

    def poll_received(self, timeout_s: float = 0.0) -> list[Received]:
        """Everything received so far (arrival order); waits up to ``timeout_s`` for one."""
        with self._ready:
            if not self._out and timeout_s > 0 and not self._stop.is_set():
                self._ready.wait(timeout_s)
            out = list(self._out)
            self._out.clear()
            self._depth_queued = 0
        if self._error is not None and not out:
            raise NetworkError(f"the network server stopped: {self._error}") from self._error
        return out

    def poll(self, timeout_s: float = 0.0) -> list[SensorFrame]:
        """The skeleton and depth frames received so far, waiting up to ``timeout_s``."""
        return [
            r.frame
            for r in self.poll_received(timeout_s)
            if isinstance(r.frame, SkeletonFrame | DepthFrame)
        ]

    def frames(
        self, idle_timeout_s: float | None = 2.0, duration_s: float | None = None
    ) -> Iterator[SensorFrame]:
        """Frames as they arrive, until :meth:`close`, ``duration_s`` seconds, or
        ``idle_timeout_s`` seconds without a frame (``None``: no idle limit)."""
        start = time.monotonic()
        last = start
        while not self._stop.is_set():
            now = time.monotonic()
            if duration_s is not None and now - start >= duration_s:
                return
            if idle_timeout_s is not None and now - last >= idle_timeout_s:
                return
            batch = self.poll(0.05)
            if batch:
                last = time.monotonic()
            yield from batch

    # ----- status and control -----
    def session_ns(self) -> int:
        """Now on the session clock (negative before the session starts)."""
        zero = self._zero_mono if self._zero_mono is not None else self._clock()
        return self._clock() - zero

    def status(self) -> StudioStatus:
        now = self._clock()
        with self._lock:
            nodes = tuple(self._node_status(p, now) for p in self._peers.values())
            refused = tuple(self._refused.values())
        zero = self._zero_mono
        return StudioStatus(
            nodes, refused, zero is not None, 0.0 if zero is None else (now - zero) / 1e9
        )

    def missing(self) -> tuple[str, ...]:
        return self.status().missing

    def events(self) -> list[tuple[float, str]]:
        """Everything reported so far: joins, losses, refusals, as (seconds since the
        server started listening, text). One clock for all, so that the times never run
        backwards; the "session started" event says when the session's time zero came."""
        with self._lock:
            return [((t - self._start_mono) / 1e9, text) for t, text in self._events]

    def latest_points(self) -> dict[str, PointCloudFrame]:
        with self._lock:
            return dict(self._latest_points)

    def request_streams(
        self,
        depth: bool,
        points: bool = False,
        depth_fps: float = DEFAULT_DEPTH_FPS,
        sensor_ids: Sequence[str] | None = None,
    ) -> None:
        """Ask nodes for depth frames and/or point clouds (for calibration, for the view)."""
        flags = (STREAM_DEPTH if depth else 0) | (STREAM_POINTS if points else 0)
        if not 0.0 < depth_fps <= MAX_DEPTH_FPS:  # what a node takes (capture.net.wire)
            raise ValueError(f"depth_fps must be in (0, {MAX_DEPTH_FPS:g}], got {depth_fps!r}")
        ids = list(self._peers) if sensor_ids is None else list(sensor_ids)
        unknown = sorted(set(ids) - set(self._peers))
        if unknown:
            raise KeyError(f"no nodes {unknown} in the studio; it has {list(self._peers)}")

        def apply() -> None:
            for sid in ids:
                self._streams[sid] = Streams(flags, float(depth_fps))
                peer = self._peers[sid]
                if peer.routing_id is not None and peer.state == ALIVE:
                    self._send(peer, self._streams[sid])

        self._commands.put(apply)

    # ----- the thread -----
    def _run(self) -> None:
        try:
            assert self._router is not None
            poller = zmq.Poller()
            poller.register(self._router, zmq.POLLIN)
            if self._zap is not None:
                poller.register(self._zap.socket, zmq.POLLIN)
            while not self._stop.is_set():
                events = dict(poller.poll(LOOP_TIMEOUT_MS))
                if self._zap is not None and self._zap.socket in events:
                    self._zap.handle()
                if self._router in events:
                    self._drain()
                while True:
                    try:
                        self._commands.get_nowait()()
                    except queue.Empty:
                        break
                self._housekeeping()
        except Exception as exc:  # the thread must not die silently: poll() re-raises it
            log.exception("the network server thread stopped")
            self._error = exc
            self._stop.set()
            with self._ready:
                self._ready.notify_all()

    def _drain(self) -> None:
        assert self._router is not None
        received: list[Received] = []
        for _ in range(1000):  # bounded, so housekeeping runs even under a flood
            try:
                parts = self._router.recv_multipart(zmq.NOBLOCK, copy=False)
            except zmq.Again:
                break
            arrival = self._clock()
            item = self._handle(parts, arrival)
            if item is not None:
                received.append(item)
        if received:
            with self._ready:
                for item in received:
                    self._queue(item)
                self._ready.notify_all()

    def _queue(self, item: Received) -> None:
        if isinstance(item.frame, DepthFrame):
            if self._depth_queued >= MAX_QUEUED_DEPTH:
                self._overflow += 1
                return
            self._depth_queued += 1
        if len(self._out) >= MAX_QUEUED_FRAMES:
            dropped = self._out.popleft()
            if isinstance(dropped.frame, DepthFrame):
                self._depth_queued -= 1
            self._overflow += 1
            if self._overflow in (1, 100, 10_000):
                self._event_locked(
                    f"the consumer is not keeping up: {self._overflow} frames dropped"
                )
        self._out.append(item)

    def _route(self, routing_id: bytes, frame: zmq.Frame) -> tuple[str, str]:
        known = self._routes.get(routing_id)
        if known is None:
            user = frame.get("User-Id") if self._zap is not None else ""
            try:
                address = frame.get("Peer-Address")
            except zmq.ZMQError:
                address = ""
            known = (str(user or ""), str(address or ""))
            self._routes[routing_id] = known
        return known

    def _handle(self, parts: list[zmq.Frame], arrival_mono: int) -> Received | None:
        routing_id = parts[0].bytes
        user, address = self._route(routing_id, parts[-1])
        if len(parts) != 2:
            self._bad_log(f"peer at {address or '?'}", f"{len(parts) - 1} frames, expected 1")
            return None
        data = parts[1].bytes
        sender = peek_sender(data)
        who = f"peer at {address or '?'}" if sender is None else f"node {sender!r}"
        try:
            message = decode_message(data)
        except WireError as exc:
            self._bad(who, str(exc))
            return None
        peer = self._peers.get(message.sender)
        if peer is None:
            self._refuse_id(message.sender, address)
            return None
        if user and user != message.sender:
            self._bad(who, f"its key belongs to node {user!r}; a node may speak only as itself")
            return None
        with self._lock:
            return self._on_message(peer, message, routing_id, address, arrival_mono)

    def _bad(self, who: str, reason: str) -> None:
        name = who.removeprefix("node ").strip("'")
        peer = self._peers.get(name)
        if peer is not None:
            with self._lock:
                peer.dropped_bad += 1
        self._bad_log(who, reason)

    def _refuse_id(self, node_id: str, address: str) -> None:
        key = f"id:{node_id}"
        with self._lock:
            if key in self._refused:
                return
            text = f"node {node_id!r} at {address or '?'} is not in the studio file"
            self._refused[key] = text
            self._event_locked(f"refused {text}")

    def _on_refused(self, address: str, public_key: str) -> None:
        key = f"key:{public_key}"
        with self._lock:
            if key in self._refused:
                return
            text = (
                f"a node at {address or '?'} with public key {public_key} (not in the studio file)"
            )
            self._refused[key] = text
            self._event_locked(f"refused {text}")

    # ----- messages (called with the lock held) -----
    def _on_message(
        self, peer: _Peer, m: Message, routing_id: bytes, address: str, arrival: int
    ) -> Received | None:
        body = m.body
        if peer.routing_id != routing_id and not self._may_take_over(
            peer, m, routing_id, address, arrival
        ):
            return None
        if isinstance(body, Hello):
            self._on_hello(peer, body, m, arrival)
            return None
        if peer.session_id is None or peer.welcomed_session is None:
            # Frames of a node this server has not welcomed (it restarted): ask for a hello.
            if arrival >= peer.next_ping_mono:
                self._ping(peer, arrival)
            return None
        peer.clock.add_one_way(m.send_time_ns, arrival)
        self._seen(peer, arrival)
        if isinstance(body, Heartbeat):
            peer.node_dropped = body.frames_dropped
            return None
        if isinstance(body, Pong):
            if body.ping_id in peer.pending_pings:
                peer.pending_pings.discard(body.ping_id)
                peer.clock.add_exchange(
                    body.ping_sent_ns, body.received_ns, m.send_time_ns, arrival
                )
            return None
        if isinstance(body, Bye):
            peer.state = LEFT
            peer.welcomed_session = None
            self._event_locked(f"sensor {peer.node_id!r} left ({body.reason or 'no reason given'})")
            return None
        if isinstance(body, SkeletonFrame | DepthFrame | PointCloudFrame):
            return self._on_frame(peer, body, m, arrival)
        self._bad_log(
            f"node {peer.node_id!r}", f"a {m.kind.name.lower()} message is not for the server"
        )
        peer.dropped_bad += 1
        return None

    def _may_take_over(
        self, peer: _Peer, m: Message, routing_id: bytes, address: str, arrival: int
    ) -> bool:
        """Whether a connection other than the node's current one may speak for it (and
        becomes its connection): when it has none, when that one is gone by the liveness
        rule (missing or left), or when it says hello with the node's own session (the same
        node process, reconnected). Else it is refused, and told why."""
        current_alive = (
            peer.routing_id is not None
            and peer.state == ALIVE
            and peer.last_seen_mono is not None
            and arrival - peer.last_seen_mono <= self.heartbeat_timeout_ns
        )
        same_process = isinstance(m.body, Hello) and m.body.session_id == peer.session_id
        if not current_alive or same_process:
            # Frames count only from a welcomed connection: this one must say hello first.
            peer.routing_id, peer.address = routing_id, address
            peer.welcomed_session = None
            return True
        text = (
            f"sensor {peer.node_id!r} is already connected from {peer.address or '?'}; a second "
            f"connection from {address or '?'} may not speak for it until the first is gone "
            f"({self.heartbeat_timeout_ns / 1e9:g} s without a word)"
        )
        key = f"second:{peer.node_id}:{address}"
        if key not in self._refused:
            self._refused[key] = text
            self._event_locked(f"refused {text}")
        last = self._refusal_sent.get(routing_id)
        if last is None or arrival - last >= REFUSAL_EVERY_NS:
            self._refusal_sent[routing_id] = arrival
            with contextlib.suppress(zmq.ZMQError):  # best effort: it is no node's
                self._send_to(routing_id, Refused(text))
        return False

    def _on_hello(self, peer: _Peer, hello: Hello, m: Message, arrival: int) -> None:
        new_session = hello.session_id != peer.session_id
        if new_session:
            peer.sessions += 1
            peer.session_id = hello.session_id
            peer.welcomed_session = None
            peer.clock.reset()
            peer.pending_pings.clear()
            peer.needs_continuity = peer.last_device_out is not None
            what = "restarted" if peer.sessions > 1 else "connected"
            cable = (
                "" if hello.sensor.sync_role == "standalone" else f", sync {hello.sensor.sync_role}"
            )
            self._event_locked(
                f"sensor {peer.node_id!r} {what} from {peer.address or '?'} "
                f"(driver {hello.driver}{cable})"
            )
            if not hello.sensor.tracks_bodies:
                self._event_locked(
                    f"sensor {peer.node_id!r}: its driver ({hello.driver}) has no body tracker; "
                    "it sends depth only, no skeletons"
                )
        peer.driver = hello.driver
        peer.info = replace(hello.sensor, sensor_id=peer.node_id)
        peer.clock.add_one_way(m.send_time_ns, arrival)
        self._seen(peer, arrival)
        if self._zero_mono is None:
            self._maybe_start(arrival)
        if self._zero_mono is not None:
            self._welcome(peer)

    def _welcome(self, peer: _Peer) -> None:
        assert self._zero_mono is not None
        offset = peer.clock.offset_ns or 0
        streams = self._streams[peer.node_id]
        if self._send(
            peer,
            Welcome(
                self._server_session,
                self._zero_mono,
                offset,
                streams.flags,
                HEARTBEAT_INTERVAL_MS,
                streams.depth_fps,
            ),
        ):
            peer.welcomed_session = peer.session_id

    def _maybe_start(self, now: int) -> None:
        everyone = all(p.session_id is not None for p in self._peers.values())
        waited = now - self._start_mono >= self.wait_for_nodes_ns
        if not (everyone or waited):
            return
        self._zero_mono = now + (round(START_LEAD_S * 1e9) if everyone and not waited else 0)
        late = [p.node_id for p in self._peers.values() if p.session_id is None]
        self._event_locked(
            "session started" + (f"; not connected: {', '.join(late)}" if late else "")
        )
        for p in self._peers.values():
            if p.session_id is not None and p.welcomed_session is None:
                self._welcome(p)

    def _seen(self, peer: _Peer, arrival: int) -> None:
        peer.last_seen_mono = arrival
        if peer.state != ALIVE:
            back = peer.state in (MISSING, LEFT)
            peer.state = ALIVE
            if back:
                self._event_locked(f"sensor {peer.node_id!r} is back")

    def _session_arrival(self, arrival: int) -> int:
        assert self._zero_mono is not None
        t = max(arrival - self._zero_mono, self._last_arrival_ns + 1)  # strictly increasing
        self._last_arrival_ns = t
        return t

    def _on_frame(
        self,
        peer: _Peer,
        body: SkeletonFrame | DepthFrame | PointCloudFrame,
        m: Message,
        arrival: int,
    ) -> Received | None:
        assert self._zero_mono is not None
        offset = peer.clock.offset_ns
        sent = None if offset is None else m.send_time_ns + offset - self._zero_mono
        captured = None if offset is None else body.host_time_ns + offset - self._zero_mono
        if offset is not None:
            latency = arrival - (m.send_time_ns + offset)
            if latency > STALE_AFTER_S * 1e9:
                peer.dropped_stale += 1
                peer.stale_burst += 1
                if peer.stale_burst == 1:
                    self._event_locked(
                        f"sensor {peer.node_id!r}: dropping stale frames "
                        f"({latency / 1e6:.0f} ms late)"
                    )
                return None
            peer.stale_burst = 0
            peer.latencies_ns.append(latency)
        if isinstance(body, PointCloudFrame):
            peer.point_clouds += 1
            cloud = replace(
                body, sensor_id=peer.node_id, host_time_ns=self._session_arrival(arrival)
            )
            self._latest_points[peer.node_id] = cloud
            return Received(cloud, sent, captured)
        if isinstance(body, SkeletonFrame) and peer.needs_continuity:
            self._continue_timeline(peer, body, arrival)
        device = body.device_time_ns + peer.device_shift_ns
        index = body.frame_index + peer.index_shift
        if isinstance(body, DepthFrame):
            if body.depth_mm.shape != (peer.info.intrinsics.height, peer.info.intrinsics.width):
                peer.dropped_bad += 1
                self._bad_log(
                    f"node {peer.node_id!r}", f"depth image of shape {body.depth_mm.shape}"
                )
                return None
            peer.depth_frames += 1
            frame: SkeletonFrame | DepthFrame = replace(
                body,
                sensor_id=peer.node_id,
                frame_index=index,
                device_time_ns=device,
                host_time_ns=self._session_arrival(arrival),
            )
            return Received(frame, sent, captured)
        if peer.last_device_out is not None and (
            device <= peer.last_device_out or index <= (peer.last_index_out or 0)
        ):
            peer.dropped_out_of_order += 1
            return None
        host = self._session_arrival(arrival)
        peer.last_device_out, peer.last_index_out, peer.last_host_out = device, index, host
        peer.skeleton_frames += 1
        peer.body_frames += body.body_tracked
        frame = replace(
            body,
            sensor_id=peer.node_id,
            frame_index=index,
            device_time_ns=device,
            host_time_ns=host,
        )
        return Received(frame, sent, captured)

    def _continue_timeline(self, peer: _Peer, body: SkeletonFrame, arrival: int) -> None:
        """A new node session whose first frame would go back in time (its device clock or
        frame counter restarted): shift it to continue where the last session stopped."""
        peer.needs_continuity = False
        assert peer.last_device_out is not None and peer.last_index_out is not None
        assert peer.last_host_out is not None and self._zero_mono is not None
        if body.device_time_ns > peer.last_device_out and body.frame_index > peer.last_index_out:
            peer.device_shift_ns, peer.index_shift = 0, 0
            return
        gap_ns = max(arrival - self._zero_mono - peer.last_host_out, 1)
        peer.device_shift_ns = peer.last_device_out + gap_ns - body.device_time_ns
        periods = max(1, round(gap_ns * peer.info.nominal_fps / 1e9))
        peer.index_shift = peer.last_index_out + periods - body.frame_index
        self._event_locked(
            f"sensor {peer.node_id!r} restarted its clock; its frames continue after the last ones"
        )

    # ----- sending (thread only) -----
    def _send_to(self, routing_id: bytes, body: Body) -> None:
        """Send ``body`` to one connection without blocking (``zmq.Again``: its queue is
        full; another ``zmq.ZMQError``: it is gone)."""
        assert self._router is not None
        self._seq += 1
        data = encode_message(SERVER_ID, self._clock(), self._seq, body)
        self._router.send_multipart([routing_id, data], zmq.NOBLOCK)

    def _send(self, peer: _Peer, body: Body) -> bool:
        if self._router is None or peer.routing_id is None:
            return False
        try:
            self._send_to(peer.routing_id, body)
        except zmq.Again:
            peer.send_drops += 1
            peer.last_send_drop_mono = self._clock()
            if not peer.not_reading:
                peer.not_reading = True
                self._event_locked(
                    f"sensor {peer.node_id!r} is not reading (its queue is full); messages to it "
                    "are dropped"
                )
            return False
        except zmq.ZMQError:  # EHOSTUNREACH: its connection is gone
            peer.send_drops += 1
            return False
        return True

    def _ping(self, peer: _Peer, now: int) -> None:
        peer.next_ping_mono = now + round(PING_INTERVAL_S * 1e9)
        peer.ping_id = (peer.ping_id + 1) & 0xFFFFFFFF
        if len(peer.pending_pings) > 32:
            peer.pending_pings.clear()  # a node that never answers
        peer.pending_pings.add(peer.ping_id)
        self._send(peer, Ping(self._server_session, peer.ping_id))

    def _housekeeping(self) -> None:
        now = self._clock()
        with self._lock:
            if self._zero_mono is None:
                self._maybe_start(now)
            for peer in self._peers.values():
                if peer.not_reading and now - peer.last_send_drop_mono > NOT_READING_FOR_NS:
                    peer.not_reading = False
                    self._event_locked(f"sensor {peer.node_id!r} reads again")
                if peer.state == ALIVE and peer.last_seen_mono is not None:
                    if now - peer.last_seen_mono > self.heartbeat_timeout_ns:
                        peer.state = MISSING
                        self._event_locked(
                            f"sensor {peer.node_id!r} is missing: nothing heard for "
                            f"{(now - peer.last_seen_mono) / 1e9:.1f} s (fusing without it)"
                        )
                    elif peer.welcomed_session is not None and now >= peer.next_ping_mono:
                        self._ping(peer, now)

    # ----- reporting -----
    def _event(self, text: str) -> None:
        with self._lock:
            self._event_locked(text)

    def _event_locked(self, text: str) -> None:
        self._events.append((self._clock(), text))
        log.info("%s", text)

    def _node_status(self, p: _Peer, now: int) -> NodeStatus:
        offset = p.clock.offset_ns
        rtt = p.clock.round_trip_ns
        return NodeStatus(
            sensor_id=p.node_id,
            state=p.state,
            driver=p.driver,
            address=p.address,
            last_seen_s=None if p.last_seen_mono is None else (now - p.last_seen_mono) / 1e9,
            skeleton_frames=p.skeleton_frames,
            body_frames=p.body_frames,
            tracks_bodies=p.info.tracks_bodies,
            depth_frames=p.depth_frames,
            point_clouds=p.point_clouds,
            dropped_bad=p.dropped_bad,
            dropped_stale=p.dropped_stale,
            dropped_out_of_order=p.dropped_out_of_order,
            node_dropped=p.node_dropped,
            clock_offset_ms=None if offset is None else offset / 1e6,
            round_trip_ms=None if rtt is None else rtt / 1e6,
            latency_ms=float(np.median(p.latencies_ns)) / 1e6 if p.latencies_ns else None,
            sessions=p.sessions,
            not_reading=p.not_reading,
            send_drops=p.send_drops,
        )
