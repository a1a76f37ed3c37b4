"""Colours and type: high contrast on a dark background, sizes that scale with the window.

Colours (RGB). The three feedback levels follow the Okabe-Ito palette, chosen to stay apart
for the common colour-vision deficiencies: simulated for protanopia, deuteranopia and
tritanopia (Machado et al. 2009, full severity), every pair among good, fair, warning and
unknown stays at least 30 CIELAB units apart (the closest: yellow and vermilion for a
deuteranope, who still tells them by lightness). Red and green, the pair most often lost,
are not used. Colour is never the only cue: every limb bar carries its number, and a
warning limb is drawn thicker. Against the background good, fair and warning have a WCAG
contrast of at least 5:1 and the text 16:1; the unknown grey is meant to recede (3.5:1).
"""

from __future__ import annotations

import functools

from trainer import score_levels as levels
from trainer.ui._pygame import pygame
from trainer.ui.snapshots import Level, limb_level

Colour = tuple[int, int, int]

BACKGROUND: Colour = (14, 16, 22)
PANEL: Colour = (26, 29, 38)  # skeleton panels, chart areas
TRACK: Colour = (52, 56, 70)  # the empty part of a bar
GRID: Colour = (60, 64, 80)
TEXT: Colour = (240, 240, 240)
DIM_TEXT: Colour = (172, 176, 188)

# The level colours are the one scale's (trainer/score_levels.py): Okabe-Ito sky blue,
# yellow and vermilion (a little brighter for the dark ground), and a receding grey.
GOOD: Colour = levels.GOOD.screen_rgb
FAIR: Colour = levels.FAIR.screen_rgb
WARNING: Colour = levels.WORK.screen_rgb
UNKNOWN: Colour = levels.UNKNOWN.screen_rgb  # no comparison: a grey darker than the expert
EXPERT: Colour = (175, 175, 185)  # the expert: neutral, never a level colour
HIGHLIGHT: Colour = GOOD  # the selected menu item
BANNER: Colour = WARNING  # the missing-sensor banner, with BACKGROUND text

LEVEL_COLOURS: dict[Level, Colour] = {
    "good": GOOD,
    "fair": FAIR,
    "warning": WARNING,
    "unknown": UNKNOWN,
}


def level_colour(pct: float | None) -> Colour:
    """The colour of a similarity percentage's level."""
    return LEVEL_COLOURS[limb_level(pct)]


# Type sizes as fractions of the window height. The smallest, for labels, has a cap
# height of 24 px at 1080 px (pygame's default font: capitals are 0.49 of the size), about
# 1.3 cm on a 55-inch screen, which reads from 3 m (the common rule: a letter 1/200 to
# 1/250 of the distance); at 720 px the labels are 34 px and the body text 37 px.
FONT_FRACTIONS: dict[str, float] = {
    "giant": 0.42,  # the countdown
    "huge": 0.16,  # the similarity number
    "title": 0.085,
    "large": 0.062,
    "body": 0.052,
    "small": 0.047,
}
MIN_FONT_PX = 12
TEXT_CACHE_SIZE = 512  # rendered strings kept; a practice frame renders about 20


class Theme:
    """Fonts for one window height, and a cache of rendered strings.

    pygame's default font (``Font(None, size)``) ships with pygame, so no font files are
    needed. Rendering text is the dearest part of a frame; most strings repeat from frame
    to frame, so rendered surfaces are kept.
    """

    def __init__(self, height: int) -> None:
        if not pygame.font.get_init():
            pygame.font.init()
        self.height = int(height)
        self.sizes = {
            name: max(MIN_FONT_PX, round(frac * self.height))
            for name, frac in FONT_FRACTIONS.items()
        }
        self._fonts: dict[int, pygame.font.Font] = {}
        self._texts: dict[tuple[str, int, Colour, int | None], pygame.Surface] = {}
        self._wrapped: dict[tuple[str, int, int], tuple[str, ...]] = {}

    def px(self, fraction: float) -> int:
        """A length as a fraction of the window height, in pixels (at least 1)."""
        return max(1, round(fraction * self.height))

    def font(self, size: str) -> pygame.font.Font:
        px = self.sizes[size]
        font = self._fonts.get(px)
        if font is None:
            font = pygame.font.Font(None, px)
            self._fonts[px] = font
        return font

    def render(
        self, text: str, size: str, colour: Colour, max_width: int | None = None
    ) -> pygame.Surface:
        """``text`` rendered (anti-aliased), cut with "..." to fit ``max_width`` pixels."""
        key = (text, self.sizes[size], colour, max_width)
        surf = self._texts.get(key)
        if surf is None:
            font = self.font(size)
            if max_width is not None and font.size(text)[0] > max_width:
                text = _fit(font, text, max_width)
            surf = font.render(text, True, colour)
            if len(self._texts) >= TEXT_CACHE_SIZE:
                # Drop the oldest (dicts keep insertion order): the numbers of a few
                # seconds ago, never the labels drawn every frame, which are re-inserted.
                del self._texts[next(iter(self._texts))]
            self._texts[key] = surf
        else:
            # Move to the back, so what is drawn every frame is never the oldest.
            del self._texts[key]
            self._texts[key] = surf
        return surf

    def wrap(self, text: str, size: str, max_width: int) -> tuple[str, ...]:
        """``text`` broken into lines of at most ``max_width`` pixels (at word breaks)."""
        key = (text, self.sizes[size], max_width)
        lines = self._wrapped.get(key)
        if lines is None:
            font = self.font(size)
            out: list[str] = []
            for paragraph in text.splitlines() or [""]:
                line = ""
                for word in paragraph.split():
                    trial = f"{line} {word}" if line else word
                    if line and font.size(trial)[0] > max_width:
                        out.append(line)
                        line = word
                    else:
                        line = trial
                out.append(line)
            lines = tuple(out)
            if len(self._wrapped) >= TEXT_CACHE_SIZE:
                self._wrapped.clear()
            self._wrapped[key] = lines
        return lines

    def text(
        self,
        surface: pygame.Surface,
        text: str,
        size: str,
        colour: Colour,
        max_width: int | None = None,
        **anchor: tuple[int, int] | int,
    ) -> pygame.Rect:
        """Draw ``text`` placed by a ``pygame.Rect`` anchor (``topleft=(x, y)``, ...)."""
        surf = self.render(text, size, colour, max_width)
        rect = surf.get_rect(**anchor)
        surface.blit(surf, rect)
        return rect


def _fit(font: pygame.font.Font, text: str, max_width: int) -> str:
    """The longest prefix of ``text`` that fits with "..." after it."""
    lo, hi = 0, len(text)
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if font.size(text[:mid].rstrip() + "...")[0] <= max_width:
            lo = mid
        else:
            hi = mid - 1
    return text[:lo].rstrip() + "..."


@functools.lru_cache(maxsize=8)
def _cached_theme(height: int) -> Theme:
    return Theme(height)


def theme_for(height: int) -> Theme:
    """The shared theme of a window height (fonts and text cache are built once).

    Fonts die with ``pygame.font.quit()``; the cache is dropped when that happened.
    """
    if not pygame.font.get_init():
        _cached_theme.cache_clear()
    return _cached_theme(int(height))
