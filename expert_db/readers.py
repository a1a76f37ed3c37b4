"""One entry point for every clip format: ``read_clip(path)``.

The format is told by the file's first line, so a misnamed extension still reads:
``HIERARCHY`` -> BVH; Kinect v1 joint names separated by ';' -> PRECOG CSV; an integer
timestamp and 100 comma-separated values -> Kinect v2 CSV.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from capture.clip import MotionClip
from expert_db.bvh import read_bvh
from expert_db.errors import ClipReadError, UnknownFormatError
from expert_db.kinect_csv import looks_like_kinect_v2_csv, read_kinect_v2_csv
from expert_db.plausibility import check_plausible
from expert_db.precog_csv import looks_like_precog_csv, read_precog_csv

SUPPORTED_FORMATS = (
    "BVH (.bvh)",
    "Kinect v2 CSV (timestamp, then 25 x (x, y, z, state))",
    "PRECOG Kinect v1 CSV (header of 20 joint names)",
)
# Enough of the file to hold its first line in every supported format.
SNIFF_BYTES = 8192


def sniff_format(path: str | Path) -> str:
    """``'bvh'``, ``'kinect_v2_csv'`` or ``'precog_csv'``; :class:`UnknownFormatError` else."""
    try:
        with open(path, encoding="utf-8", errors="replace", newline="") as fh:
            head = fh.read(SNIFF_BYTES)
    except OSError as exc:
        raise ClipReadError(path, f"cannot read the file: {exc.strerror or exc}") from exc
    lines = [ln for ln in head.splitlines() if ln.strip()]
    first = lines[0] if lines else ""
    if first.strip().upper() == "HIERARCHY":
        return "bvh"
    if looks_like_precog_csv(first):
        return "precog_csv"
    if looks_like_kinect_v2_csv(first):
        return "kinect_v2_csv"
    shown = first[:80] + ("..." if len(first) > 80 else "")
    raise UnknownFormatError(
        path,
        f"unknown clip format (first line {shown!r}); supported: {'; '.join(SUPPORTED_FORMATS)}",
        line=1,
    )


def read_clip(
    path: str | Path,
    *,
    fps: float | None = None,
    joint_map: Mapping[str, str] | None = None,
) -> MotionClip:
    """Read any supported clip file into a world-frame :class:`MotionClip`, once it is
    known to be a person's motion (:func:`expert_db.plausibility.check_plausible`).

    ``fps`` overrides the file's frame rate. ``joint_map`` (file joint name -> Kinect v2
    joint name) applies to BVH skeletons only; the CSV formats have fixed joints.
    """
    kind = sniff_format(path)
    if kind == "bvh":
        return check_plausible(read_bvh(path, fps=fps, joint_map=joint_map), path)
    if joint_map:
        raise ClipReadError(
            path, "joint_map applies to BVH files only; this Kinect CSV has fixed joints"
        )
    if kind == "precog_csv":
        return check_plausible(read_precog_csv(path, fps=fps), path)
    return check_plausible(read_kinect_v2_csv(path, fps=fps), path)
