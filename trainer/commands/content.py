"""``dojo content list|show|check``: the training routines and programs.

Content comes from two folders, each with ``routines/`` and ``programs/``: the bundled one
(``assets/content/``) and the user's (``<data dir>/content/``). ``check`` also resolves clip
names against the clip library, and says so when the library cannot be opened.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from content.catalog import Catalog, catalog_from_data, load_catalog
from content.check import Problem, program_problems, routine_problems
from content.errors import ContentError
from content.fields import read_toml
from content.formats import program_from_data, routine_from_data
from content.loader import BUNDLED_CONTENT, ContentSet, load_folders
from content.model import Program, Routine
from expert_db.store import DATA_DIR_DEFAULT_TEXT
from trainer.errors import UserError
from trainer.library import STRUCTURE_ONLY, data_dir_from, library_resolver

USER_CONTENT_FOLDER = "content"


def add_content_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``content`` and its actions on the top-level subparsers."""
    content = sub.add_parser(
        "content",
        help="training routines and programs: list, show, check",
        description="Routines (ordered clip segments with repetitions, tempo and mirroring) "
        "and programs (routines over the days of a week), bundled in assets/content/ and "
        f"your own in <data dir>/{USER_CONTENT_FOLDER}/. The formats: docs/content.md.",
    )
    actions = content.add_subparsers(dest="content_command", metavar="ACTION", required=True)

    lst = actions.add_parser(
        "list",
        help="list the routines and programs, bundled and your own",
        description="List every routine and program in the bundled content and in "
        f"<data dir>/{USER_CONTENT_FOLDER}/. Files that fail validation are named on stderr "
        "and make the exit status 1; the rest are still listed.",
    )
    lst.add_argument("--json", action="store_true", help="print JSON instead of text")
    _data_dir_option(lst)
    lst.set_defaults(func=run_list)

    show = actions.add_parser(
        "show",
        help="a routine's segments, clips and total duration (or a program's days)",
        description="Print a routine's segments (clip, stretch, repetitions, tempo, mirror), "
        "the clips it uses and its total practice time; given a program id, print the "
        "program's days instead.",
    )
    show.add_argument("routine", metavar="ROUTINE", help="a routine (or program) id")
    show.add_argument("--json", action="store_true", help="print JSON instead of text")
    _data_dir_option(show)
    show.set_defaults(func=run_show)

    check = actions.add_parser(
        "check",
        help="validate one routine, program or catalog file",
        description="Validate one TOML file: a routine ([[segment]] tables), a program "
        "([[day]] tables) or a clip catalog ([[clip]] tables). A routine's clip names and "
        "segment ends are also checked against the clip library when it is available (the "
        "output says whether it was); a program's routine ids against the bundled and your "
        "own routines; a catalog's files against the assets folder. Exit status 1 when a "
        "check finds a problem or the file cannot be read as one of the three (the error "
        "names the line or field).",
    )
    check.add_argument("file", metavar="FILE", help="the TOML file to check")
    check.add_argument(
        "--json", action="store_true", help="print the findings as JSON (file, kind, ok, problems)"
    )
    _data_dir_option(check)
    check.set_defaults(func=run_check)


def _data_dir_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data-dir",
        default=argparse.SUPPRESS,  # leaves a top-level --data-dir, if there is one, alone
        help=f"the data folder (default: {DATA_DIR_DEFAULT_TEXT}); your content is in its "
        "content/ folder",
    )


def _content(data_dir: Path) -> tuple[ContentSet, Path]:
    user = data_dir / USER_CONTENT_FOLDER
    return load_folders([BUNDLED_CONTENT, user]), user


def _origin(item: Routine | Program) -> str:
    return "bundled" if Path(item.source).is_relative_to(BUNDLED_CONTENT) else "user"


def _bundled_catalog() -> Catalog | None:
    try:
        return load_catalog()
    except ContentError:
        return None  # a broken catalog shows up in `dojo content check`, not here


def _routine_row(r: Routine) -> dict[str, Any]:
    return {
        "id": r.id,
        "title": r.title,
        "style": r.style,
        "level": r.level,
        "segments": len(r.segments),
        "duration_s": round(r.duration_s, 3),
        "clips": list(r.clip_names),
        "from": _origin(r),
        "file": r.source,
    }


def _program_row(p: Program) -> dict[str, Any]:
    return {
        "id": p.id,
        "title": p.title,
        "style": p.style,
        "level": p.level,
        "days": len(p.days),
        "sessions": p.total_sessions,
        "routines": list(p.routine_ids),
        "from": _origin(p),
        "file": p.source,
    }


