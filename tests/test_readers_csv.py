"""Kinect v2 CSV and PRECOG (Kinect v1) CSV readers on the real recordings."""

from __future__ import annotations

import warnings
from functools import cache
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from capture.clip import MotionClip
from capture.skeleton import INFERRED, JOINT_COUNT, NOT_TRACKED, TRACKED, Joint
from expert_db.errors import ClipReadWarning
from expert_db.kinect_csv import KinectCsvImport, load_kinect_v2_csv
from expert_db.kinect_world import MIN_FLOOR_FRAME_FRACTION
from expert_db.precog_csv import PRECOG_FPS, PRECOG_LABEL_NAMES, load_precog_csv, read_precog_csv
from expert_db.readers import read_clip

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
KINECT_FILES = sorted((DATA / "kinect_v2_laban").glob("*.csv"))
PRECOG_FILES = sorted((DATA / "precog_fight").glob("*.csv"))
EMPTY_PRECOG = {"Seq2_10.csv", "Seq4_10.csv"}
pytestmark = pytest.mark.skipif(not (KINECT_FILES and PRECOG_FILES), reason="data not found")

# A plausible adult thigh (0.3-0.6 m) less a margin: Kinect v2 places its hip joints high, so
# its thighs come out short (0.297 m median in Ges02).
THIGH_RANGE_M = (0.28, 0.60)
SIDE_TOLERANCE = 0.10
MIN_TRACKED_FRAMES = 10  # fewer bone samples than this say nothing about the length
# Action order per sequence, the same for every performer (data/README.md).
SEQUENCE_ACTIONS = {
    1: [1, 2, 5, 6, 3],
    2: [1, 6, 2, 5, 3],
    3: [1, 4, 6, 7, 3],
    4: [7, 2, 5, 6, 4],
    5: [7, 5, 1, 4, 6],
    6: [7, 5, 3, 8, 6],
}
MISSING_IN_V1 = (
    Joint.Neck,
    Joint.HandTipLeft,
    Joint.ThumbLeft,
    Joint.HandTipRight,
    Joint.ThumbRight,
)


@cache
def _kinect(path: Path) -> KinectCsvImport:
    return load_kinect_v2_csv(path)


@cache
def _precog(path: Path) -> MotionClip:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ClipReadWarning)
        return read_precog_csv(path)


def _raw_kinect(path: Path) -> npt.NDArray[np.float64]:
    rows = [ln.rstrip().rstrip(",").split(",") for ln in path.read_text().splitlines()]
    return np.array([r for r in rows if r != [""]], dtype=np.float64)


def _thighs(clip: MotionClip) -> list[float]:
    out = []
    for hip, knee in ((Joint.HipLeft, Joint.KneeLeft), (Joint.HipRight, Joint.KneeRight)):
        ok = (clip.tracking[:, hip] == TRACKED) & (clip.tracking[:, knee] == TRACKED)
        if ok.sum() < MIN_TRACKED_FRAMES:
            return []
        lengths = np.linalg.norm(clip.positions_m[ok, hip] - clip.positions_m[ok, knee], axis=-1)
        out.append(float(np.median(lengths)))
    return out


def _assert_thighs_plausible(clip: MotionClip) -> None:
    thighs = _thighs(clip)
    assert len(thighs) == 2, "too few frames with both hip and knee tracked"
    lo, hi = THIGH_RANGE_M
    assert all(lo <= t <= hi for t in thighs), thighs
    assert abs(thighs[0] - thighs[1]) <= SIDE_TOLERANCE * max(thighs)


# --------------------------------------------------------------------- Kinect v2


@pytest.mark.parametrize("path", KINECT_FILES, ids=[p.name for p in KINECT_FILES])
def test_every_kinect_v2_file_loads(path: Path) -> None:
    imp = _kinect(path)
    clip = imp.clip
    raw = _raw_kinect(path)
    assert clip.frame_count == len(raw)
    assert clip.positions_m.shape == (len(raw), JOINT_COUNT, 3)
    assert clip.metadata.skeleton_naming == "kinect_v2"
    # Timestamps: 100 ns ticks -> ns, kept per frame; the rate is about 30 fps.
    np.testing.assert_array_equal(imp.timestamps_ns, raw[:, 0].astype(np.int64) * 100)
    assert imp.timestamps_ns.dtype == np.int64
    assert 29.0 < clip.fps < 31.0
    # States kept; untracked joints NaN, the others finite.
    states = raw[:, 1:].reshape(-1, JOINT_COUNT, 4)[..., 3]
    np.testing.assert_array_equal(clip.tracking, states.astype(np.uint8))
    seen = clip.tracking > NOT_TRACKED
    assert np.isfinite(clip.positions_m[seen]).all()
    assert np.isnan(clip.positions_m[~seen]).all()
    # Camera -> world is a turn about y plus a lift: x and z flip, y shifts by a constant.
    cam = raw[:, 1:].reshape(-1, JOINT_COUNT, 4)[..., :3]
    world = clip.positions_m
    np.testing.assert_allclose(world[seen][:, [0, 2]], -cam[seen][:, [0, 2]], atol=1e-6)
    lift = world[seen][:, 1] - cam[seen][:, 1]
    np.testing.assert_allclose(lift, -imp.floor.floor_y_m, atol=1e-5)


