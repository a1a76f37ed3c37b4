"""Golden files: today's readers read what earlier versions wrote (tests/golden/README.md).

Each test opens one file of ``tests/golden/`` and checks what comes back against values
written out here: counts, ids, names, times, joint positions (to 1e-9), scores, and the
version the file says it has. The expected values are literals, never the current
constants: a reader that starts to read an old file differently must fail here. Readers
that may write (the library, the progress store) get a copy in ``tmp_path``.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sqlite3
import struct
import tomllib
import warnings
from collections import Counter
from collections.abc import Iterator
from dataclasses import replace
from datetime import UTC, date, datetime
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
from mcap.reader import make_reader

from capture.calibration.file import parse_calibration
from capture.frames import DepthFrame, Intrinsics, SensorInfo, SkeletonFrame
from capture.recording.format import RecordingWarning, read_depth_header
from capture.recording.reader import Recording
from expert_db.clip_file import is_clip_file, read_clip_file
from expert_db.store import ClipStore, content_sha256
from trainer.progress.store import MoveRecord, ProgressStore, SessionEntry
from trainer.session.file import read_session

GOLDEN = Path(__file__).resolve().parent / "golden"
ATOL = 1e-9

SMALL_DEPTH = Intrinsics(45.682, 45.682, 31.85975, 25.674375, 64, 53, 0.5, 4.5)
KINECT = Intrinsics(365.456, 365.456, 254.878, 205.395, 512, 424, 0.5, 4.5)
# The true pose of the front sensor: both recordings were simulated in one installation.
FRONT_POSE = [
    [-0.9975007382420735, -0.05385664499095031, -0.0457355331972487, -0.02909131226240281],
    [-0.04925607975469698, 0.9941264863333249, -0.09636580190999364, 1.0645608629898917],
    [0.05065684370069676, -0.09387220547572081, -0.9942946712244851, 2.5070032455898668],
    [0.0, 0.0, 0.0, 1.0],
]
LIMBS = ("left_arm", "right_arm", "left_leg", "right_leg", "torso")


def close(actual: npt.ArrayLike, expected: npt.ArrayLike) -> None:
    want = np.asarray(expected, dtype=np.float64)
    np.testing.assert_allclose(np.asarray(actual, dtype=np.float64), want, rtol=0, atol=ATOL)


def limbs(*values: float | None) -> dict[str, float | None]:
    return dict(zip(LIMBS, values, strict=True))


def copy_of(name: str, tmp_path: Path, as_name: str | None = None) -> Path:
    """A copy of a golden file or folder in ``tmp_path`` (for readers that may write)."""
    source = GOLDEN / name
    target = tmp_path / (as_name or Path(name).name)
    if source.is_dir():
        shutil.copytree(source, target)
    else:
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(source, target)
    return target


def read_only(path: Path) -> sqlite3.Connection:
    """The golden SQLite file opened so that nothing can write it."""
    return sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)


def user_version(path: Path) -> int:
    db = read_only(path)
    try:
        return int(db.execute("PRAGMA user_version").fetchone()[0])
    finally:
        db.close()


def mcap_schemas(path: Path) -> tuple[str, dict[str, int | None]]:
    """The MCAP header's library, and each schema's name with the version its JSON names."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        library = reader.get_header().library
        summary = reader.get_summary()
    assert summary is not None
    versions = {
        s.name: (json.loads(s.data)["version"] if s.encoding == "dojo.layout+json" else None)
        for s in summary.schemas.values()
    }
    return library, versions


def message_versions(messages: Iterator[Any]) -> Counter[int]:
    """The layout version in the first two bytes of each message."""
    return Counter(struct.unpack_from("<H", m.data)[0] for m in messages)


@pytest.fixture(autouse=True)
def _warnings_are_errors() -> Iterator[None]:
    # A golden recording is complete: reading it as truncated would warn.
    with warnings.catch_warnings():
        warnings.simplefilter("error", RecordingWarning)
        yield


# ----------------------------------------------------------------------------- the files


def test_golden_files_are_as_written() -> None:
    listed: dict[str, str] = {}
    for line in (GOLDEN / "SHA256SUMS").read_text(encoding="utf-8").splitlines():
        digest, name = line.split("  ", 1)
        listed[name] = digest
    present = {
        p.relative_to(GOLDEN).as_posix()
        for p in GOLDEN.rglob("*")
        if p.is_file() and p.name not in ("README.md", "SHA256SUMS", ".gitattributes")
    }
    assert present == set(listed), "every golden file is listed in SHA256SUMS, and only they"
    for name, digest in sorted(listed.items()):
        actual = hashlib.sha256((GOLDEN / name).read_bytes()).hexdigest()
        assert actual == digest, f"tests/golden/{name} changed: golden files are never edited"
    assert {
        "recording_v1.mcap",
        "session_v1.mcap",
        "library_v1/library.sqlite",
        "library_v1/clips/895b259290.mcap",
        "library_v1/clips/14bd18d7ec.r2.mcap",
        "progress_v2.sqlite",
        "sources/cmu131_01_frames240-269.bvh",
    } <= set(listed)


