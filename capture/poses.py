"""Reference poses built from body proportions (for tests, calibration and defaults)."""

from __future__ import annotations

import numpy as np

from capture.arrays import FloatArray
from capture.skeleton import JOINT_COUNT
from capture.skeleton import Joint as J

FOOT_JOINT_HEIGHT_M = 0.04

# --- a synthetic pose for tests and demos ---------------------------------------------------
# Heights and lengths as fractions of standing height H (Winter, after Drillis and Contini).
_HEAD_CENTRE_FRAC = 0.935  # eye level: about the centre of the head
_NECK_FRAC = 0.870  # chin height
_SHOULDER_FRAC = 0.818
_SPINE_MID_FRAC = 0.680  # between shoulder (0.818) and hip (0.530) lines, nearer the chest
_SPINE_BASE_FRAC = 0.560  # pelvis centre, slightly above the hip joints
_HIP_FRAC = 0.530
_KNEE_FRAC = 0.285
_ANKLE_FRAC = 0.039
_SHOULDER_HALF_WIDTH_FRAC = 0.100  # joint centres lie inside the biacromial width 0.259 H
_HIP_HALF_WIDTH_FRAC = 0.050  # Kinect hip joints sit ~0.09 m apart on a 1.75 m adult
_UPPER_ARM_FRAC = 0.186
_FOREARM_FRAC = 0.146
_HAND_FRAC = 0.108
_FOOT_FORWARD_FRAC = 0.080  # ankle to the Kinect foot joint (mid-foot)


def t_pose_joints(
    height_m: float = 1.75, yaw_rad: float = 0.0, root_xz_m: tuple[float, float] = (0.0, 0.0)
) -> FloatArray:
    """A calibration T-pose ``(25, 3)`` in world metres, standing on the floor.

    At ``yaw_rad = 0`` the body faces +z, so its left side is at +x; ``yaw_rad`` turns it
    about +y (counter-clockwise seen from above), ``root_xz_m`` moves it on the floor.
    """
    h = height_m
    out = np.zeros((JOINT_COUNT, 3))

    def put(joint: J, x: float, y: float, z: float = 0.0) -> None:
        out[joint] = (x * h, y * h, z * h)

    put(J.SpineBase, 0.0, _SPINE_BASE_FRAC)
    put(J.SpineMid, 0.0, _SPINE_MID_FRAC)
    put(J.SpineShoulder, 0.0, _SHOULDER_FRAC)
    put(J.Neck, 0.0, _NECK_FRAC)
    put(J.Head, 0.0, _HEAD_CENTRE_FRAC)
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        sx = sign * _SHOULDER_HALF_WIDTH_FRAC
        ex = sx + sign * _UPPER_ARM_FRAC
        wx = ex + sign * _FOREARM_FRAC
        y = _SHOULDER_FRAC - 0.01
        put(J[f"Shoulder{side}"], sx, y)
        put(J[f"Elbow{side}"], ex, y)
        put(J[f"Wrist{side}"], wx, y)
        put(J[f"Hand{side}"], wx + sign * 0.45 * _HAND_FRAC, y)
        put(J[f"HandTip{side}"], wx + sign * _HAND_FRAC, y)
        put(J[f"Thumb{side}"], wx + sign * 0.35 * _HAND_FRAC, y, 0.02)
        hx = sign * _HIP_HALF_WIDTH_FRAC
        put(J[f"Hip{side}"], hx, _HIP_FRAC)
        put(J[f"Knee{side}"], hx, _KNEE_FRAC)
        put(J[f"Ankle{side}"], hx, _ANKLE_FRAC)
        # The Kinect foot joint sits about a foot's half height above the floor.
        put(J[f"Foot{side}"], hx, FOOT_JOINT_HEIGHT_M / h, _FOOT_FORWARD_FRAC)
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    # Counter-clockwise about +y seen from above: +z turns toward +x.
    rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    out = out @ rot.T
    out[:, 0] += root_xz_m[0]
    out[:, 2] += root_xz_m[1]
    return np.asarray(out, dtype=np.float64)


def standing_pose(height_m: float = 1.75, yaw_rad: float = 0.0) -> FloatArray:
    """``(25, 3)`` joints standing with the arms hanging at the sides."""
    joints = t_pose_joints(height_m)
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        shoulder = joints[J[f"Shoulder{side}"]].copy()
        for name, drop in (("Elbow", 0.186), ("Wrist", 0.332), ("Hand", 0.38), ("HandTip", 0.44)):
            joints[J[f"{name}{side}"]] = shoulder + np.array([0.03 * sign, -drop * height_m, 0.0])
        joints[J[f"Thumb{side}"]] = joints[J[f"Hand{side}"]] + np.array([0.0, 0.0, 0.03])
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return np.asarray(joints @ rot.T)


# Bone directions of the calibration T-pose facing +z (the performer's left is +x): spine
# and head straight up, arms straight out to the sides, legs straight down, feet forward.
_T_POSE_DIRECTIONS: dict[J, tuple[float, float, float]] = {
    J.SpineMid: (0.0, 1.0, 0.0),
    J.SpineShoulder: (0.0, 1.0, 0.0),
    J.Neck: (0.0, 1.0, 0.0),
    J.Head: (0.0, 1.0, 0.0),
    J.ShoulderLeft: (1.0, -0.15, 0.0),  # shoulder joints sit a little below the neck base
    J.ElbowLeft: (1.0, 0.0, 0.0),
    J.WristLeft: (1.0, 0.0, 0.0),
    J.HandLeft: (1.0, 0.0, 0.0),
    J.HandTipLeft: (1.0, 0.0, 0.0),
    J.ThumbLeft: (0.6, 0.0, 0.8),
    J.HipLeft: (1.0, -0.35, 0.0),
    J.KneeLeft: (0.0, -1.0, 0.0),
    J.AnkleLeft: (0.0, -1.0, 0.0),
    J.FootLeft: (0.0, -0.35, 1.0),
}


def t_pose_with_bones(bone_lengths_m: FloatArray) -> FloatArray:
    """A T-pose ``(25, 3)`` facing +z with the given bone lengths (in ``BONES`` order).

    The lowest foot joint rests :data:`FOOT_JOINT_HEIGHT_M` above the floor, the SpineBase
    above the origin. Used to give a simulated performer the calibration T-pose with their
    own proportions.
    """
    from capture.skeleton import BONES

    lengths = {child: float(bone_lengths_m[i]) for i, (_, child) in enumerate(BONES)}
    joints = np.zeros((JOINT_COUNT, 3))
    # Place parents before children: sort the bones by the depth of their child.
    depth = {0: 0}
    while len(depth) < JOINT_COUNT:
        for parent, child in BONES:
            if parent in depth:
                depth[child] = depth[parent] + 1
    for parent, child in sorted(BONES, key=lambda bone: depth[bone[1]]):
        name = J(child).name
        left_name = name.replace("Right", "Left")
        direction = np.array(_T_POSE_DIRECTIONS[J[left_name]], dtype=np.float64)
        if name != left_name:
            direction[0] = -direction[0]
        joints[child] = joints[parent] + lengths[child] * direction / np.linalg.norm(direction)
    feet = joints[[J.FootLeft, J.FootRight], 1]
    joints[:, 1] += FOOT_JOINT_HEIGHT_M - float(feet.min())
    return joints
