"""The studio network with real processes on loopback.

Nodes are separate ``python -m trainer.commands.node node`` processes replaying sensors of
one simulated recording (so every sensor keeps the studio's timing), the server is either
``dojo studio serve`` (a process of its own) or a :class:`NetworkStudio` in this process.
Every process started here is stopped in a ``finally``.
"""

from __future__ import annotations

import logging
import select
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import rerun.chunk as rc
import zmq
from source_contract import check_source_contract

from capture.calibration.file import load_calibration, write_calibration
from capture.clip import MotionClip
from capture.frames import SensorFrame, SensorInfo, SkeletonFrame
from capture.layout import load_layout
from capture.net.bench import true_calibration
from capture.net.keys import generate_studio_keys, load_public_key, load_secret_pair
from capture.net.live_fusion import LiveFusion, LiveResult
from capture.net.server import NetworkStudio, Received
from capture.net.studio_file import NodeEntry, ServerConfig, StudioFile
from capture.net.wire import (
    ENVELOPE,
    Bye,
    Heartbeat,
    Hello,
    Refused,
    Welcome,
    decode_message,
    encode_message,
)
from capture.recording.reader import Recording
from capture.recording.writer import RecordingWriter
from capture.sim.studio import SimulatedStudio, SimulationConfig

ROOT = Path(__file__).resolve().parents[1]
EIGHT = load_layout("eight")
NODE = [sys.executable, "-m", "trainer.commands.node", "node"]


