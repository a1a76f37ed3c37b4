"""The one import of pygame, with its start-up banner turned off (it would clutter the CLI)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import pygame

__all__ = ["dummy_driver", "pygame"]


@contextlib.contextmanager
def dummy_driver(variable: str, wanted: bool = True) -> Iterator[None]:
    """SDL's dummy driver for one start (``SDL_VIDEODRIVER``, ``SDL_AUDIODRIVER``): SDL reads
    the variable as the display or the mixer starts; it is restored after, so nothing
    started later (a subprocess, another window) inherits it by accident."""
    if not wanted:
        yield
        return
    previous = os.environ.get(variable)
    os.environ[variable] = "dummy"
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop(variable, None)
        else:
            os.environ[variable] = previous
