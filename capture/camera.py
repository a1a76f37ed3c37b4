"""The depth camera model (Kinect camera space), shared by real and simulated sensors.

Metres, origin at the IR camera, x to the sensor's LEFT, y up, z forward (away from the
sensor). Because x points left while image columns grow to the right, a camera-space
point ``(x, y, z)`` lands at

    u = cx - fx * x / z        (column, grows to the right)
    v = cy - fy * y / z        (row, grows downward)

Pixel ``(row, col)`` sees along the ray ``((cx - col) / fx, (cy - row) / fy, 1)``; its depth
value is the z coordinate of the surface point (as the Kinect reports it), not the distance
along the ray.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from capture.frames import Intrinsics


def project_points(
    points_in_sensor: npt.ArrayLike, intrinsics: Intrinsics
) -> npt.NDArray[np.float64]:
    """``(N, 2)`` pixel coordinates ``(u, v)`` = (column, row) of camera-space points.

    ``u = cx - fx x / z``, ``v = cy - fy y / z`` (x to the sensor's left, y up).
    """
    p = np.asarray(points_in_sensor, dtype=np.float64).reshape(-1, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intrinsics.cx - intrinsics.fx * p[:, 0] / p[:, 2]
        v = intrinsics.cy - intrinsics.fy * p[:, 1] / p[:, 2]
    return np.stack([u, v], axis=1)


def depth_to_points(
    depth_mm: npt.NDArray[np.uint16], intrinsics: Intrinsics
) -> npt.NDArray[np.float32]:
    """Camera-space points ``(N, 3)`` float32 metres of the non-zero pixels, row-major order.

    The inverse of :func:`project_points` at pixel centres: ``x = (cx - col) z / fx``,
    ``y = (cy - row) z / fy``.
    """
    depth = np.asarray(depth_mm)
    if depth.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(
            f"depth image must be ({intrinsics.height}, {intrinsics.width}), got {depth.shape}"
        )
    rows, cols = np.nonzero(depth)
    z = depth[rows, cols].astype(np.float64) / 1000.0
    x = (intrinsics.cx - cols) * z / intrinsics.fx
    y = (intrinsics.cy - rows) * z / intrinsics.fy
    return np.stack([x, y, z], axis=1).astype(np.float32)
