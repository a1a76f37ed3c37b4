"""Where a recording may be written: the output checks made before any long work, and the
``<name>.partial`` file a recording is written to until it is closed cleanly.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

from capture.recording.format import PARTIAL_SUFFIX, RecordingError


class OutputPathError(RecordingError):
    """An output path that cannot be used: a folder, an input of the same run, unwritable."""


def _nearest_existing(path: Path) -> Path:
    for candidate in (path, *path.parents):
        if candidate.exists():
            return candidate
    return Path(".")


def same_file(a: Path, b: Path) -> bool:
    """Whether two paths name one file (also through links and ``..``, or when neither
    exists yet)."""
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def check_output_path(
    path: str | os.PathLike[str],
    *,
    suffix: str | None = None,
    inputs: Iterable[str | os.PathLike[str]] = (),
) -> Path:
    """Refuse an output that cannot be written, before any long work; returns it as a Path.

    Refused: a name without ``suffix`` (``".mcap"``), an existing folder, the same file as
    one of ``inputs`` (even when replacing is allowed: the input would be lost), and a place
    where no file can be created (checked by creating and removing a probe file in the
    nearest existing folder). Whether an existing file may be replaced is the caller's rule.
    """
    out = Path(path)
    if out.is_dir():
        raise OutputPathError(f"{out}: is a folder; give a file name")
    if suffix is not None and out.suffix.lower() != suffix:
        raise OutputPathError(f"{out}: expected a {suffix} file name, got {out.name!r}")
    for source in inputs:
        src = Path(source)
        if same_file(src, out):
            raise OutputPathError(f"{out}: is the input {src}; write the output to another file")
    folder = _nearest_existing(out.parent)
    if not folder.is_dir():
        raise OutputPathError(f"{out}: cannot write ({folder} is a file, not a folder)")
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".probe", dir=folder)
    except OSError as exc:
        raise OutputPathError(f"{out}: cannot write ({exc.strerror or exc})") from exc
    os.close(fd)
    os.unlink(probe)
    return out


def make_parent_folders(path: Path) -> None:
    """Create the missing folders above an output (an error names the output)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputPathError(f"{path}: cannot write ({exc.strerror or exc})") from exc


def partial_path_for(path: str | os.PathLike[str]) -> Path:
    """Where a recording is written until it is closed cleanly: ``<name>.partial``."""
    p = Path(path)
    return p.with_name(p.name + PARTIAL_SUFFIX)