def test_the_writer_refuses_to_overwrite_them() -> None:
    from tools.write_golden import GoldenError, write_all

    with pytest.raises(GoldenError, match="refusing to overwrite"):
        write_all(GOLDEN)
    assert not [p for p in GOLDEN.iterdir() if p.name.startswith(".golden-")]


# ----------------------------------------------------------------------------- recording


def test_recording_v1_container_and_versions() -> None:
    path = GOLDEN / "recording_v1.mcap"
    library, versions = mcap_schemas(path)
    assert library == "dojo-studio capture.recording"
    assert versions == {
        "dojo.SkeletonFrame": 1,
        "dojo.DepthFrame": 1,
        "dojo.TruthFrame": 1,
        "dojo.SensorPoses": 1,
        "dojo.StudioSensors": 1,
    }
    rec = Recording(path)
    assert message_versions(rec.raw_messages()) == {1: 2 + 3 * 24 + 3 * 4 + 49}
    assert {
        read_depth_header(m.data).codec
        for m in rec.raw_messages(
            ["/sensor/front/depth", "/sensor/left/depth", "/sensor/back/depth"]
        )
    } == {2}


def test_recording_v1_sensors_metadata_counts() -> None:
    rec = Recording(GOLDEN / "recording_v1.mcap")
    assert rec.truncated is False
    assert rec.sensors == (
        SensorInfo("front", SMALL_DEPTH, 30.0),
        SensorInfo("left", SMALL_DEPTH, 30.0),
        SensorInfo("back", SMALL_DEPTH, 30.0),
    )
    assert rec.sensor_ids == ("front", "left", "back")
    assert rec.metadata == {
        "motion": "assets/clips/Seq3_1.csv",
        "motion_frames": "6-27",
        "layout": "four (front, left, back; depth intrinsics / 8)",
        "reference_sensor": "front",
        "seed": "11",
        "depth": "calibration",
        "tpose_seconds": "0",
        "studio_seed": "5",
        "wand": "True",
        "motion_fps": "30",
        "command": "python -m tools.write_golden",
    }
    assert rec.message_counts == {
        "/sensor/front/skeleton": 24,
        "/sensor/front/depth": 4,
        "/sensor/left/skeleton": 24,
        "/sensor/left/depth": 4,
        "/sensor/back/skeleton": 24,
        "/sensor/back/depth": 4,
        "/studio/sensors": 1,
        "/truth/sensor_poses": 1,
        "/truth/joints": 49,
    }
    assert rec.has_truth and rec.truth_frame_count == 49
    poses = rec.true_sensor_poses
    assert poses is not None and set(poses) == {"front", "left", "back"}
    close(poses["front"], FRONT_POSE)
    close(poses["left"][:3, 3], [2.6088608308282932, 1.181640477168057, -0.02528635864512418])


def test_recording_v1_skeleton_frames() -> None:
    rec = Recording(GOLDEN / "recording_v1.mcap")
    frames = [f for f in rec.frames(kinds={"skeleton"}) if isinstance(f, SkeletonFrame)]
    assert len(frames) == 72
    head = [(f.sensor_id, f.frame_index, f.device_time_ns, f.host_time_ns) for f in frames[:4]]
    assert head == [
        ("left", 0, 7075496077192, 62320278),
        ("back", 0, 1016721607216, 83597591),
        ("front", 0, 5886022345353, 84293885),
        ("left", 1, 7075529410525, 93482390),
    ]
    tail = [(f.sensor_id, f.frame_index, f.device_time_ns, f.host_time_ns) for f in frames[-2:]]
    assert tail == [
        ("back", 23, 1017488273883, 848457965),
        ("front", 23, 5886789012019, 857138230),
    ]
    hosts = [f.host_time_ns for f in frames]
    assert hosts == sorted(hosts)
    for sensor in ("front", "left", "back"):
        indices = [f.frame_index for f in frames if f.sensor_id == sensor]
        assert indices == list(range(24))
    # The wand phase: no body in the studio, every joint NaN and not tracked.
    empty = [f for f in frames if not f.body_tracked]
    assert Counter(f.sensor_id for f in empty) == {"front": 3, "left": 3, "back": 3}
    assert all(np.isnan(f.joints_in_sensor).all() and not f.tracking.any() for f in empty)
    body = [f for f in frames if f.body_tracked]
    states = np.concatenate([f.tracking for f in body])
    assert np.bincount(states, minlength=3).tolist() == [0, 273, 1302]
    assert not any(np.isnan(f.joints_in_sensor).any() for f in body)
    first = body[0]
    assert (first.sensor_id, first.frame_index, first.host_time_ns) == ("left", 3, 160057677)
    assert first.joints_in_sensor.dtype == np.float32
    close(first.joints_in_sensor[0], [0.03278745338320732, 0.11241904646158218, 2.652498483657837])
    close(first.joints_in_sensor[11], [0.2597152888774872, 0.5925201773643494, 2.7875888347625732])
    assert first.tracking.tolist() == [2] * 8 + [1] + [2] * 7 + [1] + [2] * 8
    assert frames[-2].tracking.tolist() == [
        2, 2, 2, 2, 2, 2, 2, 1, 2, 2, 1, 1, 2, 2, 2, 1, 2, 2, 2, 1, 2, 1, 1, 1, 1
    ]  # fmt: skip


