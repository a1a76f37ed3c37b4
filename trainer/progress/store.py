"""The progress store: students and their training sessions, in one SQLite file.

The file is ``<data dir>/progress.sqlite``, in the same data folder as the clip library
(``expert_db.store.default_data_dir``: ``$DOJO_DATA_DIR``, else the platform's folder for
application data, ``~/.local/share/dojo`` on Linux). It holds students' names and records,
so a folder this module creates is made readable by its owner only (0700) and the
database file is 0600 (SQLite gives its journal the database's mode). A folder that
already exists is never changed: when other users can read it,
:attr:`ProgressStore.warnings` says so.

Sessions are only ever added: ids are never reused (``AUTOINCREMENT``) and triggers refuse
any ``UPDATE`` or ``DELETE`` of a stored session. Each write is one ``BEGIN IMMEDIATE``
transaction, which also serialises writers from several processes.

Days: a session belongs to the calendar day of its start, in UTC unless a ``tz`` is given
(:meth:`ProgressStore.best_per_day`). "The best session per day", as in the paper, is the
complete session with the highest overall similarity that day; every session stays stored.

Student names are free text typed by people: surrounding spaces are dropped, the spelling
of a student's first session is kept for display, and names match case-insensitively.
"""

from __future__ import annotations

import contextlib
import json
import math
import numbers
import os
import re
import sqlite3
import stat
import unicodedata
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, date, datetime, tzinfo
from pathlib import Path
from typing import Any, NamedTuple

from capture.skeleton import JOINT_COUNT
from expert_db.private_paths import FILE_MODE, create_private_file, make_private_folder
from expert_db.store import default_data_dir
from expert_db.transactions import write_transaction
from scoring.features import FEATURE_NAMES
from trainer.errors import TrainerError

DB_NAME = "progress.sqlite"
# Layout version of the database (PRAGMA user_version). Version 2 added each session's
# scorer and its moves' verdicts; a version 1 store is moved forward on opening (its
# sessions were scored by the paper's scorer, the only one there was, and have no moves).
STORE_VERSION = 2
SCORER_BEFORE_VERSION_2 = "paper v1"
# Waiting for another process's write transaction (a session is one small row).
LOCK_TIMEOUT_S = 30.0
MAX_NAME_CHARS = 80
LIMBS: tuple[str, ...] = FEATURE_NAMES
# Characters a name may not hold: bidirectional embeddings, overrides and isolates can make
# one name look like another on screen.
_BIDI_CONTROLS = frozenset("\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069")


class ProgressError(TrainerError):
    """The progress store cannot do what was asked; the message says why."""


class SessionNotFoundError(ProgressError):
    """No session has the id asked for."""


class UnknownStudentError(ProgressError):
    """No session of the store names this student."""


class InvalidSessionError(ProgressError, ValueError):
    """A session entry with a field out of range or of the wrong kind."""


@dataclass(frozen=True)
class MoveRecord:
    """One move's verdict as stored: its name, when (the routine's seconds), its score and
    each limb's (0-100, None where not seen), and the weakest limb."""

    name: str
    start_s: float
    end_s: float
    overall_pct: float | None
    per_limb_pct: dict[str, float | None]
    weakest_limb: str | None


@dataclass(frozen=True)
class WorstMomentRecord:
    """One of a session's worst moments, with both skeletons at its middle.

    Joints are ``(25, 3)`` world metres in ``capture.skeleton.Joint`` order; NaN for a
    joint not seen (stored as JSON null).
    """

    start_s: float
    end_s: float
    limb: str  # the weakest limb of the stretch (a FEATURE_NAMES entry)
    similarity_pct: float
    expert_joints: list[list[float]]
    student_joints: list[list[float]]


class Trend(NamedTuple):
    """What a trend follows: one routine, scored by one scorer (``SessionEntry.scorer``)."""

    routine_id: str
    scorer: str


