"""The menu: the routines (or actions) to choose from, the selected one highlighted."""

from __future__ import annotations

from trainer.ui._pygame import pygame
from trainer.ui.snapshots import MenuSnapshot
from trainer.ui.theme import BACKGROUND, DIM_TEXT, HIGHLIGHT, TEXT, Theme
from trainer.ui.widgets import frame_rects, header

ROW_FRAC = 0.085  # one menu row, as a share of the window height


def visible_range(count: int, selected: int, rows: int) -> range:
    """The items shown when only ``rows`` fit: a window that keeps ``selected`` in view."""
    if count <= rows:
        return range(count)
    first = min(max(0, selected - rows // 2), count - rows)
    return range(first, first + rows)


def draw(surface: pygame.Surface, snap: MenuSnapshot, theme: Theme) -> None:
    frame = frame_rects(surface.get_size())
    student = f"Student: {snap.student}" if snap.student else ""
    header(surface, theme, frame, snap.title, student)
    body = frame.body
    row_h = theme.px(ROW_FRAC)
    message_h = row_h if snap.message else 0
    rows = max(1, (body.height - message_h) // row_h)
    pad = theme.px(0.015)
    top = body.top
    if not snap.items:
        theme.text(surface, "Nothing to choose yet.", "large", DIM_TEXT, topleft=(body.left, top))
    for n, i in enumerate(visible_range(len(snap.items), snap.selected, rows)):
        row = pygame.Rect(body.left, top + n * row_h, body.width, row_h - pad)
        chosen = i == snap.selected
        if chosen:
            pygame.draw.rect(surface, HIGHLIGHT, row, border_radius=pad)
        colour = BACKGROUND if chosen else TEXT
        marker = ">" if chosen else " "
        theme.text(surface, marker, "large", colour, midleft=(row.left + pad, row.centery))
        theme.text(
            surface,
            snap.items[i],
            "large",
            colour,
            max_width=row.width - 6 * pad,
            midleft=(row.left + 4 * pad, row.centery),
        )
    if snap.message:
        theme.text(
            surface,
            snap.message,
            "body",
            TEXT,
            max_width=body.width,
            bottomleft=(body.left, body.bottom),
        )
