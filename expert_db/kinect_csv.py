"""Kinect v2 body-tracking CSV (the LabanotationSuite ``KinectReader`` format).

No header; one frame a line: a timestamp in 100 ns ticks, then for each of the 25 joints in
SDK order ``x, y, z, state`` (camera space, metres; state 0 not tracked, 1 inferred,
2 tracked); lines end with a comma. Joints are placed in the world as described in
:mod:`expert_db.kinect_world`; untracked joints become NaN, states are kept.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from capture.clip import ClipMetadata, MotionClip
from capture.skeleton import JOINT_COUNT, JOINT_NAMES, NOT_TRACKED
from expert_db.bvh import snap_fps
from expert_db.errors import (
    ChannelCountError,
    ClipReadError,
    MalformedFileError,
)
from expert_db.kinect_world import FloorEstimate, camera_to_world
from expert_db.number_table import parse_number_rows

KINECT_TICK_NS = 100  # the SDK's RelativeTime unit
VALUES_PER_JOINT = 4
FIELDS_PER_LINE = 1 + JOINT_COUNT * VALUES_PER_JOINT
KINECT_V2_NOMINAL_FPS = 30.0  # used when a clip has a single frame
# Intervals this many times the median count as dropped frames (the laban recordings
# show 33 ms steps with occasional 67 ms ones).
DROPPED_FRAME_FACTOR = 1.5
VALID_STATES = (0, 1, 2)

_FIRST_LINE = re.compile(r"^\s*\d+\s*,")
# A first line with at least this many fields is taken for this format (a quarter of it):
# fewer is some other table.
_LOOKS_LIKE_FIELDS = FIELDS_PER_LINE // 4


@dataclass(frozen=True)
class KinectCsvImport:
    """A Kinect v2 CSV read into a clip, with the per-frame device timestamps."""

    clip: MotionClip
    timestamps_ns: npt.NDArray[np.int64]
    floor: FloorEstimate
    dropped_frames: int


def looks_like_kinect_v2_csv(first_line: str) -> bool:
    """Whether a file's first line has the shape of this format: an integer, then numbers
    separated by commas. (How many is the reader's to check, and to say: a line short of a
    joint's four values is this format with a column missing, not another format.)"""
    fields = first_line.strip().rstrip(",").split(",")
    return bool(_FIRST_LINE.match(first_line)) and len(fields) >= _LOOKS_LIKE_FIELDS


def _column_name(col: int) -> str:
    joint, k = divmod(col - 1, VALUES_PER_JOINT)
    return f"{('x', 'y', 'z', 'state')[k]} of {JOINT_NAMES[joint]}"


def parse_kinect_v2_csv_text(
    text: str, source: str = "<text>"
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64], npt.NDArray[np.uint8]]:
    """Timestamps (ns), camera-space joints ``(T, 25, 3)`` (NaN where not tracked), states."""
    numbered = [(n, ln) for n, ln in enumerate(text.splitlines(), 1) if ln.strip()]
    if not numbered:
        raise MalformedFileError(source, "the file holds no frames")
    rows = []
    for n, ln in numbered:
        fields = ln.strip().split(",")
        if fields[-1].strip() == "":
            fields.pop()  # the trailing comma
        if len(fields) != FIELDS_PER_LINE:
            raise ChannelCountError(source, line=n, expected=FIELDS_PER_LINE, found=len(fields))
        rows.append(fields)
    lines = [n for n, _ in numbered]
    for (n, _), row in zip(numbered, rows, strict=True):
        if not row[0].strip().isdigit():
            raise MalformedFileError(
                source, f"expected an integer timestamp, found {row[0]!r}", line=n
            )
    ticks = np.array([r[0].strip() for r in rows], dtype=np.int64)
    values = parse_number_rows(
        source,
        [r[1:] for r in rows],
        lines,
        lambda c: f"{_column_name(c + 1)} (field {c + 2})",
    )
    per_joint = values.reshape(len(rows), JOINT_COUNT, VALUES_PER_JOINT)
    raw_states = per_joint[..., 3]
    bad = ~np.isin(raw_states, VALID_STATES)
    if bad.any():
        k, j = (int(v) for v in np.argwhere(bad)[0])
        raise MalformedFileError(
            source,
            f"tracking state of {JOINT_NAMES[j]} is {rows[k][1 + j * 4 + 3]!r}; "
            "expected 0 (not tracked), 1 (inferred) or 2 (tracked)",
            line=numbered[k][0],
        )
    states = raw_states.astype(np.uint8)
    joints = per_joint[..., :3].copy()
    joints[states == NOT_TRACKED] = np.nan
    return ticks * KINECT_TICK_NS, joints, states


def load_kinect_v2_csv(path: str | Path, *, fps: float | None = None) -> KinectCsvImport:
    """Read a Kinect v2 CSV; ``fps`` overrides the rate measured from the timestamps."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise ClipReadError(path, f"cannot read the file: {exc.strerror or exc}") from exc
    times_ns, joints_cam, states = parse_kinect_v2_csv_text(text, source)
    warn: list[str] = []
    steps = np.diff(times_ns)
    dropped = 0
    if steps.size and np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0])
        warn.append(f"{source}: timestamps do not increase at frame {k + 1}")
    forward = steps[steps > 0]
    measured = KINECT_V2_NOMINAL_FPS
    if forward.size:
        median_ns = float(np.median(forward))
        measured = snap_fps(1e9 / median_ns)
        long_steps = forward[forward > DROPPED_FRAME_FACTOR * median_ns]
        dropped = int(np.sum(np.rint(long_steps / median_ns) - 1))
    if dropped:
        warn.append(
            f"{source}: about {dropped} frame(s) dropped; frame times assume a steady "
            f"{measured:.2f} fps (exact times are in the timestamps)"
        )
    clip_fps = measured if fps is None else float(fps)
    if not (math.isfinite(clip_fps) and clip_fps > 0):
        raise ClipReadError(path, f"fps must be a positive number, got {fps!r}")
    world, floor = camera_to_world(joints_cam, states)
    if floor.source not in ("tracked feet", "none"):
        warn.append(f"{source}: feet rarely tracked; floor placed from the {floor.source}")
    meta = ClipMetadata(
        source_path=source,
        skeleton_naming="kinect_v2",
        title=Path(path).stem,
        warnings=tuple(warn),
    )
    clip = MotionClip(world, clip_fps, states, meta)
    return KinectCsvImport(clip=clip, timestamps_ns=times_ns, floor=floor, dropped_frames=dropped)


def read_kinect_v2_csv(path: str | Path, *, fps: float | None = None) -> MotionClip:
    """A Kinect v2 CSV as a world-frame :class:`MotionClip` (see :func:`load_kinect_v2_csv`)."""
    return load_kinect_v2_csv(path, fps=fps).clip
