"""One scale everywhere: a score's level, its word and colour, how it is shown, and which
way a body is drawn.

The window, the results and progress screens, the session report, the progress pages and
the dashboard all read this module, so one session's figures read alike wherever they
appear (``tests/test_score_levels.py`` renders each and compares).

The levels are set on the student's scale (``scoring.scale``, docs/scoring.md): a score is
the chance, in percent, that a move at that distance is the right one, so **good** (90 and
above) is nine to one right, **fair** (50 to 90) more likely right than wrong, and below
50 the move (or the limb) was more likely wrong: **work on it**.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

LevelKey = Literal["good", "fair", "warning", "unknown"]


@dataclass(frozen=True)
class Level:
    """One level: its key (the snapshots' and the pages' class name), the word a student
    reads, where it starts, and its colour on the window's dark ground and on a white page
    (one hue each: the page's is darker, for contrast on white)."""

    key: LevelKey
    word: str
    min_pct: float
    screen_rgb: tuple[int, int, int]
    page_hex: str


# Okabe-Ito hues, kept apart for the common colour-vision deficiencies (trainer/ui/theme.py
# says how they were checked); the page shades keep the hue at a WCAG contrast of at least
# 4.5:1 on white.
GOOD = Level("good", "good", 90.0, (86, 180, 233), "#0067a3")
FAIR = Level("fair", "fair", 50.0, (240, 228, 66), "#7a6a00")
WORK = Level("warning", "work on it", 0.0, (235, 85, 25), "#b84200")
UNKNOWN = Level("unknown", "not measured", math.nan, (105, 105, 112), "#5f6368")
LEVELS: tuple[Level, ...] = (GOOD, FAIR, WORK)  # highest first


def level_of(pct: float | None) -> Level:
    """The level of a score (``UNKNOWN`` for None or NaN)."""
    if pct is None or not math.isfinite(pct):
        return UNKNOWN
    for level in LEVELS:
        if pct >= level.min_pct:
            return level
    return WORK


def shown_pct(pct: float | None, digits: int = 1) -> str:
    """A score as every screen and page prints it: ``"87.3 %"`` (``"--"`` where unknown).

    Rounded down, so a number never reads as a level its colour does not show (89.96 is
    fair, and reads 89.9, not 90.0).
    """
    if pct is None or not math.isfinite(pct):
        return "--"
    scale = 10**digits
    return f"{math.floor(pct * scale + 1e-9) / scale:.{digits}f} %"


# Which way a body is drawn, on the screen and in the report's pictures: as the student
# sees themself in a studio mirror (the performer's left, +x in the world, on the left of
# the picture), so copying the expert's picture moves the same limbs as the expert. In
# mirror mode the expert is drawn reflected, in both.
def picture_x_sign(reflect: bool = False) -> float:
    """The factor from a world x (about the body's centre) to a picture's rightward x."""
    return 1.0 if reflect else -1.0