def test_recording_v1_depth_frames() -> None:
    rec = Recording(GOLDEN / "recording_v1.mcap")
    frames = [f for f in rec.frames(kinds={"depth"}) if isinstance(f, DepthFrame)]
    seen = [
        (
            f.sensor_id,
            f.frame_index,
            f.device_time_ns,
            f.host_time_ns,
            f.is_background,
            int(f.depth_mm.sum()),
            int((f.depth_mm == 0).sum()),
        )
        for f in frames
    ]
    assert seen == [
        ("back", -1, 1016721607215, 0, True, 3260723, 2182),
        ("front", -1, 5886022345352, 0, True, 3313471, 2085),
        ("left", -1, 7075496077191, 0, True, 3514657, 2043),
        ("left", 0, 7075496077192, 62320278, False, 3509230, 2044),
        ("back", 0, 1016721607216, 83597591, False, 3270990, 2178),
        ("front", 0, 5886022345353, 84293885, False, 3345667, 2076),
        ("left", 1, 7075529410525, 93482390, False, 3514018, 2043),
        ("back", 1, 1016754940550, 115877924, False, 3265679, 2180),
        ("front", 1, 5886055678686, 119097501, False, 3328660, 2080),
        ("left", 2, 7075562743858, 131027062, False, 3505512, 2044),
        ("back", 2, 1016788273883, 147589904, False, 3254659, 2181),
        ("front", 2, 5886089012019, 150342524, False, 3322947, 2083),
    ]
    assert all(f.depth_mm.shape == (53, 64) and f.depth_mm.dtype == np.uint16 for f in frames)
    assert [int(f.depth_mm.max()) for f in frames[:3]] == [4497, 4499, 4484]
    background = rec.background_frames()
    assert {k: int(v.depth_mm.sum()) for k, v in background.items()} == {
        "back": 3260723,
        "front": 3313471,
        "left": 3514657,
    }


def test_recording_v1_truth() -> None:
    rec = Recording(GOLDEN / "recording_v1.mcap")
    truth = list(rec.truth())
    assert len(truth) == 49
    times = [t.time_ns for t in truth]
    assert times[:2] == [0, 16666667] and times[5:8] == [83333333, 100000000, 116666667]
    assert times[-1] == 800000000 and times == sorted(times)
    with_tip = [t for t in truth if t.wand_tip_in_world is not None]
    assert [t.time_ns for t in with_tip] == times[:7]
    assert with_tip[0].wand_tip_in_world is not None
    close(
        with_tip[0].wand_tip_in_world, [0.4528129994869232, 0.8344200253486633, 0.4788786768913269]
    )
    last_tip = with_tip[-1].wand_tip_in_world
    assert last_tip is not None
    close(last_tip, [0.4940009117126465, 0.8497511744499207, 0.4031819999217987])
    # The performer steps in at 0.1 s; the simulator's last instant lies past the motion.
    assert np.isnan(truth[5].joints_in_world).all() and not np.isnan(truth[6].joints_in_world).any()
    assert np.isnan(truth[-1].joints_in_world).all()
    assert truth[6].joints_in_world.shape == (25, 3)


# ----------------------------------------------------------------------------- session


def test_session_v1_info_and_versions() -> None:
    path = GOLDEN / "session_v1.mcap"
    library, versions = mcap_schemas(path)
    assert library == "dojo-studio capture.recording"
    assert versions == {
        "dojo.SkeletonFrame": 1,
        "dojo.DepthFrame": 1,
        "dojo.StudioSensors": 1,
        "dojo.LiveScore": None,
        "dojo.SessionResult": None,
        "dojo.SessionInfo": None,
        "dojo.ExpertMotion": None,
    }
    session = read_session(path)
    info = dict(session.info)
    calibration_toml = info.pop("calibration_toml")
    assert info == {
        "student": "Kim",
        "routine_id": "golden-punch",
        "routine_title": "Right punch (golden file)",
        "mirror": False,
        "practice_tempo": 1.0,
        "method": "robust",
        "scorer": "pose",
        "scorer_version": 1,
        "moves": '[["guard", 0.0, 0.3], ["right punch", 0.3, 1.0]]',
        "started_at": "2026-01-12T18:00:00+00:00",
        "tpose_s": 0.0,
        "countdown_s": 0.0,
        "studio": "sim:four#5",
        "student_source": "PRECOG performer 1",
        "format": 1,
        "expert_fps": 30.0,
    }
    cal = parse_calibration(tomllib.loads(calibration_toml), "session info")
    assert (cal.reference_sensor, cal.made_at, cal.recording) == (
        "front",
        "2026-01-12T17:55:00+00:00",
        "wand.mcap",
    )
    assert cal.sensor_ids == ("front", "left")
    close(cal.world_from_sensor("front"), FRONT_POSE)
    left = cal.sensors[1]
    assert (left.residual_rms_mm, left.samples, left.chained_through) == (1.5, 300, ())
    assert left.time_offset_ms == pytest.approx(10.393809584769855, abs=ATOL)