@pytest.mark.parametrize("path", KINECT_FILES, ids=[p.name for p in KINECT_FILES])
def test_kinect_v2_floor_and_body_are_plausible(path: Path) -> None:
    imp = _kinect(path)
    clip = imp.clip
    p = clip.positions_m
    spine = clip.tracking[:, Joint.SpineBase] == TRACKED
    spine_height = float(np.median(p[spine, Joint.SpineBase, 1]))
    assert 0.6 <= spine_height <= 1.1
    # The performer faces the sensor, so in the world their left is on +x (they face +z).
    left = clip.tracking[:, Joint.ShoulderLeft] == TRACKED
    right = clip.tracking[:, Joint.ShoulderRight] == TRACKED
    both = left & right
    across = np.median(p[both, Joint.ShoulderLeft] - p[both, Joint.ShoulderRight], axis=0)
    assert across[0] > 0.2
    assert np.cross(across, [0.0, 1.0, 0.0])[2] > 0.2
    if path.name.startswith("Ges"):
        # Whole body in view: the floor comes from the tracked feet, which stand on it.
        assert imp.floor.source == "tracked feet"
        feet = [Joint.FootLeft, Joint.FootRight]
        assert abs(float(np.nanmedian(np.nanmin(p[:, feet, 1], axis=1)))) < 0.05
        _assert_thighs_plausible(clip)


def test_close_range_kinect_clip_with_the_legs_out_of_view() -> None:
    imp = _kinect(DATA / "kinect_v2_laban" / "KinectReader_joints.csv")
    clip = imp.clip
    tracked_feet = np.any(clip.tracking[:, [Joint.FootLeft, Joint.FootRight]] == TRACKED, axis=1)
    assert 0 < tracked_feet.sum() < MIN_FLOOR_FRAME_FRACTION * clip.frame_count
    # Too few tracked feet to trust: the floor comes from the inferred ones, with a note.
    assert imp.floor.source == "inferred feet"
    assert any("floor" in w for w in clip.metadata.warnings)
    inferred_knees = clip.tracking[:, Joint.KneeLeft] == INFERRED
    assert inferred_knees.mean() > 0.8
    assert np.isfinite(clip.positions_m[inferred_knees, Joint.KneeLeft]).all()
    # The person is closer (about 1.3 m) than in the gesture clips (about 2.7 m).
    assert -1.5 < float(np.nanmedian(clip.positions_m[:, Joint.SpineBase, 2])) < -1.1
    _assert_thighs_plausible(clip)


def test_kinect_v2_frame_rate_override_keeps_timestamps() -> None:
    path = DATA / "kinect_v2_laban" / "Ges01_wavehand.csv"
    imp = load_kinect_v2_csv(path, fps=30.0)
    assert imp.clip.fps == 30.0
    np.testing.assert_array_equal(imp.timestamps_ns, _kinect(path).timestamps_ns)
    assert imp.dropped_frames == _kinect(path).dropped_frames > 0


def test_kinect_v2_synthetic_file_is_placed_in_the_world(tmp_path: Path) -> None:
    def line(tick: int, foot_y: float) -> str:
        values = []
        for j in range(JOINT_COUNT):
            x, y, z = 0.01 * j, -0.5 + 0.02 * j, 2.0 + 0.001 * j
            if j in (Joint.FootLeft, Joint.FootRight):
                y = foot_y
            state = 0 if j == Joint.HandTipLeft else 2
            values += [f"{x}", f"{y}", f"{z}", f"{state}"]
        return f"{tick}," + ",".join(values) + ","

    path = tmp_path / "synthetic.csv"
    path.write_text("\n".join(line(1000 + 333333 * k, -1.2) for k in range(40)) + "\n")
    imp = load_kinect_v2_csv(path)
    assert imp.clip.fps == 30.0
    assert imp.floor.floor_y_m == pytest.approx(-1.2)
    p = imp.clip.positions_m
    j = Joint.ElbowRight
    np.testing.assert_allclose(
        p[0, j], [-0.01 * j, -0.5 + 0.02 * j + 1.2, -(2.0 + 0.001 * j)], atol=1e-6
    )
    np.testing.assert_allclose(p[:, Joint.FootLeft, 1], 0.0, atol=1e-6)
    assert np.isnan(p[:, Joint.HandTipLeft]).all()
    assert imp.dropped_frames == 0 and imp.clip.metadata.warnings == ()
    assert read_clip(path).frame_count == 40


# --------------------------------------------------------------------- PRECOG


