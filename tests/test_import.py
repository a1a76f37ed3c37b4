"""Importing real files into the library: every format, trim, mirror, segments, C3D, CLI."""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
from collections.abc import Sequence
from pathlib import Path

import ezc3d
import numpy as np
import pytest
from conftest import ASSETS, DATA

from capture.clip import MotionClip
from capture.frames import KINECT_V2_DEPTH, SensorInfo, SkeletonFrame
from capture.geometry import facing_direction
from capture.placement import ANKLE_HEIGHT_M
from capture.recording.writer import RecordingWriter
from capture.skeleton import INFERRED, MIRROR, TRACKED, Joint
from expert_db.c3d import (
    ANKLE_INSET_M,
    ELBOW_INSET_M,
    KNEE_INSET_M,
    SHOULDER_DROP_M,
    UnknownMarkerSetError,
    load_c3d,
)
from expert_db.errors import ClipReadError, MalformedFileError
from expert_db.importer import (
    ClipImportError,
    SeedClip,
    clean_labels,
    import_file,
    import_folder,
    label_segments,
    seed_from,
)
from expert_db.readers import read_clip
from expert_db.store import ClipStore, StoreError, clip_resolver, derive_clip
from trainer.commands.expert import add_expert_commands
from trainer.errors import UserError
from trainer.library import ensure_builtin

J = Joint
PRECOG = DATA / "precog_fight"


@pytest.fixture()
def store(tmp_path: Path) -> ClipStore:
    s = ClipStore(tmp_path / "library")
    yield s  # type: ignore[misc]
    s.close()


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def assert_standard_form(clip: MotionClip) -> None:
    """Facing +z and centred over its first quarter second, floor at y = 0."""
    pos = clip.positions_m.astype(np.float64)
    first = int(np.flatnonzero(np.isfinite(pos[:, J.SpineBase, 0]))[0])
    window = slice(first, first + max(1, int(0.25 * clip.fps)))
    facing = np.nanmean(facing_direction(pos[window]), axis=0)
    assert facing[2] > 0.9 and abs(facing[0]) < 1e-4
    centre = np.nanmean(pos[window, J.SpineBase], axis=0)
    assert abs(centre[0]) < 1e-4 and abs(centre[2]) < 1e-4
    feet = pos[:, [J.AnkleLeft, J.AnkleRight, J.FootLeft, J.FootRight], 1]
    lowest = np.nanmin(np.where(np.isfinite(feet), feet, np.inf), axis=1)
    floor = float(np.percentile(lowest[np.isfinite(lowest)], 5))
    only_ankles = not np.isfinite(pos[:, [J.FootLeft, J.FootRight]]).any()
    assert floor == pytest.approx(ANKLE_HEIGHT_M if only_ankles else 0.0, abs=1e-4)
    assert clip.positions_m.shape[1:] == (25, 3)
    assert np.array_equal(np.isnan(clip.positions_m).any(axis=-1), clip.tracking == 0)


# ----------------------------------------------------------------------------- formats


@pytest.mark.parametrize(
    ("rel", "style", "naming", "units", "fps"),
    [
        ("cmu_salsa/61_10_scaled.bvh", "dance", "daz", "m", 60.0),
        ("cmu_131/131_03.bvh", "dance", "cmu_3dsmax", "cmu", 120.0),
        ("kinect_v2_laban/Ges04_comehere.csv", "dance", "kinect_v2", "m", None),
        ("precog_fight/Seq2_1.csv", "taekwondo", "kinect_v1_precog", "m", 30.0),
    ],
)
def test_import_every_kind(
    store: ClipStore, rel: str, style: str, naming: str, units: str, fps: float | None
) -> None:
    path = DATA / rel
    [result] = import_file(store, path, "Expert", style, performer="Kim")
    assert result.status == "imported"
    clip, info = store.get(result.clip_id)
    assert_standard_form(clip)
    assert (info.title, info.style, info.performer) == ("Expert", style, "Kim")
    assert (info.source_name, info.source_sha256) == (path.name, _sha(path))
    assert (info.naming, info.units) == (naming, units)
    assert info.joint_sources["KneeLeft"] not in ("missing", "synthesized")
    assert set(info.joint_sources) == {j.name for j in Joint}
    if fps is not None:
        assert info.fps == fps
    assert info.frames == clip.frame_count and not info.mirrored
    assert clip.metadata.source_path == str(path)


