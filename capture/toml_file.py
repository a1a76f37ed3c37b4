"""Reading a TOML file a user gave (calibration, layout, studio): one clear message for
each way it can fail, naming the file and what kind of file was expected."""

from __future__ import annotations

import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from capture.errors import CaptureError


class TomlFileError(CaptureError, ValueError):
    """The file cannot be read as TOML; the message names the file (callers re-raise it as
    their own error type)."""


def read_toml_file(path: Path, what: str) -> dict[str, Any]:
    """Parse ``path``; ``what`` names the kind of file for messages ("calibration file")."""
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise TomlFileError(f"{path}: no such {what}") from exc
    except IsADirectoryError as exc:
        raise TomlFileError(f"{path}: is a folder, not a {what}") from exc
    except UnicodeDecodeError as exc:
        raise TomlFileError(
            f"{path}: not UTF-8 text (byte {exc.start}); expected a {what} (TOML)"
        ) from exc
    except OSError as exc:
        raise TomlFileError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise TomlFileError(f"{path}: not valid TOML ({exc})") from exc


def unknown_key_message(raw: dict[str, object], known: Iterable[str], where: str) -> str | None:
    """The message for the first key of ``raw`` not in ``known`` (a misspelling is refused,
    not ignored), or None when every key is known."""
    names = tuple(known)
    unknown = [k for k in raw if k not in names]
    if not unknown:
        return None
    return f"{where}: unknown key {unknown[0]!r}; the known keys are {', '.join(names)}"
