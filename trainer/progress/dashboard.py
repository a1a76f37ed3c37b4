"""The instructor's weekly dashboard (``dojo dashboard [--week YYYY-Www]``).

For one ISO week (Monday to Sunday, UTC days): every student in the store, the sessions
each did, per routine the week's best and its change since the latest earlier week with
a complete session of that routine, and the limb each student most needs to work on (the
lowest mean per-limb score over the week's complete sessions). Charts: sessions per
student, and each active student's best of each day per routine.
"""

from __future__ import annotations

from datetime import UTC, date, datetime, timedelta
from pathlib import Path

from trainer.progress import charts
from trainer.progress.files import report_folder, write_page
from trainer.progress.html import (
    change_text,
    esc,
    figure,
    limb_label,
    note,
    page,
    pct_html,
)
from trainer.progress.stats import (
    RoutineWeek,
    parse_week,
    routine_titles,
    routine_week,
    series_by_routine,
    utc_midnight,
    weakest_limb,
    week_label,
)
from trainer.progress.store import ProgressStore, SessionEntry, best_by_day


def _trend_text(r: RoutineWeek) -> str:
    if r.best is None:
        return "-"
    if r.earlier_week is None:
        return "first week"
    return f"{change_text(r.change)} since {r.earlier_week}"


def _student_rows(name: str, week: list[SessionEntry], routines: list[RoutineWeek]) -> list[str]:
    done = sum(1 for e in week if e.complete)
    weak = weakest_limb(week)
    needs = (
        "-"
        if weak is None
        else f"<strong>{esc(limb_label(weak.limb))}</strong> ({pct_html(weak.mean_pct)})"
    )
    span = max(1, len(routines))
    lead = (
        f'<td rowspan="{span}">{esc(name)}</td>'
        f'<td rowspan="{span}" class="num">{done} of {len(week)}</td>'
    )
    tail = f'<td rowspan="{span}">{needs}</td>'
    if not routines:
        return [f"<tr>{lead}<td>no sessions</td><td>-</td><td>-</td>{tail}</tr>"]
    rows = []
    for i, r in enumerate(routines):
        cells = (
            f"<td>{esc(r.title)}</td><td>{pct_html(r.best.overall_pct if r.best else None)}</td>"
            f"<td>{esc(_trend_text(r))}</td>"
        )
        rows.append(f"<tr>{lead if i == 0 else ''}{cells}{tail if i == 0 else ''}</tr>")
    return rows


def week_span(monday: date) -> tuple[datetime, datetime]:
    """The ISO week starting ``monday``: from its first UTC midnight to the next week's."""
    return utc_midnight(monday), utc_midnight(monday) + timedelta(days=7)


def week_monday(week: str | None, today: date | None = None) -> date:
    """The Monday of ``week`` (``YYYY-Www``), or of the week holding ``today`` (UTC)."""
    day = today if today is not None else datetime.now(UTC).date()
    return parse_week(week) if week else day - timedelta(days=day.weekday())


def dashboard_page(store: ProgressStore, monday: date, folder: Path) -> str:
    """The page's HTML for the ISO week starting ``monday``; charts go into ``folder``."""
    label = week_label(monday)
    sunday = monday + timedelta(days=6)
    start, end = week_span(monday)
    students = store.students()
    body = [
        f"<h1>Week {esc(label)}</h1>",
        f'<p class="sub">{esc(monday.strftime("%A %d %B %Y"))} to '
        f"{esc(sunday.strftime('%A %d %B %Y'))} (days in UTC)</p>",
    ]
    if not students:
        body.append(note("No students in the progress store yet."))
        return page(f"Dashboard {label}", body)

    table_rows: list[str] = []
    weeks: dict[str, list[SessionEntry]] = {}
    for name in students:
        week = store.sessions(name, since=start, until=end)
        weeks[name] = week
        routines = [
            routine_week(
                trend.routine_id,
                [e for e in week if e.trend == trend],
                store.sessions(name, trend.routine_id, until=start, scorer=trend.scorer),
                title,
            )
            for trend, title in routine_titles(week).items()
        ]
        table_rows += _student_rows(name, week, routines)
    total = sum(len(w) for w in weeks.values())
    active = [n for n in students if weeks[n]]
    body.append(
        f"<p>{len(students)} student{'s' if len(students) != 1 else ''}; {total} "
        f"session{'s' if total != 1 else ''} this week by {len(active)} of them.</p>"
    )
    head = "".join(
        f"<th>{h}</th>"
        for h in ("student", "complete", "routine", "best this week", "trend", "needs most work")
    )
    body += ["<h2>Students</h2>", f"<table>\n<tr>{head}</tr>", *table_rows, "</table>"]
    body.append(
        note(
            "Trend: this week's best against the best of the latest earlier week with a "
            "complete session of the routine. Needs most work: the limb with the lowest mean "
            "score over the week's complete sessions."
        )
    )

    body.append("<h2>Sessions</h2>")
    if not total:
        body.append(note("No sessions this week."))
    else:
        complete = [sum(1 for e in weeks[n] if e.complete) for n in students]
        stopped = [sum(1 for e in weeks[n] if not e.complete) for n in students]
        charts.sessions_per_student(folder / "sessions.png", students, complete, stopped)
        body.append(figure("sessions.png", f"sessions this week per student: {total} in all"))

    body.append("<h2>Each student's week</h2>")
    drawn = 0
    for i, name in enumerate(students, start=1):
        bests = best_by_day(weeks[name])
        if not bests:
            continue
        titles = routine_titles(weeks[name])
        series = {titles[trend]: pts for trend, pts in series_by_routine(bests).items()}
        file_name = f"student-{i}.png"
        charts.daily_best(folder / file_name, series, monday, sunday, f"{name}: best of each day")
        body.append(f"<h3>{esc(name)}</h3>")
        body.append(figure(file_name, f"{name}: best of each day per routine this week"))
        if len({b.day for b in bests}) == 1:
            body.append(note("One day with a complete session this week."))
        drawn += 1
    if not drawn:
        body.append(note("No complete session this week: no daily bests to draw."))
    made = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    return page(f"Dashboard {label}", body, esc(f"dojo weekly dashboard; made {made}."))


def write_dashboard(
    store: ProgressStore, out_dir: Path, week: str | None = None, today: date | None = None
) -> Path:
    """Write the dashboard of ``week`` (default: the week of ``today``, UTC) into a new
    folder of ``out_dir``; its path."""
    monday = week_monday(week, today)
    with report_folder(out_dir, f"dashboard-{week_label(monday)}") as folder:
        return write_page(folder, dashboard_page(store, monday, folder))
