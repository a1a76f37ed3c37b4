"""Pieces every screen is made of: the frame (header, body, help bar), bars, panels, charts."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from trainer.score_levels import level_of, shown_pct
from trainer.ui._pygame import pygame
from trainer.ui.snapshots import LIMB_LABELS, LIMBS, MoveResult
from trainer.ui.theme import (
    BACKGROUND,
    DIM_TEXT,
    GRID,
    PANEL,
    TEXT,
    TRACK,
    Colour,
    Theme,
    level_colour,
)

# The frame of every screen, as shares of the window height.
HEADER_FRAC = 0.10
HELP_FRAC = 0.065
MARGIN_FRAC = 0.015
CAPTION_FRAC = 0.055  # the caption strip at the top of a panel


@dataclass(frozen=True)
class Frame:
    """The three bands of a screen: header, body (between them) and the key help bar."""

    header: pygame.Rect
    body: pygame.Rect
    help: pygame.Rect
    margin: int


def frame_rects(size: tuple[int, int]) -> Frame:
    w, h = size
    m = max(2, round(MARGIN_FRAC * h))
    header_h = round(HEADER_FRAC * h)
    help_h = round(HELP_FRAC * h)
    return Frame(
        header=pygame.Rect(0, 0, w, header_h),
        body=pygame.Rect(m, header_h + m, w - 2 * m, h - header_h - help_h - 2 * m),
        help=pygame.Rect(0, h - help_h, w, help_h),
        margin=m,
    )


def move_line(move: MoveResult) -> str:
    """A move's verdict in words: ``"Front right kick: 84 % fair, right leg weakest"``."""
    level = level_of(move.overall_pct)
    text = f"{move.name[:1].upper()}{move.name[1:]}: {shown_pct(move.overall_pct, 0)} {level.word}"
    if level.key != "good" and move.weakest_limb is not None:
        text += f", {LIMB_LABELS.get(move.weakest_limb, move.weakest_limb).lower()} weakest"
    return text


def fmt_pct(pct: float | None, digits: int = 0) -> str:
    """``"87 %"``; ``"--"`` where nothing is known (the one scale's rounding, down:
    ``trainer.score_levels.shown_pct``)."""
    return shown_pct(pct, digits)


def fmt_lag(lag_ms: float) -> str:
    """``"240 ms late"`` / ``"120 ms early"`` / ``"on time"`` (within a frame at 30 fps)."""
    if not math.isfinite(lag_ms):
        return "--"
    if abs(lag_ms) < 17.0:
        return "on time"
    return f"{abs(lag_ms):.0f} ms {'late' if lag_ms > 0 else 'early'}"


def header(
    surface: pygame.Surface, theme: Theme, frame: Frame, title: str, right: str = ""
) -> None:
    """Title at the left of the header band, an optional note at its right."""
    r = frame.header
    right_w = 0
    if right:
        rect = theme.text(
            surface, right, "body", DIM_TEXT, midright=(r.right - frame.margin, r.centery)
        )
        right_w = rect.width + 2 * frame.margin
    theme.text(
        surface,
        title,
        "title",
        TEXT,
        max_width=r.width - right_w - 2 * frame.margin,
        midleft=(r.left + frame.margin, r.centery),
    )


