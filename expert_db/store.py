"""The expert clip library on disk: an SQLite index and one MCAP clip file per clip.

Layout of a data folder::

    <data dir>/library.sqlite    the index: one row per clip (see ``_SCHEMA``)
    <data dir>/clips/<id>.mcap   the clip (expert_db.clip_file), after an edit <id>.r<N>.mcap

Every change runs inside one SQLite write transaction (``BEGIN IMMEDIATE``), which also
serialises writers from several processes. A clip file is written (atomically, fsynced)
before its index row is committed, so an index row always points at a complete file; a
crash in between leaves only an unreferenced file, which the next opening of the store
deletes. An edit writes a new file under a new name, commits the row, then deletes the old
file, so a failed edit leaves the old clip as it was.

Ids are the first :data:`ID_HEX_CHARS` hex digits of the clip's content hash (positions,
tracking and fps; not the title), lengthened in the rare case that another clip already
has that prefix. The id is fixed when the clip is added and kept through edits. The same
content is never stored twice: :meth:`ClipStore.add` raises :class:`DuplicateClipError`
naming the clip that has it.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import sqlite3
import sys
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from capture.clip import ClipMetadata, MotionClip
from capture.mirror import STANDARD_PLANE, mirror_clip, mirrored_label_ids
from capture.placement import PlacementError, standardize
from capture.skeleton import TRACKED
from expert_db.clip_file import (
    LIBRARY_EXTRA_PREFIX,
    ClipFile,
    ClipFileError,
    is_temp_name,
    library_file_name,
    read_clip_file,
    write_clip_file,
)
from expert_db.errors import ExpertDbError, LibraryWarning
from expert_db.private_paths import create_private_file, make_private_folder
from expert_db.transactions import write_transaction

STYLES = ("dance", "taekwondo")
INDEX_NAME = "library.sqlite"
CLIPS_FOLDER = "clips"
CLIP_SUFFIX = ".mcap"
DATA_DIR_ENV = "DOJO_DATA_DIR"
# 10 hex digits = 40 bits: a collision is unlikely below a million clips, and handled.
ID_HEX_CHARS = 10
# Shortest id prefix accepted where a command takes an id.
MIN_ID_PREFIX = 4
# Waiting for another process's write transaction (an import of a long clip takes < 1 s).
LOCK_TIMEOUT_S = 30.0
# Layout version of the index (PRAGMA user_version).
INDEX_VERSION = 1
# A clip whose standardized form is this close to it is already standard (a re-read stored
# clip moves by float rounding only, about 1e-7 m).
_STANDARD_ATOL_M = 1e-6
# Half a frame: a trim end that far past the last frame still counts as the end.
_FRAME_TOLERANCE = 0.5


class StoreError(ExpertDbError):
    """The library cannot do what was asked; the message says why."""


class DuplicateClipError(StoreError):
    """The clip's content is already in the library, as ``existing_id``."""

    def __init__(self, existing_id: str, title: str) -> None:
        self.existing_id = existing_id
        self.existing_title = title
        super().__init__(f"the same motion is already in the library as {existing_id} ({title!r})")


class ClipNotFoundError(StoreError):
    """No clip has the id asked for."""


class ClipEditError(StoreError):
    """A trim, mirror or standardisation cannot be applied to a clip."""


# Where the data folder is by default, in words for the commands' help (argparse help
# text: "%%" is its escape for a percent sign).
DATA_DIR_DEFAULT_TEXT = (
    f"${DATA_DIR_ENV}, else the platform's folder for a user's application data: "
    "$XDG_DATA_HOME/dojo or ~/.local/share/dojo on Linux, %%LOCALAPPDATA%%\\dojo on "
    "Windows, ~/Library/Application Support/dojo on macOS"
)


