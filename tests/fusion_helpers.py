"""Helpers shared by the fusion tests: reference models, runs, errors, injected faults."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from capture.arrays import BoolArray, FloatArray
from capture.fusion.model import Fuser, ReferenceModel, SensorView
from capture.poses import t_pose_with_bones
from capture.skeleton import JOINT_COUNT, MIRROR, NOT_TRACKED, bone_lengths
from capture.skeleton import Joint as J
from scoring.accuracy import joint_errors_mm

SIDE_PAIRS = ((J.WristLeft, J.WristRight), (J.AnkleLeft, J.AnkleRight))


def reference_for(truth: FloatArray) -> ReferenceModel:
    """The performer's calibration T-pose with their own (median) bone lengths."""
    present = np.isfinite(truth).all(axis=(1, 2))
    lengths = np.median(bone_lengths(truth[present]), axis=0)
    return ReferenceModel.from_t_pose(t_pose_with_bones(lengths))


def fuse(fuser: Fuser, views: Sequence[SensorView], reference: ReferenceModel) -> FloatArray:
    """Run a fusion method frame by frame over a take."""
    fuser.reset(reference)
    return np.array([fuser.step(v).joints for v in views])


def mean_error_mm(out: FloatArray, truth: FloatArray) -> float:
    return float(np.nanmean(joint_errors_mm(truth, out)))


def wrong_side(out: FloatArray, truth: FloatArray) -> BoolArray:
    """Per frame: a fused wrist or ankle lies nearer the other side's true joint."""
    wrong = np.zeros(out.shape[0], dtype=bool)
    for left, right in SIDE_PAIRS:
        for own, other in ((left, right), (right, left)):
            d_own = np.linalg.norm(out[:, own] - truth[:, own], axis=-1)
            d_other = np.linalg.norm(out[:, own] - truth[:, other], axis=-1)
            wrong |= d_other < d_own
    return wrong


def mirror_sensors(view: SensorView, sensors: BoolArray) -> SensorView:
    """The view with the left/right labels of the chosen sensors swapped."""
    perm = np.where(sensors[:, None], np.array(MIRROR)[None, :], np.arange(JOINT_COUNT)[None])
    rows = np.arange(view.joints.shape[0])[:, None]
    return replace(view, joints=view.joints[rows, perm], tracking=view.tracking[rows, perm])


def drop_sensors(view: SensorView, sensors: BoolArray) -> SensorView:
    joints = view.joints.copy()
    tracking = view.tracking.copy()
    joints[sensors] = np.nan
    tracking[sensors] = NOT_TRACKED
    return replace(view, joints=joints, tracking=tracking)