def run_list(args: argparse.Namespace) -> int:
    content, user = _content(data_dir_from(args))
    routines = [_routine_row(r) for r in content.routines]
    programs = [_program_row(p) for p in content.programs]
    problems = [str(e) for e in content.errors]
    if args.json:
        report = {
            "folders": {"bundled": str(BUNDLED_CONTENT), "user": str(user)},
            "routines": routines,
            "programs": programs,
            "problems": problems,
        }
        print(json.dumps(report, indent=2))
    else:
        print(f"bundled content: {BUNDLED_CONTENT}")
        print(f"your content:    {user}{'' if user.is_dir() else ' (none yet)'}")
        print(f"\nroutines ({len(routines)}):")
        _table(
            [
                [
                    r["id"],
                    r["style"],
                    r["level"],
                    f"{r['duration_s']:.1f} s",
                    str(r["segments"]),
                    r["from"],
                    r["title"],
                ]
                for r in routines
            ],
            ["id", "style", "level", "practice", "segments", "from", "title"],
        )
        print(f"\nprograms ({len(programs)}):")
        _table(
            [
                [
                    p["id"],
                    p["style"],
                    p["level"],
                    str(p["days"]),
                    str(p["sessions"]),
                    p["from"],
                    p["title"],
                ]
                for p in programs
            ],
            ["id", "style", "level", "days", "sessions", "from", "title"],
        )
    for problem in problems:
        print(f"dojo: skipped {problem}", file=sys.stderr)
    return 1 if problems else 0


def _table(rows: list[list[str]], header: list[str]) -> None:
    if not rows:
        print("  (none)")
        return
    print("\n".join(_table_lines(rows, header)))


