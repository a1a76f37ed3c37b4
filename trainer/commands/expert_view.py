"""``dojo expert show`` and ``dojo expert export``: look at a library clip, or write it out.

``show ID`` prints the clip's library entry and its report (coverage, bone lengths,
asymmetry, glitches; :mod:`expert_db.clip_report`), optionally with a PNG of key poses.
``export ID --format bvh|csv --out FILE`` writes the clip as BVH (for Blender and other
animation tools; :mod:`expert_db.bvh_export`) or as a Kinect v2 CSV
(:mod:`expert_db.csv_export`). Neither replaces an existing file without ``--force``.

Both open the library with ``trainer.library.open_store``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Protocol

from capture.clip import MotionClip
from expert_db.store import StoreError
from trainer.errors import UserError
from trainer.library import add_store_arguments, open_store

FORMATS = ("bvh", "csv", "kinect-csv")
DEFAULT_PREVIEW_POSES = 6


class ClipSource(Protocol):
    """What the commands need of the library: ``get(id) -> (clip, info)``."""

    def get(self, clip_id: str) -> tuple[MotionClip, Any]: ...


def add_expert_show_export(expert_sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``show`` and ``export`` to the ``dojo expert`` sub-parsers."""
    show = expert_sub.add_parser(
        "show",
        help="a clip's library entry and report: coverage, bone lengths, glitches",
        description="Print a library clip's entry and a report: duration and rate, the "
        "share of frames each joint is tracked, inferred or missing, median bone lengths "
        "with left/right asymmetry, and glitches (a hand or foot faster than 15 m/s, any "
        "other joint faster than 10 m/s). --preview draws key poses from the front and "
        "the side into a PNG.",
    )
    show.add_argument("id", metavar="ID", help="the clip's id (or a unique start of it)")
    show.add_argument("--json", action="store_true", help="print JSON instead of text")
    show.add_argument("--preview", metavar="OUT.png", help="also draw key poses into this PNG")
    show.add_argument(
        "--poses",
        type=int,
        default=DEFAULT_PREVIEW_POSES,
        help=f"poses in the preview (default {DEFAULT_PREVIEW_POSES})",
    )
    show.add_argument("--force", action="store_true", help="replace --preview if it exists")
    add_store_arguments(show)
    show.set_defaults(func=run_show)

    export = expert_sub.add_parser(
        "export",
        help="write a clip as BVH (Blender, animation tools), a spreadsheet CSV or Kinect v2 CSV",
        description="Write a library clip to a file. bvh: the Kinect joint tree, metres, "
        "y up, one rotation per joint (import into Blender with scale 1.0). csv: a table "
        "for spreadsheets, a header row (frame, time_s, then <Joint>_x_m, _y_m, _z_m for "
        "the 25 joints, world metres, y up) and one row a frame, empty where a joint was not "
        "seen. kinect-csv: the Kinect v2 body-tracking CSV (kinect_v2_laban format, no "
        "header) as the front sensor 2.5 m away would record it. An existing --out is kept "
        "unless --force.",
    )
    export.add_argument("id", metavar="ID", help="the clip's id (or a unique start of it)")
    export.add_argument(
        "--format", required=True, choices=FORMATS, help="bvh, csv (a table) or kinect-csv"
    )
    export.add_argument("--out", required=True, metavar="FILE", help="the file to write")
    export.add_argument("--force", action="store_true", help="replace --out if it exists")
    add_store_arguments(export)
    export.set_defaults(func=run_export)


# ----------------------------------------------------------------------------- library


def fetch_clip(store: ClipSource, text: str) -> tuple[str, MotionClip, Any]:
    """``(id, clip, info)`` of the clip named ``text`` (an id or a unique start of one)."""
    try:
        resolve = getattr(store, "resolve_id", None)
        clip_id = str(resolve(text)) if callable(resolve) else text
        clip, info = store.get(clip_id)
    except (KeyError, LookupError, StoreError) as exc:
        detail = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        raise UserError(f"{detail}") from exc
    return clip_id, clip, info


def _info_dict(info: Any) -> dict[str, Any]:
    if info is None:
        return {}
    if hasattr(info, "to_dict"):
        return dict(info.to_dict())
    if isinstance(info, dict):
        return dict(info)
    return {k: v for k, v in vars(info).items() if not k.startswith("_")}


