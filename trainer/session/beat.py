"""The routine's beat: its tempo, the beats on the timeline, the count-in, the clicks due.

A routine file may state its beat (``bpm``: beats per minute of its clips at full speed);
where it does not, the beat is found from the expert's motion (:func:`motion_bpm`): the
period at which the body's speed repeats best. On the timeline each part keeps the beat
of its own tempo (a segment at half speed, or slow practice, beats at half the rate), the
count restarting at each part's start, the first beat of every four accented. A count-in
of up to ``COUNT_IN_BEATS`` beats at the first part's beat ends as the routine starts.
Pure: no sound here (``trainer.ui.sound`` plays the clicks).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from capture.arrays import FloatArray
from capture.skeleton import Joint

# What keeps time in a dance or a form: the feet's steps or the hands' strikes, whichever
# repeats more clearly (the hands of a dancing couple's lead follow the partner, not the beat).
KEEPING_TIME = (
    (Joint.AnkleLeft, Joint.AnkleRight, Joint.FootLeft, Joint.FootRight),
    (Joint.WristLeft, Joint.WristRight, Joint.HandLeft, Joint.HandRight),
)

# Beats in a bar: the first of each four is accented, as a dance count ("5, 6, 7, 8").
BEATS_PER_BAR = 4
COUNT_IN_BEATS = 4
MIN_COUNT_IN_BEATS = 3
MIN_COUNT_IN_INTERVAL_S = 0.25  # never counted in faster than 240 bpm
# The motion's repetition is looked for with periods in this range (0.33 to 2 s: a quick
# step to a slow dance figure); without a clear one the beat is DEFAULT_BPM.
MOTION_BPM_MIN = 30.0
MOTION_BPM_MAX = 180.0
# A repetition slower than this is counted in halves (music's metre is mostly binary: a
# salsa figure of four counts repeating every 1.5 s is clicked every other count).
COUNT_BPM_MIN = 60.0
DEFAULT_BPM = 60.0
# The extremities' speed autocorrelation at the period must reach this for the motion to
# have a beat (on the bundled clips: 0.28 for a salsa figure, under 0.15 for a styled walk).
MIN_BEAT_CORRELATION = 0.2
# A later repetition (twice the period) wins only when this much stronger: the shortest
# period that repeats well is the beat, not the bar.
LONGER_PERIOD_GAIN = 1.1
# A click more than this late (after a pause, a stalled frame) is dropped, not played.
LATE_CLICK_S = 0.15


@dataclass(frozen=True)
class Beat:
    """One beat on the routine's clock (seconds; negative in the count-in)."""

    time_s: float
    accent: bool  # the first beat of a bar
    count_in: bool = False
    number: int = 1  # 1..BEATS_PER_BAR within its bar


def body_speed(positions: FloatArray, fps: float) -> FloatArray:
    """``(T - 1,)`` the mean speed (m/s) of the joints seen in both frames of each step."""
    step = np.linalg.norm(np.diff(np.asarray(positions, dtype=np.float64), axis=0), axis=-1)
    seen = np.isfinite(step)
    counts = seen.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        speed = np.where(counts > 0, np.where(seen, step, 0.0).sum(axis=1) / counts, np.nan)
    return np.asarray(speed * fps)


def motion_bpm(positions: FloatArray, fps: float) -> float | None:
    """The beat of a motion (beats per minute): the shortest period in ``MOTION_BPM_MIN``
    .. ``MOTION_BPM_MAX`` at which the speed of the feet (or of the hands, where they
    repeat more clearly) repeats itself, counted in halves while slower than
    ``COUNT_BPM_MIN``. None when no period repeats at least ``MIN_BEAT_CORRELATION`` (a
    single strike, a held pose, a clip too short to tell)."""
    found = [
        _repetition(body_speed(np.asarray(positions)[:, list(j)], fps), fps) for j in KEEPING_TIME
    ]
    best = max((f for f in found if f is not None), default=None)
    if best is None:
        return None
    bpm = 60.0 / best[1]
    while bpm < COUNT_BPM_MIN:
        bpm *= 2.0
    return bpm


