"""Kicks from a foot's height over time: onset, peak and end.

A kick lifts the foot far above where it stands (PRECOG's front and side kicks raise the
ankle 0.4-1.1 m); steps, weight shifts and stances lift it a few centimetres. So a kick is a
stretch where the foot rises more than :data:`KICK_RISE_M` above its floor level; it starts
when the foot last left the floor band before that (:data:`FLOOR_BAND_M`), peaks at its
highest point and ends when it is back in the band (or at the low point between two kicks
of the same leg, :data:`SPLIT_M`). The height is the IMU-tracked ankle
(``capture.imu.fusion``), not the depth skeleton's alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from capture.arrays import FloatArray

KICK_RISE_M = 0.25
FLOOR_BAND_M = 0.08
# A kick whose foot comes back down to this height (but not onto the floor) and rises past
# KICK_RISE_M again is two kicks (PRECOG's front kick straight into a side kick with the
# same leg touches down for an instant); the first ends and the second starts at the lowest
# point between them. A chambered kick's dip stays higher than this.
SPLIT_M = 0.15
# Where the foot stands: this percentile of its height over the take (it is down most of it).
FLOOR_PERCENTILE = 25.0


@dataclass(frozen=True)
class Kick:
    side: str
    onset_s: float
    peak_s: float
    end_s: float
    peak_height_m: float  # above the floor level

    def overlaps(self, start_s: float, end_s: float) -> bool:
        return self.onset_s < end_s and start_s < self.end_s


def floor_level(height_m: FloatArray) -> float:
    finite = height_m[np.isfinite(height_m)]
    return float(np.percentile(finite, FLOOR_PERCENTILE)) if finite.size else 0.0


class KickDetector:
    """Streaming detection: feed (time, height above the floor level), collect kicks."""

    def __init__(self, side: str) -> None:
        self.side = side
        self._left_floor_s: float | None = None  # when the foot last left the floor band
        self._in_kick = False
        self._peak: tuple[float, float] = (0.0, -np.inf)
        self._valley: tuple[float, float] | None = None  # lowest point after a dip
        self.kicks: list[Kick] = []

    @property
    def active(self) -> bool:
        """A kick is under way (the foot is above the floor band since a rise)."""
        return self._in_kick

    def update(self, t_s: float, height_m: float) -> Kick | None:
        """The kick that ended at this sample, if any."""
        if not np.isfinite(height_m):
            return None
        if height_m <= FLOOR_BAND_M:
            done = self._end(t_s) if self._in_kick else None
            self._left_floor_s = None
            return done
        if self._left_floor_s is None:
            self._left_floor_s = t_s
        if not self._in_kick:
            if height_m > KICK_RISE_M:
                self._in_kick = True
                self._peak = (t_s, height_m)
                self._valley = None
            return None
        done = None
        if height_m < SPLIT_M and (self._valley is None or height_m < self._valley[1]):
            self._valley = (t_s, height_m)
        if self._valley is not None and height_m > KICK_RISE_M:
            # Down near the floor and up again: the first kick ends at the valley.
            valley_s = self._valley[0]
            done = self._end(valley_s)
            self._left_floor_s = valley_s
            self._in_kick = True
            self._peak = (t_s, height_m)
            self._valley = None
        if height_m > self._peak[1] and self._valley is None:
            self._peak = (t_s, height_m)
        return done

    def _end(self, t_s: float) -> Kick:
        onset = self._left_floor_s if self._left_floor_s is not None else self._peak[0]
        kick = Kick(self.side, onset, self._peak[0], t_s, self._peak[1])
        self.kicks.append(kick)
        self._in_kick = False
        self._valley = None
        return kick

    def flush(self, t_s: float) -> list[Kick]:
        """End of the take: a kick still in the air ends here."""
        if self._in_kick:
            self._end(t_s)
        return self.kicks


def detect_kicks(times_s: FloatArray, height_m: FloatArray, side: str) -> list[Kick]:
    """Every kick of a take from the foot's height (absolute; the floor level is taken out)."""
    if times_s.size == 0:
        return []
    floor = floor_level(height_m)
    det = KickDetector(side)
    for t, h in zip(times_s.tolist(), (height_m - floor).tolist(), strict=True):
        det.update(t, h)
    return det.flush(float(times_s[-1]))
