"""The pose scorer, whole sessions: how far each limb was from the expert's, on the scale.

Steps (docs/scoring.md, "The pose scorer"):

1. Both clips at the scoring rate; the student's facing aligned once and their constant
   lag found, as the paper's scorer does (``scoring.session.align_start``).
2. Each frame as pose points (``scoring.pose``): limbs relative to their roots, turned
   to face +z, in body sizes, plus the facing relative to the start.
3. DTW on the weighted points of the whole clips, in the paper's scorer's band widened by
   the lag, so each expert frame is compared with the student frames that did the same
   thing.
4. Per expert frame and limb, the mean point distance, divided by how much the expert
   moves (their limbs' spread, weighted, plus ``MOTION_FLOOR``): the relative distance.
5. Overall: the limbs' weighted mean (``LIMB_WEIGHTS``, each raised by how much that limb
   moves in the expert's clip, so a kick is judged on the kicking leg more than on the
   idle arm).
6. Moves: every 1 s stretch gets the score of its mean distance on the student's scale
   (``scoring.scale``); the session's and each limb's score are the means of those.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from capture.arrays import FloatArray
from capture.clip import MotionClip
from scoring.alignment import warp_path
from scoring.errors import ScoringError
from scoring.features import FEATURE_NAMES, SCORING_FPS
from scoring.pose import body_size_m, limb_distances, motion_spread, pose_points
from scoring.scale import score_of
from scoring.session import SessionScore, SpanScore, align_start, span_frames, timing_of
from scoring.similarity import MIN_WINDOW_COVERAGE, WORST_WINDOW_S, WindowSeries, window_sums

POSE_SCORER = "pose"
# The version of the pose scorer's method: raised whenever a change moves its figures.
POSE_SCORER_VERSION = 1

# Each limb's base weight, in FEATURE_NAMES order. The torso counts half: it moves least
# and its shape is much the same in every move. (Lower arm weights were tried on the
# choosing half: at 0.1 / 0.3 / 1 of a leg's, 90.1 / 92.1 / 93.7 % ranked right.)
LIMB_WEIGHTS: FloatArray = np.array([1.0, 1.0, 1.0, 1.0, 0.5])
# A limb's weight is raised by this times its spread over the limbs' mean spread: the
# limbs that carry the move count more (0 / 1 / 2 / 4 gave AUC 0.914 / 0.922 / 0.922 /
# 0.922 on the choosing half; 1 kept).
MOTION_WEIGHT = 1.0
# Body sizes added to the expert's spread before dividing by it, so a near-still expert
# (a held stance) does not make every small difference huge. About 13 cm for a body size
# of 1.35 m (0.02 / 0.05 / 0.1 / 0.15 / 0.25 gave AUC 0.891 / 0.914 / 0.922 / 0.921 /
# 0.915 on the choosing half).
MOTION_FLOOR = 0.1
# The DTW's step cost, in squared body sizes summed over the points: 2 cm of tracker noise
# on each joint is about 0.015 body sizes a coordinate, some 0.015 over the 33 numbers of a
# frame, so noise alone does not bend the path while a held or rushed move does.
POSE_STEP_PENALTY = 0.02


@dataclass(frozen=True)
class PoseReference:
    """What the pose scorer needs of the expert: their points and how much they move."""

    points: FloatArray  # (T, P, 3)
    weights: FloatArray  # (5,) each limb's weight
    denominator: float  # MOTION_FLOOR + the weighted spread, in body sizes

    @staticmethod
    def of(expert: MotionClip, start_yaw: float | None) -> PoseReference:
        points = pose_points(expert.positions_m, body_size_m(expert.positions_m), start_yaw)
        spread = motion_spread(points)
        known = np.isfinite(spread)
        if not known.any():
            raise ScoringError("the expert's clip shows no limb")
        spread = np.where(known, spread, 0.0)
        base = np.where(known, LIMB_WEIGHTS, 0.0)
        mean_spread = float((spread * base).sum() / base.sum())
        weights = base * (1.0 + MOTION_WEIGHT * spread / max(mean_spread, 1e-9))
        return PoseReference(points, weights, MOTION_FLOOR + mean_spread)

    def overall(self, relative: FloatArray) -> FloatArray:
        """``(..., 5)`` relative distances -> ``(...)`` their weighted mean over known limbs."""
        known = np.isfinite(relative)
        w = np.where(known, self.weights, 0.0)
        total = w.sum(axis=-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.asarray(
                np.where(
                    total > 0, (np.where(known, relative, 0.0) * w).sum(axis=-1) / total, np.nan
                )
            )


# The scale is fitted on single moves (PRECOG strikes, about a second each), so a session
# is scored as its moves are: each stretch of this length gets a score of its own, and the
# session's (and each limb's) score is their mean. The score of a whole session's mean
# distance would let long stretches of a shared stance hide the moves done wrong (a
# sequence of strikes against its own mirror image, every strike with the other arm, read
# 99.3 that way, and 91.7 as the mean of its moves).
MOVE_S = WORST_WINDOW_S


def move_windows(
    relative: FloatArray, overall: FloatArray, start_frame: int, fps: float = SCORING_FPS
) -> WindowSeries:
    """Every stretch of ``MOVE_S`` (one per start frame; the whole clip when shorter) on the
    student's scale: the score of its mean overall distance (``overall``: ``(n,)``) and of
    each limb's (``relative``: ``(n, 5)``). A stretch with under ``MIN_WINDOW_COVERAGE`` of
    its frames known is NaN."""
    n = relative.shape[0]
    width = max(1, min(n, round(MOVE_S * fps)))
    sums, counts = window_sums(np.column_stack([overall, relative]), width)
    enough = counts >= MIN_WINDOW_COVERAGE * width
    with np.errstate(invalid="ignore", divide="ignore"):
        scores = np.where(enough, score_of(sums / counts), np.nan)
    return WindowSeries(start_frame, width, scores[:, 0], scores[:, 1:])


def move_scores(windows: WindowSeries) -> tuple[float, FloatArray]:
    """The session's score and each limb's: the means over the stretches."""
    return _mean_known(windows.overall), _mean_over_frames(windows.per_limb)


def _mean_known(values: FloatArray) -> float:
    """The mean of a ``(n,)`` series over its known values (NaN when none is)."""
    return float(_mean_over_frames(values[:, None])[0])


def _mean_over_frames(values: FloatArray) -> FloatArray:
    known = np.isfinite(values)
    counts = known.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(
            np.where(counts > 0, np.where(known, values, 0.0).sum(axis=0) / counts, np.nan)
        )


@dataclass(frozen=True)
class PoseComparison:
    """A student paired with the expert: the relative distances of each scored frame."""

    reference: PoseReference
    lag_frames: float
    expert_start: int
    relative: FloatArray  # (n, 5) per expert frame of the overlap and limb
    deviation_frames: FloatArray  # (n,)
    tempo_ratio: float

    @property
    def overall_relative(self) -> float:
        """The session's relative distance: the frames' mean of the limbs' weighted mean."""
        return _mean_known(self.reference.overall(self.relative))