@dataclass(frozen=True)
class SessionEntry:
    """One training session as stored (percentages 0-100; None where not measured).

    ``started_at``/``ended_at`` are timezone-aware; the store keeps and returns them in UTC.
    ``timeline`` is ``(time_s, similarity_pct)`` about once a second (NaN for a gap).
    ``session_id`` is None for a new entry and set on every entry the store returns.
    """

    student: str
    routine_id: str
    routine_title: str
    started_at: datetime
    ended_at: datetime
    complete: bool
    overall_pct: float | None
    per_limb_pct: dict[str, float | None]
    lag_ms: float | None
    timing_score_pct: float | None
    tempo_ratio: float | None
    mirror: bool
    practice_tempo: float
    recording: str | None
    worst_moments: tuple[WorstMomentRecord, ...] = ()
    timeline: tuple[tuple[float, float], ...] = ()
    scorer: str = SCORER_BEFORE_VERSION_2  # which scorer and version: "pose v1", "paper v1"
    moves: tuple[MoveRecord, ...] = ()  # each move's verdict, where the routine has moves
    session_id: int | None = None

    @property
    def trend(self) -> Trend:
        """The trend this session belongs to: scores of two scorers are never one trend."""
        return Trend(self.routine_id, self.scorer)

    @property
    def duration_s(self) -> float:
        return (self.ended_at - self.started_at).total_seconds()

    def limb_pct(self, limb: str) -> float | None:
        return self.per_limb_pct.get(limb)


class DayBest(NamedTuple):
    """The best complete session of one trend (routine and scorer) on one day."""

    day: date
    trend: Trend
    best: SessionEntry


# ----------------------------------------------------------------------------- names


def clean_student_name(name: str) -> str:
    """The name as stored: surrounding spaces dropped; :class:`ProgressError` if unusable."""
    if not isinstance(name, str):
        raise ProgressError(f"a student name must be text, got {type(name).__name__}")
    cleaned = name.strip()
    if not cleaned:
        raise ProgressError("a student name must not be empty")
    if len(cleaned) > MAX_NAME_CHARS:
        raise ProgressError(
            f"student name {cleaned[:20]!r}... is {len(cleaned)} characters; "
            f"at most {MAX_NAME_CHARS} are allowed"
        )
    for ch in cleaned:
        category = unicodedata.category(ch)
        if category in ("Cc", "Cs", "Zl", "Zp") or ch in _BIDI_CONTROLS:
            raise ProgressError(
                f"student name {cleaned!r} holds a control character (U+{ord(ch):04X}); "
                "use letters, digits, spaces and punctuation"
            )
    return cleaned


def student_key(name: str) -> str:
    """What names are matched by: NFC-normalised and case-folded."""
    return unicodedata.normalize("NFC", clean_student_name(name)).casefold()


# ----------------------------------------------------------------------------- checks


def _pct_or_none(where: str, value: float | None) -> float | None:
    if value is None:
        return None
    number = _number(where, value)
    if math.isnan(number):
        return None  # an unmeasured score (scoring reports NaN for a limb never seen)
    if not 0.0 <= number <= 100.0:
        raise InvalidSessionError(f"{where} must be a percentage 0-100, got {number:g}")
    return number


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InvalidSessionError(f"{where} must be a number, got {value!r}")
    number = float(value)
    if math.isinf(number):
        raise InvalidSessionError(f"{where} must be finite, got {number}")
    return number


# A scorer label: a name and its version, as ``scoring.scorers.Scorer.label`` writes it.
_SCORER_LABEL = re.compile(r"[a-z][a-z0-9_-]* v[0-9]+")


def _scorer_label(label: object) -> str:
    if not isinstance(label, str) or not _SCORER_LABEL.fullmatch(label):
        raise InvalidSessionError(
            f"scorer must be a scorer's name and version such as 'pose v1', got {label!r}"
        )
    return label


def _finite_or_none(where: str, value: float | None) -> float | None:
    if value is None:
        return None
    number = _number(where, value)
    return None if math.isnan(number) else number


