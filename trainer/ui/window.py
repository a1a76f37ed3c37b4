"""The window: shows a snapshot, turns keys into commands, saves frames as PNG.

Headless (``headless=True``, or no display to open) it draws into SDL's dummy video driver:
nothing appears, everything is drawn the same, and frames can be saved. The engine calls
``commands()`` once a frame: it also keeps a real window responsive.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from capture.atomic import write_atomically
from expert_db.private_paths import make_private_folder
from trainer.errors import UserError
from trainer.ui import screens
from trainer.ui._pygame import dummy_driver, pygame
from trainer.ui.snapshots import Command, Cue, Snapshot
from trainer.ui.sound import SoundOut
from trainer.ui.theme import Theme

CAPTION = "Dojo studio"
# Keys that switch fullscreen on and off (the window's own: not a command of the screens).
FULLSCREEN_KEYS = frozenset({pygame.K_F11, pygame.K_f})
WINDOWED_SIZE = (1280, 720)  # the window's size when fullscreen is switched off

# Physical keys -> commands (the labels shown for them are in trainer.ui.keys).
KEY_BINDINGS: dict[int, Command] = {
    pygame.K_SPACE: Command.PAUSE,
    pygame.K_m: Command.MIRROR,
    pygame.K_s: Command.SLOW,
    pygame.K_r: Command.RESTART,
    pygame.K_q: Command.QUIT,
    pygame.K_ESCAPE: Command.QUIT,
    pygame.K_n: Command.MUTE,
    pygame.K_v: Command.VIEW,
    pygame.K_UP: Command.UP,
    pygame.K_DOWN: Command.DOWN,
    pygame.K_RETURN: Command.CONFIRM,
    pygame.K_KP_ENTER: Command.CONFIRM,
}


def display_missing() -> str | None:
    """Why no real window can open here (None when one might), checked before SDL tries."""
    if sys.platform.startswith(("win", "darwin")):
        return None
    if os.environ.get("SDL_VIDEODRIVER", "") == "dummy":
        return "SDL_VIDEODRIVER is dummy"
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "neither DISPLAY nor WAYLAND_DISPLAY is set"
    return None


class Window:
    """The program's one window (pygame has one display per process).

    ``note`` says why a window asked to be shown runs headless instead (None otherwise);
    the same note is written once to stderr.
    """

    def __init__(
        self, size: tuple[int, int] = (1280, 720), headless: bool = False, fullscreen: bool = False
    ) -> None:
        width, height = (int(size[0]), int(size[1]))
        self._fullscreen = fullscreen
        if width < 160 or height < 120:
            raise ValueError(f"window size must be at least 160x120, got {width}x{height}")
        self.note: str | None = None
        if not headless:
            reason = display_missing()
            if reason is None:
                try:
                    self._open((width, height), dummy=False)
                except pygame.error as exc:
                    reason = f"the display could not be opened ({exc})"
            if reason is not None:
                self.note = f"no display ({reason}); running headless"
                print(f"dojo: note: {self.note}", file=sys.stderr)
                headless = True
        if headless:
            self._open((width, height), dummy=True)
        self._headless = headless
        self._theme = Theme(height)
        self._closed = False
        self.sound = SoundOut(headless)

    def _open(self, size: tuple[int, int], dummy: bool) -> None:
        if dummy and pygame.display.get_init() and pygame.display.get_driver() != "dummy":
            pygame.display.quit()
        with dummy_driver("SDL_VIDEODRIVER", dummy):
            pygame.display.init()
        if not pygame.font.get_init():
            pygame.font.init()
        # A real window can be resized (the screens scale with it) and made fullscreen
        # (F11 or F, or fullscreen=True: the whole display).
        flags = 0 if dummy else pygame.RESIZABLE | (pygame.FULLSCREEN if self._fullscreen else 0)
        self._surface = pygame.display.set_mode(
            (0, 0) if flags & pygame.FULLSCREEN else size, flags
        )
        pygame.display.set_caption(CAPTION)

    @property
    def headless(self) -> bool:
        return self._headless

    @property
    def size(self) -> tuple[int, int]:
        return self._surface.get_size()

    @property
    def surface(self) -> pygame.Surface:
        """What is on screen now (read it, do not draw on it behind ``draw``'s back)."""
        return self._surface

    def draw(self, snapshot: Snapshot) -> None:
        """Draw the screen of ``snapshot`` and show it."""
        screens.draw(self._surface, snapshot, self._theme)
        if not self._headless:
            pygame.display.flip()

    def play(self, cues: list[Cue], muted: bool) -> None:
        """Play the session's sounds (never waits: the mixer has its own thread)."""
        self.sound.play(cues, muted)

    def commands(self) -> list[Command]:
        """The commands given since the last call, in order (closing the window is QUIT)."""
        out: list[Command] = []
        for event in pygame.event.get():
            if event.type == pygame.QUIT:
                out.append(Command.QUIT)
            elif event.type == pygame.VIDEORESIZE:
                self._resized((int(event.w), int(event.h)))
            elif event.type == pygame.KEYDOWN and event.key in FULLSCREEN_KEYS:
                self.toggle_fullscreen()
            elif event.type == pygame.KEYDOWN:
                command = KEY_BINDINGS.get(event.key)
                if command is not None:
                    out.append(command)
        return out

    @property
    def fullscreen(self) -> bool:
        return self._fullscreen

    def toggle_fullscreen(self) -> None:
        """Fullscreen on or off (a headless window only notes it: it has no screen)."""
        self._fullscreen = not self._fullscreen
        if self._headless:
            return
        flags = pygame.RESIZABLE | (pygame.FULLSCREEN if self._fullscreen else 0)
        size = (0, 0) if self._fullscreen else WINDOWED_SIZE
        self._surface = pygame.display.set_mode(size, flags)
        self._theme = Theme(self._surface.get_height())

    def _resized(self, size: tuple[int, int]) -> None:
        """The window was resized: draw at the new size, type scaled to its height."""
        width, height = max(160, size[0]), max(120, size[1])
        surface = pygame.display.get_surface()
        if surface is None or surface.get_size() != (width, height):
            surface = pygame.display.set_mode(
                (width, height), 0 if self._headless else pygame.RESIZABLE
            )
        self._surface = surface
        self._theme = Theme(height)

    def save_png(self, path: str | Path) -> Path:
        """Write what is on screen to ``path`` (a ``.png``). A screen shows a student's name
        and scores: the file is owner-only from its first byte, and a folder made for it
        is too (0700), as the reports are."""
        out = Path(path)
        if out.suffix.lower() != ".png":
            raise ValueError(f"{out}: a frame is saved as PNG; give a path ending in .png")
        try:
            make_private_folder(out.parent)
        except (FileExistsError, NotADirectoryError) as exc:
            raise UserError(f"{out.parent}: cannot save screens there: {exc}") from exc
        write_atomically(out, lambda f: pygame.image.save(self._surface, f, out.name))
        return out

    def close(self) -> None:
        """Close the window (the display stops; fonts stay for the next window)."""
        if not self._closed:
            self.sound.close()
            pygame.display.quit()
            self._closed = True

    def __enter__(self) -> Window:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
