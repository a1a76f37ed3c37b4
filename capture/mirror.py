"""A clip's mirror image: what a student facing the expert (or a mirror) performs.

Mirroring swaps every left joint with its right twin (``capture.skeleton.MIRROR``), swaps
sided action labels ("front right kick" -> "front left kick") and reflects the positions
across the performer's own sagittal plane: the vertical plane through the body's centre
that contains its facing. The plane is the one the clip starts in, found the way
:func:`capture.placement.standardize` finds its frame (facing and SpineBase over its first
``FACING_WINDOW_S``), so the mirrored clip stands where the original stood and faces where
it faced.

A standardized clip starts in the plane ``x = 0`` facing +z by construction, and the
library passes that plane (:data:`STANDARD_PLANE`) rather than estimating it again, so the
reflection is exactly ``x -> -x`` and a mirrored clip's bits depend only on its source.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from capture.arrays import FloatArray
from capture.clip import MotionClip
from capture.geometry import yaw_of, yaw_rotation
from capture.placement import start_pose
from capture.skeleton import MIRROR

_LEFT, _RIGHT = "left", "right"


class SagittalPlane(NamedTuple):
    """A vertical plane: a point on it (metres; its height is not used) and the facing
    that lies in it (horizontal)."""

    centre_m: FloatArray
    facing: FloatArray


# Where a standardized clip starts (capture.placement.standardize).
STANDARD_PLANE = SagittalPlane(np.zeros(3), np.array([0.0, 0.0, 1.0]))


def start_plane(clip: MotionClip) -> SagittalPlane:
    """The performer's sagittal plane over the clip's start.

    Raises ``capture.placement.PlacementError`` when no frame has a SpineBase and a facing.
    """
    facing, centre = start_pose(clip)
    return SagittalPlane(centre, facing)


def _swap_side(name: str) -> str:
    lowered = name.lower()
    if _RIGHT in lowered:
        return lowered.replace(_RIGHT, _LEFT)
    if _LEFT in lowered:
        return lowered.replace(_LEFT, _RIGHT)
    return lowered


def mirrored_label_ids(label_names: Mapping[int, str]) -> dict[int, int]:
    """For each label id, the id of its other-side action ('front right kick' -> 'left');
    an action without a twin (a back fist, "none") maps to itself."""
    by_name = {v.lower(): k for k, v in label_names.items()}
    return {k: by_name.get(_swap_side(v), k) for k, v in label_names.items()}


def mirror_clip(clip: MotionClip, plane: SagittalPlane | None = None) -> MotionClip:
    """The clip's mirror image: left and right swapped (joints and sided labels) and the
    positions reflected across ``plane`` (default: :func:`start_plane` of the clip).

    Raises ``capture.placement.PlacementError`` when the plane is to be found and no frame
    has a SpineBase and a facing.
    """
    centre, facing = plane if plane is not None else start_plane(clip)
    shift = np.array([float(centre[0]), 0.0, float(centre[2])])
    # Into the frame that faces +z from the plane's centre, x -> -x, and back.
    to_std = yaw_rotation(-yaw_of(np.asarray(facing, dtype=np.float64)))
    world_from_world = to_std.T @ np.diag([-1.0, 1.0, 1.0]) @ to_std
    pos = clip.positions_m.astype(np.float64)
    out = ((pos - shift) @ world_from_world.T + shift)[:, list(MIRROR), :]
    labels = clip.metadata.labels
    if labels is not None:
        swap = mirrored_label_ids(clip.metadata.label_names)
        labels = tuple(swap.get(k, k) for k in labels)
    return replace(
        clip,
        positions_m=np.ascontiguousarray(out, dtype=np.float32),
        tracking=np.ascontiguousarray(clip.tracking[:, list(MIRROR)]),
        metadata=replace(clip.metadata, labels=labels),
    )
