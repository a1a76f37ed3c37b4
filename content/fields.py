"""Reading fields out of parsed TOML tables, with errors that name the file and the field."""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from content.errors import ContentError
from content.model import MAX_NAME_LENGTH, NAME_PATTERN

_MISSING = object()

NAME_RULE = (
    "lower-case letters and digits in words joined by single hyphens, "
    f"at most {MAX_NAME_LENGTH} characters"
)


def shown(value: object) -> str:
    """A value as TOML would spell it, for error messages."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return f"an array of {len(value)}"
    return str(value)


def read_toml(path: str | Path, source: str | None = None) -> tuple[dict[str, Any], str]:
    """Parse a TOML file; returns the data and the name errors will use.

    A UTF-8 byte order mark at the start (some Windows editors write one) is skipped: TOML
    has no place for it, and it would fail the first line.
    """
    name = str(path) if source is None else source
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except FileNotFoundError as exc:
        raise ContentError(name, "", "no such file") from exc
    except IsADirectoryError as exc:
        raise ContentError(name, "", "is a folder, not a TOML file") from exc
    except UnicodeDecodeError as exc:
        raise ContentError(name, "", f"not UTF-8 text (byte {exc.start})") from exc
    except OSError as exc:
        raise ContentError(name, "", f"cannot read the file: {exc.strerror or exc}") from exc
    return parse_toml(text, name), name


def parse_toml(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ContentError(source, "", f"not valid TOML: {exc}") from exc


class Table:
    """One TOML table being read: each accessor checks one field and remembers it was read.

    ``path`` is the table's own place in the file (``""`` for the top level,
    ``segment[1]`` for an array-of-tables entry). Unknown keys are refused at once, so a
    misspelt optional field is not silently ignored.
    """

    def __init__(
        self, source: str, path: str, data: object, allowed: Iterable[str], what: str
    ) -> None:
        self.source = source
        self.path = path
        if not isinstance(data, dict):
            raise ContentError(source, path, f"expected a table ({what}), got {shown(data)}")
        self.data: Mapping[str, object] = data
        allowed = tuple(allowed)
        for key in data:
            if key not in allowed:
                raise ContentError(
                    source,
                    self.where(key),
                    f"unknown field; expected one of {', '.join(allowed)}",
                )

    def where(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def fail(self, key: str, problem: str) -> ContentError:
        return ContentError(self.source, self.where(key), problem)

    def _get(self, key: str, default: object, expected: str) -> object:
        value = self.data.get(key, _MISSING)
        if value is _MISSING:
            if default is _MISSING:
                raise self.fail(key, f"missing; expected {expected}")
            return default
        return value

    def string(self, key: str, *, default: object = _MISSING, nonempty: bool = True) -> str:
        expected = "a non-empty string" if nonempty else "a string"
        value = self._get(key, default, expected)
        if not isinstance(value, str) or (nonempty and not value.strip()):
            raise self.fail(key, f"expected {expected}, got {shown(value)}")
        return value

    def choice(self, key: str, choices: tuple[str, ...]) -> str:
        expected = "one of " + ", ".join(repr(c) for c in choices)
        value = self._get(key, _MISSING, expected)
        if not isinstance(value, str) or value not in choices:
            raise self.fail(key, f"expected {expected}, got {shown(value)}")
        return value

    def name(self, key: str, what: str) -> str:
        expected = f"{what} ({NAME_RULE})"
        value = self._get(key, _MISSING, expected)
        return check_name(value, lambda problem: self.fail(key, problem), expected)

    def number(
        self,
        key: str,
        *,
        low: float | None = None,
        high: float | None = None,
        low_open: bool = False,
        default: object = _MISSING,
    ) -> float:
        expected = "a number" + _range_text(low, high, low_open)
        value = self._get(key, default, expected)
        if value is None:
            raise self.fail(key, f"missing; expected {expected}")
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if ok:
            x = float(value)  # type: ignore[arg-type]
            ok = (
                math.isfinite(x)
                and (low is None or x > low or (x == low and not low_open))
                and (high is None or x <= high)
            )
        if not ok:
            raise self.fail(key, f"expected {expected}, got {shown(value)}")
        return float(value)  # type: ignore[arg-type]

    def optional_number(self, key: str, *, low: float, low_open: bool = False) -> float | None:
        if key not in self.data:
            return None
        return self.number(key, low=low, low_open=low_open)

    def integer(
        self, key: str, *, low: int, high: int | None = None, default: object = _MISSING
    ) -> int:
        expected = "an integer" + _range_text(low, high, False)
        value = self._get(key, default, expected)
        if (
            not isinstance(value, int)
            or isinstance(value, bool)
            or value < low
            or (high is not None and value > high)
        ):
            raise self.fail(key, f"expected {expected}, got {shown(value)}")
        return value

    def optional_integer(self, key: str, *, low: int) -> int | None:
        if key not in self.data:
            return None
        return self.integer(key, low=low)

    def boolean(self, key: str, *, default: object = _MISSING) -> bool:
        value = self._get(key, default, "true or false")
        if not isinstance(value, bool):
            raise self.fail(key, f"expected true or false, got {shown(value)}")
        return value

    def tables(self, key: str, what: str) -> list[object]:
        """An array of tables (``[[key]]``) with at least one entry."""
        expected = f"at least one [[{key}]] table ({what})"
        value = self._get(key, _MISSING, expected)
        if not isinstance(value, list) or not value:
            raise self.fail(key, f"expected {expected}, got {shown(value)}")
        return value


def check_name(value: object, fail: Callable[[str], ContentError], expected: str) -> str:
    """``value`` if it is a valid name, else raise ``fail(problem)``."""
    if (
        not isinstance(value, str)
        or len(value) > MAX_NAME_LENGTH
        or NAME_PATTERN.match(value) is None
    ):
        raise fail(f"expected {expected}, got {shown(value)}")
    return value


def _range_text(low: float | None, high: float | None, low_open: bool) -> str:
    if low is not None and high is not None:
        return f" in {low}..{high}"
    if low is not None:
        return f" > {low}" if low_open else f" >= {low}"
    if high is not None:
        return f" <= {high}"
    return ""
