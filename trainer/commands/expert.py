"""``dojo expert ...``: the expert clip library (import, list, edit, remove).

``show`` and ``export`` live in ``trainer.commands.expert_view``; the CLI adds them to the
subcommands :func:`add_expert_commands` returns. Both open the library with
:func:`trainer.library.open_store`.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from collections.abc import Callable
from pathlib import Path

import tomli_w

from capture.recording.format import RecordingError
from expert_db.errors import ClipReadError, UnknownSkeletonError
from expert_db.importer import ImportSummary, import_file, import_folder
from expert_db.store import (
    STYLES,
    ClipInfo,
    ClipStore,
    StoreError,
)
from trainer.errors import UserError
from trainer.library import add_store_arguments, open_store
from trainer.progress_bar import ProgressBar


def add_expert_commands(
    sub: argparse._SubParsersAction[argparse.ArgumentParser],
) -> argparse._SubParsersAction[argparse.ArgumentParser]:
    """The ``dojo expert`` parsers; returns its subcommands, to which ``show`` and ``export``
    are added."""
    """Register ``dojo expert`` and its commands under the top-level sub-parsers."""
    expert = sub.add_parser(
        "expert",
        help="the expert clip library: import, list, edit and remove clips",
        description="Expert clips in the library are stored in one standard form (25 "
        "Kinect v2 joints, floor at 0, centred, facing +z at the start), with where they "
        "came from. See docs/library.md.",
    )
    expert_sub = expert.add_subparsers(dest="expert_command", metavar="ACTION", required=True)

    imp = expert_sub.add_parser(
        "import",
        help="import a motion file, or every supported file in a folder",
        description="Read BVH, Kinect v2 CSV, PRECOG CSV, C3D or a fused studio recording "
        "(.mcap), trim, standardize, optionally mirror, and store it. The same motion is "
        "never stored twice. For a folder, each clip is titled by its file name (after "
        "--title when given) and one bad file does not stop the rest.",
    )
    imp.add_argument("path", metavar="FILE|FOLDER", help="a motion file or a folder of them")
    imp.add_argument("--title", help="the clip's title (required for a file)")
    imp.add_argument("--style", required=True, choices=STYLES, help="dance or taekwondo")
    imp.add_argument(
        "--performer", help="who performs it (default: the performer the file names, if any)"
    )
    imp.add_argument("--fps", type=float, help="override the file's frame rate")
    imp.add_argument("--start", type=float, metavar="S", help="keep from S seconds")
    imp.add_argument("--end", type=float, metavar="S", help="keep up to S seconds")
    imp.add_argument(
        "--mirror",
        action="store_true",
        help="mirror left and right (a right kick becomes a left kick)",
    )
    imp.add_argument(
        "--segment-by-label",
        action="store_true",
        help="one clip per labelled action (PRECOG files), titled 'TITLE — action'",
    )
    imp.add_argument(
        "--joint-map",
        metavar="MAP.toml",
        help="file joint or marker names to Kinect v2 joint names (BVH and C3D), as "
        "'Name = \"KinectJoint\"' lines, optionally under [joints]",
    )
    imp.add_argument(
        "--show-map",
        action="store_true",
        help="print where each Kinect joint came from in the file (the naming scheme found)",
    )
    imp.add_argument(
        "--write-map",
        metavar="MAP.toml",
        help="write the mapping the import used as a --joint-map file to edit and import with",
    )
    imp.add_argument("--json", action="store_true", help="print JSON instead of text")
    add_store_arguments(imp)
    imp.set_defaults(func=run_import)

    lst = expert_sub.add_parser(
        "list",
        help="list the clips in the library",
        description="Every clip in the library: id, style, title, performer, length, source.",
    )
    lst.add_argument("--style", choices=STYLES, help="only clips of this style")
    lst.add_argument("--json", action="store_true", help="print JSON (every index field)")
    add_store_arguments(lst)
    lst.set_defaults(func=run_list)

    edit = expert_sub.add_parser(
        "edit",
        help="change a clip's title, style, trim or mirroring",
        description="Change a clip. A new trim (in the original file's seconds) or "
        "mirroring is redone from the original motion kept with the clip; the clip keeps its "
        "id. Nothing changes if the edit fails.",
    )
    edit.add_argument("id", metavar="ID", help="the clip's id (or a unique start of it)")
    edit.add_argument("--title", help="new title")
    edit.add_argument("--style", choices=STYLES, help="new style")
    edit.add_argument("--start", type=float, metavar="S", help="keep from S seconds")
    edit.add_argument("--end", type=float, metavar="S", help="keep up to S seconds")
    edit.add_argument(
        "--untrim", action="store_true", help="remove the trim (keep the whole original)"
    )
    edit.add_argument(
        "--mirror",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="mirror left and right (--no-mirror undoes it)",
    )
    add_store_arguments(edit)
    edit.set_defaults(func=run_edit)

    rm = expert_sub.add_parser(
        "remove",
        help="remove a clip from the library",
        description="Remove a clip. Asks for confirmation on a terminal; elsewhere --yes "
        "is required.",
    )
    rm.add_argument("id", metavar="ID", help="the clip's id (or a unique start of it)")
    rm.add_argument("--yes", action="store_true", help="do not ask")
    add_store_arguments(rm)
    rm.set_defaults(func=run_remove)

    return expert_sub


# ----------------------------------------------------------------------------- commands


def load_joint_map(path: str | Path) -> dict[str, str]:
    """A joint map TOML: ``FileName = "KinectJoint"`` lines, at the top or under [joints]."""
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise UserError(f"{p}: cannot read the joint map: {exc.strerror or exc}") from exc
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{p}: the joint map is not valid TOML: {exc}") from exc
    table = doc.get("joints", doc)
    if not isinstance(table, dict) or not table:
        raise UserError(f"{p}: expected 'FileName = \"KinectJoint\"' entries")
    bad = [k for k, v in table.items() if not isinstance(v, str)]
    if bad:
        raise UserError(
            f"{p}: joint map values must be Kinect joint names in quotes; not so for "
            f"{', '.join(bad)}"
        )
    return {str(k): str(v) for k, v in table.items()}


def _fail(exc: Exception) -> UserError:
    return UserError(str(exc))


JOINT_MAP_HINT = (
    "give --joint-map MAP.toml ('FileJoint = \"KinectJoint\"' lines, optionally under "
    "[joints]; docs/library.md)"
)


def _folder_progress() -> tuple[ProgressBar, Callable[[int, int, Path, str], None]]:
    """A folder import's progress: each file's outcome as a line, under a bar on a terminal."""
    bar = ProgressBar("importing", 1.0, "")

    def progress(done: int, total: int, path: Path, outcome: str) -> None:
        bar.total = float(total)
        bar.update(float(done))
        bar.note(f"[{done}/{total}] {path.name}: {outcome}")

    return bar, progress


def run_import(args: argparse.Namespace) -> int:
    path = Path(args.path)
    if not path.exists():
        raise UserError(f"{path}: no such file or folder")
    if path.is_file() and not (args.title and args.title.strip()):
        raise UserError("--title is required when importing a file")
    if (args.show_map or args.write_map) and path.is_dir():
        raise UserError("--show-map and --write-map apply to one file, not a folder")
    if args.write_map and Path(args.write_map).exists():
        raise UserError(f"{args.write_map}: exists; choose another --write-map file")
    joint_map = load_joint_map(args.joint_map) if args.joint_map else None
    store = open_store(args)
    try:
        if path.is_dir():
            bar, progress = _folder_progress()
            with bar:
                summary = import_folder(
                    store,
                    path,
                    style=args.style,
                    title=args.title,
                    performer=args.performer,
                    fps=args.fps,
                    start_s=args.start,
                    end_s=args.end,
                    mirror=args.mirror,
                    segment_by_label=args.segment_by_label,
                    joint_map=joint_map,
                    progress=None if args.json else progress,
                )
            _print_summary(summary, args.json)
            return 1 if summary.failed or summary.no_files else 0
        results = import_file(
            store,
            path,
            args.title,
            args.style,
            args.performer,
            args.fps,
            args.start,
            args.end,
            args.mirror,
            args.segment_by_label,
            joint_map,
        )
        if args.show_map or args.write_map:
            _show_map(store, results[0].clip_id, args)
    except UnknownSkeletonError as exc:
        if joint_map:
            raise _fail(exc) from exc
        raise UserError(f"{exc} On the command line: {JOINT_MAP_HINT}.") from exc
    except (ClipReadError, StoreError, RecordingError) as exc:
        raise _fail(exc) from exc
    finally:
        store.close()
    if args.json:
        print(json.dumps([_result_dict(r) for r in results], indent=2))
    else:
        for r in results:
            print(r.describe())
    return 0


def joint_map_text(naming: str, sources: dict[str, str]) -> str:
    """A --joint-map file of the mapping an import used: the Kinect joints taken from one
    file joint, as ``"FileJoint" = "KinectJoint"`` under [joints]; the others (blends, End
    Sites, derived, missing) listed in comments above it."""
    plain: dict[str, str] = {}
    others: list[str] = []
    for kinect, source in sources.items():
        derived = source in ("synthesized", "missing")
        if derived or any(mark in source for mark in ("/End", " + ", " along ")):
            others.append(f"# {kinect}: {' '.join(source.splitlines())}")
        else:
            plain[source] = kinect
    head = [
        f"# The joint map an import used (naming: {naming}): file joint = Kinect v2 joint.",
        "# Edit and import again with --joint-map; a line left out keeps the naming's choice.",
        *(["# Not from one file joint:", *others] if others else []),
    ]
    return "\n".join(head) + "\n" + tomli_w.dumps({"joints": plain})


def _show_map(store: ClipStore, clip_id: str, args: argparse.Namespace) -> None:
    info = store.info(clip_id)
    if args.show_map:
        shown = sys.stderr if args.json else sys.stdout  # --json keeps stdout for the JSON
        print(f"joint mapping ({info.naming}):", file=shown)
        for kinect, source in info.joint_sources.items():
            print(f"  {kinect:<14} <- {source}", file=shown)
    if args.write_map:
        out = Path(args.write_map)
        if out.exists():
            raise UserError(f"{out}: exists; choose another --write-map file")
        try:
            out.write_text(joint_map_text(info.naming, dict(info.joint_sources)), "utf-8")
        except OSError as exc:
            raise UserError(f"{out}: cannot write the joint map: {exc.strerror or exc}") from exc


def _result_dict(r: object) -> dict[str, object]:
    out = dict(vars(r))
    out["path"] = str(out["path"])
    return out


def _print_summary(summary: ImportSummary, as_json: bool) -> None:
    if as_json:
        doc = {
            "imported": [_result_dict(r) for r in summary.imported],
            "duplicates": [_result_dict(r) for r in summary.duplicates],
            "failed": [{"path": str(p), "reason": why} for p, why in summary.failed],
        }
        if summary.no_files:
            doc["message"] = summary.to_text()
        print(json.dumps(doc, indent=2))
    else:
        print(summary.to_text())


def _duration(info: ClipInfo) -> str:
    return f"{info.duration_s:.1f} s"


def clip_table(infos: list[ClipInfo]) -> str:
    """The clips as an aligned text table."""
    if not infos:
        return "the library is empty"
    head = ("ID", "STYLE", "TITLE", "PERFORMER", "LENGTH", "FPS", "SOURCE")
    rows = [
        (
            i.id,
            i.style,
            i.title + (" (mirrored)" if i.mirrored else ""),
            i.performer or "-",
            _duration(i),
            f"{i.fps:g}",
            i.source_name or "-",
        )
        for i in infos
    ]
    widths = [max(len(r[k]) for r in (head, *rows)) for k in range(len(head))]
    lines = [
        "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
        for r in (head, *rows)
    ]
    return "\n".join(lines)


def run_list(args: argparse.Namespace) -> int:
    store = open_store(args)
    try:
        infos = store.list(style=args.style)
    except StoreError as exc:
        raise _fail(exc) from exc
    finally:
        store.close()
    if args.json:
        print(json.dumps([i.to_dict() for i in infos], indent=2, ensure_ascii=False))
    else:
        print(clip_table(infos))
    return 0


def _with_store(args: argparse.Namespace, action: Callable[[ClipStore], int]) -> int:
    store = open_store(args)
    try:
        return action(store)
    except (ClipReadError, StoreError) as exc:
        raise _fail(exc) from exc
    finally:
        store.close()


def run_edit(args: argparse.Namespace) -> int:
    if args.untrim and (args.start is not None or args.end is not None):
        raise UserError("--untrim cannot be combined with --start or --end")
    nothing = (args.title, args.style, args.start, args.end, args.mirror) == (None,) * 5
    if nothing and not args.untrim:
        raise UserError("nothing to change: give --title, --style, --start/--end or --mirror")

    def edit(store: ClipStore) -> int:
        clip_id = store.resolve_id(args.id)
        old = store.info(clip_id)
        trim: tuple[float | None, float | None] | None = None
        if args.untrim:
            trim = (None, None)
        elif args.start is not None or args.end is not None:
            trim = (
                args.start if args.start is not None else old.trim_start_s,
                args.end if args.end is not None else old.trim_end_s,
            )
        info = store.update(
            clip_id, title=args.title, style=args.style, trim=trim, mirror=args.mirror
        )
        trimmed = (
            f", trim {info.trim_start_s or 0:g}-{info.trim_end_s:g} s"
            if info.trim_end_s is not None
            else (f", from {info.trim_start_s:g} s" if info.trim_start_s else "")
        )
        print(
            f"updated {info.id} {info.title!r} ({info.style}{trimmed}"
            f"{', mirrored' if info.mirrored else ''}): {info.frames} frames, {_duration(info)}"
        )
        return 0

    return _with_store(args, edit)


def _confirm(prompt: str) -> bool:
    try:
        answer = input(f"{prompt} [y/N] ")
    except EOFError:
        return False
    return answer.strip().lower() in ("y", "yes")


def run_remove(args: argparse.Namespace) -> int:
    def remove(store: ClipStore) -> int:
        clip_id = store.resolve_id(args.id)
        info = store.info(clip_id)
        if not args.yes:
            if not sys.stdin.isatty():
                raise UserError(
                    f"not removing {clip_id} ({info.title!r}) without confirmation: "
                    "not at a terminal, so pass --yes"
                )
            if not _confirm(f"Remove {clip_id} {info.title!r} from the library?"):
                print("nothing removed")
                return 1
        store.remove(clip_id)
        print(f"removed {clip_id} {info.title!r}")
        return 0

    return _with_store(args, remove)
