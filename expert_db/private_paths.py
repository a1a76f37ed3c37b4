"""Folders and files the program creates for people's data: readable by their owner only.

The data folder holds the progress store (students' names and records), session
recordings (their motion) and the clip library. A folder or file the program creates is
owner-only whatever the umask; one that already exists is the user's and is left as it is.
"""

from __future__ import annotations

import os
from pathlib import Path

FOLDER_MODE = 0o700
FILE_MODE = 0o600


def make_private_folder(folder: Path) -> bool:
    """Create ``folder`` (and missing parents) with mode 0700; False if it already existed.

    Only ``folder`` itself is made private: parents the program creates on the way (say
    ``~/.local/share``) get the usual mode. Raises ``NotADirectoryError`` when ``folder``
    exists and is not a folder, and ``OSError`` when it cannot be created.
    """
    if folder.exists():
        if not folder.is_dir():
            raise NotADirectoryError(f"{folder}: exists and is not a folder")
        return False
    folder.parent.mkdir(parents=True, exist_ok=True)
    try:
        folder.mkdir(mode=FOLDER_MODE)
    except FileExistsError:  # made by another process in between: theirs, like any other
        return False
    os.chmod(folder, FOLDER_MODE)  # exactly 0700: mkdir's mode is masked by the umask
    return True


def create_private_file(path: Path) -> bool:
    """Create an empty ``path`` with mode 0600 if missing (before SQLite or a writer opens it,
    which would use the umask); False if it already existed."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, FILE_MODE)
    except FileExistsError:
        return False
    os.close(fd)
    return True
