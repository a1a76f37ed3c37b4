"""One draw function per screen, and :func:`draw`, which picks it from the snapshot's type."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from trainer.ui._pygame import pygame
from trainer.ui.keys import key_help
from trainer.ui.screens import calibration, countdown, menu, practice, progress, results, tpose
from trainer.ui.snapshots import (
    CalibrationSnapshot,
    CountdownSnapshot,
    MenuSnapshot,
    PracticeSnapshot,
    ProgressSnapshot,
    ResultsSnapshot,
    Snapshot,
    TPoseSnapshot,
)
from trainer.ui.theme import BACKGROUND, Theme, theme_for
from trainer.ui.widgets import frame_rects, help_bar

DRAWERS: dict[type, Callable[[pygame.Surface, Any, Theme], None]] = {
    MenuSnapshot: menu.draw,
    CalibrationSnapshot: calibration.draw,
    TPoseSnapshot: tpose.draw,
    CountdownSnapshot: countdown.draw,
    PracticeSnapshot: practice.draw,
    ResultsSnapshot: results.draw,
    ProgressSnapshot: progress.draw,
}


def draw(
    surface: pygame.Surface,
    snapshot: Snapshot,
    theme: Theme | None = None,
    show_help: bool = True,
) -> None:
    """Draw the whole screen of ``snapshot`` on ``surface`` (its key help at the bottom)."""
    drawer = DRAWERS.get(type(snapshot))
    if drawer is None:
        raise TypeError(f"no screen draws a {type(snapshot).__name__}")
    theme = theme if theme is not None else theme_for(surface.get_height())
    surface.fill(BACKGROUND)
    drawer(surface, snapshot, theme)
    if show_help:
        help_bar(surface, theme, frame_rects(surface.get_size()).help, key_help(snapshot))
