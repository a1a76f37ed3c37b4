"""Eq. 10 per feature and frame, and what a session report makes of it.

The paper's similarity of two unit vectors is ``(v_expert . v_student + 1) / 2``: 100%
for the same direction, 50% for perpendicular ones, 0% for opposite ones. A session's
similarity is the mean over its aligned frames and the five features; a limb's is the
mean over the frames; the worst moments are the short stretches of the expert's routine
where the student matched least.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from capture.arrays import FloatArray
from scoring.features import FEATURE_NAMES

# A worst moment is this long: about one Taekwondo strike or one dance step (PRECOG's
# labelled actions last 33-40 frames at 30 fps), so it names one movement, not a whole
# phrase, and is long enough that a single glitching frame cannot make one.
WORST_WINDOW_S = 1.0
# How many worst moments a report lists: enough to show a pattern, few enough to act on.
WORST_MOMENT_COUNT = 3
# A window needs this share of its frames scored to count (a stretch where the tracker
# lost the student says nothing about their form).
MIN_WINDOW_COVERAGE = 0.5


@dataclass(frozen=True)
class WorstMoment:
    """A stretch of the expert's time (seconds) where the student matched least."""

    start_s: float
    end_s: float
    limb: str  # the feature that matched least in the stretch (a FEATURE_NAMES entry)
    similarity_pct: float  # the stretch's mean over its frames and the five features


def eq10(expert: FloatArray, student: FloatArray) -> FloatArray:
    """Eq. 10 in percent for unit vectors ``(..., 3)`` -> ``(...)``, NaN where either is NaN."""
    dots = np.einsum("...k,...k->...", expert, student)
    return np.asarray(50.0 * (np.clip(dots, -1.0, 1.0) + 1.0))


def session_similarity(per_frame: FloatArray) -> float:
    """Mean of ``(T, 5)`` per-feature similarities over the frames and features they have."""
    finite = np.isfinite(per_frame)
    if not finite.any():
        return float("nan")
    return float(per_frame[finite].mean())


def limb_similarities(per_frame: FloatArray) -> dict[str, float]:
    """Each feature's mean over the frames where it is known (NaN for a feature never seen)."""
    finite = np.isfinite(per_frame)
    counts = finite.sum(axis=0)
    sums = np.where(finite, per_frame, 0.0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        means = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
    return {name: float(means[k]) for k, name in enumerate(FEATURE_NAMES)}


def window_sums(values: FloatArray, width: int) -> tuple[FloatArray, FloatArray]:
    """Sums and counts of the known values of ``(T, K)`` over every window of ``width``
    frames (one per start frame): two ``(T - width + 1, K)`` arrays."""
    finite = np.isfinite(values)
    zero = np.zeros((1, values.shape[1]))
    csum = np.concatenate([zero, np.cumsum(np.where(finite, values, 0.0), axis=0)])
    ccount = np.concatenate([zero, np.cumsum(finite, axis=0, dtype=np.float64)])
    return csum[width:] - csum[:-width], ccount[width:] - ccount[:-width]


@dataclass(frozen=True)
class WindowSeries:
    """A score for every window of ``width`` frames of the expert's time (one per start
    frame from ``start_frame``): overall ``(W,)`` and per limb ``(W, 5)``, NaN where a
    window has too little known (``MIN_WINDOW_COVERAGE``)."""

    start_frame: int
    width: int
    overall: FloatArray
    per_limb: FloatArray

    def worst_moments(self, fps: float, count: int = WORST_MOMENT_COUNT) -> list[WorstMoment]:
        """The ``count`` non-overlapping windows with the lowest overall score, worst first;
        each names the limb with the lowest score there."""
        out: list[WorstMoment] = []
        taken = np.zeros(self.overall.size, dtype=bool)
        for _ in range(count):
            candidates = np.where(taken | ~np.isfinite(self.overall), np.inf, self.overall)
            if candidates.size == 0:
                break
            start = int(np.argmin(candidates))
            if not np.isfinite(candidates[start]):
                break
            # No later window may overlap this one.
            taken[max(0, start - self.width + 1) : start + self.width] = True
            limbs = np.where(np.isfinite(self.per_limb[start]), self.per_limb[start], np.inf)
            first = self.start_frame + start
            out.append(
                WorstMoment(
                    start_s=first / fps,
                    end_s=(first + self.width) / fps,
                    limb=FEATURE_NAMES[int(np.argmin(limbs))],
                    similarity_pct=float(self.overall[start]),
                )
            )
        return out

    def timeline(self, fps: float, step_s: float = 1.0) -> tuple[tuple[float, float], ...]:
        """About one ``(time_s, score)`` a ``step_s``: the window starting there, placed at
        its middle, so the curve dips where the worst moments are."""
        step = max(1, round(step_s * fps))
        return tuple(
            ((self.start_frame + k + 0.5 * self.width) / fps, float(self.overall[k]))
            for k in range(0, self.overall.size, step)
        )


def eq10_windows(
    per_frame: FloatArray, fps: float, window_s: float = WORST_WINDOW_S, start_frame: int = 0
) -> WindowSeries:
    """Eq. 10 means (``(T, 5)`` percent per expert frame from ``start_frame``) over every
    window of ``window_s``: overall the mean over its known frames and features."""
    frames = per_frame.shape[0]
    width = max(1, min(frames, round(window_s * fps)))
    if frames == 0:
        empty = np.empty(0)
        return WindowSeries(start_frame, width, empty, np.empty((0, per_frame.shape[1])))
    win_sum, win_count = window_sums(per_frame, width)
    total_count = win_count.sum(axis=1)
    enough = total_count >= MIN_WINDOW_COVERAGE * width * per_frame.shape[1]
    with np.errstate(invalid="ignore", divide="ignore"):
        overall = np.where(enough, win_sum.sum(axis=1) / total_count, np.nan)
        per_limb = np.where(win_count > 0, win_sum / np.maximum(win_count, 1), np.nan)
    return WindowSeries(start_frame, width, np.asarray(overall), np.asarray(per_limb))


def worst_moments(
    per_frame: FloatArray,
    fps: float,
    window_s: float = WORST_WINDOW_S,
    count: int = WORST_MOMENT_COUNT,
    start_frame: int = 0,
) -> list[WorstMoment]:
    """The ``count`` non-overlapping windows of ``window_s`` with the lowest similarity.

    ``per_frame`` is ``(T, 5)`` eq. 10 in percent on the expert's frames ``start_frame``
    onward (NaN where unknown); the windows slide frame by frame, a window's value is the
    mean over its known features and frames, and its limb is the feature with the lowest
    mean there. Worst first; times are the expert's, from ``start_frame / fps``.
    """
    return eq10_windows(per_frame, fps, window_s, start_frame).worst_moments(fps, count)
