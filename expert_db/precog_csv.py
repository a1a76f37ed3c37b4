"""PRECOG 2016 fight dataset CSV: Kinect v1 skeletons with per-frame action labels.

First line: the 20 Kinect v1 joint names separated by ``'; '``. Then one frame a line: 20
``x y z`` fields (camera space, metres) separated by ``;``, then the frame's action id.
No timestamps (30 fps nominal) and no tracking states: a joint at exactly (0, 0, 0) is
not tracked, any other is taken as tracked. Joints are mapped to the Kinect v2 set
(HipCenter -> SpineBase, Spine -> SpineMid, ShoulderCenter -> SpineShoulder, the rest by
name; Neck, hand tips and thumbs are missing) and placed in the world as described in
:mod:`expert_db.kinect_world`.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from capture.clip import ClipMetadata, MotionClip
from capture.skeleton import JOINT_COUNT, NOT_TRACKED, TRACKED, Joint
from expert_db.errors import (
    ChannelCountError,
    ClipReadError,
    ClipReadWarning,
    MalformedFileError,
)
from expert_db.kinect_world import FloorEstimate, camera_to_world
from expert_db.number_table import parse_number_rows

PRECOG_FPS = 30.0  # Kinect v1 body tracking rate; the files carry no timestamps

# Kinect v1 joint name -> Kinect v2 joint.
V1_TO_V2: dict[str, Joint] = {
    "HipCenter": Joint.SpineBase,
    "Spine": Joint.SpineMid,
    "ShoulderCenter": Joint.SpineShoulder,
    **{
        name: Joint[name]
        for name in (
            "Head",
            "ShoulderLeft",
            "ElbowLeft",
            "WristLeft",
            "HandLeft",
            "ShoulderRight",
            "ElbowRight",
            "WristRight",
            "HandRight",
            "HipLeft",
            "KneeLeft",
            "AnkleLeft",
            "FootLeft",
            "HipRight",
            "KneeRight",
            "AnkleRight",
            "FootRight",
        )
    },
}
V1_JOINT_COUNT = len(V1_TO_V2)

# Action ids (data/README.md: derived from the dataset's slides, confirmed by the motion).
PRECOG_LABEL_NAMES: dict[int, str] = {
    0: "none",
    1: "right punch",
    2: "left punch",
    3: "front right kick",
    4: "front left kick",
    5: "side right kick",
    6: "side left kick",
    7: "back fist",
    8: "elbow strike",
}

_FILE_NAME = re.compile(r"^Seq(\d+)_(\d+)$", re.IGNORECASE)


@dataclass(frozen=True)
class PrecogImport:
    """A PRECOG file read into a clip."""

    clip: MotionClip
    floor: FloorEstimate
    sequence: int | None
    empty_frames: int


def looks_like_precog_csv(first_line: str) -> bool:
    """Whether a first line is a PRECOG header: Kinect v1 joint names separated by ';',
    most of them known (which are missing or unknown is the reader's to say)."""
    names = [n.strip() for n in first_line.split(";")]
    return sum(n in V1_TO_V2 for n in names) >= V1_JOINT_COUNT // 2


def _header_columns(source: str, line: str) -> list[Joint]:
    names = [n.strip() for n in line.split(";")]
    unknown = [n for n in names if n not in V1_TO_V2]
    missing = [n for n in V1_TO_V2 if n not in names]
    if unknown or missing or len(names) != V1_JOINT_COUNT:
        raise MalformedFileError(
            source,
            f"expected a header of the {V1_JOINT_COUNT} Kinect v1 joint names separated by "
            f"';' ({'; '.join(V1_TO_V2)}); unknown: {unknown or 'none'}, "
            f"missing: {missing or 'none'}",
            line=1,
        )
    return [V1_TO_V2[n] for n in names]


def parse_precog_text(
    text: str, source: str = "<text>"
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.uint8], list[int]]:
    """Camera-space joints ``(T, 25, 3)`` (NaN where missing), states, action ids."""
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise MalformedFileError(source, "the file is empty; expected a header line", line=1)
    columns = _header_columns(source, lines[0])
    header_names = [n.strip() for n in lines[0].split(";")]
    numbered = [(n, ln) for n, ln in enumerate(lines[1:], 2) if ln.strip()]
    if not numbered:
        raise MalformedFileError(source, "the file holds a header but no frames", line=1)
    coords: list[list[str]] = []
    labels: list[int] = []
    expected_fields = V1_JOINT_COUNT + 1
    for n, ln in numbered:
        fields = ln.strip().split(";")
        if len(fields) != expected_fields:
            raise ChannelCountError(source, line=n, expected=expected_fields, found=len(fields))
        row: list[str] = []
        for name, field in zip(header_names, fields[:-1], strict=True):
            xyz = field.split()
            if len(xyz) != 3:
                raise MalformedFileError(
                    source, f"expected 'x y z' for joint {name}, found {field!r}", line=n
                )
            row += xyz
        label_tok = fields[-1].strip()
        if not label_tok.lstrip("-").isdigit():
            raise MalformedFileError(
                source, f"expected an integer action id at the end, found {label_tok!r}", line=n
            )
        coords.append(row)
        labels.append(int(label_tok))
    values = parse_number_rows(
        source,
        coords,
        [n for n, _ in numbered],
        lambda c: f"{'xyz'[c % 3]} of joint {header_names[c // 3]}",
    )
    v1 = values.reshape(len(coords), V1_JOINT_COUNT, 3)
    joints = np.full((len(coords), JOINT_COUNT, 3), np.nan)
    joints[:, columns] = v1
    states = np.zeros((len(coords), JOINT_COUNT), dtype=np.uint8)
    states[:, columns] = np.where(np.any(v1 != 0.0, axis=-1), TRACKED, NOT_TRACKED)
    joints[states == NOT_TRACKED] = np.nan
    return joints, states, labels


