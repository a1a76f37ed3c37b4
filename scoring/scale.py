"""The student's scale: a pose distance as a 0-100 score whose levels mean what they say.

The pose scorer measures how far a student's limbs were from the expert's, relative to
how much the expert moves (``scoring.pose_session``): 0 is the expert's own motion, 1 is
off by as much as the expert's limbs move on average plus ``MOTION_FLOOR`` body sizes.
The scale turns that relative distance ``r`` into

    score = 100 / (1 + (r / SCALE_R50) ** SCALE_STEEPNESS)

which is the form of a logistic regression on ``log r``: fitted, with the two classes
weighted equally, to tell a right move done by another performer from a wrong one, its
value is the chance in percent that a comparison at ``r`` is of the right move. So 50 is
as likely right as wrong, 75 three to one right, 90 nine to one.

The two constants were fitted by ``dojo eval scoring`` (its "scale" line reprints the fit)
on the PRECOG strikes of performers 1, 3, 5, 7 and 10 only (each against the others), and
checked on performers 2, 4, 6 and 8 (docs/scoring.md, "The student's scale").
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from capture.arrays import FloatArray

# Fitted on the choosing half (see above); r at which the score is 50, and how fast the
# score falls around it.
SCALE_R50 = 0.91
SCALE_STEEPNESS = 9.4


def score_of(relative_distance: npt.ArrayLike) -> FloatArray:
    """Scores (0-100) of relative distances (NaN stays NaN; 0 gives 100)."""
    r = np.maximum(np.asarray(relative_distance, dtype=np.float64), 0.0)  # NaN stays NaN
    return np.asarray(100.0 / (1.0 + (r / SCALE_R50) ** SCALE_STEEPNESS))


def score_of_value(relative_distance: float) -> float:
    """:func:`score_of` of one number, in plain arithmetic (the live scorers' per-frame
    path: a tenth of the array form's cost on a single value)."""
    if math.isnan(relative_distance):
        return math.nan
    return 100.0 / (1.0 + math.pow(max(relative_distance, 0.0) / SCALE_R50, SCALE_STEEPNESS))


def distance_of(score_pct: float) -> float:
    """The relative distance at which the scale gives ``score_pct`` (0 < score < 100)."""
    return float(SCALE_R50 * (100.0 / score_pct - 1.0) ** (1.0 / SCALE_STEEPNESS))


def fit_scale(right: npt.ArrayLike, wrong: npt.ArrayLike) -> tuple[float, float]:
    """``(r50, steepness)`` of the logistic regression of "right move" on ``log r``, the
    two classes weighted equally (maximum likelihood, Newton's method)."""
    x = np.log(np.concatenate([np.asarray(right, float), np.asarray(wrong, float)]))
    y = np.concatenate([np.ones(np.size(right)), np.zeros(np.size(wrong))])
    w = np.where(y > 0, 0.5 / max(1, np.size(right)), 0.5 / max(1, np.size(wrong)))
    # P(right) = 1 / (1 + exp(k (x - m))) = sigmoid(a + b x) with b = -k, a = k m.
    a, b = 0.0, -1.0
    for _ in range(100):
        p = 1.0 / (1.0 + np.exp(-(a + b * x)))
        g = np.array([np.sum(w * (y - p)), np.sum(w * (y - p) * x)])
        h = w * p * (1.0 - p)
        hess = np.array([[h.sum(), (h * x).sum()], [(h * x).sum(), (h * x * x).sum()]])
        step = np.linalg.solve(hess, g)
        a, b = a + step[0], b + step[1]
        if np.abs(step).max() < 1e-10:
            break
    steepness = -b
    return float(np.exp(a / steepness)), float(steepness)
