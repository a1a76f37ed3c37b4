"""``dojo doctor`` on this machine: with no SDK it names what to install and exits 1; with
the fake Azure Kinect and Kinect v2 SDKs (compiled here) it finds them, captures from each
device and exits 0."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from capture.drivers.k4a_binding import K4A_LIBRARY_ENV, K4ABT_LIBRARY_ENV
from capture.drivers.kinect20_binding import KINECT20_LIBRARY_ENV
from trainer.cli import main


def without_sdks(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    for env in (K4A_LIBRARY_ENV, K4ABT_LIBRARY_ENV, KINECT20_LIBRARY_ENV):
        monkeypatch.setenv(env, str(tmp_path / "absent.so"))


def test_without_any_sdk_it_says_what_to_install_and_that_no_session_can_run(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    without_sdks(monkeypatch, tmp_path)
    assert main(["doctor"]) == 1
    out = capsys.readouterr().out
    assert "azure    cannot load: the k4a library was not found" in out
    assert "install: apt install libk4a1.4 libk4abt1.1" in out
    assert "kinect2  cannot load" in out and "orbbec   cannot load" in out
    assert out.rstrip().endswith("a node on this PC could not run a session")


def test_with_the_fake_sdks_it_captures_from_each_device(
    monkeypatch: pytest.MonkeyPatch,
    fake_k4a_library: Path,
    fake_kinect20_library: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setenv(K4A_LIBRARY_ENV, str(fake_k4a_library))
    monkeypatch.setenv(K4ABT_LIBRARY_ENV, str(fake_k4a_library))
    monkeypatch.setenv(KINECT20_LIBRARY_ENV, str(fake_kinect20_library))
    monkeypatch.setenv("FAKE_K4A_DEVICES", "1")
    assert main(["doctor", "--seconds", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    loads = {d["driver"]: d["loads"] for d in report["drivers"]}
    assert loads == {"azure": True, "kinect2": True, "orbbec": False}
    by_driver = {c["driver"]: c for c in report["captures"]}
    for name in ("azure", "kinect2"):
        c = by_driver[name]
        assert c["ok"] and 25 <= c["fps"] <= 35 and c["body_frames"] == c["skeleton_frames"] > 20
        assert c["depth_frames"] >= 2 and c["depth_valid_share"] == 1.0
    assert report["session_possible"]
    # A device that is there but will not start is a failed capture, named.
    monkeypatch.setenv("FAKE_K4ABT_FAIL", "1")
    monkeypatch.setenv(KINECT20_LIBRARY_ENV, "absent.so")
    assert main(["doctor", "--seconds", "0.5"]) == 1
    out = capsys.readouterr().out
    assert "azure device 0: the body tracker would not start" in out
