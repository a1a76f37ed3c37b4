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
from scoring.features import FEATURE_NAMES
from scoring.live import MIN_CANDIDATE_COVERAGE, LiveScore, LiveWindow, unknown_live_score
from scoring.pose import POINT_COUNT, body_size_m, frame_pose_points, per_limb_mean
from scoring.pose_session import PoseReference
from scoring.scale import score_of_value

# Frames over which a live student's body size is measured: one second at 30 fps (the
# T-pose and countdown come first, so the routine starts with the size known).
SIZE_FRAMES = 30


class PoseLiveScorer(LiveWindow):
    """Scores a student frame by frame with the pose scorer over the last ``window_s``.

    The same interface as :class:`scoring.live.LiveScorer`: ``update(joints, time_s)``
    returns a :class:`LiveScore` on the student's scale (0-100).
    """

    def __init__(self, expert: MotionClip, window_s: float = 2.0, mirror: bool = False) -> None:
        super().__init__(expert, window_s, mirror)
        self._reference = PoseReference.of(self._ref, self._expert_yaw)
        points = self._reference.points
        # One extra all-unknown row stands for "no expert frame at this lag".
        self._expert_points = np.full((self._frames + 1, POINT_COUNT, 3), np.nan)
        self._expert_points[: self._frames] = points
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
        diff = self._candidate_rows(t) - points
        d = per_limb_mean(np.sqrt(np.einsum("cpk,cpk->cp", diff, diff)))
        known = np.isfinite(d)
        self._push(np.where(known, d, 0.0) / self._reference.denominator, known, t)
        return self._score()

    def _candidate_rows(self, time_s: float) -> FloatArray:
        """The expert's points at every candidate lag, ``(candidates, P, 3)``: a reversed
        view of consecutive frames inside the clip, a gather only near its ends."""
        base = round(time_s * self._fps)
        lo, hi = int(self._lags[0]), int(self._lags[-1])
        if hi <= base and base - lo < self._frames:
            rows: FloatArray = self._expert_points[base - hi : base - lo + 1][::-1]
            return rows
        return np.asarray(self._expert_points[self._expert_rows(time_s)])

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
        seen = known[best].tolist()
        per_limb = [
            score_of_value(r) if k else math.nan
            for r, k in zip(limb[best].tolist(), seen, strict=True)
        ]
        return LiveScore(
            similarity_pct=score_of_value(float(overall[best])),
            per_limb_pct=dict(zip(FEATURE_NAMES, per_limb, strict=True)),
            lag_ms=1000.0 * lag / self._fps,
        )
