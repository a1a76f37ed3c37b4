"""Where reports are written: one new folder per page, never over an earlier one.

A report is a folder holding ``index.html`` and its PNG charts, so it can be kept, moved or
sent as one thing. Its name says what it is (``session-12``, ``progress-kim-2024-05-03``,
``dashboard-2024-W18``); when that name is taken, ``-2``, ``-3``, ... are tried, so an
earlier report is never overwritten. The folder is claimed with one ``mkdir`` (atomic,
so two commands cannot share one), made readable by its owner only (reports hold
students' names and records), and removed again if the report fails half way.
``index.html`` is written last: a folder with it is complete.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import unicodedata
from collections.abc import Iterator
from pathlib import Path

from capture.atomic import write_text_atomically
from expert_db.store import default_data_dir
from trainer.errors import UserError

REPORTS_FOLDER = "reports"
PAGE_NAME = "index.html"
FOLDER_MODE = 0o700
# Tries of "-2", "-3", ...: far more reports of one name than anyone keeps.
MAX_SUFFIX = 1000
_UNSAFE = re.compile(r"[^a-z0-9]+")


def default_reports_dir(data_dir: Path | None) -> Path:
    """``<data dir>/reports``: private like the store the reports come from."""
    return (data_dir if data_dir is not None else default_data_dir()) / REPORTS_FOLDER


def slug(text: str, fallback: str = "student") -> str:
    """A file-name-safe form of a name: ASCII letters and digits joined by '-'."""
    ascii_text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode()
    cleaned = _UNSAFE.sub("-", ascii_text.lower()).strip("-")[:40].strip("-")
    return cleaned or fallback


def _ensure_out_dir(out_dir: Path) -> None:
    if out_dir.is_dir():
        return
    if out_dir.exists():
        raise UserError(f"{out_dir}: exists and is not a folder; give another --out")
    try:
        out_dir.mkdir(parents=True, mode=FOLDER_MODE)
        os.chmod(out_dir, FOLDER_MODE)
    except FileExistsError:
        pass  # made by another process meanwhile
    except OSError as exc:
        raise UserError(f"{out_dir}: cannot create the report folder ({exc})") from exc


def claim_folder(out_dir: Path, name: str) -> Path:
    """A new, empty folder ``out_dir/name`` (or ``name-2``, ...), made 0700."""
    _ensure_out_dir(out_dir)
    for n in range(1, MAX_SUFFIX + 1):
        candidate = out_dir / (name if n == 1 else f"{name}-{n}")
        try:
            candidate.mkdir(mode=FOLDER_MODE)
        except FileExistsError:
            continue
        except OSError as exc:
            raise UserError(f"{candidate}: cannot create the report folder ({exc})") from exc
        os.chmod(candidate, FOLDER_MODE)
        return candidate
    raise UserError(f"{out_dir}: {name} and {MAX_SUFFIX - 1} numbered copies exist; clean up")


@contextlib.contextmanager
def report_folder(out_dir: Path, name: str) -> Iterator[Path]:
    """Claim a folder for one report; removed again if the report fails."""
    folder = claim_folder(out_dir, name)
    try:
        yield folder
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise


def write_page(folder: Path, text: str) -> Path:
    """Write ``index.html`` (last, through a temporary name) and return its path."""
    return write_text_atomically(folder / PAGE_NAME, text)
