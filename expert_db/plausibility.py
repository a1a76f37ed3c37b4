"""Whether a clip read from a file can be a person's motion at all.

A file can be well formed and still hold nothing a person did: a root at 1e30 (a unit or
export bug), a skeleton a few centimetres tall (millimetres read as metres the other way),
a 40 m thigh. Such a clip would import, play and score as nonsense; it is refused with the
reason. The limits are wide (a child to a giant, any studio or mocap volume): they catch
files that are wrong, not people who are unusual.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from capture.clip import MotionClip
from capture.skeleton import Joint
from expert_db.errors import ClipReadError

# No studio or mocap volume is a kilometre across.
MAX_COORD_M = 1000.0
# The body's height along its bones (the leg and the spine to the head): a small child is
# about 0.5 m of it, a very tall adult 2.2 m.
BODY_HEIGHT_RANGE_M = (0.4, 3.0)
# The longest human bone, the femur, is about 0.5 m in a very tall adult.
MAX_BONE_M = 1.2
# The chain whose median bone lengths sum to the body's height.
_HEIGHT_CHAIN = (
    (Joint.AnkleLeft, Joint.KneeLeft),
    (Joint.KneeLeft, Joint.HipLeft),
    (Joint.HipLeft, Joint.SpineBase),
    (Joint.SpineBase, Joint.SpineMid),
    (Joint.SpineMid, Joint.SpineShoulder),
    (Joint.SpineShoulder, Joint.Neck),
    (Joint.Neck, Joint.Head),
)
_AXES = "xyz"


class ImplausibleClipError(ClipReadError):
    """A clip whose numbers cannot be a person's motion (see the module docstring)."""


def _median_length(pos: np.ndarray, a: int, b: int) -> float | None:
    with np.errstate(invalid="ignore"):  # NaN where a joint is missing
        d = np.linalg.norm(pos[:, a] - pos[:, b], axis=1)
    d = d[np.isfinite(d)]
    return float(np.median(d)) if d.size else None


def check_plausible(clip: MotionClip, path: str | Path) -> MotionClip:
    """The clip, if it can be a person's motion; :class:`ImplausibleClipError` naming the
    frame, joint or bone and the limit otherwise."""
    pos = clip.positions_m
    with np.errstate(invalid="ignore"):  # NaN where a joint is missing
        far = np.isinf(pos) | (np.abs(pos) > MAX_COORD_M)  # inf: too big for float32
    if far.any():
        t, j, k = (int(i) for i in np.argwhere(far)[0])
        value = float(pos[t, j, k])
        shown = f"{value:.3g} m" if np.isfinite(value) else "over 3.4e+38 m"
        raise ImplausibleClipError(
            path,
            f"frame {t}, joint {Joint(j).name}: {_AXES[k]} = {shown}, beyond any capture "
            f"volume (at most {MAX_COORD_M:g} m from the origin); is the file's unit or root "
            "position right?",
        )
    height = 0.0
    for a, b in _HEIGHT_CHAIN:
        length = _median_length(pos, a, b)
        if length is None:
            return clip  # not enough of the body to judge its size
        if length > MAX_BONE_M:
            raise ImplausibleClipError(
                path,
                f"the bone {Joint(b).name}-{Joint(a).name} is {length:.3g} m long (median); "
                f"no human bone is over {MAX_BONE_M:g} m: is the file's unit right?",
            )
        height += length
    low, high = BODY_HEIGHT_RANGE_M
    if not low <= height <= high:
        raise ImplausibleClipError(
            path,
            f"the skeleton is {height:.3g} m tall along its bones (ankle to head, median); "
            f"a person is {low:g}-{high:g} m: is the file's unit right?",
        )
    return clip
