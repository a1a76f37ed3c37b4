"""Pause and resume from the floor: a hand held above the head.

A student 2-3 m from the screen should not have to walk to a keyboard. Holding either hand
above the head for ``HOLD_S`` pauses the session, and holding it again resumes it; the
hand must come down between two gestures, so one long hold toggles once. The screen shows
how far the hold has got. A dance may raise a hand above the head itself (a salsa turn):
such a frame does not count while the expert's own hand is up at the same moment, and a
turn's raised hand lasts about a second, so it is never held long enough to count.
Pure: joints in, a toggle out.
"""

from __future__ import annotations

import math

import numpy as np

from capture.arrays import FloatArray
from capture.skeleton import Joint

HOLD_S = 2.0
# The wrist this far above the top of the head: clearly raised, not a hand resting on it.
ABOVE_HEAD_M = 0.10
# The hold goes on through a hand seen down (or not seen) for up to this long: a tracker's
# wrist drops for a frame now and then. Down longer, or a stall, and the hold starts again.
MAX_GAP_S = 0.25
_WRISTS = (Joint.WristLeft, Joint.WristRight)


def hand_above_head(joints: FloatArray | None) -> bool:
    """Is either wrist at least ``ABOVE_HEAD_M`` above the head (both seen)?"""
    if joints is None:
        return False
    head = float(joints[Joint.Head, 1])
    if not math.isfinite(head):
        return False
    wrists = np.asarray(joints[list(_WRISTS), 1], dtype=np.float64)
    return bool(np.any(np.isfinite(wrists) & (wrists >= head + ABOVE_HEAD_M)))


class HandRaise:
    """Says when a raised hand has been held for ``hold_s`` (:meth:`update`)."""

    def __init__(self, hold_s: float = HOLD_S) -> None:
        self.hold_s = hold_s
        self._since: float | None = None  # when the current hold began
        self._last_up_s = -math.inf  # when the hand was last seen up
        self._armed = True  # the hand has come down since the last gesture

    def update(self, time_s: float, student: FloatArray | None, expert: FloatArray | None) -> bool:
        """One frame at ``time_s`` (seconds, any steady clock): True once per completed hold."""
        if hand_above_head(student) and not hand_above_head(expert):
            if self._since is None or time_s - self._last_up_s > MAX_GAP_S:
                self._since = time_s
            self._last_up_s = time_s
            if self._armed and time_s - self._since >= self.hold_s:
                self._armed = False
                return True
        elif time_s - self._last_up_s > MAX_GAP_S:
            self._since, self._armed = None, True
        return False

    def progress(self, time_s: float) -> float:
        """How far the hold has got (0..1; 0 with no hand up or after it counted)."""
        if self._since is None or not self._armed or time_s - self._last_up_s > MAX_GAP_S:
            return 0.0
        return min(1.0, max(0.0, (time_s - self._since) / self.hold_s))
