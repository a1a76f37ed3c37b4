"""The clip report (coverage, bones, glitches), the preview, and ``dojo expert show``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import ASSETS, DATA

from capture.clip import MotionClip, clip_from_positions
from capture.poses import t_pose_joints
from capture.skeleton import BONES, JOINT_NAMES
from capture.skeleton import Joint as J
from expert_db.clip_report import (
    BODY_SPEED_LIMIT_M_S,
    DISTAL_SPEED_LIMIT_M_S,
    clip_report,
    find_glitches,
    key_frames,
    render_preview,
)
from expert_db.readers import read_clip
from trainer.commands.expert_view import run_show
from trainer.errors import UserError

SALSA = DATA / "cmu_salsa"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def lead_09() -> MotionClip:
    return read_clip(SALSA / "60_09_scaled.bvh", fps=60.0)


@pytest.fixture(scope="module")
def kicks() -> MotionClip:
    return read_clip(ASSETS / "clips" / "Seq3_1.csv")


def _still_clip(frames: int = 90, fps: float = 30.0) -> MotionClip:
    pose = t_pose_joints()
    return clip_from_positions(np.repeat(pose[None], frames, axis=0), fps)


# ----------------------------------------------------------------------------- glitches


def test_finds_the_lead_foot_pop_in_60_09(lead_09: MotionClip) -> None:
    report = clip_report(lead_09)
    pops = [g for g in report.glitches if g.joint == "FootLeft" and g.first_frame > 100]
    assert len(pops) == 1
    pop = pops[0]
    # data/README.md: the foot jumps at frames 383-394.
    assert 380 <= pop.first_frame <= 386 and 392 <= pop.last_frame <= 396
    assert pop.peak_speed_m_s > 29.0
    assert pop.limit_m_s == DISTAL_SPEED_LIMIT_M_S
    assert all(383 - 5 <= g.first_frame <= 394 or g.first_frame <= 2 for g in report.glitches)


def test_the_follows_take_has_no_glitch() -> None:
    follow = read_clip(SALSA / "61_09_scaled.bvh", fps=60.0)
    assert clip_report(follow).glitches == ()


def test_glitch_limits_and_merging() -> None:
    clip = _still_clip()
    pos = clip.positions_m.copy()
    # A hand pops 0.8 m away for two frames (24 m/s out and back at 30 fps) ...
    pos[40:42, J.HandRight, 0] -= 0.8
    # ... a knee moves steadily at 9 m/s (under the 10 m/s limit) ...
    pos[:, J.KneeLeft, 2] += np.arange(len(pos)) * 9.0 / 30.0
    # ... and the head jumps 0.5 m once (15 m/s, over the body limit, under the hand's).
    pos[60:, J.Head, 1] += 0.5
    glitches = find_glitches(clip_from_positions(pos, clip.fps))
    assert [(g.joint, g.first_frame, g.last_frame) for g in glitches] == [
        ("HandRight", 39, 42),
        ("Head", 59, 60),
    ]
    hand, head = glitches
    assert hand.peak_speed_m_s == pytest.approx(24.0, rel=1e-4)
    assert hand.limit_m_s == DISTAL_SPEED_LIMIT_M_S
    assert head.peak_speed_m_s == pytest.approx(15.0, rel=1e-4)
    assert head.limit_m_s == BODY_SPEED_LIMIT_M_S


def test_missing_frames_are_no_glitch() -> None:
    pos = _still_clip().positions_m.copy()
    pos[20:30, J.FootLeft] = np.nan
    pos[30:, J.FootLeft] += 0.05  # reappears 5 cm away after a third of a second
    assert find_glitches(clip_from_positions(pos, 30.0)) == ()


# ----------------------------------------------------------------------------- report


def test_report_of_a_precog_clip(kicks: MotionClip) -> None:
    report = clip_report(kicks)
    assert report.frames == kicks.frame_count == 207
    assert report.fps == 30.0 and report.duration_s == pytest.approx(6.9)
    assert report.body_frames == 207
    cover = {c.joint: c for c in report.coverage}
    assert len(cover) == 25
    for c in report.coverage:
        assert c.tracked + c.inferred + c.missing == pytest.approx(1.0)
    for missing in ("Neck", "HandTipLeft", "ThumbRight"):
        assert cover[missing].missing == 1.0
    assert cover["KneeLeft"].tracked == 1.0
    bones = {b.bone: b for b in report.bones}
    assert len(bones) == len(BONES)
    assert bones["SpineShoulder->Neck"].median_m is None
    assert 0.30 < (bones["HipLeft->KneeLeft"].median_m or 0) < 0.45
    asym = {a.left: a for a in report.asymmetry}
    upper_arm = asym["ShoulderLeft->ElbowLeft"]
    assert upper_arm.right == "ShoulderRight->ElbowRight"
    assert upper_arm.difference_m == pytest.approx(upper_arm.left_m - upper_arm.right_m)
    assert upper_arm.asymmetry_pct > 5.0  # Kinect v1 places the two elbows differently
    assert report.labels["front right kick"] > 0
    assert sum(report.labels.values()) == 207


def test_report_of_a_kinect_v2_clip_counts_inferred_joints() -> None:
    clip = read_clip(DATA / "kinect_v2_laban" / "KinectReader_joints.csv")
    cover = {c.joint: c for c in clip_report(clip).coverage}
    # The close-range session: the feet are tracked in 8 of 371 frames.
    assert cover["FootLeft"].tracked == pytest.approx(8 / 371, abs=0.02)
    assert cover["FootLeft"].inferred > 0.5


def test_report_of_the_salsa_rig_is_symmetric(lead_09: MotionClip) -> None:
    report = clip_report(lead_09)
    thigh = next(b for b in report.bones if b.bone == "HipLeft->KneeLeft")
    assert thigh.median_m == pytest.approx(0.288, abs=0.002)
    assert max(a.asymmetry_pct for a in report.asymmetry) < 0.5


def test_report_dict_and_text(lead_09: MotionClip) -> None:
    report = clip_report(lead_09)
    doc = json.loads(json.dumps(report.to_dict(), allow_nan=False))
    assert doc["frames"] == 2575 and doc["fps"] == 60.0
    assert doc["limits_m_s"] == {"distal": DISTAL_SPEED_LIMIT_M_S, "body": BODY_SPEED_LIMIT_M_S}
    assert any(g["joint"] == "FootLeft" and g["first_frame"] >= 380 for g in doc["glitches"])
    text = report.to_text()
    assert "2575 frames at 60 fps" in text
    assert "FootLeft" in text and "m/s" in text
    for name in JOINT_NAMES:
        assert name in text


def test_report_of_an_empty_body_clip() -> None:
    clip = clip_from_positions(np.full((4, 25, 3), np.nan), 30.0)
    report = clip_report(clip)
    assert report.body_frames == 0 and report.glitches == ()
    assert all(c.missing == 1.0 for c in report.coverage)
    json.dumps(report.to_dict(), allow_nan=False)


# ----------------------------------------------------------------------------- preview


def test_key_frames_spread_over_the_clip(kicks: MotionClip) -> None:
    frames = key_frames(kicks, 6)
    assert len(frames) == 6 and frames == sorted(frames)
    # One per sixth of the clip.
    edges = np.linspace(0, kicks.frame_count, 7)
    for k, f in enumerate(frames):
        assert edges[k] - 1 <= f <= edges[k + 1]
    with pytest.raises(ValueError):
        key_frames(kicks, 0)


def test_key_frames_pass_over_glitches(lead_09: MotionClip) -> None:
    frames = key_frames(lead_09, 5)
    assert len(frames) == 5
    # The foot pop and the whole-body jump at 383-394 look extreme but are faults.
    assert not any(380 <= f <= 396 for f in frames)


def test_render_preview_writes_a_png(kicks: MotionClip, tmp_path: Path) -> None:
    out = render_preview(kicks, tmp_path / "kicks.png", n_poses=4)
    data = out.read_bytes()
    assert data.startswith(PNG_MAGIC)
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert width > height > 300  # four columns, two rows
    with pytest.raises(FileExistsError):
        render_preview(kicks, out)
    assert out.read_bytes() == data
    # A clip without a body still gives a picture saying so.
    empty = clip_from_positions(np.full((3, 25, 3), np.nan), 30.0)
    assert render_preview(empty, tmp_path / "empty.png").read_bytes().startswith(PNG_MAGIC)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.png", "kicks.png"]


# ----------------------------------------------------------------------------- command


class FakeStore:
    def __init__(self, clips: dict[str, MotionClip]) -> None:
        self.clips = clips

    def get(self, clip_id: str) -> tuple[MotionClip, dict[str, Any]]:
        if clip_id not in self.clips:
            raise KeyError(f"no clip {clip_id!r} in the library")
        return self.clips[clip_id], {"title": "kicks", "style": "taekwondo", "performer": "1"}


def _show_args(clip_id: str, **kw: Any) -> argparse.Namespace:
    args = {"json": False, "preview": None, "poses": 6, "force": False, "data_dir": None}
    args.update(kw)
    return argparse.Namespace(id=clip_id, **args)


def test_show_command_text_and_json(
    kicks: MotionClip, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store = FakeStore({"k1": kicks})
    assert run_show(_show_args("k1"), store=store) == 0
    text = capsys.readouterr().out
    assert "clip k1" in text and "title: kicks" in text and "Glitches" in text
    preview = tmp_path / "k1.png"
    assert run_show(_show_args("k1", json=True, preview=str(preview)), store=store) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["id"] == "k1" and doc["library"]["style"] == "taekwondo"
    assert doc["report"]["frames"] == 207 and doc["preview"] == str(preview)
    assert preview.read_bytes().startswith(PNG_MAGIC)


def test_show_command_keeps_an_existing_preview(kicks: MotionClip, tmp_path: Path) -> None:
    store = FakeStore({"k1": kicks})
    preview = tmp_path / "k1.png"
    preview.write_bytes(b"mine")
    with pytest.raises(UserError, match="--force"):
        run_show(_show_args("k1", preview=str(preview)), store=store)
    assert preview.read_bytes() == b"mine"
    assert run_show(_show_args("k1", preview=str(preview), force=True), store=store) == 0
    assert preview.read_bytes().startswith(PNG_MAGIC)
    with pytest.raises(UserError, match="no clip 'zz'"):
        run_show(_show_args("zz"), store=store)


def test_show_command_with_the_real_library(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store_module = pytest.importorskip("expert_db.store")
    importer = pytest.importorskip("expert_db.importer")
    store = store_module.ClipStore(tmp_path / "library")
    try:
        importer.import_file(store, ASSETS / "clips" / "Seq3_1.csv", "kicks", "taekwondo")
        clip_id = store.list()[0].id
        assert run_show(_show_args(clip_id[:6], json=True), store=store) == 0
    finally:
        store.close()
    doc = json.loads(capsys.readouterr().out)
    assert doc["id"] == clip_id and doc["library"]["title"] == "kicks"
    # The library stores clips standardized; the report sees the same frames.
    assert doc["report"]["frames"] == 207
