"""Check that the lock files agree with pyproject.toml and with what is installed.

Run by ``make check-lock`` (and so by ``make test`` and CI) with the project's own
``.venv/bin/python``, offline. It fails, naming the file and the package, when:

- a dependency that pyproject.toml (or requirements/build.in) declares is missing from a
  lock, or locked at a version outside its range;
- a lock holds a package that nothing declared needs (the dependency graph is read from
  the installed packages' own metadata, not from the lock's comments);
- ``pip freeze --all`` of this environment differs from the full lock's lines for this
  platform and Python (so every installed package came from the lock, at its version);
- the node lock pins a package at another version than the full lock.

``make lock`` writes the locks; this only reads them.
"""

from __future__ import annotations

import importlib.metadata
import subprocess
import sys
import tomllib
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from packaging.markers import default_environment
from packaging.requirements import InvalidRequirement, Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = ROOT / "pyproject.toml"
BUILD_IN = ROOT / "requirements" / "build.in"
ALL_LOCK = ROOT / "requirements" / "all.lock.txt"
NODE_LOCK = ROOT / "requirements" / "node.lock.txt"

RequiresOf = Callable[[str], list[Requirement]]


class LockFileError(Exception):
    """A lock or input file that cannot be read as one."""


@dataclass(frozen=True)
class Pin:
    """One ``name==version ; marker`` line of a lock, with its hashes."""

    name: str  # canonical
    version: Version
    requirement: Requirement
    hashes: int
    line: int


def read_lock(path: Path) -> list[Pin]:
    """The pins of a hashed requirements file (continuation lines joined, comments dropped)."""
    pins: list[Pin] = []
    logical: list[str] = []
    start = 0
    for number, raw in enumerate([*path.read_text().splitlines(), ""], start=1):
        text = raw.split("#", 1)[0].rstrip()  # hashes hold no '#'
        if not logical:
            start = number
        if text.endswith("\\"):
            logical.append(text[:-1])
            continue
        logical.append(text)
        joined = " ".join(part.strip() for part in logical).strip()
        logical = []
        if joined:
            pins.append(_pin(path, start, joined))
    return pins


def _pin(path: Path, line: int, text: str) -> Pin:
    spec, *hash_parts = text.split("--hash=")
    try:
        requirement = Requirement(spec.strip())
    except InvalidRequirement as exc:
        raise LockFileError(f"{path}:{line}: not a requirement ({exc})") from None
    specifiers = list(requirement.specifier)
    if len(specifiers) != 1 or specifiers[0].operator != "==":
        raise LockFileError(f"{path}:{line}: {spec.strip()!r} is not pinned with ==")
    if not hash_parts:
        raise LockFileError(f"{path}:{line}: {requirement.name} has no --hash")
    name = canonicalize_name(requirement.name)
    return Pin(name, Version(specifiers[0].version), requirement, len(hash_parts), line)


def applicable(pins: Iterable[Pin]) -> dict[str, Pin]:
    """The pins whose markers hold for this interpreter and platform, by name."""
    return {
        p.name: p
        for p in pins
        if p.requirement.marker is None or p.requirement.marker.evaluate({"extra": ""})
    }


def declared(pyproject: Path, extras: Iterable[str], build_in: Path) -> list[Requirement]:
    """The core dependencies, those of ``extras``, and the build tools, as declared."""
    try:
        project = tomllib.loads(pyproject.read_text())["project"]
        lines: list[str] = list(project.get("dependencies", []))
        optional = project.get("optional-dependencies", {})
        for extra in extras:
            lines += optional[extra]
    except (tomllib.TOMLDecodeError, KeyError) as exc:
        raise LockFileError(f"{pyproject}: cannot read the dependencies ({exc})") from None
    for raw in build_in.read_text().splitlines():
        text = raw.split("#", 1)[0].strip()
        if text:
            lines.append(text)
    return [Requirement(text) for text in lines]


def all_extras(pyproject: Path) -> list[str]:
    optional = tomllib.loads(pyproject.read_text())["project"].get("optional-dependencies", {})
    return sorted(optional)


def installed_requires(name: str) -> list[Requirement]:
    """A distribution's requirements from its installed metadata."""
    return [Requirement(text) for text in importlib.metadata.requires(name) or []]


