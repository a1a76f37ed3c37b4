"""The pose scorer's features: each limb's joints in the body's own frame, in body sizes.

Every frame of a clip becomes ``POINT_COUNT`` points (``(T, 11, 3)``):

- each limb's joints relative to the joint it hangs from (an arm's elbow and wrist from
  its shoulder, a leg's knee and ankle from its hip, the spine shoulder and head from the
  spine base), so a limb's score is about that limb and not about where the body stands;
- turned about the vertical so that the body faces +z in every frame, so the room's
  orientation and a performer's turn between moves do not count as form;
- divided by the performer's body size (trunk plus leg length), so a child and an adult
  doing the same move have the same points;
- and one point for the facing itself: a unit-radius point at the body's yaw relative to
  its facing at the start, scaled by ``FACING_RADIUS``, in the torso, so a turn the
  expert makes and the student does not (or the reverse) still costs.

Distances between two such frames are in body sizes. How far a student may be off is
measured against how much the expert moves (:func:`motion_spread`): a small move done a
little wrong is as wrong as a large move done far off.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import numpy.typing as npt

from capture.arrays import FloatArray, IntArray
from capture.geometry import facing_direction
from capture.skeleton import Joint as J
from scoring.features import FEATURE_NAMES, MIN_SEGMENT_M, SIDE_JOINTS, facing_of_sides

# (limb, the joint it hangs from, its joints), in FEATURE_NAMES order. Hands and feet are
# left out: they are the trackers' noisiest joints and add no shape their wrist or ankle
# does not already show (with them the PRECOG ranking on the choosing half fell from 93.7
# to 92.3 %).
POSE_LIMBS: tuple[tuple[str, J, tuple[J, ...]], ...] = (
    ("left_arm", J.ShoulderLeft, (J.ElbowLeft, J.WristLeft)),
    ("right_arm", J.ShoulderRight, (J.ElbowRight, J.WristRight)),
    ("left_leg", J.HipLeft, (J.KneeLeft, J.AnkleLeft)),
    ("right_leg", J.HipRight, (J.KneeRight, J.AnkleRight)),
    ("torso", J.SpineBase, (J.SpineShoulder, J.Head)),
)
assert tuple(name for name, _, _ in POSE_LIMBS) == FEATURE_NAMES

_ROOTS = np.array([root for _, root, joints in POSE_LIMBS for _ in joints], dtype=np.int64)
_JOINTS = np.array([j for _, _, joints in POSE_LIMBS for j in joints], dtype=np.int64)
# One frame's joints as one gather: the points' joints, their roots, then the facing's.
_FRAME_GATHER = np.concatenate([_JOINTS, _ROOTS, SIDE_JOINTS])
_N_REL = _JOINTS.size
# Which limb each point belongs to; the facing point is the torso's.
LIMB_OF_POINT: IntArray = np.array(
    [k for k, (_, _, joints) in enumerate(POSE_LIMBS) for _ in joints]
    + [FEATURE_NAMES.index("torso")],
    dtype=np.int64,
)
POINT_COUNT = LIMB_OF_POINT.size
POINTS_PER_LIMB: FloatArray = np.bincount(LIMB_OF_POINT).astype(np.float64)
LIMB_STARTS = np.searchsorted(LIMB_OF_POINT, np.arange(len(FEATURE_NAMES)))
assert np.all(np.diff(LIMB_OF_POINT) >= 0)  # each limb's points side by side

# The facing point's radius, in body sizes: about the distance from the spine base to the
# head, so a quarter turn not made costs the torso as much as its top leaning a quarter
# turn away.
FACING_RADIUS = 0.3


def body_size_m(positions: npt.ArrayLike) -> float:
    """A performer's size (metres): trunk (spine base to spine shoulder) plus the mean of
    the two legs (hip to knee to ankle), each bone its median over the frames. NaN when
    none is known."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 25, 3)

    def bone(a: J, b: J) -> float:
        lengths = np.linalg.norm(pos[:, a] - pos[:, b], axis=-1)
        lengths = lengths[np.isfinite(lengths) & (lengths > MIN_SEGMENT_M)]
        return float(np.median(lengths)) if lengths.size else float("nan")

    left = bone(J.HipLeft, J.KneeLeft) + bone(J.KneeLeft, J.AnkleLeft)
    right = bone(J.HipRight, J.KneeRight) + bone(J.KneeRight, J.AnkleRight)
    legs = float(np.nanmean([left, right])) if np.isfinite([left, right]).any() else np.nan
    return bone(J.SpineBase, J.SpineShoulder) + legs