def default_data_dir(env: Mapping[str, str] | None = None, platform: str | None = None) -> Path:
    """``$DOJO_DATA_DIR``, else the platform's convention for a user's application data
    (as platformdirs' ``user_data_dir`` gives it, without the dependency): Windows
    ``%LOCALAPPDATA%\\dojo`` (where Kinect v2 nodes run), macOS ``~/Library/Application
    Support/dojo``, elsewhere ``$XDG_DATA_HOME/dojo``, else ``~/.local/share/dojo``."""
    env = os.environ if env is None else env
    platform = sys.platform if platform is None else platform
    explicit = env.get(DATA_DIR_ENV, "").strip()
    if explicit:
        return Path(explicit).expanduser()
    linux = Path.home() / ".local" / "share" / "dojo"
    if platform.startswith(("win", "darwin")):
        if platform.startswith("win"):
            local = env.get("LOCALAPPDATA", "").strip()
            own = (Path(local) if local else Path.home() / "AppData" / "Local") / "dojo"
        else:
            own = Path.home() / "Library" / "Application Support" / "dojo"
        # Earlier versions used the Linux path everywhere: a library and progress made
        # there stay in use rather than seeming lost.
        return linux if linux.is_dir() and not own.exists() else own
    xdg = env.get("XDG_DATA_HOME", "").strip()
    if xdg and Path(xdg).is_absolute():  # the XDG spec ignores relative values
        return Path(xdg) / "dojo"
    return linux


# ----------------------------------------------------------------------------- content


def content_sha256(clip: MotionClip) -> str:
    """Hash of what the motion is: positions, tracking and fps (not titles or labels).

    NaNs are hashed as one canonical NaN, so equal clips hash equally whatever their NaN
    payloads.
    """
    pos = np.ascontiguousarray(clip.positions_m, dtype="<f4")
    pos = np.where(np.isnan(pos), np.float32(np.nan), pos).astype("<f4")
    h = hashlib.sha256(b"dojo.clip.content.v1\0")
    h.update(np.array([clip.fps], dtype="<f8").tobytes())
    h.update(np.array([clip.frame_count], dtype="<u8").tobytes())
    h.update(pos.tobytes())
    h.update(np.ascontiguousarray(clip.tracking, dtype="u1").tobytes())
    return h.hexdigest()


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def frame_range(clip: MotionClip, start_s: float | None, end_s: float | None) -> tuple[int, int]:
    """Frames ``[first, stop)`` of a trim in seconds; :class:`ClipEditError` if out of range."""
    duration = clip.duration_s
    where = clip.metadata.source_path or clip.metadata.title or "clip"
    for name, value in (("start", start_s), ("end", end_s)):
        if value is not None and not math.isfinite(value):
            raise ClipEditError(f"{where}: trim {name} must be a number of seconds, got {value}")
    first = 0 if start_s is None else round(start_s * clip.fps)
    stop = clip.frame_count if end_s is None else round(end_s * clip.fps)
    tolerance = _FRAME_TOLERANCE / clip.fps
    if start_s is not None and not 0 <= start_s < duration:
        raise ClipEditError(
            f"{where}: trim start {start_s:g} s is outside the clip (0 to {duration:.3f} s)"
        )
    if end_s is not None and not 0 < end_s <= duration + tolerance:
        raise ClipEditError(
            f"{where}: trim end {end_s:g} s is outside the clip (0 to {duration:.3f} s)"
        )
    stop = min(stop, clip.frame_count)
    if stop - first < 1:
        raise ClipEditError(
            f"{where}: trim {start_s or 0:g}-{end_s if end_s is not None else duration:g} s "
            "holds no frame; the end must come after the start"
        )
    return first, stop


