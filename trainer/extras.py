"""The package's optional parts (its extras) and the one-line message when one is missing.

A capture node installs only the core (``pip install dojo-studio``); the training window,
the scoring, the reports and C3D import come with the ``trainer`` extra, the live 3D view
with ``viewer``. Every optional module is imported where it is used, so a command that
needs one fails only when it runs, and :func:`missing_extra_message` says what to install.
"""

from __future__ import annotations

from dataclasses import dataclass

DISTRIBUTION = "dojo-studio"


@dataclass(frozen=True)
class OptionalModule:
    """An importable module that only an extra installs."""

    module: str  # the top-level import name
    distribution: str  # its name on the package index, as pyproject.toml lists it
    extra: str
    needed_for: str


OPTIONAL_MODULES = (
    OptionalModule("pygame", "pygame", "trainer", "the training window"),
    OptionalModule("matplotlib", "matplotlib", "trainer", "the report charts"),
    OptionalModule("dtaidistance", "dtaidistance", "trainer", "scoring (its time alignment)"),
    OptionalModule("ezc3d", "ezc3d", "trainer", "reading C3D files"),
    OptionalModule("rerun", "rerun-sdk", "viewer", "the live 3D view"),
)


def missing_extra_message(exc: ModuleNotFoundError) -> str | None:
    """What to install for ``exc``, or None when the missing module is not an extra's."""
    top = (exc.name or "").split(".")[0]
    for optional in OPTIONAL_MODULES:
        if optional.module == top:
            return (
                f"{optional.needed_for} needs {optional.distribution}, which is not installed "
                f"here: install the '{optional.extra}' extra "
                f"(pip install '{DISTRIBUTION}[{optional.extra}]', or from a checkout "
                f"pip install -e '.[{optional.extra}]')"
            )
    return None