def frame_yaws(positions: npt.ArrayLike) -> FloatArray:
    """``(T,)`` the yaw each frame faces (radians, 0 for +z; NaN where unknown)."""
    facing = facing_direction(np.asarray(positions, dtype=np.float64))
    known = np.isfinite(facing).all(axis=-1)
    yaw = np.full(facing.shape[0], np.nan)
    yaw[known] = np.arctan2(facing[known, 0], facing[known, 2])
    return yaw


def pose_points(positions: npt.ArrayLike, size_m: float, start_yaw: float | None) -> FloatArray:
    """``(T, POINT_COUNT, 3)`` pose points of ``(T, 25, 3)`` positions (NaN where unknown).

    ``size_m``: the performer's body size (:func:`body_size_m`); ``start_yaw``: their
    facing at the start (``scoring.features.start_facing_yaw``), against which the facing
    point is placed (at +z when None).
    """
    pos = np.asarray(positions, dtype=np.float64)
    yaw = frame_yaws(pos)
    rel = pos[:, _JOINTS] - pos[:, _ROOTS]  # (T, 10, 3)
    # Turn each frame by -yaw about y so that the body faces +z (a frame without a facing
    # is left as it is: its shape still counts).
    turn = np.where(np.isfinite(yaw), -yaw, 0.0)
    c, s = np.cos(turn)[:, None], np.sin(turn)[:, None]
    x, y, z = rel[..., 0], rel[..., 1], rel[..., 2]
    body = np.stack([c * x + s * z, y, -s * x + c * z], axis=-1) / size_m
    relative = yaw - (0.0 if start_yaw is None else start_yaw)
    facing = FACING_RADIUS * np.stack(
        [np.sin(relative), np.zeros_like(relative), np.cos(relative)], axis=-1
    )
    return np.asarray(np.concatenate([body, facing[:, None, :]], axis=1))


def per_limb_mean(per_point: FloatArray) -> FloatArray:
    """``(..., P)`` values of the points -> ``(..., 5)`` each limb's mean (a limb's points
    are contiguous; NaN where one of its points is NaN)."""
    return np.asarray(np.add.reduceat(per_point, LIMB_STARTS, axis=-1) / POINTS_PER_LIMB)


def frame_pose_points(joints: FloatArray, size_m: float, start_yaw: float | None) -> FloatArray:
    """:func:`pose_points` of one ``(25, 3)`` frame -> ``(POINT_COUNT, 3)``, the same
    numbers with scalar arithmetic for the facing (the live scorer's per-frame path: a
    tenth of the batch form's cost on a single frame)."""
    g = joints[_FRAME_GATHER]
    forward = facing_of_sides(g[2 * _N_REL :])
    yaw = math.nan if forward is None else math.atan2(forward[0], forward[1])
    turn = 0.0 if forward is None else -yaw
    c, s = math.cos(turn) / size_m, math.sin(turn) / size_m
    # Row vectors times the transpose of the turn about y, scaled: x' = c x + s z, z' = c z - s x.
    turn_t = np.array([[c, 0.0, -s], [0.0, 1.0 / size_m, 0.0], [s, 0.0, c]])
    relative = yaw - (0.0 if start_yaw is None else start_yaw)
    out = np.empty((POINT_COUNT, 3))
    np.matmul(g[:_N_REL] - g[_N_REL : 2 * _N_REL], turn_t, out=out[:-1])
    out[-1] = (FACING_RADIUS * math.sin(relative), 0.0, FACING_RADIUS * math.cos(relative))
    return out


def limb_distances(expert_points: FloatArray, student_points: FloatArray) -> FloatArray:
    """``(..., 5)`` each limb's mean point distance (body sizes) between two ``(..., P, 3)``
    point sets; NaN where a limb has an unknown point on either side."""
    return per_limb_mean(np.linalg.norm(expert_points - student_points, axis=-1))


def motion_spread(points: FloatArray) -> FloatArray:
    """``(5,)`` how much each limb moves over a clip: its points' mean distance (body sizes)
    from their mean position. NaN for a limb never seen."""
    with warnings.catch_warnings():  # a point never seen has no mean: NaN, as documented
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(points, axis=0)
        per_point = np.nanmean(np.linalg.norm(points - mean, axis=-1), axis=0)
    return per_limb_mean(per_point)