def derive_clip(
    source: MotionClip,
    *,
    start_s: float | None = None,
    end_s: float | None = None,
    mirror: bool = False,
) -> MotionClip:
    """The stored form of a clip: trimmed, standardized, then mirrored if asked.

    Standardized means :func:`capture.placement.standardize`: floor at y = 0, centred,
    facing +z at its first frame. :class:`ClipEditError` when the trimmed part has no
    tracked frame or cannot be placed.
    """
    first, stop = frame_range(source, start_s, end_s)
    part = source.sliced(first, stop) if (first, stop) != (0, source.frame_count) else source
    where = source.metadata.source_path or source.metadata.title or "clip"
    if not np.any(part.tracking == TRACKED):
        span = "" if (first, stop) == (0, source.frame_count) else " in the trimmed part"
        raise ClipEditError(f"{where}: no frame has a tracked joint{span}; nothing to import")
    try:
        out = standardize(part)
    except PlacementError as exc:
        raise ClipEditError(str(exc)) from exc
    if np.allclose(
        out.positions_m, part.positions_m, rtol=0.0, atol=_STANDARD_ATOL_M, equal_nan=True
    ):
        out = part  # already standard (a stored clip): kept bit for bit, so it dedupes
    # A standardized clip starts in the standard plane: reflected exactly (x -> -x).
    return mirror_clip(out, STANDARD_PLANE) if mirror else out


# ----------------------------------------------------------------------------- records


@dataclass(frozen=True)
class ClipDetails:
    """What the importer knows about a clip: the library fills in the rest.

    ``trim_start_s``/``trim_end_s`` are in the source clip's seconds; ``joint_sources``
    maps each Kinect joint to where it came from in the file.
    """

    title: str
    style: str
    performer: str = ""
    source_name: str = ""
    source_sha256: str = ""
    source_format: str = ""
    naming: str = ""
    units: str = ""
    joint_sources: dict[str, str] = field(default_factory=dict)
    trim_start_s: float | None = None
    trim_end_s: float | None = None
    mirrored: bool = False
    segment_label: int | None = None
    segment_name: str = ""
    name: str = ""  # a stable name for bundled clips (routines refer to it); else empty


