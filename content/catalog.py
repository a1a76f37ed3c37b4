"""The catalog of bundled clips: which source files the starter library is made of.

``assets/library/catalog.toml`` lists each clip a fresh install starts with: its stable
name, the source file (relative to ``assets/``, byte for byte as published), the stretch of
that file the clip is (``start_s`` to ``end_s``, seconds of the file's own timeline), a frame
rate where the file states a wrong one, and where it comes from. The library importer
reads this catalog and imports each entry; routines refer to the clips by name::

    [[clip]]
    name = "precog-front-kick-p3"
    file = "library/precog_fight/Seq1_3.csv"
    title = "Front kick, right leg"
    style = "taekwondo"
    performer = "PRECOG performer 3"
    start_s = 5.234
    end_s = 6.8
    action = 3                  # optional: the source's action label the stretch covers
    fps = 60.0                  # optional: the file's true frame rate, where it states another
    attribution = "..."
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

from assets import ASSETS_DIR
from content.errors import ContentError
from content.fields import Table, parse_toml, read_toml
from content.model import STYLES
from content.toml_text import Value, toml_document

BUNDLED_CATALOG = ASSETS_DIR / "library" / "catalog.toml"

# The highest frame rate a catalog may state: mocap systems record up to about 1 kHz; more
# is a typo (a frame time written where a rate was meant).
MAX_FPS = 1000.0

_CLIP_FIELDS = (
    "name",
    "file",
    "title",
    "style",
    "performer",
    "start_s",
    "end_s",
    "action",
    "fps",
    "attribution",
)


@dataclass(frozen=True)
class CatalogClip:
    name: str
    file: str  # relative to the assets folder, '/'-separated
    title: str
    style: str
    performer: str
    start_s: float
    end_s: float
    attribution: str
    action: int | None = None
    fps: float | None = None

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


@dataclass(frozen=True)
class Catalog:
    clips: tuple[CatalogClip, ...]
    assets_dir: Path = field(default=ASSETS_DIR, compare=False)
    source: str = field(default="", compare=False)

    def clip(self, name: str) -> CatalogClip | None:
        return next((c for c in self.clips if c.name == name), None)

    def file_path(self, clip: CatalogClip) -> Path:
        """Where the clip's source file is on this machine."""
        return self.assets_dir.joinpath(*PurePosixPath(clip.file).parts)

    def missing_files(self) -> list[str]:
        """Catalog entries whose source file is not there, as one-line messages."""
        return [
            f"{self.source}: clip {c.name!r}: file {c.file!r} not found under {self.assets_dir}"
            for c in self.clips
            if not self.file_path(c).is_file()
        ]

    def resolver(self) -> Callable[[str], float | None]:
        """``name -> duration_s`` (None for a name not in the catalog), for ``check``."""
        durations = {c.name: c.duration_s for c in self.clips}
        return durations.get


def _relative_file(t: Table) -> str:
    value = t.string("file")
    path = PurePosixPath(value)
    if "\\" in value or path.is_absolute() or ".." in path.parts or value != str(path):
        raise t.fail(
            "file",
            "expected a '/'-separated path relative to the assets folder, without '..' "
            f"(such as 'library/precog_fight/Seq1_3.csv'), got {value!r}",
        )
    return value


def _clip(source: str, index: int, data: object) -> CatalogClip:
    t = Table(source, f"clip[{index}]", data, _CLIP_FIELDS, "a bundled clip")
    name = t.name("name", "a clip name")
    file = _relative_file(t)
    title = t.string("title")
    style = t.choice("style", STYLES)
    performer = t.string("performer")
    start_s = t.number("start_s", low=0.0)
    end_s = t.number("end_s", low=0.0)
    if end_s <= start_s:
        raise t.fail("end_s", f"expected a time after start_s ({start_s} s), got {end_s}")
    action = t.optional_integer("action", low=0)
    fps = t.optional_number("fps", low=0.0, low_open=True)
    if fps is not None and fps > MAX_FPS:
        raise t.fail("fps", f"expected a number in 0..{MAX_FPS} (frames a second), got {fps}")
    return CatalogClip(
        name=name,
        file=file,
        title=title,
        style=style,
        performer=performer,
        start_s=start_s,
        end_s=end_s,
        attribution=t.string("attribution"),
        action=action,
        fps=fps,
    )


def catalog_from_data(data: dict[str, Any], source: str, assets_dir: Path = ASSETS_DIR) -> Catalog:
    top = Table(source, "", data, ("clip",), "a clip catalog")
    raw = top.tables("clip", "one per bundled clip")
    clips: list[CatalogClip] = []
    seen: dict[str, int] = {}
    for i, entry in enumerate(raw):
        clip = _clip(source, i, entry)
        if clip.name in seen:
            raise ContentError(
                source,
                f"clip[{i}].name",
                f"expected a name not used before, got {clip.name!r} "
                f"(also clip[{seen[clip.name]}])",
            )
        seen[clip.name] = i
        clips.append(clip)
    return Catalog(clips=tuple(clips), assets_dir=assets_dir, source=source)


def parse_catalog(text: str, source: str = "<text>", assets_dir: Path = ASSETS_DIR) -> Catalog:
    return catalog_from_data(parse_toml(text, source), source, assets_dir)


def load_catalog(path: str | Path = BUNDLED_CATALOG, assets_dir: Path | None = None) -> Catalog:
    """Read and validate a catalog; files are relative to ``assets_dir``.

    ``assets_dir`` defaults to the folder above the catalog's own (the catalog lives in
    ``assets/library/``).
    """
    data, name = read_toml(path)
    root = Path(path).resolve().parent.parent if assets_dir is None else assets_dir
    return catalog_from_data(data, name, root)


def catalog_to_toml(catalog: Catalog) -> str:
    entries: list[dict[str, Value]] = []
    for c in catalog.clips:
        entry: dict[str, Value] = {
            "name": c.name,
            "file": c.file,
            "title": c.title,
            "style": c.style,
            "performer": c.performer,
            "start_s": c.start_s,
            "end_s": c.end_s,
        }
        if c.action is not None:
            entry["action"] = c.action
        if c.fps is not None:
            entry["fps"] = c.fps
        entry["attribution"] = c.attribution
        entries.append(entry)
    return toml_document({}, [("clip", entries)])
