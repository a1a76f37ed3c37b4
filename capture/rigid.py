"""Rigid transforms from point pairs (Kabsch / SVD) and how far apart two poses are."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from capture.arrays import FloatArray
from capture.errors import CaptureError


class DegenerateGeometryError(CaptureError, ValueError):
    """The points do not fix a rigid transform (too few, or all on a line)."""


def kabsch(
    source: npt.ArrayLike, target: npt.ArrayLike, weights: npt.ArrayLike | None = None
) -> FloatArray:
    """``target_from_source`` (4x4) minimising the (weighted) squared distances of pairs.

    ``source`` and ``target`` are ``(N, 3)`` corresponding points. The SVD solution is
    corrected so that it is always a rotation (det +1), never a reflection, even when
    the points are noisy or nearly planar.
    """
    p = np.asarray(source, dtype=np.float64)
    q = np.asarray(target, dtype=np.float64)
    if p.shape != q.shape or p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"expected two (N, 3) arrays of the same shape, got {p.shape}, {q.shape}")
    if p.shape[0] < 3:
        raise DegenerateGeometryError(f"need at least 3 point pairs, got {p.shape[0]}")
    w = np.ones(p.shape[0]) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (p.shape[0],) or np.any(w < 0) or w.sum() <= 0:
        raise ValueError("weights must be (N,), non-negative, and not all zero")
    w = w / w.sum()
    p_mean = w @ p
    q_mean = w @ q
    pc, qc = p - p_mean, q - q_mean
    cov = (pc * w[:, None]).T @ qc
    rot, s = rotation_of_covariance(cov)
    if s[1] < 1e-12 * max(s[0], 1e-300):
        raise DegenerateGeometryError("the points lie on a line: the rotation about it is free")
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = q_mean - rot @ p_mean
    return out


def rotation_of_covariance(cov: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """The rotation best taking centred points onto theirs, from their (weighted) 3x3
    covariance ``sum w p q^T``: the SVD solution corrected to a rotation (det +1), never a
    reflection; and the covariance's singular values (the second near 0: points on a line)."""
    u, s, vt = np.linalg.svd(np.asarray(cov, dtype=np.float64))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    d = 1.0 if d == 0 else d
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T, s


def yaw_of_covariance(cov: npt.ArrayLike) -> FloatArray:
    """The rotation about +y alone best taking centred points onto theirs, from the same
    covariance ``sum w p q^T`` (for two frames that share their up axis: sensors levelled
    on one floor). It maximises ``trace(R cov)``."""
    c = np.asarray(cov, dtype=np.float64)
    angle = np.arctan2(c[2, 0] - c[0, 2], c[0, 0] + c[2, 2])
    cos, sin = float(np.cos(angle)), float(np.sin(angle))
    return np.array([[cos, 0.0, sin], [0.0, 1.0, 0.0], [-sin, 0.0, cos]])


def rotation_angle_deg(rotation: npt.ArrayLike) -> float:
    """Angle of a 3x3 rotation (degrees, 0..180)."""
    r = np.asarray(rotation, dtype=np.float64)
    cos = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(cos)))


def pose_difference(a: npt.ArrayLike, b: npt.ArrayLike) -> tuple[float, float]:
    """(rotation error in degrees, translation error in mm) between two 4x4 poses."""
    pa, pb = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    rot = pa[:3, :3].T @ pb[:3, :3]
    return rotation_angle_deg(rot), float(np.linalg.norm(pa[:3, 3] - pb[:3, 3]) * 1000.0)


def random_pose(rng: np.random.Generator, max_translation_m: float = 2.0) -> FloatArray:
    """A uniformly random rotation and a translation in a cube (for property tests)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    rot = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = rng.uniform(-max_translation_m, max_translation_m, 3)
    return out
