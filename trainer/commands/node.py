"""The studio network's commands: ``dojo node``, ``dojo studio keys``, ``dojo studio serve``
and ``dojo bench network`` (``docs/network.md``).

``python -m trainer.commands.node node ...`` runs a node with only what a node needs
imported (a sensor PC starts it, tests start eight of them).
"""

from __future__ import annotations

import argparse
import logging
import os
import shlex
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Any

from trainer.arg_types import (
    MOTION_HELP,
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
)
from trainer.errors import UserError, call_command
from trainer.studio_network import claim_output, open_studio
from trainer.view_3d import add_view_arguments

DRIVER_HELP = (
    "sim:K (sensor K of the simulated studio), replay:FILE (a recording, a k4abt JSON or a "
    "Kinect v2 CSV), azure (Azure Kinect, or a Femto Bolt / Mega through Orbbec's K4A "
    "wrapper, with body tracking), kinect2, or orbbec (depth only)"
)


def server_endpoint(text: str) -> str:
    """``--server``: ``tcp://HOST:PORT`` with a port of 1 to 65535."""
    from capture.net.node import NodeError, server_host_port

    try:
        server_host_port(text)
    except NodeError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def add_node_command(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    node = sub.add_parser(
        "node",
        help="run a capture node: read one sensor and send its frames to the studio server",
        description="The program on each sensor PC. It connects to the server, sends every "
        "skeleton frame at the sensor's rate, and depth frames or point clouds when the "
        "server asks (for calibration, for the live view). --driver sim:K plays sensor K of "
        "the simulated studio, so a whole studio of separate processes can run on one machine.",
    )
    node.add_argument("--driver", required=True, help=DRIVER_HELP)
    node.add_argument(
        "--server",
        required=True,
        type=server_endpoint,
        help="the server's endpoint, tcp://HOST:PORT (PORT 1-65535)",
    )
    node.add_argument("--id", help="this node's id (default: the sensor's id from the driver)")
    node.add_argument("--keys", help="this node's secret key file (NAME.key_secret) for CURVE")
    node.add_argument("--server-key", help="the server's public key: server.key or its Z85 text")
    node.add_argument(
        "--duration", type=positive_float, help="stop after this many seconds (default: never)"
    )
    node.add_argument("--loop", action="store_true", help="sim/replay: start over at the end")
    sim = node.add_argument_group("sim driver")
    sim.add_argument("--motion", help=f"{MOTION_HELP} (default: the bundled salsa clip)")
    sim.add_argument("--layout", default="eight", help="bundled layout or a TOML file")
    sim.add_argument("--seconds", type=positive_float, help="seconds of motion (default: the clip)")
    sim.add_argument(
        "--seed", type=non_negative_int, default=0, help="the simulation's seed (default 0)"
    )
    sim.add_argument(
        "--studio-seed", type=non_negative_int, default=0, help="the installation (default 0)"
    )
    sim.add_argument(
        "--tpose", type=non_negative_float, default=2.0, help="T-pose hold first (default 2 s)"
    )
    sim.add_argument("--wand", action="store_true", help="wave the calibration wand first")
    sim.add_argument("--wand-seconds", type=positive_float, help="length of the wand phase")
    sim.add_argument("--fps", type=positive_float, help="override the motion file's frame rate")
    dev = node.add_argument_group("azure / kinect2 / orbbec drivers")
    dev.add_argument(
        "--device", type=non_negative_int, default=0, help="which attached device (default 0)"
    )
    dev.add_argument(
        "--sync",
        choices=("standalone", "master", "subordinate"),
        default="standalone",
        help="azure: the sync cable's role: master (its sync-out jack triggers the others), "
        "subordinate (captures on the master's pulse; start it before the master), or "
        "standalone (no cable; default)",
    )
    dev.add_argument(
        "--sync-delay-us",
        type=non_negative_int,
        default=0,
        help="azure, subordinate: capture this many us after the master's pulse (default 0; "
        "160 us apart keeps the sensors' lasers from meeting)",
    )
    dev.add_argument(
        "--processing",
        choices=("gpu", "cpu", "cuda", "tensorrt", "directml"),
        default="gpu",
        help="azure: where the body tracker runs (default gpu: CUDA on an NVIDIA card)",
    )
    node.add_argument("--verbose", action="store_true", help="log every event")
    node.set_defaults(func=run_node)


def open_driver(args: argparse.Namespace) -> Any:
    """The driver a ``--driver`` spec names (SDKs imported only here, only when named)."""

    spec: str = args.driver
    kind, _, rest = spec.partition(":")
    if kind == "sim":
        return _sim_driver(args, rest)
    if kind == "replay":
        if not rest:
            raise UserError("--driver replay:FILE needs the recording's path")
        if not rest.lower().endswith(".mcap"):
            return _body_file_driver(rest, args)
        from capture.drivers.replay import ReplayDriver

        if args.id is None:
            _one_sensor_of(rest)
        return ReplayDriver(rest, args.id, loop=args.loop)
    if kind == "azure":
        from capture.drivers.azure import AzureKinectDriver

        return AzureKinectDriver(
            args.id or "azure",
            device_index=args.device,
            sync_role=args.sync,
            sync_delay_us=args.sync_delay_us,
            processing_mode=args.processing,
        )
    if kind == "kinect2":
        from capture.drivers.kinect2 import Kinect2Driver

        return Kinect2Driver(args.id or "kinect2")
    if kind == "orbbec":
        from capture.drivers.orbbec import OrbbecDriver

        return OrbbecDriver(args.id or "orbbec", device_index=args.device)
    raise UserError(f"unknown driver {spec!r}; use {DRIVER_HELP}")


def _body_file_driver(path: str, args: argparse.Namespace) -> Any:
    """A body-tracking file (k4abt JSON, Kinect v2 CSV) played as its sensor."""
    from capture.drivers.replay import FramesDriver
    from trainer.body_files import on_host_clock, read_body_file

    body = read_body_file(path, args.id)
    frames = on_host_clock([body], shared_clock=False, start_ns=0)  # due from the start
    return FramesDriver(body.info, frames, f"replay:{path}", loop=args.loop)


def _one_sensor_of(path: str) -> None:
    """A recording replayed without ``--id`` must hold one sensor only."""
    import warnings

    from capture.recording.reader import Recording

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the driver's own reading warns once
        ids = Recording(path).sensor_ids
    if len(ids) != 1:
        raise UserError(f"{path} holds sensors {list(ids)}; pick one with --id")


def _sim_driver(args: argparse.Namespace, sensor: str) -> Any:
    from capture.layout import load_layout
    from capture.sim.driver import SimDriver
    from capture.sim.studio import WAND_SECONDS, SimulatedStudio, SimulationConfig
    from trainer.motion_input import load_motion

    if not sensor:
        raise UserError("--driver sim:K needs the sensor: its number in the layout or its id")
    if args.motion is None:
        from trainer.paths import DEMO_CLIP, DEMO_CLIP_FPS

        clip = load_motion(DEMO_CLIP, args.fps or DEMO_CLIP_FPS)
    else:
        clip = load_motion(args.motion, args.fps)
    layout = load_layout(args.layout)
    config = SimulationConfig(
        seconds=args.seconds,
        seed=args.seed,
        placement_seed=args.studio_seed,
        wand=args.wand,
        wand_seconds=args.wand_seconds or WAND_SECONDS,
        tpose_seconds=args.tpose,
    )
    return SimDriver(SimulatedStudio(clip, layout, config), sensor, loop=args.loop)


def _setup_logging(verbose: bool) -> None:
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING,
        format="%(asctime)s %(message)s",
        datefmt="%H:%M:%S",
        stream=sys.stderr,
    )


