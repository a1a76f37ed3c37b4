"""The clip library as the commands and sessions use it: which folder, opened with the
bundled starter clips seeded once, and the resolver that checks routines' clip names."""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

from content.catalog import load_catalog
from content.check import ClipResolver
from content.errors import ContentError
from expert_db.errors import ClipReadError
from expert_db.importer import SEED_FINGERPRINT_KEY, ImportSummary, SeedClip, seed_from
from expert_db.store import (
    DATA_DIR_DEFAULT_TEXT,
    ClipStore,
    StoreError,
    clip_resolver,
    default_data_dir,
)
from trainer.errors import UserError
from trainer.paths import ASSETS

# The bundled clips a fresh library starts with (content.catalog reads it).
CATALOG = Path("library") / "catalog.toml"
STRUCTURE_ONLY = "checked the structure only, not the clip names"


def add_store_arguments(parser: argparse.ArgumentParser) -> None:
    """``--data-dir`` and ``--no-builtin``, which every command that opens the library takes."""
    parser.add_argument(
        "--data-dir",
        metavar="D",
        help=f"the library folder (default: {DATA_DIR_DEFAULT_TEXT})",
    )
    parser.add_argument(
        "--no-builtin",
        action="store_true",
        help="do not add the bundled starter clips to a library that lacks them",
    )


def data_dir_from(args: argparse.Namespace) -> Path:
    """``--data-dir``, else the library's default folder."""
    given = getattr(args, "data_dir", None)
    return Path(given).expanduser() if given else default_data_dir()


def ensure_builtin(store: ClipStore, assets_dir: Path = ASSETS) -> ImportSummary | None:
    """Import the bundled clips of ``<assets_dir>/library/catalog.toml`` once.

    Cheap when the catalog has not changed since the last seeding (its hash is kept in the
    library); None when there was nothing to do. Each entry is imported once: a bundled clip
    the user removed is not brought back.
    """
    path = assets_dir / CATALOG
    if not path.is_file():
        return None
    fingerprint = hashlib.sha256(path.read_bytes()).hexdigest()
    if store.meta_value(SEED_FINGERPRINT_KEY) == fingerprint:
        return None
    try:
        catalog = load_catalog(path, assets_dir)
    except ContentError as exc:
        raise UserError(str(exc)) from exc
    items = [
        SeedClip(
            path=catalog.file_path(c),
            title=c.title,
            style=c.style,
            performer=c.performer,
            fps=c.fps,
            start_s=c.start_s,
            end_s=c.end_s,
            name=c.name,
            action=c.action,
        )
        for c in catalog.clips
    ]
    return seed_from(store, items, fingerprint=fingerprint)


def open_library(data_dir: Path | None = None, *, builtin: bool = True) -> ClipStore:
    """The library in ``data_dir`` (default: the library's default folder), with the
    bundled clips seeded once unless ``builtin`` is false."""
    folder = default_data_dir() if data_dir is None else data_dir
    try:
        store = ClipStore(folder)
    except StoreError as exc:
        raise UserError(str(exc)) from exc
    # A read-only library is read as it is: seeding would be a change.
    if builtin and not store.read_only:
        try:
            summary = ensure_builtin(store)
        except (ClipReadError, StoreError, UserError) as exc:
            print(f"dojo: warning: bundled clips not added: {exc}", file=sys.stderr)
            summary = None
        if summary is not None and (summary.imported or summary.failed):
            print(f"bundled clips: {summary.to_text()}", file=sys.stderr)
    return store


def open_store(args: argparse.Namespace) -> ClipStore:
    """The library named by ``--data-dir`` (or the default), seeded unless ``--no-builtin``."""
    data_dir = Path(args.data_dir) if getattr(args, "data_dir", None) else None
    return open_library(data_dir, builtin=not getattr(args, "no_builtin", False))


def library_resolver(data_dir: Path) -> tuple[ClipResolver | None, str]:
    """The library's clip-name resolver, or None and the reason it cannot be opened."""
    try:
        resolver = clip_resolver(data_dir)
    except Exception as exc:  # whatever the library raises, report it and go on without it
        return None, f"cannot open the clip library in {data_dir}: {exc}; {STRUCTURE_ONLY}"
    return resolver, f"clip names and lengths checked against the library in {data_dir}"