def _table_lines(rows: list[list[str]], header: list[str]) -> list[str]:
    """Left-aligned columns, two spaces apart, indented by two."""
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(len(header))]
    return [
        ("  " + "  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True))).rstrip()
        for row in [header, *rows]
    ]


def run_show(args: argparse.Namespace) -> int:
    data_dir = data_dir_from(args)
    content, _ = _content(data_dir)
    wanted: str = args.routine
    routine = content.routine(wanted)
    if routine is not None:
        report = routine_report(routine, _bundled_catalog())
        missing = _mark_library_clips(report, data_dir)
        print(json.dumps(report, indent=2) if args.json else routine_text(report))
        if missing:
            print(
                f"routine {routine.id!r} names clips that are neither bundled nor "
                f"in the library: {', '.join(missing)} ('dojo train' refuses it until they "
                "are imported)",
                file=sys.stderr,
            )
            return 1
        return 0
    program = content.program(wanted)
    if program is not None:
        report = program_report(program, content)
        print(json.dumps(report, indent=2) if args.json else program_text(report))
        return 0
    unreadable = (
        f" ({len(content.errors)} content files could not be read: dojo content list names them)"
        if content.errors
        else ""
    )
    raise UserError(
        f"no routine or program named {wanted!r}; dojo content list shows them{unreadable}"
    )


def routine_report(routine: Routine, catalog: Catalog | None) -> dict[str, Any]:
    clips = []
    for name in routine.clip_names:
        entry = catalog.clip(name) if catalog is not None else None
        clips.append(
            {
                "name": name,
                "title": entry.title if entry else None,
                "performer": entry.performer if entry else None,
                "duration_s": round(entry.duration_s, 3) if entry else None,
                "bundled": entry is not None,
            }
        )
    row = _routine_row(routine)
    row["description"] = routine.description
    row["segments"] = [
        {
            "clip": s.clip,
            "start_s": s.start_s,
            "end_s": s.end_s,
            "repetitions": s.repetitions,
            "tempo": s.tempo,
            "mirror": s.mirror,
            "practice_s": round(s.practice_s, 3),
        }
        for s in routine.segments
    ]
    row["clips"] = clips
    return row


def _mark_library_clips(report: dict[str, Any], data_dir: Path) -> list[str]:
    """Say for each clip that is not bundled whether the library has it ("in_library": true,
    false, or None when the library could not be read); returns the clips missing."""
    unbundled = [c for c in report["clips"] if not c["bundled"]]
    if not unbundled:
        return []
    resolver, note = library_resolver(data_dir)
    for c in unbundled:
        duration = resolver(c["name"]) if resolver is not None else None
        c["in_library"] = None if resolver is None else duration is not None
        c["library_note"] = "" if resolver is not None else note.removesuffix(f"; {STRUCTURE_ONLY}")
        if duration is not None:
            c["duration_s"] = round(duration, 3)
    return [c["name"] for c in unbundled if c["in_library"] is False]


def routine_text(report: dict[str, Any]) -> str:
    lines = [
        f"{report['id']}: {report['title']}",
        f"  {report['style']}, {report['level']}; {report['from']} ({report['file']})",
    ]
    if report["description"]:
        lines.append(f"  {report['description']}")
    lines.append("\nsegments:")
    header = ["#", "clip", "from", "to", "reps", "tempo", "mirror", "practice"]
    rows = [
        [
            str(i),
            s["clip"],
            f"{s['start_s']:.3f} s",
            f"{s['end_s']:.3f} s",
            str(s["repetitions"]),
            f"{s['tempo']:g}",
            "yes" if s["mirror"] else "no",
            f"{s['practice_s']:.1f} s",
        ]
        for i, s in enumerate(report["segments"])
    ]
    lines += _table_lines(rows, header)
    lines.append("\nclips:")
    for c in report["clips"]:
        if c["bundled"]:
            lines.append(f"  {c['name']}: {c['title']} ({c['performer']}, {c['duration_s']:.3f} s)")
        elif c.get("in_library") is False:
            lines.append(f"  {c['name']}: MISSING: not a bundled clip, and not in the library")
        elif c.get("in_library") is None and c.get("library_note"):
            lines.append(f"  {c['name']}: not a bundled clip ({c['library_note']})")
        else:
            lines.append(f"  {c['name']}: not a bundled clip (from your library)")
    lines.append(f"\ntotal practice time: {report['duration_s']:.1f} s")
    return "\n".join(lines)


def program_report(program: Program, content: ContentSet) -> dict[str, Any]:
    row = _program_row(program)
    row["description"] = program.description
    days = []
    for d in program.days:
        per_session = 0.0
        missing = []
        for rid in d.routines:
            r = content.routine(rid)
            if r is None:
                missing.append(rid)
            else:
                per_session += r.duration_s
        days.append(
            {
                "day": d.day,
                "sessions": d.sessions,
                "routines": list(d.routines),
                "session_s": round(per_session, 3),
                "unknown_routines": missing,
            }
        )
    row["days"] = days
    return row


def program_text(report: dict[str, Any]) -> str:
    lines = [
        f"{report['id']}: {report['title']} (program)",
        f"  {report['style']}, {report['level']}; {report['from']} ({report['file']})",
    ]
    if report["description"]:
        lines.append(f"  {report['description']}")
    lines.append("\ndays:")
    for d in report["days"]:
        unknown = f"; unknown: {', '.join(d['unknown_routines'])}" if d["unknown_routines"] else ""
        lines.append(
            f"  day {d['day']}: {d['sessions']} sessions of {', '.join(d['routines'])} "
            f"({d['session_s']:.1f} s each){unknown}"
        )
    lines.append(f"\ntotal: {report['sessions']} sessions over {len(report['days'])} days")
    return "\n".join(lines)


def run_check(args: argparse.Namespace) -> int:
    path = Path(args.file)
    data_dir = data_dir_from(args)
    data, source = read_toml(path)
    if "day" in data:
        kind = "program"
        problems, summary, note = _program_findings(program_from_data(data, source), data_dir)
    elif "clip" in data:
        kind = "catalog"
        catalog = catalog_from_data(data, source, path.resolve().parent.parent)
        problems = catalog.missing_files()
        summary = f"catalog: {len(catalog.clips)} clips"
        note = f"files checked under {catalog.assets_dir}"
    else:
        kind = "routine"
        problems, summary, note = _routine_findings(routine_from_data(data, source), data_dir)
    if args.json:
        found = {"file": source, "kind": kind, "ok": not problems, "problems": problems}
        print(json.dumps({**found, "summary": summary, "note": note}, indent=2))
        return 1 if problems else 0
    for problem in problems:
        print(problem)
    verdict = f"{len(problems)} problem{'s' if len(problems) != 1 else ''}" if problems else "ok"
    print(f"{source}: {verdict}: {summary}; {note}")
    return 1 if problems else 0


def _routine_findings(routine: Routine, data_dir: Path) -> tuple[list[str], str, str]:
    resolver, note = library_resolver(data_dir)
    found: list[Problem] = routine_problems(routine, resolver) if resolver else []
    summary = (
        f"routine {routine.id!r}: {len(routine.segments)} segments, "
        f"{routine.duration_s:.1f} s of practice"
    )
    return [str(p) for p in found], summary, note


def _program_findings(program: Program, data_dir: Path) -> tuple[list[str], str, str]:
    content, user = _content(data_dir)
    found = program_problems(program, content.routine_ids)
    summary = f"program {program.id!r}: {len(program.days)} days, {program.total_sessions} sessions"
    note = f"routine ids checked against {BUNDLED_CONTENT} and {user}"
    return [str(p) for p in found], summary, note