def _repetition(speed: FloatArray, fps: float) -> tuple[float, float] | None:
    """(correlation, period in s) of the shortest clear repetition of ``speed``."""
    speed = speed[np.isfinite(speed)]
    shortest = max(1, math.floor(fps * 60.0 / MOTION_BPM_MAX))
    longest = math.ceil(fps * 60.0 / MOTION_BPM_MIN)
    if speed.size < 2 * longest:
        return None
    x = speed - speed.mean()
    energy = float(x @ x)
    if energy <= 0.0:
        return None
    lags = np.arange(shortest, longest + 1)
    corr = np.array([float(x[:-k] @ x[k:]) / energy * x.size / (x.size - k) for k in lags])
    peaks = [i for i in range(1, lags.size - 1) if corr[i - 1] < corr[i] >= corr[i + 1]]
    strong = [i for i in peaks if corr[i] >= MIN_BEAT_CORRELATION]
    if not strong:
        return None
    best = strong[0]
    for i in strong[1:]:
        if corr[i] > LONGER_PERIOD_GAIN * corr[best]:
            best = i
    # The peak between frames, by a parabola through its neighbours.
    y0, y1, y2 = corr[best - 1], corr[best], corr[best + 1]
    curvature = y0 - 2.0 * y1 + y2
    shift = 0.5 * (y0 - y2) / curvature if curvature < 0.0 else 0.0
    return float(y1), float((lags[best] + max(-0.5, min(0.5, shift))) / fps)


def part_beats(start_s: float, end_s: float, interval_s: float) -> list[Beat]:
    """The beats of one part: from its start, every ``interval_s``, until its end."""
    count = max(1, math.floor((end_s - start_s) / interval_s + 1e-9) + 1)
    return [
        Beat(start_s + k * interval_s, k % BEATS_PER_BAR == 0, False, k % BEATS_PER_BAR + 1)
        for k in range(count)
    ]


def beat_interval_s(bpm: float, tempo: float) -> float:
    """Seconds between two beats of a part played at ``tempo`` of a ``bpm`` beat."""
    return 60.0 / bpm / tempo


def count_in_interval_s(interval_s: float, available_s: float) -> float:
    """The count-in's beat: the first part's ``interval_s``, or twice its rate (and again)
    while fewer than ``MIN_COUNT_IN_BEATS`` of it fit in ``available_s`` (as a musician
    counts a slow tune in halves), so a half-speed start still gets a count."""
    while interval_s > MIN_COUNT_IN_INTERVAL_S and available_s / interval_s < MIN_COUNT_IN_BEATS:
        interval_s /= 2.0
    return interval_s


def count_in(interval_s: float, available_s: float) -> list[Beat]:
    """Up to ``COUNT_IN_BEATS`` beats before 0 at :func:`count_in_interval_s`, the last one
    beat before the start, all within the ``available_s`` before it (the countdown)."""
    interval_s = count_in_interval_s(interval_s, available_s)
    fits = min(COUNT_IN_BEATS, math.floor(available_s / interval_s + 1e-9))
    first = COUNT_IN_BEATS - fits + 1  # the count ends on the bar's last beat: "2, 3, 4"
    return [Beat(-(fits - k) * interval_s, first + k == 1, True, first + k) for k in range(fits)]


class BeatClock:
    """Hands out each beat once as the clock passes it (:meth:`due`), dropping beats it
    reached too late to play in time; says which beat was the last (:meth:`last`)."""

    def __init__(self, beats: Sequence[Beat]) -> None:
        self._beats = sorted(beats, key=lambda b: b.time_s)
        self._times = np.array([b.time_s for b in self._beats])
        self._next = 0

    def due(self, time_s: float) -> list[Beat]:
        out: list[Beat] = []
        while self._next < len(self._beats) and self._beats[self._next].time_s <= time_s:
            beat = self._beats[self._next]
            self._next += 1
            if time_s - beat.time_s <= LATE_CLICK_S:
                out.append(beat)
        return out

    def last(self, time_s: float) -> Beat | None:
        """The latest beat at or before ``time_s`` (None before the first)."""
        i = int(np.searchsorted(self._times, time_s, side="right")) - 1
        return self._beats[i] if i >= 0 else None
