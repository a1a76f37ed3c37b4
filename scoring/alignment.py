"""Temporal alignment of a student's feature series to an expert's, and the timing score.

Two stages, because students err in time in two ways:

1. A constant lag (the student starts late, or reacts a fixed time behind the screen).
   :func:`estimate_lag` finds it as the integer shift within ``MAX_LAG_S`` that maximises
   the mean eq. 10 similarity of the overlapping frames (one FFT cross-correlation of the
   15-dimensional feature series, normalised by the count of frames and features both
   clips know at each shift), refined below a frame by a parabola through the peak and
   its two neighbours.
2. Tempo drift around that lag (a step held too long, a phrase rushed). After the lag is
   removed, :func:`warp` runs dynamic time warping (``dtaidistance``, C) on the 15-dim
   series in a band of ``DTW_BAND_S``, so the form score compares each expert frame with
   the student frames that did the same thing.

The form score is computed on the warped pairs, so it does not punish timing twice;
timing has its own score (:func:`timing_score`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.fft import irfft, next_fast_len, rfft

from capture.arrays import FloatArray, IntArray
from scoring.errors import ScoringError
from scoring.features import flat_series
from scoring.similarity import eq10

# The constant lag is searched within this many seconds either way: a student following
# a screen reacts 0.2-0.5 s late, one starting a recording by hand can be a second off;
# a wider search could lock onto the wrong repetition of a repeated step (salsa's basic
# step takes 2.9 s, and its second half is its first with the feet swapped).
MAX_LAG_S = 1.5
# A shift must leave at least this much of the shorter clip overlapping, and at least
# MIN_OVERLAP_S: a constant lag is a small offset between two performances of the same
# routine, and a shift that needs more than a fifth of a clip hanging off the end to win
# is pairing different moves (on short clips, a kick with the stance around it).
MIN_OVERLAP_SHARE = 0.8
MIN_OVERLAP_S = 0.5
# The warping band around the lag-corrected diagonal: a student who follows the expert's
# video is pulled back into time by it, so drift around the constant lag stays within
# about one movement (1 s); a wider band would let the warp pair a wrong move with a
# right one from elsewhere and hide the error from the form score.
DTW_BAND_S = 1.0
# Cost (squared feature distance over the 15 dimensions) of each non-diagonal warping
# step. Tracker noise of 1-2 cm on the joints moves a limb vector by 2-5 degrees, about
# 0.01 of squared distance over five features; a step must gain more than that, so noise
# alone does not bend the path, while a real hold or rush (distances of 0.1-1) still does.
DTW_STEP_PENALTY = 0.02

# Timing score. Movement within about 100 ms of the beat is perceived as in time (the
# window of audio-visual synchrony is of that order), so lag up to there is free; beyond
# it each millisecond costs TIMING_POINTS_PER_MS, so a student a full second late
# (a whole strike behind) scores 10%.
LAG_GRACE_MS = 100.0
TIMING_POINTS_PER_MS = 0.1
# The path's mean distance from the diagonal is free up to one and a half frames at
# 30 fps (the warp's own quantisation and jitter), then costs at the same rate as lag:
# a drift is a lag that changes.
WARP_GRACE_MS = 50.0


@dataclass(frozen=True)
class Alignment:
    """The warped pairing of an expert stretch with the lag-corrected student.

    ``expert_start``: the expert frame where the overlap begins; ``per_frame``: ``(n, 5)``
    eq. 10 percent for each expert frame of the overlap (mean over the student frames the
    warp paired with it); ``deviation_frames``: ``(n,)`` the mean paired student frame
    minus the expert frame, after the lag; ``tempo_ratio``: the student's speed over the
    expert's along the path (1 the same, above 1 faster).
    """

    lag_frames: float
    expert_start: int
    per_frame: FloatArray
    deviation_frames: FloatArray
    tempo_ratio: float


def lag_curve(
    expert: FloatArray, student: FloatArray, max_lag: int
) -> tuple[IntArray, FloatArray, FloatArray]:
    """Mean eq. 10 dot products for every integer lag in ``[-max_lag, max_lag]``.

    ``expert``, ``student``: ``(T, 5, 3)`` unit vectors (NaN where missing). Lag ``L``
    pairs expert frame ``i`` with student frame ``i + L`` (positive: the student is late).
    Returns the lags, the mean dot product at each (NaN with no overlap) and the count of
    known (frame, feature) pairs behind it.
    """
    te, ts = expert.shape[0], student.shape[0]
    e = flat_series(expert)
    s = flat_series(student)
    me = np.isfinite(expert[..., 0]).astype(np.float64)
    ms = np.isfinite(student[..., 0]).astype(np.float64)
    n = next_fast_len(te + ts - 1, real=True)
    # cross[L mod n] = sum_i s[i + L] . e[i], summed over the channels in frequency space.
    dots = irfft((rfft(s, n, axis=0) * np.conj(rfft(e, n, axis=0))).sum(axis=1), n)
    counts = irfft((rfft(ms, n, axis=0) * np.conj(rfft(me, n, axis=0))).sum(axis=1), n)
    lags = np.arange(-max_lag, max_lag + 1, dtype=np.int64)
    idx = np.mod(lags, n)
    count = np.rint(counts[idx])
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, dots[idx] / np.maximum(count, 1.0), np.nan)
    return lags, np.asarray(mean), np.asarray(count)


def estimate_lag(
    expert: FloatArray, student: FloatArray, fps: float, max_lag_s: float = MAX_LAG_S
) -> float:
    """The student's constant lag in frames (sub-frame; positive: the student is late).

    Raises :class:`ScoringError` when no shift leaves enough overlap with known features.
    """
    te, ts = expert.shape[0], student.shape[0]
    min_overlap = max(1, round(max(MIN_OVERLAP_S * fps, MIN_OVERLAP_SHARE * min(te, ts))))
    max_lag = max(0, min(round(max_lag_s * fps), ts - 1, te - 1))
    lags, mean, count = lag_curve(expert, student, max_lag)
    overlap = np.minimum(te, ts - lags) - np.maximum(0, -lags)
    ok = (overlap >= min(min_overlap, te, ts)) & (count > 0) & np.isfinite(mean)
    if not ok.any():
        raise ScoringError("the clips never show the same limb at the same time")
    score = np.where(ok, mean, -np.inf)
    best = int(np.argmax(score))
    lag = float(lags[best])
    if 0 < best < lags.size - 1 and ok[best - 1] and ok[best + 1]:
        y0, y1, y2 = score[best - 1], score[best], score[best + 1]
        curvature = y0 - 2.0 * y1 + y2
        if curvature < 0.0:
            lag += float(np.clip(0.5 * (y0 - y2) / curvature, -0.5, 0.5))
    return lag


def shifted(student: FloatArray, lag_frames: float, expert_frames: int) -> tuple[int, FloatArray]:
    """The student's features at expert frames ``i`` shifted by the lag: ``s(i + lag)``.

    Linear interpolation between the two nearest student frames, renormalised to unit
    length. Returns the first expert frame of the overlap and ``(n, 5, 3)`` for the
    overlap's ``n`` frames (empty when there is none).
    """
    ts = student.shape[0]
    first = max(0, int(np.ceil(-lag_frames - 1e-9)))
    last = min(expert_frames - 1, int(np.floor(ts - 1 - lag_frames + 1e-9)))
    if last < first:
        return first, np.empty((0, *student.shape[1:]))
    t = np.arange(first, last + 1) + lag_frames
    lo = np.clip(np.floor(t).astype(np.int64), 0, ts - 1)
    hi = np.minimum(lo + 1, ts - 1)
    w = (t - lo)[:, None, None]
    a, b = student[lo], student[hi]
    # Where the weight on a side is nil its NaN must not spoil the other side.
    mixed = np.where(w > 1e-9, b, 0.0) * w + np.where(w < 1.0 - 1e-9, a, 0.0) * (1.0 - w)
    mixed = np.where((w > 1e-9) & ~np.isfinite(b), np.nan, mixed)
    mixed = np.where((w < 1.0 - 1e-9) & ~np.isfinite(a), np.nan, mixed)
    norm = np.linalg.norm(mixed, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(norm > 1e-9, mixed / norm, np.nan)
    return first, np.asarray(out)


def warping_path(
    expert: FloatArray,
    student: FloatArray,
    band_frames: int,
    step_penalty: float = DTW_STEP_PENALTY,
) -> IntArray:
    """DTW path ``(P, 2)`` (expert frame, student frame) on the flattened series, in a band.

    ``expert`` and ``student`` are ``(T, K, 3)`` (NaN read as 0, see :func:`flat_series`);
    ``step_penalty`` is the squared distance each non-diagonal step costs.
    """
    # Imported here so that scoring imports (and the command line builds) where the
    # trainer extra is not installed, as on a capture node.
    from dtaidistance import dtw_ndim

    path = dtw_ndim.warping_path(
        flat_series(expert),
        flat_series(student),
        window=max(1, band_frames),
        penalty=float(np.sqrt(step_penalty)),  # dtaidistance squares the penalty
        use_c=True,
    )
    return np.asarray(path, dtype=np.int64).reshape(-1, 2)


def tempo_from_path(path: IntArray, band_frames: int) -> float:
    """The student's speed over the expert's: the inverse slope of student on expert frame.

    A least-squares line through the path, leaving out ``band_frames`` at either end
    where the path must bend back to the corners (both series start and end together),
    when the path is long enough to spare them. 1 for a straight path or fewer than two
    frames.
    """
    i = path[:, 0].astype(np.float64)
    j = path[:, 1].astype(np.float64)
    if i.size and i[-1] > 4 * band_frames:
        middle = (i >= band_frames) & (i <= i[-1] - band_frames)
        i, j = i[middle], j[middle]
    if i.size < 2:
        return 1.0
    di = i - i.mean()
    var = float(di @ di)
    if var <= 0.0:
        return 1.0
    slope = float(di @ (j - j.mean())) / var
    return 1.0 / slope if slope > 0.0 else 1.0


@dataclass(frozen=True)
class WarpPath:
    """The lag-corrected student paired with the expert by DTW.

    ``expert_start``: the expert frame where the overlap begins; ``frames``: the overlap's
    length in expert frames; ``path``: ``(P, 2)`` (expert frame from ``expert_start``,
    index into ``moved``); ``moved``: the student's series at the lag-shifted times.
    """

    lag_frames: float
    expert_start: int
    frames: int
    path: IntArray
    moved: FloatArray
    band_frames: int
    # What the path's student index is offset by against the lag-corrected time: 0 when
    # ``moved`` is shifted by the lag, the lag itself when it is the student as recorded.
    path_lag: float = 0.0

    def per_expert_frame(self, pair_values: FloatArray) -> FloatArray:
        """``(P, K)`` values of the path's pairs -> ``(frames, K)``: each expert frame's mean
        over the student frames paired with it (NaN where none is known)."""
        finite = np.isfinite(pair_values)
        sums = np.zeros((self.frames, pair_values.shape[1]))
        counts = np.zeros((self.frames, pair_values.shape[1]))
        np.add.at(sums, self.path[:, 0], np.where(finite, pair_values, 0.0))
        np.add.at(counts, self.path[:, 0], finite)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.asarray(np.where(counts > 0, sums / np.maximum(counts, 1.0), np.nan))

    def deviation_frames(self) -> FloatArray:
        """``(frames,)`` the mean paired student frame minus the expert frame, after the lag."""
        pairs = np.bincount(self.path[:, 0], minlength=self.frames).astype(np.float64)
        offset = np.bincount(
            self.path[:, 0], weights=self.path[:, 1] - self.path[:, 0], minlength=self.frames
        )
        return np.asarray(offset / np.maximum(pairs, 1.0) - self.path_lag)

    def tempo_ratio(self) -> float:
        return tempo_from_path(self.path, self.band_frames)


def warp_path(
    expert: FloatArray,
    student: FloatArray,
    fps: float,
    lag_frames: float,
    step_penalty: float = DTW_STEP_PENALTY,
    whole: bool = False,
) -> WarpPath:
    """Remove the lag from ``student`` (unit vectors, see :func:`shifted`) and pair it with
    ``expert`` by DTW within ``DTW_BAND_S``.

    ``whole``: instead of shifting the student and cutting both to the overlap the lag
    leaves, pair the whole clips (any series, directions or positions), the band widened
    by the lag: a short clip (one strike) keeps all its frames. Raises
    :class:`ScoringError` when the lag leaves no overlap.
    """
    band = round(DTW_BAND_S * fps)
    if whole:
        wide = band + int(np.ceil(abs(lag_frames)))
        path = warping_path(expert, student, wide, step_penalty)
        return WarpPath(lag_frames, 0, expert.shape[0], path, student, band, lag_frames)
    start, moved = shifted(student, lag_frames, expert.shape[0])
    n = moved.shape[0]
    if n == 0:
        raise ScoringError("after the lag, the clips do not overlap")
    path = warping_path(expert[start : start + n], moved, band, step_penalty)
    return WarpPath(lag_frames, start, n, path, moved, band)


def warp(expert: FloatArray, student: FloatArray, fps: float, lag_frames: float) -> Alignment:
    """Remove the lag, warp within ``DTW_BAND_S``, and score every expert frame of the
    overlap with eq. 10. Raises :class:`ScoringError` when the lag leaves no overlap.
    """
    paired = warp_path(expert, student, fps, lag_frames)
    seg = expert[paired.expert_start : paired.expert_start + paired.frames]
    pair_sims = eq10(seg[paired.path[:, 0]], paired.moved[paired.path[:, 1]])  # (P, 5)
    return Alignment(
        lag_frames=lag_frames,
        expert_start=paired.expert_start,
        per_frame=paired.per_expert_frame(pair_sims),
        deviation_frames=paired.deviation_frames(),
        tempo_ratio=paired.tempo_ratio(),
    )


def timing_score(lag_ms: float, mean_deviation_ms: float) -> float:
    """Timing in percent: 100 on the beat, losing points for lag and for warping.

    ``100 - TIMING_POINTS_PER_MS * (max(0, |lag| - LAG_GRACE_MS) +
    max(0, deviation - WARP_GRACE_MS))``, clipped to [0, 100]. ``lag_ms`` is the
    constant lag; ``mean_deviation_ms`` the warping path's mean absolute distance from
    the lag-corrected diagonal (how far the student drifted around that lag). So: no lag
    and a straight path score 100%; 300 ms late on a straight path 80%; on time but
    drifting 250 ms on average 80%.
    """
    lag_cost = max(0.0, abs(lag_ms) - LAG_GRACE_MS)
    warp_cost = max(0.0, mean_deviation_ms - WARP_GRACE_MS)
    return float(np.clip(100.0 - TIMING_POINTS_PER_MS * (lag_cost + warp_cost), 0.0, 100.0))
