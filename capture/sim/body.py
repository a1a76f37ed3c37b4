"""Body surface model for the simulated studio: capsules around the bones.

A capsule is the set of points within ``radius`` of the segment ``a -> b`` (a sphere when
``a == b``). The body is a fixed list of capsules placed on the 25 Kinect v2 joints; it
is what the depth renderer ray-casts and what decides, per joint and per sensor, whether
the joint is hidden behind another part of the body.

Radii are rough 50th-percentile adult values: limb radii are ``circumference / 2 pi`` from
the circumferences in the NASA Anthropometric Source Book (NASA RP-1024, 1978, vol. II),
taken at mid-segment; segment lengths of :func:`t_pose_joints` are the fractions of body
height in Winter, "Biomechanics and Motor Control of Human Movement" (after Drillis and
Contini). They are a visibility model, not a likeness: errors of a centimetre do not
matter at a sensor resolution of about 7 mm per pixel at 2.5 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from capture.arrays import BoolArray, FloatArray
from capture.poses import t_pose_joints
from capture.skeleton import JOINT_COUNT
from capture.skeleton import Joint as J

# --- radii (metres); circumference sources as in the module docstring -------------------
HEAD_RADIUS_M = 0.10  # head breadth ~0.155 m, length ~0.195 m: one sphere of r 0.10
NECK_RADIUS_M = 0.055  # neck circumference ~0.37 m
# The trunk is wider than deep (chest breadth ~0.32 m, depth ~0.23 m), so it is modelled
# as a central abdomen capsule plus one capsule per side toward each shoulder and hip;
# they follow the skeleton's own shoulder and hip width.
ABDOMEN_RADIUS_M = 0.11  # waist depth ~0.20-0.23 m
CHEST_SIDE_RADIUS_M = 0.10  # chest depth ~0.23 m, half breadth ~0.16 m
PELVIS_SIDE_RADIUS_M = 0.095  # hip breadth ~0.35 m around joint centres ~0.18 m apart
SHOULDER_GIRDLE_RADIUS_M = 0.06  # upper trunk between the shoulder joints (trapezius, clavicles)
UPPER_ARM_RADIUS_M = 0.045  # mid upper-arm circumference ~0.29 m
FOREARM_RADIUS_M = 0.035  # mid forearm circumference ~0.23 m
HAND_RADIUS_M = 0.04  # palm: breadth ~0.085 m, thickness ~0.03 m
FINGERS_RADIUS_M = 0.03  # fingers held together, breadth ~0.08 m
THIGH_RADIUS_M = 0.075  # mid-thigh circumference ~0.50 m
SHIN_RADIUS_M = 0.05  # mid-calf circumference ~0.33 m
FOOT_RADIUS_M = 0.04  # foot breadth ~0.095 m, instep height ~0.07 m

# --- where the trunk capsules sit along their bones (fraction of the bone from its parent) ---
# Chest sides: from SpineMid to 80% of the way to each shoulder joint, so the capsule's
# top ends near the shoulder line instead of bulging past the shoulder.
CHEST_SIDE_SPAN = (0.0, 0.8)
# Shoulder girdle: the full span between the two shoulder joints.
SHOULDER_SPAN = (0.0, 1.0)

# --- body size ---------------------------------------------------------------------------
# Radii are for a 1.75 m adult; a skeleton of another size (a child, a small mocap rig)
# gets them scaled by its trunk-plus-leg length against this adult's (the T-pose below:
# SpineBase->SpineShoulder 0.258 H, thigh 0.245 H, shin 0.246 H at H = 1.75 m).
REFERENCE_HEIGHT_M = 1.75
BODY_SCALE_RANGE = (0.6, 1.3)

# --- occlusion ------------------------------------------------------------------------------
# A joint sits inside its own limb, so the line of sight to it may cross the surface of any
# body part within about one limb radius of it without the joint being hidden: hits closer
# to the joint than this many times its largest adjacent capsule radius are ignored.
JOINT_MARGIN_SCALE = 1.0
# Frames per vectorised block in joint_occlusion (bounds memory at ~20 MB per array).
OCCLUSION_CHUNK_FRAMES = 64
# Squared lengths below this (m^2) count as a degenerate segment (a sphere, or a ray of
# zero length).
_DEGENERATE_M2 = 1e-12


@dataclass(frozen=True)
class CapsuleSpec:
    """One body capsule: from ``joint_a + span[0]*(joint_b - joint_a)`` to ``... span[1] ...``.

    ``joints`` are the joints the capsule belongs to (its bone ends and any joint it contains):
    it never counts as hiding them.
    """

    name: str
    joint_a: int
    joint_b: int
    radius_m: float
    joints: tuple[int, ...]
    span: tuple[float, float] = (0.0, 1.0)


def _trunk_side(side: str) -> tuple[CapsuleSpec, ...]:
    shoulder, hip = J[f"Shoulder{side}"], J[f"Hip{side}"]
    low = side.lower()
    return (
        CapsuleSpec(
            f"chest_{low}",
            J.SpineMid,
            shoulder,
            CHEST_SIDE_RADIUS_M,
            (J.SpineMid, J.SpineShoulder, shoulder),
            CHEST_SIDE_SPAN,
        ),
        CapsuleSpec(f"pelvis_{low}", J.SpineBase, hip, PELVIS_SIDE_RADIUS_M, (J.SpineBase, hip)),
    )


def _limb(side: str) -> tuple[CapsuleSpec, ...]:
    s = side
    shoulder, elbow, wrist = J[f"Shoulder{s}"], J[f"Elbow{s}"], J[f"Wrist{s}"]
    hand, tip, thumb = J[f"Hand{s}"], J[f"HandTip{s}"], J[f"Thumb{s}"]
    hip, knee, ankle, foot = J[f"Hip{s}"], J[f"Knee{s}"], J[f"Ankle{s}"], J[f"Foot{s}"]
    low = s.lower()
    return (
        CapsuleSpec(f"upper_arm_{low}", shoulder, elbow, UPPER_ARM_RADIUS_M, (shoulder, elbow)),
        CapsuleSpec(f"forearm_{low}", elbow, wrist, FOREARM_RADIUS_M, (elbow, wrist)),
        CapsuleSpec(f"hand_{low}", wrist, hand, HAND_RADIUS_M, (wrist, hand, thumb, tip)),
        CapsuleSpec(f"fingers_{low}", hand, tip, FINGERS_RADIUS_M, (hand, tip, thumb)),
        CapsuleSpec(f"thigh_{low}", hip, knee, THIGH_RADIUS_M, (hip, knee)),
        CapsuleSpec(f"shin_{low}", knee, ankle, SHIN_RADIUS_M, (knee, ankle)),
        CapsuleSpec(f"foot_{low}", ankle, foot, FOOT_RADIUS_M, (ankle, foot)),
    )


# The body, in a fixed order (index = capsule id used by the renderer).
BODY_CAPSULES: tuple[CapsuleSpec, ...] = (
    CapsuleSpec("head", J.Head, J.Head, HEAD_RADIUS_M, (J.Head, J.Neck)),
    CapsuleSpec("neck", J.SpineShoulder, J.Neck, NECK_RADIUS_M, (J.SpineShoulder, J.Neck)),
    CapsuleSpec(
        "abdomen",
        J.SpineBase,
        J.SpineMid,
        ABDOMEN_RADIUS_M,
        (J.SpineBase, J.SpineMid, J.HipLeft, J.HipRight),
    ),
    *_trunk_side("Left"),
    *_trunk_side("Right"),
    CapsuleSpec(
        "shoulders",
        J.ShoulderLeft,
        J.ShoulderRight,
        SHOULDER_GIRDLE_RADIUS_M,
        (J.ShoulderLeft, J.ShoulderRight, J.SpineShoulder, J.Neck),
        SHOULDER_SPAN,
    ),
    *_limb("Left"),
    *_limb("Right"),
)


def _adjacency(specs: tuple[CapsuleSpec, ...]) -> BoolArray:
    adj = np.zeros((len(specs), JOINT_COUNT), dtype=bool)
    for i, spec in enumerate(specs):
        adj[i, list(spec.joints)] = True
    return adj


# BODY_ADJACENCY[c, j]: capsule c belongs to joint j (never hides it).
BODY_ADJACENCY: BoolArray = _adjacency(BODY_CAPSULES)
_SPEC_RADII: FloatArray = np.array([s.radius_m for s in BODY_CAPSULES])
# Per joint: the largest radius of a capsule it belongs to, times JOINT_MARGIN_SCALE.
# The trunk's centre joints are found from the silhouette of the whole trunk, so only a
# part well in front of the trunk (arms folded across it) hides them: their margin is
# about the trunk's half breadth.
TRUNK_JOINT_MARGIN_M = 0.20
_TRUNK_JOINTS = (J.SpineBase, J.SpineMid, J.SpineShoulder, J.Neck)
JOINT_MARGIN_M: FloatArray = JOINT_MARGIN_SCALE * np.max(
    np.where(BODY_ADJACENCY, _SPEC_RADII[:, None], 0.0), axis=0
)
JOINT_MARGIN_M[list(_TRUNK_JOINTS)] = TRUNK_JOINT_MARGIN_M


@dataclass(frozen=True, eq=False)
class Capsules:
    """A set of capsules: ``a``, ``b`` ``(N, 3)`` segment ends, ``radius`` ``(N,)`` (metres).

    ``joints[i]`` are the joints capsule ``i`` belongs to, ``names[i]`` its name. The space
    of ``a`` and ``b`` is the space the joints were given in (world for the body).
    """

    a: FloatArray
    b: FloatArray
    radius: FloatArray
    joints: tuple[tuple[int, ...], ...]
    names: tuple[str, ...]

    def __post_init__(self) -> None:
        n = self.radius.shape[0]
        if self.a.shape != (n, 3) or self.b.shape != (n, 3) or self.radius.shape != (n,):
            raise ValueError(
                f"capsules need a, b (N, 3) and radius (N,), got {self.a.shape}, "
                f"{self.b.shape}, {self.radius.shape}"
            )
        if len(self.joints) != n or len(self.names) != n:
            raise ValueError(f"{n} capsules need {n} joint tuples and {n} names")

    def __len__(self) -> int:
        return int(self.radius.shape[0])

    def transformed(self, target_from_source: FloatArray) -> Capsules:
        """The same capsules with ends mapped by a rigid 4x4 transform."""
        rot, shift = target_from_source[:3, :3], target_from_source[:3, 3]
        return Capsules(
            self.a @ rot.T + shift, self.b @ rot.T + shift, self.radius, self.joints, self.names
        )


def _capsule_ends(joints: FloatArray) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Ends ``(..., N, 3)`` of every body capsule and whether both ends are known."""
    ia = [s.joint_a for s in BODY_CAPSULES]
    ib = [s.joint_b for s in BODY_CAPSULES]
    s0 = np.array([s.span[0] for s in BODY_CAPSULES])[:, None]
    s1 = np.array([s.span[1] for s in BODY_CAPSULES])[:, None]
    ja, jb = joints[..., ia, :], joints[..., ib, :]
    bone = jb - ja
    valid = np.asarray(np.isfinite(ja).all(axis=-1) & np.isfinite(jb).all(axis=-1))
    return ja + s0 * bone, ja + s1 * bone, valid