def _stop_on_signals(stop: threading.Event) -> None:
    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


def run_node(args: argparse.Namespace) -> int:
    from capture.net.keys import check_node_id, load_public_key, load_secret_pair
    from capture.net.node import CaptureNode, NodeLink

    _setup_logging(args.verbose)
    driver = open_driver(args)
    info = driver.open()
    node_id = args.id or getattr(driver, "sensor_id", None)
    if node_id is None:
        raise UserError("give this node an --id")
    check_node_id(node_id)
    if not info.tracks_bodies:
        print(
            f"node {node_id}: the {args.driver} driver has no body tracker: this node sends "
            "depth only (calibration, the live view), no skeletons",
            file=sys.stderr,
        )
    if (args.keys is None) != (args.server_key is None):
        raise UserError("CURVE needs both --keys (this node's) and --server-key (the server's)")
    keys = None if args.keys is None else load_secret_pair(args.keys)
    server_key = None if args.server_key is None else load_public_key(args.server_key)
    stop = threading.Event()
    _stop_on_signals(stop)
    link = NodeLink(args.server, node_id, keys=keys, server_key=server_key)
    try:
        node = CaptureNode(link, driver, info=info)
        reason = node.run(stop, args.duration)
    finally:
        link.close()
        driver.close()
    skipped = getattr(getattr(driver, "player", None), "skipped", 0)
    print(
        f"node {node_id}: {reason}; sent {node.frames_sent} frames, {node.frames_dropped} "
        f"dropped, {skipped} skipped late"
    )
    if node.times_welcomed == 0:
        why = f"the server refused it: {node.refusal}" if node.refusal else "no answer"
        raise UserError(f"node {node_id} never joined the studio at {args.server} ({why})")
    return 0


