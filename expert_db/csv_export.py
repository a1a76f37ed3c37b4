"""Writing a clip as a Kinect v2 body-tracking CSV (the ``kinect_v2_laban`` format).

One frame a line, no header: the timestamp in 100 ns ticks (the SDK's ``RelativeTime``;
the first frame at 0, then ``round(i / fps * 1e7)``), then for each of the 25 joints in SDK
order ``x,y,z,state`` in Kinect camera space (metres, six decimals), and a trailing comma,
exactly as :mod:`expert_db.kinect_csv` reads it. A missing joint is written as
``0,0,0,0`` (state 0, not tracked); other states are the clip's own (mocap clips mark
every joint tracked).

Camera space is that of the studio's front sensor, the inverse of the reader's placement
(:mod:`expert_db.kinect_world`): the sensor looks along the world's -z, so
``x_c = -(x_w - x_s)``, ``y_c = y_w - y_s``, ``z_c = -(z_w - z_s)`` with the sensor at
``(x_s, y_s, z_s)``. It is placed :data:`DEFAULT_SENSOR_DISTANCE_M` in front of the middle
of the performer's path (the median SpineBase over the clip, in x and z) and
:data:`DEFAULT_SENSOR_HEIGHT_M` above the world floor (y = 0). Where the clip comes closer
than the sensor's near limit (:data:`KINECT_NEAR_LIMIT_M`), the sensor is moved back until
the nearest joint is at that limit; :class:`KinectCsvExport` says where it stood.

Reading the file back gives the clip's positions up to the reader's conventions: it lifts
the clip so that its feet are on y = 0 and keeps the sensor at x = z = 0, so positions agree
after :func:`capture.placement.standardize` of both; the frame rate is measured from the
timestamps.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from capture.clip import MotionClip
from capture.skeleton import NOT_TRACKED
from capture.skeleton import Joint as J
from expert_db.bvh_export import write_text_safely
from expert_db.errors import ExpertDbError
from expert_db.kinect_csv import KINECT_TICK_NS

F64 = npt.NDArray[np.float64]

# The laban recordings' sensor was about 2.5-2.8 m from the person (their SpineBase z) and
# about 1.1 m above the tracked feet (their floor estimate), a usual living-room setup.
DEFAULT_SENSOR_DISTANCE_M = 2.5
DEFAULT_SENSOR_HEIGHT_M = 1.1
# Kinect v2 does not track bodies nearer than 0.5 m.
KINECT_NEAR_LIMIT_M = 0.5
TICKS_PER_SECOND = 1_000_000_000 // KINECT_TICK_NS
DECIMALS = 6  # micrometres, beyond the sensor's precision


class CsvExportError(ExpertDbError, ValueError):
    """The clip cannot be written as a Kinect CSV (no frames, no body)."""


@dataclass(frozen=True)
class KinectCsvExport:
    """The CSV text and where the imagined sensor stood (world metres)."""

    text: str
    sensor_in_world_m: tuple[float, float, float]
    nearest_depth_m: float


def camera_from_world(joints_in_world: F64, sensor_in_world_m: F64) -> F64:
    """World points ``(..., 3)`` in the camera space of a sensor at ``sensor_in_world_m``
    that looks along the world's -z (the front sensor): x and z flip, y is shifted."""
    rel = np.asarray(joints_in_world, dtype=np.float64) - np.asarray(sensor_in_world_m)
    return np.asarray(rel * np.array([-1.0, 1.0, -1.0]))


def front_sensor_position(
    clip: MotionClip,
    distance_m: float = DEFAULT_SENSOR_DISTANCE_M,
    height_m: float = DEFAULT_SENSOR_HEIGHT_M,
) -> F64:
    """Where the front sensor stands for ``clip`` (see the module notes)."""
    pos = clip.positions_m.astype(np.float64)
    base = pos[:, J.SpineBase]
    base = base[np.isfinite(base).all(axis=1)]
    if base.size == 0:
        seen = pos[np.isfinite(pos).all(axis=-1)]
        if seen.size == 0:
            raise CsvExportError(f"{_name(clip)}: no joint is seen in any frame (no body)")
        base = seen
    cx, cz = float(np.median(base[:, 0])), float(np.median(base[:, 2]))
    sensor = np.array([cx, height_m, cz + distance_m])
    z_c = sensor[2] - pos[..., 2]
    nearest = float(np.nanmin(z_c))
    if nearest < KINECT_NEAR_LIMIT_M:
        sensor[2] += KINECT_NEAR_LIMIT_M - nearest
    return sensor


def _name(clip: MotionClip) -> str:
    return clip.metadata.source_path or clip.metadata.title or "clip"


def export_kinect_csv(
    clip: MotionClip,
    *,
    distance_m: float = DEFAULT_SENSOR_DISTANCE_M,
    height_m: float = DEFAULT_SENSOR_HEIGHT_M,
) -> KinectCsvExport:
    """The clip as Kinect v2 CSV text, seen by a front sensor; pure."""
    if clip.frame_count == 0:
        raise CsvExportError(f"{_name(clip)}: the clip has no frames")
    if not (np.isfinite(distance_m) and distance_m > 0):
        raise CsvExportError(
            f"sensor distance must be a positive number of metres, got {distance_m}"
        )
    sensor = front_sensor_position(clip, distance_m, height_m)
    cam = camera_from_world(clip.positions_m.astype(np.float64), sensor)
    states = clip.tracking.astype(np.int64)
    missing = (states == NOT_TRACKED) | ~np.isfinite(cam).all(axis=-1)
    cam[missing] = 0.0
    states[missing] = NOT_TRACKED
    ticks = np.rint(np.arange(clip.frame_count) * (TICKS_PER_SECOND / clip.fps)).astype(np.int64)
    fmt = f"{{:.{DECIMALS}f}}"
    lines = []
    for t in range(clip.frame_count):
        fields = [str(int(ticks[t]))]
        for j in range(cam.shape[1]):
            x, y, z = cam[t, j]
            fields += [fmt.format(x), fmt.format(y), fmt.format(z), str(int(states[t, j]))]
        lines.append(",".join(fields) + ",")
    text = "\n".join(lines) + "\n"
    seen = ~missing
    nearest = float(cam[..., 2][seen].min()) if seen.any() else float("nan")
    return KinectCsvExport(
        text=text,
        sensor_in_world_m=(float(sensor[0]), float(sensor[1]), float(sensor[2])),
        nearest_depth_m=nearest,
    )


def clip_to_kinect_csv_text(clip: MotionClip) -> str:
    """The Kinect v2 CSV text of ``clip`` with the default front sensor."""
    return export_kinect_csv(clip).text


def write_kinect_csv(
    clip: MotionClip, path: str | Path, *, overwrite: bool = False
) -> KinectCsvExport:
    """Write ``clip`` as Kinect v2 CSV at ``path``; refuses an existing file unless
    ``overwrite``; written through a temporary file, so a failure leaves nothing behind."""
    export = export_kinect_csv(clip)
    write_text_safely(Path(path), export.text, overwrite=overwrite)
    return export