def body_scale(joints: FloatArray) -> FloatArray:
    """Size of the body ``(...)`` against the 1.75 m reference adult (1.0 when unknown)."""

    def length(a: int, b: int) -> FloatArray:
        return np.asarray(np.linalg.norm(joints[..., b, :] - joints[..., a, :], axis=-1))

    trunk = length(J.SpineBase, J.SpineMid) + length(J.SpineMid, J.SpineShoulder)
    thigh = 0.5 * (length(J.HipLeft, J.KneeLeft) + length(J.HipRight, J.KneeRight))
    shin = 0.5 * (length(J.KneeLeft, J.AnkleLeft) + length(J.KneeRight, J.AnkleRight))
    scale = (trunk + thigh + shin) / _REFERENCE_TRUNK_LEG_M
    scale = np.where(np.isfinite(scale), scale, 1.0)
    return np.asarray(np.clip(scale, *BODY_SCALE_RANGE))


def body_capsules(joints_in_world: npt.ArrayLike) -> Capsules:
    """The body's capsules for one ``(25, 3)`` pose; capsules with a NaN end are left out."""
    joints = np.asarray(joints_in_world, dtype=np.float64)
    if joints.shape != (JOINT_COUNT, 3):
        raise ValueError(f"joints must be ({JOINT_COUNT}, 3), got {joints.shape}")
    a, b, valid = _capsule_ends(joints)
    keep = np.flatnonzero(valid)
    return Capsules(
        a=a[keep],
        b=b[keep],
        radius=_SPEC_RADII[keep] * float(body_scale(joints)),
        joints=tuple(BODY_CAPSULES[i].joints for i in keep),
        names=tuple(BODY_CAPSULES[i].name for i in keep),
    )