@dataclass(frozen=True)
class ClipInfo:
    """One row of the index."""

    id: str
    title: str
    style: str
    performer: str
    fps: float
    frames: int
    duration_s: float
    source_name: str
    source_sha256: str
    source_format: str
    content_sha256: str
    naming: str
    units: str
    joint_sources: dict[str, str]
    trim_start_s: float | None
    trim_end_s: float | None
    mirrored: bool
    segment_label: int | None
    segment_name: str
    name: str
    created_at: str
    updated_at: str
    file_name: str
    revision: int

    @property
    def details(self) -> ClipDetails:
        return ClipDetails(
            title=self.title,
            style=self.style,
            performer=self.performer,
            source_name=self.source_name,
            source_sha256=self.source_sha256,
            source_format=self.source_format,
            naming=self.naming,
            units=self.units,
            joint_sources=dict(self.joint_sources),
            trim_start_s=self.trim_start_s,
            trim_end_s=self.trim_end_s,
            mirrored=self.mirrored,
            segment_label=self.segment_label,
            segment_name=self.segment_name,
            name=self.name,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready, every field."""
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


ClipInfoList = list[ClipInfo]

_COLUMNS = (
    "id",
    "title",
    "style",
    "performer",
    "fps",
    "frames",
    "duration_s",
    "source_name",
    "source_sha256",
    "source_format",
    "content_sha256",
    "naming",
    "units",
    "joint_sources",
    "trim_start_s",
    "trim_end_s",
    "mirrored",
    "segment_label",
    "segment_name",
    "name",
    "created_at",
    "updated_at",
    "file_name",
    "revision",
)

_SCHEMA: tuple[str, ...] = (
    f"""CREATE TABLE IF NOT EXISTS clips (
    id TEXT PRIMARY KEY,
    title TEXT NOT NULL,
    style TEXT NOT NULL CHECK (style IN ({", ".join(repr(s) for s in STYLES)})),
    performer TEXT NOT NULL,
    fps REAL NOT NULL,
    frames INTEGER NOT NULL,
    duration_s REAL NOT NULL,
    source_name TEXT NOT NULL,
    source_sha256 TEXT NOT NULL,
    source_format TEXT NOT NULL,
    content_sha256 TEXT NOT NULL UNIQUE,
    naming TEXT NOT NULL,
    units TEXT NOT NULL,
    joint_sources TEXT NOT NULL,
    trim_start_s REAL,
    trim_end_s REAL,
    mirrored INTEGER NOT NULL,
    segment_label INTEGER,
    segment_name TEXT NOT NULL,
    name TEXT NOT NULL,
    created_at TEXT NOT NULL,
    updated_at TEXT NOT NULL,
    file_name TEXT NOT NULL UNIQUE,
    revision INTEGER NOT NULL
)""",
    """CREATE TABLE IF NOT EXISTS seeded (
    key TEXT PRIMARY KEY,
    label TEXT NOT NULL,
    seeded_at TEXT NOT NULL
)""",
    "CREATE UNIQUE INDEX IF NOT EXISTS clips_by_name ON clips (name) WHERE name != ''",
    "CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)",
)


def _row_to_info(row: sqlite3.Row) -> ClipInfo:
    values = dict(zip(_COLUMNS, row, strict=True))
    values["joint_sources"] = json.loads(values["joint_sources"])
    values["mirrored"] = bool(values["mirrored"])
    return ClipInfo(**values)


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _check_style(style: str) -> str:
    if style not in STYLES:
        raise StoreError(f"style {style!r} is not one of {', '.join(STYLES)}")
    return style


def _extra_for(info: ClipInfo) -> dict[str, str]:
    """Provenance kept inside the clip file, so that a file alone says what it is."""
    out = {k: v for k, v in info.to_dict().items() if k != "joint_sources"}
    out["joint_sources"] = json.dumps(info.joint_sources, sort_keys=True)
    return {f"{LIBRARY_EXTRA_PREFIX}{k}": "" if v is None else str(v) for k, v in out.items()}


def _written_here(path: Path) -> bool:
    """Whether a file in ``clips/`` is the library's own: a temporary file of a clip being
    written, or a clip file that names itself (the library's provenance) as this file."""
    name = path.name
    if is_temp_name(name):
        return f"{CLIP_SUFFIX}." in name  # .<file name>.<random>.tmp (write_clip_file)
    return name.endswith(CLIP_SUFFIX) and library_file_name(path) == name


# ----------------------------------------------------------------------------- the store


def _connect(path: Path, *, read_only: bool) -> sqlite3.Connection:
    """The index; ``read_only`` opens it so that SQLite never writes (nor creates) a file."""
    if read_only:
        uri = f"{path.resolve().as_uri()}?mode=ro"
        return sqlite3.connect(uri, uri=True, timeout=LOCK_TIMEOUT_S, isolation_level=None)
    return sqlite3.connect(path, timeout=LOCK_TIMEOUT_S, isolation_level=None)


def _is_read_only(exc: BaseException, folder: Path) -> bool:
    """Whether a failed write failed because the index or its folder cannot be written."""
    code = getattr(exc.__cause__, "sqlite_errorcode", None)
    if not isinstance(code, int):
        return False
    # Extended codes (SQLITE_READONLY_DIRECTORY, ...) keep the primary code in the low byte.
    primary = code & 0xFF
    # A writable index in a folder that is not: SQLite cannot create its journal there.
    no_journal = primary == sqlite3.SQLITE_CANTOPEN and not os.access(folder, os.W_OK)
    return primary == sqlite3.SQLITE_READONLY or no_journal


class ClipStore:
    """The clip library in ``data_dir`` (created if missing)."""

    def __init__(self, data_dir: str | os.PathLike[str]) -> None:
        self.data_dir = Path(data_dir)
        self.clips_dir = self.data_dir / CLIPS_FOLDER
        # True when the index cannot be written (a read-only folder or file): reading
        # works, every change is refused naming the folder.
        self.read_only = False
        try:
            # The data folder also holds the progress store (students' names and records):
            # a folder made here is readable by its owner only; an existing one is left as
            # the user made it.
            make_private_folder(self.data_dir)
            self.clips_dir.mkdir(parents=True, exist_ok=True)
            if not self.index_path.exists():
                create_private_file(self.index_path)
            self._db = _connect(self.index_path, read_only=False)
        except (OSError, sqlite3.Error) as exc:
            raise StoreError(f"{self.data_dir}: cannot open the clip library ({exc})") from exc
        try:
            self._refuse_a_newer_index()
            try:
                self._prepare_index()
            except StoreError as exc:
                if not _is_read_only(exc, self.data_dir):
                    raise
                self._db.close()
                self._db = _connect(self.index_path, read_only=True)
                self.read_only = True
                self._refuse_a_newer_index()
                self._db.execute("SELECT count(*) FROM clips").fetchone()
        except sqlite3.DatabaseError as exc:
            self._db.close()
            raise StoreError(f"{self.index_path}: is not a usable clip index ({exc})") from exc
        except BaseException:
            self._db.close()
            raise

    def _refuse_a_newer_index(self) -> None:
        version = int(self._db.execute("PRAGMA user_version").fetchone()[0])
        if version > INDEX_VERSION:
            raise StoreError(
                f"{self.index_path}: index version {version}; this program reads "
                f"version {INDEX_VERSION} (a newer program wrote it)"
            )

    def _prepare_index(self) -> None:
        """The tables, the version mark, and no orphan files (needs write access)."""
        with self._write():
            for statement in _SCHEMA:
                self._db.execute(statement)
            self._db.execute(f"PRAGMA user_version = {INDEX_VERSION}")
            self._clean_orphans()

    @property
    def index_path(self) -> Path:
        return self.data_dir / INDEX_NAME

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> ClipStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _write(self) -> contextlib.AbstractContextManager[None]:
        """One write transaction: commits on success, rolls back on any exception."""
        if self.read_only:
            raise StoreError(
                f"{self.data_dir}: the clip library is read-only here (its folder or "
                f"{INDEX_NAME} cannot be written); nothing was changed"
            )
        return write_transaction(
            self._db, str(self.index_path), "the library is busy or locked", StoreError
        )

    def _clean_orphans(self) -> None:
        """Delete what the library wrote and no row names (under the lock): the file of an
        add or update cut short, a temporary file. Any other file in ``clips/`` is the
        user's: it is reported (:class:`LibraryWarning`) and left as it is."""
        referenced = {r[0] for r in self._db.execute("SELECT file_name FROM clips")}
        for entry in sorted(self.clips_dir.iterdir()):
            name = entry.name
            if name in referenced or not entry.is_file():
                continue
            if _written_here(entry):
                with contextlib.suppress(OSError):
                    entry.unlink()
            elif not name.startswith("."):
                warnings.warn(
                    f"{entry}: not in the clip library's index; left as it is (the library "
                    f"deletes only files it wrote; 'dojo expert import {entry}' adds it)",
                    LibraryWarning,
                    stacklevel=2,
                )

    # -- reading --

    def _row(self, clip_id: str) -> ClipInfo:
        row = self._db.execute(
            f"SELECT {', '.join(_COLUMNS)} FROM clips WHERE id = ?", (clip_id,)
        ).fetchone()
        if row is None:
            raise ClipNotFoundError(f"no clip {clip_id!r} in the library at {self.data_dir}")
        return _row_to_info(row)

    def find_name(self, name: str) -> str | None:
        """The id of the clip with this stable name (bundled clips), if any."""
        if not name:
            return None
        row = self._db.execute("SELECT id FROM clips WHERE name = ?", (name,)).fetchone()
        return None if row is None else str(row[0])

    def resolve_id(self, text: str) -> str:
        """The id of the one clip whose id or name is ``text``, or whose id starts with it."""
        named = self.find_name(text.strip())
        if named is not None:
            return named
        text = text.strip().lower()
        exact = self._db.execute("SELECT id FROM clips WHERE id = ?", (text,)).fetchone()
        if exact:
            return str(exact[0])
        if len(text) < MIN_ID_PREFIX:
            raise ClipNotFoundError(f"no clip {text!r} (give at least {MIN_ID_PREFIX} characters)")
        hits = [
            str(r[0])
            for r in self._db.execute(
                "SELECT id FROM clips WHERE substr(id, 1, ?) = ?", (len(text), text)
            )
        ]
        if not hits:
            raise ClipNotFoundError(f"no clip {text!r} in the library at {self.data_dir}")
        if len(hits) > 1:
            raise ClipNotFoundError(f"{text!r} matches several clips: {', '.join(sorted(hits))}")
        return hits[0]

    def info(self, clip_id: str) -> ClipInfo:
        return self._row(clip_id)

    def path_of(self, clip_id: str) -> Path:
        """The clip file of a clip."""
        return self.clips_dir / self._row(clip_id).file_name

    def _read(self, clip_id: str) -> tuple[ClipFile, ClipInfo]:
        info = self._row(clip_id)
        try:
            return read_clip_file(self.clips_dir / info.file_name), info
        except ClipFileError as exc:
            # Another process may have edited the clip between our reading its row and its
            # file (the old file goes once the new row is in): read the row again, once.
            again = self._row(clip_id)
            if again.file_name == info.file_name:
                raise StoreError(f"clip {clip_id}: {exc}") from exc
        try:
            return read_clip_file(self.clips_dir / again.file_name), again
        except ClipFileError as exc:
            raise StoreError(f"clip {clip_id}: {exc}") from exc

    def get(self, clip_id: str) -> tuple[MotionClip, ClipInfo]:
        """The stored clip and its index row."""
        stored, info = self._read(clip_id)
        return stored.clip, info

    def get_source(self, clip_id: str) -> MotionClip:
        """The clip as read from its file, before trim, standardizing and mirroring."""
        stored, _ = self._read(clip_id)
        return stored.source if stored.source is not None else stored.clip

    def list(self, style: str | None = None) -> ClipInfoList:
        """Index rows, oldest first (then by title), of one style or all."""
        if style is not None:
            _check_style(style)
        query = f"SELECT {', '.join(_COLUMNS)} FROM clips"
        params: tuple[str, ...] = ()
        if style is not None:
            query += " WHERE style = ?"
            params = (style,)
        query += " ORDER BY created_at, title, id"
        return [_row_to_info(r) for r in self._db.execute(query, params)]

    def find_content(self, content_hash: str) -> str | None:
        """The id of the clip with this content hash, if any."""
        row = self._db.execute(
            "SELECT id FROM clips WHERE content_sha256 = ?", (content_hash,)
        ).fetchone()
        return None if row is None else str(row[0])

    def __len__(self) -> int:
        return int(self._db.execute("SELECT count(*) FROM clips").fetchone()[0])

    # -- writing --

    def _duplicate_of(self, content_hash: str, other_than: str | None = None) -> None:
        row = self._db.execute(
            "SELECT id, title FROM clips WHERE content_sha256 = ? AND id IS NOT ?",
            (content_hash, other_than),
        ).fetchone()
        if row is not None:
            raise DuplicateClipError(str(row[0]), str(row[1]))

    def _new_id(self, content_hash: str) -> str:
        for length in range(ID_HEX_CHARS, len(content_hash) + 1, 2):
            candidate = content_hash[:length]
            taken = self._db.execute("SELECT 1 FROM clips WHERE id = ?", (candidate,)).fetchone()
            if taken is None:
                return candidate
        raise StoreError(f"no free id for content {content_hash}")  # pragma: no cover

    def _place_file(
        self, file_name: str, clip: MotionClip, info: ClipInfo, source: MotionClip | None
    ) -> Path:
        path = self.clips_dir / file_name
        try:
            # Under the write lock, a file no row names is an orphan: replacing it is safe.
            write_clip_file(path, clip, _extra_for(info), source=source, overwrite=True)
        except ClipFileError as exc:
            raise StoreError(str(exc)) from exc
        return path

    def _insert_row(self, info: ClipInfo) -> None:
        values = info.to_dict()
        values["joint_sources"] = json.dumps(info.joint_sources, sort_keys=True)
        values["mirrored"] = int(info.mirrored)
        self._db.execute(
            f"INSERT INTO clips ({', '.join(_COLUMNS)}) VALUES ({', '.join('?' * len(_COLUMNS))})",
            tuple(values[c] for c in _COLUMNS),
        )

    def _update_row(self, info: ClipInfo) -> None:
        values = info.to_dict()
        values["joint_sources"] = json.dumps(info.joint_sources, sort_keys=True)
        values["mirrored"] = int(info.mirrored)
        cols = [c for c in _COLUMNS if c != "id"]
        self._db.execute(
            f"UPDATE clips SET {', '.join(f'{c} = ?' for c in cols)} WHERE id = ?",
            (*(values[c] for c in cols), info.id),
        )

    @staticmethod
    def _with_meta(clip: MotionClip, details: ClipDetails) -> MotionClip:
        meta: ClipMetadata = replace(
            clip.metadata, title=details.title, performer=details.performer
        )
        return replace(clip, metadata=meta)

    def add(
        self, clip: MotionClip, details: ClipDetails, *, source: MotionClip | None = None
    ) -> str:
        """Store a clip and return its id; :class:`DuplicateClipError` if its motion is in.

        ``source``: the clip as read, before trim, standardizing and mirroring, kept so that
        :meth:`update` can redo them (``details`` says which were applied).
        """
        _check_style(details.style)
        if not details.title.strip():
            raise StoreError("a clip needs a title")
        content = content_sha256(clip)
        placed: Path | None = None
        try:
            with self._write():
                self._duplicate_of(content)
                taken = self.find_name(details.name)
                if taken is not None:
                    raise StoreError(f"the name {details.name!r} is taken by clip {taken}")
                clip_id = self._new_id(content)
                now = _now()
                info = ClipInfo(
                    id=clip_id,
                    fps=float(clip.fps),
                    frames=clip.frame_count,
                    duration_s=clip.duration_s,
                    content_sha256=content,
                    created_at=now,
                    updated_at=now,
                    file_name=f"{clip_id}{CLIP_SUFFIX}",
                    revision=1,
                    **details.__dict__,
                )
                placed = self._place_file(
                    info.file_name, self._with_meta(clip, details), info, source
                )
                self._insert_row(info)
        except BaseException:
            # Nothing of a failed add stays: the row was rolled back, the file goes too.
            if placed is not None:
                with contextlib.suppress(OSError):
                    placed.unlink()
            raise
        return clip_id

    def update(
        self,
        clip_id: str,
        *,
        title: str | None = None,
        style: str | None = None,
        trim: tuple[float | None, float | None] | None = None,
        mirror: bool | None = None,
    ) -> ClipInfo:
        """Change a clip's title, style, trim (source seconds) or mirroring.

        ``None`` keeps a field as it is; ``trim=(None, None)`` removes the trim. A change of
        trim or mirroring is redone from the source clip kept in the file. The new file is
        written first and the old one deleted only after the index row is committed, so a
        failure leaves the clip as it was.
        """
        if style is not None:
            _check_style(style)
        if title is not None and not title.strip():
            raise StoreError("a clip needs a title")
        new_path: Path | None = None
        try:
            with self._write():
                old = self._row(clip_id)
                old_path = self.clips_dir / old.file_name
                try:
                    stored = read_clip_file(old_path)
                except ClipFileError as exc:
                    raise StoreError(f"clip {clip_id}: {exc}") from exc
                source = stored.source
                start_s, end_s = (old.trim_start_s, old.trim_end_s) if trim is None else trim
                mirrored = old.mirrored if mirror is None else mirror
                details = replace(
                    old.details,
                    title=old.title if title is None else title,
                    style=old.style if style is None else style,
                    trim_start_s=start_s,
                    trim_end_s=end_s,
                    mirrored=mirrored,
                )
                clip = stored.clip
                if (start_s, end_s, mirrored) != (old.trim_start_s, old.trim_end_s, old.mirrored):
                    if source is None:
                        raise StoreError(
                            f"clip {clip_id}: its file keeps no source clip, so it cannot be "
                            "trimmed or mirrored again; import the original file again instead"
                        )
                    clip = derive_clip(source, start_s=start_s, end_s=end_s, mirror=mirrored)
                    details = self._relabel_segment(details, old, source)
                content = content_sha256(clip)
                self._duplicate_of(content, other_than=clip_id)
                revision = old.revision + 1
                info = replace(
                    old,
                    **details.__dict__,
                    fps=float(clip.fps),
                    frames=clip.frame_count,
                    duration_s=clip.duration_s,
                    content_sha256=content,
                    updated_at=_now(),
                    file_name=f"{clip_id}.r{revision}{CLIP_SUFFIX}",
                    revision=revision,
                )
                new_path = self._place_file(
                    info.file_name, self._with_meta(clip, details), info, source
                )
                self._update_row(info)
        except BaseException:
            # The old file and row stay as they were; the new file goes.
            if new_path is not None:
                with contextlib.suppress(OSError):
                    new_path.unlink()
            raise
        with contextlib.suppress(OSError):
            old_path.unlink()  # an orphan if this fails; the next opening deletes it
        return info

    @staticmethod
    def _relabel_segment(details: ClipDetails, old: ClipInfo, source: MotionClip) -> ClipDetails:
        """A segment mirrored anew is named after the other side's action."""
        if details.segment_label is None or details.mirrored == old.mirrored:
            return details
        names = source.metadata.label_names
        swap = mirrored_label_ids(names)
        label = swap.get(details.segment_label, details.segment_label)
        name = names.get(label, details.segment_name)
        title = details.title
        if old.segment_name and title.endswith(old.segment_name):
            title = title[: len(title) - len(old.segment_name)] + name
        return replace(details, segment_label=label, segment_name=name, title=title)

    def remove(self, clip_id: str) -> ClipInfo:
        """Delete a clip: its row, then its file."""
        with self._write():
            info = self._row(clip_id)
            self._db.execute("DELETE FROM clips WHERE id = ?", (clip_id,))
        with contextlib.suppress(OSError):
            (self.clips_dir / info.file_name).unlink()
        return info

    # -- seeding bookkeeping (expert_db.importer.seed_from) --

    def was_seeded(self, key: str) -> bool:
        """Whether :meth:`mark_seeded` was called with ``key`` (see importer.seed_from)."""
        row = self._db.execute("SELECT 1 FROM seeded WHERE key = ?", (key,)).fetchone()
        return row is not None

    def mark_seeded(self, key: str, label: str) -> None:
        with self._write():
            self._db.execute(
                "INSERT OR REPLACE INTO seeded (key, label, seeded_at) VALUES (?, ?, ?)",
                (key, label, _now()),
            )

    def meta_value(self, key: str) -> str | None:
        row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else str(row[0])

    def set_meta_value(self, key: str, value: str) -> None:
        with self._write():
            self._db.execute("INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)", (key, value))


def clip_resolver(data_dir: str | os.PathLike[str]) -> Callable[[str], float | None]:
    """``name or id -> duration_s`` (None when no clip has it), read once from the library.

    For checks that only need to know which clips exist and how long they are (the content
    package's routine check); the library is closed again before this returns.
    """
    with ClipStore(data_dir) as store:
        durations: dict[str, float] = {}
        for info in store.list():
            durations[info.id] = info.duration_s
            if info.name:
                durations[info.name] = info.duration_s
    return durations.get