def test_session_v1_frames_expert_live() -> None:
    session = read_session(GOLDEN / "session_v1.mcap")
    rec = session.recording
    assert rec.metadata == {"kind": "session", "student": "Kim"}
    assert rec.sensors == (
        SensorInfo("front", KINECT, 30.0),
        SensorInfo("left", KINECT, 30.0),
        SensorInfo("fused", KINECT, 30.0),
    )
    assert session.sensor_ids == ("front", "left")
    assert rec.message_counts == {
        "/sensor/front/skeleton": 30,
        "/sensor/front/depth": 0,
        "/sensor/left/skeleton": 29,
        "/sensor/left/depth": 0,
        "/sensor/fused/skeleton": 30,
        "/sensor/fused/depth": 0,
        "/studio/sensors": 1,
        "/session/live": 30,
        "/session/result": 1,
        "/session/info": 1,
        "/session/expert": 1,
    }
    once = {
        m.topic: m.log_time_ns
        for m in rec.raw_messages(["/session/info", "/session/expert", "/session/result"])
    }
    assert once == {"/session/info": 0, "/session/expert": 0, "/session/result": 1034545187}

    sensor = session.sensor_frames()
    assert len(sensor) == 59
    s0, s1, last = sensor[0], sensor[1], sensor[-1]
    assert (s0.sensor_id, s0.frame_index, s0.device_time_ns, s0.host_time_ns) == (
        "front",
        0,
        4204107893684,
        38891391,
    )
    assert (s1.sensor_id, s1.frame_index, s1.device_time_ns, s1.host_time_ns) == (
        "left",
        0,
        4720845822612,
        62335066,
    )
    assert (last.sensor_id, last.frame_index, last.host_time_ns) == ("left", 29, 1034545187)
    close(s0.joints_in_sensor[3], [-0.220416858792305, 0.5991392731666565, 2.4825856685638428])
    close(last.joints_in_sensor[3], [-0.07241316139698029, 0.6195345520973206, 2.593226432800293])

    fused = session.fused_frames()
    assert [f.frame_index for f in fused] == list(range(30))
    assert all(f.device_time_ns == f.host_time_ns and f.body_tracked for f in fused)
    assert all(f.tracking.tolist() == [2] * 25 for f in fused)
    assert (fused[0].host_time_ns, fused[1].host_time_ns, fused[-1].host_time_ns) == (
        38891391,
        76193951,
        1004684510,
    )
    close(
        fused[0].joints_in_sensor[0],
        [-0.01207550149410963, 0.894620418548584, 0.014417518861591816],
    )
    close(
        fused[-1].joints_in_sensor[0],
        [-0.0560404397547245, 0.8588808178901672, -0.040018681436777115],
    )

    expert = session.expert
    assert (expert.fps, expert.frame_count) == (30.0, 31)
    close(
        expert.positions_m[0, 0], [-0.010945483110845089, 1.0875904560089111, 0.0011652950197458267]
    )
    close(expert.positions_m[30, 11], [-0.1356847733259201, 1.1402227878570557, 0.2591385245323181])
    assert int(expert.tracking.sum()) == 1240
    assert int(np.isnan(expert.positions_m[:, :, 0]).sum()) == 31 * 25 - 620

    live = session.live
    assert len(live) == 30
    assert [t for t, _ in live] == [f.host_time_ns for f in fused]
    _, first = live[0]
    assert first == {
        "time_s": 0.0,
        "similarity_pct": pytest.approx(99.42114870704611, abs=ATOL),
        "per_limb_pct": pytest.approx(
            limbs(88.80808656133217, 95.98183320973033, 99.99852186854561, 99.6793178798371,
                  99.99559741681087),
            abs=ATOL,
        ),
        "lag_ms": pytest.approx(-267.2227598142118, abs=ATOL),
    }  # fmt: skip
    _, end = live[-1]
    assert end["time_s"] == pytest.approx(0.965793119, abs=ATOL)
    assert end["similarity_pct"] == pytest.approx(91.97260705216023, abs=ATOL)


