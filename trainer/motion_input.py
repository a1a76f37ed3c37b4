"""Reading the motion a command is asked to use, with errors a user can act on.

A command's motion (``--motion``) is a motion file (BVH, C3D, Kinect or PRECOG CSV), a
clip file exported from a library (``.mcap``), or a clip of the library itself, by id,
unique start of an id, or name (``precog-front-kick-p3``), as ``dojo expert list``
shows them.
"""

from __future__ import annotations

from pathlib import Path

from capture.clip import MotionClip
from expert_db.bvh import known_true_fps
from expert_db.clip_file import is_clip_file, read_clip_file
from expert_db.errors import ClipReadError, UnknownSkeletonError
from expert_db.readers import read_clip
from expert_db.store import ClipInfo, ClipStore, StoreError
from trainer.errors import UserError

# What a path to a file ends in: such a name that is not there is a missing file, not a
# library clip's name.
MOTION_FILE_SUFFIXES = frozenset({".bvh", ".csv", ".c3d", ".mcap", ".json"})


def load_motion(
    path: str | Path, fps: float | None = None, data_dir: Path | None = None
) -> MotionClip:
    """Read a clip for the simulator; ``fps`` overrides a motion file's frame rate.
    Not a file: a library clip (the library in ``data_dir``, else the default one)."""
    p = Path(path)
    if not p.exists():
        if p.suffix.lower() in MOTION_FILE_SUFFIXES or len(p.parts) > 1:
            raise UserError(f"{p}: no such motion file")
        from trainer.library import open_library

        with open_library(data_dir) as store:
            clip = library_clip(store, str(path))[1]
    elif p.is_file() and is_clip_file(p):
        if fps is not None:
            raise UserError(f"{p}: a library clip file carries its own frame rate; drop the fps")
        try:
            clip = read_clip_file(p).clip
        except ClipReadError as exc:
            raise UserError(str(exc)) from exc
    else:
        clip = _motion_file(p, fps)
    if clip.tracked_frame_count == 0:
        raise UserError(f"{p}: the clip has no frame with a tracked body; nothing to simulate")
    return clip


def _motion_file(p: Path, fps: float | None) -> MotionClip:
    try:
        # Files that state a wrong rate (the CMU salsa takes) are read at their true one.
        return read_clip(p, fps=fps if fps is not None else known_true_fps(p))
    except UnknownSkeletonError as exc:
        # Here no joint map can be given: the library's import takes one.
        raise UserError(
            f"{exc} A command that reads motion files directly takes no joint map: import "
            f"the file with 'dojo expert import {p} --title T --style S --joint-map MAP.toml' "
            "and give its clip id"
        ) from exc
    except ClipReadError as exc:
        raise UserError(str(exc)) from exc


def library_clip(store: ClipStore, text: str) -> tuple[str, MotionClip, ClipInfo]:
    """``(id, clip, info)`` of the library clip whose id, unique start of an id, or name
    is ``text`` (asked for where no file has that name)."""
    try:
        clip_id = store.resolve_id(text)
        clip, info = store.get(clip_id)
    except StoreError as exc:
        raise UserError(
            f"{text!r}: no such motion file, recording or library clip ({exc}; "
            "see 'dojo expert list')"
        ) from exc
    return clip_id, clip, info
