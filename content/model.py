"""Routines and programs as frozen dataclasses, with the limits their fields must meet.

A routine is an ordered list of clip segments a student practises; a program spreads
routines over the days of a week. Clips are referred to by stable names that the clip
library resolves; nothing here knows where clips are stored.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

STYLES = ("dance", "taekwondo")
LEVELS = ("beginner", "intermediate", "advanced")

# Slow practice plays the expert at a fraction of full speed. Below half speed a kick or a
# step no longer looks like itself (the balance and the swing change), and faster than the
# expert is not practice; so 0.5..1.0.
TEMPO_MIN = 0.5
TEMPO_MAX = 1.0

# Typo guards, not training advice: a segment of even a one-second kick repeated 100 times
# is a long session already, and the paper's study ran five to ten sessions a day, so twice
# that is the most a plan may ask for.
MAX_REPETITIONS = 100
MAX_SESSIONS_PER_DAY = 20
DAYS_PER_WEEK = 7

# Names of routines, programs and clips: lower-case words of letters and digits joined by
# single hyphens ("precog-front-kick-p3"), so they are safe in file names, URLs and shells.
NAME_PATTERN = re.compile(r"^[a-z0-9]+(?:-[a-z0-9]+)*$")
MAX_NAME_LENGTH = 64
# A move's name is shown on screen as the move ends: a few words.
MAX_MOVE_NAME_LENGTH = 48

# The beat a routine may state (beats per minute of its clips at full speed): slow
# poomsae counts to brisk dance.
BPM_MIN = 30.0
BPM_MAX = 300.0
# Music an instructor attaches to a routine: what the sound output plays.
MUSIC_SUFFIXES = (".ogg", ".wav", ".mp3", ".flac")

# Segment times are written to the millisecond; a segment ending within half a millisecond
# past a clip's end is taken to end at the clip's end.
TIME_TOLERANCE_S = 0.0005


@dataclass(frozen=True)
class Segment:
    """A stretch ``[start_s, end_s)`` of a clip, in seconds from the clip's start."""

    clip: str
    start_s: float
    end_s: float
    repetitions: int = 1
    tempo: float = 1.0  # playback speed factor, TEMPO_MIN..TEMPO_MAX
    mirror: bool = False  # left and right swapped (practise the other side)
    # The move each repetition is, for its own verdict ("front kick, right leg"); empty:
    # the clip's own labels say, if it has any.
    move: str = ""

    @property
    def length_s(self) -> float:
        """Seconds of the clip the segment covers, at full speed, once."""
        return self.end_s - self.start_s

    @property
    def practice_s(self) -> float:
        """Seconds the segment takes to practise: every repetition at its tempo."""
        return self.length_s * self.repetitions / self.tempo


@dataclass(frozen=True)
class Routine:
    id: str
    title: str
    style: str
    level: str
    segments: tuple[Segment, ...]
    description: str = ""
    source: str = field(default="", compare=False)  # the file it was read from, if any
    # The beat of the clips at full speed (beats per minute); None: found from the motion.
    bpm: float | None = None
    # A local audio file played in time with the routine (relative to the routine file's
    # folder), and the second of it that plays as the routine starts.
    music: str = ""
    music_offset_s: float = 0.0

    def music_path(self) -> Path | None:
        """The music file, relative paths taken from the routine file's folder."""
        if not self.music:
            return None
        path = Path(self.music).expanduser()
        if not path.is_absolute() and self.source:
            path = Path(self.source).parent / path
        return path

    @property
    def duration_s(self) -> float:
        """Total practice time: every segment, every repetition, at its tempo."""
        return sum(s.practice_s for s in self.segments)

    @property
    def clip_names(self) -> tuple[str, ...]:
        """The clips the routine uses, each once, in order of first use."""
        return tuple(dict.fromkeys(s.clip for s in self.segments))


@dataclass(frozen=True)
class ProgramDay:
    """One day of a program: ``sessions`` sessions, each working through ``routines``."""

    day: int  # 1..7
    sessions: int
    routines: tuple[str, ...]


@dataclass(frozen=True)
class Program:
    id: str
    title: str
    style: str
    level: str
    days: tuple[ProgramDay, ...]
    description: str = ""
    source: str = field(default="", compare=False)

    @property
    def total_sessions(self) -> int:
        return sum(d.sessions for d in self.days)

    @property
    def routine_ids(self) -> tuple[str, ...]:
        """The routines the program uses, each once, in order of first use."""
        return tuple(dict.fromkeys(r for d in self.days for r in d.routines))