def _utc(where: str, value: datetime) -> datetime:
    if not isinstance(value, datetime):
        raise InvalidSessionError(f"{where} must be a datetime, got {value!r}")
    if value.tzinfo is None or value.utcoffset() is None:
        raise InvalidSessionError(f"{where} must be timezone-aware (UTC), got {value}")
    return value.astimezone(UTC)


def _iso(moment: datetime) -> str:
    """One fixed-width UTC form, so that text order is time order in SQL."""
    return moment.astimezone(UTC).isoformat(timespec="microseconds")


def _joints_json(where: str, joints: Sequence[Sequence[float]]) -> list[list[float | None]]:
    try:
        rows = [list(row) for row in joints]
    except TypeError as exc:
        raise InvalidSessionError(f"{where} must be ({JOINT_COUNT}, 3) numbers") from exc
    if len(rows) != JOINT_COUNT or any(len(r) != 3 for r in rows):
        shape = f"{len(rows)} rows of {sorted({len(r) for r in rows})}"
        raise InvalidSessionError(f"{where} must be ({JOINT_COUNT}, 3) numbers, got {shape}")
    out: list[list[float | None]] = []
    for j, row in enumerate(rows):
        values = [_number(f"{where}[{j}]", v) for v in row]
        out.append([None if math.isnan(v) else v for v in values])
    return out


def _moment_json(index: int, m: WorstMomentRecord) -> dict[str, Any]:
    where = f"worst_moments[{index}]"
    if not isinstance(m, WorstMomentRecord):
        raise InvalidSessionError(f"{where} must be a WorstMomentRecord, got {m!r}")
    start = _number(f"{where}.start_s", m.start_s)
    end = _number(f"{where}.end_s", m.end_s)
    if math.isnan(start) or math.isnan(end) or end < start:
        raise InvalidSessionError(f"{where}: needs start_s <= end_s, got {start:g}, {end:g}")
    if m.limb not in LIMBS:
        raise InvalidSessionError(f"{where}.limb {m.limb!r} is not one of {', '.join(LIMBS)}")
    pct = _pct_or_none(f"{where}.similarity_pct", m.similarity_pct)
    return {
        "start_s": start,
        "end_s": end,
        "limb": m.limb,
        "similarity_pct": pct,
        "expert_joints": _joints_json(f"{where}.expert_joints", m.expert_joints),
        "student_joints": _joints_json(f"{where}.student_joints", m.student_joints),
    }


def _move_json(index: int, m: MoveRecord) -> dict[str, Any]:
    where = f"moves[{index}]"
    if not isinstance(m, MoveRecord):
        raise InvalidSessionError(f"{where} must be a MoveRecord, got {m!r}")
    if not isinstance(m.name, str) or not m.name.strip():
        raise InvalidSessionError(f"{where}.name must be a non-empty string, got {m.name!r}")
    start = _number(f"{where}.start_s", m.start_s)
    end = _number(f"{where}.end_s", m.end_s)
    if math.isnan(start) or math.isnan(end) or end < start:
        raise InvalidSessionError(f"{where}: needs start_s <= end_s, got {start:g}, {end:g}")
    if m.weakest_limb is not None and m.weakest_limb not in LIMBS:
        raise InvalidSessionError(f"{where}.weakest_limb {m.weakest_limb!r} is not a limb")
    return {
        "name": m.name,
        "start_s": start,
        "end_s": end,
        "overall_pct": _pct_or_none(f"{where}.overall_pct", m.overall_pct),
        "per_limb_pct": {
            limb: _pct_or_none(f"{where}.per_limb_pct[{limb}]", m.per_limb_pct.get(limb))
            for limb in LIMBS
        },
        "weakest_limb": m.weakest_limb,
    }


def _timeline_json(points: Sequence[tuple[float, float]]) -> list[list[float | None]]:
    out: list[list[float | None]] = []
    last = -math.inf
    for i, point in enumerate(points):
        try:
            t_raw, pct_raw = point
        except (TypeError, ValueError) as exc:
            raise InvalidSessionError(
                f"timeline[{i}] must be (time_s, pct), got {point!r}"
            ) from exc
        t = _number(f"timeline[{i}] time", t_raw)
        if math.isnan(t) or t < last:
            raise InvalidSessionError(f"timeline[{i}]: times must rise, got {t:g} after {last:g}")
        last = t
        out.append([t, _pct_or_none(f"timeline[{i}] similarity", pct_raw)])
    return out