@pytest.fixture(scope="module")
def recording(precog_kicks: MotionClip, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Eight sensors, a 1 s T-pose then 1.2 s of kicks (skeletons, and each sensor's
    empty-room depth frame)."""
    studio = SimulatedStudio(
        precog_kicks, EIGHT, SimulationConfig(seconds=1.2, seed=6, tpose_seconds=1.0)
    )
    path = tmp_path_factory.mktemp("net") / "eight.mcap"
    with RecordingWriter(
        path, studio.sensors(), true_sensor_poses=studio.true_world_from_sensor
    ) as w:
        for s in studio.sensors():
            w.write(studio.background_frame(s.sensor_id))
        for frame in studio.frames(kinds=("skeleton",)):
            w.write(frame)
    return path


class Processes:
    """Node (and server) processes, all ended on :meth:`stop_all`."""

    def __init__(self) -> None:
        self.procs: dict[str, subprocess.Popen[str]] = {}

    def start(self, name: str, argv: list[str]) -> subprocess.Popen[str]:
        p = subprocess.Popen(
            argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self.procs[name] = p
        return p

    def node(self, name: str, server: str, *extra: str) -> subprocess.Popen[str]:
        return self.start(name, [*NODE, "--server", server, "--id", name, *extra])

    def stop_all(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)
                p.terminate()
        for p in self.procs.values():
            try:
                p.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.communicate()


@pytest.fixture
def procs() -> Iterator[Processes]:
    ps = Processes()
    try:
        yield ps
    finally:
        ps.stop_all()


def loopback(nodes: list[str], layout_name: str = "eight") -> StudioFile:
    layout = load_layout(layout_name)
    return StudioFile(
        layout.name, layout, ServerConfig("tcp://127.0.0.1:0"), tuple(NodeEntry(n) for n in nodes)
    )


def pump(
    studio: NetworkStudio,
    seconds: float,
    sink: list[Received],
    until: Callable[[], bool] | None = None,
) -> None:
    """Collect what arrives for ``seconds`` (or until ``until()``; then fail on timeout)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        sink += studio.poll_received(0.02)
        if until is not None and until():
            return
    assert until is None, "timed out waiting"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def read_line(stream: object, timeout_s: float) -> str:
    fd = stream.fileno()  # type: ignore[attr-defined]
    ready, _, _ = select.select([fd], [], [], timeout_s)
    assert ready, "the server printed nothing in time"
    return stream.readline()  # type: ignore[attr-defined,no-any-return]


def test_server_and_eight_nodes_fuse_what_the_pipeline_fuses_in_process(
    recording: Path, tmp_path: Path, procs: Processes
) -> None:
    rec = Recording(recording)
    assert rec.true_sensor_poses is not None
    calibration = true_calibration("front", rec.true_sensor_poses)
    write_calibration(calibration, tmp_path / "cal.toml")
    studio_file = tmp_path / "studio.toml"
    endpoint = f"tcp://127.0.0.1:{free_port()}"  # known before the server is up: all start at once
    studio_file.write_text(
        f'layout = "eight"\ncalibration = "cal.toml"\n[server]\nbind = "{endpoint}"\n'
    )
    got, fused, view = tmp_path / "got.mcap", tmp_path / "fused.mcap", tmp_path / "view.rrd"
    server = procs.start(
        "server",
        [
            sys.executable,
            "-m",
            "trainer.cli",
            "studio",
            "serve",
            str(studio_file),
            "--wait-for-nodes",
            "30",
            "--seconds",
            "40",
            "--exit-when-done",
            "--record",
            str(got),
            "--backgrounds",
            "--fused",
            str(fused),
            "--view-save",
            str(view),
        ],
    )
    for sid in EIGHT.sensor_ids:
        procs.node(sid, endpoint, "--driver", f"replay:{recording}")
    assert read_line(server.stdout, 20).strip() == f"listening on {endpoint}"
    out, err = server.communicate(timeout=40)
    assert server.returncode == 0, err
    for sid in EIGHT.sensor_ids:
        assert f"sensor '{sid}' connected" in out and f"sensor '{sid}' left" in out

    # Every frame arrived as it was recorded; only the host time is the server's own.
    sent = {(f.sensor_id, f.frame_index): f for f in rec.frames(kinds={"skeleton"})}
    received = [
        f for f in Recording(got).frames(kinds={"skeleton"}) if isinstance(f, SkeletonFrame)
    ]
    assert len(received) >= 0.98 * len(sent)
    # --backgrounds: each node's empty-room frame was asked for and recorded, no other depth.
    backgrounds = Recording(got).background_frames()
    originals = rec.background_frames()
    assert set(backgrounds) == set(EIGHT.sensor_ids)
    for sid, frame in backgrounds.items():
        assert np.array_equal(frame.depth_mm, originals[sid].depth_mm)
    depth_messages = sum(
        n for topic, n in Recording(got).message_counts.items() if topic.endswith("/depth")
    )
    assert depth_messages == len(EIGHT.sensor_ids)
    shift: dict[str, list[int]] = {}
    for f in received:
        original = sent[(f.sensor_id, f.frame_index)]
        assert isinstance(original, SkeletonFrame)
        assert (
            f.device_time_ns == original.device_time_ns and f.body_tracked == original.body_tracked
        )
        assert np.array_equal(f.joints_in_sensor, original.joints_in_sensor, equal_nan=True)
        assert np.array_equal(f.tracking, original.tracking)
        shift.setdefault(f.sensor_id, []).append(f.host_time_ns - original.host_time_ns)
    # The studio's timing between sensors survives: every sensor's host times are shifted by
    # the same constant. Compared per sensor by the median, since on a loaded machine a
    # frame here and there reaches the server tens of milliseconds late (9 processes on 2
    # cores), which says nothing about the pacing.
    medians = [float(np.median(v)) for v in shift.values()]
    assert len(medians) == len(EIGHT.sensor_ids)
    assert max(medians) - min(medians) < 15e6

    # The server's live fusion equals the in-process pipeline on the same frames, which
    # starts from the calibration as it was; the file now keeps what the server learned.
    learned = load_calibration(tmp_path / "cal.toml")
    assert learned.fusion_errors is not None and calibration.fusion_errors is None
    np.testing.assert_array_equal(
        [s.world_from_sensor for s in learned.sensors],
        [s.world_from_sensor for s in calibration.sensors],
    )
    live = [f for f in Recording(fused).frames(kinds={"skeleton"}) if isinstance(f, SkeletonFrame)]
    fusion = LiveFusion(calibration, EIGHT.sensor_ids)
    again: list[LiveResult] = [r for f in received for r in fusion.push(f)]
    assert len(live) == len(again) > 30
    for a, b in zip(live, again, strict=True):
        assert a.host_time_ns == b.time_ns
        expected = np.where((b.fused.tracking > 0)[:, None], b.fused.joints, np.nan)
        assert np.array_equal(a.joints_in_sensor, expected.astype(np.float32), equal_nan=True)

    # The saved 3D view holds every fused instant, each sensor's skeletons and the events.
    rows: dict[str, int] = {}
    for chunk in rc.RrdReader(view).stream().to_chunks():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    assert rows["/world/fused"] == len(live) and rows["/world/skeletons/back"] == len(live)
    assert "/world/sensors/front/frustum" in rows and rows["/events"] >= 16


def test_a_node_killed_restarted_and_frozen_never_stalls_the_session(
    recording: Path, procs: Processes
) -> None:
    nodes = ["front", "left", "back"]
    rec = Recording(recording)
    assert rec.true_sensor_poses is not None
    fusion = LiveFusion(true_calibration("front", rec.true_sensor_poses), nodes)
    got: list[Received] = []
    with NetworkStudio(loopback(nodes), wait_for_nodes_s=20, heartbeat_timeout_s=0.5) as studio:
        replay = ["--driver", f"replay:{recording}", "--loop"]
        for n in nodes:
            procs.node(n, studio.endpoint, *replay)
        pump(studio, 20, got, lambda: len(studio.status().alive) == 3)
        pump(studio, 0.6, got)

        procs.procs["left"].kill()  # no goodbye: only the silence tells
        pump(studio, 3, got, lambda: "left" in studio.missing())
        killed_at = studio.session_ns()
        pump(studio, 0.5, got)
        assert studio.status().node("left").state == "missing"
        before = [r.frame for r in got if r.frame.sensor_id == "left"]

        procs.node("left", studio.endpoint, *replay)
        pump(studio, 20, got, lambda: studio.status().node("left").alive)
        pump(studio, 0.4, got)
        after = [r.frame for r in got if r.frame.sensor_id == "left"][len(before) :]
        assert studio.status().node("left").sessions == 2 and after
        assert after[0].frame_index > before[-1].frame_index
        assert after[0].device_time_ns > before[-1].device_time_ns

        back = procs.procs["back"]
        back.send_signal(signal.SIGSTOP)  # frozen: neither sends nor reads
        pump(studio, 3, got, lambda: "back" in studio.missing())
        pump(studio, 0.3, got)
        back.send_signal(signal.SIGCONT)
        pump(studio, 5, got, lambda: studio.status().node("back").alive)
        pump(studio, 0.3, got)
        texts = [t for _, t in studio.events()]

    assert "sensor 'left' is missing: nothing heard" in " ".join(texts)
    assert any("'left' restarted" in t for t in texts) and any("'back' is back" in t for t in texts)
    frames = [r.frame for r in got]
    results = [r for f in frames if isinstance(f, SkeletonFrame) for r in fusion.push(f)]
    times = np.array([r.time_ns for r in results])
    # Fusion went on through the kill, the restart and the freeze: never a gap of more than
    # sync's longest wait plus a few frames.
    assert times.size > 100 and np.diff(times).max() < 0.35e9
    during = times[(times > killed_at + 0.1e9) & (times < killed_at + 0.4e9)]
    assert during.size >= 6  # about 30 a second while 'left' was gone

    class Collected:
        def sensors(self) -> tuple[SensorInfo, ...]:
            return tuple(SensorInfo(n, EIGHT.intrinsics) for n in nodes)

        def frames(self) -> Iterator[SensorFrame]:
            return (f for f in frames if isinstance(f, SkeletonFrame))

    check_source_contract(Collected())  # indices and device times kept increasing


def raw_socket(
    context: zmq.Context[zmq.Socket[bytes]], endpoint: str, **options: int
) -> zmq.Socket[bytes]:
    sock = context.socket(zmq.DEALER)
    sock.linger = 0
    for name, value in options.items():
        sock.setsockopt(getattr(zmq, name), value)
    sock.connect(endpoint)
    return sock


def hello(sock: zmq.Socket[bytes], node: str) -> None:
    info = SensorInfo(node, EIGHT.intrinsics)
    sock.send(encode_message(node, time.monotonic_ns(), 1, Hello(42, "raw", info)))


def test_malformed_messages_and_a_node_that_stops_reading(
    recording: Path, procs: Processes, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.WARNING, logger="capture.net.server")
    context: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    got: list[Received] = []
    try:
        with NetworkStudio(loopback(["front", "left", "back"])) as studio:
            procs.node("front", studio.endpoint, "--driver", f"replay:{recording}", "--loop")
            pump(studio, 20, got, lambda: studio.status().node("front").skeleton_frames > 10)
            bad = raw_socket(context, studio.endpoint)
            hello(bad, "left")
            assert bad.poll(5000), "no welcome"
            assert isinstance(decode_message(bad.recv()).body, Welcome)
            good = encode_message("left", time.monotonic_ns(), 2, Heartbeat(0, 0, 0, 0))
            skeleton = next(f for f in Recording(recording).frames(kinds={"skeleton"}))
            frame = encode_message("left", time.monotonic_ns(), 3, skeleton)
            wrong_version = bytearray(good)
            wrong_version[4] = 9
            broken_tracking = bytearray(frame)
            broken_tracking[-1] = 7  # the last joint's tracking state
            malformed = [
                frame[: len(frame) // 2],  # truncated
                bytes(wrong_version),
                frame[: ENVELOPE.size + 4] + b"\x00" * 7,  # a payload of no layout
                bytes(broken_tracking),
            ]
            for data in malformed:
                bad.send(data)
            bad.send(b"garbage that is not even an envelope")
            bad.send_multipart([b"two", b"frames"])
            bad.send(encode_message("kitchen", 1, 1, Heartbeat(0, 0, 0, 0)))
            bad.send(good)

            # 'back' says hello, then never reads again: its receive queue is one message.
            deaf = raw_socket(context, studio.endpoint, RCVHWM=1, RCVBUF=1024)
            hello(deaf, "back")
            pump(studio, 10, got, lambda: studio.status().node("back").alive)
            for _ in range(20_000):  # about 660 KB of stream requests it will never read
                studio.request_streams(depth=True, sensor_ids=["back"])
            beat = encode_message("back", 1, 9, Heartbeat(0, 0, 0, 0))
            start = len(got)
            end = time.monotonic() + 1.0
            while time.monotonic() < end:  # 'back' keeps talking, but does not listen
                deaf.send(beat, zmq.NOBLOCK)
                bad.send(good, zmq.NOBLOCK)
                pump(studio, 0.1, got)
            status = studio.status()
            front_frames = [r for r in got[start:] if r.frame.sensor_id == "front"]
            check_source_contract(studio, max_frames=60)  # the live source, as it runs
    finally:
        context.destroy(linger=0)

    lines = [r.getMessage() for r in caplog.records if "dropped a message" in r.getMessage()]
    assert len([line for line in lines if "node 'left'" in line]) == len(malformed)
    assert any("wire version 9" in line for line in lines)
    assert any("not a dojo network message" in line for line in lines)
    assert any("peer at 127.0.0.1: 2 frames, expected 1" in line for line in lines)
    assert status.node("left").dropped_bad == len(malformed) and status.node("left").alive
    assert any("'kitchen'" in r for r in status.refused)
    back = status.node("back")
    assert back.not_reading and back.send_drops > 0 and back.alive  # it still talks
    assert len(front_frames) >= 18  # 30 fps went on throughout
    assert status.node("front").latency_ms is not None and status.node("front").latency_ms < 20


def test_curve_lets_in_the_studios_nodes_only(
    recording: Path, tmp_path: Path, procs: Processes, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.WARNING, logger="capture.net.server")
    keys = generate_studio_keys(tmp_path / "keys", ["front", "left"])
    stranger = generate_studio_keys(tmp_path / "stranger", ["left"])
    layout = EIGHT
    studio_file = StudioFile(
        "secure",
        layout,
        ServerConfig("tcp://127.0.0.1:0", tmp_path / "keys" / "server.key_secret"),
        tuple(NodeEntry(n, keys.node_public[n]) for n in ("front", "left")),
    )
    server_key = str(tmp_path / "keys" / "server.key")
    context: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    got: list[Received] = []
    try:
        with NetworkStudio(studio_file) as studio:
            replay = ["--driver", f"replay:{recording}", "--loop", "--server-key", server_key]
            procs.node(
                "front", studio.endpoint, *replay, "--keys", str(tmp_path / "keys/front.key_secret")
            )
            impostor = procs.node(
                "left",
                studio.endpoint,
                *replay,
                "--keys",
                str(tmp_path / "stranger/left.key_secret"),
            )
            plain = raw_socket(context, studio.endpoint)  # no keys at all
            hello(plain, "left")
            # A real key of the studio, used under another node's name.
            front_pair = load_secret_pair(tmp_path / "keys" / "front.key_secret")
            liar = context.socket(zmq.DEALER)
            liar.linger = 0
            liar.curve_publickey, liar.curve_secretkey = front_pair
            liar.curve_serverkey = load_public_key(server_key)
            liar.connect(studio.endpoint)
            hello(liar, "left")
            pump(
                studio,
                20,
                got,
                lambda: studio.status().node("front").alive and bool(studio.status().refused),
            )
            pump(studio, 1.5, got)
            status = studio.status()
            plain_heard = plain.poll(200)
    finally:
        context.destroy(linger=0)
    impostor.terminate()
    _, impostor_err = impostor.communicate(timeout=10)

    assert status.node("front").alive and status.node("front").skeleton_frames > 20
    assert status.node("left").state == "waiting"  # neither the stranger nor the liar got in
    assert any(stranger.node_public["left"] in r for r in status.refused)
    assert {r.frame.sensor_id for r in got} == {"front"}
    assert not plain_heard
    assert "refused this node" in impostor_err
    assert any("its key belongs to node 'front'" in r.getMessage() for r in caplog.records)


def _raw_messages(sock: zmq.Socket[bytes], timeout_s: float) -> list[object]:
    """The bodies of what the server sent ``sock`` within ``timeout_s``."""
    out: list[object] = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if sock.poll(20):
            out.append(decode_message(sock.recv()).body)
    return out


def test_a_second_connection_under_a_nodes_id_is_refused_and_cuts_nobody_off(
    recording: Path, procs: Processes
) -> None:
    # An operator's mistake: a second `dojo node --id front` runs for a while, then stops;
    # and a raw process says hello as 'front' and pushes absurd frames.
    context: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    got: list[Received] = []
    replay = ["--driver", f"replay:{recording}", "--loop"]
    skeleton = next(f for f in Recording(recording).frames(kinds={"skeleton"}))
    assert isinstance(skeleton, SkeletonFrame)
    absurd = replace(skeleton, joints_in_sensor=skeleton.joints_in_sensor + 100.0)
    try:
        with NetworkStudio(loopback(["front", "left"])) as studio:
            procs.node("front", studio.endpoint, *replay)
            pump(studio, 20, got, lambda: studio.status().node("front").skeleton_frames > 10)
            second = procs.start(
                "second", [*NODE, "--server", studio.endpoint, "--id", "front", *replay]
            )
            raw = raw_socket(context, studio.endpoint)
            hello(raw, "front")
            for i in range(30):
                raw.send(encode_message("front", time.monotonic_ns(), 2 + i, absurd))
            told = _raw_messages(raw, 1.0)
            raw.send(encode_message("front", time.monotonic_ns(), 40, Bye("done")))
            pump(studio, 2.0, got)
            second.terminate()  # it says goodbye
            _, second_err = second.communicate(timeout=10)
            before = studio.status().node("front").skeleton_frames
            pump(studio, 2.0, got)
            status = studio.status()
            times = [t for t, _ in studio.events()]
    finally:
        context.destroy(linger=0)

    assert times == sorted(times) and times[0] >= 0  # one clock: never backwards
    front = status.node("front")
    assert front.alive and front.skeleton_frames - before >= 40  # 30 fps went on after it
    assert not any(np.nanmax(np.abs(r.frame.joints_in_sensor)) > 50 for r in got)  # type: ignore[union-attr]
    refusal = "sensor 'front' is already connected from 127.0.0.1; a second connection from"
    assert any(refusal in r for r in status.refused)
    assert any(isinstance(m, Refused) and refusal in m.reason for m in told)
    assert not any(isinstance(m, Welcome) for m in told)
    assert second.returncode == 1
    assert "the server refused this connection: " + refusal in second_err
    assert "never joined the studio" in second_err and "Traceback" not in second_err


def test_a_nodes_id_passes_to_a_new_connection_only_once_the_old_one_is_gone() -> None:
    context: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    info = SensorInfo("left", EIGHT.intrinsics)

    def say_hello(sock: zmq.Socket[bytes], session: int) -> None:
        sock.send(encode_message("left", time.monotonic_ns(), 1, Hello(session, "raw", info)))

    def beat(sock: zmq.Socket[bytes]) -> None:
        sock.send(encode_message("left", time.monotonic_ns(), 2, Heartbeat(0, 0, 0, 0)))

    try:
        with NetworkStudio(loopback(["left"]), heartbeat_timeout_s=0.5) as studio:
            first = raw_socket(context, studio.endpoint)
            say_hello(first, 1)
            assert any(isinstance(m, Welcome) for m in _raw_messages(first, 1.0))
            # The same node process on a new connection (a reconnect): welcomed at once.
            again = raw_socket(context, studio.endpoint)
            say_hello(again, 1)
            assert any(isinstance(m, Welcome) for m in _raw_messages(again, 1.0))
            # Another process while that one is alive: refused, whatever it sends.
            other = raw_socket(context, studio.endpoint)
            beat(again)
            say_hello(other, 2)
            beat(other)
            told = _raw_messages(other, 0.3)
            assert told and all(isinstance(m, Refused) for m in told)
            # Once the connection it refused for is silent past the timeout, it is let in.
            time.sleep(0.8)
            say_hello(other, 2)
            assert any(isinstance(m, Welcome) for m in _raw_messages(other, 1.0))
            assert studio.status().node("left").sessions == 2
    finally:
        context.destroy(linger=0)


def test_event_times_never_run_backwards_when_the_session_waits_for_its_nodes() -> None:
    context: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    try:
        with NetworkStudio(loopback(["left"]), wait_for_nodes_s=5.0) as studio:
            time.sleep(0.3)  # listening a while before anyone says hello
            sock = raw_socket(context, studio.endpoint)
            hello(sock, "left")
            assert any(isinstance(m, Welcome) for m in _raw_messages(sock, 2.0))
            events = studio.events()
    finally:
        context.destroy(linger=0)
    times = [t for t, _ in events]
    assert times == sorted(times) and times[0] >= 0.0
    assert any(text.startswith("session started") for _, text in events)
    assert times[-1] >= 0.3  # seconds since listening, the one clock of them all
