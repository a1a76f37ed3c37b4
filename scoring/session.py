"""Scoring a whole session the paper's way, and the start both scorers share.

:func:`score_session` resamples both clips to ``SCORING_FPS``, takes the five feature
vectors, turns the student once about the vertical so their start facing matches the
expert's, estimates the student's constant lag, warps the rest of the timing away in a
band, and reports eq. 10 on the warped pairs (overall and per limb), the lag, a timing
score, the tempo ratio and the three worst moments.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from capture.clip import MotionClip
from capture.mirror import mirror_clip
from scoring.alignment import estimate_lag, timing_score, warp
from scoring.errors import ScoringError
from scoring.features import (
    SCORING_FPS,
    at_scoring_rate,
    facing_alignment,
    feature_vectors,
    rotate_vectors,
    start_facing_yaw,
)
from scoring.similarity import (
    WorstMoment,
    eq10_windows,
    limb_similarities,
    session_similarity,
)

__all__ = ["ScoringError", "SessionScore", "WorstMoment", "score_session"]

# The paper's scorer (eq. 10 on five unit vectors): its name and the version of its method.
# A change that moves its figures gets a new version, so stored scores say what made them.
PAPER_SCORER = "paper"
PAPER_SCORER_VERSION = 1


def _finite_or_none(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


@dataclass(frozen=True)
class SpanScore:
    """The score of one stretch of the expert's time (a move), from the session's own
    comparison: overall and per limb, 0-100 (NaN where nothing there was seen)."""

    start_s: float
    end_s: float
    overall_pct: float
    per_limb_pct: dict[str, float]


def span_frames(
    start_s: float, end_s: float, first_frame: int, frames: int, fps: float = SCORING_FPS
) -> slice:
    """The rows of a per-frame series (expert frames from ``first_frame``, ``frames`` long)
    that fall in ``[start_s, end_s]`` of the expert's time."""
    lo = max(0, round(start_s * fps) - first_frame)
    hi = min(frames, round(end_s * fps) - first_frame + 1)
    return slice(lo, max(lo, hi))


@dataclass(frozen=True)
class SessionScore:
    """A session's scores (0-100), from either scorer (``scoring.scorers``).

    ``overall_pct``: the session's score (the paper's scorer: eq. 10's mean over the
    aligned frames and the five features; the pose scorer: the mean of its moves' scores
    on the student's scale); ``per_limb_pct``: per limb (``FEATURE_NAMES``; NaN for a limb
    never seen);
    ``lag_ms``: the student's constant lag (positive: late); ``timing_score_pct``: see
    ``scoring.alignment.timing_score``; ``aligned_frames``: expert frames (at
    ``SCORING_FPS``) paired with a student frame; ``worst_moments``: in the expert's
    time, worst first; ``tempo_ratio``: the student's speed over the expert's along the
    warp (above 1 faster).
    """

    overall_pct: float
    per_limb_pct: dict[str, float]
    lag_ms: float
    timing_score_pct: float
    aligned_frames: int
    worst_moments: list[WorstMoment] = field(default_factory=list)
    tempo_ratio: float = 1.0
    scorer: str = "paper"  # which scorer (``scoring.scorers.SCORERS``) and which version of it
    scorer_version: int = 1
    # About one (expert time s, score) a second: each second's 1 s window, the series the
    # worst moments are the lowest of.
    timeline_pct: tuple[tuple[float, float], ...] = ()
    spans: tuple[SpanScore, ...] = ()  # the stretches asked for (the routine's moves)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready: plain floats, ints, strings and lists (None for an unknown limb)."""
        return {
            "overall_pct": _finite_or_none(self.overall_pct),
            "per_limb_pct": {k: _finite_or_none(v) for k, v in self.per_limb_pct.items()},
            "lag_ms": float(self.lag_ms),
            "timing_score_pct": float(self.timing_score_pct),
            "aligned_frames": int(self.aligned_frames),
            "tempo_ratio": float(self.tempo_ratio),
            "scorer": self.scorer,
            "scorer_version": int(self.scorer_version),
            "timeline_pct": [[float(t), _finite_or_none(p)] for t, p in self.timeline_pct],
            "worst_moments": [
                {
                    "start_s": float(m.start_s),
                    "end_s": float(m.end_s),
                    "limb": m.limb,
                    "similarity_pct": float(m.similarity_pct),
                }
                for m in self.worst_moments
            ],
        }

    def to_text(self) -> str:
        """A short human-readable report."""
        late = "late" if self.lag_ms >= 0 else "early"
        lines = [
            f"overall {self.overall_pct:5.1f} %  ({self.aligned_frames} aligned frames)",
            *(f"  {k:10s} {v:5.1f} %" for k, v in self.per_limb_pct.items()),
            f"timing  {self.timing_score_pct:5.1f} %  ({abs(self.lag_ms):.0f} ms {late}, "
            f"tempo x{self.tempo_ratio:.2f})",
        ]
        if self.worst_moments:
            lines.append("worst moments (expert's time):")
            lines += [
                f"  {m.start_s:6.1f} - {m.end_s:6.1f} s  {m.limb:10s} {m.similarity_pct:5.1f} %"
                for m in self.worst_moments
            ]
        return "\n".join(lines)


