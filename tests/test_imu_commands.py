"""``dojo imu ...``, ``parse_imu_spec`` and the live ``FootImus`` of a session."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import serial
from imu_helpers import simulated_take

from capture.clip import MotionClip
from capture.imu.protocol import DeviceInfo, ImuSample, encode_info, encode_sample
from trainer.cli import main
from trainer.errors import UserError
from trainer.session.imus import FootImus, parse_imu_spec

ROOT = Path(__file__).resolve().parents[1]
needs_pty = pytest.mark.skipif(sys.platform == "win32", reason="pseudo-terminals are POSIX")


@pytest.fixture(scope="module")
def take(precog_kicks: MotionClip) -> dict[str, Any]:
    return simulated_take(precog_kicks)


def test_parse_imu_spec() -> None:
    assert parse_imu_spec("left=/dev/ttyACM0,right=/dev/ttyACM1") == {
        "left": "/dev/ttyACM0",
        "right": "/dev/ttyACM1",
    }
    assert parse_imu_spec(" Right = COM4 ") == {"right": "COM4"}
    assert parse_imu_spec("left=socket://10.0.0.5:7000") == {"left": "socket://10.0.0.5:7000"}
    for bad, match in (
        ("left", "SIDE=PORT"),
        ("middle=/dev/x", "SIDE=PORT"),
        ("left=", "SIDE=PORT"),
        ("left=a,left=b", "twice"),
        ("left=a,right=a", "same port"),
        ("", "at least one"),
    ):
        with pytest.raises(UserError, match=match):
            parse_imu_spec(bad)


def test_imu_list_runs(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["imu", "list"]) == 0
    assert capsys.readouterr().out.strip()
    assert main(["imu", "list", "--json"]) == 0
    ports = json.loads(capsys.readouterr().out)
    assert isinstance(ports, list) and all(
        set(p) == {"device", "description", "note"} for p in ports
    )


@needs_pty
def test_monitor_reads_a_pty(capsys: pytest.CaptureFixture[str]) -> None:
    from capture.imu.pty import PtyDevice

    info = DeviceInfo(rate_hz=200, name="bench")
    with PtyDevice() as device:
        stop = threading.Event()

        def feed() -> None:
            i = 0
            while not stop.is_set():
                if i % 40 == 0:  # the firmware repeats its info frame
                    device.write(encode_info(info))
                s = ImuSample(i % 65536, 1000 + 5000 * i, (0.0, 0.02, 0.99), (1.0, -2.0, 0.5))
                device.write(encode_sample(s, info))
                i += 1
                time.sleep(0.005)

        writer = threading.Thread(target=feed, daemon=True)
        writer.start()
        try:
            code = main(
                ["imu", "monitor", str(device.path), "--seconds", "1.2", "--interval", "0.5"]
            )
        finally:
            stop.set()
            writer.join()
    out = capsys.readouterr().out
    assert code == 0
    assert "connected" in out and "Hz" in out and "gyro dps" in out
    assert "device bench at 200 Hz" in out
    frames = int(out.strip().splitlines()[-1].split(": ")[1].split()[0])
    assert frames > 50


@needs_pty
def test_simulate_and_monitor_as_processes(tmp_path: Path) -> None:
    link = tmp_path / "imu-left"
    dojo = [sys.executable, "-m", "trainer.cli", "imu"]
    sim = subprocess.Popen(
        [*dojo, "simulate", "--motion", str(ROOT / "assets/clips/Seq3_1.csv"), "--speed", "4",
         "--link", str(link)],
        cwd=ROOT, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert sim.stdout is not None
        first = sim.stdout.readline()
        assert str(link) in first and "simulated left foot IMU" in first
        mon = subprocess.run(
            [*dojo, "monitor", str(link), "--seconds", "4", "--no-config"],
            cwd=ROOT, capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    finally:
        sim.kill()
        sim.wait()
    assert mon.returncode == 0, mon.stderr
    last = mon.stdout.strip().splitlines()[-1]
    assert "device sim-left at 200 Hz" in last
    # Samples crossed between the processes (4 s at 4x real time is ~3,200 on a quiet
    # machine; a loaded one delivers fewer, and speed is the benchmarks' job, not a test's).
    assert int(last.split(": ")[1].split()[0]) > 50


def test_monitor_names_a_bad_url(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["imu", "monitor", "nosuch://x", "--seconds", "0.1"]) == 1
    assert "nosuch://" in capsys.readouterr().err


def test_foot_imus_correct_a_session(take: dict[str, Any]) -> None:
    """The live object on loop:// ports: the session's IMU bytes arrive as they would, the
    fused frames are added, and the kicks' feet come back corrected."""
    ports: dict[str, Any] = {}

    def opener(url: str, **_: Any) -> Any:
        ports[url] = serial.serial_for_url("loop://", timeout=0)
        return ports[url]

    clock = {"ns": 0}
    imus = FootImus(
        {"left": "left-port", "right": "right-port"},
        take["reference"],
        opener=opener,
        clock_ns=lambda: clock["ns"],
        window_s=4.5,
    )
    imus.pump()  # opens both
    assert set(ports) == {"left-port", "right-port"}
    chunks = sorted(
        (t, side, data) for side, stream in take["streams"].items() for t, data in stream
    )
    batch: dict[str, bytes] = {"left-port": b"", "right-port": b""}
    due = chunks[0][0] + 0.01
    for t, side, data in chunks:
        if t > due:  # deliver what came in during the last 10 ms, as a USB read would
            for url, b in batch.items():
                if b:
                    ports[url].write(b)
            clock["ns"] = round(due * 1e9)
            imus.pump()
            batch = dict.fromkeys(batch, b"")
            due = t + 0.01
        batch[f"{side}-port"] += data
    times, fused, sensors = take["times"], take["fused"], take["sensors"]
    first = times < 4.6  # the T-pose, the punch and the first kick
    for i in np.flatnonzero(first):
        imus.add_frame(times[i], fused[i], sensors.joints[i], sensors.tracking[i])
    assert imus.update() is not None, imus.last_error  # learns the straps from the T-pose
    for i in np.flatnonzero(~first):
        imus.add_frame(times[i], fused[i], sensors.joints[i], sensors.tracking[i])
    live = imus.update()  # a window that no longer holds the T-pose
    assert live is not None, imus.last_error
    assert live.times_s[0] > times[0] + 1.0
    status = imus.status()
    assert all(s.connected and s.frames > 1000 for s in status.values())
    kicks = imus.kicks()
    assert [k.side for k in kicks] == ["left", "left"]
    changed = [
        i for i in range(times.size) if not np.allclose(imus.correct(times[i], fused[i]), fused[i])
    ]
    in_window = {round(t, 6): bool(a) for t, a in zip(live.times_s, live.active, strict=True)}
    assert changed and all(in_window[round(times[i], 6)] for i in changed)
    peak = int(np.argmin(np.abs(times - kicks[1].peak_s)))
    assert peak in changed
    imus.stop()