def help_bar(
    surface: pygame.Surface, theme: Theme, rect: pygame.Rect, entries: Sequence[tuple[str, str]]
) -> None:
    """The key help: each key as a light key cap, what it does after it."""
    pygame.draw.rect(surface, PANEL, rect)
    font = "small"
    pad = theme.px(0.008)
    gap = theme.px(0.03)
    # Shrink the spacing, not the type, when the entries would not fit.
    widths = [
        theme.render(k, font, BACKGROUND).get_width()
        + theme.render(a, font, TEXT).get_width()
        + 3 * pad
        for k, a in entries
    ]
    total = sum(widths) + gap * (len(entries) - 1)
    if total > rect.width - 2 * pad and len(entries) > 1:
        gap = max(pad, (rect.width - 2 * pad - sum(widths)) // (len(entries) - 1))
        total = sum(widths) + gap * (len(entries) - 1)
    x = rect.centerx - total // 2
    cy = rect.centery
    for key, action in entries:
        key_surf = theme.render(key, font, BACKGROUND)
        cap = pygame.Rect(0, 0, key_surf.get_width() + 2 * pad, key_surf.get_height() + pad)
        cap.midleft = (x, cy)
        pygame.draw.rect(surface, TEXT, cap, border_radius=pad)
        surface.blit(key_surf, key_surf.get_rect(center=cap.center))
        action_rect = theme.text(surface, action, font, TEXT, midleft=(cap.right + pad, cy))
        x = action_rect.right + gap


def bar(surface: pygame.Surface, rect: pygame.Rect, fraction: float, colour: Colour) -> int:
    """A horizontal bar filled ``fraction`` (0..1, NaN empty); returns the filled width."""
    pygame.draw.rect(surface, TRACK, rect)
    if not math.isfinite(fraction):
        return 0
    fill = round(rect.width * min(1.0, max(0.0, fraction)))
    if fill > 0:
        pygame.draw.rect(surface, colour, (rect.left, rect.top, fill, rect.height))
    return fill


@dataclass(frozen=True)
class LimbRow:
    """One row of the per-limb bars: where the name, the bar and the number go."""

    label: pygame.Rect
    bar: pygame.Rect
    value: pygame.Rect


def limb_rows(rect: pygame.Rect, row_h: int) -> dict[str, LimbRow]:
    """Five rows in ``rect`` from its top, ``row_h`` apart, in ``LIMBS`` order."""
    out = {}
    label_w = round(rect.width * 0.38)
    value_w = round(rect.width * 0.22)
    bar_h = max(4, round(row_h * 0.45))
    for i, limb in enumerate(LIMBS):
        top = rect.top + i * row_h
        cy = top + row_h // 2
        out[limb] = LimbRow(
            label=pygame.Rect(rect.left, top, label_w, row_h),
            bar=pygame.Rect(
                rect.left + label_w, cy - bar_h // 2, rect.width - label_w - value_w, bar_h
            ),
            value=pygame.Rect(rect.right - value_w, top, value_w, row_h),
        )
    return out


def draw_limb_rows(
    surface: pygame.Surface,
    theme: Theme,
    rows: dict[str, LimbRow],
    pct: dict[str, float],
    font: str = "small",
) -> None:
    """Name, bar (in the limb's level colour) and number of each limb."""
    for limb, row in rows.items():
        value = pct.get(limb, math.nan)
        colour = level_colour(value)
        theme.text(
            surface,
            LIMB_LABELS.get(limb, limb),
            font,
            TEXT,
            max_width=row.label.width,
            midleft=row.label.midleft,
        )
        bar(surface, row.bar, value / 100.0, colour)
        theme.text(surface, fmt_pct(value), font, colour, midright=row.value.midright)


def panel_inner(rect: pygame.Rect, height: int) -> pygame.Rect:
    """The drawing area of a panel under its caption (``height``: the window's)."""
    cap_h = max(1, round(CAPTION_FRAC * height))
    return pygame.Rect(rect.left, rect.top + cap_h, rect.width, rect.height - cap_h)


def panel(
    surface: pygame.Surface,
    theme: Theme,
    rect: pygame.Rect,
    caption: str,
    caption_width: int | None = None,
) -> pygame.Rect:
    """A dark panel with a caption at its top, centred; with ``caption_width`` at its top
    left in that many pixels (room left at the right). Returns the area under the caption."""
    pygame.draw.rect(surface, PANEL, rect)
    pad = theme.px(0.01)
    if caption:
        at: dict[str, tuple[int, int]] = (
            {"midtop": (rect.centerx, rect.top + pad)}
            if caption_width is None
            else {"topleft": (rect.left + pad, rect.top + pad)}
        )
        width = rect.width - 2 * pad if caption_width is None else max(10, caption_width)
        theme.text(surface, caption, "small", DIM_TEXT, max_width=width, **at)
    return panel_inner(rect, theme.height)


def badge(
    surface: pygame.Surface,
    theme: Theme,
    text: str,
    font: str,
    filled: bool,
    **anchor: tuple[int, int] | int,
) -> pygame.Rect:
    """A word in a box: filled (white box, dark text) for a state that needs attention."""
    surf = theme.render(text, font, BACKGROUND if filled else TEXT)
    pad = theme.px(0.012)
    box = pygame.Rect(0, 0, surf.get_width() + 2 * pad, surf.get_height() + pad)
    _place(box, anchor)
    if filled:
        pygame.draw.rect(surface, TEXT, box, border_radius=pad)
    else:
        pygame.draw.rect(surface, TEXT, box, width=max(2, pad // 3), border_radius=pad)
    surface.blit(surf, surf.get_rect(center=box.center))
    return box


def _place(rect: pygame.Rect, anchor: dict[str, tuple[int, int] | int]) -> None:
    for name, value in anchor.items():
        setattr(rect, name, value)


def chart_axes(
    surface: pygame.Surface,
    theme: Theme,
    rect: pygame.Rect,
    y_min: float,
    y_max: float,
    ticks: Sequence[float],
    font: str = "small",
) -> pygame.Rect:
    """Grid lines with labels at ``ticks`` (percent); returns the plotting area."""
    label_w = theme.render("100 %", font, DIM_TEXT).get_width() + theme.px(0.01)
    plot = pygame.Rect(rect.left + label_w, rect.top, rect.width - label_w, rect.height)
    for t in ticks:
        v = value_y(plot, t, y_min, y_max)
        pygame.draw.line(surface, GRID, (plot.left, v), (plot.right, v), 1)
        theme.text(surface, f"{t:.0f} %", font, DIM_TEXT, midright=(plot.left - theme.px(0.005), v))
    return plot


def value_y(plot: pygame.Rect, value: float, y_min: float, y_max: float) -> int:
    """The pixel row of ``value`` on a plot spanning ``y_min`` (bottom) to ``y_max`` (top)."""
    frac = (value - y_min) / (y_max - y_min) if y_max > y_min else 0.5
    return round(plot.bottom - min(1.0, max(0.0, frac)) * plot.height)


BEAT_DOTS = 4  # a bar of four


def beat_dots(
    surface: pygame.Surface, theme: Theme, beat: int, **anchor: tuple[int, int] | int
) -> pygame.Rect:
    """The bar's four beats as dots, the one now (1..4; 0: none yet) lit and larger, the
    first of the bar ringed: the beat seen as well as heard (and seen when muted)."""
    r = theme.px(0.014)
    gap = r
    box = pygame.Rect(0, 0, BEAT_DOTS * 2 * r + (BEAT_DOTS - 1) * gap + 2 * r, 4 * r)
    _place(box, anchor)
    for k in range(1, BEAT_DOTS + 1):
        centre = (box.left + r + (k - 1) * (2 * r + gap) + r, box.centery)
        if k == beat:
            pygame.draw.circle(surface, TEXT, centre, round(r * 1.5))
        else:
            pygame.draw.circle(surface, TRACK, centre, r)
        if k == 1:
            pygame.draw.circle(surface, TEXT, centre, round(r * 1.5) + 2, width=2)
    return box


def tempo_text(bpm: float, muted: bool) -> str:
    """``"96 bpm"``, with ``"sound off"`` when muted; empty when the beat is not known."""
    if not math.isfinite(bpm):
        return "sound off" if muted else ""
    return f"{bpm:.0f} bpm" + (" - sound off" if muted else "")
