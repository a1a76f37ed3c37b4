"""A routine's moves and each move's verdict, on the one scale.

Where a move comes from, for each repetition of each segment of a routine:

- the segment's ``move`` name in the routine file (``docs/content.md``): the whole
  repetition is one move of that name;
- else the clip's own labels (PRECOG clips carry one per frame): each run of one label
  inside the segment is a move, named by the clip's label names (left and right swapped
  where the segment is mirrored);
- else none: the session shows its worst moments instead.

A move's verdict is the score of its stretch in the session's own comparison (the
scorer's ``spans``), on the same scale as the session. Live, as a move ends, the same is
done on the last ``LIVE_CONTEXT_S`` of the session so far; the results and the report list
the verdicts of the whole session's comparison, so they can differ a little from the live
ones.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from capture.clip import MotionClip
from content.model import Segment
from scoring.errors import ScoringError
from scoring.features import FEATURE_NAMES
from scoring.scorers import Scorer
from scoring.session import SessionScore, SpanScore

# Labels flicker: a run of one label broken by at most this many frames of another (often
# 0, "none") is one move; a run shorter than MIN_MOVE_FRAMES is a stray label, not a move
# (a PRECOG strike lasts 33-40 frames, the shortest real one 12, the longest stray 1).
STRAY_FRAMES = 2
MIN_MOVE_FRAMES = 10
# The student's frames taken past a move's end, so the warp can pair its last frames.
MOVE_MARGIN_S = 0.3
# Live, a move is judged within the last few seconds before its end (the whole session so
# far would cost more with every move): long enough for the lag and the expert's motion to
# be measured as the whole session's are.
LIVE_CONTEXT_S = 4.0
# A label of this value means "no move" (PRECOG's 0, "none").
NO_MOVE_LABEL = 0


@dataclass(frozen=True)
class Move:
    """One move on the routine's timeline (seconds of the expert as played)."""

    name: str
    start_s: float
    end_s: float


@dataclass(frozen=True)
class MoveVerdict:
    """How one move went: its scores (0-100, NaN for a limb not seen) and weakest limb."""

    name: str
    start_s: float
    end_s: float
    overall_pct: float
    per_limb_pct: dict[str, float]
    weakest_limb: str | None

    def to_dict(self) -> dict[str, object]:
        def finite(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        return {
            "name": self.name,
            "start_s": float(self.start_s),
            "end_s": float(self.end_s),
            "overall_pct": finite(self.overall_pct),
            "per_limb_pct": {k: finite(v) for k, v in self.per_limb_pct.items()},
            "weakest_limb": self.weakest_limb,
        }


def label_runs(labels: Sequence[int]) -> list[tuple[int, int, int]]:
    """``(label, start, stop)`` runs of the same move label, joined across strays.

    Two runs of one label with at most :data:`STRAY_FRAMES` frames of anything between them
    are one run; runs shorter than :data:`MIN_MOVE_FRAMES` are then dropped.
    """
    raw: list[tuple[int, int, int]] = []
    start = 0
    for i in range(1, len(labels) + 1):
        if i == len(labels) or labels[i] != labels[start]:
            if labels[start] != NO_MOVE_LABEL:
                raw.append((int(labels[start]), start, i))
            start = i
    joined: list[tuple[int, int, int]] = []
    for label, s, e in raw:
        # The latest run of this label, if only strays (at most STRAY_FRAMES) lie between.
        match = None
        for k in range(len(joined) - 1, -1, -1):
            if s - joined[k][2] > STRAY_FRAMES:
                break
            if joined[k][0] == label:
                match = k
                break
        if match is None:
            joined.append((label, s, e))
        else:
            # The stray runs between belong to this move.
            joined[match:] = [(label, joined[match][1], e)]
    return [(lab, s, e) for lab, s, e in joined if e - s >= MIN_MOVE_FRAMES]


_SIDES = re.compile(r"\b(left|right|Left|Right)\b")


def mirrored_name(name: str) -> str:
    """A move's name with left and right swapped (the move done on the other side)."""
    swap = {"left": "right", "right": "left", "Left": "Right", "Right": "Left"}
    return _SIDES.sub(lambda m: swap[m.group(1)], name)


def segment_moves(segment: Segment, clip: MotionClip, start_s: float, tempo: float) -> list[Move]:
    """The moves of one repetition of ``segment`` played from ``start_s`` on the timeline
    at ``tempo`` (module docstring): its ``move`` name, else its clip's label runs."""
    length = (segment.end_s - segment.start_s) / tempo
    if segment.move:
        return [Move(segment.move, start_s, start_s + length)]
    labels = clip.metadata.labels
    if labels is None:
        return []
    first = round(segment.start_s * clip.fps)
    last = min(len(labels), round(segment.end_s * clip.fps) + 1)
    moves = []
    for label, s, e in label_runs(labels[first:last]):
        name = clip.metadata.label_names.get(label, f"move {label}")
        if segment.mirror:
            name = mirrored_name(name)
        # Clip frames from the segment's start to the timeline's seconds, at the tempo.
        end = min(start_s + length, start_s + (e / clip.fps) / tempo)
        moves.append(Move(name, start_s + (s / clip.fps) / tempo, end))
    return moves


def verdict_of(move: Move, span: SpanScore) -> MoveVerdict:
    """A move's verdict from its stretch's score."""
    limbs = {k: float(span.per_limb_pct.get(k, math.nan)) for k in FEATURE_NAMES}
    seen = [k for k in FEATURE_NAMES if math.isfinite(limbs[k])]
    weakest = min(seen, key=lambda k: limbs[k]) if seen else None
    return MoveVerdict(move.name, move.start_s, move.end_s, float(span.overall_pct), limbs, weakest)


def session_verdicts(score: SessionScore, moves: Sequence[Move]) -> tuple[MoveVerdict, ...]:
    """Each move's verdict from a session score made with the moves as its ``spans``; a
    move with nothing seen is left out."""
    return tuple(
        verdict_of(m, span)
        for m, span in zip(moves, score.spans, strict=True)
        if math.isfinite(span.overall_pct)
    )


def live_verdict(
    scorer: Scorer,
    expert: MotionClip,
    student: MotionClip,
    move: Move,
    lag_s: float,
    mirror: bool = False,
) -> MoveVerdict | None:
    """A move's verdict as it ends: the session's scorer on the last ``LIVE_CONTEXT_S``
    up to the move's end (the student's frames moved by their live lag, with
    ``MOVE_MARGIN_S`` past it), the move as its span. None when nothing can be scored."""
    start_s = max(0.0, move.start_s - LIVE_CONTEXT_S)
    e0 = round(start_s * expert.fps)
    e1 = min(expert.frame_count, round(move.end_s * expert.fps) + 1)
    lag = lag_s if math.isfinite(lag_s) else 0.0
    s0 = max(0, round((start_s + lag) * student.fps))
    s1 = min(student.frame_count, round((move.end_s + lag + MOVE_MARGIN_S) * student.fps) + 1)
    if e1 - e0 < 2 or s1 - s0 < 2:
        return None
    part = student.sliced(s0, s1)
    if not np.isfinite(part.positions_m).any():
        return None
    span = (move.start_s - start_s, move.end_s - start_s)
    try:
        score = scorer.score(expert.sliced(e0, e1), part, mirror, (span,))
    except ScoringError:
        return None
    found = score.spans[0]
    if not math.isfinite(found.overall_pct):
        return None
    return verdict_of(move, found)
