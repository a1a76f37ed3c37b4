"""The studio network under load, on loopback (``dojo bench network``).

A server (:class:`~capture.net.server.NetworkStudio` plus :class:`LiveFusion`, in this
process) and N nodes, each a separate process started with ``node_command``. Measured over
a window after a warm-up (the nodes connected, the T-pose seen, fusion running):

- **delay**: for every fused instant, from the send time of the frame that released it
  (the last frame sync was waiting for) to the moment its fused skeleton exists, on the
  server's clock (the node's send time comes through its estimated clock offset; on one
  machine the clocks are the same). It is what the network, the server's thread and the
  fusion add; sync's own wait for every sensor to pass an instant (up to a frame period,
  the sensors being free-running) is not in it;
- **network part**: of that delay, the send to the server thread's receipt (the rest is
  the hand-over to the consumer, sync and fusion);
- **CPU share**: the server process's CPU time (all its threads) over the wall time;
- **sustained** (not falling behind): fused instants at >= 95% of 30 Hz, >= 97% of the
  frames the nodes sent received, no growing backlog (the median delay of the window's last
  quarter within twice its first quarter's, plus 5 ms) and a delay p99 within three frame
  periods (100 ms: a live view further behind than that is behind).
"""

from __future__ import annotations

import re
import signal
import statistics
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from capture.calibration.file import Calibration, SensorCalibration
from capture.frames import SkeletonFrame
from capture.layout import SensorPlacement, StudioLayout
from capture.net.live_fusion import LiveFusion
from capture.net.server import NetworkStudio
from capture.net.studio_file import NodeEntry, ServerConfig, StudioFile

FRAME_RATE_HZ = 30.0
SUSTAINED_FUSED_SHARE = 0.95
SUSTAINED_RECEIVED_SHARE = 0.97
SUSTAINED_P99_MS = 3 * 1000.0 / FRAME_RATE_HZ
BACKLOG_SLACK_MS = 5.0
DELAY_TARGET_P99_MS = 15.0  # the target for eight nodes
CONNECT_TIMEOUT_S = 90.0  # many node processes starting on two cores take a while


@dataclass(frozen=True)
class LoadResult:
    nodes: int
    seconds: float
    delays_ms: tuple[float, ...]
    fused_instants: int
    frames_received: int
    frames_sent: int
    cpu_share: float  # of one core
    network_ms: tuple[float, ...] = ()  # send to arrival of the releasing frames

    @property
    def network_median_ms(self) -> float:
        return statistics.median(self.network_ms) if self.network_ms else float("nan")

    @property
    def network_p99_ms(self) -> float:
        return float(np.percentile(self.network_ms, 99)) if self.network_ms else float("nan")

    @property
    def delay_median_ms(self) -> float:
        return statistics.median(self.delays_ms) if self.delays_ms else float("nan")

    @property
    def delay_p99_ms(self) -> float:
        return float(np.percentile(self.delays_ms, 99)) if self.delays_ms else float("nan")

    @property
    def fused_hz(self) -> float:
        return self.fused_instants / self.seconds

    @property
    def received_share(self) -> float:
        return self.frames_received / self.frames_sent if self.frames_sent else 0.0

    @property
    def backlog_growing(self) -> bool:
        """The delay rising through the window: the server is not keeping up."""
        q = len(self.delays_ms) // 4
        if q < 5:
            return False
        first, last = statistics.median(self.delays_ms[:q]), statistics.median(self.delays_ms[-q:])
        return last > 2 * first + BACKLOG_SLACK_MS

    @property
    def sustained(self) -> bool:
        return (
            self.fused_hz >= SUSTAINED_FUSED_SHARE * FRAME_RATE_HZ
            and self.delay_p99_ms <= SUSTAINED_P99_MS
            and self.received_share >= SUSTAINED_RECEIVED_SHARE
            and not self.backlog_growing
        )

    def why_not(self) -> str:
        reasons = []
        if self.fused_hz < SUSTAINED_FUSED_SHARE * FRAME_RATE_HZ:
            reasons.append(f"fused {self.fused_hz:.1f} Hz")
        if not self.delay_p99_ms <= SUSTAINED_P99_MS:
            reasons.append(f"delay p99 {self.delay_p99_ms:.0f} ms")
        if self.received_share < SUSTAINED_RECEIVED_SHARE:
            reasons.append(f"{self.received_share:.0%} of frames received")
        if self.backlog_growing:
            reasons.append("delay growing")
        return ", ".join(reasons) or "-"


