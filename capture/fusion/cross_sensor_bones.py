"""Bone lengths from several sensors' T-pose that tracker noise does not lengthen.

A bone's length measured from one noisy skeleton, ``|v + e|``, is too long on average: the
error ``e`` adds its own size in the directions across the bone. For a long bone the excess
is small (a 30 cm thigh with 6 cm of error per axis comes out about 1 cm long), for a short
one it is most of the answer: a 9.5 cm foot between an ankle and a foot joint each tracked
to 7 cm comes out 15-24 cm, whatever the median over frames or sensors. The dot product of
two sensors' bone vectors, ``(v + e1) . (v + e2)``, has the square of the true length as
its mean when their errors are independent, as two trackers' are, per-session offsets
included. So each sensor's T-pose is taken as its median over the window, its labels are
put the way the reference sensor's are (a sensor behind the performer reports them
swapped), and a bone's length is the square root of the median of the dot products over
all pairs of sensors that see both of its joints.
"""

from __future__ import annotations

import warnings

import numpy as np
import numpy.typing as npt

from capture.arrays import FloatArray
from capture.skeleton import BONES, MIRROR, TRACKED

_PARENTS = np.array([p for p, _ in BONES])
_CHILDREN = np.array([c for _, c in BONES])
_MIRROR = np.array(MIRROR)
_PAIRED = np.flatnonzero(np.arange(_MIRROR.size) != _MIRROR)
# A joint counts for a sensor when it is tracked in at least this share of the window.
MIN_TRACKED_SHARE = 0.5


def cross_sensor_bone_lengths(views: npt.ArrayLike, states: npt.ArrayLike) -> FloatArray:
    """``(len(BONES),)`` lengths (m) from a T-pose window seen by several sensors.

    ``views`` ``(W, S, 25, 3)`` world-frame joints (reference sensor first, NaN where not
    reported), ``states`` ``(W, S, 25)``. NaN for a bone that fewer than two sensors see,
    or whose pairs' median dot product is not positive.
    """
    joints = np.asarray(views, dtype=np.float64)
    tracked = (np.asarray(states) == TRACKED) & np.isfinite(joints).all(axis=-1)
    with warnings.catch_warnings():  # joints a sensor never tracks: all-NaN, dropped below
        warnings.simplefilter("ignore", RuntimeWarning)
        pose = np.nanmedian(np.where(tracked[..., None], joints, np.nan), axis=0)  # (S, 25, 3)
    pose[tracked.mean(axis=0) < MIN_TRACKED_SHARE] = np.nan
    for s in range(1, pose.shape[0]):
        direct = np.linalg.norm(pose[s, _PAIRED] - pose[0, _PAIRED], axis=-1)
        crossed = np.linalg.norm(pose[s, _PAIRED] - pose[0, _MIRROR[_PAIRED]], axis=-1)
        both = np.isfinite(direct) & np.isfinite(crossed)
        if both.any() and crossed[both].sum() < direct[both].sum():
            pose[s] = pose[s, _MIRROR]
    vectors = pose[:, _CHILDREN] - pose[:, _PARENTS]  # (S, B, 3)
    seen = np.isfinite(vectors).all(axis=-1)  # (S, B)
    first, second = np.triu_indices(pose.shape[0], k=1)
    dots = np.einsum("pbk,pbk->pb", vectors[first], vectors[second])  # (pairs, B)
    dots = np.where(seen[first] & seen[second], dots, np.nan)
    lengths = np.full(len(BONES), np.nan)
    counted = np.isfinite(dots).any(axis=0)
    if counted.any():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            squared = np.nanmedian(dots[:, counted], axis=0)
        lengths[counted] = np.where(squared > 0, np.sqrt(np.maximum(squared, 0.0)), np.nan)
    return lengths
