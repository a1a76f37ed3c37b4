"""The Azure Kinect Body Tracking SDK's 32 joints and how they become the project's 25.

The same joints by name, SpineShoulder from SPINE_CHEST (where the clavicles start); the
eyes, ears, nose and clavicles are dropped. Positions are millimetres in the depth camera's
axes (x right, y down, z ahead); ours are metres with x to the sensor's left and y up: a half
turn about z, so a joint labelled left stays the body's left.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from capture.arrays import FloatArray
from capture.skeleton import JOINT_COUNT

# k4abt_joint_id_t order (k4abttypes.h).
K4ABT_JOINT_NAMES: tuple[str, ...] = (
    "PELVIS", "SPINE_NAVEL", "SPINE_CHEST", "NECK",
    "CLAVICLE_LEFT", "SHOULDER_LEFT", "ELBOW_LEFT", "WRIST_LEFT", "HAND_LEFT", "HANDTIP_LEFT",
    "THUMB_LEFT",
    "CLAVICLE_RIGHT", "SHOULDER_RIGHT", "ELBOW_RIGHT", "WRIST_RIGHT", "HAND_RIGHT",
    "HANDTIP_RIGHT", "THUMB_RIGHT",
    "HIP_LEFT", "KNEE_LEFT", "ANKLE_LEFT", "FOOT_LEFT",
    "HIP_RIGHT", "KNEE_RIGHT", "ANKLE_RIGHT", "FOOT_RIGHT",
    "HEAD", "NOSE", "EYE_LEFT", "EAR_LEFT", "EYE_RIGHT", "EAR_RIGHT",
)  # fmt: skip
K4ABT_JOINT_COUNT = len(K4ABT_JOINT_NAMES)
# For each of our joints (Joint order), the k4abt joint it is taken from.
K4ABT_OF_JOINT: tuple[int, ...] = (
    0,  # SpineBase <- PELVIS
    1,  # SpineMid <- SPINE_NAVEL
    3,  # Neck <- NECK
    26,  # Head <- HEAD
    5, 6, 7, 8,  # ShoulderLeft, ElbowLeft, WristLeft, HandLeft
    12, 13, 14, 15,  # ShoulderRight, ElbowRight, WristRight, HandRight
    18, 19, 20, 21,  # HipLeft, KneeLeft, AnkleLeft, FootLeft
    22, 23, 24, 25,  # HipRight, KneeRight, AnkleRight, FootRight
    2,  # SpineShoulder <- SPINE_CHEST
    9, 10,  # HandTipLeft, ThumbLeft
    16, 17,  # HandTipRight, ThumbRight
)  # fmt: skip
assert len(K4ABT_OF_JOINT) == JOINT_COUNT and K4ABT_JOINT_COUNT == 32
# The depth camera's axes to ours: x and y reversed; and mm to m.
_AXES_M = np.array([-1e-3, -1e-3, 1e-3])


def k4abt_to_ours(positions_mm: npt.ArrayLike) -> FloatArray:
    """``(..., 32, 3)`` k4abt positions (mm, the depth camera's axes) -> ``(..., 25, 3)``
    metres in our camera space."""
    p = np.asarray(positions_mm, dtype=np.float64)
    return np.asarray(p[..., list(K4ABT_OF_JOINT), :] * _AXES_M)