def test_session_v1_result() -> None:
    result = read_session(GOLDEN / "session_v1.mcap").result
    assert result is not None
    assert set(result) == {
        "complete",
        "reason",
        "started_at",
        "ended_at",
        "score",
        "timeline_pct",
        "moves",
    }
    assert (result["complete"], result["reason"]) == (True, "completed")
    assert result["started_at"] == "2026-01-12T18:00:00+00:00"
    assert result["ended_at"] == "2026-01-12T18:00:00.965793+00:00"
    score = result["score"]
    assert (score["scorer"], score["scorer_version"], score["aligned_frames"]) == ("pose", 1, 31)
    assert score["overall_pct"] == pytest.approx(92.30551633645331, abs=ATOL)
    assert score["per_limb_pct"] == pytest.approx(
        limbs(77.18192792818022, 37.657714143634266, 99.78062863457646, 99.55845251167347,
              99.60883012074729),
        abs=ATOL,
    )  # fmt: skip
    assert score["lag_ms"] == pytest.approx(-233.33333333333334, abs=ATOL)
    assert score["timing_score_pct"] == pytest.approx(86.66666666666666, abs=ATOL)
    assert score["tempo_ratio"] == pytest.approx(1.0360236173416946, abs=ATOL)
    assert score["timeline_pct"] == [[0.5, pytest.approx(92.20202978121203, abs=ATOL)]]
    assert result["timeline_pct"] == score["timeline_pct"]
    assert score["worst_moments"] == [
        {
            "start_s": 0.0,
            "end_s": 1.0,
            "limb": "right_arm",
            "similarity_pct": pytest.approx(92.20202978121203, abs=ATOL),
        }
    ]
    moves = result["moves"]
    assert [(m["name"], m["start_s"], m["end_s"], m["weakest_limb"]) for m in moves] == [
        ("guard", 0.0, 0.3, "right_arm"),
        ("right punch", 0.3, 1.0, "right_arm"),
    ]
    assert [m["overall_pct"] for m in moves] == pytest.approx(
        [92.01012396471633, 92.19735507869883], abs=ATOL
    )
    assert moves[0]["per_limb_pct"]["right_arm"] == pytest.approx(14.689718795673876, abs=ATOL)
    assert moves[1]["per_limb_pct"]["torso"] == pytest.approx(98.832143383959, abs=ATOL)


# ----------------------------------------------------------------------------- library

WALK_SHA = "ca03cfe8e8290301191d66f9a9b88252e70ca9d5913f2049f6ad4f35641792ef"
TRIMMED_SHA = "895b259290b729e5a74a351bc0c3360098ae78ff56e9782f4d590825e14daccd"
MIRRORED_SHA = "0c9620a4efbc48417a446200353185368ba2a8dc6eb70acf8dafc01effbec9fa"


def test_library_v1_index_version_and_tables() -> None:
    index = GOLDEN / "library_v1" / "library.sqlite"
    assert user_version(index) == 1
    db = read_only(index)
    try:
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        assert tables == {"clips", "seeded", "meta"}
        assert db.execute("SELECT count(*) FROM clips").fetchone()[0] == 2
        assert db.execute("SELECT count(*) FROM seeded").fetchone()[0] == 0  # --no-builtin
    finally:
        db.close()
    for name in ("895b259290.mcap", "14bd18d7ec.r2.mcap"):
        path = GOLDEN / "library_v1" / "clips" / name
        library, versions = mcap_schemas(path)
        assert (library, versions) == ("dojo-studio expert_db.clip_file", {"dojo.ExpertClip": 1})
        with open(path, "rb") as f:
            found = message_versions(m for _, _, m in make_reader(f).iter_messages())
        assert found == {1: 2}  # the clip and its source
        assert is_clip_file(path)


def test_library_v1_rows(tmp_path: Path) -> None:
    data_dir = copy_of("library_v1", tmp_path, "data")
    with ClipStore(data_dir) as store:
        assert not store.read_only
        assert len(store) == 2
        infos = store.list()
        rows = [info.to_dict() for info in infos]
    sources = [row.pop("joint_sources") for row in rows]
    common = {
        "style": "dance",
        "performer": "CMU subject 131",
        "fps": 120.0,
        "source_name": "cmu131_01_frames240-269.bvh",
        "source_sha256": WALK_SHA,
        "source_format": "bvh",
        "naming": "cmu_3dsmax",
        "units": "m",
        "trim_start_s": None,
        "segment_label": None,
        "segment_name": "",
        "name": "",
        "created_at": "2026-12-22T02:21:12+00:00",
    }
    assert rows == [
        {
            **common,
            "id": "895b259290",
            "title": "Styled walk, 0.2 s",
            "frames": 24,
            "duration_s": 0.2,
            "content_sha256": TRIMMED_SHA,
            "trim_end_s": 0.2,
            "mirrored": False,
            "updated_at": "2026-12-22T02:21:12+00:00",
            "file_name": "895b259290.mcap",
            "revision": 1,
        },
        {
            **common,
            "id": "14bd18d7ec",
            "title": "Styled walk, mirrored",
            "frames": 30,
            "duration_s": 0.25,
            "content_sha256": MIRRORED_SHA,
            "trim_end_s": None,
            "mirrored": True,
            "updated_at": "2026-12-22T02:21:13+00:00",
            "file_name": "14bd18d7ec.r2.mcap",
            "revision": 2,
        },
    ]
    assert sources[0] == sources[1] and len(sources[0]) == 25
    assert sources[0]["SpineBase"] == "Hips"
    assert sources[0]["SpineMid"] == "0.57 along Hips -> Neck"
    assert sources[0]["HandTipLeft"] == "LFingers/End"
    assert (
        hashlib.sha256(
            (GOLDEN / "sources" / "cmu131_01_frames240-269.bvh").read_bytes()
        ).hexdigest()
        == WALK_SHA
    )