def compare_poses(expert: MotionClip, student: MotionClip, mirror: bool = False) -> PoseComparison:
    """Steps 1-4 of the module's method. Raises :class:`ScoringError` when the clips share
    no limb seen at the same time."""
    start = align_start(expert, student, mirror)
    ref = PoseReference.of(start.expert, start.expert_yaw)
    stu = start.student.positions_m
    paired = warp_path(
        ref.points,
        pose_points(stu, body_size_m(stu), start.student_yaw),
        SCORING_FPS,
        start.lag_frames,
        step_penalty=POSE_STEP_PENALTY,
        whole=True,
    )
    seg = ref.points[paired.expert_start : paired.expert_start + paired.frames]
    distances = limb_distances(seg[paired.path[:, 0]], paired.moved[paired.path[:, 1]])
    relative = paired.per_expert_frame(distances) / ref.denominator
    if not np.isfinite(relative).any():
        raise ScoringError("no frame where expert and student show the same limb")
    return PoseComparison(
        ref,
        start.lag_frames,
        paired.expert_start,
        relative,
        paired.deviation_frames(),
        paired.tempo_ratio(),
    )


def _span_score(c: PoseComparison, start_s: float, end_s: float) -> SpanScore:
    part = c.relative[span_frames(start_s, end_s, c.expert_start, len(c.relative))]
    limbs = score_of(_mean_over_frames(part)) if len(part) else np.full(len(FEATURE_NAMES), np.nan)
    overall = _mean_known(c.reference.overall(part)) if len(part) else np.nan
    return SpanScore(
        start_s,
        end_s,
        float(score_of(overall)),
        {name: float(limbs[k]) for k, name in enumerate(FEATURE_NAMES)},
    )


def score_pose_session(
    expert: MotionClip,
    student: MotionClip,
    mirror: bool = False,
    spans: Sequence[tuple[float, float]] = (),
) -> SessionScore:
    """Score ``student`` against ``expert`` with the pose scorer (``mirror``: against the
    expert's mirror image, the limbs being the student's own). ``spans``: stretches of the
    expert's time (seconds, a routine's moves) each scored on its own from the same
    comparison, as a move of the scale: the score of its mean distance.

    Raises :class:`ScoringError` when the clips share no limb seen at the same time.
    """
    c = compare_poses(expert, student, mirror)
    scored = np.isfinite(c.relative).any(axis=1)
    windows = move_windows(c.relative, c.reference.overall(c.relative), c.expert_start)
    overall, limbs = move_scores(windows)
    lag_ms, timing_pct = timing_of(c.lag_frames, c.deviation_frames[scored])
    return SessionScore(
        overall_pct=overall,
        per_limb_pct={name: float(limbs[k]) for k, name in enumerate(FEATURE_NAMES)},
        lag_ms=lag_ms,
        timing_score_pct=timing_pct,
        aligned_frames=int(scored.sum()),
        worst_moments=windows.worst_moments(SCORING_FPS),
        tempo_ratio=c.tempo_ratio,
        timeline_pct=windows.timeline(SCORING_FPS),
        spans=tuple(_span_score(c, a, b) for a, b in spans),
        scorer=POSE_SCORER,
        scorer_version=POSE_SCORER_VERSION,
    )