def test_performer_defaults_to_the_files(store: ClipStore) -> None:
    [r] = import_file(store, PRECOG / "Seq1_3.csv", "Seq", "taekwondo")
    assert store.info(r.clip_id).performer == "3"


def test_trim(store: ClipStore) -> None:
    path = PRECOG / "Seq1_1.csv"
    [r] = import_file(store, path, "part", "taekwondo", start_s=1.0, end_s=3.0)
    clip, info = store.get(r.clip_id)
    assert clip.frame_count == 60 and (info.trim_start_s, info.trim_end_s) == (1.0, 3.0)
    assert_standard_form(clip)
    whole = read_clip(path)
    assert clip.metadata.labels == whole.metadata.labels[30:90]  # type: ignore[index]
    for start, end in ((9.0, None), (None, 8.5), (2.0, 1.0)):
        with pytest.raises(ClipImportError, match=r"Seq1_1\.csv") as err:
            import_file(store, path, "bad", "taekwondo", start_s=start, end_s=end)
        assert "outside the clip" in str(err.value) or "no frame" in str(err.value)
    assert len(store) == 1


def _rise(clip: MotionClip, joint: Joint, label: int) -> float:
    """How far a joint climbs above its usual height during the frames of one action."""
    y = clip.positions_m[:, joint, 1].astype(np.float64)
    frames = np.array(clip.metadata.labels) == label
    return float(np.nanmax(y[frames]) - np.nanmedian(y))


def test_mirror_turns_a_right_kick_into_a_left_kick(store: ClipStore) -> None:
    path = PRECOG / "Seq1_3.csv"  # actions 1, 2, 5, 6, 3: the front kick is the right one
    [plain] = import_file(store, path, "kicks", "taekwondo")
    [mirrored] = import_file(store, path, "kicks", "taekwondo", mirror=True)
    assert mirrored.status == "imported" and mirrored.clip_id != plain.clip_id
    a, _ = store.get(plain.clip_id)
    b, info = store.get(mirrored.clip_id)
    assert info.mirrored
    assert _rise(a, J.AnkleRight, 3) > 0.5 and _rise(a, J.AnkleLeft, 3) < 0.1
    assert 3 not in (b.metadata.labels or ()) and 4 in (b.metadata.labels or ())
    assert _rise(b, J.AnkleLeft, 4) > 0.5 and _rise(b, J.AnkleRight, 4) < 0.1
    assert_standard_form(b)
    for j in Joint:  # reflected across the sagittal plane: x -> -x, sides swapped
        np.testing.assert_allclose(
            b.positions_m[:, j, 0], -a.positions_m[:, MIRROR[j], 0], atol=1e-6
        )
        np.testing.assert_allclose(b.positions_m[:, j, 1], a.positions_m[:, MIRROR[j], 1])


def test_clean_labels_joins_and_drops_stray_frames() -> None:
    labels = [0, 0, 3, 3, 3, 0, 3, 3, 3, 1, 0, 0, 0, 5, 5, 5, 5, 0, 0, 0, 5, 5, 5]
    assert clean_labels(labels) == (
        [0, 0, 3, 3, 3, 3, 3, 3, 3, 0, 0, 0, 0, 5, 5, 5, 5, 0, 0, 0, 5, 5, 5]
    )
    segments = label_segments(labels, {3: "front right kick", 5: "side right kick"}, 10.0)
    assert [(s.label, s.name, s.core_first, s.core_stop) for s in segments] == [
        (3, "front right kick", 2, 9),
        (5, "side right kick", 13, 17),
        (5, "side right kick 2", 20, 23),
    ]
    assert (segments[0].first, segments[0].stop) == (0, 11)  # 0.2 s of context, clipped


