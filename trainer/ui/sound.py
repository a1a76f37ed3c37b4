"""The session's sounds: the beat's clicks and the routine's music, through pygame.mixer.

A click is a short tone made once as a buffer (a higher one on the first beat of a bar);
playing one hands it to SDL's mixer, which mixes on its own audio thread, so the live loop
never waits on sound (about 10 us a cue, measured in ``dojo bench live``). Music streams
from its file on that thread too. Headless (tests, ``--headless``), or where this
computer has no audio device, the mixer runs on SDL's dummy audio driver: every cue is
taken and nothing is heard. Where even that cannot start, the session runs silent, with
a note.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from trainer.ui._pygame import dummy_driver, pygame
from trainer.ui.snapshots import Cue

SAMPLE_RATE = 44100
# A small buffer: a click is heard about 12 ms after it is handed over.
BUFFER_SAMPLES = 512
CLICK_S = 0.05
CLICK_HZ = 1000.0
ACCENT_HZ = 1600.0  # the first beat of a bar: higher, as a metronome's bell
CLICK_LEVEL = 0.5  # of full scale
MUSIC_LEVEL = 0.8


def audio_missing() -> str | None:
    """Why no audio device can open here (None when one might), checked before SDL
    tries, so that a machine without sound gets one note rather than ALSA's errors."""
    if not sys.platform.startswith("linux"):
        return None
    if os.environ.get("SDL_AUDIODRIVER", "") == "dummy":
        return "SDL_AUDIODRIVER is dummy"
    runtime = Path(os.environ.get("XDG_RUNTIME_DIR", "/nonexistent"))
    servers = (runtime / "pulse" / "native", runtime / "pipewire-0")
    if os.environ.get("PULSE_SERVER") or any(p.exists() for p in servers):
        return None
    if Path("/dev/snd").is_dir():
        return None
    return "no sound card (/dev/snd) and no sound server"


def click_samples(frequency_hz: float, seconds: float = CLICK_S) -> np.ndarray:
    """A click: a tone that decays fast (int16, stereo), with no step at either end."""
    n = round(seconds * SAMPLE_RATE)
    t = np.arange(n) / SAMPLE_RATE
    envelope = np.exp(-t / (seconds / 5.0)) * np.minimum(1.0, t / 0.002)
    wave = CLICK_LEVEL * 32767.0 * envelope * np.sin(2.0 * math.pi * frequency_hz * t)
    mono = wave.astype(np.int16)
    return np.ascontiguousarray(np.stack([mono, mono], axis=1))


class SoundOut:
    """Plays cues. ``note`` says why nothing is heard (None when a device plays them)."""

    def __init__(self, headless: bool) -> None:
        self.note: str | None = None
        self.played = 0  # cues handed to the mixer (what a test counts)
        self._ok = False
        self._muted: bool | None = None
        reason = "headless" if headless else audio_missing()
        try:
            self._start(dummy=reason is not None)
            self._ok = True
        except pygame.error as exc:
            reason = f"the mixer could not start ({exc})"
        if reason is not None:
            self.note = f"no sound ({reason})"
            if not headless:
                print(f"dojo: note: {self.note}; the beat is shown only", file=sys.stderr)
        if self._ok:
            self._click = pygame.sndarray.make_sound(click_samples(CLICK_HZ))
            self._accent = pygame.sndarray.make_sound(click_samples(ACCENT_HZ))

    def _start(self, dummy: bool) -> None:
        if pygame.mixer.get_init():
            return
        with dummy_driver("SDL_AUDIODRIVER", dummy):
            pygame.mixer.init(SAMPLE_RATE, -16, 2, BUFFER_SAMPLES)

    @property
    def working(self) -> bool:
        return self._ok

    def play(self, cues: Iterable[Cue], muted: bool) -> None:
        """Hand each cue to the mixer (clicks are skipped when ``muted``; the music keeps
        its place, silent)."""
        if not self._ok:
            return
        for cue in cues:
            self._play(cue, muted)
            self.played += 1
        if muted != self._muted:
            self._muted = muted
            pygame.mixer.music.set_volume(0.0 if muted else MUSIC_LEVEL)

    def _play(self, cue: Cue, muted: bool) -> None:
        music = pygame.mixer.music
        if cue.kind == "click":
            if not muted:
                (self._accent if cue.accent else self._click).play()
        elif cue.kind == "music_start":
            try:
                music.load(cue.path)
                music.play(start=max(0.0, cue.position_s))
            except pygame.error as exc:
                # The file was checked with the routine; one that will not play costs the
                # music, never the session.
                print(f"dojo: note: {cue.path}: the music cannot play ({exc})", file=sys.stderr)
        elif cue.kind == "music_pause":
            music.pause()
        elif cue.kind == "music_resume":
            music.unpause()
        elif cue.kind == "music_stop":
            music.stop()
        else:
            raise ValueError(f"unknown sound cue {cue.kind!r}")

    def close(self) -> None:
        if self._ok and pygame.mixer.get_init():
            pygame.mixer.music.stop()
            pygame.mixer.quit()
        self._ok = False
