"""Writing a file whole or not at all: through a unique temporary file beside it, then a
rename (replacing) or a hard link (never replacing), so a reader never sees half a file,
a failure leaves nothing behind, and two writers never share a temporary name."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO


def write_atomically(
    target: Path,
    write: Callable[[IO[bytes]], object],
    *,
    overwrite: bool = True,
    durable: bool = False,
    temp_prefix: str = ".",
    temp_suffix: str = ".tmp",
) -> Path:
    """Write ``target`` with ``write(file)``; returns ``target``.

    Without ``overwrite`` an existing ``target`` raises :class:`FileExistsError`, also when
    it appears while the file is written. ``durable`` flushes the data to disk before the
    name points at it. ``OSError`` from the file system propagates; the temporary file is
    removed on any failure. The temporary name is ``<temp_prefix><name>.<random><temp_suffix>``
    (a store that sweeps up after a crash knows its own by that pattern).
    """
    if not overwrite and target.exists():
        raise FileExistsError(f"{target}: exists")
    fd, tmp = tempfile.mkstemp(
        prefix=f"{temp_prefix}{target.name}.", suffix=temp_suffix, dir=target.parent
    )
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            if durable:
                fh.flush()
                os.fsync(fh.fileno())
        if overwrite:
            os.replace(tmp, target)
        else:
            os.link(tmp, target)  # fails if the name appeared meanwhile: nothing is replaced
            os.unlink(tmp)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return target


def write_text_atomically(target: Path, text: str, *, overwrite: bool = True) -> Path:
    """:func:`write_atomically` of UTF-8 text with ``\\n`` line ends."""
    data = text.encode("utf-8")

    def write(fh: IO[bytes]) -> None:
        fh.write(data)

    return write_atomically(target, write, overwrite=overwrite)
