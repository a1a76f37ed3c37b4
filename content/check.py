"""Checks that need more than one file: clip names a routine uses, routines a program uses.

The clip library is not imported here: ``routine_problems`` takes a resolver, a callable from a
clip name to the clip's duration in seconds (None for a name the library does not have).
``Catalog.resolver()`` gives one for the bundled clips; the library gives one for every clip
it holds.
"""

from __future__ import annotations

from collections.abc import Callable, Collection
from dataclasses import dataclass

from content.model import TIME_TOLERANCE_S, Program, Routine

ClipResolver = Callable[[str], float | None]


@dataclass(frozen=True)
class Problem:
    """One thing wrong, with the file and the field it is in."""

    source: str
    field: str
    message: str

    def __str__(self) -> str:
        return f"{self.source}: {self.field}: {self.message}"


def routine_problems(routine: Routine, resolve: ClipResolver) -> list[Problem]:
    """Segments naming clips the resolver does not know, or reaching past a clip's end;
    music that is not there."""
    problems: list[Problem] = []
    durations: dict[str, float | None] = {}
    for i, seg in enumerate(routine.segments):
        if seg.clip not in durations:
            durations[seg.clip] = resolve(seg.clip)
        duration = durations[seg.clip]
        if duration is None:
            problems.append(
                Problem(routine.source, f"segment[{i}].clip", f"no clip named {seg.clip!r}")
            )
            continue
        for key, value in (("start_s", seg.start_s), ("end_s", seg.end_s)):
            if value > duration + TIME_TOLERANCE_S:
                problems.append(
                    Problem(
                        routine.source,
                        f"segment[{i}].{key}",
                        f"{value} s is past the end of clip {seg.clip!r} ({duration:.3f} s long)",
                    )
                )
                break  # an end past the clip is implied by a start past it
    music = routine.music_path()
    if music is not None and not music.is_file():
        problems.append(Problem(routine.source, "music", f"no audio file at {music}"))
    return problems


def program_problems(program: Program, routine_ids: Collection[str]) -> list[Problem]:
    """Days naming routines that are not in ``routine_ids``."""
    return [
        Problem(program.source, f"day[{i}].routines[{k}]", f"no routine named {rid!r}")
        for i, day in enumerate(program.days)
        for k, rid in enumerate(day.routines)
        if rid not in routine_ids
    ]