def add_studio_network_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from capture.reconstruct import METHODS

    keys = sub.add_parser(
        "keys",
        help="make CURVE key pairs for the studio server and its nodes",
        description="Write a key pair for the server and for each node into a folder "
        "(NAME.key public, NAME.key_secret secret) and print the [server] and [[node]] lines "
        "for the studio file. Copy each node's secret file to its PC, with server.key.",
    )
    keys.add_argument("--out", required=True, help="folder for the key files (made if missing)")
    who = keys.add_mutually_exclusive_group(required=True)
    who.add_argument("--nodes", help="comma-separated node ids, e.g. front,back")
    who.add_argument("--layout", help="one node per sensor of this layout (four, eight, a TOML)")
    keys.add_argument("--force", action="store_true", help="replace existing node keys")
    keys.set_defaults(func=run_keys)

    serve = sub.add_parser(
        "serve",
        help="run the studio server: receive from the nodes, fuse live, record, view",
        description="Listen for the nodes of a studio file, report who is alive or missing, "
        "fuse the skeletons live with the calibration, and optionally record what arrives, "
        "write the fused skeleton and show (or save) a live 3D view.",
    )
    serve.add_argument("studio", help="the studio file (TOML; see docs/network.md)")
    serve.add_argument("--bind", help="listen here instead (tcp://127.0.0.1:0: a free port)")
    serve.add_argument("--calibration", help="calibration file (default: the studio file's)")
    serve.add_argument(
        "--method",
        default="robust",
        choices=METHODS,
        help=f"fusion method: {', '.join(METHODS)} (default robust)",
    )
    serve.add_argument(
        "--seconds",
        type=non_negative_float,
        help="stop after this many seconds (default: Ctrl-C)",
    )
    serve.add_argument(
        "--wait-for-nodes",
        type=non_negative_float,
        default=0.0,
        metavar="SECONDS",
        help="start the session once every node is connected, or after this long "
        "(default 0: at once)",
    )
    serve.add_argument(
        "--exit-when-done",
        action="store_true",
        help="stop once every node has said goodbye (replays and simulations that end)",
    )
    serve.add_argument(
        "--record", help="write every frame received to this recording (.mcap; folders made)"
    )
    serve.add_argument(
        "--fused", help="write the fused skeleton to this recording (.mcap; folders made)"
    )
    serve.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    serve.add_argument("--points", action="store_true", help="ask the nodes for point clouds")
    serve.add_argument(
        "--backgrounds",
        action="store_true",
        help="with --record: ask each node for its empty-room depth frame at the start and "
        "record it, then no more depth, so that 'dojo calibrate --from-body' can level every "
        "sensor on the floor it shows (docs/calibration.md, 'From the body')",
    )
    add_view_arguments(serve)
    serve.set_defaults(func=run_serve)


def run_keys(args: argparse.Namespace) -> int:
    from capture.layout import load_layout
    from capture.net.keys import KeyFileError, generate_studio_keys

    if args.layout:
        ids = list(load_layout(args.layout).sensor_ids)
    else:
        ids = [n.strip() for n in args.nodes.split(",")]
        if not args.nodes.strip() or not all(ids):
            raise UserError(
                f"--nodes: expected comma-separated node ids like front,back, got {args.nodes!r}"
            )
    try:
        made = generate_studio_keys(args.out, ids, overwrite=args.force)
    except (KeyFileError, FileExistsError) as exc:
        raise UserError(str(exc)) from exc
    except OSError as exc:
        raise UserError(f"{args.out}: cannot write the key files ({exc})") from exc
    print(f"wrote keys for the server and {len(ids)} nodes to {made.folder}")
    print("each node needs its NAME.key_secret and server.key; the server needs server.key_secret")
    print("\n# for the studio file:\n" + made.studio_toml())
    return 0


