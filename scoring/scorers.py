"""The scorers, behind one interface: a whole session and a live meter for each.

- ``pose`` (the default): each limb's joints in the body's own frame and size, compared
  by DTW and measured against how much the expert moves, on the student's scale
  (``scoring.pose_session``, ``scoring.pose_live``, ``scoring.scale``).
- ``paper``: the method of Kim, Baek and Bae as published, kept unchanged as the
  reference: eq. 10 on five unit vectors (``scoring.session``, ``scoring.live``).

Both report the same five limbs (``FEATURE_NAMES``), a timing score and worst moments,
and every score says which scorer and which version of it made it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy.typing as npt

from capture.clip import MotionClip
from scoring.errors import ScoringError
from scoring.live import LiveScore, LiveScorer
from scoring.pose_live import PoseLiveScorer
from scoring.pose_session import POSE_SCORER, POSE_SCORER_VERSION, score_pose_session
from scoring.session import PAPER_SCORER, PAPER_SCORER_VERSION, SessionScore, score_session


class SessionScorer(Protocol):
    """A scorer's session form: the student against the expert, and the ``spans`` of the
    expert's time (seconds) to score on their own."""

    def __call__(
        self,
        expert: MotionClip,
        student: MotionClip,
        mirror: bool = False,
        spans: Sequence[tuple[float, float]] = (),
    ) -> SessionScore: ...


class LiveMeter(Protocol):
    """A live scorer: one student frame in, the last window's scores out."""

    def update(self, student_joints: npt.ArrayLike, time_s: float) -> LiveScore: ...


@dataclass(frozen=True)
class Scorer:
    """One scoring method: its name, version, what it is, and its two forms."""

    name: str
    version: int
    summary: str
    score: SessionScorer
    live: Callable[[MotionClip, float, bool], LiveMeter]

    @property
    def label(self) -> str:
        """``name vN``, as reports and stored sessions name it."""
        return f"{self.name} v{self.version}"


SCORERS: dict[str, Scorer] = {
    POSE_SCORER: Scorer(
        POSE_SCORER,
        POSE_SCORER_VERSION,
        "limb positions in the body's frame, on the student's scale",
        score_pose_session,
        PoseLiveScorer,
    ),
    PAPER_SCORER: Scorer(
        PAPER_SCORER,
        PAPER_SCORER_VERSION,
        "the paper's eq. 10 on five limb directions",
        score_session,
        LiveScorer,
    ),
}
DEFAULT_SCORER = POSE_SCORER


def scorer_named(name: str) -> Scorer:
    """The scorer called ``name``; :class:`ScoringError` naming the known ones otherwise."""
    try:
        return SCORERS[name]
    except KeyError:
        known = ", ".join(SCORERS)
        raise ScoringError(f"no scorer {name!r} (known: {known})") from None