@pytest.mark.parametrize("path", PRECOG_FILES, ids=[p.name for p in PRECOG_FILES])
def test_every_precog_file_loads(path: Path) -> None:
    clip = _precog(path)
    lines = [ln for ln in path.read_text().splitlines()[1:] if ln.strip()]
    assert clip.frame_count == len(lines)
    assert clip.fps == PRECOG_FPS == 30.0
    meta = clip.metadata
    assert meta.skeleton_naming == "kinect_v1_precog"
    assert meta.performer == path.stem.split("_")[1]
    assert meta.labels is not None and len(meta.labels) == clip.frame_count
    assert meta.labels == tuple(int(ln.rsplit(";", 1)[1]) for ln in lines)
    assert meta.label_names == PRECOG_LABEL_NAMES
    assert meta.label_names[3] == "front right kick"
    for j in MISSING_IN_V1:
        assert np.all(clip.tracking[:, j] == NOT_TRACKED)
        assert np.isnan(clip.positions_m[:, j]).all()
    # The labelled actions come in the sequence's documented order.
    sequence = int(path.stem.split("_")[0].removeprefix("Seq"))
    # (Single unlabelled frames sometimes split an action: runs are joined across them.)
    labels = np.array(meta.labels)
    actions = labels[labels != 0]
    order = actions[np.r_[True, actions[1:] != actions[:-1]]]
    assert [int(a) for a in order] == SEQUENCE_ACTIONS[sequence]
    if path.name in EMPTY_PRECOG:
        return
    assert clip.tracked_frame_count == clip.frame_count
    _assert_thighs_plausible(clip)
    p = clip.positions_m
    # Left is the performer's own: facing the sensor, their left shoulder is on +x.
    across = np.median(p[:, Joint.ShoulderLeft] - p[:, Joint.ShoulderRight], axis=0)
    assert across[0] > 0.15
    standing = labels == 0
    # Within 10 cm: the floor is one level per clip, the sensor's tilt is not corrected.
    feet = np.nanmin(p[standing][:, [Joint.FootLeft, Joint.FootRight], 1], axis=1)
    assert abs(float(np.median(feet))) < 0.10
    spine = float(np.median(p[standing, Joint.SpineBase, 1]))
    assert 0.7 <= spine <= 1.2


def _rise(clip: MotionClip, action: int, joint: int) -> float:
    labels = np.array(clip.metadata.labels)
    y = clip.positions_m[:, joint, 1]
    # A high percentile, not the maximum: Kinect swaps the ankles for single frames.
    return float(np.percentile(y[labels == action], 95) - np.median(y[labels == 0]))


@pytest.mark.parametrize(
    ("action", "kicking", "standing"),
    [(3, Joint.AnkleRight, Joint.AnkleLeft), (4, Joint.AnkleLeft, Joint.AnkleRight)],
    ids=["front_right_kick", "front_left_kick"],
)
def test_front_kicks_raise_the_named_leg(action: int, kicking: int, standing: int) -> None:
    rises = []
    for path in PRECOG_FILES:
        clip = _precog(path)
        labels = clip.metadata.labels
        if path.name in EMPTY_PRECOG or labels is None or action not in labels:
            continue
        kick, other = _rise(clip, action, kicking), _rise(clip, action, standing)
        assert kick > 0.3 and other < 0.2 and kick - other > 0.25, (path.name, kick, other)
        rises.append(kick)
    assert len(rises) >= 20
    assert float(np.median(rises)) > 0.5


@pytest.mark.parametrize("name", sorted(EMPTY_PRECOG))
def test_all_zero_precog_files_give_an_empty_clip_and_a_warning(name: str) -> None:
    path = DATA / "precog_fight" / name
    with pytest.warns(ClipReadWarning, match=name):
        imp = load_precog_csv(path)
    clip = imp.clip
    assert clip.frame_count > 200
    assert clip.tracked_frame_count == 0
    assert np.all(clip.tracking == NOT_TRACKED)
    assert np.isnan(clip.positions_m).all()
    assert imp.empty_frames == clip.frame_count
    assert imp.floor.source == "none"
    assert any(name in w and "no body" in w for w in clip.metadata.warnings)
    assert clip.metadata.labels is not None and set(clip.metadata.labels) > {0}
    with pytest.warns(ClipReadWarning):
        assert read_clip(path).tracked_frame_count == 0


def test_precog_partly_empty_file_is_noted(tmp_path: Path) -> None:
    src = DATA / "precog_fight" / "Seq5_3.csv"
    lines = src.read_text().splitlines()
    zero = ";".join(["0 0 0"] * 20) + ";0"
    path = tmp_path / "Seq5_3.csv"
    path.write_text("\n".join([lines[0], zero, zero, *lines[1:]]) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        clip = read_clip(path)
    assert clip.frame_count == len(lines) + 1
    assert clip.tracked_frame_count == clip.frame_count - 2
    assert np.isnan(clip.positions_m[:2]).all()
    assert any("2 of" in w for w in clip.metadata.warnings)
    np.testing.assert_allclose(clip.positions_m[2:], _precog(src).positions_m, atol=1e-6)
