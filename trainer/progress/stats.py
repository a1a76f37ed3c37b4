"""The figures the progress page and the dashboard show, from stored sessions (no I/O).

Days and weeks are UTC calendar days and ISO weeks (Monday to Sunday) of a session's start,
as in :mod:`trainer.progress.store`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, date, datetime, time, timedelta

from trainer.errors import UserError
from trainer.progress.store import LIMBS, DayBest, SessionEntry, Trend

_WEEK = re.compile(r"(\d{4})-W(\d{2})")


def utc_midnight(day: date) -> datetime:
    return datetime.combine(day, time(0, 0), tzinfo=UTC)


def days_between(first: date, last: date) -> list[date]:
    """Every day from ``first`` to ``last``, both included."""
    return [first + timedelta(days=i) for i in range((last - first).days + 1)]


def week_label(day: date) -> str:
    """The ISO week holding ``day``, as ``YYYY-Www``."""
    year, week, _ = day.isocalendar()
    return f"{year}-W{week:02d}"


def parse_week(text: str) -> date:
    """The Monday of an ISO week given as ``YYYY-Www``; :class:`UserError` otherwise."""
    match = _WEEK.fullmatch(text.strip())
    if match is None:
        raise UserError(f"--week {text!r}: expected an ISO week as YYYY-Www, e.g. 2024-W07")
    year, week = int(match.group(1)), int(match.group(2))
    try:
        return date.fromisocalendar(year, week, 1)
    except ValueError:
        weeks = date(year, 12, 28).isocalendar()[1] if 1 <= year <= 9999 else 0
        raise UserError(
            f"--week {text!r}: {year} has ISO weeks 01 to {weeks:02d}"
            if weeks
            else f"--week {text!r}: no such year"
        ) from None


def scored(entry: SessionEntry) -> bool:
    """A finished session with an overall score: what trends and bests are made of."""
    return entry.complete and entry.overall_pct is not None


def best_of(entries: Sequence[SessionEntry]) -> SessionEntry | None:
    """The best complete session (the earlier one on a tie), or None."""
    done = [e for e in entries if scored(e)]
    if not done:
        return None
    return min(done, key=lambda e: (-(e.overall_pct or 0.0), e.started_at, e.session_id or 0))


@dataclass(frozen=True)
class WeakLimb:
    limb: str
    mean_pct: float
    sessions: int


def weakest_limb(entries: Sequence[SessionEntry]) -> WeakLimb | None:
    """The limb with the lowest mean score over the complete sessions that measured it.

    None when no complete session measured any limb; a tie goes to the first limb in
    ``FEATURE_NAMES`` order.
    """
    sums = dict.fromkeys(LIMBS, 0.0)
    counts = dict.fromkeys(LIMBS, 0)
    for entry in entries:
        if not entry.complete:
            continue
        for limb in LIMBS:
            value = entry.per_limb_pct.get(limb)
            if value is not None and math.isfinite(value):
                sums[limb] += value
                counts[limb] += 1
    means = [(sums[k] / counts[k], i, k) for i, k in enumerate(LIMBS) if counts[k]]
    if not means:
        return None
    mean, _, limb = min(means)
    return WeakLimb(limb, mean, counts[limb])


@dataclass(frozen=True)
class RoutineWeek:
    """One routine of one student in one week, against the latest earlier week."""

    routine_id: str
    title: str
    sessions: int
    complete: int
    best: SessionEntry | None
    earlier_week: str | None  # the latest earlier ISO week with a complete session
    earlier_best_pct: float | None

    @property
    def change(self) -> float | None:
        if self.best is None or self.best.overall_pct is None or self.earlier_best_pct is None:
            return None
        return self.best.overall_pct - self.earlier_best_pct


def routine_week(
    routine_id: str,
    this_week: Sequence[SessionEntry],
    before: Sequence[SessionEntry],
    title: str | None = None,
) -> RoutineWeek:
    """The week's sessions of one routine and its best, beside the latest earlier week's best.

    ``before`` holds the routine's sessions (of the same scorer) that started before the
    week; ``title`` is shown for it (default: the week's latest title of the routine).
    """
    earlier = [e for e in before if scored(e)]
    earlier_week: str | None = None
    earlier_pct: float | None = None
    if earlier:
        last = max(e.started_at for e in earlier)
        earlier_week = week_label(last.astimezone(UTC).date())
        same = [
            e for e in earlier if week_label(e.started_at.astimezone(UTC).date()) == earlier_week
        ]
        best_then = best_of(same)
        earlier_pct = None if best_then is None else best_then.overall_pct
    if title is None:
        title = this_week[-1].routine_title if this_week else routine_id
    return RoutineWeek(
        routine_id=routine_id,
        title=title or routine_id,
        sessions=len(this_week),
        complete=sum(1 for e in this_week if e.complete),
        best=best_of(this_week),
        earlier_week=earlier_week,
        earlier_best_pct=earlier_pct,
    )


def routine_titles(entries: Sequence[SessionEntry]) -> dict[Trend, str]:
    """Trend (routine and scorer) -> the routine's latest title (the id when a title is
    empty), in first-seen order; with the scorer after it where the entries hold scores of
    more than one scorer, so two trends of one routine read apart."""
    titles: dict[Trend, str] = {}
    for entry in entries:
        titles[entry.trend] = entry.routine_title or entry.routine_id
    if len({trend.scorer for trend in titles}) > 1:
        titles = {trend: f"{title} ({trend.scorer})" for trend, title in titles.items()}
    return titles


def series_by_routine(bests: Sequence[DayBest]) -> dict[Trend, list[tuple[date, float]]]:
    """Trend -> (day, best overall %) in day order."""
    out: dict[Trend, list[tuple[date, float]]] = {}
    for b in bests:
        assert b.best.overall_pct is not None  # best_by_day keeps scored sessions only
        out.setdefault(b.trend, []).append((b.day, b.best.overall_pct))
    return out