def needed(direct: Iterable[Requirement], requires_of: RequiresOf) -> set[str]:
    """Every distribution that ``direct`` needs here, transitively, with extras followed."""
    wanted: list[tuple[Requirement, str]] = [(r, "") for r in direct]
    found: set[str] = set()
    seen: set[tuple[str, str]] = set()
    while wanted:
        requirement, extra = wanted.pop()
        if requirement.marker is not None and not requirement.marker.evaluate({"extra": extra}):
            continue
        name = canonicalize_name(requirement.name)
        found.add(name)
        for want_extra in ["", *sorted(requirement.extras)]:
            if (name, want_extra) in seen:
                continue
            seen.add((name, want_extra))
            try:
                children = requires_of(name)
            except importlib.metadata.PackageNotFoundError:
                continue  # reported as missing from the lock by the caller
            wanted += [(child, want_extra) for child in children]
    return found


def lock_problems(lock: Path, direct: list[Requirement], requires_of: RequiresOf) -> list[str]:
    """Disagreements between ``direct`` (what is declared) and ``lock``, one line each."""
    pins = applicable(read_lock(lock))
    problems: list[str] = []
    here = default_environment()
    for requirement in direct:
        if requirement.marker is not None and not requirement.marker.evaluate({"extra": ""}):
            continue
        pin = pins.get(canonicalize_name(requirement.name))
        if pin is None:
            problems.append(
                f"{lock.name}: {requirement} is declared but not locked "
                f"(for Python {here['python_full_version']} on {here['sys_platform']}): "
                "run make lock"
            )
        elif not requirement.specifier.contains(pin.version, prereleases=True):
            problems.append(
                f"{lock.name}:{pin.line}: {pin.name}=={pin.version} is outside the declared "
                f"{requirement}: run make lock"
            )
    for name in sorted(set(pins) - needed(direct, requires_of)):
        problems.append(
            f"{lock.name}:{pins[name].line}: {name} is locked but nothing declared needs it: "
            "run make lock"
        )
    return problems


def freeze() -> dict[str, Version]:
    """``pip freeze --all`` of this interpreter, without the project's own editable line."""
    out = subprocess.run(
        [sys.executable, "-m", "pip", "freeze", "--all", "--exclude-editable"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    frozen: dict[str, Version] = {}
    for line in out.splitlines():
        if "==" in line and not line.startswith(("#", "-e")):
            name, version = line.split("==", 1)
            frozen[canonicalize_name(name)] = Version(version)
    return frozen


def compare_installed(lock: Path, frozen: dict[str, Version]) -> list[str]:
    """Where the installed packages differ from the lock's pins for this platform."""
    pins = applicable(read_lock(lock))
    problems = [
        f"installed {name}=={frozen[name]} is not in {lock.name}" for name in frozen.keys() - pins
    ]
    problems += [f"{lock.name}: {name} is not installed" for name in pins.keys() - frozen]
    problems += [
        f"installed {name}=={frozen[name]} but {lock.name}:{pins[name].line} pins "
        f"{pins[name].version}"
        for name in pins.keys() & frozen.keys()
        if frozen[name] != pins[name].version
    ]
    return sorted(problems)


def compare_locks(full: Path, part: Path) -> list[str]:
    """Pins of ``part`` at another version than in ``full`` (the node lock follows the full)."""
    pins = {(p.name, str(p.requirement.marker)): p for p in read_lock(full)}
    return [
        f"{part.name}:{p.line}: {p.name}=={p.version} but {full.name} pins "
        f"{pins[(p.name, str(p.requirement.marker))].version}"
        for p in read_lock(part)
        if (p.name, str(p.requirement.marker)) in pins
        and pins[(p.name, str(p.requirement.marker))].version != p.version
    ]


def main() -> int:
    try:
        extras = all_extras(PYPROJECT)
        problems = lock_problems(
            ALL_LOCK, declared(PYPROJECT, extras, BUILD_IN), installed_requires
        )
        problems += lock_problems(NODE_LOCK, declared(PYPROJECT, [], BUILD_IN), installed_requires)
        problems += compare_locks(ALL_LOCK, NODE_LOCK)
        problems += compare_installed(ALL_LOCK, freeze())
    except (LockFileError, OSError) as exc:
        print(f"check-lock: error: {exc}", file=sys.stderr)
        return 2
    for problem in problems:
        print(f"check-lock: {problem}", file=sys.stderr)
    if problems:
        return 1
    pins = len(applicable(read_lock(ALL_LOCK)))
    print(f"check-lock: the locks agree with pyproject.toml; {pins} packages installed as locked")
    return 0


if __name__ == "__main__":
    sys.exit(main())
