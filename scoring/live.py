"""Live scoring: the student's similarity over the last few seconds, frame by frame.

While the student dances, each fused skeleton is compared at once with the expert's
frames at a small set of candidate lags (every frame from ``LIVE_MIN_LAG_S`` to
``LIVE_MAX_LAG_S``). Running sums over the last ``window_s`` seconds, per candidate and
feature, give each candidate's mean eq. 10 similarity; the best candidate is the online
lag estimate (refined below a frame by a parabola) and its sums are the live scores. An
update is a handful of small array operations on ``(candidates, 5)`` arrays, whatever
the window's length.

The student's facing is aligned to the expert's start facing once, from the student's
first ``FACING_WINDOW_S`` (the estimate is refined frame by frame during that half
second, then frozen).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from capture.arrays import FloatArray
from capture.clip import MotionClip
from capture.mirror import mirror_clip
from capture.skeleton import SCORING_SEGMENTS
from scoring.features import (
    FACING_WINDOW_S,
    FEATURE_COUNT,
    FEATURE_NAMES,
    MIN_SEGMENT_M,
    SCORING_FPS,
    at_scoring_rate,
    feature_vectors,
    frame_facing,
    start_facing_yaw,
)

# Candidate lags: a student following the screen is 0.2-0.5 s behind it and rarely ahead
# by more than anticipation allows; one frame apart at the scoring rate, with a parabola
# between frames. 46 candidates keep an update far inside its 100 us budget.
LIVE_MIN_LAG_S = -0.5
LIVE_MAX_LAG_S = 1.0
# A candidate must have been compared on at least this share of the best-covered
# candidate's (frame, feature) pairs; the large lags have no expert frame at the very
# start and must not win on a handful of samples.
MIN_CANDIDATE_COVERAGE = 0.5
# Ring buffer room per second of window at the start; it doubles if updates come faster.
INITIAL_UPDATES_PER_S = 60.0

_STARTS = np.array([a for _, a, _ in SCORING_SEGMENTS])
_ENDS = np.array([b for _, _, b in SCORING_SEGMENTS])


@dataclass(frozen=True)
class LiveScore:
    """The last window's eq. 10 mean (percent; NaN before anything could be compared)."""

    similarity_pct: float
    per_limb_pct: dict[str, float]
    lag_ms: float  # the online lag estimate (positive: the student is late)


class LiveWindow:
    """What both live scorers share: the candidate lags, the student's start facing, and
    per candidate and limb the running sums of a per-frame value over the last
    ``window_s`` (a ring buffer that doubles when updates come faster than planned)."""

    def __init__(self, expert: MotionClip, window_s: float, mirror: bool) -> None:
        if not (window_s > 0.0 and math.isfinite(window_s)):
            raise ValueError(f"window_s must be a positive number of seconds, got {window_s}")
        self._ref = at_scoring_rate(mirror_clip(expert) if mirror else expert)
        self._fps = SCORING_FPS
        self._window_s = float(window_s)
        self._frames = self._ref.frame_count
        self._expert_yaw = start_facing_yaw(self._ref.positions_m, self._fps)
        lo = math.floor(LIVE_MIN_LAG_S * self._fps)
        hi = math.ceil(LIVE_MAX_LAG_S * self._fps)
        self._lags = np.arange(lo, hi + 1, dtype=np.int64)
        self._reset()

    def _reset(self) -> None:
        cands = self._lags.size
        cap = max(4, math.ceil(self._window_s * INITIAL_UPDATES_PER_S) + 1)
        # Each entry's values and known flags side by side, ``(cap, cands, 2 * FEATURES)``,
        # so that adding or dropping an entry is one operation on both.
        self._ring = np.zeros((cap, cands, 2 * FEATURE_COUNT))
        self._times = [0.0] * cap
        self._head = 0  # slot of the oldest entry
        self._size = 0
        self._acc = np.zeros((cands, 2 * FEATURE_COUNT))
        # Views of the window's sums and counts per candidate and feature.
        self._sum = self._acc[:, :FEATURE_COUNT]
        self._count = self._acc[:, FEATURE_COUNT:]
        self._last_time = -math.inf
        self._start_time: float | None = None
        self._facing = [0.0, 0.0]  # summed (x, z) of the student's start facing
        self._student_yaw: float | None = None

    def _grow(self) -> None:
        cap = len(self._times)
        order = [(self._head + k) % cap for k in range(self._size)]
        ring = np.zeros((2 * cap, *self._ring.shape[1:]))
        ring[: self._size] = self._ring[order]
        self._ring = ring
        self._times = [self._times[k] for k in order] + [0.0] * (2 * cap - self._size)
        self._head = 0

    def _update_facing(self, pos: FloatArray, time_s: float) -> None:
        """Refine the student's start facing while inside the first ``FACING_WINDOW_S``."""
        facing = frame_facing(pos)
        if facing is None:
            return
        fx, fz = facing
        norm = math.hypot(fx, fz)
        if self._start_time is None:
            self._start_time = time_s
        self._facing[0] += fx / norm
        self._facing[1] += fz / norm
        self._student_yaw = math.atan2(self._facing[0], self._facing[1])

    def _expert_rows(self, time_s: float) -> npt.NDArray[np.int64]:
        """The expert frame each candidate lag pairs with now (``self._frames``: none)."""
        idx = round(time_s * self._fps) - self._lags
        idx[(idx < 0) | (idx >= self._frames)] = self._frames
        return idx

    def _begin(self, student_joints: npt.ArrayLike, time_s: float) -> tuple[FloatArray, float]:
        """Start an update: restart on a time going back, refine the start facing."""
        t = float(time_s)
        if t < self._last_time:
            self._reset()
        self._last_time = t
        pos = np.asarray(student_joints, dtype=np.float64)
        if self._start_time is None or t < self._start_time + FACING_WINDOW_S:
            self._update_facing(pos, t)
        return pos, t

    def _push(self, values: FloatArray, known: FloatArray, t: float) -> None:
        """Add this frame's ``(candidates, 5)`` values and known flags at ``t``."""
        entry = self._entry(t)
        entry[:, :FEATURE_COUNT] = values
        entry[:, FEATURE_COUNT:] = known
        self._acc += entry

    def _entry(self, t: float) -> FloatArray:
        """Drop what fell out of the window before ``t`` and take the slot for a frame at
        ``t``: a ``(candidates, 2 * 5)`` view to fill with its values and known flags, then
        to add to ``self._acc`` (as :meth:`_push` does)."""
        cap = len(self._times)
        oldest = t - self._window_s
        while self._size and self._times[self._head] < oldest:
            self._acc -= self._ring[self._head]
            self._head = (self._head + 1) % cap
            self._size -= 1
        if self._size == cap:
            self._grow()
            cap = len(self._times)
        slot = (self._head + self._size) % cap
        self._times[slot] = t
        self._size += 1
        entry: FloatArray = self._ring[slot]
        return entry

    def _best(self, mean: FloatArray) -> tuple[int, float]:
        """The best candidate of ``mean`` (higher is better; -inf excluded) and its lag in
        frames, refined below a frame by a parabola."""
        best = int(mean.argmax())
        lag = float(self._lags[best])
        if 0 < best < mean.size - 1:
            y0, y1, y2 = mean[best - 1 : best + 2].tolist()
            curvature = y0 - 2.0 * y1 + y2
            if math.isfinite(curvature) and curvature < 0.0:
                lag += min(0.5, max(-0.5, 0.5 * (y0 - y2) / curvature))
        return best, lag

    def _covered(self) -> FloatArray | None:
        """Which candidates have enough pairs to win (None before anything was compared)."""
        total = self._count.sum(axis=1)
        best_total = float(total.max())
        if best_total <= 0.5:
            return None
        return np.asarray(total >= MIN_CANDIDATE_COVERAGE * best_total)