def segment_distance_sq(
    p0: FloatArray, p1: FloatArray, q0: FloatArray, q1: FloatArray
) -> FloatArray:
    """Squared closest distance between segments ``p0-p1`` and ``q0-q1`` (``(..., 3)``, broadcast).

    Either segment may be degenerate (a point).
    """
    d1, d2, r0 = p1 - p0, q1 - q0, p0 - q0
    a11 = np.sum(d1 * d1, axis=-1)
    a22 = np.sum(d2 * d2, axis=-1)
    b12 = np.sum(d1 * d2, axis=-1)
    c1 = np.sum(d1 * r0, axis=-1)
    f2 = np.sum(d2 * r0, axis=-1)
    r0r0 = np.sum(r0 * r0, axis=-1)
    return _closest_sq(a11, a22, b12, c1, f2, r0r0)


def _closest_sq(
    a11: FloatArray,
    a22: FloatArray,
    b12: FloatArray,
    c1: FloatArray,
    f2: FloatArray,
    r0r0: FloatArray,
) -> FloatArray:
    """Squared segment-segment distance from the dot products of ``d1 = p1 - p0``,
    ``d2 = q1 - q0`` and ``r0 = p0 - q0``: minimises ``|r0 + s d1 - t d2|^2`` over
    ``s, t`` in ``[0, 1]``."""
    a11, a22, b12, c1, f2, r0r0 = np.broadcast_arrays(a11, a22, b12, c1, f2, r0r0)
    a11_safe = np.maximum(a11, _DEGENERATE_M2)
    a22_safe = np.maximum(a22, _DEGENERATE_M2)
    denom = a11 * a22 - b12 * b12
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(
            denom > _DEGENERATE_M2 * np.maximum(a11 * a22, _DEGENERATE_M2),
            np.clip((b12 * f2 - c1 * a22) / np.where(denom > 0, denom, 1.0), 0.0, 1.0),
            0.0,
        )
    t = (b12 * s + f2) / a22_safe
    s_at_t0 = np.clip(-c1 / a11_safe, 0.0, 1.0)
    s_at_t1 = np.clip((b12 - c1) / a11_safe, 0.0, 1.0)
    low, high = t < 0.0, t > 1.0
    s = np.where(low, s_at_t0, np.where(high, s_at_t1, s))
    t = np.clip(t, 0.0, 1.0)
    point_q = a22 <= _DEGENERATE_M2
    s = np.where(point_q, s_at_t0, s)
    t = np.where(point_q, 0.0, t)
    point_p = a11 <= _DEGENERATE_M2
    s = np.where(point_p, 0.0, s)
    t = np.where(point_p & ~point_q, np.clip(f2 / a22_safe, 0.0, 1.0), t)
    dist_sq = r0r0 + s * s * a11 + t * t * a22 + 2.0 * s * c1 - 2.0 * t * f2 - 2.0 * s * t * b12
    return np.asarray(np.maximum(dist_sq, 0.0))