def _row_values(entry: SessionEntry) -> dict[str, Any]:
    """The columns of a new session row, every field checked."""
    if not isinstance(entry, SessionEntry):
        raise InvalidSessionError(f"expected a SessionEntry, got {type(entry).__name__}")
    if entry.session_id is not None:
        raise InvalidSessionError(
            f"this entry is already stored as session {entry.session_id}; a session is added once"
        )
    if not isinstance(entry.routine_id, str) or not entry.routine_id.strip():
        raise InvalidSessionError("routine_id must be a non-empty string")
    if not isinstance(entry.routine_title, str):
        raise InvalidSessionError("routine_title must be a string")
    started = _utc("started_at", entry.started_at)
    ended = _utc("ended_at", entry.ended_at)
    if ended < started:
        raise InvalidSessionError(f"ended_at {ended} is before started_at {started}")
    unknown = sorted(set(entry.per_limb_pct) - set(LIMBS))
    if unknown:
        raise InvalidSessionError(
            f"per_limb_pct has unknown limb(s) {', '.join(unknown)}; expected {', '.join(LIMBS)}"
        )
    tempo = _number("practice_tempo", entry.practice_tempo)
    if not tempo > 0:
        raise InvalidSessionError(f"practice_tempo must be above 0, got {tempo:g}")
    tempo_ratio = _finite_or_none("tempo_ratio", entry.tempo_ratio)
    if tempo_ratio is not None and not tempo_ratio > 0:
        raise InvalidSessionError(f"tempo_ratio must be above 0, got {tempo_ratio:g}")
    if entry.recording is not None and not isinstance(entry.recording, str):
        raise InvalidSessionError("recording must be a path as text or None")
    values: dict[str, Any] = {
        "routine_id": entry.routine_id.strip(),
        "routine_title": entry.routine_title,
        "started_at": _iso(started),
        "ended_at": _iso(ended),
        "complete": int(bool(entry.complete)),
        "overall_pct": _pct_or_none("overall_pct", entry.overall_pct),
        "lag_ms": _finite_or_none("lag_ms", entry.lag_ms),
        "timing_score_pct": _pct_or_none("timing_score_pct", entry.timing_score_pct),
        "tempo_ratio": tempo_ratio,
        "mirror": int(bool(entry.mirror)),
        "practice_tempo": tempo,
        "recording": entry.recording,
        "worst_moments": json.dumps(
            [_moment_json(i, m) for i, m in enumerate(entry.worst_moments)], allow_nan=False
        ),
        "timeline": json.dumps(_timeline_json(entry.timeline), allow_nan=False),
        "scorer": _scorer_label(entry.scorer),
        "moves": json.dumps([_move_json(i, m) for i, m in enumerate(entry.moves)], allow_nan=False),
    }
    for limb in LIMBS:
        values[f"{limb}_pct"] = _pct_or_none(f"per_limb_pct[{limb}]", entry.per_limb_pct.get(limb))
    return values


# ----------------------------------------------------------------------------- schema