def test_segment_by_label_gives_the_five_actions(store: ClipStore) -> None:
    path = PRECOG / "Seq3_1.csv"  # actions 1, 4, 6, 7, 3 (data/README.md)
    results = import_file(store, path, "Seq3", "taekwondo", segment_by_label=True)
    names = ["right punch", "front left kick", "side left kick", "back fist", "front right kick"]
    assert [r.segment_name for r in results] == names
    assert [r.title for r in results] == [f"Seq3 — {n}" for n in names]
    whole = read_clip(path)
    previous_end = 0.0
    for r, label in zip(results, (1, 4, 6, 7, 3), strict=True):
        clip, info = store.get(r.clip_id)
        assert info.segment_label == label and info.segment_name == r.segment_name
        labels = np.array(clip.metadata.labels)
        assert np.mean(labels == label) > 0.6  # the action, with a little context
        assert 25 <= clip.frame_count <= 70
        assert info.trim_start_s is not None and info.trim_end_s is not None
        assert info.trim_start_s >= previous_end - 0.5
        previous_end = info.trim_end_s
        start = round(info.trim_start_s * whole.fps)
        assert clip.metadata.labels == whole.metadata.labels[start : start + clip.frame_count]  # type: ignore[index]
        assert_standard_form(clip)
    again = import_file(store, path, "Seq3", "taekwondo", segment_by_label=True)
    assert [r.status for r in again] == ["duplicate"] * 5
    assert [r.clip_id for r in again] == [r.clip_id for r in results]
    mirrored = import_file(store, path, "M", "taekwondo", segment_by_label=True, mirror=True)
    assert [r.segment_name for r in mirrored] == [
        "left punch",
        "front right kick",
        "side right kick",
        "back fist",
        "front left kick",
    ]
    with pytest.raises(ClipImportError, match="no per-frame action labels"):
        import_file(store, DATA / "kinect_v2_laban/Ges01_wavehand.csv", "x", "dance",
                    segment_by_label=True)  # fmt: skip


def test_a_clip_without_a_tracked_body_is_refused(store: ClipStore) -> None:
    with pytest.raises(ClipImportError, match=r"Seq2_10\.csv: no frame .* tracked body"):
        import_file(store, PRECOG / "Seq2_10.csv", "empty", "taekwondo")
    assert len(store) == 0 and list(store.clips_dir.iterdir()) == []


def _write_fused(path: Path, clip: MotionClip, sensor: str = "fused") -> None:
    period_ns = round(1e9 / clip.fps)
    with RecordingWriter(path, [SensorInfo(sensor, KINECT_V2_DEPTH)], {"kind": "fused"}) as rec:
        for i in range(clip.frame_count):
            t = 5_000_000 + i * period_ns
            joints = clip.positions_m[i].copy()
            states = clip.tracking[i].copy()
            rec.write(SkeletonFrame(sensor, i, t, t, bool(states.any()), joints, states))


def test_fused_recording_import(store: ClipStore, tmp_path: Path) -> None:
    world = read_clip(ASSETS / "clips" / "Seq1_2.csv")
    path = tmp_path / "session_fused.mcap"
    _write_fused(path, world)
    [r] = import_file(store, path, "Session", "taekwondo", performer="student 4")
    clip, info = store.get(r.clip_id)
    assert (info.fps, info.frames, info.naming, info.source_format) == (
        30.0,
        world.frame_count,
        "fused",
        "fused recording",
    )
    assert_standard_form(clip)
    np.testing.assert_allclose(
        clip.positions_m, derive_clip(world).positions_m, atol=1e-6, equal_nan=True
    )
    raw = tmp_path / "raw.mcap"
    _write_fused(raw, world, sensor="front")
    with pytest.raises(ClipImportError, match=r"no 'fused' sensor .*dojo reconstruct"):
        import_file(store, raw, "raw", "taekwondo")


def test_clip_file_import(store: ClipStore, tmp_path: Path) -> None:
    [r] = import_file(store, PRECOG / "Seq1_4.csv", "orig", "taekwondo")
    copy = tmp_path / "exported.mcap"
    shutil.copy(store.path_of(r.clip_id), copy)
    [again] = import_file(store, copy, "copy", "taekwondo")
    assert again.status == "duplicate" and again.clip_id == r.clip_id