def ring_layout(count: int, radius_m: float = 2.6) -> StudioLayout:
    """``count`` sensors on a circle around the centre, the first one in front (+z)."""
    sensors = []
    for i in range(count):
        angle = 2 * np.pi * i / count
        height = 1.1 + 0.2 * (i % 2)
        position = (radius_m * float(np.sin(angle)), height, radius_m * float(np.cos(angle)))
        sensors.append(SensorPlacement(f"s{i:02d}", position, (0.0, 0.85, 0.0)))
    return StudioLayout(f"ring{count}", f"{count} sensors in a ring", "s00", tuple(sensors))


def true_calibration(reference: str, poses: dict[str, np.ndarray]) -> Calibration:
    """A calibration holding given poses (the simulator's truth: speed, not accuracy, is
    measured here)."""
    return Calibration(
        reference,
        "",
        "truth",
        tuple(
            SensorCalibration(sid, np.asarray(p, dtype=np.float64), 0.0, 0)
            for sid, p in poses.items()
        ),
    )


def loopback_studio(layout: StudioLayout) -> StudioFile:
    return StudioFile(
        layout.name,
        layout,
        ServerConfig(bind="tcp://127.0.0.1:0", heartbeat_timeout_s=3.0),
        tuple(NodeEntry(s) for s in layout.sensor_ids),
    )


def _stop(processes: Sequence[subprocess.Popen[bytes]]) -> int:
    """Stop the nodes; the frames they say they sent (each prints it as it ends)."""
    for p in processes:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    sent = 0
    deadline = time.monotonic() + 15
    for p in processes:
        try:
            out, _ = p.communicate(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            out, _ = p.communicate()
        match = re.search(rb"sent (\d+) frames", out or b"")
        sent += int(match.group(1)) if match else 0
    return sent


def run_load(
    studio_file: StudioFile,
    calibration: Calibration,
    node_commands: Sequence[Sequence[str]],
    warmup_s: float,
    measure_s: float,
    method: str = "robust",
) -> LoadResult:
    """Start the server and the node processes (each command gets ``--server ENDPOINT``),
    warm up, measure, stop everything."""
    processes: list[subprocess.Popen[bytes]] = []
    with NetworkStudio(studio_file, wait_for_nodes_s=CONNECT_TIMEOUT_S) as studio:
        try:
            for command in node_commands:
                processes.append(
                    subprocess.Popen(
                        [*command, "--server", studio.endpoint],
                        stdout=subprocess.PIPE,
                        stderr=subprocess.DEVNULL,
                    )
                )
            deadline = time.monotonic() + CONNECT_TIMEOUT_S + 5
            while not studio.started and time.monotonic() < deadline:
                studio.poll(0.1)
                if any(p.poll() is not None for p in processes):
                    raise RuntimeError("a node process ended before the session started")
            if not studio.started:
                raise RuntimeError("the nodes did not all connect in time")
            fusion = LiveFusion(calibration, studio_file.node_ids, method=method)
            warm_end = time.monotonic() + warmup_s
            window_end: float | None = None
            delays: list[float] = []
            network: list[float] = []
            fused = 0
            cpu0 = wall0 = 0.0
            while window_end is None or time.monotonic() < window_end:
                now = time.monotonic()
                if window_end is None and now >= warm_end and fusion.fusing:
                    wall0, cpu0 = now, time.process_time()
                    window_end = now + measure_s
                if window_end is None and now > warm_end + CONNECT_TIMEOUT_S:
                    raise RuntimeError("fusion never started: no T-pose seen by the front sensor")
                for item in studio.poll_received(0.05):
                    if not isinstance(item.frame, SkeletonFrame):
                        continue
                    results = fusion.push(item.frame)
                    done_ns = studio.session_ns()
                    if window_end is None:
                        continue
                    fused += len(results)
                    if results and item.sent_ns is not None:
                        delays += [(done_ns - item.sent_ns) / 1e6] * len(results)
                        network.append((item.frame.host_time_ns - item.sent_ns) / 1e6)
            wall = time.monotonic() - wall0
            cpu = time.process_time() - cpu0
        finally:
            sent = _stop(processes)
        received = sum(n.skeleton_frames for n in studio.status().nodes)
    return LoadResult(
        len(node_commands), wall, tuple(delays), fused, received, sent, cpu / wall, tuple(network)
    )
