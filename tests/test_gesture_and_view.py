"""From the floor: a hand held above the head pauses and resumes; the side view chosen for
moves toward or away from the screen, and drawn with depth across the picture."""

from __future__ import annotations

import numpy as np

from capture.poses import standing_pose
from capture.skeleton import Joint as J
from trainer.session.gesture import HOLD_S, HandRaise, hand_above_head
from trainer.session.views import FRONT, SIDE, depth_share, view_for
from trainer.ui.skeleton_view import project


def _hand_up(up: bool) -> np.ndarray:
    pose = standing_pose(1.75).astype(np.float64)
    if up:
        pose[J.WristRight] = pose[J.Head] + (0.0, 0.25, 0.0)
    return pose


def test_a_hand_held_above_the_head_for_two_seconds_toggles_once() -> None:
    assert hand_above_head(_hand_up(True)) and not hand_above_head(_hand_up(False))
    nan_head = _hand_up(True)
    nan_head[J.Head] = np.nan
    assert not hand_above_head(nan_head) and not hand_above_head(None)
    gesture = HandRaise()
    fired = []
    for k in range(int(4 * HOLD_S * 30)):  # one long hold
        t = k / 30.0
        if gesture.update(t, _hand_up(True), None):
            fired.append(t)
    assert len(fired) == 1 and abs(fired[0] - HOLD_S) < 0.05
    # The hand comes down, then up again: a second toggle two seconds later.
    t0 = 10.0
    gesture.update(t0, _hand_up(False), None)
    again = [
        t0 + k / 30 for k in range(1, 100) if gesture.update(t0 + k / 30, _hand_up(True), None)
    ]
    assert len(again) == 1 and abs(again[0] - (t0 + 1 / 30 + HOLD_S)) < 0.05


def test_a_raised_hand_the_expert_also_raises_and_a_short_one_do_not_count() -> None:
    gesture = HandRaise()
    # The expert's own hand is up (a salsa turn): the student copying it is not a gesture.
    assert not any(gesture.update(k / 30, _hand_up(True), _hand_up(True)) for k in range(150))
    # Raised for 1.5 s at a time, lowered between: never held long enough.
    t, fired = 0.0, False
    for _ in range(4):
        for up in (True,) * 45 + (False,) * 10:
            fired |= gesture.update(t, _hand_up(up), None)
            t += 1 / 30
    assert not fired
    # A long gap in the frames (the body lost) restarts the hold.
    gesture = HandRaise()
    assert not any(gesture.update(k / 30, _hand_up(True), None) for k in range(45))
    restart = 5.0
    times = [restart + k / 30 for k in range(90)]
    fired_at = [t for t in times if gesture.update(t, _hand_up(True), None)]
    assert len(fired_at) == 1 and abs(fired_at[0] - (restart + HOLD_S)) < 0.05


def _moving(axis: int, seconds: float = 2.0) -> np.ndarray:
    pose = standing_pose(1.75).astype(np.float64)
    t = np.arange(round(seconds * 30)) / 30
    pos = np.repeat(pose[None], t.size, axis=0)
    pos[:, J.AnkleRight, axis] += 0.5 * np.sin(2 * np.pi * t)
    pos[:, J.AnkleRight, 1] += 0.3 * np.abs(np.sin(2 * np.pi * t))
    return pos


def test_a_move_toward_the_screen_is_shown_from_the_side() -> None:
    assert depth_share(_moving(2)) > 0.9 and view_for(_moving(2)) == SIDE
    assert depth_share(_moving(0)) < 0.1 and view_for(_moving(0)) == FRONT
    still = np.repeat(standing_pose(1.75)[None].astype(np.float64), 10, axis=0)
    assert depth_share(still) == 0.5 and view_for(still) == FRONT


def test_the_side_view_draws_depth_across_the_picture() -> None:
    pose = standing_pose(1.75).astype(np.float64)
    kick = pose.copy()
    kick[J.AnkleRight] = pose[J.HipRight] + (0.0, 0.0, 0.8)  # the leg out toward the screen
    rect = (0, 0, 400, 600)
    front = project(kick, rect)
    side = project(kick, rect, view="side")
    # From the front the kicking leg is a point under the hip; from the side its full length,
    # forward (toward the screen) to the right.
    front_len = np.linalg.norm(front[J.AnkleRight] - front[J.HipRight])
    side_dx = side[J.AnkleRight, 0] - side[J.HipRight, 0]
    assert front_len < 0.05 * side_dx and side_dx > 100
    # The heights are the same in both views; a mirror does not turn the side view round.
    assert np.allclose(front[:, 1], side[:, 1], equal_nan=True)
    assert np.allclose(project(kick, rect, reflect=True, view="side"), side, equal_nan=True)
