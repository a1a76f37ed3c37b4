"""The window, headless: keys and window events become commands, frames save as PNG."""

from __future__ import annotations

import os
import stat
import struct
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from capture.poses import standing_pose, t_pose_joints
from trainer.ui import theme
from trainer.ui._pygame import pygame
from trainer.ui.bench import sample_practice, time_practice_draw
from trainer.ui.snapshots import LIMBS, Command, MenuSnapshot, PracticeSnapshot
from trainer.ui.window import Window


@pytest.fixture(scope="module")
def window() -> Iterator[Window]:
    w = Window((960, 540), headless=True)
    yield w
    w.close()


def _key(key: int) -> pygame.event.Event:
    return pygame.event.Event(pygame.KEYDOWN, key=key, mod=0, unicode="", scancode=0)


def test_headless_window_uses_the_dummy_driver(window: Window) -> None:
    assert window.headless
    assert pygame.display.get_driver() == "dummy"
    assert window.size == (960, 540)
    assert window.surface.get_size() == (960, 540)


def test_keys_and_close_become_commands(window: Window) -> None:
    window.commands()  # drop whatever the display start queued
    keys = [
        (pygame.K_SPACE, Command.PAUSE),
        (pygame.K_m, Command.MIRROR),
        (pygame.K_s, Command.SLOW),
        (pygame.K_r, Command.RESTART),
        (pygame.K_UP, Command.UP),
        (pygame.K_DOWN, Command.DOWN),
        (pygame.K_RETURN, Command.CONFIRM),
        (pygame.K_KP_ENTER, Command.CONFIRM),
        (pygame.K_x, None),  # unbound: ignored
        (pygame.K_q, Command.QUIT),
        (pygame.K_ESCAPE, Command.QUIT),
    ]
    for key, _ in keys:
        pygame.event.post(_key(key))
    pygame.event.post(pygame.event.Event(pygame.QUIT))
    expected = [c for _, c in keys if c is not None] + [Command.QUIT]
    assert window.commands() == expected
    assert window.commands() == []  # each event is reported once


def test_save_png_writes_the_frame(window: Window, tmp_path: Path) -> None:
    snap = sample_practice(10)
    window.draw(snap)
    out = window.save_png(tmp_path / "frames" / "practice.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", out.read_bytes()[16:24])  # the IHDR chunk
    assert (width, height) == (960, 540)
    loaded = pygame.image.load(str(out))
    assert loaded.get_size() == (960, 540)
    drawn = pygame.surfarray.array3d(window.surface)
    assert (pygame.surfarray.array3d(loaded) == drawn).all()


def test_saved_screens_are_owner_only_from_the_first_byte(
    window: Window, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A screen shows a student's name and scores. Under a umask that keeps nothing back
    # and with no chmod afterwards, the folder made for it and the file are still closed.
    monkeypatch.setattr(os, "chmod", lambda *a, **k: None)
    old = os.umask(0)
    try:
        window.draw(sample_practice(10))
        out = window.save_png(tmp_path / "frames" / "practice.png")
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o600
    assert stat.S_IMODE(out.parent.stat().st_mode) == 0o700
    assert [p.name for p in out.parent.iterdir()] == ["practice.png"]  # no temporary left


def test_save_png_refuses_other_formats(window: Window, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"frame\.jpg.*\.png"):
        window.save_png(tmp_path / "frame.jpg")


def test_drawn_frames_differ_by_screen(window: Window) -> None:
    window.draw(MenuSnapshot("Choose a routine", ("Taegeuk", "Salsa"), 1, "Mina"))
    menu = pygame.surfarray.array3d(window.surface)
    practice = PracticeSnapshot(
        "Taegeuk",
        1.0,
        10.0,
        standing_pose(),
        t_pose_joints(),
        dict.fromkeys(LIMBS, 40.0),
        40.0,
        0.0,
        False,
        False,
        1.0,
    )
    window.draw(practice)
    drawn = pygame.surfarray.array3d(window.surface)
    assert (menu != drawn).any()
    assert (drawn.reshape(-1, 3) == np.array(theme.WARNING)).all(axis=1).any()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="X11/Wayland variables")
def test_no_display_falls_back_to_headless(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    for name in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(name, raising=False)
    w = Window((640, 360), headless=False)
    try:
        assert w.headless
        assert w.note is not None and "DISPLAY" in w.note
        assert "running headless" in capsys.readouterr().err
        w.draw(MenuSnapshot("Menu", ("a",), 0, "Mina"))
    finally:
        w.close()


def test_too_small_a_window_is_refused() -> None:
    with pytest.raises(ValueError, match="at least 160x120"):
        Window((100, 80), headless=True)


def test_bench_returns_one_time_per_frame() -> None:
    times = time_practice_draw(2, size=(640, 360))
    assert len(times) == 2 and all(t > 0.0 for t in times)


def test_a_resized_window_draws_at_its_new_size_and_f11_toggles_fullscreen() -> None:
    w = Window((960, 540), headless=True)
    try:
        w.commands()
        pygame.event.post(pygame.event.Event(pygame.VIDEORESIZE, w=1920, h=1080, size=(1920, 1080)))
        assert w.commands() == []  # the window's own business, not a screen's command
        assert w.size == (1920, 1080)
        w.draw(sample_practice(0))
        pixels = pygame.surfarray.array3d(w.surface)
        assert pixels.shape[:2] == (1920, 1080) and pixels[1800:, 1000:].any()  # drawn to the edge
        pygame.event.post(_key(pygame.K_F11))
        w.commands()
        assert w.fullscreen
        pygame.event.post(_key(pygame.K_f))
        w.commands()
        assert not w.fullscreen
    finally:
        w.close()
