"""One SQLite write transaction, for the stores that keep their index in SQLite (the clip
library here, the progress store in ``trainer``)."""

from __future__ import annotations

import contextlib
import sqlite3
from collections.abc import Callable, Iterator


def rollback(db: sqlite3.Connection) -> None:
    with contextlib.suppress(sqlite3.Error):
        db.execute("ROLLBACK")


@contextlib.contextmanager
def write_transaction(
    db: sqlite3.Connection, where: str, busy: str, error: Callable[[str], Exception]
) -> Iterator[None]:
    """``BEGIN IMMEDIATE`` ... ``COMMIT``: commits on success, rolls back on any exception.

    ``where`` names the file in messages, ``busy`` says what is locked ("the library is
    busy or locked"); SQLite's own errors come out as ``error(message)``.
    """
    try:
        db.execute("BEGIN IMMEDIATE")
    except sqlite3.OperationalError as exc:
        raise error(f"{where}: {busy} ({exc})") from exc
    try:
        yield
    except sqlite3.Error as exc:
        rollback(db)
        raise error(f"{where}: {exc}") from exc
    except BaseException:
        rollback(db)
        raise
    try:
        db.execute("COMMIT")
    except sqlite3.Error as exc:
        rollback(db)
        raise error(f"{where}: cannot commit ({exc})") from exc