_LIMB_COLUMNS = tuple(f"{limb}_pct" for limb in LIMBS)
_SESSION_COLUMNS = (
    "routine_id",
    "routine_title",
    "started_at",
    "ended_at",
    "complete",
    "overall_pct",
    *_LIMB_COLUMNS,
    "lag_ms",
    "timing_score_pct",
    "tempo_ratio",
    "mirror",
    "practice_tempo",
    "recording",
    "worst_moments",
    "timeline",
    "scorer",
    "moves",
)
_KEPT = "RAISE(ABORT, 'a stored session is never changed or deleted')"
_SCHEMA: tuple[str, ...] = (
    """CREATE TABLE students (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL,
    name_key TEXT NOT NULL UNIQUE,
    created_at TEXT NOT NULL
)""",
    f"""CREATE TABLE sessions (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    student_id INTEGER NOT NULL REFERENCES students (id),
    routine_id TEXT NOT NULL,
    routine_title TEXT NOT NULL,
    started_at TEXT NOT NULL,
    ended_at TEXT NOT NULL,
    complete INTEGER NOT NULL CHECK (complete IN (0, 1)),
    overall_pct REAL,
    {", ".join(f"{c} REAL" for c in _LIMB_COLUMNS)},
    lag_ms REAL,
    timing_score_pct REAL,
    tempo_ratio REAL,
    mirror INTEGER NOT NULL CHECK (mirror IN (0, 1)),
    practice_tempo REAL NOT NULL,
    recording TEXT,
    worst_moments TEXT NOT NULL,
    timeline TEXT NOT NULL,
    stored_at TEXT NOT NULL,
    scorer TEXT NOT NULL,
    moves TEXT NOT NULL
)""",
    "CREATE INDEX sessions_by_student ON sessions (student_id, routine_id, started_at)",
    f"CREATE TRIGGER sessions_kept_update BEFORE UPDATE ON sessions BEGIN SELECT {_KEPT}; END",
    f"CREATE TRIGGER sessions_kept_delete BEFORE DELETE ON sessions BEGIN SELECT {_KEPT}; END",
)
_SELECT = (
    f"SELECT sessions.id, students.name, {', '.join('sessions.' + c for c in _SESSION_COLUMNS)} "
    "FROM sessions JOIN students ON students.id = sessions.student_id"
)


def _nan_if_none(value: float | None) -> float:
    return math.nan if value is None else float(value)


def _joints_from_json(rows: list[list[float | None]]) -> list[list[float]]:
    return [[_nan_if_none(v) for v in row] for row in rows]


def _row_to_entry(row: sqlite3.Row) -> SessionEntry:
    v = dict(row)
    return _entry_from_values(v, v["name"], int(v["id"]))


def _entry_from_values(v: Mapping[str, Any], student: str, session_id: int | None) -> SessionEntry:
    """An entry from its columns (:func:`_row_values`)."""
    moments = tuple(
        WorstMomentRecord(
            start_s=m["start_s"],
            end_s=m["end_s"],
            limb=m["limb"],
            similarity_pct=_nan_if_none(m["similarity_pct"]),
            expert_joints=_joints_from_json(m["expert_joints"]),
            student_joints=_joints_from_json(m["student_joints"]),
        )
        for m in json.loads(v["worst_moments"])
    )
    timeline = tuple((float(t), _nan_if_none(p)) for t, p in json.loads(v["timeline"]))
    return SessionEntry(
        student=student,
        routine_id=v["routine_id"],
        routine_title=v["routine_title"],
        started_at=datetime.fromisoformat(v["started_at"]),
        ended_at=datetime.fromisoformat(v["ended_at"]),
        complete=bool(v["complete"]),
        overall_pct=v["overall_pct"],
        per_limb_pct={limb: v[f"{limb}_pct"] for limb in LIMBS},
        lag_ms=v["lag_ms"],
        timing_score_pct=v["timing_score_pct"],
        tempo_ratio=v["tempo_ratio"],
        mirror=bool(v["mirror"]),
        practice_tempo=v["practice_tempo"],
        recording=v["recording"],
        worst_moments=moments,
        timeline=timeline,
        scorer=v["scorer"],
        moves=tuple(
            MoveRecord(
                m["name"],
                m["start_s"],
                m["end_s"],
                m["overall_pct"],
                dict(m["per_limb_pct"]),
                m["weakest_limb"],
            )
            for m in json.loads(v["moves"])
        ),
        session_id=session_id,
    )


# A session kept outside the store (it could not be written), to be added later.
ENTRY_FILE_FORMAT = "dojo.session-entry"
ENTRY_FILE_VERSION = 1