def joint_occlusion(
    joints_in_world: npt.ArrayLike, camera_position_in_world: npt.ArrayLike
) -> BoolArray:
    """``(T, S, 25)`` bool: whether each joint is hidden from each camera by the body.

    A joint is hidden when the straight line from the camera centre to it passes through a
    body capsule that does not belong to the joint, farther than the joint's margin
    (:data:`JOINT_MARGIN_M`, about one radius of its own limb) from the joint. NaN joints,
    and capsules with a NaN end, never count as hidden / hiding. ``joints_in_world`` is
    ``(T, 25, 3)`` (or one ``(25, 3)`` pose, read as T = 1); cameras are ``(S, 3)``.
    """
    joints = np.asarray(joints_in_world, dtype=np.float64)
    if joints.ndim == 2:
        joints = joints[None]
    if joints.ndim != 3 or joints.shape[1:] != (JOINT_COUNT, 3):
        raise ValueError(f"joints must be (T, {JOINT_COUNT}, 3), got {joints.shape}")
    cams = np.asarray(camera_position_in_world, dtype=np.float64).reshape(-1, 3)
    frames = joints.shape[0]
    out = np.zeros((frames, cams.shape[0], JOINT_COUNT), dtype=bool)
    for start in range(0, frames, OCCLUSION_CHUNK_FRAMES):
        stop = min(frames, start + OCCLUSION_CHUNK_FRAMES)
        out[start:stop] = _occlusion_block(joints[start:stop], cams)
    return out