def load_precog_csv(path: str | Path, *, fps: float | None = None) -> PrecogImport:
    """Read a PRECOG file; a file with no body in any frame gives an empty clip and a warning."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise ClipReadError(path, f"cannot read the file: {exc.strerror or exc}") from exc
    joints_cam, states, labels = parse_precog_text(text, source)
    clip_fps = PRECOG_FPS if fps is None else float(fps)
    if not (math.isfinite(clip_fps) and clip_fps > 0):
        raise ClipReadError(path, f"fps must be a positive number, got {fps!r}")
    frame_count = len(labels)
    empty = int(np.sum(~np.any(states > 0, axis=1)))
    warn: list[str] = []
    if empty == frame_count:
        message = f"{source}: no body is tracked in any of its {frame_count} frames"
        warnings.warn(message, ClipReadWarning, stacklevel=2)
        warn.append(message)
    elif empty:
        warn.append(f"{source}: no body in {empty} of {frame_count} frames")
    unknown = sorted(set(labels) - set(PRECOG_LABEL_NAMES))
    if unknown:
        warn.append(f"{source}: unknown action ids {unknown}")
    world, floor = camera_to_world(joints_cam, states)
    stem = Path(path).stem
    match = _FILE_NAME.match(stem)
    sequence = int(match.group(1)) if match else None
    meta = ClipMetadata(
        source_path=source,
        performer=match.group(2) if match else "",
        skeleton_naming="kinect_v1_precog",
        title=stem,
        labels=tuple(labels),
        label_names=dict(PRECOG_LABEL_NAMES),
        warnings=tuple(warn),
    )
    clip = MotionClip(world, clip_fps, states, meta)
    return PrecogImport(clip=clip, floor=floor, sequence=sequence, empty_frames=empty)


def read_precog_csv(path: str | Path, *, fps: float | None = None) -> MotionClip:
    """A PRECOG file as a world-frame :class:`MotionClip` with per-frame action labels."""
    return load_precog_csv(path, fps=fps).clip
