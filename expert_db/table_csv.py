"""A clip as a spreadsheet: CSV with a header row naming each column and its unit.

One row a frame: ``frame``, ``time_s``, then for each of the 25 joints in
``capture.skeleton.Joint`` order its world position, ``<Joint>_x_m``, ``<Joint>_y_m``,
``<Joint>_z_m`` (metres; x toward the performer's left, y up from the floor, z toward the
front sensor: ``docs/conventions.md``), six decimals; an empty cell where the joint was
not seen. This is for spreadsheets, plotting and numpy (``np.genfromtxt(path,
delimiter=",", names=True)``); the Kinect v2 body-tracking CSV other Kinect tools read is
``expert_db.csv_export``.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from capture.clip import MotionClip
from capture.skeleton import Joint
from expert_db.bvh_export import write_text_safely
from expert_db.errors import ExpertDbError

DECIMALS = 6  # micrometres, beyond any tracker's precision
AXES = ("x", "y", "z")
HEADER: tuple[str, ...] = (
    "frame",
    "time_s",
    *(f"{joint.name}_{axis}_m" for joint in Joint for axis in AXES),
)


class TableCsvError(ExpertDbError, ValueError):
    """The clip cannot be written as a table (no frames)."""


def clip_to_table_csv_text(clip: MotionClip) -> str:
    """The clip as CSV text: ``HEADER``, then a row a frame."""
    if clip.frame_count == 0:
        raise TableCsvError("the clip has no frames")
    positions = np.asarray(clip.positions_m, dtype=np.float64).reshape(clip.frame_count, -1)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(HEADER)
    for i, row in enumerate(positions):
        cells = ["" if not np.isfinite(v) else f"{v:.{DECIMALS}f}" for v in row.tolist()]
        writer.writerow([i, f"{i / clip.fps:.6f}", *cells])
    return out.getvalue()


def write_table_csv(clip: MotionClip, path: str | Path, *, overwrite: bool = False) -> Path:
    """Write the clip's table at ``path``; an existing file only with ``overwrite``, and
    through a temporary file, so a failure leaves nothing behind."""
    return write_text_safely(Path(path), clip_to_table_csv_text(clip), overwrite=overwrite)