def _with_clip(args: argparse.Namespace, store: ClipSource | None, action: Any) -> int:
    opened = store is None
    source = open_store(args) if store is None else store
    try:
        clip_id, clip, info = fetch_clip(source, args.id)
        result: int = action(clip_id, clip, info)
        return result
    finally:
        if opened and hasattr(source, "close"):
            source.close()


def _refuse_existing(path: Path, force: bool, flag: str) -> None:
    if path.exists() and not force:
        raise UserError(f"{path}: exists; pass --force to replace it (or choose another {flag})")
    if not path.parent.is_dir():
        raise UserError(f"{path}: the folder {path.parent} does not exist")


# ----------------------------------------------------------------------------- commands


def run_show(args: argparse.Namespace, store: ClipSource | None = None) -> int:
    from expert_db.clip_report import clip_report, render_preview

    preview = Path(args.preview) if args.preview else None
    if preview is not None:
        _refuse_existing(preview, args.force, "--preview")
        if args.poses < 1:
            raise UserError(f"--poses must be at least 1, got {args.poses}")

    def show(clip_id: str, clip: MotionClip, info: Any) -> int:
        report = clip_report(clip)
        if preview is not None:
            try:
                render_preview(clip, preview, n_poses=args.poses, overwrite=args.force)
            except (OSError, ValueError) as exc:
                raise UserError(f"{preview}: cannot write the preview: {exc}") from exc
        entry = _info_dict(info)
        if args.json:
            doc = {
                "id": clip_id,
                "library": entry,
                "report": report.to_dict(),
                "preview": str(preview) if preview is not None else None,
            }
            print(json.dumps(doc, indent=2, ensure_ascii=False, default=str))
            return 0
        print(f"clip {clip_id}")
        for key in ("title", "style", "performer", "source_name", "source_format", "naming"):
            value = entry.get(key)
            if value:
                print(f"  {key.replace('_', ' ')}: {value}")
        for key in ("trim_start_s", "trim_end_s"):
            if entry.get(key) is not None:
                print(f"  {key.replace('_', ' ')}: {entry[key]:g}")
        if entry.get("mirrored"):
            print("  mirrored: yes")
        print()
        print(report.to_text(), end="")
        if preview is not None:
            print(f"\npreview: {preview}")
        return 0

    return _with_clip(args, store, show)


def run_export(args: argparse.Namespace, store: ClipSource | None = None) -> int:
    from expert_db.bvh_export import BvhExportError, write_bvh
    from expert_db.csv_export import CsvExportError, write_kinect_csv
    from expert_db.table_csv import HEADER, TableCsvError, write_table_csv

    out = Path(args.out)
    if args.format not in FORMATS:
        raise UserError(f"--format must be one of {', '.join(FORMATS)}, got {args.format!r}")
    _refuse_existing(out, args.force, "--out")

    def export(clip_id: str, clip: MotionClip, info: Any) -> int:
        try:
            if args.format == "bvh":
                write_bvh(clip, out, overwrite=args.force)
                what = (
                    f"BVH, {clip.frame_count} frames at {clip.fps:g} fps, metres, y up; "
                    "25 Kinect joints rooted at SpineBase"
                )
            elif args.format == "csv":
                write_table_csv(clip, out, overwrite=args.force)
                what = (
                    f"CSV table, {clip.frame_count} frames at {clip.fps:g} fps, a header row "
                    f"and {len(HEADER) - 2} position columns, world metres, y up"
                )
            else:
                result = write_kinect_csv(clip, out, overwrite=args.force)
                x, y, z = result.sensor_in_world_m
                what = (
                    f"Kinect v2 CSV, {clip.frame_count} frames at {clip.fps:g} fps, camera "
                    f"space of a front sensor at ({x:.2f}, {y:.2f}, {z:.2f}) m"
                )
        except FileExistsError as exc:
            raise UserError(f"{out}: exists; pass --force to replace it") from exc
        except (BvhExportError, CsvExportError, TableCsvError) as exc:
            raise UserError(f"clip {clip_id}: cannot export: {exc}") from exc
        except OSError as exc:
            raise UserError(f"{out}: cannot write: {exc.strerror or exc}") from exc
        print(f"wrote {out} ({what})")
        return 0

    return _with_clip(args, store, export)