def test_library_v1_clips(tmp_path: Path) -> None:
    data_dir = copy_of("library_v1", tmp_path, "data")
    with ClipStore(data_dir) as store:
        assert store.resolve_id("895b") == "895b259290"
        assert store.resolve_id("14bd18") == "14bd18d7ec"
        assert store.path_of("14bd18d7ec").name == "14bd18d7ec.r2.mcap"
        trimmed, info = store.get("895b259290")
        mirrored, mirrored_info = store.get("14bd18d7ec")
        source = store.get_source("14bd18d7ec")
        assert store.get_source("895b259290").positions_m.tobytes() == source.positions_m.tobytes()
    # Nothing of the library was cleaned away on opening: both files are referenced.
    assert sorted(p.name for p in (data_dir / "clips").iterdir()) == [
        "14bd18d7ec.r2.mcap",
        "895b259290.mcap",
    ]

    assert (trimmed.fps, trimmed.frame_count) == (120.0, 24)
    assert trimmed.positions_m.dtype == np.dtype(np.float32)
    close(
        trimmed.positions_m[0, 0], [0.02230193465948105, 0.8054608106613159, 0.009884871542453766]
    )
    close(
        trimmed.positions_m[-1, 15],
        [0.4367962181568146, 0.0053577544167637825, -0.07405856996774673],
    )
    assert int(trimmed.tracking.sum()) == 24 * 25 * 2 and not np.isnan(trimmed.positions_m).any()
    assert trimmed.metadata.source_path == "sources/cmu131_01_frames240-269.bvh"
    assert (trimmed.metadata.title, trimmed.metadata.performer) == (
        "Styled walk, 0.2 s",
        "CMU subject 131",
    )
    assert (trimmed.metadata.skeleton_naming, trimmed.metadata.labels) == ("cmu_3dsmax", None)
    # The stored content hashes as the index says: the clip came back bit for bit.
    assert content_sha256(trimmed) == info.content_sha256

    assert (mirrored.fps, mirrored.frame_count) == (120.0, 30)
    close(
        mirrored.positions_m[0, 0],
        [-0.023851681500673294, 0.8054040670394897, 0.015111780725419521],
    )
    close(
        mirrored.positions_m[-1, 15],
        [0.3891761302947998, 0.008870435878634453, 0.15876230597496033],
    )
    assert mirrored.metadata.title == "Styled walk, mirrored"
    assert content_sha256(mirrored) == mirrored_info.content_sha256

    assert (source.fps, source.frame_count) == (120.0, 30)
    close(source.positions_m[0, 0], [0.1063690036535263, 0.8674259781837463, -1.5886729955673218])
    assert (source.metadata.title, source.metadata.performer) == ("cmu131_01_frames240-269", "")


def test_library_v1_clip_file_provenance() -> None:
    stored = read_clip_file(GOLDEN / "library_v1" / "clips" / "14bd18d7ec.r2.mcap")
    assert stored.source is not None and stored.source.frame_count == 30
    assert stored.clip.frame_count == 30
    extra = dict(stored.extra)
    assert json.loads(extra.pop("library.joint_sources"))["FootLeft"] == "LeftToe"
    assert extra == {
        "library.id": "14bd18d7ec",
        "library.title": "Styled walk, mirrored",
        "library.style": "dance",
        "library.performer": "CMU subject 131",
        "library.fps": "120.0",
        "library.frames": "30",
        "library.duration_s": "0.25",
        "library.source_name": "cmu131_01_frames240-269.bvh",
        "library.source_sha256": WALK_SHA,
        "library.source_format": "bvh",
        "library.content_sha256": MIRRORED_SHA,
        "library.naming": "cmu_3dsmax",
        "library.units": "m",
        "library.trim_start_s": "",
        "library.trim_end_s": "",
        "library.mirrored": "True",
        "library.segment_label": "",
        "library.segment_name": "",
        "library.name": "",
        "library.created_at": "2026-12-22T02:21:12+00:00",
        "library.updated_at": "2026-12-22T02:21:13+00:00",
        "library.file_name": "14bd18d7ec.r2.mcap",
        "library.revision": "2",
    }


