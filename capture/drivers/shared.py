"""What every device driver needs alike: a frame without a body, the body to follow among
several and its frame, and a depth image brought to the frame size every source yields."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from capture.frames import DEPTH_HEIGHT, DEPTH_WIDTH, Intrinsics, SkeletonFrame
from capture.skeleton import JOINT_COUNT, NOT_TRACKED
from capture.skeleton import Joint as J


def no_body(sensor_id: str, index: int, device_ns: int, host_ns: int) -> SkeletonFrame:
    """A skeleton frame that says the sensor saw no body (its timing still counts)."""
    return SkeletonFrame(
        sensor_id,
        index,
        device_ns,
        host_ns,
        False,
        np.full((JOINT_COUNT, 3), np.nan, dtype=np.float32),
        np.zeros(JOINT_COUNT, dtype=np.uint8),
    )


def choose_body(
    bodies: Sequence[tuple[int, npt.NDArray[np.floating[Any]]]], previous_id: int | None
) -> int | None:
    """Which of ``bodies`` (each its tracker id and its ``(25, 3)`` joints in the sensor's
    camera space, metres) to follow: the one followed so far, else the one whose SpineBase
    lies nearest the optical axis (the student stands at the studio's centre); None when
    there are none."""
    if not bodies:
        return None
    for k, (body_id, _) in enumerate(bodies):
        if previous_id is not None and body_id == previous_id:
            return k

    def off_axis(k: int) -> float:
        x, y, z = (float(v) for v in bodies[k][1][J.SpineBase])
        return math.hypot(x, y) if z > 0 and math.isfinite(x + y + z) else math.inf

    return min(range(len(bodies)), key=off_axis)


def followed_frame(
    sensor_id: str,
    index: int,
    device_ns: int,
    host_ns: int,
    bodies: Sequence[tuple[int, npt.NDArray[np.float32], npt.NDArray[np.uint8]]],
    previous_id: int | None,
) -> tuple[SkeletonFrame, int | None]:
    """One instant of a sensor's tracker, its ``bodies`` as ``(id, joints, states)``: the
    frame of the body to follow (:func:`choose_body`; none: a frame without a body) and the
    id followed."""
    k = choose_body([(body_id, joints) for body_id, joints, _ in bodies], previous_id)
    if k is None:
        return no_body(sensor_id, index, device_ns, host_ns), None
    body_id, joints, states = bodies[k]
    tracked = bool((states != NOT_TRACKED).any())
    return SkeletonFrame(sensor_id, index, device_ns, host_ns, tracked, joints, states), body_id


def to_frame_size(
    depth: npt.NDArray[np.uint16], intrinsics: Intrinsics
) -> tuple[npt.NDArray[np.uint16], Intrinsics]:
    """Centre-crop (or zero-pad) to 512x424, moving the principal point with the image
    (the project's depth frames are Kinect v2 sized; pixels keep their metric meaning)."""
    h, w = depth.shape
    out = np.zeros((DEPTH_HEIGHT, DEPTH_WIDTH), dtype=np.uint16)
    dx, dy = (w - DEPTH_WIDTH) // 2, (h - DEPTH_HEIGHT) // 2  # source offset (negative: pad)
    sx0, sy0 = max(dx, 0), max(dy, 0)
    tx0, ty0 = max(-dx, 0), max(-dy, 0)
    cw, ch = min(w - sx0, DEPTH_WIDTH - tx0), min(h - sy0, DEPTH_HEIGHT - ty0)
    out[ty0 : ty0 + ch, tx0 : tx0 + cw] = depth[sy0 : sy0 + ch, sx0 : sx0 + cw]
    k = intrinsics
    moved = Intrinsics(
        k.fx, k.fy, k.cx - dx, k.cy - dy, DEPTH_WIDTH, DEPTH_HEIGHT, k.min_range_m, k.max_range_m
    )
    return out, moved