@dataclass(frozen=True)
class StartAlignment:
    """The clips at the scoring rate, with the student's constant lag and both facings.

    ``expert`` is the mirror image when scoring in mirror mode; ``lag_frames`` is positive
    when the student is late; ``expert_yaw`` / ``student_yaw`` are each one's facing over
    the stretch that the lag pairs with the other's start (None where unknown);
    ``expert_vectors`` and ``student_vectors`` are the five feature vectors, the student's
    turned onto the expert's facing.
    """

    expert: MotionClip
    student: MotionClip
    lag_frames: float
    expert_yaw: float | None
    student_yaw: float | None
    expert_vectors: npt.NDArray[np.float64]
    student_vectors: npt.NDArray[np.float64]


def align_start(expert: MotionClip, student: MotionClip, mirror: bool = False) -> StartAlignment:
    """Resample both clips, align the student's facing once and find their constant lag.

    Raises :class:`ScoringError` when no shift leaves the clips a limb seen at once.
    """
    ref = at_scoring_rate(mirror_clip(expert) if mirror else expert)
    stu = at_scoring_rate(student)
    fps = SCORING_FPS
    e = feature_vectors(ref.positions_m)
    raw = feature_vectors(stu.positions_m)
    # The facing is aligned once, over the start of the routine. A first guess compares
    # the two recordings' first half seconds; a late student may still stand in the ready
    # stance there, so once the lag is known the student's facing is measured again over
    # the stretch that matches the expert's start, and the lag found again with it.
    turn = facing_alignment(
        start_facing_yaw(ref.positions_m, fps), start_facing_yaw(stu.positions_m, fps)
    )
    shift = round(estimate_lag(e, rotate_vectors(raw, turn), fps))
    expert_yaw = start_facing_yaw(ref.positions_m, fps, max(0, -shift))
    student_yaw = start_facing_yaw(stu.positions_m, fps, max(0, shift))
    s = rotate_vectors(raw, facing_alignment(expert_yaw, student_yaw))
    lag = estimate_lag(e, s, fps)
    return StartAlignment(ref, stu, lag, expert_yaw, student_yaw, e, s)


def timing_of(lag_frames: float, deviation_frames: npt.NDArray[np.float64]) -> tuple[float, float]:
    """The lag in ms and the timing score for a lag and the scored frames' warp deviation."""
    lag_ms = 1000.0 * lag_frames / SCORING_FPS
    deviation_ms = 1000.0 * float(np.mean(np.abs(deviation_frames))) / SCORING_FPS
    return lag_ms, timing_score(lag_ms, deviation_ms)


def score_session(
    expert: MotionClip,
    student: MotionClip,
    mirror: bool = False,
    spans: Sequence[tuple[float, float]] = (),
) -> SessionScore:
    """Score ``student`` against ``expert`` the paper's way (``mirror``: against the
    expert's mirror image).

    With ``mirror`` the limbs are the student's own (their left arm against the expert's
    right). ``spans``: stretches of the expert's time (seconds) to score on their own, from
    the same comparison. Raises :class:`ScoringError` (a ``ValueError``) when the clips
    share no limb seen at the same time.
    """
    start = align_start(expert, student, mirror)
    aligned = warp(start.expert_vectors, start.student_vectors, SCORING_FPS, start.lag_frames)
    per_frame = aligned.per_frame
    scored = np.isfinite(per_frame).any(axis=1)
    if not scored.any():
        raise ScoringError("no frame where expert and student show the same limb")
    lag_ms, timing_pct = timing_of(start.lag_frames, aligned.deviation_frames[scored])
    windows = eq10_windows(per_frame, SCORING_FPS, start_frame=aligned.expert_start)
    return SessionScore(
        overall_pct=session_similarity(per_frame),
        per_limb_pct=limb_similarities(per_frame),
        lag_ms=lag_ms,
        timing_score_pct=timing_pct,
        aligned_frames=int(scored.sum()),
        worst_moments=windows.worst_moments(SCORING_FPS),
        tempo_ratio=aligned.tempo_ratio,
        timeline_pct=windows.timeline(SCORING_FPS),
        spans=tuple(
            SpanScore(
                a,
                b,
                session_similarity(part),
                limb_similarities(part),
            )
            for a, b in spans
            for part in [per_frame[span_frames(a, b, aligned.expert_start, len(per_frame))]]
        ),
        scorer=PAPER_SCORER,
        scorer_version=PAPER_SCORER_VERSION,
    )
