"""The five scoring feature vectors and the one facing alignment of a student to an expert.

A feature is the unit vector of a body segment (``capture.skeleton.SCORING_SEGMENTS``):
shoulder -> wrist for each arm, hip -> ankle for each leg, spine base -> spine shoulder
for the torso. A direction is the same wherever the performer stands (a difference of
two joints) and however tall they are (unit length), so scoring needs no placement and no
body-size normalisation. What still differs between two performers is which way they
face in the room; :func:`facing_alignment` turns the student's whole clip about the
vertical once, so that their facing at the start matches the expert's. A turn done wrong
later in the routine still costs.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from capture.arrays import FloatArray
from capture.clip import MotionClip, resample
from capture.geometry import facing_direction, yaw_of, yaw_rotation
from capture.skeleton import SCORING_SEGMENTS
from capture.skeleton import Joint as J

FEATURE_NAMES: tuple[str, ...] = tuple(name for name, _, _ in SCORING_SEGMENTS)
FEATURE_COUNT = len(FEATURE_NAMES)
_STARTS = [a for _, a, _ in SCORING_SEGMENTS]
_ENDS = [b for _, _, b in SCORING_SEGMENTS]

# Both clips are brought to one rate before anything is compared: 30 fps is the Kinect's
# body-tracking rate (what a live student arrives at), and fine enough for a 100 ms timing
# grace (3 frames) while keeping a 3-minute session at 5,400 frames.
SCORING_FPS = 30.0
# The facing is measured over this much of the start: long enough to average out a
# glitching frame and the sway of a ready stance, short enough to be over before the
# first move of a routine (a Taekwondo form or a dance starts from a still stance).
FACING_WINDOW_S = 0.5
# A segment shorter than this (metres) has no direction worth comparing: the two joints
# coincide (a tracker that put both at one point) and the unit vector would be noise.
MIN_SEGMENT_M = 1e-6


def feature_vectors(positions: npt.ArrayLike) -> FloatArray:
    """Unit vectors of the five scoring segments, ``(T, 5, 3)``, in ``FEATURE_NAMES`` order.

    ``positions`` is ``(T, 25, 3)`` (or ``(25, 3)`` for one frame, giving ``(5, 3)``); a
    vector is NaN where either of its joints is missing (or they coincide).
    """
    pos = np.asarray(positions, dtype=np.float64)
    seg = pos[..., _ENDS, :] - pos[..., _STARTS, :]
    norm = np.linalg.norm(seg, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(norm > MIN_SEGMENT_M, seg / norm, np.nan)
    return np.asarray(out)


# The joints a frame's facing is read from: each left joint and its right twin.
SIDE_JOINTS = np.array([J.ShoulderLeft, J.HipLeft, J.ShoulderRight, J.HipRight])


def frame_facing(joints: FloatArray) -> tuple[float, float] | None:
    """The horizontal direction ``(x, z)`` one ``(25, 3)`` frame faces, not normalised, with
    scalar arithmetic (the live scorers' per-frame path; ``capture.geometry.facing_direction``
    is the batch form): left minus right, shoulders plus hips, crossed with up. None where
    neither pair is seen or they coincide."""
    return facing_of_sides(joints[SIDE_JOINTS])


def facing_of_sides(sides: FloatArray) -> tuple[float, float] | None:
    """:func:`frame_facing` of the ``(4, 3)`` ``SIDE_JOINTS`` of a frame."""
    (sl, hl, sr, hr) = sides.tolist()
    lx = lz = 0.0
    for left, right in ((sl, sr), (hl, hr)):
        dx, dz = left[0] - right[0], left[2] - right[2]
        if math.isfinite(dx) and math.isfinite(dz):
            lx += dx
            lz += dz
    if math.hypot(lx, lz) < MIN_SEGMENT_M:
        return None
    return -lz, lx


def start_facing_yaw(positions: npt.ArrayLike, fps: float, start: int = 0) -> float | None:
    """Yaw (radians, 0 for +z) the performer faces over ``FACING_WINDOW_S`` from ``start``.

    The window starts at the first frame from ``start`` on with a facing (shoulders or
    hips known); None when no such frame has one.
    """
    facing = facing_direction(np.asarray(positions, dtype=np.float64)[max(0, start) :])
    known = np.flatnonzero(np.isfinite(facing).all(axis=-1))
    if known.size == 0:
        return None
    first = int(known[0])
    window = facing[first : first + max(1, round(FACING_WINDOW_S * fps))]
    mean = np.nanmean(window, axis=0)
    if not np.all(np.isfinite(mean)) or float(np.hypot(mean[0], mean[2])) < MIN_SEGMENT_M:
        return None
    return yaw_of(mean)


def facing_alignment(expert_yaw: float | None, student_yaw: float | None) -> FloatArray:
    """The yaw rotation ``(3, 3)`` that turns the student's start facing onto the expert's.

    The identity when either facing is unknown (nothing to align with).
    """
    if expert_yaw is None or student_yaw is None:
        return np.eye(3)
    return yaw_rotation(expert_yaw - student_yaw)


def rotate_vectors(vectors: FloatArray, rotation: FloatArray) -> FloatArray:
    """Apply a ``(3, 3)`` rotation to ``(..., 3)`` vectors (NaN stays NaN)."""
    return np.asarray(vectors @ rotation.T)


def at_scoring_rate(clip: MotionClip, fps: float = SCORING_FPS) -> MotionClip:
    """The clip resampled to ``fps`` (itself when already at that rate)."""
    if abs(clip.fps - fps) < 1e-9:
        return clip
    return resample(clip, fps)


def flat_series(vectors: FloatArray) -> FloatArray:
    """``(T, 5, 3)`` features as a ``(T, 15)`` C-contiguous series, NaN replaced by 0.

    A missing vector at 0 is at distance 1 from every direction: neither a match nor a
    mismatch, so it does not pull a time alignment either way.
    """
    flat = vectors.reshape(vectors.shape[0], -1)
    return np.ascontiguousarray(np.where(np.isfinite(flat), flat, 0.0))