# ----------------------------------------------------------------------------- progress


def _open_progress(tmp_path: Path) -> ProgressStore:
    copy_of("progress_v2.sqlite", tmp_path, "data/progress.sqlite")
    return ProgressStore.open(tmp_path / "data", create=False)


def test_progress_v2_version_and_tables() -> None:
    golden = GOLDEN / "progress_v2.sqlite"
    assert user_version(golden) == 2
    db = read_only(golden)
    try:
        names = {r[0] for r in db.execute("SELECT name FROM sqlite_master")}
        assert {"students", "sessions", "sessions_kept_update", "sessions_kept_delete"} <= names
        students = db.execute("SELECT id, name, name_key, created_at FROM students").fetchall()
        stored = db.execute("SELECT id, student_id, stored_at FROM sessions ORDER BY id").fetchall()
    finally:
        db.close()
    assert students == [
        (1, "Kim", "kim", "2026-12-22T02:21:13.111123+00:00"),
        (2, "Léa Martin", "léa martin", "2026-12-22T02:21:13.162628+00:00"),
    ]
    assert stored == [
        (1, 1, "2026-12-22T02:21:13.111123+00:00"),
        (2, 1, "2026-12-22T02:21:13.131482+00:00"),
        (3, 1, "2026-12-22T02:21:13.146662+00:00"),
        (4, 2, "2026-12-22T02:21:13.162628+00:00"),
        (5, 2, "2026-12-22T02:21:13.178585+00:00"),
    ]


def test_progress_v2_students_and_order(tmp_path: Path) -> None:
    with _open_progress(tmp_path) as store:
        assert store.students() == ["Kim", "Léa Martin"]
        assert store.student_name("KIM") == "Kim"
        assert store.student_name("  le\u0301a martin") == "Léa Martin"
        everything = store.sessions()
        assert [e.session_id for e in everything] == [1, 4, 2, 5, 3]
        assert [e.student for e in everything] == ["Kim", "Léa Martin", "Kim", "Léa Martin", "Kim"]
        assert [e.session_id for e in store.sessions(student="kim")] == [1, 2, 3]
        assert [e.session_id for e in store.sessions(scorer="paper v1")] == [4, 5]
        days = store.best_per_day("Kim")
        assert [(d.day, d.trend, d.best.session_id) for d in days] == [
            (date(2026, 1, 12), ("golden-punch", "pose v1"), 1),
            (date(2026, 1, 13), ("golden-punch", "pose v1"), 2),
        ]
        assert store.best_per_day("Léa Martin")[0].best.session_id == 4
        before = store.previous_best("Kim", "golden-punch", datetime(2026, 1, 14, tzinfo=UTC))
        assert before is not None and before.session_id == 1


def test_progress_v2_recorded_session(tmp_path: Path) -> None:
    with _open_progress(tmp_path) as store:
        e = store.session(1)
    assert (e.student, e.routine_id, e.routine_title) == (
        "Kim",
        "golden-punch",
        "Right punch (golden file)",
    )
    assert e.started_at == datetime(2026, 1, 12, 18, 0, tzinfo=UTC)
    assert e.ended_at == datetime(2026, 1, 12, 18, 0, 0, 965793, tzinfo=UTC)
    assert (e.complete, e.mirror, e.practice_tempo, e.scorer) == (True, False, 1.0, "pose v1")
    assert e.recording == "sessions/kim/20260112-180000-golden-punch.mcap"
    assert e.overall_pct == pytest.approx(92.30551633645331, abs=ATOL)
    assert e.per_limb_pct == pytest.approx(
        limbs(77.18192792818022, 37.657714143634266, 99.78062863457646, 99.55845251167347,
              99.60883012074729),
        abs=ATOL,
    )  # fmt: skip
    assert e.lag_ms == pytest.approx(-233.33333333333334, abs=ATOL)
    assert e.timing_score_pct == pytest.approx(86.66666666666666, abs=ATOL)
    assert e.tempo_ratio == pytest.approx(1.0360236173416946, abs=ATOL)
    assert len(e.timeline) == 1 and e.timeline[0][0] == 0.5
    assert e.timeline[0][1] == pytest.approx(92.20202978121203, abs=ATOL)
    assert [(m.name, m.start_s, m.end_s, m.weakest_limb) for m in e.moves] == [
        ("guard", 0.0, 0.3, "right_arm"),
        ("right punch", 0.3, 1.0, "right_arm"),
    ]
    assert e.moves[0].overall_pct == pytest.approx(92.01012396471633, abs=ATOL)
    assert e.moves[1].per_limb_pct == pytest.approx(
        limbs(69.64631681418955, 50.91419424794114, 99.64451900550384, 99.5577951351392,
              98.832143383959),
        abs=ATOL,
    )  # fmt: skip
    (worst,) = e.worst_moments
    assert (worst.start_s, worst.end_s, worst.limb) == (0.0, 1.0, "right_arm")
    assert worst.similarity_pct == pytest.approx(92.20202978121203, abs=ATOL)
    expert, student = np.array(worst.expert_joints), np.array(worst.student_joints)
    assert expert.shape == student.shape == (25, 3)
    close(expert[0], [0.05217282474040985, 1.083213448524475, -0.018455127254128456])
    close(student[21], [0.13825304806232452, 0.712640106678009, 0.1732848584651947])
    # The expert (PRECOG, a Kinect v1 skeleton) has no neck, thumbs or hand tips.
    assert np.isnan(expert[:, 0]).nonzero()[0].tolist() == [2, 21, 22, 23, 24]
    assert not np.isnan(student).any()


