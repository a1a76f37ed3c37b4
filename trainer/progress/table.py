"""Stored sessions as rows: for a spreadsheet (CSV with a header row) and for scripts (JSON).

One row per session, the same columns everywhere (``dojo sessions``, ``dojo progress
--csv``, ``dojo dashboard --csv``): when (UTC), who, which routine, which scorer scored it,
whether it was finished, the overall and per-limb percentages, the timing. A value the
session did not measure is empty in CSV and null in JSON. Pure: text out, no files.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from typing import Any

from scoring.features import FEATURE_NAMES
from trainer.progress.store import ProgressStore, SessionEntry

# (column, what it holds): the header row's names, with their units in them.
SESSION_COLUMNS: tuple[tuple[str, str], ...] = (
    ("session_id", "the session's id (dojo report ID)"),
    ("started_at_utc", "when it started, ISO 8601 in UTC"),
    ("date_utc", "the day it started (UTC)"),
    ("student", "the student's name"),
    ("routine_id", "the routine's stable name"),
    ("routine_title", "the routine's title"),
    ("scorer", "the scorer and its version (scores of two scorers are not compared)"),
    ("complete", "true when the routine was finished"),
    ("overall_pct", "overall similarity, 0-100"),
    *(
        (f"{limb}_pct", f"the {limb.replace('_', ' ')}'s similarity, 0-100")
        for limb in FEATURE_NAMES
    ),
    ("timing_score_pct", "timing score, 0-100"),
    ("lag_ms", "the student's lag behind the expert, ms (negative: early)"),
    ("practice_tempo", "the session's practice speed (1 full speed)"),
    ("duration_s", "how long the session ran, s"),
)
COLUMN_NAMES: tuple[str, ...] = tuple(name for name, _ in SESSION_COLUMNS)


def _rounded(value: float | None, digits: int) -> float | None:
    return None if value is None else round(float(value), digits)


def session_row(entry: SessionEntry) -> dict[str, Any]:
    """One session's row (``COLUMN_NAMES`` keys; None where not measured)."""
    started = entry.started_at
    row: dict[str, Any] = {
        "session_id": entry.session_id,
        "started_at_utc": started.isoformat(),
        "date_utc": started.date().isoformat(),
        "student": entry.student,
        "routine_id": entry.routine_id,
        "routine_title": entry.routine_title,
        "scorer": entry.scorer,
        "complete": entry.complete,
        "overall_pct": _rounded(entry.overall_pct, 2),
    }
    for limb in FEATURE_NAMES:
        row[f"{limb}_pct"] = _rounded(entry.limb_pct(limb), 2)
    row["timing_score_pct"] = _rounded(entry.timing_score_pct, 2)
    row["lag_ms"] = _rounded(entry.lag_ms, 1)
    row["practice_tempo"] = entry.practice_tempo
    row["duration_s"] = round(entry.duration_s, 1)
    return row


def session_rows(entries: Sequence[SessionEntry]) -> list[dict[str, Any]]:
    return [session_row(e) for e in entries]


def rows_csv(rows: Sequence[dict[str, Any]]) -> str:
    """The rows as CSV: a header row of ``COLUMN_NAMES``, then one line a session (empty
    cells where not measured; ``true``/``false`` for the flag)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(COLUMN_NAMES)
    for row in rows:
        writer.writerow([_cell(row[name]) for name in COLUMN_NAMES])
    return out.getvalue()


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def student_rows(store: ProgressStore) -> list[dict[str, Any]]:
    """Each student: their name, how many sessions they have, the first and the latest."""
    out = []
    for name in store.students():
        entries = store.sessions(name)
        out.append(
            {
                "student": name,
                "sessions": len(entries),
                "complete_sessions": sum(e.complete for e in entries),
                "first_utc": entries[0].started_at.isoformat() if entries else None,
                "latest_utc": entries[-1].started_at.isoformat() if entries else None,
            }
        )
    return out
