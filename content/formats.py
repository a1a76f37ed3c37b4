"""Routines and programs to and from TOML.

A routine file::

    id = "tkd-front-kick"
    title = "Front kick"
    style = "taekwondo"          # dance | taekwondo
    level = "beginner"           # beginner | intermediate | advanced
    description = "..."
    bpm = 96                     # optional: the beat of the clips at full speed (30..300);
                                 # default: found from the motion
    music = "music/basic.ogg"    # optional: played in time (relative to this file; .ogg,
                                 # .wav, .mp3 or .flac)
    music_offset_s = 1.5         # optional: the second of the music at the routine's start

    [[segment]]                  # one per segment, in practice order
    clip = "precog-front-kick-p3"
    start_s = 0.0                # seconds from the clip's start
    end_s = 1.566
    repetitions = 3              # default 1
    tempo = 0.5                  # 0.5..1.0, default 1.0
    mirror = false               # default false
    move = "front kick, right"   # optional: each repetition is one move of this name,
                                 # with a verdict of its own (default: the clip's labels)

A program file has the same five top-level fields, then one ``[[day]]`` table per day with
``day`` (1..7, increasing), ``sessions`` (how many a day) and ``routines`` (routine ids, in
the order each session works through them).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from content.errors import ContentError
from content.fields import NAME_RULE, Table, check_name, parse_toml, read_toml, shown
from content.model import (
    BPM_MAX,
    BPM_MIN,
    DAYS_PER_WEEK,
    LEVELS,
    MAX_MOVE_NAME_LENGTH,
    MAX_REPETITIONS,
    MAX_SESSIONS_PER_DAY,
    MUSIC_SUFFIXES,
    STYLES,
    TEMPO_MAX,
    TEMPO_MIN,
    Program,
    ProgramDay,
    Routine,
    Segment,
)
from content.toml_text import Value, toml_document

_HEADER_FIELDS = ("id", "title", "style", "level", "description")
_ROUTINE_FIELDS = ("bpm", "music", "music_offset_s")
_SEGMENT_FIELDS = ("clip", "start_s", "end_s", "repetitions", "tempo", "mirror", "move")
_DAY_FIELDS = ("day", "sessions", "routines")


def _header(t: Table, what: str) -> dict[str, str]:
    return {
        "id": t.name("id", f"a {what} id"),
        "title": t.string("title"),
        "style": t.choice("style", STYLES),
        "level": t.choice("level", LEVELS),
        "description": t.string("description", default="", nonempty=False),
    }


def routine_from_data(data: dict[str, Any], source: str) -> Routine:
    """Validate parsed TOML as a routine; a ContentError names ``source`` and the field."""
    top = Table(source, "", data, (*_HEADER_FIELDS, *_ROUTINE_FIELDS, "segment"), "a routine")
    header = _header(top, "routine")
    raw = top.tables("segment", "the clip segments, in practice order")
    segments = tuple(_segment(source, i, entry) for i, entry in enumerate(raw))
    bpm = top.number("bpm", low=BPM_MIN, high=BPM_MAX) if "bpm" in data else None
    music = top.string("music", default="", nonempty=False).strip()
    if music and not music.lower().endswith(MUSIC_SUFFIXES):
        raise top.fail(
            "music", f"expected an audio file ({', '.join(MUSIC_SUFFIXES)}), got {shown(music)}"
        )
    return Routine(
        segments=segments,
        source=source,
        bpm=bpm,
        music=music,
        music_offset_s=top.number("music_offset_s", default=0.0),
        **header,
    )


def _segment(source: str, index: int, data: object) -> Segment:
    t = Table(source, f"segment[{index}]", data, _SEGMENT_FIELDS, "a clip segment")
    clip = t.name("clip", "a clip name")
    start_s = t.number("start_s", low=0.0)
    end_s = t.number("end_s", low=0.0)
    if end_s <= start_s:
        raise t.fail("end_s", f"expected a time after start_s ({start_s} s), got {end_s}")
    return Segment(
        clip=clip,
        start_s=start_s,
        end_s=end_s,
        repetitions=t.integer("repetitions", low=1, high=MAX_REPETITIONS, default=1),
        tempo=t.number("tempo", low=TEMPO_MIN, high=TEMPO_MAX, default=1.0),
        mirror=t.boolean("mirror", default=False),
        move=_move_name(t),
    )


def _move_name(t: Table) -> str:
    """The optional ``move``: a short printable name, or empty."""
    name = t.string("move", default="", nonempty=False).strip()
    if len(name) > MAX_MOVE_NAME_LENGTH:
        raise t.fail("move", f"expected at most {MAX_MOVE_NAME_LENGTH} characters, got {len(name)}")
    if any(not ch.isprintable() for ch in name):
        raise t.fail("move", f"expected printable text, got {shown(name)}")
    return name


def program_from_data(data: dict[str, Any], source: str) -> Program:
    """Validate parsed TOML as a program; a ContentError names ``source`` and the field."""
    top = Table(source, "", data, (*_HEADER_FIELDS, "day"), "a program")
    header = _header(top, "program")
    raw = top.tables("day", "the days of the week, each with its sessions")
    days: list[ProgramDay] = []
    for i, entry in enumerate(raw):
        day = _day(source, i, entry)
        if days and day.day <= days[-1].day:
            raise ContentError(
                source,
                f"day[{i}].day",
                f"expected a day after day {days[-1].day} (days in increasing order, "
                f"each once), got {day.day}",
            )
        days.append(day)
    return Program(days=tuple(days), source=source, **header)


def _day(source: str, index: int, data: object) -> ProgramDay:
    t = Table(source, f"day[{index}]", data, _DAY_FIELDS, "a day of the program")
    day = t.integer("day", low=1, high=DAYS_PER_WEEK)
    sessions = t.integer("sessions", low=1, high=MAX_SESSIONS_PER_DAY)
    raw = t.data.get("routines")
    expected = "a non-empty array of routine ids"
    if not isinstance(raw, list) or not raw:
        raise t.fail("routines", f"expected {expected}, got {shown(raw) if raw else 'nothing'}")
    routines: list[str] = []
    for k, r in enumerate(raw):
        where = f"day[{index}].routines[{k}]"

        def fail(problem: str, where: str = where) -> ContentError:
            return ContentError(source, where, problem)

        routines.append(check_name(r, fail, f"a routine id such as 'tkd-front-kick' ({NAME_RULE})"))
    return ProgramDay(day=day, sessions=sessions, routines=tuple(routines))


def parse_routine(text: str, source: str = "<text>") -> Routine:
    return routine_from_data(parse_toml(text, source), source)


def parse_program(text: str, source: str = "<text>") -> Program:
    return program_from_data(parse_toml(text, source), source)


def load_routine(path: str | Path, source: str | None = None) -> Routine:
    """Read and validate one routine file; errors name ``source`` (default: the path)."""
    data, name = read_toml(path, source)
    return routine_from_data(data, name)


def load_program(path: str | Path, source: str | None = None) -> Program:
    data, name = read_toml(path, source)
    return program_from_data(data, name)


def _header_data(item: Routine | Program) -> dict[str, Value]:
    return {
        "id": item.id,
        "title": item.title,
        "style": item.style,
        "level": item.level,
        "description": item.description,
    }


def routine_to_toml(routine: Routine) -> str:
    segments: list[dict[str, Value]] = [
        {
            "clip": s.clip,
            "start_s": s.start_s,
            "end_s": s.end_s,
            "repetitions": s.repetitions,
            "tempo": s.tempo,
            "mirror": s.mirror,
            **({"move": s.move} if s.move else {}),
        }
        for s in routine.segments
    ]
    extra: dict[str, Value] = {
        **({"bpm": routine.bpm} if routine.bpm is not None else {}),
        **({"music": routine.music} if routine.music else {}),
        **({"music_offset_s": routine.music_offset_s} if routine.music_offset_s else {}),
    }
    return toml_document({**_header_data(routine), **extra}, [("segment", segments)])


def program_to_toml(program: Program) -> str:
    days: list[dict[str, Value]] = [
        {"day": d.day, "sessions": d.sessions, "routines": list(d.routines)} for d in program.days
    ]
    return toml_document(_header_data(program), [("day", days)])
