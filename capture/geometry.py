"""Small geometry helpers on arrays: rigid transforms and the performer's facing."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from capture.arrays import FloatArray
from capture.skeleton import J

UP = np.array([0.0, 1.0, 0.0])


def invert_pose(target_from_source: FloatArray) -> FloatArray:
    """Inverse of a rigid 4x4 transform (``source_from_target``)."""
    r = target_from_source[:3, :3]
    t = target_from_source[:3, 3]
    out = np.eye(4)
    out[:3, :3] = r.T
    out[:3, 3] = -r.T @ t
    return out


def transform_points(
    target_from_source: npt.NDArray[np.floating], points: npt.NDArray[np.floating]
) -> FloatArray:
    """Apply a 4x4 transform to ``(..., 3)`` points (NaN stays NaN)."""
    r = np.asarray(target_from_source[:3, :3], dtype=np.float64)
    t = np.asarray(target_from_source[:3, 3], dtype=np.float64)
    return np.asarray(points, dtype=np.float64) @ r.T + t


def facing_direction(joints: npt.NDArray[np.floating]) -> FloatArray:
    """Horizontal unit vector the performer faces, ``(..., 3)``, from shoulders and hips.

    The performer's left minus right, crossed with up, points forward (y up, right-handed).
    NaN where neither shoulders nor hips are known.
    """
    j = np.asarray(joints, dtype=np.float64)
    shoulders = j[..., J.ShoulderLeft, :] - j[..., J.ShoulderRight, :]
    hips = j[..., J.HipLeft, :] - j[..., J.HipRight, :]
    left = np.where(np.isfinite(shoulders), shoulders, 0.0) + np.where(np.isfinite(hips), hips, 0.0)
    forward = np.cross(left, UP)
    forward[..., 1] = 0.0
    norm = np.linalg.norm(forward, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = forward / norm
    out[(norm[..., 0] < 1e-9)] = np.nan
    return np.asarray(out)


def yaw_rotation(angle_rad: float) -> FloatArray:
    """Rotation about world y by ``angle_rad`` (counter-clockwise seen from above)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def yaw_of(direction: npt.NDArray[np.floating]) -> float:
    """Yaw angle of a horizontal direction, zero for +z, positive toward +x."""
    return float(np.arctan2(direction[0], direction[2]))
