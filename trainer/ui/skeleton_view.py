"""Skeletons drawn flat, as the student facing the screen would see them in a studio mirror.

The view is orthographic from the front (depth dropped). It is a mirror view: the
student's left (+x in the world, ``docs/conventions.md``) is drawn on the left of the screen
as the student sees it, so raising the left arm raises the arm on the left of the picture,
and copying the expert's picture moves the same limbs as the expert. Each body is scaled
from its own standing height (its bone lengths, which do not change with the pose), so a
kick or a crouch does not rescale the figure, and centred on its own pelvis, so where the
student stands in the room does not move them out of the panel.

The side view (``view="side"``) looks at the body from its right: depth (z, toward the
screen) runs to the right of the picture, so a front kick or a step toward the screen is
drawn at its full length instead of foreshortened to a point.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from capture.arrays import FloatArray
from capture.poses import t_pose_joints
from capture.skeleton import BONES, JOINT_COUNT, PARENTS, SCORING_SEGMENTS
from capture.skeleton import Joint as J
from trainer.score_levels import picture_x_sign
from trainer.ui._pygame import pygame
from trainer.ui.snapshots import LIMBS
from trainer.ui.theme import Colour

# x, y, width, height in pixels: a tuple or a pygame.Rect
Rect = tuple[int, int, int, int] | pygame.Rect
# Hand tips and thumbs are left out: a few centimetres long and the noisiest joints a
# Kinect reports, they would only flicker at the end of each arm.
DRAWN_BONES: tuple[tuple[int, int], ...] = tuple(
    (p, c) for p, c in BONES if c not in (J.HandTipLeft, J.HandTipRight, J.ThumbLeft, J.ThumbRight)
)


def _depth(joint: int) -> int:
    d = 0
    while PARENTS[joint] >= 0:
        joint = PARENTS[joint]
        d += 1
    return d


def _ancestors(joint: int) -> list[int]:
    out = []
    while PARENTS[joint] >= 0:
        joint = PARENTS[joint]
        out.append(joint)
    return out


def _limb_of_joint(joint: int) -> str:
    """The scoring limb whose start joint is the nearest proper ancestor of ``joint``.

    An arm starts at the shoulder, so the elbow, wrist and hand are the arm's; a leg at the
    hip; the torso at the spine base, so whatever belongs to no limb (the spine, the head,
    the collar and pelvis bones) is the torso's.
    """
    starts = {start: name for name, start, _ in SCORING_SEGMENTS}
    best: tuple[int, str] | None = None
    for anc in _ancestors(joint):
        if anc in starts and (best is None or _depth(anc) > best[0]):
            best = (_depth(anc), starts[anc])
    return best[1] if best is not None else "torso"


# The limb each bone is coloured by (the limb of its child joint), and of each joint.
JOINT_LIMB: tuple[str, ...] = tuple(_limb_of_joint(j) for j in range(JOINT_COUNT))
BONE_LIMB: dict[tuple[int, int], str] = {(p, c): JOINT_LIMB[c] for p, c in BONES}

# Standing height from pose-free lengths: the leg (hip-knee-ankle) plus the spine chain
# (SpineBase up to Head) is this share of it, measured on the reference body of
# capture.poses (Winter's proportions); the rest is the foot, pelvis drop and crown.
_LEG = ((J.HipLeft, J.KneeLeft), (J.KneeLeft, J.AnkleLeft))
_LEG_R = ((J.HipRight, J.KneeRight), (J.KneeRight, J.AnkleRight))
_SPINE = (
    (J.SpineBase, J.SpineMid),
    (J.SpineMid, J.SpineShoulder),
    (J.SpineShoulder, J.Neck),
    (J.Neck, J.Head),
)
DEFAULT_HEIGHT_M = 1.75  # when nothing of the body can be measured


def _chain_m(joints: FloatArray, chain: tuple[tuple[int, int], ...]) -> float:
    return float(sum(np.linalg.norm(joints[b] - joints[a]) for a, b in chain))


def _measured_chain_m(joints: FloatArray) -> float:
    legs = [_chain_m(joints, side) for side in (_LEG, _LEG_R)]
    legs = [v for v in legs if math.isfinite(v)]
    spine = _chain_m(joints, _SPINE)
    if not legs or not math.isfinite(spine):
        return math.nan
    return sum(legs) / len(legs) + spine


_CHAIN_SHARE = _measured_chain_m(t_pose_joints(1.0))

# Fit: a standing body fills this share of a panel's height (room above the head for arms
# raised overhead: the hands reach about 1.2 of the height, 0.97 of the panel with the
# floor margin), or a T-pose span (about the height) this share of its width.
FIT_HEIGHT = 0.78
FIT_WIDTH = 0.92
FLOOR_MARGIN = 0.03  # the floor line sits this share of the panel's height above its bottom
# The lowest joint of a body on the world floor (y = 0) lies in this range, jumps included
# (a jump kick clears well under a metre); outside it the joints are not in the world frame.
FLOOR_RANGE_M = (-0.3, 1.2)
HEAD_RADIUS_M = 0.08  # the head is a disc around the Head joint (a head is ~0.16 m wide)


def body_height_m(joints: npt.ArrayLike) -> float:
    """Standing height of the body, from its leg and spine bone lengths.

    Falls back on the vertical extent of the known joints, then on ``DEFAULT_HEIGHT_M``.
    """
    pos = np.asarray(joints, dtype=np.float64)
    chain = _measured_chain_m(pos)
    if math.isfinite(chain) and chain > 0.1:
        return chain / _CHAIN_SHARE
    ys = pos[np.isfinite(pos).all(axis=1), 1]
    if ys.size >= 2 and float(ys.max() - ys.min()) > 0.3:
        return float(ys.max() - ys.min()) / 0.9
    return DEFAULT_HEIGHT_M


# The world axis drawn across the picture in each view: x (left/right) from the front,
# z (toward the screen) from the side.
ACROSS_AXIS = {"front": 0, "side": 2}


def fit(
    joints: npt.ArrayLike, rect: Rect, height_m: float | None = None, view: str = "front"
) -> tuple[float, float, float, float]:
    """``(scale px/m, panel centre u, body centre across in m, floor line v)`` for a body."""
    pos = np.asarray(joints, dtype=np.float64)
    x, y, w, h = rect
    height = body_height_m(pos) if height_m is None else float(height_m)
    scale = min(h * FIT_HEIGHT, w * FIT_WIDTH) / height
    axis = ACROSS_AXIS[view]
    root_x = float(pos[J.SpineBase, axis])
    if not math.isfinite(root_x):
        xs = pos[np.isfinite(pos[:, axis]), axis]
        root_x = float(xs.mean()) if xs.size else 0.0
    floor_v = y + h * (1.0 - FLOOR_MARGIN)
    ys = pos[np.isfinite(pos[:, 1]), 1]
    if ys.size and not (FLOOR_RANGE_M[0] <= float(ys.min()) <= FLOOR_RANGE_M[1]):
        # Not standing on the world floor (joints in some other frame): stand the lowest
        # joint on the floor line instead.
        floor_v += float(ys.min()) * scale
    return scale, x + w / 2.0, root_x, floor_v


def project(
    joints: npt.ArrayLike,
    rect: Rect,
    reflect: bool = False,
    height_m: float | None = None,
    view: str = "front",
) -> FloatArray:
    """Pixel positions ``(25, 2)`` (u right, v down) of the joints in the panel ``rect``.

    The mirror view of the module docstring; ``reflect`` draws the body's mirror image
    instead (its left at the right of the picture); ``view="side"`` the view from its
    right. NaN where a joint is missing.
    """
    pos = np.asarray(joints, dtype=np.float64)
    return _project_fitted(pos, fit(pos, rect, height_m, view), reflect, view)


def _project_fitted(
    pos: FloatArray, fitted: tuple[float, float, float, float], reflect: bool, view: str
) -> FloatArray:
    scale, cu, root_x, floor_v = fitted
    # From the side, forward is to the right whatever the mirror (a mirror swaps left and
    # right, which the side view does not show).
    side = picture_x_sign(reflect) if view == "front" else 1.0
    out = np.empty((JOINT_COUNT, 2))
    out[:, 0] = cu + side * (pos[:, ACROSS_AXIS[view]] - root_x) * scale
    out[:, 1] = floor_v - pos[:, 1] * scale
    return out


def line_width(rect: Rect) -> int:
    """Bone thickness for a panel: thick enough to read the colour from across a room."""
    return max(3, round(min(rect[2], rect[3]) * 0.022))


def draw_skeleton(
    surface: pygame.Surface,
    joints: npt.ArrayLike | None,
    rect: Rect,
    colours: Colour | Mapping[str, Colour],
    width: int | None = None,
    reflect: bool = False,
    thick: frozenset[str] = frozenset(),
    view: str = "front",
) -> None:
    """Draw a skeleton in ``rect``: one colour, or one colour per limb (``LIMBS`` keys).

    Limbs named in ``thick`` are drawn half again as thick (a cue beside the colour);
    missing joints and their bones are skipped. Nothing is drawn outside ``rect``.
    """
    if joints is None:
        return
    pos = np.asarray(joints, dtype=np.float64)
    fitted = fit(pos, rect, view=view)
    pts = _project_fitted(pos, fitted, reflect, view).tolist()
    w = line_width(rect) if width is None else width
    colour_of = dict.fromkeys(LIMBS, colours) if isinstance(colours, tuple) else dict(colours)
    old_clip = surface.get_clip()
    surface.set_clip(pygame.Rect(rect))
    # The torso first, the limbs over it, the thick (warning) limbs last, on top.
    order = sorted(LIMBS, key=lambda limb: (limb != "torso", limb in thick))
    for limb in order:
        colour = colour_of.get(limb, colour_of.get("torso", (255, 255, 255)))
        lw = round(w * 1.5) if limb in thick else w
        for p, c in DRAWN_BONES:
            if BONE_LIMB[(p, c)] != limb:
                continue
            (ax, ay), (bx, by) = pts[p], pts[c]
            if not (math.isfinite(ax + ay) and math.isfinite(bx + by)):
                continue
            a, b = (round(ax), round(ay)), (round(bx), round(by))
            pygame.draw.line(surface, colour, a, b, lw)
            pygame.draw.circle(surface, colour, b, lw // 2)
        if limb == "torso":
            hx, hy = pts[J.Head]
            if math.isfinite(hx + hy):
                radius = round(HEAD_RADIUS_M * fitted[0])
                pygame.draw.circle(surface, colour, (round(hx), round(hy)), radius)
    surface.set_clip(old_clip)
