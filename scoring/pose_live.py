"""The pose scorer live: each limb's distance from the expert's over the last few seconds.

Each fused skeleton becomes pose points (``scoring.pose``) and is compared at once with
the expert's points at every candidate lag, as the paper's live scorer does
(``scoring.live``): running sums over the window give each candidate's mean relative
distance per limb; the candidate with the least weighted distance is the online lag, and
its distances, on the student's scale, are the live scores. The student's body size is
the median over their first ``SIZE_FRAMES`` frames with the bones known (the expert's until
then); their start facing is measured over the first ``FACING_WINDOW_S``, as for the paper's.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from capture.arrays import FloatArray
from capture.clip import MotionClip
from scoring.features import FEATURE_COUNT, FEATURE_NAMES
from scoring.live import MIN_CANDIDATE_COVERAGE, LiveScore, LiveWindow, unknown_live_score
from scoring.pose import (
    LIMB_OF_POINT,
    LIMB_STARTS,
    POINT_COUNT,
    POINTS_PER_LIMB,
    body_size_m,
    frame_pose_points,
)
from scoring.pose_session import PoseReference
from scoring.scale import score_of_value

# Frames over which a live student's body size is measured: one second at 30 fps (the
# T-pose and countdown come first, so the routine starts with the size known).
SIZE_FRAMES = 30


def _limbs_known(point_known: npt.NDArray[np.bool_]) -> npt.NDArray[np.bool_]:
    """``(..., P)`` which points are known -> ``(..., 5)`` which limbs have all theirs."""
    return np.asarray(np.logical_and.reduceat(point_known, LIMB_STARTS, axis=-1))


class PoseLiveScorer(LiveWindow):
    """Scores a student frame by frame with the pose scorer over the last ``window_s``.

    The same interface as :class:`scoring.live.LiveScorer`: ``update(joints, time_s)``
    returns a :class:`LiveScore` on the student's scale (0-100).
    """

    def __init__(self, expert: MotionClip, window_s: float = 2.0, mirror: bool = False) -> None:
        super().__init__(expert, window_s, mirror)
        self._reference = PoseReference.of(self._ref, self._expert_yaw)
        points = self._reference.points
        # The expert's points with unknown ones at 0 (so that one product gives every
        # limb's mean, no NaN spilling into the others) and which limbs each frame shows;
        # one extra all-unknown row stands for "no expert frame at this lag".
        finite = np.asarray(np.isfinite(points).all(axis=-1))
        self._expert_points = np.zeros((self._frames + 1, POINT_COUNT, 3))
        self._expert_points[: self._frames] = np.where(finite[..., None], points, 0.0)
        self._expert_limbs = np.zeros((self._frames + 1, len(FEATURE_NAMES)), dtype=bool)
        self._expert_limbs[: self._frames] = _limbs_known(finite)
        # Point distances -> each limb's mean relative distance, as one product.
        self._to_relative = (
            (LIMB_OF_POINT[:, None] == np.arange(len(FEATURE_NAMES)))
            / POINTS_PER_LIMB
            / self._reference.denominator
        )
        self._expert_size_m = body_size_m(self._ref.positions_m)

    def _reset(self) -> None:
        super()._reset()
        self._sizes: list[float] = []
        self._size_m: float | None = None  # the student's, once measured

    def _student_size_m(self, pos: FloatArray) -> float:
        if len(self._sizes) < SIZE_FRAMES:
            size = body_size_m(pos[None])
            if math.isfinite(size) and size > 0.0:
                self._sizes.append(size)
                self._size_m = float(np.median(self._sizes))
        return self._expert_size_m if self._size_m is None else self._size_m

    def update(self, student_joints: npt.ArrayLike, time_s: float) -> LiveScore:
        """Add one student frame and return the last window's scores."""
        pos, t = self._begin(student_joints, time_s)
        size_m = self._student_size_m(pos)
        points = frame_pose_points(pos, size_m, self._student_yaw)
        rows = self._candidate_rows(t)
        entry = self._entry(t)
        values, known = entry[:, :FEATURE_COUNT], entry[:, FEATURE_COUNT:]
        known[...] = self._expert_limbs[rows]
        if not math.isfinite(float(points.sum())):
            # A joint unseen: its limb is unknown for every candidate.
            finite: npt.NDArray[np.bool_] = np.isfinite(points.sum(axis=1))
            known *= _limbs_known(finite)
            points = np.where(finite[:, None], points, 0.0)
        diff = self._expert_points[rows] - points
        # Unknown points are 0 on both sides, so every distance is finite; the products
        # with the known flags zero the limbs not compared.
        np.matmul(np.sqrt(np.einsum("cpk,cpk->cp", diff, diff)), self._to_relative, out=values)
        values *= known
        self._acc += entry
        return self._score()

    def _candidate_rows(self, time_s: float) -> slice | npt.NDArray[np.int64]:
        """The expert frame of every candidate lag: inside the clip a reversed slice of
        consecutive frames (a view), an index array only near its ends."""
        base = round(time_s * self._fps)
        lo, hi = int(self._lags[0]), int(self._lags[-1])
        if hi <= base and base - lo < self._frames:
            return slice(base - lo, None if base - hi == 0 else base - hi - 1, -1)
        return self._expert_rows(time_s)

    def _score(self) -> LiveScore:
        counts = self._count
        pairs = counts.sum(axis=1)
        most = float(pairs.max())
        if most <= 0.5:
            return unknown_live_score()
        known = counts > 0.5
        # Each candidate's limb means (0 where a limb has nothing: its sum is 0 too) and
        # their weighted mean over the limbs it has, as two small matrix products.
        limb = self._sum / np.maximum(counts, 1.0)
        weights = self._reference.weights
        total = known @ weights
        overall = (limb @ weights) / np.maximum(total, 1e-12)
        ok = (pairs >= MIN_CANDIDATE_COVERAGE * most) & (total > 0.0)
        best, lag = self._best(np.where(ok, -overall, -np.inf))
        per_limb = [
            score_of_value(r) if c > 0.5 else math.nan
            for r, c in zip(limb[best].tolist(), counts[best].tolist(), strict=True)
        ]
        return LiveScore(
            similarity_pct=score_of_value(float(overall[best])),
            per_limb_pct=dict(zip(FEATURE_NAMES, per_limb, strict=True)),
            lag_ms=1000.0 * lag / self._fps,
        )
