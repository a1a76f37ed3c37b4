"""Bringing a clip into the studio: floor at y = 0, centred, facing +z at its first frame."""

from __future__ import annotations

import numpy as np

from capture.clip import MotionClip
from capture.errors import CaptureError
from capture.geometry import facing_direction, yaw_of, yaw_rotation
from capture.skeleton import Joint as J

# Frames at the start over which the facing and centre are measured: a short window
# (a quarter of a second) tolerates a single glitching frame without following the dance.
FACING_WINDOW_S = 0.25
FOOT_JOINTS = (J.AnkleLeft, J.AnkleRight, J.FootLeft, J.FootRight)


class PlacementError(CaptureError, ValueError):
    """The clip has no frame from which a facing and a centre can be measured."""


def start_pose(clip: MotionClip) -> tuple[np.ndarray, np.ndarray]:
    """The performer's facing (horizontal unit vector) and SpineBase over the clip's start."""
    pos = clip.positions_m.astype(np.float64)
    valid = np.isfinite(pos[:, J.SpineBase]).all(axis=1)
    if not valid.any():
        raise PlacementError(f"{clip.metadata.source_path or 'clip'}: no frame has a SpineBase")
    first = int(np.flatnonzero(valid)[0])
    window = slice(first, first + max(1, int(FACING_WINDOW_S * clip.fps)))
    facing = np.nanmean(facing_direction(pos[window]), axis=0)
    if not np.all(np.isfinite(facing)):
        raise PlacementError(
            f"{clip.metadata.source_path or 'clip'}: shoulders and hips missing at the start"
        )
    return facing, np.nanmean(pos[window, J.SpineBase], axis=0)


def standardize(clip: MotionClip) -> MotionClip:
    """Return the clip centred at the origin, floor at y = 0, facing +z at its start."""
    pos = clip.positions_m.astype(np.float64)
    facing, centre = start_pose(clip)
    rot = yaw_rotation(-yaw_of(facing))
    out = (pos - np.array([centre[0], 0.0, centre[2]])) @ rot.T
    feet = out[:, list(FOOT_JOINTS), 1]
    if np.isfinite(feet).any():
        # The floor is where the feet rest most of the time, not the single lowest sample
        # (one glitching frame must not float the whole clip).
        lowest_per_frame = np.nanmin(np.where(np.isfinite(feet), feet, np.inf), axis=1)
        lowest_per_frame = lowest_per_frame[np.isfinite(lowest_per_frame)]
        floor = float(np.percentile(lowest_per_frame, 5))
        # Foot joints sit a few centimetres above the sole.
        out[..., 1] -= floor - ANKLE_HEIGHT_M if _has_only_ankles(clip) else floor
    return clip.with_positions(out.astype(np.float32))


# Without foot joints, the ankle centre stands about 7 cm above the floor (adult average).
ANKLE_HEIGHT_M = 0.07


def _has_only_ankles(clip: MotionClip) -> bool:
    feet = clip.positions_m[:, [J.FootLeft, J.FootRight]]
    return not bool(np.isfinite(feet).any())


# Where a source lacks joints the body model needs, they are placed from their neighbours
# for the simulator (the Kinect would report them): hands along the forearm, hand tips one
# palm length past the hand, thumbs beside the hand toward the front, feet a foot's length
# ahead of the ankle.
# Kinect v2's SpineMid sits at about this fraction of the SpineBase -> SpineShoulder
# distance (0.31 m of 0.54 m in the kinect_v2_laban recordings).
SPINE_MID_FRACTION = 0.57
# Kinect v2's Neck sits at about this fraction of SpineShoulder -> Head (0.074 m of 0.214 m
# in the same recordings).
NECK_FRACTION = 0.35
# A synthesized HandTip lies this many wrist->hand lengths beyond the hand (Kinect v2 gives
# wrist->hand 0.063 m and hand->tip 0.078 m in the same recordings; 1.0 stays conservative).
HAND_TIP_EXTENSION = 1.0
# A hand point derived from the forearm (a rig whose wrist is its last arm joint) lies this
# share of the elbow->wrist length past the wrist, along it: Kinect v2's hand point is
# mid-palm, about 0.4 of a hand length (0.108 of the height) past the wrist, and the
# forearm is 0.146 of the height (Winter's tables).
HAND_FROM_FOREARM = 0.3
THUMB_FORWARD_M = 0.03
FOOT_FORWARD_M = 0.10
FOOT_DROP_M = 0.05


def complete_skeleton(positions_m: np.ndarray) -> np.ndarray:
    """Fill joints that are NaN in every way derivable from their neighbours, per frame."""
    from capture.geometry import facing_direction

    pos = np.asarray(positions_m, dtype=np.float64).copy()

    def fill(joint: int, value: np.ndarray) -> None:
        missing = ~np.isfinite(pos[:, joint]).all(axis=1)
        pos[missing, joint] = value[missing]

    fill(J.SpineShoulder, 0.5 * (pos[:, J.ShoulderLeft] + pos[:, J.ShoulderRight]))
    spine = pos[:, J.SpineShoulder] - pos[:, J.SpineBase]
    fill(J.SpineMid, pos[:, J.SpineBase] + SPINE_MID_FRACTION * spine)
    fill(
        J.Neck, pos[:, J.SpineShoulder] + NECK_FRACTION * (pos[:, J.Head] - pos[:, J.SpineShoulder])
    )
    forward = facing_direction(pos)
    for side in ("Left", "Right"):
        elbow, wrist = pos[:, J[f"Elbow{side}"]], pos[:, J[f"Wrist{side}"]]
        fill(J[f"Hand{side}"], wrist + HAND_FROM_FOREARM * (wrist - elbow))
        hand = pos[:, J[f"Hand{side}"]]
        fill(J[f"HandTip{side}"], hand + HAND_TIP_EXTENSION * (hand - wrist))
        fill(J[f"Thumb{side}"], 0.5 * (wrist + hand) + THUMB_FORWARD_M * forward)
        ankle = pos[:, J[f"Ankle{side}"]]
        fill(J[f"Foot{side}"], ankle + FOOT_FORWARD_M * forward - [0.0, FOOT_DROP_M, 0.0])
    return pos