def entry_to_json(entry: SessionEntry) -> str:
    """A new session as a JSON document that :func:`entry_from_json` reads back exactly
    as :meth:`ProgressStore.add_session` would store it (every field checked)."""
    document = {
        "format": ENTRY_FILE_FORMAT,
        "version": ENTRY_FILE_VERSION,
        "student": clean_student_name(entry.student),
        "columns": _row_values(entry),
    }
    return json.dumps(document, indent=1, allow_nan=False) + "\n"


def entry_from_json(text: str, where: str) -> SessionEntry:
    """The session of an :func:`entry_to_json` document; :class:`InvalidSessionError`
    naming ``where`` and what is wrong."""
    try:
        document = json.loads(text)
        if document.get("format") != ENTRY_FILE_FORMAT:
            raise InvalidSessionError(f"{where}: not a kept session (format {ENTRY_FILE_FORMAT!r})")
        if document.get("version") != ENTRY_FILE_VERSION:
            raise InvalidSessionError(
                f"{where}: kept-session version {document.get('version')!r}; this program reads "
                f"version {ENTRY_FILE_VERSION}"
            )
        columns = document["columns"]
        missing = [c for c in _SESSION_COLUMNS if c not in columns]
        if missing:
            raise InvalidSessionError(f"{where}: missing field(s) {', '.join(missing)}")
        entry = _entry_from_values(columns, str(document["student"]), None)
    except InvalidSessionError:
        raise
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise InvalidSessionError(f"{where}: not a readable kept session ({exc})") from exc
    _row_values(entry)  # every field as the store checks it
    return entry


def _rank(entry: SessionEntry) -> tuple[float, datetime, int]:
    """Sort key for "best": highest overall, then the earlier session (then the lower id)."""
    overall = -math.inf if entry.overall_pct is None else entry.overall_pct
    return (-overall, entry.started_at, entry.session_id or 0)


def _scored(entry: SessionEntry) -> bool:
    return entry.complete and entry.overall_pct is not None


def best_by_day(entries: Sequence[SessionEntry], tz: tzinfo = UTC) -> list[DayBest]:
    """Per day (of the start, in ``tz``) and trend (routine and scorer), the best complete
    scored session.

    The best has the highest overall score (the earlier session on a tie); the result is
    in (day, routine id, scorer) order. Incomplete or unscored sessions are left out.
    """
    best: dict[tuple[date, Trend], SessionEntry] = {}
    for entry in entries:
        if not _scored(entry):
            continue
        key = (entry.started_at.astimezone(tz).date(), entry.trend)
        held = best.get(key)
        if held is None or _rank(entry) < _rank(held):
            best[key] = entry
    return [DayBest(day, trend, best[(day, trend)]) for day, trend in sorted(best)]


# ----------------------------------------------------------------------------- files


def _prepare_folder(folder: Path) -> list[str]:
    """Create the folder 0700 if missing; a warning for an existing one others can read."""
    try:
        if make_private_folder(folder):
            return []
        mode = stat.S_IMODE(folder.stat().st_mode)
    except NotADirectoryError as exc:
        raise ProgressError(str(exc)) from None
    except OSError as exc:
        raise ProgressError(f"{folder}: cannot create the data folder ({exc})") from exc
    if mode & 0o077:
        return [
            f"{folder} can be read by other users (mode {mode:04o}); it holds students' "
            f"names and records: consider `chmod 700 {folder}`"
        ]
    return []


def _private_file(path: Path) -> None:
    """Create the database file 0600 before SQLite opens it (SQLite would use the umask);
    one of ours found looser is set back to 0600."""
    try:
        created = create_private_file(path)
    except OSError as exc:
        raise ProgressError(f"{path}: cannot create the progress store ({exc})") from exc
    try:
        if not created and stat.S_IMODE(path.stat().st_mode) & 0o077:
            os.chmod(path, FILE_MODE)  # our own file: kept owner-only
    except OSError as exc:
        raise ProgressError(f"{path}: cannot make the progress store private ({exc})") from exc