def _fusion_for(studio: Any, calibration: str | None, method: str) -> tuple[Any, Path | None]:
    """The live fusion of the studio's calibration (``--calibration`` or the studio
    file's), and that file; ``(None, None)`` without one."""
    from capture.calibration.file import load_calibration
    from capture.net.live_fusion import LiveFusion

    path = calibration or studio.studio.calibration
    if path is None:
        return None, None
    fusion = LiveFusion(load_calibration(path), studio.studio.node_ids, method=method)
    return fusion, Path(path)


def fused_skeleton_frame(sensor_id: str, index: int, t_ns: int, fused: Any) -> Any:
    """A fused skeleton as a frame of the fused recording (as ``dojo reconstruct`` writes)."""
    import numpy as np

    from capture.frames import SkeletonFrame

    joints = np.asarray(fused.joints, dtype=np.float32).copy()
    tracking = np.where(np.isfinite(joints).all(axis=1), fused.tracking, 0).astype(np.uint8)
    joints[tracking == 0] = np.nan
    return SkeletonFrame(sensor_id, index, t_ns, t_ns, bool((tracking > 0).any()), joints, tracking)


class _Outputs:
    """The serve command's optional recordings, opened when the session starts."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.record: Any = None
        self.fused: Any = None
        self.fused_count = 0
        self.sensor_poses: dict[str, Any] = {}  # the calibration's, for the viewer channels
        paths = {"--record": args.record, "--fused": args.fused, "--view-save": args.view_save}
        for flag, p in paths.items():
            if p:
                claim_output(Path(p), flag, "--overwrite", args.overwrite)
        from capture.recording.paths import same_file

        given = [(flag, Path(p)) for flag, p in paths.items() if p]
        for i, (flag_a, a) in enumerate(given):
            for flag_b, b in given[i + 1 :]:
                if same_file(a, b):
                    raise UserError(
                        f"{flag_a} and {flag_b} are the same file ({a}); give two file names"
                    )

    def open(self, studio: Any) -> None:

        self._open(studio)

    def _open(self, studio: Any) -> None:
        from capture.frames import KINECT_V2_DEPTH, SensorInfo
        from capture.recording.format import FUSED_SENSOR_ID
        from capture.recording.writer import RecordingWriter

        meta = {"kind": "network", "studio": str(self.args.studio), "command": shlex.join(sys.argv)}
        meta["reference_sensor"] = studio.studio.layout.reference_sensor
        if self.args.record and self.record is None:
            self.record = RecordingWriter(
                self.args.record,
                studio.sensors(),
                metadata=meta,
                overwrite=self.args.overwrite,
                viewer_poses=self.sensor_poses,
            )
        if self.args.fused and self.fused is None:
            self.fused = RecordingWriter(
                self.args.fused,
                [SensorInfo(FUSED_SENSOR_ID, KINECT_V2_DEPTH)],
                metadata={**meta, "kind": "fused", "reference_sensor": FUSED_SENSOR_ID},
                overwrite=self.args.overwrite,
                skeletons_only=True,
            )

    def write_fused(self, result: Any) -> None:
        from capture.recording.format import FUSED_SENSOR_ID

        if self.fused is not None:
            self.fused.write(
                fused_skeleton_frame(
                    FUSED_SENSOR_ID, self.fused_count, result.time_ns, result.fused
                )
            )
        self.fused_count += 1

    def close(self) -> None:
        for w in (self.record, self.fused):
            if w is not None:
                w.close()


class _Serving:
    """What the serve loop does with each batch: record, fuse, view, report."""

    def __init__(
        self,
        studio: Any,
        outputs: _Outputs,
        fusion: Any,
        view: Any,
        backgrounds_wanted: bool = False,
        points: bool = False,
    ) -> None:
        self.studio, self.outputs, self.fusion, self.view = studio, outputs, fusion, view
        self.seen_events = 0
        self.counts: dict[str, int] = {}
        self.backgrounds_wanted, self.points = backgrounds_wanted, points
        self.backgrounds: set[str] = set()  # the nodes whose empty-room frame came

    def report(self) -> None:
        events = self.studio.events()
        for t_s, text in events[self.seen_events :]:
            print(f"[{t_s:7.2f} s] {text}", flush=True)
            if self.view is not None:
                self.view.log_event(text)
        self.seen_events = len(events)

    def _background_received(self, sensor_id: str) -> None:
        """That node's empty-room frame is in: no more depth from it."""
        if sensor_id not in self.backgrounds:
            self.backgrounds.add(sensor_id)
            self.studio.request_streams(depth=False, points=self.points, sensor_ids=[sensor_id])

    def handle(self, batch: list[Any]) -> None:
        from capture.frames import DepthFrame, SkeletonFrame
        from capture.net.wire import PointCloudFrame

        if self.studio.started:
            self.outputs.open(self.studio)
        if self.fusion is not None:
            self._follow_the_cable()
        for item in batch:
            frame = item.frame
            if isinstance(frame, PointCloudFrame):
                if self.view is not None:
                    self.view.log_points_from(frame)
                continue
            if isinstance(frame, DepthFrame) and self.backgrounds_wanted:
                if not frame.is_background:
                    continue  # only the empty-room frame was asked for
                self._background_received(frame.sensor_id)
            if self.outputs.record is not None:
                self.outputs.record.write(frame)
            if not isinstance(frame, SkeletonFrame):
                continue
            self.counts[frame.sensor_id] = self.counts.get(frame.sensor_id, 0) + 1
            for result in [] if self.fusion is None else self.fusion.push(frame):
                self.outputs.write_fused(result)
                if self.view is not None:
                    self.view.log_result(result, self.outputs.fused_count - 1)

    def _follow_the_cable(self) -> None:
        """Pair the cable-synced sensors' frames by capture once their hellos say so."""
        group = [s for s in self.studio.cable_group() if s in self.fusion.sensor_ids]
        if not self.fusion.capture.set_cable_synced(group if len(group) > 1 else ()):
            return
        if len(group) > 1:
            print(
                f"sync: {', '.join(group)} on the sync cable (master {group[0]}): their frames "
                "are paired at the master's captures, not interpolated",
                flush=True,
            )
        else:
            print("sync: no sync cable in use; every sensor is interpolated", flush=True)


