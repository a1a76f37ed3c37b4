"""Sessions that ran but are not in the progress store yet, taken in by the next session.

Two kinds, both found when a session is stored (and by nothing else, so that a command that
only reads never writes):

- **Kept sessions.** The store could not be written when a session ended (a read-only data
  folder, a full disk, a locked database): the session's entry was kept as a JSON file
  (:func:`keep_session`) in ``<data folder>/pending/`` or, when the data folder cannot be
  written either, in ``<temporary folder>/dojo-pending-<user>/``. It is added as it was.
- **Killed sessions.** The process died during a session (killed, a power cut): its
  recording is left as ``.mcap.partial``. Its frames are played again through the live
  pipeline (:func:`trainer.session.replay.replay_session`) and the session is stored as
  incomplete, with the score of what was recorded. A recording still being written (by a
  session running beside this one) holds a lock on its file and is left alone.
"""

from __future__ import annotations

import contextlib
import getpass
import hashlib
import os
import stat
import sys
import tempfile
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from capture.atomic import write_text_atomically
from capture.errors import CaptureError
from expert_db.private_paths import make_private_folder
from scoring.errors import ScoringError
from trainer.errors import TrainerError
from trainer.progress.store import (
    InvalidSessionError,
    ProgressStore,
    SessionEntry,
    entry_from_json,
    entry_to_json,
)
from trainer.session.entry import SESSIONS_FOLDER, name_slug, session_entry
from trainer.session.file import is_being_written, read_session
from trainer.session.replay import replay_session
from trainer.session.run import RunOptions

PENDING_FOLDER = "pending"
KILLED_REASON = "the program stopped during the session; scored from its recording"

Log = Callable[[str], None]


def _user() -> str:
    try:
        return str(os.getuid())
    except AttributeError:  # Windows
        return name_slug(getpass.getuser())


def pending_folders(data_dir: Path) -> tuple[Path, Path]:
    """Where kept sessions go, in order: the data folder's, then one in the temporary
    folder that belongs to this user and this data folder alone."""
    key = hashlib.sha256(str(data_dir.resolve()).encode("utf-8")).hexdigest()[:12]
    return data_dir / PENDING_FOLDER, _temporary_root() / key


def _temporary_root() -> Path:
    return Path(tempfile.gettempdir()) / f"dojo-pending-{_user()}"


def _own_private_folder(folder: Path) -> bool:
    """Whether ``folder`` is there (made if not), ours and closed to others, and so is the
    user's folder above it in the temporary folder: a shared temporary folder may hold one
    made by someone else, which must not receive a session."""
    chain = [folder.parent, folder] if folder.parent == _temporary_root() else [folder]
    for place in chain:
        make_private_folder(place)
        if sys.platform == "win32":
            continue
        info = place.lstat()
        if not stat.S_ISDIR(info.st_mode) or info.st_uid != os.getuid() or info.st_mode & 0o077:
            return False
    return folder.is_dir()


def keep_session(entry: SessionEntry, data_dir: Path) -> Path | None:
    """Keep a session the store could not take as a JSON file (owner-only) in the first
    pending folder that can be written; where it went, or None when none could be."""
    text = entry_to_json(entry)
    base = f"{entry.started_at:%Y%m%d-%H%M%S}-{name_slug(entry.student)}"
    for folder in pending_folders(data_dir):
        try:
            if not _own_private_folder(folder):
                continue
            path, n = folder / f"{base}.json", 2
            while path.exists():
                path, n = folder / f"{base}-{n}.json", n + 1
            return write_text_atomically(path, text, overwrite=False)
        except OSError:
            continue
    return None


def _stored_already(progress: ProgressStore, entry: SessionEntry) -> bool:
    """A kept session that was added before its file could be deleted (same start)."""
    return any(
        e.started_at == entry.started_at
        for e in progress.sessions(student=entry.student, routine_id=entry.routine_id)
    )


def take_in_kept(progress: ProgressStore, data_dir: Path, log: Log) -> list[int]:
    """Add every kept session to the store (then delete its file); their ids."""
    added: list[int] = []
    for folder in pending_folders(data_dir):
        if not folder.is_dir():
            continue
        for path in sorted(folder.glob("*.json")):
            try:
                entry = entry_from_json(path.read_text(encoding="utf-8"), str(path))
            except (OSError, UnicodeDecodeError, InvalidSessionError) as exc:
                log(f"dojo: warning: {exc}; left as it is")
                continue
            if not _stored_already(progress, entry):
                added.append(progress.add_session(entry))
                log(
                    f"taken into the progress store: {entry.student}'s session of "
                    f"{entry.started_at:%Y-%m-%d %H:%M} UTC, kept in {path}"
                )
            with contextlib.suppress(OSError):
                path.unlink()
    return added


def killed_recordings(
    progress: ProgressStore, data_dir: Path, exclude: str | None = None
) -> list[Path]:
    """``.mcap.partial`` session recordings that no stored session names (nor ``exclude``,
    the recording of the session being stored) and no running session is writing."""
    folder = data_dir / SESSIONS_FOLDER
    if not folder.is_dir():
        return []
    named = {e.recording for e in progress.sessions()} | {exclude}
    return [
        p
        for p in sorted(folder.glob("*/*.mcap.partial"))
        if str(p) not in named and not is_being_written(p)
    ]


def recovered_entry(path: Path) -> SessionEntry:
    """The stored form of a killed session: its recording played again and scored,
    incomplete. Raises the errors of reading and scoring a recording."""
    session = read_session(path)
    plan, outcome, _ = replay_session(session, None, RunOptions(fast=True, log=lambda _t: None))
    outcome = replace(outcome, complete=False, reason=KILLED_REASON)
    return session_entry(plan.student, plan, outcome, plan.mirror, path)


def take_in_killed(
    progress: ProgressStore, data_dir: Path, log: Log, exclude: str | None = None
) -> list[int]:
    """Store every killed session found (:func:`killed_recordings`); their ids. A
    recording that cannot be scored is named and left."""
    added: list[int] = []
    for path in killed_recordings(progress, data_dir, exclude):
        log(f"recovering a session that was cut off: {path} ...")
        try:
            entry = recovered_entry(path)
        except (TrainerError, CaptureError, ScoringError, OSError) as exc:
            log(f"dojo: warning: {path}: cannot be recovered ({exc}); left as it is")
            continue
        added.append(progress.add_session(entry))
        score = "-" if entry.overall_pct is None else f"{entry.overall_pct:.1f} %"
        log(
            f"taken into the progress store: {entry.student}'s session of "
            f"{entry.started_at:%Y-%m-%d %H:%M} UTC, incomplete, scored {score}"
        )
    return added