def _occlusion_block(joints: FloatArray, cams: FloatArray) -> BoolArray:
    ca, cb, valid = _capsule_ends(joints)  # (T, N, 3), (T, N)
    finite = np.asarray(np.isfinite(joints).all(axis=-1))  # (T, J)
    safe_joints = np.where(finite[..., None], joints, 0.0)
    ca = np.where(valid[..., None], ca, 0.0)
    cb = np.where(valid[..., None], cb, 0.0)
    # Line of sight from each camera, stopped the joint's margin short of it: (T, S, J, 3).
    p0 = cams[None, :, None, :]
    sight = safe_joints[:, None, :, :] - p0
    length = np.linalg.norm(sight, axis=-1)
    scale = body_scale(safe_joints)  # (T,)
    margin = JOINT_MARGIN_M[None, None, :] * scale[:, None, None]
    keep = np.clip(1.0 - margin / np.maximum(length, 1e-9), 0.0, 1.0)
    d1 = sight * keep[..., None]
    d2 = cb - ca  # (T, N, 3)
    # Dot products of the segment-segment problem, (T, S, J, N), without (T, S, J, N, 3) arrays.
    a11 = np.sum(d1 * d1, axis=-1)[..., None]
    a22 = np.sum(d2 * d2, axis=-1)[:, None, None, :]
    b12 = np.einsum("tsjk,tnk->tsjn", d1, d2)
    c1 = np.einsum("tsjk,sk->tsj", d1, cams)[..., None] - np.einsum("tsjk,tnk->tsjn", d1, ca)
    f2 = (np.einsum("tnk,sk->tsn", d2, cams) - np.sum(d2 * ca, axis=-1)[:, None, :])[:, :, None, :]
    r0r0 = (
        np.sum(cams * cams, axis=-1)[None, :, None]
        - 2.0 * np.einsum("sk,tnk->tsn", cams, ca)
        + np.sum(ca * ca, axis=-1)[:, None, :]
    )[:, :, None, :]
    dist_sq = _closest_sq(a11, a22, b12, c1, f2, r0r0)
    radii = _SPEC_RADII[None, :] * scale[:, None]  # (T, N)
    hit = dist_sq < (radii * radii)[:, None, None, :]
    hit &= valid[:, None, None, :]
    hit &= ~BODY_ADJACENCY.T[None, None, :, :]
    return np.asarray(np.any(hit, axis=-1) & finite[:, None, :])


def _trunk_leg_length(joints: FloatArray) -> float:
    def length(a: int, b: int) -> float:
        return float(np.linalg.norm(joints[b] - joints[a]))

    return (
        length(J.SpineBase, J.SpineMid)
        + length(J.SpineMid, J.SpineShoulder)
        + length(J.HipLeft, J.KneeLeft)
        + length(J.KneeLeft, J.AnkleLeft)
    )


_REFERENCE_TRUNK_LEG_M = _trunk_leg_length(t_pose_joints(REFERENCE_HEIGHT_M))