def run_serve(args: argparse.Namespace) -> int:
    if args.backgrounds and not args.record:
        raise UserError("--backgrounds records the nodes' empty-room frames: give --record")
    _setup_logging(False)
    outputs = _Outputs(args)
    stop = threading.Event()
    _stop_on_signals(stop)
    studio = open_studio(args.studio, args.bind, args.wait_for_nodes)
    view = None
    fusion, calibration_path = None, None
    try:
        fusion, calibration_path = _fusion_for(studio, args.calibration, args.method)
        if fusion is not None:
            cal = fusion.calibration
            outputs.sensor_poses = {s: cal.world_from_sensor(s) for s in cal.sensor_ids}
        view = open_view_for(args, studio, fusion)
        serving = _Serving(studio, outputs, fusion, view, args.backgrounds, args.points)
        print(f"listening on {studio.endpoint}", flush=True)
        if fusion is None:
            print("no calibration: recording and reporting only, no fusion", flush=True)
        if args.backgrounds:
            # Depth at the lowest rate until each node's empty-room frame, which comes first.
            studio.request_streams(depth=True, points=args.points, depth_fps=1.0)
        elif args.points:
            studio.request_streams(depth=False, points=True)
        start = time.monotonic()
        while not stop.is_set():
            done = args.exit_when_done and studio.started
            done = done and all(n.state == "left" for n in studio.status().nodes)
            if done or (args.seconds is not None and time.monotonic() - start >= args.seconds):
                break
            serving.handle(studio.poll_received(0.05))
            serving.report()
        serving.handle(studio.poll_received(0.0))  # what came in with the last goodbyes
        serving.report()
    finally:
        outputs.close()
        studio.close()
        if view is not None:
            view.close()
    if fusion is not None and calibration_path is not None:
        # What the fusion learned of the sensors' errors, for the next session.
        from trainer.session.setup import StudioCalibration, keep_learned_errors

        keep_learned_errors(
            StudioCalibration(fusion.calibration, calibration_path, False),
            fusion.capture.learned_errors(),
            lambda text: print(text, file=sys.stderr),
        )
    status = studio.status()
    print(status.to_text())
    received = sum(serving.counts.values())
    print(f"received {received} skeleton frames; fused {outputs.fused_count} instants")
    if all(n.state == "waiting" for n in status.nodes):
        print(
            f"no node ever connected to {studio.endpoint}; start the nodes with "
            f"'dojo node --driver ... --server tcp://HOST:PORT'",
            file=sys.stderr,
        )
        return 1
    return 0


