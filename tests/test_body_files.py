"""Real body-tracking files in: the Body Tracking SDK offline processor's JSON and a real
Kinect v2 CSV, each one sensor, into one studio recording and as a node's replay driver."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from capture.drivers.base import Wanted
from capture.frames import SkeletonFrame
from capture.k4abt_joints import K4ABT_JOINT_NAMES
from capture.recording.reader import Recording
from capture.skeleton import TRACKED
from capture.skeleton import Joint as J
from trainer.body_files import read_body_file
from trainer.cli import main

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
LABAN = SHARED / "kinect_v2_laban" / "Ges01_wavehand.csv"
# A person 2 m ahead of the camera in k4abt's axes (mm; x right, y down), joint by joint.
STANDING_MM = [
    [0, 0, 0], [0, -200, 0], [0, -350, 0], [0, -500, 0],
    [-40, -470, 0], [-180, -450, 0], [-200, -180, 0], [-210, 60, 0], [-215, 130, 0],
    [-220, 200, 0], [-180, 120, 0],
    [40, -470, 0], [180, -450, 0], [200, -180, 0], [210, 60, 0], [215, 130, 0], [220, 200, 0],
    [180, 120, 0],
    [-95, 20, 0], [-100, 450, 0], [-100, 880, 0], [-100, 930, -120],
    [95, 20, 0], [100, 450, 0], [100, 880, 0], [100, 930, -120],
    [0, -700, 0], [0, -680, -90], [-30, -710, -80], [-70, -700, 0], [30, -710, -80],
    [70, -700, 0],
]  # fmt: skip


def body(body_id: int, dx: float = 0.0, z: float = 2000.0) -> dict[str, Any]:
    return {
        "body_id": body_id,
        "joint_positions": [[x + dx, y, zz + z] for x, y, zz in STANDING_MM],
        "joint_orientations": [[1.0, 0.0, 0.0, 0.0]] * 32,
    }


def k4abt_json(frames: int = 60, start_us: int = 5_000_000, **extra: Any) -> dict[str, Any]:
    out: list[dict[str, Any]] = []
    for k in range(frames):
        bodies = [] if k == 10 else [body(1, dx=k)]
        if k >= 20:
            bodies.append(body(2, dx=900.0, z=1500.0))  # a second person walks in, off-axis
        out.append(
            {"frame_id": k, "timestamp_usec": start_us + 33_333 * k, "num_bodies": len(bodies),
             "bodies": bodies}
        )  # fmt: skip
    data = {"k4abt_sdk_version": "1.1.2", "source_file": "side.mkv",
            "joint_names": list(K4ABT_JOINT_NAMES), "bone_list": [], "frames": out}  # fmt: skip
    data.update(extra)
    return data


def write(path: Path, data: object) -> Path:
    path.write_text(json.dumps(data, indent=2))
    return path


def test_the_offline_processors_json_in_our_joints_axes_and_times(tmp_path: Path) -> None:
    f = read_body_file(write(tmp_path / "side.json", k4abt_json()))
    assert f.kind == "k4abt json" and f.info.sensor_id == "side"
    assert f.info.nominal_fps == pytest.approx(30.0, abs=0.01)
    frames = f.frames
    assert len(frames) == 60 and [fr.frame_index for fr in frames] == list(range(60))
    assert frames[1].device_time_ns - frames[0].device_time_ns == 33_333_000
    p = frames[0].joints_in_sensor
    assert p[J.Head] == pytest.approx([0.0, 0.7, 2.0])
    assert p[J.ShoulderLeft] == pytest.approx([0.18, 0.45, 2.0])  # the body's left: our +x
    assert p[J.SpineShoulder] == pytest.approx([0.0, 0.35, 2.0])
    assert (frames[0].tracking == TRACKED).all()  # the file has no confidence levels
    assert not frames[10].body_tracked and np.isnan(frames[10].joints_in_sensor).all()
    # Once a second, nearer person is in the picture, the one followed stays followed.
    assert all(abs(fr.joints_in_sensor[J.SpineBase, 2] - 2.0) < 1e-6 for fr in frames[20:])


def test_the_sdk_1_0_spelling_is_read(tmp_path: Path) -> None:
    names = list(K4ABT_JOINT_NAMES)
    names[1] = "SPINE_NAVAL"
    f = read_body_file(write(tmp_path / "old.json", k4abt_json(5, joint_names=names)))
    assert len(f.frames) == 5


BAD_JSON: list[tuple[str, object, str]] = [
    ("truncated", None, r"bad\.json, line \d+: not JSON"),
    ("no frames list", {"k4abt_sdk_version": "1.1", "frames": {}}, r"a 'frames' list"),
    ("31 joints", "drop_joint", r"bodies\[0\]\.joint_positions has 31 joints; expected 32"),
    ("a NaN joint", "nan_joint", r"joint_positions\[5\] \(SHOULDER_LEFT\) is \[nan"),
    ("time going back", "time_back", r"frames\[4\]\.timestamp_usec 5099999 does not follow"),
    ("other joint names", "names", r"joint_names are not the 32 of the Azure Kinect"),
]  # fmt: skip


@pytest.mark.parametrize(("case", "content", "message"), BAD_JSON, ids=[c[0] for c in BAD_JSON])
def test_a_bad_json_is_one_line_naming_the_file_and_the_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str, content: object, message: str
) -> None:
    path = tmp_path / "bad.json"
    data = k4abt_json(8)
    if content is None:
        path.write_text(json.dumps(data)[:500])
    elif content == "drop_joint":
        data["frames"][3]["bodies"][0]["joint_positions"].pop()
        write(path, data)
    elif content == "nan_joint":
        data["frames"][2]["bodies"][0]["joint_positions"][5] = [float("nan"), 0, 0]
        path.write_text(json.dumps(data))
    elif content == "time_back":
        data["frames"][4]["timestamp_usec"] = 5_099_999
        write(path, data)
    elif content == "names":
        data["joint_names"] = ["Pelvis"] * 32
        write(path, data)
    else:
        write(path, content)
    out = tmp_path / "rec.mcap"
    assert main(["studio", "import", str(path), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert "bad.json" in err
    assert re.search(message, err), err
    assert not out.exists()


def test_a_real_kinect_csv_and_a_json_make_one_studio_recording(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    side = write(tmp_path / "side.json", k4abt_json())
    out = tmp_path / "studio.mcap"
    code = main(["studio", "import", str(LABAN), str(side), "--id", "front", "--id", "side",
                 "--out", str(out)])  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    assert "front: 154 frames" in printed and "(kinect v2 csv)" in printed
    assert "clock unsynced: the files start together" in printed
    rec = Recording(out)
    assert rec.sensor_ids == ("front", "side")
    assert rec.metadata["clock"] == "unsynced" and rec.metadata["reference_sensor"] == "front"
    frames = [f for f in rec.frames(kinds={"skeleton"}) if isinstance(f, SkeletonFrame)]
    firsts = {
        sid: min(f.host_time_ns for f in frames if f.sensor_id == sid) for sid in rec.sensor_ids
    }
    assert firsts == {"front": 1_000_000_000, "side": 1_000_000_000}  # each from its start
    laban = [f for f in frames if f.sensor_id == "front"]
    assert laban[0].joints_in_sensor[J.Head, 2] > 1.5  # the real person, metres ahead
    assert main(["studio", "inspect", str(out)]) == 0
    assert "clock = unsynced" in capsys.readouterr().out
    # On a shared clock the files' own times are kept (less the earliest).
    shared = tmp_path / "shared.mcap"
    back = write(tmp_path / "back.json", k4abt_json(start_us=5_500_000))
    assert (
        main(["studio", "import", str(side), str(back), "--shared-clock", "--out", str(shared)])
        == 0
    )
    times = {
        f.sensor_id: f.host_time_ns
        for f in reversed(list(Recording(shared).frames(kinds={"skeleton"})))
        if isinstance(f, SkeletonFrame)
    }
    assert times == {"side": 1_000_000_000, "back": 1_500_000_000}
    # Nothing is overwritten unasked, and two files cannot be one sensor.
    assert main(["studio", "import", str(side), "--out", str(out)]) == 1
    assert main(["studio", "import", str(side), str(side), "--out", str(tmp_path / "x.mcap")]) == 1
    assert "same sensor id" in capsys.readouterr().err


def test_a_body_file_replays_as_a_nodes_sensor(tmp_path: Path) -> None:
    import argparse

    from trainer.commands.node import open_driver

    side = write(tmp_path / "side.json", k4abt_json(30))
    args = argparse.Namespace(driver=f"replay:{side}", id=None, loop=False)
    driver = open_driver(args)
    info = driver.open()
    assert info.sensor_id == "side"
    zero = 1_000_000_000
    driver.start(zero, zero)
    got = [f for t in range(0, 1_200_000_000, 10_000_000) for f in driver.read(zero + t, Wanted())]
    skeletons = [f for f in got if isinstance(f, SkeletonFrame)]
    assert len(skeletons) == 30 and skeletons[0].joints_in_sensor[J.Head] == pytest.approx(
        [0.0, 0.7, 2.0]
    )
    assert driver.finished


def _as_k4abt_json(frames: list[SkeletonFrame], start_us: int) -> dict[str, Any]:
    """A sensor's frames as the offline processor would write them (k4abt axes, mm, 32
    joints: ours back in their places, the rest at the nearest one of ours)."""
    from capture.k4abt_joints import K4ABT_OF_JOINT

    ours_of = {k: j for j, k in enumerate(K4ABT_OF_JOINT)}
    nearest = {4: J.SpineShoulder, 11: J.SpineShoulder, 27: J.Head, 28: J.Head, 29: J.Head,
               30: J.Head, 31: J.Head}  # fmt: skip
    out = []
    for k, f in enumerate(frames):
        bodies = []
        if f.body_tracked and np.isfinite(f.joints_in_sensor[list(J)]).all():
            mm = f.joints_in_sensor.astype(float) * np.array([-1000.0, -1000.0, 1000.0])
            positions = [mm[ours_of.get(i, nearest.get(i, 0))].tolist() for i in range(32)]
            bodies.append({"body_id": 1, "joint_positions": positions,
                           "joint_orientations": [[1.0, 0.0, 0.0, 0.0]] * 32})  # fmt: skip
        stamp = start_us + (f.device_time_ns - frames[0].device_time_ns) // 1000
        out.append({"frame_id": k, "timestamp_usec": stamp, "num_bodies": len(bodies),
                    "bodies": bodies})  # fmt: skip
    return {"joint_names": list(K4ABT_JOINT_NAMES), "frames": out}


def _imported_studio(folder: Path, tpose_s: float) -> Path:
    """Four simulated sensors of 30 s of salsa after a T-pose, written as offline-processor
    JSON files started 0.1 s apart by hand, imported into one studio recording."""
    from capture.layout import load_layout
    from capture.sim.studio import SimulatedStudio, SimulationConfig
    from trainer.motion_input import load_motion
    from trainer.paths import DEMO_CLIP, DEMO_CLIP_FPS

    folder.mkdir()
    clip = load_motion(str(DEMO_CLIP), DEMO_CLIP_FPS)
    config = SimulationConfig(seconds=30.0, seed=2, tpose_seconds=tpose_s)
    studio = SimulatedStudio(clip, load_layout("four"), config)
    by: dict[str, list[SkeletonFrame]] = {}
    for f in studio.frames(("skeleton",)):
        if isinstance(f, SkeletonFrame):
            by.setdefault(f.sensor_id, []).append(f)
    files = []
    for k, sid in enumerate(("front", "left", "back", "right")):  # files started by hand
        files.append(write(folder / f"{sid}.json", _as_k4abt_json(by[sid], 100_000 * k)))
    rec = folder / "studio.mcap"
    assert main(["studio", "import", *map(str, files), "--out", str(rec)]) == 0
    return rec


def test_a_studio_of_body_tracking_files_calibrates_from_the_body_and_reconstructs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from trainer.paths import DEMO_CLIP

    rec = _imported_studio(tmp_path / "studio", 2.0)
    cal, fused = tmp_path / "cal.toml", tmp_path / "fused.mcap"
    assert main(["calibrate", "--from-body", str(rec), "--out", str(cal)]) == 0
    assert main(["reconstruct", str(rec), "--calibration", str(cal), "--out", str(fused)]) == 0
    capsys.readouterr()
    assert main(["score", str(DEMO_CLIP), str(fused), "--fps-expert", "60", "--json"]) == 0
    score = json.loads(capsys.readouterr().out)
    # The student is the expert's own motion, captured and fused: a high score.
    assert score["score"]["overall_pct"] > 90, score["score"]
