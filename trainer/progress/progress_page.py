"""The student's progress page (``dojo progress --student NAME [--weeks N]``).

Over the last N weeks up to today (UTC days): the best similarity of each day per
routine (the day's best complete session, as in the paper), each limb's trend per
routine, and the sessions of each day (finished and stopped early).
"""

from __future__ import annotations

from datetime import UTC, date, datetime, timedelta
from pathlib import Path

from trainer.errors import UserError
from trainer.progress import charts
from trainer.progress.files import report_folder, slug, write_page
from trainer.progress.html import (
    change_text,
    esc,
    figure,
    limb_label,
    note,
    page,
    pct_html,
    table,
)
from trainer.progress.stats import (
    days_between,
    routine_titles,
    series_by_routine,
    utc_midnight,
    weakest_limb,
)
from trainer.progress.store import LIMBS, ProgressStore, SessionEntry, Trend, best_by_day

DEFAULT_WEEKS = 4
MAX_WEEKS = 520


def check_weeks(weeks: int) -> int:
    if not 1 <= weeks <= MAX_WEEKS:
        raise UserError(f"--weeks {weeks}: give a number of weeks from 1 to {MAX_WEEKS}")
    return weeks


def _summary(name: str, entries: list[SessionEntry], first: date, last: date) -> list[str]:
    days = {e.started_at.date() for e in entries}
    done = sum(1 for e in entries if e.complete)
    parts = [
        f"<h1>Progress: {esc(name)}</h1>",
        f'<p class="sub">{esc(first.isoformat())} to {esc(last.isoformat())} '
        f"({(last - first).days + 1} days, in UTC)</p>",
        f"<p>{len(entries)} session{'s' if len(entries) != 1 else ''} "
        f"({done} complete) on {len(days)} day{'s' if len(days) != 1 else ''}.</p>",
    ]
    weak = weakest_limb(entries)
    if weak is not None:
        parts.append(
            f"<p>The limb to work on: <strong>{esc(limb_label(weak.limb))}</strong> "
            f"(mean {pct_html(weak.mean_pct)} over {weak.sessions} complete sessions).</p>"
        )
    return parts


def _routine_table(entries: list[SessionEntry], titles: dict[Trend, str]) -> list[str]:
    rows = []
    for trend, title in titles.items():
        mine = [e for e in entries if e.trend == trend]
        bests = best_by_day(mine)
        first_pct = bests[0].best.overall_pct if bests else None
        last_pct = bests[-1].best.overall_pct if bests else None
        top = max((b.best.overall_pct or 0.0 for b in bests), default=None)
        change = (
            last_pct - first_pct
            if len(bests) > 1 and first_pct is not None and last_pct is not None
            else None
        )
        rows.append(
            [
                esc(title),
                f"{sum(1 for e in mine if e.complete)} of {len(mine)}",
                str(len(bests)),
                pct_html(first_pct),
                pct_html(last_pct),
                esc(change_text(change)) if len(bests) > 1 else "one day only" if bests else "-",
                pct_html(top),
            ]
        )
    headers = ["routine", "complete", "days", "first day", "latest day", "change", "best"]
    return ["<h2>Routines</h2>", table(headers, rows, numeric={1, 2})]


def progress_sessions(
    store: ProgressStore, student: str, weeks: int, today: date
) -> tuple[str, list[SessionEntry], date, date]:
    """The student's stored name and sessions of the ``weeks`` weeks ending ``today``
    (UTC days), with that span's first and last day."""
    name = store.student_name(student)
    first = today - timedelta(days=7 * weeks - 1)
    entries = store.sessions(
        name, since=utc_midnight(first), until=utc_midnight(today) + timedelta(days=1)
    )
    return name, entries, first, today


def progress_page(store: ProgressStore, student: str, weeks: int, folder: Path, today: date) -> str:
    """The page's HTML for the ``weeks`` weeks ending ``today``; charts go into ``folder``."""
    name, entries, first, last = progress_sessions(store, student, weeks, today)
    body = _summary(name, entries, first, last)
    if not entries:
        everything = store.sessions(name)
        latest = everything[-1].started_at.date().isoformat() if everything else None
        text = f"No sessions in these {weeks} weeks."
        if latest:
            text += f" The latest session was on {latest}; try more --weeks."
        body.append(note(text))
        return page(f"Progress: {name}", body)
    titles = routine_titles(entries)
    body += _routine_table(entries, titles)

    bests = best_by_day(entries)
    series = series_by_routine(bests)
    body.append("<h2>Best of each day</h2>")
    if not bests:
        body.append(note("No complete session in these weeks: nothing to show yet."))
    else:
        labelled = {titles[trend]: pts for trend, pts in series.items()}
        charts.daily_best(folder / "best-per-day.png", labelled, first, last, "best of each day")
        alt = "; ".join(f"{t}: {len(p)} days" for t, p in labelled.items())
        body.append(figure("best-per-day.png", f"best score of each day per routine: {alt}"))
        if len({b.day for b in bests}) == 1:
            body.append(note("Only one day with a complete session so far: not yet a trend."))

    body.append("<h2>Each limb</h2>")
    if not bests:
        body.append(note("No complete session: no limb trends yet."))
    for i, (trend, points) in enumerate(series.items(), start=1):
        days = [d for d, _ in points]
        day_bests = [b.best for b in bests if b.trend == trend]
        per_limb = {k: [e.per_limb_pct.get(k) for e in day_bests] for k in LIMBS}
        file_name = f"limbs-{i}.png"
        charts.limb_trends(folder / file_name, days, per_limb, first, last, titles[trend])
        body.append(f"<h3>{esc(titles[trend])}</h3>")
        body.append(figure(file_name, f"{titles[trend]}: each limb on {len(days)} days"))
        if len(days) == 1:
            body.append(note("One day so far: each limb is a single point."))

    body.append("<h2>Sessions per day</h2>")
    all_days = days_between(first, last)
    complete = [
        sum(1 for e in entries if e.complete and e.started_at.date() == d) for d in all_days
    ]
    stopped = [
        sum(1 for e in entries if not e.complete and e.started_at.date() == d) for d in all_days
    ]
    charts.sessions_per_day(folder / "sessions-per-day.png", all_days, complete, stopped)
    body.append(
        figure(
            "sessions-per-day.png",
            f"sessions per day: {sum(complete)} complete, {sum(stopped)} stopped early",
        )
    )
    made = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    footer = esc(f"dojo progress page; made {made}. Days in UTC.")
    return page(f"Progress: {name}", body, footer)


def write_progress_report(
    store: ProgressStore,
    student: str,
    out_dir: Path,
    weeks: int = DEFAULT_WEEKS,
    today: date | None = None,
) -> Path:
    """Write a student's progress page into a new folder of ``out_dir``; its path."""
    check_weeks(weeks)
    name = store.student_name(student)  # before any folder is made
    day = today if today is not None else datetime.now(UTC).date()
    with report_folder(out_dir, f"progress-{slug(name)}-{day.isoformat()}") as folder:
        return write_page(folder, progress_page(store, name, weeks, folder, day))
