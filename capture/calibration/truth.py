"""How far a calibration is from the truth (simulated recordings carry the true poses).

A calibration fixes up and the floor from the reference sensor's ground plane, but the
world's heading and origin on the floor are conventions (the reference sensor on +z, the
origin under the sensors' centre). Before comparing, the estimate is therefore moved by
the one yaw and floor shift that puts the estimated reference sensor over the true one;
what remains is the real error: the reference's ground (tilt and height) and every other
sensor's pose.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from capture.arrays import FloatArray
from capture.geometry import yaw_of, yaw_rotation
from capture.rigid import pose_difference


@dataclass(frozen=True)
class PoseError:
    rotation_deg: float
    translation_mm: float


def gauge_alignment(estimated_ref: FloatArray, true_ref: FloatArray) -> FloatArray:
    """The yaw and floor shift (4x4) that puts the estimated reference over the true one."""
    est_forward = estimated_ref[:3, 2].copy()
    true_forward = true_ref[:3, 2].copy()
    est_forward[1] = 0.0
    true_forward[1] = 0.0
    rot = yaw_rotation(yaw_of(true_forward) - yaw_of(est_forward))
    shift = true_ref[:3, 3] - rot @ estimated_ref[:3, 3]
    shift[1] = 0.0  # the height is not a convention: the floor fixes it
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = shift
    return out


def errors_against_truth(
    estimated: Mapping[str, FloatArray], truth: Mapping[str, FloatArray], reference: str
) -> dict[str, PoseError]:
    """Per sensor, rotation (degrees) and translation (mm) error of ``world_from_sensor``."""
    align = gauge_alignment(estimated[reference], truth[reference])
    out = {}
    for sensor_id, pose in estimated.items():
        rot, trans = pose_difference(align @ pose, truth[sensor_id])
        out[sensor_id] = PoseError(rot, trans)
    return out
