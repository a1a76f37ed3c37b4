"""Writing the content files as TOML, through tomli-w (the one TOML writer of the project:
the standard library only reads TOML).

Values are strings, integers, finite floats, booleans and arrays of strings; a document is
top-level keys followed by arrays of tables. tomli-w escapes every string as TOML needs
(quotes, newlines, control characters; non-ASCII kept as it is) and writes floats so they
read back as the same float.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import tomli_w

Value = str | int | float | bool | Sequence[str]


def toml_document(
    top: Mapping[str, Value], tables: Sequence[tuple[str, Sequence[Mapping[str, Value]]]] = ()
) -> str:
    """Top-level ``key = value`` lines, then each array of tables as ``[[name]]`` blocks."""
    data: dict[str, object] = {key: _checked(key, value) for key, value in top.items()}
    for name, entries in tables:
        data[name] = [{k: _checked(k, v) for k, v in entry.items()} for entry in entries]
    return tomli_w.dumps(data)


def _checked(key: str, value: Value) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"cannot write a non-finite number: {key} = {value}")
    return list(value) if not isinstance(value, (str, int, float, bool)) else value