def unknown_live_score() -> LiveScore:
    nan = float("nan")
    return LiveScore(nan, dict.fromkeys(FEATURE_NAMES, nan), nan)


class LiveScorer(LiveWindow):
    """The paper's scorer live: eq. 10 of the five feature vectors, against ``expert`` over
    the last ``window_s`` seconds.

    ``update(joints, time_s)``: ``joints`` is the student's ``(25, 3)`` skeleton (NaN where
    missing), ``time_s`` the time since the expert's clip started playing. A time earlier
    than the last one starts the scoring afresh (the routine was restarted). ``mirror``:
    the student performs the expert's mirror image (limbs are the student's own).
    """

    def __init__(self, expert: MotionClip, window_s: float = 2.0, mirror: bool = False) -> None:
        super().__init__(expert, window_s, mirror)
        vectors = feature_vectors(self._ref.positions_m)
        known = np.isfinite(vectors[..., 0])
        frames = vectors.shape[0]
        # One extra all-unknown row stands for "no expert frame at this lag".
        self._expert = np.zeros((frames + 1, FEATURE_COUNT, 3))
        self._expert[:frames] = np.where(known[..., None], vectors, 0.0)
        self._expert_known = np.zeros((frames + 1, FEATURE_COUNT))
        self._expert_known[:frames] = known
        self._turned_for: float | None = None
        self._turn = np.eye(3)

    def update(self, student_joints: npt.ArrayLike, time_s: float) -> LiveScore:
        """Add one student frame and return the last window's scores."""
        pos, t = self._begin(student_joints, time_s)
        seg = pos[_ENDS] - pos[_STARTS]
        norm = np.sqrt((seg * seg).sum(axis=1))
        known = norm > MIN_SEGMENT_M  # False for NaN too
        unit = np.where(known[:, None], seg / np.where(known, norm, 1.0)[:, None], 0.0)
        unit = unit @ self._rotation().T
        idx = self._expert_rows(t)
        dots = (self._expert[idx] * unit).sum(axis=2)  # (candidates, 5)
        both = self._expert_known[idx] * known
        self._push(50.0 * (dots + 1.0) * both, both, t)
        return self._score()

    def _rotation(self) -> FloatArray:
        """The turn of the student's start facing onto the expert's (made once per change)."""
        if self._turned_for != self._student_yaw:
            self._turned_for = self._student_yaw
            self._turn = np.eye(3)
            if self._expert_yaw is not None and self._student_yaw is not None:
                angle = self._expert_yaw - self._student_yaw
                c, s = math.cos(angle), math.sin(angle)
                self._turn = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        return self._turn

    def _score(self) -> LiveScore:
        covered = self._covered()
        if covered is None:
            return unknown_live_score()
        total = self._count.sum(axis=1)
        mean = np.where(covered, self._sum.sum(axis=1) / np.maximum(total, 1.0), -np.inf)
        best, lag = self._best(mean)
        counts = self._count[best]
        limb = np.where(counts > 0.5, self._sum[best] / np.maximum(counts, 1.0), np.nan)
        return LiveScore(
            similarity_pct=float(mean[best]),
            per_limb_pct=dict(zip(FEATURE_NAMES, limb.tolist(), strict=True)),
            lag_ms=1000.0 * lag / self._fps,
        )
