"""Content folders: ``routines/*.toml`` and ``programs/*.toml`` under one root.

The bundled content is ``assets/content/``; a user's own is ``<data dir>/content/``. A folder
is read whole: files that fail validation are reported, not fatal, so one bad file does not
hide the rest. Ids must be unique across all the folders read together.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

from assets import ASSETS_DIR
from content.errors import ContentError
from content.formats import load_program, load_routine
from content.model import Program, Routine

BUNDLED_CONTENT = ASSETS_DIR / "content"
ROUTINES_FOLDER = "routines"
PROGRAMS_FOLDER = "programs"


@dataclass(frozen=True)
class ContentSet:
    """What a set of content folders holds, and the files that could not be used."""

    routines: tuple[Routine, ...] = ()
    programs: tuple[Program, ...] = ()
    errors: tuple[ContentError, ...] = ()

    def routine(self, routine_id: str) -> Routine | None:
        return next((r for r in self.routines if r.id == routine_id), None)

    def program(self, program_id: str) -> Program | None:
        return next((p for p in self.programs if p.id == program_id), None)

    @property
    def routine_ids(self) -> frozenset[str]:
        return frozenset(r.id for r in self.routines)


def load_folders(roots: Sequence[Path]) -> ContentSet:
    """Every routine and program under ``roots``, in order; a missing root holds nothing.

    An id seen before (in an earlier root or an earlier file) is an error naming both files,
    and the later file is left out.
    """
    routines: dict[str, Routine] = {}
    programs: dict[str, Program] = {}
    errors: list[ContentError] = []
    for root in roots:
        for path in _toml_files(root / ROUTINES_FOLDER, errors):
            try:
                routine = load_routine(path)
            except ContentError as exc:
                errors.append(exc)
                continue
            _add(routines, routine, errors)
        for path in _toml_files(root / PROGRAMS_FOLDER, errors):
            try:
                program = load_program(path)
            except ContentError as exc:
                errors.append(exc)
                continue
            _add(programs, program, errors)
    return ContentSet(tuple(routines.values()), tuple(programs.values()), tuple(errors))


_Item = TypeVar("_Item", Routine, Program)


def _add(items: dict[str, _Item], item: _Item, errors: list[ContentError]) -> None:
    earlier = items.get(item.id)
    if earlier is not None:
        errors.append(
            ContentError(item.source, "id", f"{item.id!r} is already used by {earlier.source}")
        )
        return
    items[item.id] = item


def _toml_files(folder: Path, errors: list[ContentError]) -> list[Path]:
    if not folder.is_dir():
        return []
    try:
        return sorted(p for p in folder.iterdir() if p.suffix == ".toml" and p.is_file())
    except OSError as exc:
        errors.append(ContentError(str(folder), "", f"cannot list the folder: {exc.strerror}"))
        return []