def open_view_for(args: argparse.Namespace, studio: Any, fusion: Any) -> Any:
    """A :class:`~capture.view.StudioView` for ``--view`` / ``--view-save``, or ``None``."""
    if not (args.view or args.view_save):
        return None
    from capture.recording.paths import make_parent_folders
    from capture.view import open_studio_view

    if args.view_save:
        make_parent_folders(Path(args.view_save))
    return open_studio_view(
        studio.studio.layout,
        None if fusion is None else fusion.calibration,
        save_path=args.view_save,
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="dojo")
    sub = parser.add_subparsers(dest="command", required=True)
    add_node_command(sub)
    return call_command(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())


BENCH_SIM_SECONDS = 20.0  # each simulated node loops a 20 s take (T-pose first)


BENCH_RING_SECONDS = 12.0


BENCH_STEPS = "8,16,24,32,48,64"


def add_bench_network(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from trainer.bench.writer import add_bench_parser

    bench = add_bench_parser(
        sub,
        "network",
        "the studio network on loopback: send-to-fused delay, server CPU, most nodes at 30 fps",
        run_bench_network,
    )
    bench.set_defaults(repeats=3)
    bench.add_argument(
        "--seconds", type=positive_float, default=10.0, help="measured seconds per run"
    )
    bench.add_argument(
        "--warmup", type=non_negative_float, default=3.0, help="seconds before measuring"
    )
    bench.add_argument(
        "--steps",
        type=node_counts,
        default=BENCH_STEPS,
        help=f"node counts to try for the most sustained ({BENCH_STEPS})",
    )


def node_counts(text: str) -> list[int]:
    """``--steps``: comma-separated node counts, each 1 or more: ``8,16,24``."""
    parts = [p.strip() for p in text.split(",")]
    if not all(parts):
        raise argparse.ArgumentTypeError(f"expected node counts like 8,16,24, got {text!r}")
    return [positive_int(p) for p in parts]


def _node_argv(*args: str) -> list[str]:
    return [sys.executable, "-m", "trainer.commands.node", "node", *args]


def bench_eight(seconds: float, warmup: float) -> Any:
    """Eight ``sim:K`` node processes of the eight-sensor studio against the server."""
    from capture.layout import load_layout
    from capture.net.bench import loopback_studio, run_load, true_calibration
    from capture.sim.studio import SimulatedStudio, SimulationConfig
    from trainer.motion_input import load_motion
    from trainer.paths import DEMO_CLIP, DEMO_CLIP_FPS

    layout = load_layout("eight")
    config = SimulationConfig(
        seconds=BENCH_SIM_SECONDS, seed=0, placement_seed=0, tpose_seconds=2.0
    )
    truth = SimulatedStudio(load_motion(DEMO_CLIP, DEMO_CLIP_FPS), layout, config)
    calibration = true_calibration(layout.reference_sensor, truth.true_world_from_sensor)
    common = ["--layout", "eight", "--loop", "--seconds", f"{BENCH_SIM_SECONDS:g}", "--tpose", "2"]
    nodes = [_node_argv("--driver", f"sim:{k}", *common) for k in range(len(layout.sensors))]
    return run_load(loopback_studio(layout), calibration, nodes, warmup, seconds)


def bench_ring(count: int, seconds: float, warmup: float, folder: Path) -> Any:
    """``count`` replay node processes of a simulated ring of sensors."""
    from capture.net.bench import loopback_studio, ring_layout, run_load, true_calibration
    from capture.recording.writer import RecordingWriter
    from capture.sim.studio import SimulatedStudio, SimulationConfig
    from trainer.motion_input import load_motion
    from trainer.paths import DEMO_CLIP, DEMO_CLIP_FPS

    layout = ring_layout(count)
    config = SimulationConfig(
        seconds=BENCH_RING_SECONDS, seed=0, placement_seed=0, tpose_seconds=2.0
    )
    sim = SimulatedStudio(load_motion(DEMO_CLIP, DEMO_CLIP_FPS), layout, config)
    path = folder / f"ring{count}.mcap"
    with RecordingWriter(path, sim.sensors(), overwrite=True) as writer:
        for frame in sim.frames(kinds=("skeleton",)):
            writer.write(frame)
    calibration = true_calibration(layout.reference_sensor, sim.true_world_from_sensor)
    nodes = [
        _node_argv("--driver", f"replay:{path}", "--id", s, "--loop") for s in layout.sensor_ids
    ]
    return run_load(loopback_studio(layout), calibration, nodes, warmup, seconds)


def network_text(eight: list[Any], ring: list[Any], seconds: float) -> str:
    import statistics

    from capture.net.bench import DELAY_TARGET_P99_MS, SUSTAINED_P99_MS

    def med(values: list[float]) -> float:
        return statistics.median(values)

    best = max((r.nodes for r in ring if r.sustained), default=0)
    lines = [
        f"8 nodes at 30 fps (8 'dojo node --driver sim:K' processes, {seconds:g} s measured, "
        f"median of {len(eight)} runs), robust fusion:",
        f"  send -> fused delay: median {med([r.delay_median_ms for r in eight]):.2f} ms, 99th "
        f"percentile {med([r.delay_p99_ms for r in eight]):.2f} ms (target <= "
        f"{DELAY_TARGET_P99_MS:g} ms; runs: "
        + ", ".join(f"{r.delay_p99_ms:.1f}" for r in eight)
        + " ms)",
        f"    of which the network (send to the server's receipt): median "
        f"{med([r.network_median_ms for r in eight]):.2f} ms, 99th percentile "
        f"{med([r.network_p99_ms for r in eight]):.2f} ms; the rest is sync and fusion",
        f"  server CPU: {med([r.cpu_share for r in eight]):.0%} of one core (its thread, sync "
        f"and fusion; {os.cpu_count()} cores shared with the nodes)",
        f"  frames received: {sum(r.frames_received for r in eight)} of "
        f"{sum(r.frames_sent for r in eight)} sent; fused "
        f"{med([r.fused_hz for r in eight]):.1f} instants/s",
        f"largest number of nodes sustained at 30 fps: {best} (target >= 16)",
        f"  {'nodes':>6s}{'fused/s':>9s}{'median':>9s}{'p99':>9s}{'CPU':>7s}{'received':>10s}"
        "  verdict",
    ]
    for r in ring:
        verdict = "sustained" if r.sustained else f"behind: {r.why_not()}"
        lines.append(
            f"  {r.nodes:6d}{r.fused_hz:9.1f}{r.delay_median_ms:7.2f}ms{r.delay_p99_ms:7.2f}ms"
            f"{r.cpu_share:7.0%}{r.received_share:10.1%}  {verdict}"
        )
    lines.append(
        "  (replay node processes of a simulated ring; sustained: fused >= 95% of 30/s, >= 97% "
        f"of frames received, no growing delay, delay p99 <= {SUSTAINED_P99_MS:.0f} ms)"
    )
    return "\n".join(lines)


def run_bench_network(args: argparse.Namespace) -> int:
    import tempfile

    from trainer.bench.writer import write_bench_section

    steps: list[int] = args.steps
    print(
        f"benchmarking the studio network: 8 simulated nodes for {args.seconds:g} s ...",
        file=sys.stderr,
    )
    eight = [bench_eight(args.seconds, args.warmup) for _ in range(max(1, args.repeats))]
    ring = []
    with tempfile.TemporaryDirectory() as tmp:
        for count in steps:
            print(f"  {count} nodes ...", file=sys.stderr)
            result = bench_ring(count, args.seconds, args.warmup, Path(tmp))
            ring.append(result)
            if not result.sustained:
                break
    text = network_text(eight, ring, args.seconds)
    print(text)
    if not args.no_doc:
        write_bench_section(Path(args.doc), "network", "Studio network", text)
    return 0