def test_folder_import_goes_past_a_bad_file(store: ClipStore, tmp_path: Path) -> None:
    folder = tmp_path / "incoming"
    (folder / "more").mkdir(parents=True)
    shutil.copy(PRECOG / "Seq1_1.csv", folder)
    shutil.copy(DATA / "kinect_v2_laban" / "Ges01_wavehand.csv", folder)
    shutil.copy(PRECOG / "Seq3_1.csv", folder / "more")
    (folder / "bad.csv").write_text("time;x;y\n1;2;3\n")
    bvh = (DATA / "cmu_131" / "131_01.bvh").read_text()
    (folder / "cut.bvh").write_text(bvh[: len(bvh) // 3].rsplit("\n", 2)[0] + "\n1 2 3\n")
    (folder / "README.md").write_text("not a clip")
    seen: list[tuple[int, int, str, str]] = []
    summary = import_folder(
        store,
        folder,
        style="taekwondo",
        title="Batch",
        progress=lambda done, total, p, outcome: seen.append((done, total, p.name, outcome)),
    )
    assert [s[:3] for s in seen] == [
        (1, 5, "Ges01_wavehand.csv"),
        (2, 5, "Seq1_1.csv"),
        (3, 5, "bad.csv"),
        (4, 5, "cut.bvh"),
        (5, 5, "Seq3_1.csv"),
    ]
    assert sorted(r.title for r in summary.imported) == [
        "Batch — Ges01_wavehand",
        "Batch — Seq1_1",
        "Batch — Seq3_1",
    ]
    failed = {p.name: why for p, why in summary.failed}
    assert set(failed) == {"bad.csv", "cut.bvh"}
    assert "unknown clip format" in failed["bad.csv"]
    assert "line" in failed["cut.bvh"]
    assert "2 failed" in summary.to_text() and "bad.csv" in summary.to_text()
    assert len(store) == 3
    again = import_folder(store, folder, style="taekwondo", title="Batch")
    assert len(again.duplicates) == 3 and not again.imported and len(again.failed) == 2


def test_seeding_imports_each_entry_once(store: ClipStore, tmp_path: Path) -> None:
    path = tmp_path / "Seq1_3.csv"
    shutil.copy(PRECOG / "Seq1_3.csv", path)
    items = [
        SeedClip(path, "Front kick", "taekwondo", "P3", start_s=5.233, end_s=6.8,
                 name="front-kick", action=3),
        SeedClip(path, "Left punch", "taekwondo", "P3", start_s=2.167, end_s=2.9,
                 name="left-punch", action=2),
        SeedClip(tmp_path / "gone.csv", "Gone", "taekwondo"),
    ]  # fmt: skip
    summary = seed_from(store, items, fingerprint="v1")
    assert summary is not None and len(summary.imported) == 2
    assert [p.name for p, _ in summary.failed] == ["gone.csv"]
    kick = store.info(store.resolve_id("front-kick"))
    assert (kick.name, kick.segment_label, kick.segment_name) == (
        "front-kick",
        3,
        "front right kick",
    )
    assert (kick.trim_start_s, kick.trim_end_s, kick.performer) == (5.233, 6.8, "P3")
    store.remove(kick.id)
    again = seed_from(store, items[:2], fingerprint="v1")  # the failure kept v1 unrecorded
    assert again is not None and not again.imported and len(again.skipped) == 2
    assert store.find_name("front-kick") is None  # a removed bundled clip stays removed
    assert store.meta_value("seed_fingerprint") == "v1"
    assert seed_from(store, items, fingerprint="v1") is None  # same catalog: nothing looked at
    lengths = clip_resolver(store.data_dir)
    punch = store.info(store.resolve_id("left-punch"))
    assert lengths("left-punch") == lengths(punch.id) == punch.duration_s == 22 / 30
    assert lengths("front-kick") is None
    with pytest.raises(StoreError, match="'left-punch' is taken"):
        import_file(store, PRECOG / "Seq1_4.csv", "x", "taekwondo", name="left-punch")


def test_bundled_catalog_seeds_a_fresh_library(tmp_path: Path) -> None:
    pytest.importorskip("content.catalog")
    with ClipStore(tmp_path / "fresh") as fresh:
        summary = ensure_builtin(fresh)
        assert summary is not None and not summary.failed and summary.imported
        infos = fresh.list()
        assert len(infos) == len(summary.imported) and all(i.name for i in infos)
        assert {"dance", "taekwondo"} == {i.style for i in infos}
        for info in infos:
            assert_standard_form(fresh.get(info.id)[0])
        assert ensure_builtin(fresh) is None


# ----------------------------------------------------------------------------- C3D


def _write_c3d(
    path: Path,
    labels: Sequence[str],
    points_m: np.ndarray,
    *,
    rate: float = 30.0,
    units: str = "mm",
    z_up: bool = True,
) -> None:
    """``points_m``: ``(T, N, 3)`` in our world frame (y up), written as a lab would."""
    pts = np.asarray(points_m, dtype=np.float64)
    if z_up:  # a z-up lab frame: x_lab = x, y_lab = -z, z_lab = y
        pts = np.stack([pts[..., 0], -pts[..., 2], pts[..., 1]], axis=-1)
    scale = {"mm": 1000.0, "m": 1.0}[units]
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [rate]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(labels)
    c["parameters"]["POINT"]["UNITS"]["value"] = [units]
    data = np.ones((4, pts.shape[1], pts.shape[0]))
    data[:3] = np.transpose(pts * scale, (2, 1, 0))
    c["data"]["points"] = data
    c.write(str(path))


V1_JOINTS = [j for j in Joint if j not in (J.Neck, J.HandTipLeft, J.HandTipRight,
                                         J.ThumbLeft, J.ThumbRight)]  # fmt: skip


def test_c3d_with_joint_named_points(tmp_path: Path, store: ClipStore) -> None:
    clip = read_clip(ASSETS / "clips" / "Seq3_1.csv")
    mangled = [j.name.upper() if k % 2 else f"Sub:{j.name[:5]}_{j.name[5:]}".lower()
               for k, j in enumerate(V1_JOINTS)]  # fmt: skip
    path = tmp_path / "kicks.c3d"
    _write_c3d(path, mangled, clip.positions_m[:, V1_JOINTS])
    got = load_c3d(path)
    assert (got.units, got.up_axis, got.marker_set) == ("mm", "+z", "joint_names")
    assert got.clip.fps == 30.0
    np.testing.assert_allclose(
        got.clip.positions_m[:, V1_JOINTS], clip.positions_m[:, V1_JOINTS], atol=1e-5,
        equal_nan=True,
    )  # fmt: skip
    assert np.array_equal(got.clip.tracking[:, V1_JOINTS], clip.tracking[:, V1_JOINTS])
    assert (got.clip.tracking[:, J.Neck][clip.tracking[:, J.Head] > 0] == INFERRED).all()
    [r] = import_file(store, path, "C3D kicks", "taekwondo")
    stored, info = store.get(r.clip_id)
    assert_standard_form(stored)
    assert (info.source_format, info.units, info.naming) == ("c3d", "mm", "joint_names")
    np.testing.assert_allclose(
        stored.positions_m[:, V1_JOINTS], derive_clip(clip).positions_m[:, V1_JOINTS],
        atol=1e-4, equal_nan=True,
    )  # fmt: skip
    # The same points under other names, with a map; y up and metres this time.
    other = tmp_path / "mapped.c3d"
    names = [f"M{k:02d}" for k in range(len(V1_JOINTS))]
    _write_c3d(other, names, clip.positions_m[:, V1_JOINTS], units="m", z_up=False)
    mapping = {n: j.name for n, j in zip(names, V1_JOINTS, strict=True)}
    mapped = load_c3d(other, joint_map=mapping)
    assert (mapped.up_axis, mapped.units, mapped.marker_set) == ("+y", "m", "joint_map")
    np.testing.assert_allclose(mapped.clip.positions_m, got.clip.positions_m, atol=1e-5,
                               equal_nan=True)  # fmt: skip
    with pytest.raises(ClipReadError, match="'Elbow', which is no Kinect v2 joint"):
        load_c3d(other, joint_map={"M00": "Elbow"})
    with pytest.raises(ClipReadError, match="'Z99', which is not in the file"):
        load_c3d(other, joint_map={"Z99": "Head"})


def _pig_frame(arms_down: bool) -> tuple[dict[str, list[float]], dict[Joint, list[float]]]:
    """Plug-in Gait markers on a body whose joint centres are known (y up, facing +z)."""
    true: dict[Joint, list[float]] = {
        J.HipLeft: [0.09, 0.90, 0.0],
        J.HipRight: [-0.09, 0.90, 0.0],
        J.SpineBase: [0.0, 0.90, 0.0],
        J.KneeLeft: [0.09, 0.50, 0.0],
        J.KneeRight: [-0.09, 0.50, 0.0],
        J.AnkleLeft: [0.09, 0.08, 0.0],
        J.AnkleRight: [-0.09, 0.08, 0.0],
        J.FootLeft: [0.10, 0.02, 0.15],
        J.FootRight: [-0.10, 0.02, 0.15],
        J.ShoulderLeft: [0.18, 1.45, 0.0],
        J.ShoulderRight: [-0.18, 1.45, 0.0],
        J.SpineShoulder: [0.0, 1.49, -0.01],
        J.Head: [0.0, 1.70, 0.0],
    }
    m: dict[str, list[float]] = {
        # pelvis 0.25 m wide: hips 30% of that below, 14% in and 22% behind each ASIS
        "LASI": [0.125, 0.975, 0.055],
        "RASI": [-0.125, 0.975, 0.055],
        "LPSI": [0.05, 0.975, -0.10],
        "RPSI": [-0.05, 0.975, -0.10],
        "C7": [0.0, 1.50, -0.08],
        "CLAV": [0.0, 1.48, 0.06],
        "T10": [0.0, 1.25, -0.10],
        "STRN": [0.0, 1.25, 0.08],
        "LFHD": [0.06, 1.70, 0.08],
        "RFHD": [-0.06, 1.70, 0.08],
        "LBHD": [0.06, 1.70, -0.08],
        "RBHD": [-0.06, 1.70, -0.08],
    }
    for side, sign in (("L", 1.0), ("R", -1.0)):
        s = "Left" if side == "L" else "Right"
        knee, ankle, shoulder = true[J[f"Knee{s}"]], true[J[f"Ankle{s}"]], true[J[f"Shoulder{s}"]]
        m[f"{side}KNE"] = [knee[0] + sign * KNEE_INSET_M, knee[1], knee[2]]
        m[f"{side}THI"] = [knee[0] + sign * 0.07, 0.70, 0.0]
        m[f"{side}ANK"] = [ankle[0] + sign * ANKLE_INSET_M, ankle[1], ankle[2]]
        m[f"{side}TIB"] = [ankle[0] + sign * 0.06, 0.30, 0.0]
        m[f"{side}HEE"] = [ankle[0], 0.03, -0.06]
        m[f"{side}TOE"] = true[J[f"Foot{s}"]]
        m[f"{side}SHO"] = [shoulder[0], shoulder[1] + SHOULDER_DROP_M, shoulder[2]]
        if arms_down:
            elbow = [sign * 0.20, 1.17, 0.0]
            wrist = [sign * 0.21, 0.92, 0.0]
            m[f"{side}ELB"] = [elbow[0] + sign * ELBOW_INSET_M, elbow[1], elbow[2]]
        else:  # T-pose: along the shoulder line the elbow marker is taken as it is
            elbow = [sign * 0.46, 1.45, 0.0]
            wrist = [sign * 0.72, 1.45, 0.0]
            m[f"{side}ELB"] = elbow
        m[f"{side}WRA"] = [wrist[0], wrist[1], wrist[2] + 0.03]
        m[f"{side}WRB"] = [wrist[0], wrist[1], wrist[2] - 0.03]
        m[f"{side}FIN"] = [wrist[0] + sign * 0.02, wrist[1] - (0.08 if arms_down else 0), 0.0]
        true[J[f"Elbow{s}"]] = elbow
        true[J[f"Wrist{s}"]] = wrist
        true[J[f"Hand{s}"]] = m[f"{side}FIN"]
    return m, true


def test_c3d_plug_in_gait_markers_to_joint_centres(tmp_path: Path, store: ClipStore) -> None:
    frames = [_pig_frame(arms_down=False), _pig_frame(arms_down=True)] * 10
    labels = list(frames[0][0])
    points = np.array([[f[0][name] for name in labels] for f in frames])
    offset = np.array([1.5, 0.0, -0.7])  # somewhere in the lab
    path = tmp_path / "pig.c3d"
    _write_c3d(path, [f"Jane:{n}" for n in labels], points + offset, rate=100.0)
    got = load_c3d(path)
    assert (got.marker_set, got.up_axis, got.clip.fps) == ("plug_in_gait", "+z", 100.0)
    for k, (_, true) in enumerate(frames[:2]):
        for joint, where in true.items():
            np.testing.assert_allclose(
                got.clip.positions_m[k, joint] - offset, where, atol=3e-3, err_msg=joint.name
            )
        assert got.clip.tracking[k, J.SpineMid] == INFERRED
        assert got.clip.tracking[k, J.KneeLeft] == TRACKED
        assert got.clip.tracking[k, J.ThumbLeft] == 0
    assert "Bell" in got.joint_sources["HipLeft"]
    [r] = import_file(store, path, "T-pose", "dance")
    assert_standard_form(store.get(r.clip_id)[0])
    # Told the axis, a y-up file reads the same; without the pelvis it cannot be placed.
    y_up = tmp_path / "pig_y.c3d"
    _write_c3d(y_up, labels, points, rate=100.0, z_up=False)
    same = load_c3d(y_up, up_axis="y")
    np.testing.assert_allclose(same.clip.positions_m, got.clip.positions_m - offset, atol=1e-4,
                               equal_nan=True)  # fmt: skip


def test_c3d_without_usable_markers(tmp_path: Path) -> None:
    path = tmp_path / "odd.c3d"
    _write_c3d(path, ["FOO", "BAR", "LASI"], np.full((3, 3, 3), 1.0))
    with pytest.raises(UnknownMarkerSetError) as err:
        load_c3d(path)
    text = str(err.value)
    for expected in ("odd.c3d", "FOO, BAR, LASI", "SpineBase", "Plug-in Gait", "joint_map"):
        assert expected in text
    broken = tmp_path / "broken.c3d"
    broken.write_bytes(b"\x02\x50" + b"\x00" * 40)
    with pytest.raises(MalformedFileError, match=r"broken\.c3d: is not a readable C3D file"):
        load_c3d(broken)


# ----------------------------------------------------------------------------- CLI


def _cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="dojo")
    add_expert_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    code: int = args.func(args)
    return code


@pytest.mark.parametrize("action", ["import", "list", "edit", "remove"])
def test_expert_commands_have_help(action: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        _cli(["expert", action, "--help"])
    assert exit_info.value.code == 0
    assert f"usage: dojo expert {action}" in capsys.readouterr().out


def test_expert_cli(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("DOJO_DATA_DIR", str(tmp_path / "not_this_one"))
    lib = ["--data-dir", str(tmp_path / "lib"), "--no-builtin"]
    kicks = str(PRECOG / "Seq1_1.csv")
    assert _cli(["expert", "import", kicks, "--title", "Kicks", "--style", "taekwondo", *lib]) == 0
    out = capsys.readouterr().out
    assert out.startswith("imported ") and "'Kicks'" in out
    clip_id = out.split()[1]
    assert _cli(["expert", "import", kicks, "--title", "Again", "--style", "taekwondo",
                 *lib]) == 0  # fmt: skip
    assert f"already in the library as {clip_id}" in capsys.readouterr().out
    argv = ["expert", "import", kicks, "--title", "K", "--style", "taekwondo",
            "--segment-by-label", "--mirror", "--json", *lib]  # fmt: skip
    assert _cli(argv) == 0
    segments = json.loads(capsys.readouterr().out)
    assert [s["segment_name"] for s in segments][-1] == "front left kick"

    assert _cli(["expert", "list", "--json", "--style", "taekwondo", *lib]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert len(listed) == 6 and {"id", "title", "source_sha256", "file_name"} <= set(listed[0])
    assert _cli(["expert", "list", "--style", "dance", *lib]) == 0
    assert "the library is empty" in capsys.readouterr().out
    assert _cli(["expert", "list", *lib]) == 0
    table = capsys.readouterr().out
    assert table.splitlines()[0].split()[:3] == ["ID", "STYLE", "TITLE"] and clip_id in table

    argv = ["expert", "edit", clip_id[:6], "--title", "Short", "--start", "1", "--end", "2.5",
            "--mirror", *lib]  # fmt: skip
    assert _cli(argv) == 0
    assert "updated" in capsys.readouterr().out
    with ClipStore(tmp_path / "lib") as store:
        info = store.info(clip_id)
        assert (info.title, info.frames, info.mirrored) == ("Short", 45, True)
    with pytest.raises(UserError, match="outside the clip"):
        _cli(["expert", "edit", clip_id, "--end", "99", *lib])
    with pytest.raises(UserError, match="nothing to change"):
        _cli(["expert", "edit", clip_id, *lib])

    monkeypatch.setattr("sys.stdin.isatty", lambda: False)
    with pytest.raises(UserError, match="pass --yes"):
        _cli(["expert", "remove", clip_id, *lib])
    assert _cli(["expert", "remove", clip_id, "--yes", *lib]) == 0
    assert f"removed {clip_id}" in capsys.readouterr().out
    with pytest.raises(UserError, match=f"no clip '{clip_id}'"):
        _cli(["expert", "remove", clip_id, "--yes", *lib])

    bad = tmp_path / "bad.csv"
    bad.write_text("nothing useful\n")
    with pytest.raises(UserError, match=r"bad\.csv, line 1: unknown clip format") as err:
        _cli(["expert", "import", str(bad), "--title", "x", "--style", "dance", *lib])
    assert "\n" not in str(err.value)
    assert "C3D (.c3d)" in str(err.value) and "(.mcap)" in str(err.value)  # every format
    with pytest.raises(UserError, match="--title is required"):
        _cli(["expert", "import", kicks, "--style", "dance", *lib])
    assert not (tmp_path / "not_this_one").exists()


def test_expert_cli_joint_map_and_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    clip = read_clip(ASSETS / "clips" / "Seq1_2.csv")
    folder = tmp_path / "c3d"
    folder.mkdir()
    names = [f"P{k}" for k in range(len(V1_JOINTS))]
    _write_c3d(folder / "a.c3d", names, clip.positions_m[:, V1_JOINTS])
    (folder / "b.c3d").write_bytes(b"junk")
    jmap = tmp_path / "map.toml"
    jmap.write_text("[joints]\n" + "".join(f'{n} = "{j.name}"\n' for n, j in
                                           zip(names, V1_JOINTS, strict=True)))  # fmt: skip
    lib = ["--data-dir", str(tmp_path / "lib"), "--no-builtin"]
    argv = ["expert", "import", str(folder), "--style", "taekwondo", "--joint-map", str(jmap)]
    assert _cli([*argv, *lib]) == 1  # one file failed
    captured = capsys.readouterr()
    assert "1 imported, 0 already in the library, 1 failed" in captured.out
    assert "b.c3d" in captured.out and "[2/2] b.c3d: failed" in captured.err
    bad_map = tmp_path / "bad.toml"
    bad_map.write_text("P0 = 3\n")
    with pytest.raises(UserError, match=r"bad\.toml: joint map values"):
        _cli([*argv[:-1], str(bad_map), *lib])
