"""The UI's plain-data side: snapshots, limb levels, key help (no pygame needed)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from capture.poses import standing_pose, t_pose_joints
from scoring.features import FEATURE_NAMES
from trainer.ui.keys import help_line, key_help
from trainer.ui.snapshots import (
    FAIR_PCT,
    GOOD_PCT,
    LIMBS,
    Command,
    MenuSnapshot,
    PracticeSnapshot,
    ResultsSnapshot,
    Snapshot,
    TPoseSnapshot,
    limb_level,
    screen_name,
)


def _practice(**kw: object) -> PracticeSnapshot:
    base: dict[str, object] = dict(
        routine_title="Taegeuk Il Jang",
        time_s=1.0,
        duration_s=30.0,
        expert_joints=standing_pose(),
        student_joints=t_pose_joints(),
        limb_pct=dict.fromkeys(LIMBS, 90.0),
        similarity_pct=90.0,
        lag_ms=200.0,
        paused=False,
        mirror=False,
        tempo=1.0,
    )
    base.update(kw)
    return PracticeSnapshot(**base)  # type: ignore[arg-type]


def test_limbs_are_the_scoring_features() -> None:
    assert LIMBS == FEATURE_NAMES


@pytest.mark.parametrize(
    ("pct", "level"),
    [
        (100.0, "good"),
        (90.0, "good"),
        (89.99, "fair"),
        (50.0, "fair"),
        (49.99, "warning"),
        (0.0, "warning"),
        (math.nan, "unknown"),
        (None, "unknown"),
        (math.inf, "unknown"),
    ],
)
def test_limb_level_thresholds(pct: float | None, level: str) -> None:
    assert limb_level(pct) == level


def test_limb_levels_are_the_one_scales() -> None:
    """The window's levels are trainer.score_levels': good is nine to one a right move on
    the student's scale, fair more likely right than wrong."""
    from trainer.score_levels import FAIR, GOOD

    assert (GOOD_PCT, FAIR_PCT) == (GOOD.min_pct, FAIR.min_pct) == (90.0, 50.0)
    assert limb_level(89.9) == "fair" and limb_level(49.9) == "warning"


def test_joints_are_copied_read_only() -> None:
    joints = t_pose_joints().astype(np.float32)
    snap = TPoseSnapshot(joints, 0.5, 2.0, "hold still")  # type: ignore[arg-type]
    assert snap.student_joints is not None
    assert snap.student_joints.dtype == np.float64
    joints[0, 0] = 99.0
    assert snap.student_joints[0, 0] != 99.0  # the caller's array no longer reaches it
    with pytest.raises(ValueError, match="read-only"):
        snap.student_joints[0, 0] = 1.0


def test_wrong_joint_shape_names_the_field() -> None:
    with pytest.raises(ValueError, match=r"PracticeSnapshot\.student_joints.*\(25, 3\)"):
        _practice(student_joints=np.zeros((19, 3)))


def test_snapshots_are_frozen() -> None:
    snap = MenuSnapshot("Routines", ("a", "b"), 0, "Mina")
    with pytest.raises(AttributeError):
        snap.selected = 1  # type: ignore[misc]


def test_practice_help_names_the_seven_keys_and_tells_the_state() -> None:
    keys = dict(key_help(_practice()))
    assert keys == {
        "Space": "pause",
        "M": "mirror",
        "S": "slow practice",
        "N": "sound off",
        "V": "side view",
        "R": "restart",
        "Q": "quit",
    }
    toggled = dict(
        key_help(_practice(paused=True, mirror=True, tempo=0.75, muted=True, view="side"))
    )
    assert toggled["Space"] == "resume"
    assert toggled["S"] == "full speed"
    assert toggled["M"] == "mirror off"
    assert toggled["N"] == "sound on"
    assert toggled["V"] == "front view"
    assert help_line(_practice()).startswith("Space pause")


def test_every_screen_has_help_with_quit() -> None:
    snaps: list[Snapshot] = [
        MenuSnapshot("Routines", ("a",), 0, "Mina"),
        _practice(),
        ResultsSnapshot("r", True, 80.0, {}, 0.0, 50.0, (), (), None),
    ]
    for snap in snaps:
        assert ("Q", "quit") in key_help(snap)
    assert screen_name(snaps[0]) == "menu"
    with pytest.raises(TypeError, match="not a UI snapshot"):
        screen_name(object())  # type: ignore[arg-type]


def test_commands_are_the_issue_list() -> None:
    assert {c.name for c in Command} == {
        "PAUSE",
        "MIRROR",
        "SLOW",
        "RESTART",
        "QUIT",
        "UP",
        "DOWN",
        "CONFIRM",
        "MUTE",
        "VIEW",
    }


def test_snapshots_and_keys_do_not_import_pygame() -> None:
    code = (
        "import sys, trainer.ui.snapshots, trainer.ui.keys; "
        "sys.exit(1 if 'pygame' in sys.modules else 0)"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