def test_progress_v2_other_sessions(tmp_path: Path) -> None:
    with _open_progress(tmp_path) as store:
        two, three, four, five = (store.session(i) for i in (2, 3, 4, 5))
    assert two.student == "Kim" and two.overall_pct == 88.25
    assert two.per_limb_pct == limbs(90.5, 84.0, 91.0, 89.75, 86.0)
    assert (two.lag_ms, two.timing_score_pct, two.tempo_ratio) == (-35.0, 97.5, 1.05)
    assert two.timeline[0] == (0.5, 86.5)
    assert two.timeline[1][0] == 1.5 and np.isnan(two.timeline[1][1])  # a gap
    assert two.moves == (
        MoveRecord("guard", 0.0, 0.3, 93.0, limbs(95.0, 92.0, None, 94.0, 91.0), "torso"),
        MoveRecord(
            "right punch", 0.3, 1.0, 84.5, limbs(88.0, 72.25, 90.0, 89.0, 83.0), "right_arm"
        ),
    )
    (moment,) = two.worst_moments
    assert (moment.start_s, moment.end_s, moment.limb, moment.similarity_pct) == (
        0.4,
        0.9,
        "right_arm",
        71.5,
    )
    student = np.array(moment.student_joints)
    assert np.isnan(student).any(axis=1).nonzero()[0].tolist() == [21, 22]  # stored as null
    close(student[0], [0.023665776476264, 0.860064685344696, 0.0334308035671711])

    assert (three.complete, three.mirror, three.practice_tempo) == (False, True, 0.75)
    assert three.started_at == datetime(2026, 1, 14, 9, 5, 30, 250000, tzinfo=UTC)
    assert three.duration_s == pytest.approx(0.7, abs=ATOL)
    assert three.per_limb_pct == limbs(70.0, 55.5, None, None, 64.0)
    assert three.moves == (
        MoveRecord("guard", 0.0, 0.4, 61.0, limbs(70.0, 55.5, None, None, 64.0), None),
    )
    assert three.recording == "sessions/kim/20260114-090530-golden-punch.mcap"
    assert three.timeline == () and three.worst_moments == ()

    assert four == SessionEntry(
        student="Léa Martin",
        routine_id="salsa-basic",
        routine_title="Salsa basic step",
        started_at=datetime(2026, 1, 12, 19, 15, tzinfo=UTC),
        ended_at=datetime(2026, 1, 12, 19, 15, 42, 500000, tzinfo=UTC),
        complete=True,
        overall_pct=79.125,
        per_limb_pct=limbs(80.0, 81.5, 77.0, 76.5, 80.625),
        lag_ms=210.0,
        timing_score_pct=66.0,
        tempo_ratio=None,
        mirror=True,
        practice_tempo=0.75,
        recording=None,
        timeline=((0.5, 78.0), (1.5, 80.25), (2.5, 79.0)),
        scorer="paper v1",
        session_id=4,
    )
    assert five.student == "Léa Martin" and five.session_id == 5
    assert (five.overall_pct, five.lag_ms, five.timing_score_pct) == (None, None, None)
    assert five.per_limb_pct == limbs(None, None, None, None, None)
    assert (five.scorer, five.moves, five.timeline) == ("paper v1", (), ())


def test_progress_v2_takes_new_sessions_and_keeps_old_ones(tmp_path: Path) -> None:
    with _open_progress(tmp_path) as store:
        old = store.session(4)
        new = replace(
            old,
            session_id=None,
            started_at=datetime(2026, 2, 1, tzinfo=UTC),
            ended_at=datetime(2026, 2, 1, 0, 1, tzinfo=UTC),
        )
        assert store.add_session(new) == 6
        assert [e.session_id for e in store.sessions(student="léa martin")] == [4, 5, 6]
    db = sqlite3.connect(tmp_path / "data" / "progress.sqlite")
    try:
        with pytest.raises(sqlite3.DatabaseError):
            db.execute("UPDATE sessions SET overall_pct = 1 WHERE id = 1")
        with pytest.raises(sqlite3.DatabaseError):
            db.execute("DELETE FROM sessions WHERE id = 2")
    finally:
        db.close()
