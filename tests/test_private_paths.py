"""Folders and files the program creates for people's data are owner-only."""

from __future__ import annotations

import os
import stat
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path

import pytest

from expert_db.private_paths import create_private_file, make_private_folder
from expert_db.store import INDEX_NAME, ClipStore
from trainer.session.entry import SESSIONS_FOLDER, session_path


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.fixture(autouse=True)
def open_umask() -> Iterator[None]:
    """The usual desktop umask (022): what the program makes must not inherit it."""
    old = os.umask(0o022)
    try:
        yield
    finally:
        os.umask(old)


def test_private_folder_made_owner_only_and_existing_one_left(tmp_path: Path) -> None:
    folder = tmp_path / "a" / "data"
    assert make_private_folder(folder)
    assert _mode(folder) == 0o700
    assert _mode(folder.parent) == 0o755  # a parent made on the way: the usual mode
    theirs = tmp_path / "theirs"
    theirs.mkdir(mode=0o755)
    assert not make_private_folder(theirs)
    assert _mode(theirs) == 0o755  # the user's own folder is never changed
    (tmp_path / "file").write_text("x")
    with pytest.raises(NotADirectoryError, match="not a folder"):
        make_private_folder(tmp_path / "file")


def test_private_file_created_0600_and_never_truncated(tmp_path: Path) -> None:
    path = tmp_path / "db"
    assert create_private_file(path)
    assert _mode(path) == 0o600 and path.read_bytes() == b""
    path.write_text("records")
    assert not create_private_file(path)
    assert path.read_text() == "records"


def test_first_session_recording_makes_private_data_and_sessions_folders(tmp_path: Path) -> None:
    data = tmp_path / "data"
    path = session_path(data, "Ana Lee", "tkd-basics", datetime(2026, 12, 14, 10, 0, 0))
    assert path.parent.parent == data / SESSIONS_FOLDER
    assert _mode(data) == 0o700 and _mode(data / SESSIONS_FOLDER) == 0o700


def test_new_library_index_is_owner_only(tmp_path: Path) -> None:
    data = tmp_path / "data"
    with ClipStore(data):
        pass
    assert _mode(data) == 0o700 and _mode(data / INDEX_NAME) == 0o600
