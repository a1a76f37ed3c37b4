"""Reading the motion a command is asked to use, with errors a user can act on."""

from __future__ import annotations

from pathlib import Path

from capture.clip import MotionClip
from expert_db.bvh import known_true_fps
from expert_db.errors import ClipReadError, UnknownSkeletonError
from expert_db.readers import read_clip
from trainer.errors import UserError


def load_motion(path: str | Path, fps: float | None = None) -> MotionClip:
    """Read a clip for the simulator; ``fps`` overrides the file's frame rate."""
    p = Path(path)
    if not p.exists():
        raise UserError(f"{p}: no such motion file")
    try:
        # Files that state a wrong rate (the CMU salsa takes) are read at their true one.
        clip = read_clip(p, fps=fps if fps is not None else known_true_fps(p))
    except UnknownSkeletonError as exc:
        # Here no joint map can be given: the library's import takes one.
        raise UserError(
            f"{exc} A command that reads motion files directly takes no joint map: import "
            f"the file with 'dojo expert import {p} --title T --style S --joint-map MAP.toml' "
            "and use its clip id"
        ) from exc
    except ClipReadError as exc:
        raise UserError(str(exc)) from exc
    if clip.tracked_frame_count == 0:
        raise UserError(f"{p}: the clip has no frame with a tracked body; nothing to simulate")
    return clip
