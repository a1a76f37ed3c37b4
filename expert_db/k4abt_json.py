"""The JSON that the Azure Kinect Body Tracking SDK's offline processor writes for one sensor.

An object with ``frames``: each ``{"frame_id", "timestamp_usec", "num_bodies", "bodies"}``,
each body ``{"body_id", "joint_positions": 32 x [x, y, z] mm, "joint_orientations": 32 x
[w, x, y, z]}`` in the depth camera's axes; and ``joint_names`` (the 32 k4abt names; the SDK
1.0 spelled SPINE_NAVEL "SPINE_NAVAL"). The file holds no confidence levels, so every joint
of a body counts as tracked. Of several bodies in a frame, the one followed so far is kept,
else the one nearest the optical axis (as the live drivers do).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from capture.drivers.shared import choose_body
from capture.k4abt_joints import K4ABT_JOINT_COUNT, K4ABT_JOINT_NAMES, k4abt_to_ours
from capture.skeleton import JOINT_COUNT, NOT_TRACKED, TRACKED
from expert_db.errors import ClipReadError, MalformedFileError

_OLD_SPELLINGS = {"SPINE_NAVAL": "SPINE_NAVEL"}


@dataclass(frozen=True)
class BodyTrack:
    """One sensor's body-tracker output: per frame its device time, the followed body's
    joints in our camera space (metres, NaN where none) and tracking states."""

    times_ns: npt.NDArray[np.int64]
    joints: npt.NDArray[np.float64]  # (T, 25, 3)
    states: npt.NDArray[np.uint8]  # (T, 25)


def looks_like_k4abt_json(head: str) -> bool:
    """Whether a file's first characters are the offline processor's JSON object."""
    text = head.lstrip()
    return text.startswith("{") and ('"frames"' in text or '"k4abt_sdk_version"' in text)


def _number_triple(value: Any) -> bool:
    return (
        isinstance(value, list)
        and len(value) == 3
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    )


def _body_positions(source: str, k: int, b: int, body: Any) -> npt.NDArray[np.float64]:
    where = f"frames[{k}].bodies[{b}]"
    if not isinstance(body, dict) or "joint_positions" not in body:
        raise MalformedFileError(source, f"{where} has no joint_positions")
    positions = body["joint_positions"]
    if not isinstance(positions, list) or len(positions) != K4ABT_JOINT_COUNT:
        found = len(positions) if isinstance(positions, list) else type(positions).__name__
        raise MalformedFileError(
            source, f"{where}.joint_positions has {found} joints; expected {K4ABT_JOINT_COUNT}"
        )
    for j, p in enumerate(positions):
        if not _number_triple(p) or not all(math.isfinite(v) for v in p):
            raise MalformedFileError(
                source,
                f"{where}.joint_positions[{j}] ({K4ABT_JOINT_NAMES[j]}) is {p!r}; expected "
                "three finite numbers (mm)",
            )
    return np.asarray(positions, dtype=np.float64)


def _check_names(source: str, data: dict[str, Any]) -> None:
    names = data.get("joint_names")
    if names is None:
        return
    spelled = [_OLD_SPELLINGS.get(n, n) if isinstance(n, str) else n for n in names]
    if spelled != list(K4ABT_JOINT_NAMES):
        raise MalformedFileError(
            source,
            f"joint_names are not the 32 of the Azure Kinect Body Tracking SDK (got "
            f"{len(names) if isinstance(names, list) else names!r}, starting {names[:3]!r})",
        )


def parse_k4abt_json_text(text: str, source: str = "<text>") -> BodyTrack:
    """The offline processor's JSON text as a :class:`BodyTrack`; errors name the field."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MalformedFileError(source, f"not JSON: {exc.msg}", line=exc.lineno) from None
    if not isinstance(data, dict) or not isinstance(data.get("frames"), list):
        raise MalformedFileError(source, "expected a JSON object with a 'frames' list")
    _check_names(source, data)
    frames = data["frames"]
    if not frames:
        raise MalformedFileError(source, "the file holds no frames")
    times = np.zeros(len(frames), dtype=np.int64)
    joints = np.full((len(frames), JOINT_COUNT, 3), np.nan)
    states = np.zeros((len(frames), JOINT_COUNT), dtype=np.uint8)
    followed: int | None = None
    for k, frame in enumerate(frames):
        stamp = frame.get("timestamp_usec") if isinstance(frame, dict) else None
        if not isinstance(stamp, int) or isinstance(stamp, bool) or stamp < 0:
            raise MalformedFileError(
                source, f"frames[{k}].timestamp_usec is {stamp!r}; expected microseconds, >= 0"
            )
        if k and stamp <= times[k - 1] // 1000:
            raise MalformedFileError(
                source, f"frames[{k}].timestamp_usec {stamp} does not follow the frame before"
            )
        times[k] = stamp * 1000
        bodies = frame.get("bodies", [])
        if not isinstance(bodies, list):
            raise MalformedFileError(source, f"frames[{k}].bodies is not a list")
        seen = []
        for b, body in enumerate(bodies):
            ours = k4abt_to_ours(_body_positions(source, k, b, body))
            body_id = body.get("body_id", b)
            seen.append((int(body_id) if isinstance(body_id, int) else b, ours))
        chosen = choose_body(seen, followed)
        if chosen is None:
            followed = None
            continue
        followed, joints[k] = seen[chosen]
        states[k] = TRACKED
    states[~np.isfinite(joints).all(axis=2)] = NOT_TRACKED
    return BodyTrack(times, joints, states)


def read_k4abt_json(path: str | Path) -> BodyTrack:
    """Read the offline processor's JSON file (see :func:`parse_k4abt_json_text`)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ClipReadError(path, f"cannot read the file: {exc}") from exc
    return parse_k4abt_json_text(text, str(path))
