"""``dojo report``, ``progress``, ``dashboard``, ``sessions`` and ``students``: the store out.

The pages each write one new folder (``index.html`` and its PNG charts) under ``--out``
(default ``<data dir>/reports``, private like the store) and print the page's path; an
earlier report is never overwritten (a taken name gets ``-2``, ``-3``, ...). With
``--csv`` ``progress`` and ``dashboard`` print their sessions as CSV instead (one row a
session, a header row; ``trainer.progress.table``); ``sessions`` and ``students`` list what
the store holds, as text, CSV or JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from expert_db.store import DATA_DIR_DEFAULT_TEXT
from trainer.errors import UserError
from trainer.progress.files import default_reports_dir
from trainer.progress.store import ProgressStore
from trainer.progress.table import rows_csv, session_rows, student_rows

_DATA_DIR_HELP = (
    f"the data folder holding the progress store (default: {DATA_DIR_DEFAULT_TEXT}; the "
    "clip library's folder)"
)
_OUT_HELP = (
    "folder to write the report into, as a new sub-folder (default: <data dir>/reports, "
    "readable by you only); an earlier report is never overwritten"
)
_PRIVATE = (
    "The pages hold students' names and scores: keep them where only the people they "
    "concern can read them."
)


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", metavar="DIR", help=_OUT_HELP)
    parser.add_argument("--data-dir", metavar="D", help=_DATA_DIR_HELP)
    parser.add_argument(
        "--json", action="store_true", help='print where the page went as JSON ({"page": ...})'
    )


def _one_output(args: argparse.Namespace) -> None:
    if getattr(args, "csv", False) and getattr(args, "json", False):
        raise UserError("--csv and --json: give one of them")


def _open_store(args: argparse.Namespace) -> ProgressStore:
    _one_output(args)
    data_dir = Path(args.data_dir).expanduser() if args.data_dir else None
    store = ProgressStore.open(data_dir, create=False)
    for warning in store.warnings:
        print(f"dojo: warning: {warning}", file=sys.stderr)
    return store


def _open(args: argparse.Namespace) -> tuple[ProgressStore, Path]:
    """The store, and the folder the pages go into."""
    store = _open_store(args)
    out = Path(args.out).expanduser() if args.out else default_reports_dir(store.data_dir)
    return store, out


def _session_id(text: str) -> int | Path:
    if text.endswith((".mcap", ".mcap.partial")):  # .partial: a session cut off, recovered
        return Path(text)
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a session id (a whole number) or a session recording "
            "(.mcap, or .mcap.partial)"
        ) from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a session id (ids start at 1)")
    return value


def _weeks(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of weeks") from None


def run_report(args: argparse.Namespace) -> int:
    from trainer.progress.session_page import write_session_report

    store, out = _open(args)
    with store:
        session_id = args.session
        if isinstance(session_id, Path):
            session_id = _session_of_recording(store, session_id)
        path = write_session_report(store, session_id, out)
    _print_page(args, "session report", path, session_id=session_id)
    return 0


def _print_page(args: argparse.Namespace, what: str, path: Path, **extra: Any) -> None:
    """Where the page went: a line, or with --json an object (``page``, and ``extra``)."""
    if args.json:
        print(json.dumps({"page": str(path), **extra}, indent=2))
    else:
        print(f"{what}: {path}")


def _session_of_recording(store: ProgressStore, recording: Path) -> int:
    """The stored session whose recording is this file."""
    wanted = recording.expanduser().resolve()
    for entry in store.sessions():
        if entry.recording and Path(entry.recording).resolve() == wanted:
            assert entry.session_id is not None
            return entry.session_id
    raise UserError(f"{recording}: no stored session has this recording (see 'dojo train')")


def run_progress(args: argparse.Namespace) -> int:
    from datetime import UTC, datetime

    from trainer.progress.progress_page import (
        check_weeks,
        progress_sessions,
        write_progress_report,
    )

    check_weeks(args.weeks)
    store, out = _open(args)
    with store:
        if args.csv:
            today = datetime.now(UTC).date()
            entries = progress_sessions(store, args.student, args.weeks, today)[1]
            sys.stdout.write(rows_csv(session_rows(entries)))
            return 0
        path = write_progress_report(store, args.student, out, weeks=args.weeks)
    _print_page(args, "progress page", path, student=args.student, weeks=args.weeks)
    return 0


def run_dashboard(args: argparse.Namespace) -> int:
    from trainer.progress.dashboard import week_monday, week_span, write_dashboard
    from trainer.progress.stats import parse_week

    if args.week:
        parse_week(args.week)  # a bad week is reported before anything is opened
    store, out = _open(args)
    with store:
        if args.csv:
            since, until = week_span(week_monday(args.week))
            sys.stdout.write(rows_csv(session_rows(store.sessions(since=since, until=until))))
            return 0
        path = write_dashboard(store, out, week=args.week)
    _print_page(args, "dashboard", path)
    return 0


def _print_rows(args: argparse.Namespace, rows: list[dict[str, Any]], table: list[str]) -> None:
    if args.json:
        print(json.dumps(rows, indent=2))
    elif getattr(args, "csv", False):
        sys.stdout.write(rows_csv(rows))
    else:
        print("\n".join(table))


def run_sessions(args: argparse.Namespace) -> int:
    store = _open_store(args)
    with store:
        student = store.student_name(args.student) if args.student else None
        rows = session_rows(store.sessions(student, routine_id=args.routine))
    lines = [
        f"{r['session_id']:>5}  {r['started_at_utc'][:16].replace('T', ' ')}  {r['student']:<16} "
        f"{r['routine_id']:<24} {r['scorer']:<9} "
        + (f"{r['overall_pct']:6.1f} %" if r["overall_pct"] is not None else "     --")
        + ("" if r["complete"] else "  (incomplete)")
        for r in rows
    ]
    header = (
        f"{'id':>5}  {'started (UTC)':<16}  {'student':<16} {'routine':<24} {'scorer':<9} overall"
    )
    _print_rows(args, rows, [header, *lines] if rows else ["no sessions stored yet"])
    return 0


def run_students(args: argparse.Namespace) -> int:
    store = _open_store(args)
    with store:
        rows = student_rows(store)
    lines = [
        f"{r['student']:<24} {r['sessions']:>4} session{'' if r['sessions'] == 1 else 's'} "
        f"({r['complete_sessions']} complete), "
        f"latest {str(r['latest_utc'])[:10]}"
        for r in rows
    ]
    _print_rows(args, rows, lines or ["no students yet"])
    return 0


def add_report_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``report``, ``progress`` and ``dashboard`` under the top-level sub-parsers."""
    report = sub.add_parser(
        "report",
        help="a session's report (HTML with charts) a student can keep",
        description="Write the report of one stored session: the overall similarity, each "
        "limb, the timing offset and score, the similarity through the session, the worst "
        "moments with the expert's and the student's skeletons, and how it compares with "
        f"the student's earlier sessions of the routine. {_PRIVATE}",
    )
    report.add_argument(
        "session",
        metavar="SESSION",
        type=_session_id,
        help="the session id (`dojo train` prints it at the end), or its recording (.mcap)",
    )
    _common(report)
    report.set_defaults(func=run_report)

    progress = sub.add_parser(
        "progress",
        help="a student's progress over the last weeks (HTML with charts)",
        description="Write a student's progress page over the last N weeks up to today "
        "(UTC days): the best similarity of each day per routine (the day's best complete "
        f"session), each limb's trend, and the sessions of each day. {_PRIVATE}",
    )
    progress.add_argument(
        "--student", required=True, metavar="NAME", help="the student's name (any capitalisation)"
    )
    progress.add_argument(
        "--weeks",
        type=_weeks,
        default=4,
        metavar="N",
        help="how many weeks back from today (default 4)",
    )
    progress.add_argument(
        "--csv",
        action="store_true",
        help="print the weeks' sessions as CSV (a header row, one row a session) instead of "
        "writing the page",
    )
    _common(progress)
    progress.set_defaults(func=run_progress)

    dashboard = sub.add_parser(
        "dashboard",
        help="the instructor's weekly dashboard of every student (HTML with charts)",
        description="Write the dashboard of one ISO week (Monday to Sunday, UTC days): every "
        "student, the sessions each did, per routine the week's best and its trend, and the "
        f"limb each student most needs to work on. {_PRIVATE}",
    )
    dashboard.add_argument(
        "--week", metavar="YYYY-Www", help="the ISO week, e.g. 2024-W07 (default: the current week)"
    )
    dashboard.add_argument(
        "--csv",
        action="store_true",
        help="print the week's sessions of every student as CSV instead of writing the page",
    )
    _common(dashboard)
    dashboard.set_defaults(func=run_dashboard)

    sessions = sub.add_parser(
        "sessions",
        help="list the stored sessions (the ids 'dojo report' takes)",
        description="List the stored sessions, oldest first: id, start (UTC), student, "
        f"routine, scorer, overall similarity. {_PRIVATE}",
    )
    sessions.add_argument("--student", metavar="NAME", help="only this student's sessions")
    sessions.add_argument("--routine", metavar="ID", help="only this routine's sessions")
    listing = sessions.add_mutually_exclusive_group()
    listing.add_argument("--json", action="store_true", help="print them as JSON")
    listing.add_argument("--csv", action="store_true", help="print them as CSV")
    sessions.add_argument("--data-dir", metavar="D", help=_DATA_DIR_HELP)
    sessions.set_defaults(func=run_sessions)

    students = sub.add_parser(
        "students",
        help="list the students in the progress store",
        description="List the students: how many sessions each has and the latest.",
    )
    students.add_argument("--json", action="store_true", help="print them as JSON")
    students.add_argument("--data-dir", metavar="D", help=_DATA_DIR_HELP)
    students.set_defaults(func=run_students)