# ----------------------------------------------------------------------------- the store


class ProgressStore:
    """Students and sessions in ``<data dir>/progress.sqlite``; open with :meth:`open`."""

    def __init__(self, data_dir: Path, db: sqlite3.Connection, warnings: Sequence[str]) -> None:
        self.data_dir = data_dir
        self._db = db
        self.warnings: tuple[str, ...] = tuple(warnings)

    @classmethod
    def open(cls, data_dir: Path | str | None = None, *, create: bool = True) -> ProgressStore:
        """The store of ``data_dir`` (default: the library's data folder).

        Created (folder and file) if missing, unless ``create`` is False: then a missing
        store is a :class:`ProgressError` and nothing is made (for commands that only read).
        """
        folder = Path(data_dir).expanduser() if data_dir is not None else default_data_dir()
        path = folder / DB_NAME
        if not create and not path.is_file():
            raise ProgressError(
                f"no progress store at {path}: no session has been recorded there yet "
                "(`dojo train` records them; --data-dir picks another data folder)"
            )
        warnings = _prepare_folder(folder)
        _private_file(path)
        try:
            db = sqlite3.connect(path, timeout=LOCK_TIMEOUT_S, isolation_level=None)
        except sqlite3.Error as exc:
            raise ProgressError(f"{path}: cannot open the progress store ({exc})") from exc
        db.row_factory = sqlite3.Row
        store = cls(folder, db, warnings)
        try:
            db.execute("PRAGMA foreign_keys = ON")
            store._open_schema()
        except sqlite3.DatabaseError as exc:
            db.close()
            raise ProgressError(f"{path}: is not a usable progress store ({exc})") from exc
        except BaseException:
            db.close()
            raise
        return store

    @property
    def path(self) -> Path:
        return self.data_dir / DB_NAME

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> ProgressStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _open_schema(self) -> None:
        with self._write():
            version = int(self._db.execute("PRAGMA user_version").fetchone()[0])
            if version == STORE_VERSION:
                return
            if version == 1:
                # ADD COLUMN changes no row, so the kept-sessions triggers do not fire.
                self._db.execute(
                    "ALTER TABLE sessions ADD COLUMN scorer TEXT NOT NULL "
                    f"DEFAULT '{SCORER_BEFORE_VERSION_2}'"
                )
                self._db.execute("ALTER TABLE sessions ADD COLUMN moves TEXT NOT NULL DEFAULT '[]'")
                self._db.execute(f"PRAGMA user_version = {STORE_VERSION}")
                return
            if version != 0:
                raise ProgressError(
                    f"{self.path}: progress store version {version}; this program reads "
                    f"version {STORE_VERSION} (was it written by a newer program?)"
                )
            tables = self._db.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]
            if tables:
                raise ProgressError(
                    f"{self.path}: holds other tables and no progress store version; "
                    "it is not a progress store"
                )
            for statement in _SCHEMA:
                self._db.execute(statement)
            self._db.execute(f"PRAGMA user_version = {STORE_VERSION}")

    def _write(self) -> contextlib.AbstractContextManager[None]:
        """One write transaction: commits on success, rolls back on any exception."""
        return write_transaction(
            self._db, str(self.path), "the progress store is busy", ProgressError
        )

    # -- writing --

    def add_session(self, entry: SessionEntry) -> int:
        """Store a new session (and its student, the first time); returns its id."""
        values = _row_values(entry)
        name = clean_student_name(entry.student)
        key = student_key(name)
        now = _iso(datetime.now(UTC))
        with self._write():
            row = self._db.execute("SELECT id FROM students WHERE name_key = ?", (key,)).fetchone()
            if row is None:
                cursor = self._db.execute(
                    "INSERT INTO students (name, name_key, created_at) VALUES (?, ?, ?)",
                    (name, key, now),
                )
                student_id = cursor.lastrowid
            else:
                student_id = int(row[0])
            columns = ("student_id", *_SESSION_COLUMNS, "stored_at")
            params = (student_id, *(values[c] for c in _SESSION_COLUMNS), now)
            cursor = self._db.execute(
                f"INSERT INTO sessions ({', '.join(columns)}) "
                f"VALUES ({', '.join('?' for _ in columns)})",
                params,
            )
            session_id = cursor.lastrowid
        assert session_id is not None
        return int(session_id)

    # -- reading --

    def session(self, session_id: int) -> SessionEntry:
        """The session with this id; :class:`SessionNotFoundError` if there is none."""
        if isinstance(session_id, bool) or not isinstance(session_id, int):
            raise SessionNotFoundError(f"a session id is a whole number, got {session_id!r}")
        row = self._db.execute(f"{_SELECT} WHERE sessions.id = ?", (session_id,)).fetchone()
        if row is None:
            last = self._db.execute("SELECT max(id) FROM sessions").fetchone()[0]
            known = "the store has no sessions yet" if last is None else f"ids go up to {last}"
            raise SessionNotFoundError(f"no session {session_id} in {self.path} ({known})")
        return _row_to_entry(row)

    def sessions(
        self,
        student: str | None = None,
        routine_id: str | None = None,
        since: datetime | None = None,
        until: datetime | None = None,
        scorer: str | None = None,
    ) -> list[SessionEntry]:
        """Sessions in start order; ``since`` inclusive, ``until`` exclusive (on the start);
        ``scorer`` (a ``SessionEntry.scorer`` label) keeps only that scorer's.

        An unknown student has no sessions (see :meth:`student_name` to tell them apart).
        """
        where: list[str] = []
        params: list[Any] = []
        if student is not None:
            where.append("students.name_key = ?")
            params.append(student_key(student))
        if routine_id is not None:
            where.append("sessions.routine_id = ?")
            params.append(routine_id)
        if scorer is not None:
            where.append("sessions.scorer = ?")
            params.append(scorer)
        if since is not None:
            where.append("sessions.started_at >= ?")
            params.append(_iso(_utc("since", since)))
        if until is not None:
            where.append("sessions.started_at < ?")
            params.append(_iso(_utc("until", until)))
        clause = f" WHERE {' AND '.join(where)}" if where else ""
        rows = self._db.execute(
            f"{_SELECT}{clause} ORDER BY sessions.started_at, sessions.id", params
        ).fetchall()
        return [_row_to_entry(r) for r in rows]

    def students(self) -> list[str]:
        """Every student's name (as first spelled), in case-insensitive order."""
        rows = self._db.execute("SELECT name FROM students ORDER BY name_key, id").fetchall()
        return [str(r[0]) for r in rows]

    def student_name(self, name: str) -> str:
        """The stored spelling of a student's name; :class:`UnknownStudentError` if none."""
        key = student_key(name)
        row = self._db.execute("SELECT name FROM students WHERE name_key = ?", (key,)).fetchone()
        if row is None:
            known = self.students()
            hint = f"students: {', '.join(known)}" if known else "the store has no students yet"
            raise UnknownStudentError(f"no student {name.strip()!r} in {self.path} ({hint})")
        return str(row[0])

    def best_per_day(
        self,
        student: str,
        routine_id: str | None = None,
        tz: tzinfo = UTC,
        scorer: str | None = None,
    ) -> list[DayBest]:
        """Per day (of the start, in ``tz``) and trend, the best complete session.

        In (day, routine id, scorer) order. Days with only incomplete or unscored sessions
        are left out: a trend shows what a student finished.
        """
        found = self.sessions(student=student, routine_id=routine_id, scorer=scorer)
        return best_by_day(found, tz)

    def previous_best(
        self, student: str, routine_id: str, before: datetime, scorer: str | None = None
    ) -> SessionEntry | None:
        """The best complete session of this routine (by ``scorer``, when given) started
        before ``before``, if any."""
        earlier = [
            e
            for e in self.sessions(
                student=student, routine_id=routine_id, until=before, scorer=scorer
            )
            if _scored(e)
        ]
        return min(earlier, key=_rank) if earlier else None
