"""The paper's accuracy metric (eq. 10) and joint position errors against a reference.

For a joint vector (Shoulder->Wrist for a hand, Hip->Ankle for a foot), accuracy is the
mean over frames of ``(v_ref . v_est + 1) / 2`` with unit vectors, as a percentage: 100%
for identical directions, 50% for perpendicular ones, 0% for opposite ones.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from capture.arrays import FloatArray
from capture.skeleton import RECONSTRUCTION_JOINTS
from capture.skeleton import Joint as J

# The paper's four limb vectors (Tables 1 and 2): RHand, LHand, RFoot, LFoot.
ACCURACY_VECTORS: dict[str, tuple[int, int]] = {
    "RHand": (J.ShoulderRight, J.WristRight),
    "LHand": (J.ShoulderLeft, J.WristLeft),
    "RFoot": (J.HipRight, J.AnkleRight),
    "LFoot": (J.HipLeft, J.AnkleLeft),
}


def _unit(v: FloatArray) -> FloatArray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(v / np.linalg.norm(v, axis=-1, keepdims=True))


def vector_accuracy(
    reference: npt.ArrayLike, estimate: npt.ArrayLike, start: int, end: int
) -> float:
    """Eq. 10 for one joint vector over frames where both are known (percent; NaN if none)."""
    ref = np.asarray(reference, dtype=np.float64)
    est = np.asarray(estimate, dtype=np.float64)
    a = _unit(ref[:, end] - ref[:, start])
    b = _unit(est[:, end] - est[:, start])
    dots = np.sum(a * b, axis=-1)
    dots = dots[np.isfinite(dots)]
    if dots.size == 0:
        return float("nan")
    return float(100.0 * np.mean((dots + 1.0) / 2.0))


def limb_accuracies(reference: npt.ArrayLike, estimate: npt.ArrayLike) -> dict[str, float]:
    """Eq. 10 for RHand, LHand, RFoot, LFoot and their average (``"average"``)."""
    out = {
        name: vector_accuracy(reference, estimate, a, b)
        for name, (a, b) in ACCURACY_VECTORS.items()
    }
    out["average"] = float(np.nanmean(list(out.values())))
    return out


def joint_errors_mm(
    reference: npt.ArrayLike,
    estimate: npt.ArrayLike,
    joints: tuple[int, ...] = RECONSTRUCTION_JOINTS,
) -> FloatArray:
    """Per frame and joint position error (mm), NaN where the estimate lacks the joint."""
    ref = np.asarray(reference, dtype=np.float64)[:, list(joints)]
    est = np.asarray(estimate, dtype=np.float64)[:, list(joints)]
    return np.asarray(np.linalg.norm(est - ref, axis=-1) * 1000.0)
