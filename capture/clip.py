"""The motion clip: a whole performance as joint positions in the world frame."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from capture.arrays import F32Array, StateArray
from capture.errors import CaptureError
from capture.skeleton import JOINT_COUNT, TRACKED


class ClipError(CaptureError, ValueError):
    """A clip's arrays do not have the shapes or values a clip must have."""


@dataclass(frozen=True)
class ClipMetadata:
    """Where a clip came from."""

    source_path: str = ""
    performer: str = ""
    skeleton_naming: str = ""  # e.g. "daz", "cmu_3dsmax", "kinect_v2", "kinect_v1_precog"
    title: str = ""
    # Per-frame action label ids (e.g. PRECOG's), and their names, where the source has them.
    labels: tuple[int, ...] | None = None
    label_names: dict[int, str] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class MotionClip:
    """``positions_m``: ``(T, 25, 3) float32``, metres, world frame (y up), NaN where missing.

    ``tracking``: ``(T, 25) uint8`` Kinect tracking state (0 not tracked, 1 inferred,
    2 tracked); mocap sources mark every present joint tracked.
    """

    positions_m: F32Array
    fps: float
    tracking: StateArray
    metadata: ClipMetadata = field(default_factory=ClipMetadata)

    def __post_init__(self) -> None:
        p = self.positions_m
        if p.ndim != 3 or p.shape[1:] != (JOINT_COUNT, 3):
            raise ClipError(f"positions must be (T, {JOINT_COUNT}, 3), got {p.shape}")
        if p.dtype != np.float32:
            raise ClipError(f"positions must be float32, got {p.dtype}")
        if self.tracking.shape != p.shape[:2]:
            raise ClipError(f"tracking must be {p.shape[:2]}, got {self.tracking.shape}")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ClipError(f"fps must be a positive number, got {self.fps}")
        labels = self.metadata.labels
        if labels is not None and len(labels) != p.shape[0]:
            raise ClipError(f"{len(labels)} labels for {p.shape[0]} frames")

    @property
    def frame_count(self) -> int:
        return int(self.positions_m.shape[0])

    @property
    def duration_s(self) -> float:
        return self.frame_count / self.fps

    @property
    def times_s(self) -> npt.NDArray[np.float64]:
        return np.arange(self.frame_count, dtype=np.float64) / self.fps

    @property
    def tracked_frame_count(self) -> int:
        """Frames in which at least one joint is tracked."""
        return int(np.any(self.tracking == TRACKED, axis=1).sum())

    def with_positions(self, positions_m: F32Array) -> MotionClip:
        return replace(self, positions_m=np.ascontiguousarray(positions_m, dtype=np.float32))

    def sliced(self, start: int, stop: int) -> MotionClip:
        labels = self.metadata.labels
        meta = replace(self.metadata, labels=None if labels is None else labels[start:stop])
        return MotionClip(
            self.positions_m[start:stop].copy(), self.fps, self.tracking[start:stop].copy(), meta
        )


def clip_from_positions(
    positions_m: npt.ArrayLike,
    fps: float,
    tracking: npt.ArrayLike | None = None,
    metadata: ClipMetadata | None = None,
) -> MotionClip:
    """Build a clip, marking every finite joint tracked when no states are given."""
    pos = np.ascontiguousarray(positions_m, dtype=np.float32)
    if tracking is None:
        states = np.where(np.isfinite(pos).all(axis=-1), TRACKED, 0).astype(np.uint8)
    else:
        states = np.ascontiguousarray(tracking, dtype=np.uint8)
    return MotionClip(pos, float(fps), states, metadata or ClipMetadata())


def resample(clip: MotionClip, fps: float) -> MotionClip:
    """Linearly resample a clip to ``fps`` (tracking state from the nearest source frame)."""
    t_src = clip.times_s
    count = max(1, int(np.floor(clip.duration_s * fps + 1e-9)))
    t_dst = np.arange(count) / fps
    t_dst = t_dst[t_dst <= t_src[-1] + 1e-9]
    idx = np.clip(np.searchsorted(t_src, t_dst, side="right") - 1, 0, clip.frame_count - 1)
    nxt = np.clip(idx + 1, 0, clip.frame_count - 1)
    span = np.where(nxt > idx, t_src[nxt] - t_src[idx], 1.0)
    w = ((t_dst - t_src[idx]) / span)[:, None, None]
    pos = (1 - w) * clip.positions_m[idx] + w * clip.positions_m[nxt]
    nearest = np.where(w[:, 0, 0] < 0.5, idx, nxt)
    labels = clip.metadata.labels
    meta = replace(
        clip.metadata,
        labels=None if labels is None else tuple(labels[i] for i in nearest),
    )
    return MotionClip(pos.astype(np.float32), float(fps), clip.tracking[nearest].copy(), meta)
