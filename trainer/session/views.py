"""Which view shows a part of the routine: from the front, or from the side.

A front view drops depth, so a move toward or away from the screen (a front kick, a
punch, a forward-and-back dance step) is foreshortened to a short bent line. Each part is
shown from the side where its hands and feet travel more in depth (toward the screen)
than across, measured on the expert's motion; otherwise from the front. Pure.
"""

from __future__ import annotations

import numpy as np

from capture.arrays import FloatArray
from capture.skeleton import Joint

FRONT = "front"
SIDE = "side"
VIEWS = (FRONT, SIDE)
# Whose travel decides: the limbs' ends (the wrists and ankles).
_ENDS = (Joint.WristLeft, Joint.WristRight, Joint.AnkleLeft, Joint.AnkleRight)
# The side view is chosen when depth carries more than this share of the ends' travel
# (across plus depth; the vertical is seen in both views): midway between the medians of
# the front kicks (0.65) and the side kicks (0.53) of PRECOG's odd-numbered performers;
# checked on the even-numbered ones (docs/ui.md, "The view").
SIDE_DEPTH_SHARE = 0.59


def depth_share(positions: FloatArray) -> float:
    """The share of the limbs' ends' travel that is in depth (z), against across (x):
    0 all across, 1 all toward or away from the screen; 0.5 when nothing moves."""
    ends = np.asarray(positions, dtype=np.float64)[:, list(_ENDS)]
    step = np.abs(np.diff(ends, axis=0))
    across = float(np.nansum(step[..., 0]))
    depth = float(np.nansum(step[..., 2]))
    total = across + depth
    return depth / total if total > 0.0 else 0.5


def view_for(positions: FloatArray) -> str:
    """The view that shows this motion: ``SIDE`` when it goes mostly in depth."""
    return SIDE if depth_share(positions) > SIDE_DEPTH_SHARE else FRONT
