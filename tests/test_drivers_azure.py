"""The Azure Kinect driver against a fake K4A + body tracking library compiled here
(``tests/fake_sdk/fake_k4a.c``): the documented struct layouts, the call order, the frames
and the error paths, through the real ctypes binding."""

from __future__ import annotations

import ctypes
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from device_helpers import joints_land_on_the_body, read_for

from capture.drivers import k4a_binding as k4a
from capture.drivers.azure import AzureKinectDriver
from capture.drivers.base import DriverError, Wanted
from capture.frames import DepthFrame, SkeletonFrame
from capture.skeleton import INFERRED, NOT_TRACKED, TRACKED
from capture.skeleton import Joint as J


@pytest.fixture
def fake(fake_k4a_library: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[ctypes.CDLL]:
    """The fake library, reset, with both SDK paths pointing at it."""
    monkeypatch.setenv(k4a.K4A_LIBRARY_ENV, str(fake_k4a_library))
    monkeypatch.setenv(k4a.K4ABT_LIBRARY_ENV, str(fake_k4a_library))
    for name in ("FAKE_K4A_DEVICES", "FAKE_K4A_SYNC_IN", "FAKE_K4A_SYNC_OUT", "FAKE_K4ABT_FAIL"):
        monkeypatch.delenv(name, raising=False)
    lib = ctypes.CDLL(str(fake_k4a_library))
    lib.fake_calls.restype = ctypes.c_char_p
    lib.fake_tracker_fx.restype = ctypes.c_float
    lib.fake_reset()
    yield lib


def calls(lib: ctypes.CDLL) -> list[str]:
    return bytes(lib.fake_calls()).decode().split()


def test_open_reads_the_factory_calibration_and_starts_the_tracker(fake: ctypes.CDLL) -> None:
    driver = AzureKinectDriver("front", processing_mode="cpu")
    info = driver.open()
    try:
        # The fake's 640x576 calibration (fx 504.25, cx 321.75, cy 330.25), cropped to
        # 512x424: the principal point moves by (64, 76).
        k = info.intrinsics
        assert (k.fx, k.fy, k.cx, k.cy, k.width, k.height) == (
            504.25,
            504.5,
            257.75,
            254.25,
            512,
            424,
        )
        assert (k.min_range_m, k.max_range_m) == (0.5, 3.86)
        assert info.tracks_bodies and info.sync_role == "standalone"
        assert driver.serial == "000123456789"
        config = (ctypes.c_int * 6)()
        fake.fake_last_config(config)
        assert list(config) == [2, 2, 0, 0, 0, 0]  # NFOV unbinned, 30 fps, no colour, standalone
        tracker = (ctypes.c_int * 4)()
        fake.fake_tracker_config(tracker)
        assert list(tracker) == [0, 1, 0, 1]  # default orientation, CPU, GPU 0, no model path
        assert fake.fake_tracker_fx() == pytest.approx(504.25)  # the calibration, by pointer
    finally:
        driver.close()
    assert calls(fake) == [
        "get_installed_count", "open", "get_serialnum", "get_calibration", "start_cameras",
        "tracker_create", "tracker_shutdown", "tracker_destroy", "stop_cameras", "close",
    ]  # fmt: skip
    assert fake.fake_live_handles() == 0


def test_body_frames_in_our_joints_states_axes_and_device_time(fake: ctypes.CDLL) -> None:
    driver = AzureKinectDriver("front")
    driver.open()
    try:
        frames = read_for(driver, 0.4, Wanted())
    finally:
        driver.close()
    skeletons = [f for f in frames if isinstance(f, SkeletonFrame)]
    assert len(skeletons) >= 8 and all(isinstance(f, SkeletonFrame) for f in frames)
    assert [f.frame_index for f in skeletons] == list(range(len(skeletons)))
    # Device time: the fake's clock starts at 1 s and captures every 33,333 us.
    assert [f.device_time_ns for f in skeletons[:3]] == [
        1_000_000_000,
        1_033_333_000,
        1_066_666_000,
    ]
    first, later = skeletons[0], skeletons[5]
    assert first.body_tracked and first.sensor_id == "front"
    p = first.joints_in_sensor
    # The fake's body, 2 m ahead, in mm with x right and y down; ours: m, x left, y up.
    assert p[J.SpineBase] == pytest.approx([0.0, 0.0, 2.0])
    assert p[J.Head] == pytest.approx([0.0, 0.7, 2.0])
    assert p[J.SpineShoulder] == pytest.approx([0.0, 0.35, 2.0])  # from SPINE_CHEST
    assert p[J.Neck] == pytest.approx([0.0, 0.5, 2.0])
    assert p[J.ShoulderLeft] == pytest.approx([0.18, 0.45, 2.0])  # the body's left: our +x
    assert p[J.ThumbRight] == pytest.approx([-0.18, -0.12, 2.0])
    assert p[J.FootLeft] == pytest.approx([0.1, -0.93, 1.88])
    # It moves 1 mm to the camera's right per frame: 5 mm toward our -x by frame 5.
    assert later.joints_in_sensor[J.SpineBase, 0] == pytest.approx(-0.005)
    # Confidence: MEDIUM tracked, LOW (the left hand) inferred, NONE (the right foot) unseen.
    assert first.tracking[J.HandLeft] == INFERRED and first.tracking[J.Head] == TRACKED
    assert first.tracking[J.FootRight] == NOT_TRACKED
    assert np.isnan(p[J.FootRight]).all() and np.isfinite(np.delete(p, J.FootRight, 0)).all()
    assert fake.fake_live_handles() == 0  # every capture, image and body frame released


def test_of_two_bodies_the_one_on_the_axis_is_followed(
    fake: ctypes.CDLL, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("FAKE_K4ABT_BODIES", "2")  # the second a metre to the side, nearer
    driver = AzureKinectDriver("front")
    driver.open()
    try:
        skeletons = [f for f in read_for(driver, 0.2, Wanted()) if isinstance(f, SkeletonFrame)]
    finally:
        driver.close()
    assert skeletons and all(abs(f.joints_in_sensor[J.SpineBase, 0]) < 0.1 for f in skeletons)


def test_depth_frames_when_asked_background_first(fake: ctypes.CDLL) -> None:
    driver = AzureKinectDriver("front")
    driver.open()
    try:
        frames = read_for(driver, 0.5, Wanted(depth=True, depth_fps=15.0))
    finally:
        driver.close()
    depth = [f for f in frames if isinstance(f, DepthFrame)]
    assert len(depth) >= 3
    assert depth[0].is_background and depth[0].frame_index == -1
    assert not any(d.is_background for d in depth[1:])
    image = depth[1].depth_mm
    assert image.shape == (424, 512) and image.dtype == np.uint16
    # The fake's wall at 3 m with a 2 m box round the image centre (320, 288 of 640x576),
    # which the crop puts at (256, 212).
    assert image[212, 256] == 2000 and image[212, 256 + 45] == 3000 and image[5, 5] == 3000
    skeletons = [f for f in frames if isinstance(f, SkeletonFrame)]
    assert len(skeletons) > len(depth)  # skeletons at 30 fps, depth at 15
    assert fake.fake_live_handles() == 0


def test_a_subordinate_needs_its_cable_and_its_delay_reaches_the_device(
    fake: ctypes.CDLL, monkeypatch: pytest.MonkeyPatch
) -> None:
    with pytest.raises(DriverError, match=r"--sync subordinate needs a cable in the sync in jack"):
        AzureKinectDriver("side", sync_role="subordinate", sync_delay_us=160).open()
    assert "start_cameras" not in calls(fake) and calls(fake)[-1] == "close"
    fake.fake_reset()
    monkeypatch.setenv("FAKE_K4A_SYNC_IN", "1")
    driver = AzureKinectDriver("side", sync_role="subordinate", sync_delay_us=160)
    info = driver.open()
    driver.close()
    config = (ctypes.c_int * 6)()
    fake.fake_last_config(config)
    assert (config[3], config[4]) == (2, 160)
    assert (info.sync_role, info.sync_delay_us) == ("subordinate", 160)
    with pytest.raises(DriverError, match="a sync delay is for a subordinate"):
        AzureKinectDriver("front", sync_role="master", sync_delay_us=160)


def test_errors_name_what_is_wrong(fake: ctypes.CDLL, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FAKE_K4A_DEVICES", "0")
    with pytest.raises(DriverError, match=r"no Azure Kinect device 0: 0 attached"):
        AzureKinectDriver("front").open()
    monkeypatch.setenv("FAKE_K4A_DEVICES", "1")
    with pytest.raises(DriverError, match=r"no Azure Kinect device 3: 1 attached"):
        AzureKinectDriver("front", device_index=3).open()
    fake.fake_reset()
    monkeypatch.setenv("FAKE_K4ABT_FAIL", "1")
    with pytest.raises(
        DriverError, match=r"body tracker would not start in gpu mode.*--processing"
    ):
        AzureKinectDriver("front").open()
    assert calls(fake)[-3:] == ["tracker_create", "stop_cameras", "close"]  # nothing left open


def test_a_missing_or_foreign_library_says_what_to_install(
    fake: ctypes.CDLL, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv(k4a.K4A_LIBRARY_ENV, str(tmp_path / "nowhere.so"))
    with pytest.raises(DriverError, match=r"the k4a library was not found \(tried .*nowhere.so"):
        AzureKinectDriver("front").open()
    libc = ctypes.util.find_library("c")
    assert libc is not None
    monkeypatch.setenv(k4a.K4A_LIBRARY_ENV, libc)
    with pytest.raises(DriverError, match=r"has no k4a_device_get_installed_count\(\)"):
        AzureKinectDriver("front").open()


def test_a_tracker_that_falls_behind_drops_captures_not_the_node(
    fake: ctypes.CDLL, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("FAKE_K4ABT_QUEUE", "0")  # the tracker never has room
    driver = AzureKinectDriver("front")
    driver.open()
    try:
        frames = read_for(driver, 0.2, Wanted())
    finally:
        driver.close()
    assert frames == [] and driver.captures_dropped >= 3
    assert fake.fake_live_handles() == 0


def test_a_node_process_on_the_azure_driver_feeds_the_studio_and_a_depth_only_node_is_named(
    fake_k4a_library: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import os
    import sys

    import zmq

    from capture.frames import SensorInfo
    from capture.layout import load_layout
    from capture.net.server import NetworkStudio
    from capture.net.studio_file import NodeEntry, ServerConfig, StudioFile
    from capture.net.wire import Heartbeat, Hello, encode_message

    layout = load_layout("eight")
    studio_file = StudioFile(
        layout.name,
        layout,
        ServerConfig("tcp://127.0.0.1:0"),
        (NodeEntry("front"), NodeEntry("side")),
    )
    env = {**os.environ, k4a.K4A_LIBRARY_ENV: str(fake_k4a_library)}
    env[k4a.K4ABT_LIBRARY_ENV] = str(fake_k4a_library)
    context: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    with NetworkStudio(studio_file) as studio:
        node = subprocess.Popen(
            [sys.executable, "-m", "trainer.commands.node", "node", "--driver", "azure",
             "--id", "front", "--server", studio.endpoint, "--duration", "3"],
            cwd=Path(__file__).resolve().parents[1], env=env, text=True,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        )  # fmt: skip
        side = context.socket(zmq.DEALER)
        side.linger = 0
        side.connect(studio.endpoint)
        depth_only = SensorInfo("side", layout.intrinsics, tracks_bodies=False)
        side.send(encode_message("side", time.monotonic_ns(), 1, Hello(5, "orbbec", depth_only)))
        received = []
        end = time.monotonic() + 8
        while time.monotonic() < end and len(received) < 30:
            received += [r.frame for r in studio.poll_received(0.05)]
            side.send(encode_message("side", time.monotonic_ns(), 2, Heartbeat(0, 0, 0, 0)))
        status = studio.status()  # while the depth-only node is still fresh
        events = [text for _, text in studio.events()]
        _, err = node.communicate(timeout=20)
    context.destroy(linger=0)
    assert node.returncode == 0, err
    skeletons = [f for f in received if isinstance(f, SkeletonFrame) and f.sensor_id == "front"]
    assert len(skeletons) >= 30 and all(f.body_tracked for f in skeletons)
    assert skeletons[0].joints_in_sensor[J.Head] == pytest.approx([0.0, 0.7, 2.0], abs=0.05)
    assert "(driver azure)" in " ".join(events)
    assert any("'side': its driver (orbbec) has no body tracker" in e for e in events)
    assert status.without_skeletons == ("side",)
    assert "no body tracker: side (driver orbbec) sends no skeletons" in status.to_text()


def test_the_server_finds_the_sensors_on_one_sync_cable() -> None:
    import zmq

    from capture.frames import SensorInfo
    from capture.layout import load_layout
    from capture.net.server import NetworkStudio
    from capture.net.studio_file import NodeEntry, ServerConfig, StudioFile
    from capture.net.wire import Hello, encode_message

    layout = load_layout("four")
    nodes = ("front", "left", "right")
    studio_file = StudioFile(
        layout.name, layout, ServerConfig("tcp://127.0.0.1:0"), tuple(NodeEntry(n) for n in nodes)
    )
    context: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    roles = {"front": ("master", 0), "left": ("subordinate", 160), "right": ("standalone", 0)}
    try:
        with NetworkStudio(studio_file) as studio:
            sockets = []  # kept open: a socket collected before it sends says nothing
            for k, (node, (role, delay)) in enumerate(roles.items()):
                sock = context.socket(zmq.DEALER)
                sockets.append(sock)
                sock.linger = 0
                sock.connect(studio.endpoint)
                info = SensorInfo(node, layout.intrinsics, sync_role=role, sync_delay_us=delay)
                sock.send(encode_message(node, time.monotonic_ns(), 1, Hello(k + 1, "azure", info)))
            end = time.monotonic() + 5
            while time.monotonic() < end and len(studio.status().alive) < 3:
                studio.poll_received(0.05)
            assert studio.cable_group() == ("front", "left")
            events = " ".join(text for _, text in studio.events())
            assert "(driver azure, sync master)" in events and "sync subordinate" in events
    finally:
        context.destroy(linger=0)


@pytest.mark.hardware
def test_a_real_azure_kinect_joints_land_on_the_body_in_depth(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    for env in (k4a.K4A_LIBRARY_ENV, k4a.K4ABT_LIBRARY_ENV):
        monkeypatch.delenv(env, raising=False)  # the installed SDKs, not a fake
    joints_land_on_the_body(AzureKinectDriver("front"), "Azure Kinect with body tracking")
