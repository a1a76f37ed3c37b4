"""Posture reconstruction: the common interface, the reference model and the baselines.

Every method turns, frame by frame, the synchronized skeletons of all sensors (already in
the world frame, at one common instant) into one skeleton. Methods keep their own state
between frames (the previous frames), so :meth:`Fuser.step` is called in time order and
:meth:`Fuser.reset` starts a new take.

The methods: ``single`` (the reference sensor alone) and ``mean`` (the plain average of
the tracked joints) are baselines; ``paper`` (``capture.fusion.paper``) follows section V
of Kim, Baek and Bae (2017); ``robust`` (``capture.fusion.robust``) is ours.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from capture.arrays import FloatArray, StateArray
from capture.skeleton import BONES, INFERRED, JOINT_COUNT, NOT_TRACKED, TRACKED, bone_lengths


@dataclass(frozen=True)
class SensorView:
    """One instant as every sensor saw it, in the world frame.

    ``joints``: ``(S, 25, 3)`` metres, NaN where a sensor has no value; ``tracking``:
    ``(S, 25)`` Kinect states; ``sensor_positions``: ``(S, 3)`` each sensor's centre (from
    the calibration); ``sensor_forward``: ``(S, 3)`` each sensor's optical axis (unit);
    ``time_s``: the common instant. Sensor 0 is the reference (front) sensor.
    """

    time_s: float
    joints: FloatArray
    tracking: StateArray
    sensor_positions: FloatArray
    sensor_forward: FloatArray


@dataclass(frozen=True)
class FusedFrame:
    """One reconstructed skeleton: ``joints`` ``(25, 3)``, ``tracking`` ``(25,)``."""

    time_s: float
    joints: FloatArray
    tracking: StateArray


@dataclass(frozen=True)
class ReferenceModel:
    """The performer's T-pose as the front sensor saw it: joints (25, 3) and bone lengths."""

    t_pose: FloatArray
    bone_lengths_m: FloatArray  # in ``capture.skeleton.BONES`` order

    @staticmethod
    def from_t_pose(t_pose_joints: FloatArray) -> ReferenceModel:
        return ReferenceModel(
            np.asarray(t_pose_joints, dtype=np.float64), bone_lengths(np.asarray(t_pose_joints))
        )

    def bone_length(self, parent: int, child: int) -> float:
        return float(self.bone_lengths_m[BONES.index((parent, child))])


class Fuser(Protocol):
    """A reconstruction method."""

    name: str

    def reset(self, reference: ReferenceModel) -> None: ...

    def step(self, view: SensorView) -> FusedFrame: ...


class SingleSensorFuser:
    """Baseline: the reference (front) sensor's skeleton as it is."""

    name = "single"

    def reset(self, reference: ReferenceModel) -> None:
        pass

    def step(self, view: SensorView) -> FusedFrame:
        states = view.tracking[0].copy()
        joints = np.where((states != NOT_TRACKED)[:, None], view.joints[0], np.nan)
        return FusedFrame(view.time_s, joints, states)


class MeanFuser:
    """Baseline: the plain average over sensors of every tracked joint (inferred if none)."""

    name = "mean"

    def reset(self, reference: ReferenceModel) -> None:
        pass

    def step(self, view: SensorView) -> FusedFrame:
        tracked = (view.tracking == TRACKED) & np.isfinite(view.joints).all(axis=-1)
        inferred = (view.tracking == INFERRED) & np.isfinite(view.joints).all(axis=-1)
        use = np.where(tracked.any(axis=0)[None, :], tracked, inferred)
        count = use.sum(axis=0)
        total = np.where(use[..., None], view.joints, 0.0).sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            joints = total / count[:, None]
        states = np.where(
            tracked.any(axis=0), TRACKED, np.where(count > 0, INFERRED, NOT_TRACKED)
        ).astype(np.uint8)
        return FusedFrame(view.time_s, joints, states)


def empty_frame(time_s: float) -> FusedFrame:
    return FusedFrame(
        time_s, np.full((JOINT_COUNT, 3), np.nan), np.zeros(JOINT_COUNT, dtype=np.uint8)
    )
